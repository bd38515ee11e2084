"""Backends by robot profile (vmdsl.hardware.registry): a new robot interface is one module plus
a profile entry, gravity added by a wrapper where the profile says the robot does not; the
MuJoCo plant driven by the hardware run loop as a backend (vmdsl.sim.backend)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest

import vmdsl
from vmdsl.exitcodes import UserError
from vmdsl.hardware.registry import BACKENDS, GravityCompensated, Target, open_backend
from vmdsl.robots import ProfileError, load_profile
from vmdsl.runlog import RunLog

ROOT = Path(__file__).resolve().parent.parent
MECHANISMS = ROOT / "mechanisms"

#: The whole of a new backend: this module (a test double, an arm whose joints integrate
#: M = I dynamics with gravity acting, as an arm without gravity compensation would) ...
FAKE_ARM = '''
import numpy as np
from vmdsl.hardware.backend import Backend, RobotState

SENT = []  # every torque written [N*m]


class FakeArm(Backend):
    realtime = False
    max_deadline_misses = None

    def __init__(self, profile, q0):
        import pinocchio as pin
        self.nq, self.rate = profile.nq, profile.control_rate
        self._model = profile.pin_model()
        self._data = self._model.createData()
        self._g = pin.computeGeneralizedGravity
        self.q, self.dq = np.array(q0, dtype=float), np.zeros(profile.nq)
        self.tick, self._on = 0, False

    @property
    def connected(self):
        return self._on

    def connect(self, interrupted=None):
        self._on = True

    def read_state(self):
        return RobotState(self.tick / self.rate, self.tick, self.q, self.dq)

    def start_torque_control(self):
        pass

    def write_torque(self, tau):
        SENT.append(np.array(tau))
        dt = 1.0 / self.rate
        self.dq = self.dq + dt * (tau - self._g(self._model, self._data, self.q))
        self.q = self.q + dt * self.dq
        self.tick += 1

    def stop(self):
        pass

    def close(self):
        self._on = False


def open_backend(profile, target, stack):
    return FakeArm(profile, profile.q_start if target.q0 is None else target.q0)
'''


def fake_profile(tmp_path: Path, backend: str, compensated: bool) -> Path:
    """... and this profile entry: the FR3's profile with ``[control] backend`` naming it."""
    text = (ROOT / "robots" / "fr3.toml").read_text()
    text = text.replace('backend = "franka"', f'backend = "{backend}"')
    text = text.replace("gravity_compensated = true", f"gravity_compensated = {str(compensated).lower()}")
    path = tmp_path / "fake_fr3.toml"
    path.write_text(text)
    return path


@pytest.fixture
def fake_arm(tmp_path, monkeypatch):
    (tmp_path / "fake_arm.py").write_text(textwrap.dedent(FAKE_ARM))
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    module = importlib.import_module("fake_arm")
    yield module
    import sys

    sys.modules.pop("fake_arm", None)


def test_a_backend_is_one_module_and_a_profile_entry(tmp_path, fake_arm):
    """`vmdsl run`'s session finds the module through the profile alone; the profile says the
    robot does not compensate gravity, so every torque it receives is the loop's command plus
    the gravity torque at the state it was computed from (reference: pinocchio's RNEA at rest)."""
    import pinocchio as pin

    from vmdsl.hardware.session import run_on_robot

    profile = fake_profile(tmp_path, "fake_arm", compensated=False)
    mech = vmdsl.compile(MECHANISMS / "reach.vm", robot=str(profile))
    assert mech.profile.backend == "fake_arm" and not mech.profile.gravity_compensated
    result = run_on_robot(mech, None, 0.2, tmp_path / "run", record=False, out=None)
    assert result.status == "completed", result.summary()
    log = RunLog.load(tmp_path / "run" / "timeseries.parquet")
    assert log.meta["backend"] == "FakeArm"
    sent = np.array(fake_arm.SENT)
    assert len(sent) == len(log) - 1 >= 200  # the last tick sends nothing: the stop follows
    log.n -= 1
    model = mech.profile.pin_model()
    data = model.createData()
    zero = np.zeros(model.nv)
    gravity = np.array([pin.rnea(model, data, q, zero, zero) for q in log["q"]])
    assert np.abs(gravity).max() > 10.0  # the wrapper had something to add
    assert np.allclose(sent, log["tau"] + gravity, rtol=0, atol=1e-9)


def test_a_compensating_robot_gets_the_command_alone(tmp_path, fake_arm):
    profile = load_profile(fake_profile(tmp_path, "fake_arm", compensated=True))
    with ExitStack() as stack:
        backend = open_backend(profile, Target(), stack)
    assert type(backend).__name__ == "FakeArm"
    gc = GravityCompensated(backend, profile)
    backend.q[:] = profile.q_start
    state = gc.read_state()
    gc.write_torque(np.zeros(7))
    assert np.allclose(fake_arm.SENT[-1], gc.gravity(state.q))


@pytest.mark.parametrize("name, hint", [("frank", "did you mean 'franka'?"), ("no_such_module", "bundled backends")])
def test_an_unknown_backend_is_a_user_error(tmp_path, name, hint):
    profile = load_profile(fake_profile(tmp_path, name, compensated=True))
    with ExitStack() as stack, pytest.raises(UserError) as err:
        open_backend(profile, Target(), stack)
    assert f"backend {name!r}: no such backend" in err.value.message
    assert str(profile.source) in err.value.message
    assert hint in err.value.hint and "franka" in err.value.hint


