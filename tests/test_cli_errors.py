"""Every user mistake is a user error: its own exit code, the value, the allowed range and a
hint, found before the run starts (no folder is taken, nothing is simulated, no robot is
connected), and never "internal error" or a traceback.

The table runs `vmdsl.cli.main` in this process (quick); two rows also go through the real
entry point."""

from __future__ import annotations

import pytest

from conftest import MECHANISMS, run_cli
from vmdsl.cli import main

ROCK = str(MECHANISMS / "rock_chop.vm")
ONE_DOF = str(MECHANISMS / "switching_1dof.vm")
REACH = str(MECHANISMS / "reach.vm")
NO_ROBOT = "192.0.2.1"  # TEST-NET-1: never answers; every row below fails before connecting

USAGE, INPUT, OUTPUT, NOT_EMPTY = 2, 1, 4, 6

# argv (``OUT`` is replaced by a fresh folder path), exit code, fragments of stderr
CASES = [
    # a streamed run holds one row group whatever its duration: the disk it needs refuses it
    (["simulate", ROCK, "--duration", "1e12"], OUTPUT,
     ["free; this run needs about 4.81e+06 TB", "hint: free some space, choose another --out, or shorten --duration"]),
    (["simulate", ONE_DOF, "--duration", "1e9"], OUTPUT, ["free; this run needs about", "shorten --duration"]),
    (["simulate", ROCK, "--duration", "1e400"], USAGE, ["'1e400' is not a duration: a finite time > 0 s", "e.g. 20s"]),
    (["simulate", ROCK, "--duration", "inf"], USAGE, ["'inf' is not a duration: a finite time > 0 s"]),
    (["simulate", ROCK, "--duration", "nan s"], USAGE, ["'nan s' is not a duration: a finite time > 0 s"]),
    (["simulate", ROCK, "--duration", "0s"], USAGE, ["'0s' is not a duration: a finite time > 0 s"]),
    (["simulate", ROCK, "--duration", "3 kg"], USAGE, ["'3 kg' is not a duration: a finite time > 0 s"]),
    (["simulate", ROCK, "--seed", "-1"], USAGE, ["'-1' is not a seed: a whole number in 0 .. 4294967295"]),
    (["simulate", ROCK, "--seed", "4294967296"], USAGE, ["'4294967296' is not a seed"]),
    (["simulate", ROCK, "--seed", "1.5"], USAGE, ["'1.5' is not a seed"]),
    (["simulate", ROCK, "--scene-set", "board.height_offset=10"], INPUT,
     ["--scene-set: board.height_offset = 10 must be in [0, 1] m", "beyond the reach of an FR3"]),
    (["simulate", ROCK, "--scene-set", "board.height_offset=1e308"], INPUT,
     ["board.height_offset = 1e+308 must be in [0, 1] m"]),
    (["simulate", ROCK, "--scene-set", "board.height_offset=1e400"], INPUT, ["board.height_offset = inf", "must be finite"]),
    (["simulate", ROCK, "--scene-set", "start.tilt=1e308"], INPUT,
     ["start.tilt = 1e+308 must be in [-1.5708, 1.5708] rad", "blade stands on its tip"]),
    (["simulate", ROCK, "--scene-set", "start.tilt=nan"], INPUT, ["start.tilt = nan", "must be finite"]),
    (["simulate", ROCK, "--scene-set", "start.seed=[0]"], INPUT,
     ["start.seed = [0.0] has 1 angle; robot 'fr3' has 7 joints: give 7 angles [rad]"]),
    (["simulate", ROCK, "--scene-set", "start.seed=[0, 0, 0, -9, 0, 0, 0]"], INPUT,
     ["start.seed[3] = -9 rad is outside fr3_joint4's range [-3.0421, -0.1518] rad"]),
    (["simulate", ROCK, "--scene-set", "start.clearance=0"], INPUT, ["start.clearance = 0 must be in (0, 0.5] m"]),
    (["simulate", ROCK, "--scene-set", "sensor.force_noise=1e9"], INPUT, ["must be in [0, 100] N"]),
    (["simulate", ROCK, "--scene-set", "knife.blade.mass=1e308"], INPUT,
     ["blade.mass = 1e+308 must be in (0, 3] kg: an FR3 or Panda carries at most 3 kg"]),
    (["simulate", ROCK, "--scene-set", "board.heigth_offset=0.01"], INPUT, ["did you mean 'board.height_offset'"]),
    (["simulate", ROCK, "--scene-set", "slice.x0=0.9"], INPUT, ["slice.x0 = 0.9 m is off the board"]),
    (["simulate", ROCK, "--out", "/dev/null"], OUTPUT, ["--out /dev/null is a file, not a folder", "hint: give a folder"]),
    (["simulate", ROCK, "--out", "/proc/vmdsl-test/out"], OUTPUT, ["cannot create the output folder /proc/vmdsl-test/out"]),
    (["run", REACH, "--robot-ip", NO_ROBOT, "--duration", "1e9"], OUTPUT, ["free; this run needs about", "shorten --duration"]),
    (["run", REACH, "--robot-ip", NO_ROBOT, "--duration=-2s"], USAGE, ["'-2s' is not a duration: a finite time > 0 s"]),
    (["run", REACH, "--robot-ip", NO_ROBOT, "--max-energy", "nan"], USAGE, ["'nan' is not an energy bound"]),
    (["run", REACH, "--robot-ip", NO_ROBOT, "--max-energy", "-1"], USAGE, ["'-1' is not an energy bound"]),
    (["run", REACH, "--robot-ip", NO_ROBOT, "--out", "/dev/null"], OUTPUT, ["--out /dev/null is a file"]),
]


