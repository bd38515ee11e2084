"""Franka FR3 (and Panda) backend through franky (PyPI ``franky-control``, bundles libfranka).

Torque control uses franky's :class:`franky.SimpleTorqueMotion`: libfranka's 1 kHz control
loop runs in franky's C++ thread and applies the last torque published with ``set_torque``
from our (Python) thread. franky guards it with

- a signal watchdog: if no torque arrives for ``signal_timeout`` [s] of robot time (50 ms on
  a robot, 0.5 s on a simulator by default) the motion ends with
  ``TorqueSignalTimeoutException``;
- a per-cycle torque step limit ``max_delta_tau`` [N*m] (1 N*m per 1 ms = the FR3's
  1000 N*m/s), so steps are ramped in;
- libfranka's own rate limiter (``limit_rate``) and low-pass filter (``cutoff_frequency``).

franky keeps returning the last state it received when the network goes quiet (libfranka only
raises after about a second), so :meth:`FrankaBackend.read_state` watches the robot clock
(``RobotState.time``, 1 ms resolution) and reports ``connection_lost`` when it stops advancing
for ``state_timeout`` [s]. Its default depends on the target (:func:`target_defaults`):
a real arm sends a state every 1 ms, franky-sim (a Python MuJoCo server on loopback) stalls
for up to hundreds of ms when the machine is busy.

libfranka's connect blocks without a bound on a host that accepts TCP but never answers, and
holds no Python lock while it does: :meth:`FrankaBackend.connect` runs it in a daemon thread
and gives up after ``connect_timeout`` [s] or when the caller is interrupted (Ctrl-C,
SIGTERM), leaving the thread behind; a connection that completes after that is closed.
"""

from __future__ import annotations

import ipaddress
import math
import threading
import time
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from vmdsl.hardware.backend import Backend, BackendError, RobotState

REALTIME_CHOICES = ("enforce", "ignore")
STOP_MODES = ("damped", "immediate")

#: [s] connect (handshake, error check and automatic recovery) gives up after this long. The
#: handshake takes tens of ms on a direct link, franky-sim with two busy loops answered within
#: 14 ms (median) and 325 ms (max); the robot's automatic error recovery answers within a few
#: seconds. A host that accepts TCP but does not speak FCI (a wrong address, FCI not active)
#: would block forever.
CONNECT_TIMEOUT = 10.0


@dataclass(frozen=True)
class TargetDefaults:
    """What the connection expects of a target (docs/hardware.md, "Connecting and timeouts").

    kind: "robot" or "simulator"; state_timeout: no new state for this long [s] ->
    ``connection_lost``; signal_timeout: franky's watchdog, no new torque for this long [s] of
    robot time -> ``robot_error``; max_deadline_misses: the run loop's miss limit per second
    (None: misses are counted and reported, never a stop).
    """

    kind: str
    state_timeout: float
    signal_timeout: float
    max_deadline_misses: int | None


#: A real arm sends a state every 1 ms over a direct link: 20 missing states mean the link or
#: the robot is down (the robot stops itself when our commands stop: libfranka's
#: communication-constraints reflex). A torque stream silent for 50 cycles means our loop hangs:
#: franky ends the motion. 50 missed deadlines in 1 s (5 % of the cycles) mean the controller or
#: the machine cannot keep the 1 kHz loop.
ROBOT = TargetDefaults("robot", state_timeout=0.02, signal_timeout=0.05, max_deadline_misses=50)
#: franky-sim, a Python MuJoCo server on a loopback address, stalls when the machine is busy:
#: with two busy loops on 2 cores its states came up to 0.6 s apart while it stayed alive, and
#: our loop skipped robot cycles up to 164 times a second. libfranka itself gives up after 1 s without
#: a state; 0.9 s keeps the loop's clearer message for a dead server. Our own process, starved
#: in turn, sent no torque for up to tens of ms of robot time: franky's watchdog waits 0.5 s.
#: Nothing physical is at risk, so deadline misses are reported, not a stop.
SIMULATOR = TargetDefaults("simulator", state_timeout=0.9, signal_timeout=0.5, max_deadline_misses=None)
CONNECT_POLL = 0.02  # [s] how often a waiting connect checks for an interrupt


