"""The hardware backend: the run loop's safety logic on an in-process fake robot, and the
whole path (franky + libfranka protocol) against a franky-sim server on loopback.

The franky-sim tests are marked ``hardware``; each starts its own headless server on a free
127.0.X.Y address and stops it afterwards, also on failure. They skip only when franky or
franky-sim cannot be imported.
"""

from __future__ import annotations

import faulthandler
import importlib.util
import os
import signal
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from vmdsl.hardware import REASONS, Backend, Limits, RobotState, RunResult, run
from vmdsl.robots import load_profile
from vmdsl.runlog import RunLog

PROFILE = load_profile("fr3")
HAVE_FRANKY = importlib.util.find_spec("franky") is not None
HAVE_FRANKY_SIM = importlib.util.find_spec("franky_sim") is not None
needs_sim = pytest.mark.skipif(
    not (HAVE_FRANKY and HAVE_FRANKY_SIM),
    reason="franky (pip install franky-control) and franky-sim are needed for hardware tests",
)
FLANGE_TOLERANCE = 0.01  # [m] friction in franky-sim's joints leaves a few mm


# -- test-only controllers --------------------------------------------------------------


class _Base:
    """Shared no-op parts of a test controller."""

    def __init__(self, profile=PROFILE):
        self.profile = profile

    def new_context(self, q0):
        return SimpleNamespace(ticks=0, q0=np.array(q0, dtype=float))

    def stored_energy(self, ctx) -> float:
        return 0.0

    def log_groups(self) -> dict[str, int]:
        return {}

    def write_log(self, ctx, row, slices) -> None:
        pass


class JointPD(_Base):
    """tau = kp (target - q) - kd dq [N*m]; energy 0.5 kp |target - q|^2 [J]."""

    def __init__(self, target, kp=20.0, kd=3.0, profile=PROFILE):
        super().__init__(profile)
        self.target = np.asarray(target, dtype=float)
        self.kp, self.kd = kp, kd

    def new_context(self, q0):
        ctx = super().new_context(q0)
        ctx.q = ctx.q0.copy()
        return ctx

    def step(self, ctx, t, q, dq):
        ctx.ticks += 1
        ctx.q[:] = q
        return self.kp * (self.target - q) - self.kd * dq

    def stored_energy(self, ctx) -> float:
        e = self.target - ctx.q
        return 0.5 * float(np.sum(self.kp * e * e))

    def log_groups(self):
        return {"mode": 1}

    def write_log(self, ctx, row, slices):
        row[slices["mode"]] = 0.0