def call(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def with_out(argv: list[str], out) -> list[str]:
    return argv if "--out" in argv else argv + ["--out", str(out)]


def assert_user_error(code, err, expected_code, fragments):
    assert code == expected_code, err
    for fragment in fragments:
        assert fragment in err, err
    assert "Traceback" not in err and "internal error" not in err


@pytest.mark.parametrize("argv, expected, fragments", CASES, ids=[" ".join(c[0][2:]) for c in CASES])
def test_bad_value_is_a_user_error_before_the_run(argv, expected, fragments, capsys, tmp_path):
    out = tmp_path / "out"
    code, stdout, err = call(with_out(argv, out), capsys)
    assert_user_error(code, err, expected, fragments)
    assert stdout == ""  # no summary: nothing ran
    assert not out.exists()  # the folder was not even created


def test_a_file_given_as_out(capsys, tmp_path):
    target = tmp_path / "notes.txt"
    target.write_text("mine")
    code, _, err = call(["simulate", ONE_DOF, "--out", str(target)], capsys)
    assert_user_error(code, err, OUTPUT, [f"--out {target} is a file, not a folder"])
    assert target.read_text() == "mine"


def test_an_earlier_run_needs_force(capsys, tmp_path):
    out = tmp_path / "out"
    first, _, err = call(["simulate", ONE_DOF, "--duration", "1s", "--out", str(out), "--no-record"], capsys)
    assert first == 0 and f"output: {out} (a new folder)" in err
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    code, stdout, err = call(["simulate", ONE_DOF, "--duration", "1s", "--out", str(out)], capsys)
    assert_user_error(code, err, NOT_EMPTY, [f"the output folder {out} holds an earlier run: events.json, "
                                             "metrics.json, timeseries.parquet", "hint: pass --force to replace it"])
    assert stdout == "" and {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    code, _, err = call(["simulate", ONE_DOF, "--duration", "2s", "--out", str(out), "--force"], capsys)
    assert code == 0 and "--force: replaced the earlier run, events.json, metrics.json, timeseries.parquet" in err
    assert sorted(p.name for p in out.iterdir()) == ["events.json", "metrics.json", "recording.rrd",
                                                     "timeseries.parquet"]


def test_force_never_removes_foreign_files(capsys, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    (out / "my_notes.md").write_text("keep me")
    code, _, err = call(["simulate", ONE_DOF, "--out", str(out), "--force"], capsys)
    assert_user_error(code, err, NOT_EMPTY, ["holds files vmdsl did not write (my_notes.md)",
                                             "--force only replaces an earlier vmdsl run"])
    assert (out / "my_notes.md").read_text() == "keep me" and (out / "metrics.json").read_text() == "{}"


@pytest.mark.parametrize("argv, expected, fragment", [
    (["simulate", ROCK, "--seed", "-1"], USAGE, "'-1' is not a seed"),
    (["simulate", ROCK, "--scene-set", "start.seed=[0]"], INPUT, "has 1 angle"),
])
def test_through_the_real_entry_point(argv, expected, fragment, tmp_path):
    r = run_cli(*argv, "--out", str(tmp_path / "out"))
    assert_user_error(r.returncode, r.stderr, expected, [fragment])
