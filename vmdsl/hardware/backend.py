"""The seam between a controller, a robot backend and the run loop.

Two small contracts live here:

- :class:`Controller` is what the compiled mechanism offers the run loop: a fresh context for
  all mutable state, a torque for each state, the potential energy stored in the mechanism, and
  the RunLog columns it fills. Torques are computed from ``q`` and ``dq`` only; gravity is left
  to the robot (the FR3 compensates it itself).
- :class:`Backend` is what a robot (or a simulator posing as one) offers the run loop: connect,
  read the state once per control cycle, switch to torque control, publish torques, stop
  safely, close. :class:`vmdsl.hardware.franka.FrankaBackend` implements it through franky;
  :class:`vmdsl.sim.backend.MujocoBackend` steps the MuJoCo plant in
  :meth:`Backend.write_torque` (``realtime = False``).

Backends report failures as :class:`BackendError` with a ``kind`` the run loop turns into a
stop reason (see ``docs/hardware.md``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from vmdsl.robots import RobotProfile

#: BackendError kinds, each mapped to a stop reason of the same name by the run loop.
ERROR_KINDS = ("connect_failed", "connect_timeout", "connection_lost", "robot_error")


class BackendError(Exception):
    """A robot backend failed. ``kind`` is one of :data:`ERROR_KINDS`; the message is one line
    that says what happened and, where it helps, what to do."""

    def __init__(self, kind: str, message: str):
        if kind not in ERROR_KINDS:
            raise ValueError(f"unknown BackendError kind {kind!r}; use one of {ERROR_KINDS}")
        super().__init__(message)
        self.kind = kind
        self.message = message


@runtime_checkable
class Controller(Protocol):
    """What the run loop needs from a compiled mechanism.

    All mutable controller state lives in the context returned by :meth:`new_context`, so a
    fresh context is a fresh controller: the loop probes the first torque on a throwaway
    context and runs on another one.
    """

    profile: RobotProfile

    def new_context(self, q0: np.ndarray) -> object:
        """A fresh context for a run starting at joint positions ``q0`` [rad]."""
        ...

    def step(self, ctx: object, t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Joint torques [N*m], shape (nq,), gravity excluded, for time ``t`` [s] since the
        start of the run, joint positions ``q`` [rad] and velocities ``dq`` [rad/s]. May
        update ``ctx`` (switching, integrators). ``q`` and ``dq`` must not be kept: the
        backend may reuse them."""
        ...

    def stored_energy(self, ctx: object) -> float:
        """Potential energy stored in the mechanism now [J] (springs, ...), not counting the
        robot's own kinetic energy. Must not change ``ctx``."""
        ...

    def log_groups(self) -> dict[str, int]:
        """Extra RunLog column groups (name -> width) the controller fills every tick, named
        by the RunLog convention (``point/<name>``, ``element/<name>/<quantity>``, ``mode``,
        ``energy/<name>``). Must not use the loop's own names (``t``, ``q``, ``dq``, ``tau``,
        ``wrench``, ``tau_ext``, ``loop/*``, ``safety/*``)."""
        ...

    def write_log(self, ctx: object, row: np.ndarray, slices: dict[str, slice]) -> None:
        """Fill the controller's groups of one RunLog ``row`` in place
        (``row[slices[name]] = value``); called once per tick after the torque was sent."""
        ...


@dataclass(slots=True)
class RobotState:
    """One measured robot state.

    t: robot clock [s] (monotonic, backend-defined origin); seq: counter that changes with
    every new measurement (a repeated seq means the same measurement was read twice);
    q [rad], dq [rad/s]: joint positions and velocities, shape (nq,);
    tau_ext: estimated external joint torques [N*m], or None if the backend has none;
    wrench_ext: estimated external wrench on the end effector, base axes, fx fy fz [N]
    tx ty tz [N*m], force the robot applies to the environment positive, or None.

    The arrays belong to the backend and are only valid until the next ``read_state``.
    """

    t: float
    seq: int
    q: np.ndarray
    dq: np.ndarray
    tau_ext: np.ndarray | None = None
    wrench_ext: np.ndarray | None = None


class Backend(ABC):
    """A robot the run loop can drive with joint torques.

    Lifecycle: ``connect(interrupted)`` -> ``read_state()`` (any number of times) ->
    ``start_torque_control()`` -> per cycle ``read_state()`` + ``write_torque(tau)`` ->
    ``stop()`` -> ``close()``. ``stop()`` and ``close()`` are idempotent and never raise, so
    they can be called from any failure path; all other methods raise :class:`BackendError`.

    Class attributes a backend sets:
    rate: control rate [Hz]; nq: number of joints; realtime: True if ``read_state`` paces
    the loop on a wall clock (a real robot), False for a simulation that advances only when
    a torque is written; has_wrench / has_tau_ext: whether states carry ``wrench_ext`` /
    ``tau_ext``; max_deadline_misses: the run loop's limit of deadline misses per second for
    this target (None: never stop for them, as for a simulator that is not real time).

    A new robot interface is a module defining ``open_backend(profile, target, stack)`` that
    returns one of these, named by the robot profile (:mod:`vmdsl.hardware.registry`).
    """

    rate: float = 1000.0
    nq: int = 7
    realtime: bool = True
    has_wrench: bool = False
    has_tau_ext: bool = False
    max_deadline_misses: int | None = 50

    @property
    @abstractmethod
    def connected(self) -> bool:
        """True between a successful ``connect()`` and ``close()``."""

    @abstractmethod
    def connect(self, interrupted: Callable[[], object] | None = None) -> None:
        """Open the connection to the robot (kind ``connect_failed`` on failure,
        ``connect_timeout`` when the robot does not answer in time). A connect that can block
        polls ``interrupted()`` while it waits and returns early, unconnected, once it is true
        (the run loop passes "a stop signal arrived")."""

    @abstractmethod
    def read_state(self) -> RobotState:
        """The next robot state. Real-time backends block until a measurement newer than the
        previous one arrives (at most about one control period) and raise ``connection_lost``
        if none arrives in time; simulated backends return the current state at once."""

    @abstractmethod
    def start_torque_control(self) -> None:
        """Switch the robot to joint torque control, commanding zero torque until the first
        ``write_torque``."""

    @abstractmethod
    def write_torque(self, tau: np.ndarray) -> None:
        """Publish joint torques [N*m] (gravity excluded) for the next control cycle. Raises
        ``robot_error`` if the robot left torque control (reflex, watchdog) and
        ``connection_lost`` on a network failure. ``tau`` may be reused by the caller."""

    @abstractmethod
    def stop(self) -> None:
        """Command zero torque and end the motion, leaving the robot at rest. Idempotent,
        never raises, safe to call before ``connect()`` or after a failure."""

    @abstractmethod
    def close(self) -> None:
        """Stop (if needed) and release the connection. Idempotent, never raises."""

    def describe(self) -> dict:
        """A JSON-able description for the run log's metadata."""
        return {"backend": type(self).__name__, "rate": self.rate, "nq": self.nq}
