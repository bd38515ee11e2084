"""`vmdsl run` hands a mechanism that reads measured.force / measured.torque the wrist wrench:
minus the backend's wrench_ext (the robot's push on the environment), so the MuJoCo backend's
run touches the board exactly when `vmdsl simulate` does; a backend without a wrench refuses."""

from __future__ import annotations

import numpy as np

from conftest import MECHANISMS, run_cli
from vmdsl.hardware.backend import RobotState
from vmdsl.hardware.loop import wrist_wrench
from vmdsl.runlog import RunLog

TOUCH = MECHANISMS / "examples" / "touch.vm"


def switch_times(folder):
    log = RunLog.load(folder / "timeseries.parquet")
    mode, t = log["mode"], log["t"]
    rows = np.flatnonzero(np.diff(mode) != 0) + 1
    return t[rows], mode[rows]


def test_touch_on_the_mujoco_backend_switches_when_simulate_does(tmp_path):
    r = run_cli("run", str(TOUCH), "--backend", "mujoco", "--duration", "2.5s", "--no-record",
                "--out", str(tmp_path / "run"))
    assert r.returncode == 0, r.stderr
    s = run_cli("simulate", str(TOUCH), "--duration", "2.5s", "--no-record", "--out", str(tmp_path / "sim"))
    assert s.returncode == 0, s.stderr
    t_run, m_run = switch_times(tmp_path / "run")
    t_sim, m_sim = switch_times(tmp_path / "sim")
    assert len(t_sim) >= 3  # it touched, lifted and went down again
    assert np.array_equal(m_run, m_sim) and np.allclose(t_run, t_sim, atol=1e-9)


def test_the_wrist_wrench_is_minus_the_robots_push():
    st = RobotState(0.0, 0, np.zeros(7), np.zeros(7), wrench_ext=np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3]))
    assert np.array_equal(wrist_wrench(st), [-1.0, 2.0, -3.0, -0.1, -0.2, 0.3])
    assert np.array_equal(wrist_wrench(RobotState(0.0, 0, np.zeros(7), np.zeros(7))), np.zeros(6))


def test_a_backend_without_a_wrench_refuses_such_a_mechanism(tmp_path):
    import vmdsl
    from vmdsl.hardware.loop import run
    from vmdsl.sim.backend import MujocoBackend
    from vmdsl.sim.model import model_spec
    from vmdsl.sim.plant import Plant
    from vmdsl.sim.scene import load_scene

    class NoWrench(MujocoBackend):
        has_wrench = False

    mech = vmdsl.compile(TOUCH)
    backend = NoWrench(Plant(model_spec(load_scene("rock_chop"))))
    result = run(mech, backend, 0.1, tmp_path)
    assert (result.reason, result.exit_code) == ("bad_config", 10)
    assert "reads the wrist wrench" in result.message and "NoWrench gives none" in result.message
