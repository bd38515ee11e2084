"""Task analyses as plug-ins a scene selects (vmdsl.analysis), and parameter values a scene
declares it provides (vmdsl.sim.provides): filled in by name only when declared and of the
parameter's dimension; a clash is a located error."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vmdsl
from vmdsl.analysis import ANALYSES, DEFAULT_ANALYSES, Options, run_analyses, section_angle
from vmdsl.checker import check
from vmdsl.runlog import RunLog
from vmdsl.sim.provides import scene_parameters
from vmdsl.sim.scene import SceneError, load_scene

ROOT = Path(__file__).resolve().parent.parent
MECHANISMS = ROOT / "mechanisms"
SCENE = ROOT / "robots" / "scenes" / "rock_chop.toml"


def scene_file(tmp_path: Path, replace: dict[str, str]) -> Path:
    text = SCENE.read_text()
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "scene.toml"
    path.write_text(text)
    return path


def test_the_rock_chop_scenes_declare_their_analyses_and_what_they_provide():
    for name in ("rock_chop", "rock_chop_knife2"):
        scene = load_scene(name)
        assert scene.analyses == ("cutting", "poincare")
        assert scene.provides == {"x0": "slice.x0"}
    assert set(DEFAULT_ANALYSES) <= set(ANALYSES)


@pytest.mark.parametrize("text, message", [
    ('analyses = ["cuting"]', "unknown analysis 'cuting' (did you mean 'cutting'?)"),
    ('analyses = "cutting"', "must be a list of names"),
    ('x0 = "slice.x1"', "is not a number with a unit of the scene (did you mean 'slice.x0'?)"),
    ('x0 = "start.rest_on"', "is not a number with a unit of the scene"),
    ('x0 = 3', "give a parameter name and a scene key in quotes"),
])
def test_bad_analyses_and_provides_are_scene_errors(tmp_path, text, message):
    old = 'analyses = ["cutting", "poincare"]' if text.startswith("analyses") else 'x0 = "slice.x0"'
    with pytest.raises(SceneError) as err:
        load_scene(scene_file(tmp_path, {old: text}))
    assert message in str(err.value) and "scene.toml" in str(err.value)


def joint_log(q1: np.ndarray) -> RunLog:
    log = RunLog({"t": 1, "q": 7}, capacity=len(q1))
    for k, a in enumerate(q1):
        row = log.new_row()
        row[0] = k * 1e-3
        row[1:] = a
    return log


def test_poincare_section_is_joint_1_mean_over_the_second_half():
    q1 = np.concatenate([np.full(100, 5.0), 0.3 + 0.1 * np.sin(np.linspace(0, 20 * np.pi, 100))])
    found = run_analyses(("poincare",), joint_log(q1), None, Options(1.0))
    assert found.section == pytest.approx(np.mean(q1[100:]), abs=1e-15)
    assert found.metrics is None and found.outcome is None
    assert section_angle(RunLog({"t": 1}, capacity=1)) is None


def test_a_scene_without_cutting_gets_no_cutting_metrics(tmp_path):
    """A scene selecting only the Poincare section: the same run, no metrics in metrics.json."""
    from vmdsl.simulate import simulate

    scene = load_scene(scene_file(tmp_path, {'analyses = ["cutting", "poincare"]': 'analyses = ["poincare"]'}))
    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm", overrides=[f"x0={scene.slice_x0!r} m"])
    result = simulate(mech, scene, 0.2, out_dir=tmp_path / "run", record=False)
    assert result.metrics is None and result.section is not None
    cut = simulate(mech, load_scene("rock_chop"), 0.2)
    assert cut.metrics is not None  # the rock chop's own scene measures the cut
    assert np.array_equal(cut.log["q"], result.log["q"])


def params_of(text: str, tmp_path: Path):
    path = tmp_path / "m.vm"
    path.write_text(text)
    result = check(path)
    assert result.ok, result.diagnostics
    return result.mechanism.params


REACH = (MECHANISMS / "reach.vm").read_text()


def test_a_provided_value_fills_a_parameter_of_its_dimension(tmp_path):
    scene = load_scene("rock_chop", {"slice.x0": 0.44})
    sets, errors = scene_parameters(scene, params_of(REACH + "\nparam x0 = 0.4 m\n", tmp_path), ["k=100N/m"])
    assert errors == [] and sets == ["x0=0.44 m"]
    assert scene_parameters(scene, params_of(REACH, tmp_path), [])[0] == []  # no x0: nothing to provide


@pytest.mark.parametrize("decl, user, message", [
    ("param x0 = 0.4 rad", [], "provides 'x0' as a length [m] (slice.x0 = 0.42 m), but this param is scalar"),
    ("param x0 = (0.4, 0, 0) m", [], "but this param is vector [m]"),
    ("param x0 = 0.4 m", ["x0 = 0.5 m"], "a --set of it would leave the scene's own use of slice.x0 elsewhere"),
])
def test_a_clash_is_a_located_error(tmp_path, decl, user, message):
    params = params_of(REACH + f"\n{decl}\n", tmp_path)
    sets, errors = scene_parameters(load_scene("rock_chop"), params, user)
    assert sets == [] and len(errors) == 1
    text = errors[0].render()
    assert errors[0].code == "E703" and message in text
    line = REACH.count("\n") + 2
    assert f"m.vm:{line}:1: error[E703]" in text and decl in text and "^" in text


def test_the_cli_reports_a_clash_with_the_parameter_and_the_fix():
    r = subprocess.run([sys.executable, "-m", "vmdsl", "simulate", str(MECHANISMS / "rock_chop.vm"),
                        "--duration", "0.01", "--set", "x0=0.44m", "--no-record", "--out", "/nonexistent/never"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 1, r.stderr
    assert "rock_chop.vm:42:1: error[E703]: the scene 'rock_chop' provides 'x0'" in r.stderr
    assert "vmdsl simulate --scene-set slice.x0=VALUE" in r.stderr and "Traceback" not in r.stderr