@pytest.mark.parametrize("value", ["1", "[1]", '"not a module"'])
def test_a_bad_backend_entry_is_a_profile_error(tmp_path, value):
    path = fake_profile(tmp_path, "franka", compensated=True)
    path.write_text(path.read_text().replace('backend = "franka"', f"backend = {value}"))
    with pytest.raises(ProfileError, match=r"\[control\] backend = .* must be a backend name"):
        load_profile(path)


def test_bundled_profiles_name_bundled_backends_or_none():
    assert load_profile("fr3").backend == load_profile("panda").backend == "franka"
    assert load_profile("ur5").backend is None  # no UR interface yet: vmdsl run needs --backend


def test_a_profile_without_a_backend_needs_one_named(tmp_path):
    path = fake_profile(tmp_path, "franka", compensated=True)
    path.write_text(path.read_text().replace('backend = "franka"', ""))
    profile = load_profile(path)
    with ExitStack() as stack, pytest.raises(UserError) as err:
        open_backend(profile, Target(), stack)
    assert "names no backend ([control] backend)" in err.value.message and "--backend" in err.value.hint
    assert "franka" in BACKENDS and "mujoco" in BACKENDS


def test_the_mujoco_plant_runs_in_the_hardware_loop(tmp_path):
    """The MuJoCo plant as a backend: the rock chop run by the hardware loop from the same start,
    with the robot's margins, is `vmdsl simulate`'s run (which is this loop with the plant's own
    limits: the margins only check states) bit for bit, here over 1.5 s: the trajectory, the
    torques and the plant's own columns (copied per tick in C, the kinematics ones after the run:
    the backend's log_plan and after_run), the wrench with simulate's sign."""
    from vmdsl.hardware.loop import run
    from vmdsl.sim.backend import MujocoBackend
    from vmdsl.sim.model import model_spec
    from vmdsl.sim.plant import Plant
    from vmdsl.sim.scene import load_scene
    from vmdsl.sim.startpose import start_pose
    from vmdsl.simulate import log_groups, simulate

    scene = load_scene("rock_chop")
    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm", overrides=[f"x0={scene.slice_x0}m"])
    reference = simulate(mech, scene, 1.5, seed=0, loop="python").log  # the same loop (C differs by ~1e-15)
    assert list(reference.groups) == list(log_groups(mech, True))  # what simulate sizes its log by is what it logs
    spec = model_spec(scene)
    backend = MujocoBackend(Plant(spec, seed=0), start_pose(spec), scene)
    result = run(mech, backend, 1.5, tmp_path, energy_bound=50.0, max_deadline_misses=backend.max_deadline_misses)
    assert result.status == "completed", result.summary()
    log = RunLog.load(tmp_path / "timeseries.parquet")
    n = len(reference)
    assert len(log) == n
    assert np.array_equal(log["t"], reference["t"])
    assert np.array_equal(log["q"], reference["q"]) and np.array_equal(log["dq"], reference["dq"])
    # the last row too: the loop sends nothing at the last tick, tau is the torque held
    assert np.array_equal(log["tau"], reference["tau"])
    plant_columns = ["wrench", "contact/found", "contact/force", "contact/point", "wrist_pos", "wrist_vel",
                     "knife_tip", "knife_heel", "contact/gap", "reflex/f_ext", "wrench_fresh", "mode",
                     "energy/stored", "loop/tau_request"]
    assert set(plant_columns) <= set(log.groups)
    for name in plant_columns:  # simulate runs this loop too: bit for bit
        assert np.array_equal(log[name], reference[name], equal_nan=True), name
    assert np.nanmax(np.abs(log["contact/force"])) > 1.0  # the blade on the board: a force to compare


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vmdsl", *args], capture_output=True, text=True, cwd=ROOT)


def test_vmdsl_run_drives_the_mujoco_plant_through_the_robot_loop(tmp_path):
    """`vmdsl run --backend mujoco`: the scene's plant in place of the arm, the scene providing
    x0 as for `vmdsl simulate`; the run's files as for a robot run."""
    out = tmp_path / "run"
    r = run_cli("run", str(MECHANISMS / "rock_chop.vm"), "--backend", "mujoco", "--duration", "0.3s",
                "--no-record", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "run completed" in r.stderr
    log = RunLog.load(out / "timeseries.parquet")
    assert log.meta["backend"] == "mujoco" and log.meta["robot"] == "fr3"
    assert log.meta["set"][0] == "x0=0.42 m"  # from the scene's [provides]
    assert len(log) == 301 and log["t"][-1] == pytest.approx(0.3)


def test_vmdsl_run_names_an_unknown_backend_before_taking_the_folder(tmp_path):
    r = run_cli("run", str(MECHANISMS / "reach.vm"), "--backend", "mujoc", "--out", str(tmp_path / "run"))
    assert r.returncode == 2, r.stderr
    assert "--backend 'mujoc': no such backend" in r.stderr and "did you mean 'mujoco'?" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "run").exists()
