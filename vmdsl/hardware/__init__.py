"""Run a controller on a real robot (or a simulator speaking its protocol) at its control rate.

- :mod:`vmdsl.hardware.backend`: the :class:`Controller` protocol the compiled mechanism
  satisfies, the :class:`Backend` interface a robot implements, :class:`RobotState`,
  :class:`BackendError`.
- :mod:`vmdsl.hardware.franka`: :class:`FrankaBackend` (FR3/Panda through franky).
- :mod:`vmdsl.hardware.loop`: :func:`run`, the 1 kHz loop with its safety checks, returning a
  :class:`RunResult` (status, reason, exit code, :class:`LoopStats`).
- :mod:`vmdsl.hardware.simserver`: :class:`SimServer`, a headless franky-sim server for tests
  and demos (imported on first use).

Importing this package needs neither franky nor franky-sim; they are imported when a backend
connects or a server starts.
"""

from vmdsl.hardware.backend import Backend, BackendError, Controller, RobotState
from vmdsl.hardware.franka import FrankaBackend, FrankaConfig
from vmdsl.hardware.loop import REASONS, Limits, LoopStats, RunResult, StopReason, run

__all__ = [
    "Backend",
    "BackendError",
    "Controller",
    "FrankaBackend",
    "FrankaConfig",
    "Limits",
    "LoopStats",
    "REASONS",
    "RobotState",
    "RunResult",
    "SimServer",
    "SimServerError",
    "StopReason",
    "run",
]


def __getattr__(name: str):
    # Lazy, so `python -m vmdsl.hardware.simserver` does not import itself twice.
    if name in ("SimServer", "SimServerError"):
        from vmdsl.hardware import simserver

        return getattr(simserver, name)
    raise AttributeError(f"module 'vmdsl.hardware' has no attribute {name!r}")
