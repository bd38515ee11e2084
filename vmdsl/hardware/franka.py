"""Franka FR3 (and Panda) backend through franky (PyPI ``franky-control``, bundles libfranka).

Torque control uses franky's :class:`franky.SimpleTorqueMotion`: libfranka's 1 kHz control
loop runs in franky's C++ thread and applies the last torque published with ``set_torque``
from our (Python) thread. franky guards it with

- a signal watchdog: if no torque arrives for ``signal_timeout`` [s] (50 ms by default) the
  motion ends with ``TorqueSignalTimeoutException``;
- a per-cycle torque step limit ``max_delta_tau`` [N*m] (1 N*m per 1 ms = the FR3's
  1000 N*m/s), so steps are ramped in;
- libfranka's own rate limiter (``limit_rate``) and low-pass filter (``cutoff_frequency``).

franky keeps returning the last state it received when the network goes quiet (libfranka only
raises after about a second), so :meth:`FrankaBackend.read_state` watches the robot clock
(``RobotState.time``, 1 ms resolution) and reports ``connection_lost`` when it stops advancing
for ``state_timeout`` [s].
"""

from __future__ import annotations

import threading
import time
from dataclasses import asdict, dataclass

import numpy as np

from vmdsl.hardware.backend import Backend, BackendError, RobotState

REALTIME_CHOICES = ("enforce", "ignore")
STOP_MODES = ("damped", "immediate")


@dataclass(frozen=True)
class FrankaConfig:
    """Connection and torque-control settings.

    realtime: ``"enforce"`` (libfranka refuses to run without a PREEMPT_RT kernel, the safe
    default on a real arm) or ``"ignore"`` (runs on any kernel: franky-sim, development);
    signal_timeout: franky's watchdog [s], None disables it (do not, on a real arm);
    state_timeout: no new robot state for this long -> ``connection_lost`` [s];
    max_delta_tau: franky's torque step limit per 1 ms cycle [N*m];
    compensate_coriolis: let franky add the Coriolis torque from the robot model;
    limit_rate: libfranka's torque-rate limiter; cutoff_frequency: libfranka's low-pass
    filter on the commanded torque [Hz] (1000 disables it);
    torque_threshold [N*m] / force_threshold [N]: the robot's collision reflex thresholds;
    soft_joint_limits: (lower, upper) [rad] to enable franky's joint-limit repulsion
    (adds torque near the limits), None keeps the user torque untouched;
    recover_errors: run the robot's automatic error recovery at connect if it reports errors;
    stop_mode: ``"damped"`` (franky's TorqueStopMotion blends into joint damping and brings
    the arm to rest, then the motion ends) or ``"immediate"`` (libfranka stop at once);
    stop_timeout: upper bound for a damped stop [s];
    poll_lead: start polling for the next state this long before it is due [s];
    poll_interval: sleep between polls [s];
    read_wrench: read ``O_F_ext_hat_K`` and ``tau_ext_hat_filtered`` every tick.
    """

    realtime: str = "enforce"
    signal_timeout: float | None = 0.05
    state_timeout: float = 0.02
    max_delta_tau: float = 1.0
    compensate_coriolis: bool = False
    limit_rate: bool = True
    cutoff_frequency: float = 100.0
    torque_threshold: float = 20.0
    force_threshold: float = 30.0
    soft_joint_limits: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    recover_errors: bool = True
    stop_mode: str = "damped"
    stop_timeout: float = 2.0
    poll_lead: float = 0.0003
    poll_interval: float = 0.00005
    read_wrench: bool = True

    def __post_init__(self) -> None:
        if self.realtime not in REALTIME_CHOICES:
            raise ValueError(f"realtime must be one of {REALTIME_CHOICES}, got {self.realtime!r}")
        if self.stop_mode not in STOP_MODES:
            raise ValueError(f"stop_mode must be one of {STOP_MODES}, got {self.stop_mode!r}")
        if not self.state_timeout > 0:
            raise ValueError("state_timeout must be positive [s]")
        if self.signal_timeout is not None and self.signal_timeout <= self.state_timeout:
            raise ValueError(
                f"signal_timeout ({self.signal_timeout} s) must exceed state_timeout "
                f"({self.state_timeout} s), or the watchdog fires before a lost connection "
                "is noticed"
            )


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def _classify(exc: BaseException, franky) -> BackendError:
    """Turn a franky/libfranka exception into a one-line BackendError."""
    if isinstance(exc, BackendError):
        return exc
    name = type(exc).__name__
    msg = _first_line(exc)
    if isinstance(exc, (franky.NetworkException, franky.ProtocolException)) or (
        isinstance(exc, RuntimeError) and "net" in msg.lower()
    ):
        return BackendError("connection_lost", f"network error from libfranka: {msg}")
    if isinstance(exc, franky.TorqueSignalTimeoutException):
        return BackendError("robot_error", f"franky watchdog stopped the motion: {msg}")
    return BackendError("robot_error", f"{name}: {msg}")


