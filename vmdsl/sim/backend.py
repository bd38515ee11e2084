"""The MuJoCo plant as a robot backend: the run loop of `vmdsl run` (:func:`vmdsl.hardware.run`)
drives it as it drives a Franka arm, and the physics advances one control period in each
:meth:`MujocoBackend.write_torque` (``realtime = False``: the loop never waits for a clock).

    with ExitStack() as stack:
        backend = open_backend(profile, Target(scene="rock_chop", seed=0), stack)
        run(mech, backend, 20.0, "runs/rock_chop-mujoco")

The registry (:mod:`vmdsl.hardware.registry`) knows it as ``mujoco``.
"""

from __future__ import annotations

import numpy as np

from vmdsl.hardware.backend import Backend, BackendError, RobotState
from vmdsl.sim.plant import Plant, PlantFault


class MujocoBackend(Backend):
    """A :class:`~vmdsl.sim.plant.Plant` behind the :class:`~vmdsl.hardware.backend.Backend`
    contract.

    plant: the plant (its profile's limits clip and rate-limit the torque again, as the arm's
    own torque interface would: a no-op for the loop's already limited command); q0: joint
    positions [rad] ``connect`` resets the plant to (None: the plant's automatic start pose).
    States carry the plant's wrist sensor as ``wrench_ext``, negated to the contract's sign (the
    wrench the robot applies to the environment); it is a force/torque sensor under the knife,
    not the Franka's estimate from joint torques, so it also feels the tool's inertia.
    A plant fault (a reflex, a joint beyond its range) ends the run as ``robot_error``."""

    realtime = False
    has_wrench = True
    has_tau_ext = False
    max_deadline_misses = None  # simulated time: a slow tick skips no cycle

    def __init__(self, plant: Plant, q0: np.ndarray | None = None):
        self.plant = plant
        self.rate = 1.0 / plant.dt
        self.nq = plant.nq
        self._q0 = None if q0 is None else np.asarray(q0, dtype=float)
        self._connected = False

    @property
    def connected(self) -> bool:
        return self._connected

    def connect(self, interrupted=None) -> None:
        self.plant.reset(self._q0)
        self._connected = True

    def read_state(self) -> RobotState:
        plant = self.plant
        return RobotState(plant.time, plant.tick, plant.q, plant.dq, wrench_ext=-plant.wrench)

    def start_torque_control(self) -> None:
        pass  # the plant holds zero torque after reset

    def write_torque(self, tau: np.ndarray) -> None:
        try:
            self.plant.step(tau)
        except PlantFault as fault:
            raise BackendError("robot_error", f"the simulated arm stopped ({fault.reason}): {fault}") from None

    def stop(self) -> None:
        pass  # nothing moves between writes

    def close(self) -> None:
        self._connected = False

    def describe(self) -> dict:
        return {"backend": "mujoco", "scene": self.plant.spec.name, "rate": self.rate, "nq": self.nq,
                "seed": self.plant.seed}


def open_backend(profile, target, stack) -> MujocoBackend:
    """The registry's entry: the plant of ``target.scene`` (a scene, a scene name or path;
    None: ``rock_chop``) for ``profile``'s robot, noise ``target.seed``, started at
    ``target.q0`` (None: the scene's start pose)."""
    from vmdsl.sim.model import model_spec
    from vmdsl.sim.scene import Scene, load_scene

    scene = target.scene if isinstance(target.scene, Scene) else load_scene(
        target.scene or "rock_chop", {"robot": str(profile.source or profile.name)})
    return MujocoBackend(Plant(model_spec(scene), seed=target.seed), target.q0)
