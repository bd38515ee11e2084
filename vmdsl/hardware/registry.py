"""Backends by robot profile: the profile's ``[control] backend`` names the module that drives
the robot, so a new robot interface is one module plus a profile entry.

    [control]
    backend = "franka"           # a name of BACKENDS, or a module path: "mypkg.ur_rtde"
    gravity_compensated = false  # the robot does not add gravity: a wrapper adds it

A backend module defines ``open_backend(profile, target, stack) -> Backend``: ``profile`` the
:class:`~vmdsl.robots.RobotProfile`, ``target`` a :class:`Target` (where to connect, what to
start), ``stack`` an :class:`contextlib.ExitStack` it may enter helpers into (a simulator
server) that live until the run ends. :func:`open_backend` looks the module up, opens the
backend and, where the profile says the robot does not compensate gravity, wraps it in
:class:`GravityCompensated` so that controllers keep commanding torques without gravity.
"""

from __future__ import annotations

import difflib
import importlib
from contextlib import ExitStack
from dataclasses import dataclass
from typing import Callable

import numpy as np

from vmdsl.exitcodes import UserError
from vmdsl.hardware.backend import Backend, RobotState
from vmdsl.robots import RobotProfile

#: Bundled backends: name -> module defining ``open_backend``.
BACKENDS: dict[str, str] = {
    "franka": "vmdsl.hardware.franka",  # FR3 / Panda through franky (or a franky-sim server)
    "mujoco": "vmdsl.sim.backend",  # the MuJoCo plant of a scene, stepped in write_torque
}


@dataclass(frozen=True)
class Target:
    """Where a run's backend connects and what it starts.

    address: the robot's host name or IP (None: the backend's own default, e.g. a simulator
    started here); simulate: start a local simulator speaking the robot's protocol;
    realtime: ``enforce`` | ``ignore`` (a real-time kernel); connect_timeout, state_timeout
    [s]: None keeps the backend's defaults; q0: start joint positions [rad] of a simulator
    (None: the backend's choice); scene: the scene a simulated plant is built from (name or
    path, None: ``rock_chop``); seed: its sensor noise seed."""

    address: str | None = None
    simulate: bool = False
    realtime: str = "enforce"
    connect_timeout: float | None = None
    state_timeout: float | None = None
    q0: np.ndarray | None = None
    scene: object = None
    seed: int = 0


Opener = Callable[[RobotProfile, Target, ExitStack], Backend]


def backend_name(profile: RobotProfile, override: str | None = None) -> str:
    """The backend a run of ``profile`` uses: ``override`` if given, else the profile's; a
    :class:`UserError` when neither names one."""
    name = override or profile.backend
    if name is None:
        raise UserError(f"{profile.source or profile.name}: the robot profile names no backend ([control] backend)",
                        f"give --backend NAME ({', '.join(BACKENDS)}, or a module path), or add "
                        "`backend = \"...\"` to the profile's [control] table")
    return name


def find_opener(name: str, where: str = "backend") -> Opener:
    """The ``open_backend`` function of backend ``name`` (a :data:`BACKENDS` name or a module
    path); a :class:`UserError` naming what exists when there is none."""
    module_name = BACKENDS.get(name, name)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and not module_name.startswith(exc.name):
            raise  # the backend module exists but needs something missing: its own error
        close = difflib.get_close_matches(name, list(BACKENDS), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise UserError(f"{where} {name!r}: no such backend (no module {module_name!r})",
                        f"{hint}bundled backends: {', '.join(BACKENDS)}; or give the module path of one "
                        "that defines open_backend(profile, target, stack)") from None
    opener = getattr(module, "open_backend", None)
    if not callable(opener):
        raise UserError(f"{where} {name!r}: module {module_name!r} defines no open_backend(profile, target, stack)",
                        "a backend module defines open_backend returning a vmdsl.hardware.Backend")
    return opener


def backend_opener(profile: RobotProfile, name: str | None = None) -> Opener:
    """The ``open_backend`` of the backend driving ``profile``'s robot (:func:`backend_name`);
    a :class:`UserError` naming the profile (or ``--backend``) when there is none."""
    where = f"{profile.source or profile.name}: backend" if name is None else "--backend"
    return find_opener(backend_name(profile, name), where)


def open_backend(profile: RobotProfile, target: Target, stack: ExitStack, *, name: str | None = None) -> Backend:
    """The backend driving ``profile``'s robot (:func:`backend_name`), gravity-compensated by
    :class:`GravityCompensated` when the profile says the robot does not do it."""
    chosen = backend_name(profile, name)
    backend = backend_opener(profile, name)(profile, target, stack)
    if not isinstance(backend, Backend):
        raise UserError(f"backend {chosen!r} returned {type(backend).__name__}, not a vmdsl.hardware.Backend",
                        "open_backend must return an object implementing vmdsl.hardware.backend.Backend")
    return backend if profile.gravity_compensated else GravityCompensated(backend, profile)


class GravityCompensated(Backend):
    """A backend whose robot does not compensate gravity, made to look like one that does:
    each ``write_torque(tau)`` sends ``tau + g(q)``, the gravity torque [N*m] of the profile's
    pinocchio model at the joint positions of the last ``read_state``. Everything else is the
    wrapped backend's (``inner``). The loop's torque limits apply to ``tau`` (the controller's
    command), as on a robot that adds gravity itself."""

    def __init__(self, inner: Backend, profile: RobotProfile):
        import pinocchio as pin

        self.inner = inner
        self.rate, self.nq, self.realtime = inner.rate, inner.nq, inner.realtime
        self.has_wrench, self.has_tau_ext = inner.has_wrench, inner.has_tau_ext
        self._model = profile.pin_model()
        self._data = self._model.createData()
        self._gravity = pin.computeGeneralizedGravity
        self._q = np.asarray(profile.q_start, dtype=float).copy()
        self._out = np.zeros(inner.nq)

    def __getattr__(self, name):  # target, state_timeout, ...: the wrapped backend's
        return getattr(self.inner, name)

    @property
    def connected(self) -> bool:
        return self.inner.connected

    def connect(self, interrupted=None) -> None:
        self.inner.connect(interrupted)

    def read_state(self) -> RobotState:
        state = self.inner.read_state()
        self._q[:] = state.q
        return state

    def start_torque_control(self) -> None:
        self.inner.start_torque_control()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """The gravity torque [N*m] at joint positions ``q`` [rad]."""
        return self._gravity(self._model, self._data, np.asarray(q, dtype=float))

    def write_torque(self, tau: np.ndarray) -> None:
        np.add(tau, self.gravity(self._q), out=self._out)
        self.inner.write_torque(self._out)

    def stop(self) -> None:
        self.inner.stop()

    def close(self) -> None:
        self.inner.close()

    def describe(self) -> dict:
        return {**self.inner.describe(), "gravity": "added by vmdsl (profile: gravity_compensated = false)"}