class FrankaBackend(Backend):
    """A Franka arm (or franky-sim) at ``hostname`` driven by joint torques at 1 kHz.

    hostname: the robot's FCI address (franky-sim: its loopback address, e.g. 127.0.0.5).
    """

    rate = 1000.0
    nq = 7
    realtime = True
    has_wrench = True
    has_tau_ext = True

    def __init__(self, hostname: str, config: FrankaConfig | None = None):
        self.hostname = hostname
        self.config = config or FrankaConfig()
        self.has_wrench = self.has_tau_ext = self.config.read_wrench
        self._franky = None
        self._robot = None
        self._motion = None
        self._stopped = True
        self._lost = False
        self._period = 1.0 / self.rate
        self._last_seq = -1
        self._last_fresh = 0.0
        self._zero = np.zeros(self.nq)
        self._state = RobotState(0.0, -1, np.zeros(self.nq), np.zeros(self.nq))

    # -- lifecycle ---------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._robot is not None

    def connect(self) -> None:
        if self._robot is not None:
            return
        try:
            import franky
        except ImportError as exc:
            raise BackendError(
                "connect_failed",
                f"franky is not importable ({_first_line(exc)}); "
                "`pip install franky-control` (or `pip install -e .[hardware]`)",
            ) from None
        self._franky = franky
        rt = franky.RealtimeConfig.Enforce if self.config.realtime == "enforce" else (
            franky.RealtimeConfig.Ignore
        )
        try:
            robot = franky.Robot(
                self.hostname,
                realtime_config=rt,
                default_torque_threshold=self.config.torque_threshold,
                default_force_threshold=self.config.force_threshold,
            )
        except franky.RealtimeException as exc:
            raise BackendError(
                "connect_failed",
                f"{_first_line(exc)}; use a PREEMPT_RT kernel, or run with realtime='ignore' "
                "(timing is then not guaranteed)",
            ) from None
        except Exception as exc:
            raise BackendError(
                "connect_failed",
                f"cannot connect to a Franka at {self.hostname}: {_first_line(exc)}",
            ) from None
        try:
            if self.config.recover_errors and robot.has_errors:
                robot.recover_from_errors()
        except Exception as exc:
            raise BackendError(
                "connect_failed",
                f"the robot reports errors and recovery failed: {_first_line(exc)}",
            ) from None
        self._robot = robot
        self._lost = False
        self._last_seq = -1

    def close(self) -> None:
        self.stop()
        box = [self._robot]
        self._robot = None
        self._motion = None
        if box[0] is None:
            return
        if self._lost:
            # libfranka's destructor waits for its control thread, which only gives up on a
            # dead connection after about 1 s; drop the last reference in a (non-daemon)
            # thread, so the caller gets its result at once and the process still exits
            # cleanly.
            threading.Thread(target=box.clear, name="franky-disconnect").start()
        else:
            box.clear()  # libfranka disconnects in the destructor

    # -- state -------------------------------------------------------------------------

    def read_state(self) -> RobotState:
        robot = self._robot
        if robot is None:
            raise BackendError("connection_lost", "not connected")
        perf = time.perf_counter
        sleep = time.sleep
        last_seq = self._last_seq
        if last_seq >= 0:
            due = self._last_fresh + self._period - self.config.poll_lead
            wait = due - perf()
            if wait > 0:
                sleep(wait)
        poll = self.config.poll_interval
        timeout = self.config.state_timeout
        try:
            while True:
                s = robot.state
                seq = s.time.to_msec()
                if seq != last_seq:
                    break
                now = perf()
                if now - self._last_fresh > timeout:
                    self._lost = True
                    raise BackendError(
                        "connection_lost",
                        f"no new robot state for {1e3 * (now - self._last_fresh):.0f} ms "
                        f"(limit {1e3 * timeout:.0f} ms); network or robot down",
                    )
                sleep(poll)
            st = self._state
            st.t = seq * 1e-3
            st.seq = seq
            st.q = s.q
            st.dq = s.dq
            if self.config.read_wrench:
                st.wrench_ext = s.O_F_ext_hat_K
                st.tau_ext = s.tau_ext_hat_filtered
        except BackendError:
            raise
        except Exception as exc:
            err = _classify(exc, self._franky)
            self._lost = err.kind == "connection_lost"
            raise err from None
        self._last_seq = seq
        self._last_fresh = perf()
        return st

    # -- torque control ----------------------------------------------------------------

    def start_torque_control(self) -> None:
        franky = self._franky
        robot = self._robot
        if robot is None:
            raise BackendError("connection_lost", "not connected")
        cfg = self.config
        kwargs = dict(
            initial_torque=np.zeros(self.nq),
            signal_timeout=cfg.signal_timeout,
            compensate_coriolis=cfg.compensate_coriolis,
            max_delta_tau=cfg.max_delta_tau,
        )
        if cfg.soft_joint_limits is not None:
            kwargs["lower_joint_limits"] = np.asarray(cfg.soft_joint_limits[0], dtype=float)
            kwargs["upper_joint_limits"] = np.asarray(cfg.soft_joint_limits[1], dtype=float)
        try:
            motion = franky.SimpleTorqueMotion(**kwargs)
            robot.move(
                motion,
                asynchronous=True,
                limit_rate=cfg.limit_rate,
                cutoff_frequency=cfg.cutoff_frequency,
            )
        except Exception as exc:
            raise _classify(exc, franky) from None
        self._motion = motion
        self._stopped = False
        self._last_fresh = time.perf_counter()

    def write_torque(self, tau: np.ndarray) -> None:
        motion = self._motion
        if motion is None or self._stopped:
            raise BackendError("robot_error", "torque control is not running")
        try:
            motion.set_torque(tau)
            running = self._robot.is_in_control
        except Exception as exc:
            err = _classify(exc, self._franky)
            self._lost = err.kind == "connection_lost"
            raise err from None
        if not running:
            raise self._motion_error()

    def _motion_error(self) -> BackendError:
        """Why the torque motion ended on its own (reflex, watchdog, network)."""
        try:
            self._robot.poll_motion()
        except Exception as exc:
            err = _classify(exc, self._franky)
            self._lost = err.kind == "connection_lost"
            return err
        return BackendError("robot_error", "the robot left torque control without an error")

    def stop(self) -> None:
        if self._stopped or self._robot is None:
            self._stopped = True
            return
        self._stopped = True
        robot, motion = self._robot, self._motion
        try:
            motion.set_torque(self._zero)
        except Exception:
            pass
        if self._lost or self.config.stop_mode == "immediate":
            self._hard_stop(robot, wait=0.0 if self._lost else 0.5)
            return
        try:
            if robot.is_in_control:
                robot.move(
                    self._franky.TorqueStopMotion(max_duration=self.config.stop_timeout),
                    asynchronous=True,
                )
                if robot.join_motion(timeout=self.config.stop_timeout + 0.5):
                    return
            else:
                return
        except Exception:
            pass
        self._hard_stop(robot, wait=0.5)

    @staticmethod
    def _hard_stop(robot, wait: float) -> None:
        try:
            robot.stop()
        except Exception:
            pass
        if wait > 0:
            try:
                robot.join_motion(timeout=wait)
            except Exception:
                pass

    def describe(self) -> dict:
        cfg = asdict(self.config)
        return {"backend": "franka", "hostname": self.hostname, "rate": self.rate, "config": cfg}