class FlangeSpring(_Base):
    """A Cartesian spring-damper from the flange (fr3_link8) to a fixed world point, through
    pinocchio: f = k (target - p) - d v [N], tau = J^T f - joint_damping dq [N*m]."""

    def __init__(self, offset, k=800.0, d=60.0, joint_damping=1.0, profile=PROFILE):
        import pinocchio as pin

        super().__init__(profile)
        self.pin = pin
        self.model = profile.pin_model()
        self.data = self.model.createData()
        self.fid = int(self.model.getFrameId("fr3_link8"))
        self.k, self.d, self.joint_damping = k, d, joint_damping
        self.target = self.position(profile.q_start) + np.asarray(offset, dtype=float)

    def position(self, q) -> np.ndarray:
        self.pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[self.fid].translation.copy()

    def new_context(self, q0):
        return SimpleNamespace(p=self.position(q0))

    def step(self, ctx, t, q, dq):
        pin, m, d = self.pin, self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacement(m, d, self.fid)
        J = pin.getFrameJacobian(m, d, self.fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        ctx.p[:] = d.oMf[self.fid].translation
        f = self.k * (self.target - ctx.p) - self.d * (J @ dq)
        return J.T @ f - self.joint_damping * dq

    def stored_energy(self, ctx) -> float:
        e = self.target - ctx.p
        return 0.5 * self.k * float(e @ e)

    def log_groups(self):
        return {"point/flange": 3, "energy/stored": 1}

    def write_log(self, ctx, row, slices):
        row[slices["point/flange"]] = ctx.p
        row[slices["energy/stored"]] = self.stored_energy(ctx)


class NaNAfter(JointPD):
    """A joint PD holding the start pose that returns NaN torques on tick ``n + 1``."""

    def __init__(self, n):
        super().__init__(PROFILE.q_start)
        self.n = n

    def step(self, ctx, t, q, dq):
        tau = super().step(ctx, t, q, dq)
        return np.full_like(tau, np.nan) if ctx.ticks > self.n else tau


class ConstantTorque(_Base):
    """Always the same torque [N*m] (zero stored energy)."""

    def __init__(self, tau):
        super().__init__()
        self.tau = np.asarray(tau, dtype=float)

    def step(self, ctx, t, q, dq):
        return self.tau.copy()


class Sleepy(JointPD):
    """A joint PD that takes ``delay`` [s] per step (misses every deadline)."""

    def __init__(self, delay):
        super().__init__(PROFILE.q_start)
        self.delay = delay

    def step(self, ctx, t, q, dq):
        time.sleep(self.delay)
        return super().step(ctx, t, q, dq)


class Raises(JointPD):
    def step(self, ctx, t, q, dq):
        tau = super().step(ctx, t, q, dq)
        if ctx.ticks > 5:
            raise ZeroDivisionError("the mechanism divided by zero")
        return tau


class Finished:
    """An on_finish hook that records its calls."""

    def __init__(self):
        self.calls: list[tuple[RunLog, RunResult]] = []

    def __call__(self, log, result):
        self.calls.append((log, result))


# -- an in-process fake robot for the loop logic -----------------------------------------


class FakeRobot(Backend):
    """A gravity-compensated unit-inertia double integrator per joint, stepped 1 ms per
    written torque (a simulated backend: realtime = False)."""

    realtime = False

    def __init__(self, q0=PROFILE.q_start, inertia=0.5):
        self.q = np.array(q0, dtype=float)
        self.dq = np.zeros(7)
        self.inertia = inertia
        self.n = 0
        self.written: list[np.ndarray] = []
        self._connected = False
        self.stopped = 0
        self.closed = 0

    @property
    def connected(self):
        return self._connected

    def connect(self):
        self._connected = True

    def read_state(self):
        return RobotState(self.n * 1e-3, self.n, self.q.copy(), self.dq.copy())

    def start_torque_control(self):
        pass

    def write_torque(self, tau):
        self.written.append(np.array(tau))
        self.dq += np.asarray(tau) / self.inertia * 1e-3
        self.q += self.dq * 1e-3
        self.n += 1

    def stop(self):
        self.stopped += 1

    def close(self):
        self.closed += 1
        self._connected = False


def test_fake_run_completes_and_logs(tmp_path):
    hook = Finished()
    result = run(JointPD(PROFILE.q_start + 0.05), FakeRobot(), 0.2, tmp_path, on_finish=hook)
    assert (result.status, result.reason, result.exit_code) == ("completed", "completed", 0)
    log = RunLog.load(tmp_path / "timeseries.parquet")
    assert len(log) == result.ticks == 201
    assert {"t", "q", "dq", "tau", "loop/period", "loop/compute", "mode"} <= set(log.groups)
    assert log.meta["result"]["reason"] == "completed"
    assert hook.calls and hook.calls[0][1] is result


def test_torque_is_clipped_to_tau_max_and_dtau_max(tmp_path):
    robot = FakeRobot(inertia=50.0)
    result = run(ConstantTorque([50.0, -50, 0, 0, 11, 0, 0]), robot, 0.2, tmp_path)
    assert result.ok
    tau = np.array(robot.written)
    step = PROFILE.dtau_max / PROFILE.control_rate
    assert (np.abs(tau) <= PROFILE.tau_max + 1e-12).all()
    assert (np.abs(np.diff(tau, axis=0)) <= step + 1e-9).all()
    assert np.abs(tau[0]).max() <= step.max() + 1e-12  # ramped in from zero
    assert tau[-1, 0] == pytest.approx(50.0) and tau[-1, 4] == pytest.approx(11.0)
    assert result.stats.rate_limited > 0


def test_magnitude_clip_counts(tmp_path):
    limits = Limits.from_profile(PROFILE, dtau_max=np.full(7, 1e9))
    robot = FakeRobot(inertia=1e4)
    result = run(ConstantTorque([80.0, 0, 0, 0, 20, 0, 0]), robot, 0.05, tmp_path, limits=limits,
                 energy_bound=1.0)
    # 20 N*m > 12 N*m on joint 5: refused, the first torque is above tau_max
    assert (result.status, result.reason, result.exit_code) == ("refused", "initial_torque", 15)
    assert "fr3_joint5" in result.message
    assert robot.written == []


def test_velocity_limit_stops(tmp_path):
    result = run(ConstantTorque([0, 0, 0, 0, 0, 0, 5.0]), FakeRobot(inertia=0.01), 2.0, tmp_path)
    assert (result.status, result.reason, result.exit_code) == ("stopped", "joint_velocity_limit", 23)
    assert "fr3_joint7" in result.message and "rad/s" in result.message


def test_controller_exception_and_bad_shape(tmp_path):
    result = run(Raises(PROFILE.q_start), FakeRobot(), 1.0, tmp_path / "a")
    assert (result.reason, result.exit_code) == ("controller_error", 26)
    assert "ZeroDivisionError" in result.message and "\n" not in result.message
    assert (tmp_path / "a" / "traceback.txt").is_file()
    assert len(RunLog.load(result.log_path)) == 6  # 5 good ticks + the failing one

    bad = ConstantTorque(np.zeros(6))
    result = run(bad, FakeRobot(), 1.0, tmp_path / "b")
    assert result.status == "refused" and result.reason == "controller_error"


def test_bad_config_and_failing_hook(tmp_path):
    class Clash(JointPD):
        def log_groups(self):
            return {"tau": 7}

    result = run(Clash(PROFILE.q_start), FakeRobot(), 1.0, tmp_path / "a")
    assert (result.status, result.reason, result.exit_code) == ("refused", "bad_config", 10)
    assert (tmp_path / "a" / "timeseries.parquet").is_file()

    def hook(log, result):
        raise RuntimeError("disk full")

    result = run(JointPD(PROFILE.q_start), FakeRobot(), 0.01, tmp_path / "b", on_finish=hook)
    # the run itself completed, but a file of it is missing: an output error, not a success
    assert (result.status, result.reason, result.exit_code) == ("completed", "completed", 4)
    assert not result.ok and "disk full" in result.write_error


def test_sigterm_is_a_clean_interrupt(tmp_path):
    class Terminates(JointPD):
        def step(self, ctx, t, q, dq):
            if ctx.ticks == 50:
                os.kill(os.getpid(), signal.SIGTERM)
            return super().step(ctx, t, q, dq)

    before = signal.getsignal(signal.SIGTERM)
    robot = FakeRobot()
    result = run(Terminates(PROFILE.q_start), robot, 5.0, tmp_path)
    assert (result.status, result.reason, result.exit_code) == ("interrupted", "interrupted", 130)
    assert "SIGTERM" in result.message and result.ticks == 51
    assert robot.stopped >= 1 and robot.closed >= 1
    assert signal.getsignal(signal.SIGTERM) is before


def test_energy_monitor_stops(tmp_path):
    class Charging(JointPD):
        def stored_energy(self, ctx):
            return 0.01 * ctx.ticks  # [J], grows by 10 J/s

    result = run(Charging(PROFILE.q_start), FakeRobot(), 5.0, tmp_path, energy_bound=1.0,
                 monitor_energy=True)
    assert (result.status, result.reason, result.exit_code) == ("stopped", "energy_bound", 24)
    log = RunLog.load(result.log_path)
    assert log["safety/energy"][-1] > 1.0 >= log["safety/energy"][-2]


def test_reason_table_is_consistent():
    codes = [r.exit_code for r in REASONS.values()]
    assert len(set(codes)) == len(codes)
    assert REASONS["completed"].exit_code == 0 and REASONS["interrupted"].exit_code == 130


# -- against franky-sim -------------------------------------------------------------------


@pytest.fixture
def no_hang():
    """Abort the whole test process (with tracebacks) if a test hangs."""
    faulthandler.dump_traceback_later(120, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


@pytest.fixture
def sim(no_hang):
    from vmdsl.hardware import SimServer

    server = SimServer(q0=PROFILE.q_start, startup_timeout=40)
    server.start()
    try:
        yield server
    finally:
        server.stop()


def franka(sim):
    """A backend for franky-sim: no RT kernel here, and a state timeout with headroom for a
    simulator that shares two cores with the test (the default 20 ms suits a real arm)."""
    from vmdsl.hardware import FrankaBackend, FrankaConfig

    return FrankaBackend(sim.hostname, FrankaConfig(realtime="ignore", state_timeout=0.04))


@pytest.mark.hardware
@needs_sim
def test_cartesian_spring_converges(sim, tmp_path):
    controller = FlangeSpring(offset=[0.05, 0.05, -0.05])
    hook = Finished()
    result = run(controller, franka(sim), 4.0, tmp_path, energy_bound=20.0, on_finish=hook)
    assert (result.status, result.reason, result.exit_code) == ("completed", "completed", 0)
    assert result.initial_energy == pytest.approx(0.5 * 800 * 3 * 0.05**2, rel=0.05)

    log = RunLog.load(tmp_path / "timeseries.parquet")
    assert len(log) == result.ticks
    assert log["t"][-1] >= 4.0
    err = np.linalg.norm(log["point/flange"] - controller.target, axis=1)
    assert err[0] > 0.08
    # the flange position computed from the robot's q, not only the controller's own record
    final = controller.position(log["q"][-1])
    assert np.linalg.norm(final - controller.target) < FLANGE_TOLERANCE
    assert err[log["t"] >= 3.0].max() < FLANGE_TOLERANCE
    assert np.abs(log["dq"][-1]).max() < 0.05
    assert {"wrench", "tau_ext", "loop/period", "loop/compute"} <= set(log.groups)
    assert (np.abs(log["tau"]) <= PROFILE.tau_max + 1e-9).all()
    assert np.all(np.abs(np.diff(log["tau"], axis=0)) <= PROFILE.dtau_max / 1000 + 1e-9)

    # loop timing statistics are present and sane
    s = result.stats
    assert s is not None and s.ticks == result.ticks
    assert 0.0009 < s.period_median < 0.0013  # franky-sim's clock runs a little slow
    assert s.period_median <= s.period_p99 <= s.period_max
    assert 0 < s.controller_median <= s.compute_median < 0.0005
    assert s.compute_median <= s.compute_p99 <= s.compute_max
    assert 0 <= s.deadline_misses < 0.05 * s.ticks
    assert "deadline misses" in result.summary() and "p99" in result.summary()
    assert hook.calls and hook.calls[0][1].reason == "completed"
    assert log.meta["result"]["stats"]["ticks"] == s.ticks


@pytest.mark.hardware
@needs_sim
def test_server_killed_mid_run(sim, tmp_path):
    killer = threading.Timer(1.0, sim.kill)
    hook = Finished()
    started = time.monotonic()
    killer.start()
    try:
        result = run(JointPD(PROFILE.q_start), franka(sim), 10.0, tmp_path, on_finish=hook)
    finally:
        killer.cancel()
    elapsed = time.monotonic() - started
    assert (result.status, result.reason, result.exit_code) == ("stopped", "connection_lost", 27)
    assert "\n" not in result.message and "robot state" in result.message
    assert elapsed < 2.0  # noticed within state_timeout; the stop does not wait for libfranka
    log = RunLog.load(tmp_path / "timeseries.parquet")
    assert len(log) == result.ticks > 300
    assert 0.3 < log["t"][-1] < 1.1
    assert np.isfinite(log["tau"]).all() and np.isfinite(log["q"]).all()
    assert log.events[-1]["reason"] == "connection_lost"
    assert hook.calls and hook.calls[0][0] is not None


@pytest.mark.hardware
@needs_sim
def test_nan_torque_stops_safely(sim, tmp_path):
    result = run(NaNAfter(200), franka(sim), 5.0, tmp_path)
    assert (result.status, result.reason, result.exit_code) == ("stopped", "nonfinite_torque", 21)
    assert "non-finite torque" in result.message
    log = RunLog.load(tmp_path / "timeseries.parquet")
    assert len(log) == 201 and result.ticks == 200
    assert np.isnan(log["tau"][-1]).all() and np.isfinite(log["tau"][:-1]).all()
    assert np.isnan(log["loop/tau_request"][-1]).all()


@pytest.mark.hardware
@needs_sim
def test_refuses_excessive_initial_energy(sim, tmp_path):
    controller = FlangeSpring(offset=[0.5, 0.0, -0.3], k=2000.0)
    hook = Finished()
    result = run(controller, franka(sim), 2.0, tmp_path, energy_bound=10.0, on_finish=hook)
    assert (result.status, result.reason, result.exit_code) == ("refused", "initial_energy", 14)
    assert result.initial_energy > 10.0 and "exceeds the bound 10 J" in result.message
    assert result.ticks == 0 and result.stats is None
    assert len(RunLog.load(tmp_path / "timeseries.parquet")) == 0
    assert hook.calls


@pytest.mark.hardware
@needs_sim
def test_refuses_excessive_first_torque(sim, tmp_path):
    result = run(ConstantTorque([0, 100.0, 0, 0, 0, 0, 0]), franka(sim), 2.0, tmp_path)
    assert (result.status, result.reason, result.exit_code) == ("refused", "initial_torque", 15)
    assert "fr3_joint2" in result.message and "87" in result.message
    assert len(RunLog.load(tmp_path / "timeseries.parquet")) == 0


@pytest.mark.hardware
@needs_sim
@pytest.mark.parametrize(
    "kd7, reason, code, words",
    [
        (4.0, "joint_position_limit", 22, "upper limit"),  # creeps into the position limit
        (0.5, "joint_velocity_limit", 23, "rad/s"),  # underdamped: too fast first
    ],
)
def test_joint_limits_stop(sim, tmp_path, kd7, reason, code, words):
    target = PROFILE.q_start.copy()
    target[6] = 3.6  # beyond fr3_joint7's upper limit 3.0159 rad
    kp = np.array([20, 20, 20, 20, 5, 5, 3.0])
    kd = np.array([3, 3, 3, 3, 1, 1, kd7])
    limits = Limits.from_profile(PROFILE, dq_fraction=0.5)  # stop at 2.63 rad/s on joint 7
    result = run(JointPD(target, kp=kp, kd=kd), franka(sim), 8.0, tmp_path, energy_bound=20.0,
                 limits=limits)
    assert (result.status, result.reason, result.exit_code) == ("stopped", reason, code)
    assert "fr3_joint7" in result.message and words in result.message
    log = RunLog.load(tmp_path / "timeseries.parquet")
    assert len(log) == result.ticks + 1  # the offending state is logged, with no torque
    assert np.isnan(log["tau"][-1]).all()
    if reason == "joint_position_limit":
        assert log["q"][-1, 6] > PROFILE.q_upper[6] - 0.05
        assert np.abs(log["dq"][:, 6]).max() <= 0.5 * PROFILE.dq_max[6]
    else:
        assert abs(log["dq"][-1, 6]) > 0.5 * PROFILE.dq_max[6]
        assert log["q"][-1, 6] < PROFILE.q_upper[6] - 0.05


@pytest.mark.hardware
@needs_sim
def test_sigint_stops_and_saves(sim, tmp_path):
    hook = Finished()
    timer = threading.Timer(0.8, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        result = run(JointPD(PROFILE.q_start), franka(sim), 10.0, tmp_path, on_finish=hook)
    finally:
        timer.cancel()
    assert (result.status, result.reason, result.exit_code) == ("interrupted", "interrupted", 130)
    assert result.ticks > 100
    assert len(RunLog.load(tmp_path / "timeseries.parquet")) == result.ticks
    assert hook.calls
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


@pytest.mark.hardware
@needs_sim
def test_deadline_misses_stop(sim, tmp_path):
    result = run(Sleepy(0.003), franka(sim), 5.0, tmp_path, max_deadline_misses=20)
    assert (result.status, result.reason, result.exit_code) == ("stopped", "deadline_misses", 25)
    assert result.stats.deadline_misses >= 20
    assert result.stats.compute_median > 0.003


@pytest.mark.hardware
@needs_sim
def test_connect_failed_without_server(no_hang, tmp_path):
    from vmdsl.hardware import FrankaBackend, FrankaConfig
    from vmdsl.hardware.simserver import free_loopback_address

    backend = FrankaBackend(free_loopback_address(), FrankaConfig(realtime="ignore"))
    hook = Finished()
    result = run(JointPD(PROFILE.q_start), backend, 1.0, tmp_path, on_finish=hook)
    assert (result.status, result.reason, result.exit_code) == ("refused", "connect_failed", 11)
    assert "cannot connect to a Franka at 127.0." in result.message
    assert hook.calls and (tmp_path / "timeseries.parquet").is_file()


@pytest.mark.hardware
@needs_sim
@pytest.mark.skipif(os.path.exists("/sys/kernel/realtime"), reason="this kernel is PREEMPT_RT")
def test_enforced_realtime_needs_an_rt_kernel(sim, tmp_path):
    from vmdsl.hardware import FrankaBackend, FrankaConfig

    result = run(JointPD(PROFILE.q_start), FrankaBackend(sim.hostname, FrankaConfig()), 1.0, tmp_path)
    assert (result.status, result.reason) == ("refused", "connect_failed")
    assert "realtime" in result.message and "realtime='ignore'" in result.message
