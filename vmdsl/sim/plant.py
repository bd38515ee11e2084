"""The simulated plant: an FR3 (or any profile) with the knife on its flange, a cutting board
and a wrist force/torque sensor, stepped in MuJoCo at the robot's control rate.

Semantics, matching the real arm's torque interface:

- ``step(tau_user)`` takes the *user* torque [N*m] (gravity excluded), clips it to ``tau_max``,
  limits its rate to ``dtau_max`` [N*m/s] relative to the previously applied torque, holds it
  for one control period (1 ms) and advances the physics by that period.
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

    plant = Plant(load_scene("rock_chop"), seed=0)
    plant.reset()                      # automatic start pose
    while plant.time < 5.0:
        plant.step(controller(plant.q, plant.dq))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from vmdsl._kernel import accumulate as _accumulate
from vmdsl._kernel import limit_torque as _limit_torque
from vmdsl._kernel import out_of_range as _out_of_range

from vmdsl.geometry import Shape
from vmdsl.sim.knife import SceneError
from vmdsl.sim.scene import Scene

#: Mesh formats MuJoCo reads; URDF geoms with other meshes (e.g. .dae) are dropped (they are
#: decoration only: robot geoms never collide).
MESH_FORMATS = (".stl", ".obj", ".msh")

_INTEGRATOR = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
}

#: Sensor noise is drawn this many samples at a time (same seed, same sequence).
NOISE_BLOCK = 256

#: Collision bits: only the blade's edge disk (contype) meets the board (conaffinity).
BLADE_BIT = 1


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


@dataclass(frozen=True)
class BladeContact:
    """The blade-board contact of the last physics step (all zeros/None if none).

    point: world position [m]; point_knife: the same point in the knife frame K [m];
    normal_force [N] (board on blade, >= 0); tangential_force: world vector [N];
    penetration [m] (>= 0 when touching).
    """

    in_contact: bool
    point: np.ndarray
    point_knife: np.ndarray
    normal_force: float
    tangential_force: np.ndarray
    penetration: float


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


# --------------------------------------------------------------------------------------------
# Model construction


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).reshape(-1))
    return q


def _resolve_mesh(file: str, scene: Scene, urdf_dir: Path) -> Path | None:
    profile = scene.profile
    candidates: list[Path] = []
    if file.startswith("package://"):
        rest = file[len("package://"):]
        candidates += [Path(d) / rest for d in profile.package_dirs]
    else:
        path = Path(file)
        candidates += [path] if path.is_absolute() else [
            urdf_dir / path, Path(profile.mesh_root) / path, Path(profile.mesh_root) / path.name
        ]
    return next((c for c in candidates if c.is_file()), None)


def build_spec(scene: Scene) -> mujoco.MjSpec:
    """The scene as an editable :class:`mujoco.MjSpec` (compile it yourself to add things).

    From the profile's URDF: the bodies below the knife link (hand, fingers) and every
    equality (finger mimic) are deleted; joint damping/armature/frictionloss come from the
    profile; MuJoCo joint limits are off (leaving the range is a :class:`PlantFault`); one
    motor per joint. Added: an F/T sensor body and a ``knife`` body (explicit inertia) on the
    knife link, sites ``flange``, ``wrist``, ``knife_frame``, ``knife_tip``, ``knife_heel``,
    the board (the only thing the blade's edge disk collides with), riser and food region
    (visual).
    """
    profile = scene.profile
    urdf = Path(profile.urdf_path)
    try:
        spec = mujoco.MjSpec.from_file(str(urdf))
    except Exception as exc:  # mujoco raises ValueError with the parser message
        raise SceneError(f"MuJoCo cannot read {urdf}: {exc}") from None
    spec.modelname = f"vmdsl_{scene.name}"
    spec.compiler.discardvisual = False  # keep visual geoms (the URDF importer drops them)
    link = scene.knife_link
    try:
        link_body = spec.body(link)
    except Exception:
        link_body = None
    if link_body is None:
        raise SceneError(f"knife link {link!r} is not a body of {urdf.name}")

    for eq in list(spec.equalities):
        spec.delete(eq)
    for child in list(link_body.bodies):
        spec.delete(child)
    link_body.fuse = 0  # keep the knife link as a body: shapes are placed in its frame

    names = {j.name for j in spec.joints}
    extra = sorted(names - set(profile.joint_names))
    missing = [j for j in profile.joint_names if j not in names]
    if extra or missing:
        raise SceneError(
            f"{urdf.name}: joints {extra} are not controlled by profile {profile.name!r} "
            f"(or {missing} are missing); lock or remove them"
        )
    for i, jname in enumerate(profile.joint_names):
        joint = spec.joint(jname)
        joint.damping = [float(profile.damping[i]), 0.0, 0.0]
        joint.armature = float(profile.armature[i])
        joint.frictionloss = float(profile.frictionloss[i])
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act = spec.add_actuator(name=jname, target=jname,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE

    for geom in list(spec.geoms):
        geom.contype = 0
        geom.conaffinity = 0
        geom.group = 2
    used = {g.meshname for g in spec.geoms}
    for mesh in list(spec.meshes):
        found = _resolve_mesh(mesh.file, scene, urdf.parent)
        if mesh.name not in used:
            spec.delete(mesh)
        elif found is None or found.suffix.lower() not in MESH_FORMATS:
            for geom in [g for g in spec.geoms if g.meshname == mesh.name]:
                spec.delete(geom)
            spec.delete(mesh)
        else:
            mesh.file = str(found)
    spec.meshdir = ""

    _add_knife(spec, scene, link_body)
    _add_world(spec, scene)
    # The wrist F/T sensor: MuJoCo evaluates these every physics step (the knife body's
    # interaction with the knife link, at the wrist site, site axes).
    for name, kind in (("wrist_force", mujoco.mjtSensor.mjSENS_FORCE),
                       ("wrist_torque", mujoco.mjtSensor.mjSENS_TORQUE)):
        spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE,
                        objname="wrist")
    _add_contact_sensor(spec)
    tool = ("knife", "ft_sensor")  # compensated only when configured as a load
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0 if scene.tool_gravity_compensated or body.name not in tool else 0.0

    opt = spec.option
    opt.timestep = scene.physics.timestep
    opt.integrator = _INTEGRATOR[scene.physics.integrator]
    opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET  # report NaN, do not hide it
    if scene.physics.integrator == "euler":
        # Joint damping explicitly: h * b / (M + armature) < 3e-3 here, so the implicit
        # damping factorisation (1.5 us a step) buys nothing.
        opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    return spec


#: The blade-board contact sensor's fields, in sensordata order: contacts found, their net
#: force on the board (world axes [N]; the blade feels minus it) and its point (world [m]).
CONTACT_FIELDS = ("found", "force", "pos")
CONTACT_DIM = 7


def _add_contact_sensor(spec: mujoco.MjSpec) -> None:
    """MuJoCo's contact sensor between the blade's edge disk and the board: every physics step
    it reduces all their contacts to one net force and point (``netforce``), in C."""
    bits = 0
    for name in CONTACT_FIELDS:
        bits |= 1 << int(getattr(mujoco.mjtConDataField, f"mjCONDATA_{name.upper()}"))
    sensor = spec.add_sensor(name="blade_board", type=mujoco.mjtSensor.mjSENS_CONTACT,
                             objtype=mujoco.mjtObj.mjOBJ_GEOM, objname="knife_edge",
                             reftype=mujoco.mjtObj.mjOBJ_GEOM, refname="board_contact")
    sensor.intprm[0] = bits
    sensor.intprm[1] = 3  # reduce: net force over all contacts of the pair
    sensor.intprm[2] = 1


def _add_knife(spec: mujoco.MjSpec, scene: Scene, link_body) -> None:
    k = scene.knife
    rot, pos = scene.spine_frame()
    quat = _quat(rot)
    c = scene.contact

    sensor = link_body.add_body(name="ft_sensor", pos=pos, quat=quat)
    smp = k.sensor_mass_properties()
    _set_inertia(sensor, smp)
    sensor.add_geom(name="ft_sensor", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                    size=[k.sensor_radius, k.sensor_height / 2, 0], pos=smp.com,
                    rgba=[0.25, 0.25, 0.28, 1], contype=0, conaffinity=0, group=1)

    knife = link_body.add_body(name="knife", pos=pos, quat=quat)
    knife.fuse = 0  # the wrist sensor measures the wrench between this body and the link
    _set_inertia(knife, k.tool_mass())
    center, size = k.adapter_box()
    knife.add_geom(name="knife_mount", type=mujoco.mjtGeom.mjGEOM_BOX, size=size / 2,
                   pos=center, rgba=[0.9, 0.9, 0.85, 1], contype=0, conaffinity=0, group=1)
    verts, faces = k.blade_mesh()
    spec.add_mesh(name="knife_blade", uservert=verts.reshape(-1).tolist(),
                  userface=faces.reshape(-1).tolist())
    knife.add_geom(name="knife_blade", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="knife_blade",
                   rgba=[0.8, 0.82, 0.85, 1], contype=0, conaffinity=0, group=1)
    knife.add_geom(name="knife_handle", type=mujoco.mjtGeom.mjGEOM_BOX,
                   size=[k.handle_width / 2, k.handle_length / 2, k.handle_height / 2],
                   pos=k.handle_center(), rgba=[0.15, 0.1, 0.08, 1], contype=0,
                   conaffinity=0, group=1)
    yc, zc = k.belly_center
    knife.add_geom(name="knife_edge", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                   size=[k.belly_radius, k.thickness / 2, 0], pos=[0, yc, zc],
                   quat=_quat(np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])),
                   contype=BLADE_BIT, conaffinity=0, condim=3,
                   friction=[c.friction, 0.0, 0.0], solref=list(c.solref),
                   solimp=list(c.solimp) + [0.5, 2.0], rgba=[1, 0.3, 0.3, 0.1], group=3)
    spine_z = scene.spine_offset()
    knife.add_site(name="wrist", pos=k.sensor_face)
    knife.add_site(name="knife_frame", pos=[0.0, 0.0, -spine_z])
    knife.add_site(name="knife_tip", pos=[0.0, *k.tip])
    knife.add_site(name="knife_heel", pos=[0.0, *k.heel_edge])
    link_body.add_site(name="flange")


def _set_inertia(body, mp) -> None:
    body.explicitinertial = True
    body.mass = mp.mass
    body.ipos = mp.com
    i = mp.inertia
    body.fullinertia = [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]


def _add_world(spec: mujoco.MjSpec, scene: Scene) -> None:
    world = spec.worldbody
    for shape in scene.shapes():
        if shape.parent_link is None:
            world.add_geom(name=shape.name.replace("/", "_"), type=mujoco.mjtGeom.mjGEOM_BOX,
                           size=shape.size, pos=shape.pos, rgba=list(shape.rgba), contype=0,
                           conaffinity=0, group=1)
    b, c = scene.board, scene.contact
    common = dict(name="board_contact", contype=0, conaffinity=BLADE_BIT, condim=3,
                  friction=[c.friction, 0.0, 0.0], solref=list(c.solref),
                  solimp=list(c.solimp) + [0.5, 2.0], group=3, rgba=[0.5, 0.5, 0.5, 0.2])
    if c.board_collision == "plane":  # the top face as a half-space: analytic, cheaper
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[*b.center, b.top],
                       size=[b.size[0] / 2, b.size[1] / 2, 0.01], **common)
    else:
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX,
                       pos=[*b.center, b.height_offset + b.size[2] / 2],
                       size=[b.size[0] / 2, b.size[1] / 2, b.size[2] / 2], **common)


# --------------------------------------------------------------------------------------------
# The plant


class Plant:
    """A scene compiled into MuJoCo and stepped at the control rate.

    scene: a :class:`vmdsl.sim.scene.Scene`; seed: seeds the sensor noise;
    check_faults: run :meth:`check` after every step (raising :class:`PlantFault`).

    Attributes: ``model``, ``data`` (MuJoCo), ``dt`` control period [s], ``nq`` joints.
    """

    def __init__(self, scene: Scene, seed: int = 0, *, check_faults: bool = True):
        self.scene = scene
        self.profile = scene.profile
        self.spec = build_spec(scene)
        try:
            self.model = self.spec.compile()
        except Exception as exc:
            raise SceneError(f"MuJoCo cannot compile scene {scene.name!r}: {exc}") from None
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.nq = self.profile.nq
        if m.nq != self.nq or m.nv != self.nq or m.nu != self.nq:
            raise SceneError(f"expected {self.nq} joints in the MuJoCo model, got {m.nq}")
        self.dt = scene.physics.control_period
        self._substeps = scene.physics.substeps
        self.seed = seed
        self.check_faults = check_faults

        def sid(name):
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)

        self._site = {n: sid(n) for n in ("flange", "wrist", "knife_frame", "knife_tip",
                                          "knife_heel")}
        self._site_wrist = self._site["wrist"]
        self.knife_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "knife")
        self._edge_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "knife_edge")
        self._board_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "board_contact")
        self._tool_mass = float(m.body_mass[self.knife_body])
        #: bodies whose weight the arm does not compensate (tool.gravity_compensated false):
        #: the arm's estimator sees it as an external load
        self._unknown_load = () if scene.tool_gravity_compensated else tuple(
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("knife", "ft_sensor"))
        self._zero3 = np.zeros(3)
        self._load_weight = None  # (weight [N], its centre of mass in the knife body's frame [m])
        if self._unknown_load:
            mujoco.mj_forward(m, self.data)
            mass = sum(float(m.body_mass[b]) for b in self._unknown_load)
            com = sum(m.body_mass[b] * self.data.xipos[b] for b in self._unknown_load) / mass
            rot = self.data.xmat[self.knife_body].reshape(3, 3)
            self._load_weight = (mass * np.array(m.opt.gravity),
                                 (rot.T @ (com - self.data.xpos[self.knife_body])).tolist())

        p = self.profile
        # limits as contiguous float64, for the kernel's per-tick helpers
        self._tau_max = np.ascontiguousarray(p.tau_max, dtype=float)
        self._step_max = np.ascontiguousarray(p.dtau_max, dtype=float) * self.dt  # [N*m] per tick
        self._q_lower = np.ascontiguousarray(p.q_lower, dtype=float)
        self._q_upper = np.ascontiguousarray(p.q_upper, dtype=float)
        self._dq_max = np.ascontiguousarray(p.dq_max, dtype=float)
        self._ctrl = self.data.ctrl
        self._qpos = self.data.qpos
        self._qvel = self.data.qvel
        self._xfrc_set = False
        self._vel6 = np.zeros(6)

        sensor = scene.sensor
        self._sample_every = int(round(1.0 / (sensor.rate * self.dt)))
        adr = int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "wrist_force")])
        self._ft = self.data.sensordata[adr:adr + 6]  # view: force, torque (site axes)
        adr = int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "blade_board")])
        #: view of the blade-board contact sensor (CONTACT_FIELDS) of the last physics step
        self.contact_sensor = _readonly(self.data.sensordata[adr:adr + CONTACT_DIM])
        self._contact = self.data.sensordata[adr:adr + CONTACT_DIM]
        self._reflex_torque = p.reflex_torque if scene.reflex else None
        self._reflex_force = p.reflex_force if scene.reflex else None
        self._reflex_on = self._reflex_torque is not None or self._reflex_force is not None
        self._k_site = self._site["knife_frame"]
        self._mean = sensor.filter == "mean"
        self._window_sum = np.zeros(6)
        self._window_steps = 0
        self._force_noise = sensor.force_noise
        self._torque_noise = sensor.torque_noise
        self._tare = sensor.tare
        self._bias = np.zeros(6)  # sensor frame
        self._wrench = np.zeros(6)
        self.wrench_fresh = False
        self._rng = np.random.default_rng(seed)
        self._noise = np.zeros((0, 6))
        self._noise_next = 0
        self._tick = 0
        self._kin_tick = -1
        self._fault: PlantFault | None = None
        self._g = np.array(m.opt.gravity)

        self.q = _readonly(self.data.qpos)
        self.dq = _readonly(self.data.qvel)
        self.applied_torque = _readonly(self.data.ctrl)
        self.wrench = _readonly(self._wrench)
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

    def reset(self, q0=None, dq0=None) -> None:
        """Restart at joint positions ``q0`` [rad] (default: :func:`start_pose`) and
        velocities ``dq0`` [rad/s] (default 0); time 0, applied torque 0, noise re-seeded,
        sensor tared (``tare = "reset"``) and sampled."""
        if q0 is None:
            from vmdsl.sim.startpose import start_pose

            q0 = start_pose(self.profile, self.scene)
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
        self._rng = np.random.default_rng(self.seed)
        self._refill_noise()
        mujoco.mj_forward(self.model, self.data)
        self._kin_tick = 0
        self._bias[:] = self._weight_wrench_sensor() if self._tare == "reset" else 0.0
        self._bias_list = self._bias.tolist()
        self._window_sum[:] = 0.0
        self._window_steps = 0
        self._sample()  # the state at reset (mj_forward evaluated the sensor)
        self.check()

    def get_state(self) -> PlantState:
        """A copy of the complete state (for replay or Poincaré perturbations)."""
        size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        buf = np.zeros(size)
        mujoco.mj_getState(self.model, self.data, buf, mujoco.mjtState.mjSTATE_INTEGRATION)
        return PlantState(buf, self._tick, self.data.ctrl.copy(), self._wrench.copy(),
                          self.wrench_fresh, self._rng.bit_generator.state,
                          self._noise.copy(), self._noise_next, self._window_sum.copy(),
                          self._window_steps)

    def set_state(self, state: PlantState) -> None:
        """Restore a state from :meth:`get_state` (of a plant of the same scene)."""
        mujoco.mj_setState(self.model, self.data, state.mj_state,
                           mujoco.mjtState.mjSTATE_INTEGRATION)
        self._tick = state.tick
        self.data.ctrl[:] = state.applied
        self._wrench[:] = state.wrench
        self.wrench_fresh = state.wrench_fresh
        self._rng.bit_generator.state = state.rng_state
        self._noise = state.noise.copy()
        self._noise_next = state.noise_next
        if state.window_sum is None:
            self._window_sum[:] = 0.0
            self._window_steps = 0
        else:
            self._window_sum[:] = state.window_sum
            self._window_steps = state.window_steps
        self._fault = None
        mujoco.mj_forward(self.model, self.data)
        self._kin_tick = self._tick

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
        if _limit_torque(cmd, self._ctrl, self._tau_max, self._step_max) >= 0:
            self._bad_command(cmd.tolist())
        model, data = self.model, self.data
        if self._substeps == 1:
            mujoco.mj_step(model, data)
            if self._mean:
                _accumulate(self._window_sum, self._ft)
        else:
            for _ in range(self._substeps):
                mujoco.mj_step(model, data)
                if self._mean:
                    _accumulate(self._window_sum, self._ft)
        self._window_steps += self._substeps
        self._tick += 1
        if self._tick % self._sample_every == 0:
            self._sample()  # before clearing xfrc_applied: the sensor feels it
        else:
            self.wrench_fresh = False
        if self._xfrc_set:
            data.xfrc_applied[self.knife_body] = 0.0
            self._xfrc_set = False
        if self.check_faults:
            self.check()
            if self._reflex_on and self._contact[0] > 0:  # (the tool's weight alone: < 5 N)
                self._check_reflex()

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
        tau, wrench = self._external()
        return tau, np.array(wrench[:3]), np.array(wrench[3:])

    def _external(self) -> tuple[np.ndarray, list[float]]:
        """:meth:`external_wrench` as (tau_ext, [f_ext, m_ext] floats): the reflex's per-tick
        path (MuJoCo's mj_applyFT for J^T f, plain floats for the rest)."""
        m, d = self.model, self.data
        c = self._contact
        tau = np.zeros(self.nq)
        ox, oy, oz = d.site_xpos[self._k_site].tolist()
        w = [0.0] * 6
        loads = []
        if self._load_weight is not None:  # the tool bodies are rigid on the knife body
            weight, (cx, cy, cz) = self._load_weight
            body = self.knife_body
            r = d.xmat[body].tolist()
            px, py, pz = d.xpos[body].tolist()
            loads.append((np.array([px + r[0] * cx + r[1] * cy + r[2] * cz,
                                    py + r[3] * cx + r[4] * cy + r[5] * cz,
                                    pz + r[6] * cx + r[7] * cy + r[8] * cz]), weight))
        if c[0] > 0:
            loads.append((np.array(c[4:7]), -np.array(c[1:4])))  # board on blade
        for point, force in loads:
            mujoco.mj_applyFT(m, d, force, self._zero3, point, self.knife_body, tau)
            x, y, z = point.tolist()
            x, y, z = x - ox, y - oy, z - oz
            fx, fy, fz = force.tolist()
            w[0] += fx
            w[1] += fy
            w[2] += fz
            w[3] += y * fz - z * fy
            w[4] += z * fx - x * fz
            w[5] += x * fy - y * fx
        return tau, w

    def _check_reflex(self) -> None:
        tau, wrench = self._external()
        torques = tau.tolist()
        if self._reflex_torque is not None and max(map(abs, torques)) > self._reflex_torque:
            i = max(range(len(torques)), key=lambda j: abs(torques[j]))
            name = self.profile.joint_names[i]
            self._reflex_fault(f"torque on {name} {torques[i]:+.1f} N*m beyond the threshold "
                               f"{self._reflex_torque:g} N*m", name, torques[i], self._reflex_torque)
        if self._reflex_force is not None and max(map(abs, wrench)) > self._reflex_force:
            i = max(range(6), key=lambda j: abs(wrench[j]))
            axis = ("force x", "force y", "force z", "torque x", "torque y", "torque z")[i]
            self._reflex_fault(f"{axis} at the end effector {wrench[i]:+.1f} {'N' if i < 3 else 'N*m'} "
                               f"beyond the threshold {self._reflex_force:g}", axis, wrench[i],
                               self._reflex_force)

    def _reflex_fault(self, what: str, where: str, value: float, threshold: float) -> None:
        t = self.time
        self._fault = PlantFault("reflex", f"reflex: external {what} at t = {t:.3f} s (blade on "
                                 f"the board)", t, where, float(value), threshold)
        raise self._fault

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
        if _out_of_range(self._qpos, self._qvel, self._q_lower, self._q_upper, self._dq_max) >= 0:  # NaN too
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
        for i, name in enumerate(p.joint_names):
            if q[i] < p.q_lower[i] or q[i] > p.q_upper[i]:
                side, lim = ("below its lower", p.q_lower[i]) if q[i] < p.q_lower[i] else (
                    "above its upper", p.q_upper[i])
                return PlantFault("joint_position_limit", f"{name} at {q[i]:.4f} rad is {side} "
                                  f"limit {lim:.4f} rad at t = {t:.3f} s", t, name)
        for i, name in enumerate(p.joint_names):
            if abs(dq[i]) > self._dq_max[i]:
                return PlantFault("joint_velocity_limit", f"{name} moves at {dq[i]:.3f} rad/s, "
                                  f"beyond its limit {self._dq_max[i]:.2f} rad/s at t = "
                                  f"{t:.3f} s", t, name)
        return PlantFault("non_finite", f"unexpected plant state at t = {t:.3f} s", t)

    def apply_knife_wrench(self, force, torque=(0.0, 0.0, 0.0), point=None) -> None:
        """Apply an external wrench on the knife during the next step only (the hook for a
        food model). force [N], torque [N*m] in world axes; point: where the force acts, world
        [m] (default: the knife body's centre of mass). The wrist sensor feels it."""
        f = np.asarray(force, dtype=float)
        tau = np.asarray(torque, dtype=float).copy()
        if point is not None:
            self._update_kinematics()
            com = self.data.xipos[self.knife_body]
            tau += _cross(np.asarray(point, dtype=float) - com, f)
        self.data.xfrc_applied[self.knife_body, :3] += f
        self.data.xfrc_applied[self.knife_body, 3:] += tau
        self._xfrc_set = True

    # --- sensor ---------------------------------------------------------------------------
    def _weight_wrench_sensor(self) -> np.ndarray:
        """:meth:`_weight_wrench_world` in sensor axes (the ``reset`` tare)."""
        rot = self.data.site_xmat[self._site_wrist].reshape(3, 3)
        w = self._weight_wrench_world()
        return np.concatenate([rot.T @ w[:3], rot.T @ w[3:]])

    def _sample(self) -> None:
        """Output a sensor sample: the wrench the knife exerts on the wrist (= minus the
        wrench the wrist applies to the knife), at the wrist point, minus the tare, plus
        noise; world axes. The wrench is the mean over the physics steps since the last
        sample (``filter = "mean"``) or that of the last step (``"sample"``, and at reset),
        taken in sensor axes (as the sensor measures it) and rotated to the world with the
        current pose. (Isotropic noise has the same law in sensor and world axes; the tare is
        a constant in sensor axes, rotated here.) Plain floats: this runs at 100 Hz inside
        the 1 kHz loop."""
        d = self.data
        if self._mean and self._window_steps:
            s = (self._window_sum / self._window_steps).tolist()
        else:
            s = self._ft.tolist()
        self._window_sum[:] = 0.0
        self._window_steps = 0
        # MuJoCo's force/torque sensors give the link -> knife wrench in site axes; the
        # output convention is knife -> wrist, world axes. The reset tare is a constant in
        # sensor axes.
        if self._tare == "reset":
            b = self._bias_list
            s = [-a - c for a, c in zip(s, b)]
        else:
            s = [-a for a in s]
        rot = d.site_xmat[self._site_wrist].tolist()  # row-major 3x3, site to world
        w = [0.0] * 6
        for i in range(3):
            r0, r1, r2 = rot[3 * i:3 * i + 3]
            w[i] = r0 * s[0] + r1 * s[1] + r2 * s[2]
            w[3 + i] = r0 * s[3] + r1 * s[4] + r2 * s[5]
        if self._tare == "gravity":
            g = self._weight_wrench_world().tolist()
            w = [a - c for a, c in zip(w, g)]
        k = self._noise_next
        if k == len(self._noise):
            self._refill_noise()
            k = 0
        n = self._noise[k].tolist()
        self._noise_next = k + 1
        self._wrench[:] = [a + e for a, e in zip(w, n)]
        self.wrench_fresh = True

    def _refill_noise(self) -> None:
        block = self._rng.standard_normal((NOISE_BLOCK, 6))
        block[:, :3] *= self._force_noise
        block[:, 3:] *= self._torque_noise
        self._noise = block
        self._noise_next = 0

    def _weight_wrench_world(self) -> np.ndarray:
        """The wrench the tool side's weight exerts on the wrist, world axes."""
        d = self.data
        f = self._tool_mass * self._g
        tau = _cross(d.xipos[self.knife_body] - d.site_xpos[self._site_wrist], f)
        return np.concatenate([f, tau])

    @property
    def sample_period(self) -> float:
        """Wrist sensor sample period [s]."""
        return self._sample_every * self.dt

    # --- kinematics -----------------------------------------------------------------------
    def _update_kinematics(self) -> None:
        if self._kin_tick != self._tick:
            m, d = self.model, self.data
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            self._kin_tick = self._tick

    def site_position(self, name: str) -> np.ndarray:
        """World position [m] of a site (``flange``, ``wrist``, ``knife_frame``,
        ``knife_tip``, ``knife_heel``) at the current state; a copy."""
        if name not in self._site:
            raise KeyError(f"no site {name!r}; sites: {', '.join(self._site)}")
        self._update_kinematics()
        return self.data.site_xpos[self._site[name]].copy()

    def site_rotation(self, name: str) -> np.ndarray:
        """World rotation (3x3) of a site; a copy."""
        if name not in self._site:
            raise KeyError(f"no site {name!r}; sites: {', '.join(self._site)}")
        self._update_kinematics()
        return self.data.site_xmat[self._site[name]].reshape(3, 3).copy()

    def site_velocity(self, name: str) -> np.ndarray:
        """World linear velocity [m/s] of a site at the current state."""
        self._update_kinematics()
        res = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE,
                                 self._site[name], res, 0)
        return res[3:].copy()

    def site_jacobian(self, name: str) -> np.ndarray:
        """(6, nq) world-aligned Jacobian of a site: rows linear [m/rad] then angular."""
        self._update_kinematics()
        jp = np.zeros((3, self.model.nv))
        jr = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jp, jr, self._site[name])
        return np.vstack([jp, jr])

    def wrist_position(self) -> np.ndarray:
        """World position of the wrist (the sensor's measuring point) [m]."""
        return self.site_position("wrist")

    def wrist_velocity(self) -> np.ndarray:
        """World linear velocity of the wrist point [m/s]."""
        return self.site_velocity("wrist")

    def wrist_state(self) -> np.ndarray:
        """Wrist position [m] and linear velocity [m/s] in one (6,) array, world axes; the
        cheapest way to log both every tick."""
        self._update_kinematics()
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE,
                                 self._site_wrist, self._vel6, 0)
        out = np.empty(6)
        out[:3] = self.data.site_xpos[self._site_wrist]
        out[3:] = self._vel6[3:]
        return out

    def knife_tip_position(self) -> np.ndarray:
        return self.site_position("knife_tip")

    def knife_heel_position(self) -> np.ndarray:
        """World position of the heel's edge point [m]."""
        return self.site_position("knife_heel")

    def knife_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """(rot, pos) of the knife frame K in the world."""
        return self.site_rotation("knife_frame"), self.site_position("knife_frame")

    def gravity_torque(self) -> np.ndarray:
        """The gravity compensation applied in the last step [N*m] (not part of
        :attr:`applied_torque`): the robot's links, and the tool's weight only with
        ``tool.gravity_compensated``."""
        return self.data.qfrc_gravcomp.copy()

    def blade_contact(self) -> BladeContact:
        """The blade-board contact of the last physics step: MuJoCo's contact sensor (the net
        force of all the pair's contacts, a cylinder on a plane makes one to three, and its
        point), with the normal along the board's up axis; ``point_knife`` uses the current
        knife pose (off by at most one step of motion, ~0.1 mm at 0.1 m/s); ``penetration``
        is the deepest contact's."""
        c = self._contact
        if c[0] <= 0:
            z = np.zeros(3)
            return BladeContact(False, z, z.copy(), 0.0, z.copy(), 0.0)
        d = self.data
        f_world = -np.array(c[1:4])  # the sensor gives the force on the board
        fn = float(f_world[2])
        ft = f_world - np.array([0.0, 0.0, fn])
        point = np.array(c[4:7])
        depth = 0.0
        pair = {self._edge_geom, self._board_geom}
        for i in range(d.ncon):
            con = d.contact[i]
            if {int(con.geom[0]), int(con.geom[1])} == pair:
                depth = max(depth, -float(con.dist))
        self._update_kinematics()  # knife pose now; the contact is from the last step
        rot = d.site_xmat[self._k_site].reshape(3, 3)
        origin = d.site_xpos[self._k_site]
        return BladeContact(True, point, rot.T @ (point - origin), abs(fn), ft, depth)

    # --- geometry -------------------------------------------------------------------------
    def shapes(self) -> list[Shape]:
        """Board, riser, food region and knife parts (see :meth:`Scene.shapes`)."""
        return self.scene.shapes()


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (numpy's is ~50x slower on tiny arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _readonly(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


# --------------------------------------------------------------------------------------------
# The same plant in pinocchio


def pinocchio_model(scene: Scene):
    """(pinocchio model, knife frame id) with the plant's dynamics: the profile's URDF without
    the links below the knife link (hand, fingers), plus the F/T sensor and the knife fixed to
    it, the profile's armature, and the knife frame K added as ``vmdsl_knife_frame``. Its
    gravity torque equals :meth:`Plant.gravity_torque` and its mass matrix MuJoCo's (the
    profile's ``pin_model()`` still carries the Franka hand instead)."""
    import xml.etree.ElementTree as ET

    import pinocchio as pin

    profile = scene.profile
    root = ET.parse(profile.urdf_path).getroot()
    dropped = set(scene.replaced_links())
    for joint in root.findall("joint"):
        child = joint.find("child")
        if child is not None and child.get("link") in dropped:
            root.remove(joint)
    for link in root.findall("link"):
        if link.get("name") in dropped:
            root.remove(link)
    for element in list(root):  # transmissions etc. naming dropped joints
        if element.tag not in ("link", "joint"):
            root.remove(element)
    model = pin.buildModelFromXML(ET.tostring(root, encoding="unicode"))
    names = [model.names[j] for j in range(1, model.njoints)]
    if tuple(names) != profile.joint_names:
        raise SceneError(f"pinocchio joints {names} do not match the profile's "
                         f"{list(profile.joint_names)}")
    fid = model.getFrameId(scene.knife_link)
    frame = model.frames[fid]
    rot, pos = scene.spine_frame()
    k = scene.knife
    for mp in (k.sensor_mass_properties(), k.tool_mass()):
        body = pin.Inertia(mp.mass, pos + rot @ mp.com, rot @ mp.inertia @ rot.T)
        model.inertias[int(frame.parentJoint)] += frame.placement.act(body)
    model.armature[:] = np.asarray(profile.armature, dtype=float)
    krot, kpos = scene.knife_frame()
    kid = model.addFrame(pin.Frame("vmdsl_knife_frame", int(frame.parentJoint), int(fid),
                                   frame.placement * pin.SE3(krot, kpos),
                                   pin.FrameType.OP_FRAME))
    return model, int(kid)