@dataclass(frozen=True)
class FrankaConfig:
    """Connection and torque-control settings.

    realtime: ``"enforce"`` (libfranka refuses to run without a PREEMPT_RT kernel, the safe
    default on a real arm) or ``"ignore"`` (runs on any kernel: franky-sim, development);
    signal_timeout: franky's watchdog [s] of robot time without a new torque; None: per target,
    :func:`target_defaults`; ``math.inf`` disables it (do not, on a real arm);
    state_timeout: no new robot state for this long [s] of wall time -> ``connection_lost``;
    None: per target, :func:`target_defaults`;
    connect_timeout: give up connecting after this long [s] -> ``connect_timeout``;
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
    signal_timeout: float | None = None
    state_timeout: float | None = None
    connect_timeout: float = CONNECT_TIMEOUT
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
        # signal_timeout counts robot time, state_timeout wall time: when states stop, the
        # watchdog stops too, so neither bounds the other.
        for name, may_be_inf in (("state_timeout", False), ("signal_timeout", True)):
            value = getattr(self, name)
            if value is not None and not (value > 0 and (math.isfinite(value) or may_be_inf)):
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
        if not (math.isfinite(self.connect_timeout) and self.connect_timeout > 0):
            raise ValueError(f"connect_timeout must be a positive number of seconds, got {self.connect_timeout!r}")


def is_loopback(hostname: str) -> bool:
    """True for ``localhost`` and loopback IP literals (127.0.0.0/8, ::1): a simulator, since no
    robot answers there. Names are not resolved (no DNS lookup before a connect)."""
    if hostname.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(hostname.strip()).is_loopback
    except ValueError:
        return False


def target_defaults(hostname: str) -> TargetDefaults:
    """:data:`SIMULATOR` for a loopback address (:func:`is_loopback`), else :data:`ROBOT`."""
    return SIMULATOR if is_loopback(hostname) else ROBOT


class _Abandonable:
    """``fn()`` in a daemon thread that the caller may stop waiting for.

    :meth:`wait` returns "done", "timeout" or "interrupted"; after the last two the thread is
    abandoned, and a value it returns later is dropped (for a robot: disconnected).
    """

    def __init__(self, fn: Callable[[], object], name: str):
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._abandoned = False
        self._value: object = None
        self._error: BaseException | None = None
        threading.Thread(target=self._run, args=(fn,), name=name, daemon=True).start()

    def _run(self, fn) -> None:
        try:
            value, error = fn(), None
        except BaseException as exc:  # handed to the waiting thread
            value, error = None, exc
        with self._lock:
            if not self._abandoned:
                self._value, self._error = value, error
            self._done.set()
        del value  # if abandoned, this was the last reference

    def wait(self, timeout: float, interrupted: Callable[[], object] | None) -> str:
        """Wait up to ``timeout`` [s], polling ``interrupted()`` every :data:`CONNECT_POLL`."""
        deadline = time.monotonic() + timeout
        while not self._done.wait(max(0.0, min(CONNECT_POLL, deadline - time.monotonic()))):
            if interrupted is not None and interrupted():
                return self._abandon("interrupted")
            if time.monotonic() >= deadline:
                return self._abandon("timeout")
        return "done"

    def _abandon(self, why: str) -> str:
        with self._lock:
            if self._done.is_set():
                return "done"
            self._abandoned = True
        return why

    def result(self) -> object:
        if self._error is not None:
            raise self._error
        return self._value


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
    target: :func:`target_defaults` for ``hostname``; state_timeout, signal_timeout: the
    limits in force [s] (the config's, or the target's).
    """

    rate = 1000.0
    nq = 7
    realtime = True
    has_wrench = True
    has_tau_ext = True

    def __init__(self, hostname: str, config: FrankaConfig | None = None):
        self.hostname = hostname
        self.config = config or FrankaConfig()
        timeout = self.config.state_timeout
        self.target = target_defaults(hostname)
        self.state_timeout = self.target.state_timeout if timeout is None else timeout
        watchdog = self.config.signal_timeout
        self.signal_timeout = self.target.signal_timeout if watchdog is None else watchdog
        self.max_deadline_misses = self.target.max_deadline_misses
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

    def connect(self, interrupted: Callable[[], object] | None = None) -> None:
        """Connect within ``config.connect_timeout`` (kind ``connect_timeout`` when it passes,
        ``connect_failed`` on an error); return early, unconnected, once ``interrupted()`` is
        true."""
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
        limit = self.config.connect_timeout
        attempt = _Abandonable(lambda: self._open(franky), name=f"franky-connect-{self.hostname}")
        outcome = attempt.wait(limit, interrupted)
        if outcome == "interrupted":
            return
        if outcome == "timeout":
            raise BackendError(
                "connect_timeout",
                f"no answer from a Franka at {self.hostname} within the connect timeout of {limit:g} s "
                "(wrong address, FCI not active in Desk, or not a robot); --connect-timeout raises the limit",
            )
        self._robot = attempt.result()
        self._lost = False
        self._last_seq = -1

    def _open(self, franky):
        """Connect and clear reported errors (blocking; runs in the connect thread)."""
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
        return robot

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
        timeout = self.state_timeout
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
                        f"from {self.hostname} (state timeout {1e3 * timeout:.0f} ms); network or "
                        "robot down",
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
            signal_timeout=None if math.isinf(self.signal_timeout) else self.signal_timeout,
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
        cfg["state_timeout"] = self.state_timeout
        cfg["signal_timeout"] = None if math.isinf(self.signal_timeout) else self.signal_timeout  # None: off
        return {"backend": "franka", "hostname": self.hostname, "rate": self.rate, "config": cfg,
                "target": self.target.kind}


def open_backend(profile, target, stack) -> FrankaBackend:
    """The registry's entry (:mod:`vmdsl.hardware.registry`): a :class:`FrankaBackend` at
    ``target.address``, configured with the profile's collision reflex thresholds; with
    ``target.simulate`` a franky-sim server started here at ``target.q0`` (default the
    profile's start pose) and entered into ``stack``, real-time checks off."""
    realtime = target.realtime
    address = target.address
    if target.simulate:
        from vmdsl.hardware.simserver import SimServer

        server = stack.enter_context(SimServer(address, q0=profile.q_start if target.q0 is None else target.q0))
        address, realtime = server.hostname, "ignore"
    timeouts = {"connect_timeout": target.connect_timeout} if target.connect_timeout is not None else {}
    reflex = {k: v for k, v in (("torque_threshold", profile.reflex_torque),
                                ("force_threshold", profile.reflex_force)) if v is not None}
    return FrankaBackend(address, FrankaConfig(realtime=realtime, state_timeout=target.state_timeout, **timeouts,
                                               **reflex))
