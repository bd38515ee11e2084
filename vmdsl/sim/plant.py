"""The simulated plant: an FR3 (or any profile) with the knife on its flange, a cutting board
and a wrist force/torque sensor, stepped in MuJoCo at the robot's control rate.

Semantics, matching the real arm's torque interface:

- ``step(tau_user)`` takes the *user* torque [N*m] (gravity excluded), clips it to ``tau_max``,
  limits its rate to ``dtau_max`` [N*m/s] relative to the previously applied torque, holds it
  for one control period and advances the physics by that period: the robot's control period
  (1 ms for a Franka, 8 ms for a UR5 at 125 Hz), as many MuJoCo steps of ``physics.timestep``
  as fit in it, the torque held through them.
- Gravity of the robot's links is compensated inside MuJoCo (``body.gravcomp = 1``): exact for
  the modelled masses, applied at the joints (so the wrist sensor still feels the knife's
  weight), outside the user torque limits, and free of per-tick Python work. The real arm does
  the same with its model plus the configured end-effector load. The tool (knife, adapter,
  sensor) is compensated only with the scene's ``tool.gravity_compensated`` (the rock-chop
  scenes leave its ~5 N weight acting, as an arm without that load configured does).
- The wrist sensor outputs a sample every ``1 / sensor.rate`` s and holds it in between. With
  ``sensor.filter = "mean"`` (default) a sample is the mean of the wrench over the physics
  steps of its window, as the anti-aliasing decimation of a real F/T sensor delivers it;
  ``"sample"`` takes the last physics step only.

    plant = Plant(model_spec(load_scene("rock_chop")), seed=0)   # or Plant(scene)
    plant.reset()                      # automatic start pose
    while plant.time < 5.0:
        plant.step(controller(plant.q, plant.dq))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from vmdsl._kernel import accumulate as _accumulate
from vmdsl.geometry import Shape
from vmdsl.safety import Guard, Limits
from vmdsl.sim.mjcf import BOARD_GEOM, CONTACT_DIM, build_spec, set_friction_width
from vmdsl.sim.model import EDGE_GEOM, KNIFE_BODY, SENSOR_BODY, ModelSpec, as_model
from vmdsl.sim.reflex import Reflex
from vmdsl.sim.scene import check_rates
from vmdsl.sim.schema import SceneError
from vmdsl.sim.sensor import WristSensor, cross
from vmdsl.sim.sites import BladeContact, SiteQueries

__all__ = ["BladeContact", "Plant", "PlantFault", "PlantState"]


class PlantFault(Exception):
    """The simulation left the robot's safe envelope, like a reflex on the real arm.

    reason: ``non_finite`` | ``bad_command`` | ``joint_position_limit`` |
    ``joint_velocity_limit`` | ``reflex`` (the arm's collision reflex: an external joint
    torque or end-effector force component beyond the profile's ``[reflex]`` threshold);
    time: simulated time [s]; joint: joint name (or, for a force reflex, the axis such as
    ``"force z"``) or None; value, threshold: what tripped a reflex and its limit [N*m or N].
    """

    def __init__(self, reason: str, message: str, time: float, joint: str | None = None,
                 value: float | None = None, threshold: float | None = None):
        super().__init__(message)
        self.reason = reason
        self.message = message
        self.time = time
        self.joint = joint
        self.value = value
        self.threshold = threshold


@dataclass
class PlantState:
    """Everything needed to restart a plant exactly (MuJoCo integration state, torque rate
    limiter, sensor hold and window sum, sensor noise generator)."""

    mj_state: np.ndarray
    tick: int
    applied: np.ndarray
    wrench: np.ndarray
    wrench_fresh: bool
    rng_state: dict
    noise: np.ndarray
    noise_next: int
    window_sum: np.ndarray | None = None
    window_steps: int = 0
    food: object | None = None  # the food's cracks (FoodState.snapshot), with a cutting model


class Plant(SiteQueries):
    """A plant compiled into MuJoCo and stepped at the control rate.

    model: a :class:`~vmdsl.sim.model.ModelSpec` (or a scene, made into one); seed: seeds the
    sensor noise; check_faults: run :meth:`check` (and the reflex) after every :meth:`step`
    (raising :class:`PlantFault`); control_period: the control period [s] one :meth:`step`
    advances (the controller's, e.g. ``mech.control_period``; None: the scene's
    ``physics.control_period``, by default the robot profile's); it must be a whole number of
    physics steps and of sensor periods (else a :class:`SceneError`).

    Attributes: ``spec`` (the model specification), ``model``, ``data`` (MuJoCo), ``dt``
    control period [s], ``nq`` joints, ``sensor`` (the :class:`~vmdsl.sim.sensor.WristSensor`),
    ``food`` (the :class:`~vmdsl.food.FoodState` the knife cuts when the spec has food, else
    None; docs/food.md, "Coupling to the plant").
    """

    def __init__(self, model, seed: int = 0, *, check_faults: bool = True, control_period: float | None = None):
        spec = self.spec = _at_period(as_model(model), control_period)
        self.profile = spec.profile
        self.mjspec = build_spec(spec)
        try:
            self.model = self.mjspec.compile()
        except Exception as exc:
            raise SceneError(f"MuJoCo cannot compile scene {spec.name!r}: {exc}") from None
        set_friction_width(self.model, self.profile)
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        self.nq = self.profile.nq
        if m.nq != self.nq or m.nv != self.nq or m.nu != self.nq:
            raise SceneError(f"expected {self.nq} joints in the MuJoCo model, got {m.nq}")
        self.dt = spec.physics.control_period
        self._substeps = spec.physics.substeps
        self.seed = seed
        self.check_faults = check_faults

        def oid(kind, name):
            return mujoco.mj_name2id(m, kind, name)

        self._site = {n: oid(mujoco.mjtObj.mjOBJ_SITE, n) for n in spec.sites}
        self._site_wrist = self._site["wrist"]
        self._k_site = self._site.get("knife_frame", self._site["flange"])
        # the body the wrist sensor measures: the knife, or without one the tool link itself
        self.knife_body = oid(mujoco.mjtObj.mjOBJ_BODY, KNIFE_BODY if spec.bodies else spec.link)
        self._edge_geom = oid(mujoco.mjtObj.mjOBJ_GEOM, EDGE_GEOM)
        self._board_geom = oid(mujoco.mjtObj.mjOBJ_GEOM, BOARD_GEOM)
        #: bodies whose weight the arm does not compensate (tool.gravity_compensated false):
        #: the arm's estimator sees it as an external load
        self._unknown_load = () if spec.tool_gravity_compensated else tuple(
            oid(mujoco.mjtObj.mjOBJ_BODY, b) for b in (KNIFE_BODY, SENSOR_BODY) if b in spec.tool_bodies)
        if spec.has_contact:
            adr = int(m.sensor_adr[oid(mujoco.mjtObj.mjOBJ_SENSOR, "blade_board")])
            self._contact = d.sensordata[adr:adr + CONTACT_DIM]
        else:  # nothing touches: found = 0 for ever
            self._contact = np.zeros(CONTACT_DIM)
        #: view of the blade-board contact sensor (CONTACT_FIELDS) of the last physics step
        self.contact_sensor = _readonly(self._contact)
        self.reflex = Reflex(m, d, self.profile, spec.reflex, self.knife_body, self._k_site, self._contact,
                             self._unknown_load)

        # the arm's own torque interface and limits: the one safety policy (vmdsl.safety), no margin
        guard = self.guard = Guard(Limits.exact(self.profile), self.dt)
        # its checks in C, called directly (the hot path)
        self._limit, self._state_out = guard.bounds.limit, guard.bounds.state
        self._ctrl, self._qpos, self._qvel = d.ctrl, d.qpos, d.qvel
        self._xfrc_set = False
        self._vel6 = np.zeros(6)
        self.sensor = WristSensor(m, d, spec.sensor, int(round(1.0 / (spec.sensor.rate * self.dt))),
                                  self.knife_body, seed)
        self._sample_every = self.sensor.sample_every
        # the sensor's window (arrays updated in place) and filter, for the per-step sum
        self._mean, self._window_sum, self._ft = self.sensor.mean, self.sensor.window_sum, self.sensor.ft
        self._reflex_on = self.reflex.on
        self._tick = 0
        self._kin_tick = -1
        self._fault: PlantFault | None = None
        self.food = None
        if spec.food is not None:
            self._food_setup(spec.food)

        self.q = _readonly(d.qpos)
        self.dq = _readonly(d.qvel)
        self.applied_torque = _readonly(d.ctrl)
        self.wrench = _readonly(self.sensor.wrench)
        self.reset()

    # --- state ----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time since reset [s] (ticks times the control period, exact)."""
        return self._tick * self.dt

    @property
    def tick(self) -> int:
        """Control periods since reset."""
        return self._tick

    @property
    def wrench_fresh(self) -> bool:
        """True on the ticks a new sensor sample came out (and after :meth:`reset`)."""
        return self.sensor.fresh

    @property
    def sample_period(self) -> float:
        """Wrist sensor sample period [s]."""
        return self._sample_every * self.dt

    def reset(self, q0=None, dq0=None) -> None:
        """Restart at joint positions ``q0`` [rad] (default: :func:`~vmdsl.sim.startpose.start_pose`)
        and velocities ``dq0`` [rad/s] (default 0); time 0, applied torque 0, noise re-seeded,
        sensor tared (``tare = "reset"``) and sampled."""
        if q0 is None:
            from vmdsl.sim.startpose import start_pose

            q0 = start_pose(self.spec)
        q0 = np.asarray(q0, dtype=float)
        dq0 = np.zeros(self.nq) if dq0 is None else np.asarray(dq0, dtype=float)
        if q0.shape != (self.nq,) or dq0.shape != (self.nq,):
            raise ValueError(f"reset needs q0 and dq0 of shape ({self.nq},)")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.qvel[:] = dq0
        self.data.ctrl[:] = 0.0
        self._tick = 0
        self._fault = None
        mujoco.mj_forward(self.model, self.data)
        self._kin_tick = 0
        if self.food is not None:  # uncut food
            self.food = self._new_food()
        self.sensor.reset()  # the state at reset (mj_forward evaluated the sensor)
        self.check()

    def get_state(self) -> PlantState:
        """A copy of the complete state (for replay or Poincare perturbations)."""
        size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        buf = np.zeros(size)
        mujoco.mj_getState(self.model, self.data, buf, mujoco.mjtState.mjSTATE_INTEGRATION)
        wrench, fresh, rng, noise, noise_next, window, steps = self.sensor.get_state()
        return PlantState(buf, self._tick, self.data.ctrl.copy(), wrench, fresh, rng, noise, noise_next, window, steps,
                          None if self.food is None else self.food.snapshot())

    def set_state(self, state: PlantState) -> None:
        """Restore a state from :meth:`get_state` (of a plant of the same model)."""
        mujoco.mj_setState(self.model, self.data, state.mj_state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self._tick = state.tick
        self.data.ctrl[:] = state.applied
        self.sensor.set_state(state.wrench, state.wrench_fresh, state.rng_state, state.noise, state.noise_next,
                              state.window_sum, state.window_steps)
        self._fault = None
        if self.food is not None and state.food is not None:
            self.food.restore(state.food)
        mujoco.mj_forward(self.model, self.data)
        self._kin_tick = self._tick

    # --- food -----------------------------------------------------------------------------
    def _food_setup(self, food) -> None:
        """The cutting model's fixed data: the edge in the knife body's frame relative to its
        centre of mass (so the food's torque is about the point ``xfrc_applied`` takes it at)."""
        self._food_spec = food
        self._food_edge = np.ascontiguousarray(food.edge - self.model.body_ipos[self.knife_body])
        self._food_twist = np.zeros(6)
        self._food_dt = float(self.model.opt.timestep)
        self._knife_xfrc = self.data.xfrc_applied[self.knife_body]  # view
        self._user_xfrc = np.zeros(6)
        self._food_coupling = "c"
        self.food = self._new_food()

    @property
    def food_coupling(self) -> str | None:
        """How the food is stepped with the physics: ``"c"`` (default: each physics step in one C
        call, :meth:`~vmdsl.food.FoodState.plant_steps`), ``"python"`` (the reference path,
        :meth:`_food_step`: the same steps through MuJoCo's Python bindings; also what a
        ``kernel="python"`` food or a mujoco package without addresses gets); None without
        food. Settable between steps."""
        if self.food is None:
            return None
        return "c" if self._food_c else "python"

    @food_coupling.setter
    def food_coupling(self, how: str) -> None:
        if how not in ("c", "python"):
            raise ValueError(f"food_coupling = {how!r}: must be 'c' or 'python'")
        if self.food is None:
            raise ValueError("food_coupling: the plant has no food")
        self._food_coupling = how
        self._food_c = self._couple(self.food)

    def _new_food(self):
        food = self._food_spec.placed.state(edge_local=self._food_edge)
        self._food_c = self._couple(food)
        return food

    def _couple(self, food) -> bool:
        """Whether ``food`` steps in C with this plant (binding it once, if it can)."""
        return self._food_coupling == "c" and food.couple(self.model, self.data, self.knife_body, self._user_xfrc,
                                                          self._window_sum, self._ft, self._mean)

    def _food_step(self) -> None:
        """One physics step with the food, in Python (docs/food.md, "Coupling to the plant"):
        the position and velocity stage at the state about to be stepped (``mj_step1``), the
        food's wrench on the knife from the knife body's pose and twist (at its centre of
        mass), applied with the user's wrench during the step (``mj_step2``: the wrist sensor
        feels it). The reference for the C path (:attr:`food_coupling`)."""
        m, d, kb = self.model, self.data, self.knife_body
        mujoco.mj_step1(m, d)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, kb, self._food_twist, 0)
        w = self.food.step_rigid(d.xmat[kb], d.xipos[kb], self._food_twist, self._food_dt)
        np.add(self._user_xfrc, w, out=self._knife_xfrc)
        mujoco.mj_step2(m, d)

    # --- stepping -------------------------------------------------------------------------
    def step(self, tau_user) -> None:
        """Advance one control period with the user torque ``tau_user`` [N*m] (gravity
        excluded). The command is clipped to ``tau_max``, rate-limited to ``dtau_max`` and
        held for the whole period; :attr:`applied_torque` is what was used. Raises
        :class:`PlantFault` (when ``check_faults``) if the step left the safe envelope."""
        if self._fault is not None:
            raise self._fault
        cmd = tau_user if isinstance(tau_user, np.ndarray) and tau_user.dtype == np.float64 \
            else np.ascontiguousarray(tau_user, dtype=float)
        if cmd.shape != (self.nq,):
            raise ValueError(f"step needs {self.nq} joint torques, got shape {cmd.shape}")
        # data.ctrl is the held command (applied_torque views it): clip, then rate-limit, in C
        if self._limit(cmd, self._ctrl) >= 0:
            self._bad_command(cmd.tolist())
        model, data, sensor = self.model, self.data, self.sensor
        if self.food is not None:
            if self._food_c:  # the steps, the food's wrench and the sensor's window sum in C
                self.food.plant_steps(self._substeps)
            else:
                for _ in range(self._substeps):
                    self._food_step()
                    if self._mean:
                        _accumulate(self._window_sum, self._ft)
        elif self._substeps == 1:
            mujoco.mj_step(model, data)
            if self._mean:
                _accumulate(self._window_sum, self._ft)
        else:
            for _ in range(self._substeps):
                mujoco.mj_step(model, data)
                if self._mean:
                    _accumulate(self._window_sum, self._ft)
        sensor.window_steps += self._substeps
        self._tick += 1
        if self._tick % self._sample_every == 0:
            sensor.sample()  # before clearing xfrc_applied: the sensor feels it
        else:
            sensor.fresh = False
        if self._xfrc_set:
            data.xfrc_applied[self.knife_body] = 0.0
            if self.food is not None:
                self._user_xfrc[:] = 0.0
            self._xfrc_set = False
        if self.check_faults:
            self.check()
            if self._reflex_on and self._contact[0] > 0:  # (the tool's weight alone: < 5 N)
                self.check_reflex()

    def check_reflex(self) -> None:
        """Raise a ``reflex`` :class:`PlantFault` when the external load of the last physics
        step exceeds the profile's thresholds (checked only while the blade touches: the tool's
        weight alone is < 5 N)."""
        if self.reflex.on and self._contact[0] > 0:
            tripped = self.reflex.tripped()
            if tripped is not None:
                what, where, value, threshold = tripped
                t = self.time
                self._fault = PlantFault("reflex", f"reflex: external {what} at t = {t:.3f} s (blade on "
                                         f"the board)", t, where, float(value), threshold)
                raise self._fault

    def external_wrench(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the arm's own estimator would see as external load in the last physics step:
        (tau_ext [N*m] per joint, f_ext [N] world force, m_ext [N*m] world moment about the
        knife frame K's origin). The real FR3 estimates these from its joint torque sensors
        against its model with the configured end-effector load (``tau_ext_hat_filtered``,
        ``O_F_ext_hat_K``); here they are J^T f and (p - o_K) x f of MuJoCo's net contact
        force f at its point p, plus, when the tool's weight is not compensated (an arm
        without that load configured), the tool's weight at its centre of mass. Zeros without
        either. Evaluated with the kinematics MuJoCo computed for that step, the state its
        contact sensor saw (the pose 1 ms before :attr:`q`; a helper such as
        :meth:`site_position` called since moves them to the current pose)."""
        tau, wrench = self.reflex.external()
        return tau, np.array(wrench[:3]), np.array(wrench[3:])

    def _bad_command(self, cmd) -> None:
        bad = [n for n, v in zip(self.profile.joint_names, cmd) if not math.isfinite(v)]
        self._fault = PlantFault("bad_command", f"torque command for {', '.join(bad)} is not "
                                 f"finite at t = {self.time:.3f} s", self.time, bad[0])
        raise self._fault

    def check(self) -> None:
        """Raise :class:`PlantFault` if the state is not finite or a joint is beyond its
        position range or velocity limit (the profile's limits, no margin)."""
        if self._fault is not None:
            raise self._fault
        if self._state_out(self._qpos, self._qvel) >= 0:  # NaN too
            self._fault = self._diagnose()
            raise self._fault

    def _diagnose(self) -> PlantFault:
        fault = self._classify()
        if fault.reason in ("non_finite", "joint_velocity_limit"):
            depth = self.blade_contact().penetration if np.isfinite(self._qpos).all() else 0.0
            if depth > 0.002:
                fault.message += (f" (the blade is {1e3 * depth:.0f} mm inside the board: "
                                  f"start above it)")
                fault.args = (fault.message,)
        return fault

    def _classify(self) -> PlantFault:
        q, dq, p, t = self._qpos, self._qvel, self.profile, self.time
        if not (np.isfinite(q).all() and np.isfinite(dq).all()):
            return PlantFault("non_finite", f"the simulation became unstable (non-finite "
                              f"joint state) at t = {t:.3f} s", t)
        problem = self.guard.state_problem(q, dq, p.joint_names)
        if problem is None:
            return PlantFault("non_finite", f"unexpected plant state at t = {t:.3f} s", t)
        return PlantFault(problem.reason, f"{problem.message} at t = {t:.3f} s", t, problem.joint)

    def apply_knife_wrench(self, force, torque=(0.0, 0.0, 0.0), point=None) -> None:
        """Apply an external wrench on the knife during the next step only (the hook for a
        food model). force [N], torque [N*m] in world axes; point: where the force acts, world
        [m] (default: the knife body's centre of mass). The wrist sensor feels it."""
        f = np.asarray(force, dtype=float)
        tau = np.asarray(torque, dtype=float).copy()
        if point is not None:
            self._update_kinematics()
            com = self.data.xipos[self.knife_body]
            tau += cross(np.asarray(point, dtype=float) - com, f)
        self.data.xfrc_applied[self.knife_body, :3] += f
        self.data.xfrc_applied[self.knife_body, 3:] += tau
        if self.food is not None:  # the food's step adds its own wrench to it
            self._user_xfrc[:3] += f
            self._user_xfrc[3:] += tau
        self._xfrc_set = True

    # --- geometry -------------------------------------------------------------------------
    def shapes(self) -> list[Shape]:
        """World shapes and tool parts (see :meth:`ModelSpec.shapes`)."""
        return self.spec.shapes()


def _at_period(spec: ModelSpec, control_period: float | None) -> ModelSpec:
    """``spec`` stepped at ``control_period`` [s] (None: its own), checked like a scene's."""
    if control_period is None or abs(control_period - spec.physics.control_period) <= 1e-12:
        return spec
    physics = replace(spec.physics, control_period=float(control_period))
    check_rates(f"scene {spec.name!r} at the controller's {1.0 / control_period:g} Hz", physics, spec.sensor)
    return replace(spec, physics=physics)


def _readonly(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view
