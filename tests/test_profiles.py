"""The bundled robot profiles and the profile format (docs/robots.md): every profile loads with
consistent arrays and frames, keeps the knife-mount convention at its start pose, every key is
documented, a mistyped key is an error, and a mechanism compiled for a profile has exact
Jacobians (against central finite differences)."""

from __future__ import annotations

import re

import numpy as np
import pytest

import vmdsl
from conftest import ROOT
from test_jacobians import evaluate, node_jacobian, node_value
from vmdsl.robots import FRAME_KEYS, PROFILE_KEYS, ProfileError, load_profile

pin = pytest.importorskip("pinocchio")

BUNDLED = ("fr3", "panda", "ur5")
DOC = (ROOT / "docs" / "robots.md").read_text()


def profile(name: str):
    """The bundled profile, or a skip where its URDF's package is not installed (the panda and
    ur5 come from example-robot-data: `pip install -e '.[panda]'`)."""
    try:
        return load_profile(name)
    except ProfileError as exc:
        if "not installed" in str(exc):
            pytest.skip(str(exc))
        raise


@pytest.mark.parametrize("name", BUNDLED)
def test_a_bundled_profile_is_consistent(name):
    p = profile(name)
    model = p.pin_model()
    assert model.nq == p.nq == len(p.joint_names)
    for arr in (p.q_lower, p.q_upper, p.dq_max, p.tau_max, p.q_start):
        assert arr.shape == (p.nq,) and np.all(np.isfinite(arr))
    assert np.all(p.q_lower < p.q_upper) and np.all(p.dq_max > 0) and np.all(p.tau_max > 0)
    assert np.all((p.q_lower <= p.q_start) & (p.q_start <= p.q_upper))
    assert p.control_rate > 0 and {"base", "flange", "elbow", "knife_mount"} <= set(p.frames)


@pytest.mark.parametrize("name", BUNDLED)
def test_the_knife_mount_convention_holds_at_the_start_pose(name):
    """z up and the spine (y) along world y with the flange down: the same .vm fits every arm."""
    p = profile(name)
    model = p.pin_model()
    data = model.createData()
    pin.framesForwardKinematics(model, data, p.q_start)
    spec = p.frames["knife_mount"]
    R = data.oMf[model.getFrameId(spec.link)].rotation @ spec.rotation()
    assert R[:, 2] @ [0, 0, 1] > 0.99 and R[:, 1] @ [0, 1, 0] > 0.99


def test_every_profile_key_is_documented():
    table = DOC.split("## Every key", 1)[1].split("\n## ", 1)[0]
    documented = {key for line in table.splitlines() if line.startswith("| ") and line.count("|") >= 4
                  for key in re.findall(r"`([a-z_]+)`", line.split("|")[2])}
    expected = {k for k, sub in PROFILE_KEYS.items() if sub is None and k != "frames"}
    expected |= {k for sub in PROFILE_KEYS.values() if sub for k in sub} | FRAME_KEYS
    assert expected <= documented, expected - documented


@pytest.mark.parametrize("table, line, message", [
    ("[control]", "gravity_compensate = false", "unknown key 'gravity_compensate' in [control]; did you mean 'gravity_compensated'?"),
    ("[joints]", "velocities = 1.0", "unknown key 'velocities' in [joints]; did you mean 'velocity'?"),
    ("[frames.tool]", 'link = "tool0"\nrp = [0, 0, 0]', "unknown key 'rp' in [frames.tool]; did you mean 'rpy'?"),
    ("[sensors]", "wrist = true", "unknown key 'sensors' in the profile"),
])
def test_a_mistyped_key_is_an_error_that_names_it(tmp_path, table, line, message):
    profile("ur5")
    text = (ROOT / "robots" / "ur5.toml").read_text()
    if table in text:
        text = text.replace(table, f"{table}\n{line}", 1)
    else:
        text += f"\n{table}\n{line}\n"
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(ProfileError, match=re.escape(message)):
        load_profile(str(path))


def test_the_documented_example_profile_loads(tmp_path):
    example = re.search(r"## A profile of your own\n\n```toml\n(.*?)```", DOC, re.S).group(1)
    urdf, names = profile("ur5").urdf_path, profile("ur5").joint_names
    text = example.replace('"my_arm/urdf/my_arm.urdf"', f'"{urdf}"')
    text = re.sub(r'names = \[.*\]', "names = [" + ", ".join(f'"{n}"' for n in names) + "]", text)
    (tmp_path / "my_arm.toml").write_text(text)
    p = load_profile(str(tmp_path / "my_arm.toml"))
    assert p.name == "my_arm" and p.nq == 6 and p.frames["flange"].link == "tool0"
    assert p.control_rate == 1000.0 and p.gravity_compensated


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_rock_chop_compiled_for_another_arm_has_exact_jacobians(name):
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", robot=name)
    assert mech.program.nq == profile(name).nq
    rng = np.random.default_rng(3)
    prof = mech.profile
    q = np.clip(prof.q_start + rng.normal(0, 0.1, prof.nq), prof.q_lower, prof.q_upper)
    ctx = mech.new_context(q)
    x = ctx.x_virtual + rng.normal(0, 0.02, mech.program.nv)
    nq, nv, eps = mech.program.nq, mech.program.nv, 1e-6
    base = evaluate(mech, ctx, q, x)
    steps = [(np.eye(nq)[k] * eps, np.zeros(nv)) for k in range(nq)] + \
            [(np.zeros(nq), np.eye(nv)[k] * eps) for k in range(nv)]
    plus = [evaluate(mech, ctx, q + dq, x + dx) for dq, dx in steps]
    minus = [evaluate(mech, ctx, q - dq, x - dx) for dq, dx in steps]
    checked = 0
    for i, nd in enumerate(mech.program.nodes):
        if nd.needs_jac:
            fd = np.stack([(node_value(mech, a, i) - node_value(mech, b, i)) / (2 * eps)
                           for a, b in zip(plus, minus)], axis=1)
            np.testing.assert_allclose(node_jacobian(mech, base, i), fd, rtol=1e-5, atol=2e-7,
                                       err_msg=f"node #{i} {nd.op} {nd.label!r}")
            checked += 1
    assert checked > 10
