"""The MuJoCo model of a plant: a :class:`~vmdsl.sim.model.ModelSpec` (and nothing else) as an
editable :class:`mujoco.MjSpec`, the third stage's input (scene -> model spec -> MjSpec ->
:class:`~vmdsl.sim.plant.Plant`).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from vmdsl.robots import RobotProfile
from vmdsl.sim.model import EDGE_GEOM, KNIFE_BODY, ModelSpec, ToolBody, as_model
from vmdsl.sim.schema import SceneError

#: Mesh formats MuJoCo reads; URDF geoms with other meshes (e.g. .dae) are dropped (they are
#: decoration only: robot geoms never collide).
MESH_FORMATS = (".stl", ".obj", ".msh")

INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
}

#: Collision bits: only the blade's edge disk (contype) meets the board (conaffinity).
BLADE_BIT = 1
#: The board's collision geom.
BOARD_GEOM = "board_contact"
#: The blade-board contact sensor's fields, in sensordata order: contacts found, their net
#: force on the board (world axes [N]; the blade feels minus it) and its point (world [m]).
CONTACT_FIELDS = ("found", "force", "pos")
CONTACT_DIM = 7

_GEOM_TYPES = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
               "mesh": mujoco.mjtGeom.mjGEOM_MESH}


def quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).reshape(-1))
    return q


def _resolve_mesh(file: str, profile: RobotProfile, urdf_dir: Path) -> Path | None:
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


def build_spec(model) -> mujoco.MjSpec:
    """The plant ``model`` (a :class:`ModelSpec`, or a scene made into one) as an editable
    :class:`mujoco.MjSpec` (compile it yourself to add things).

    From the profile's URDF: the bodies below the tool link (hand, fingers) and every
    equality (finger mimic) are deleted; joint damping/armature/frictionloss come from the
    profile (its friction_width: :func:`set_friction_width` on the compiled model); MuJoCo
    joint limits are off (the run loop and :meth:`Plant.check` watch them); one motor per
    joint. Added: the tool's bodies (explicit inertia) with their geoms and sites
    (``flange``, ``wrist``, ``knife_frame``, ``knife_tip``, ``knife_heel``), the board (the only
    thing the blade's edge disk collides with), the world's shapes (visual), the wrist
    force/torque sensor and the blade-board contact sensor. Without a knife (the empty scene)
    only the ``flange`` and ``wrist`` sites on the tool link and the wrist sensor there; without
    a board, no board geom and no contact sensor.
    """
    model = as_model(model)
    profile = model.profile
    urdf = Path(profile.urdf_path)
    try:
        spec = mujoco.MjSpec.from_file(str(urdf))
    except Exception as exc:  # mujoco raises ValueError with the parser message
        raise SceneError(f"MuJoCo cannot read {urdf}: {exc}") from None
    spec.modelname = f"vmdsl_{model.name}"
    spec.compiler.discardvisual = False  # keep visual geoms (the URDF importer drops them)
    try:
        link_body = spec.body(model.link)
    except Exception:
        link_body = None
    if link_body is None:
        raise SceneError(f"knife link {model.link!r} is not a body of {urdf.name}")

    for eq in list(spec.equalities):
        spec.delete(eq)
    for child in list(link_body.bodies):
        spec.delete(child)
    link_body.fuse = 0  # keep the knife link as a body: shapes are placed in its frame
    _robot_joints(spec, profile, urdf)
    _robot_geoms(spec, profile, urdf)
    bodies = {None: link_body}
    for body in model.bodies:
        bodies[body.name] = _add_body(spec, link_body, body, model)
    for name, (body, pos) in model.sites.items():
        bodies[body].add_site(name=name, pos=pos)
    _add_world(spec, model)
    # The wrist F/T sensor: MuJoCo evaluates these every physics step (the knife body's
    # interaction with the knife link, at the wrist site, site axes).
    for name, kind in (("wrist_force", mujoco.mjtSensor.mjSENS_FORCE),
                       ("wrist_torque", mujoco.mjtSensor.mjSENS_TORQUE)):
        spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="wrist")
    if model.has_contact:
        _add_contact_sensor(spec)
    tool = model.tool_bodies  # compensated only when configured as a load
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0 if model.tool_gravity_compensated or body.name not in tool else 0.0

    opt = spec.option
    opt.timestep = model.physics.timestep
    opt.integrator = INTEGRATORS[model.physics.integrator]
    opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET  # report NaN, do not hide it
    if model.physics.integrator == "euler":
        # Joint damping explicitly: h * b / (M + armature) < 3e-3 here, so the implicit
        # damping factorisation (1.5 us a step) buys nothing.
        opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    return spec


def _robot_joints(spec: mujoco.MjSpec, profile: RobotProfile, urdf: Path) -> None:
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
        act = spec.add_actuator(name=jname, target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE


#: The dry friction's impedance (MuJoCo dof ``solimp`` dmin = dmax) with a profile's
#: ``friction_width``: the inertia the soft friction adds to a joint while it sticks, relative
#: to the joint's own at qpos0, is d / (1 - d) (1%; 9 at MuJoCo's default 0.9).
FRICTION_IMPEDANCE = 0.01


def set_friction_width(model: mujoco.MjModel, profile: RobotProfile) -> None:
    """Give the compiled ``model``'s dry joint friction the profile's ``friction_width`` [rad/s]
    (nothing without one; in place, after compiling: it needs ``dof_invweight0``).

    MuJoCo's frictionloss is a soft constraint: below its level F_c the friction torque is
    ``-D (a + b v)``, ``D = d / (1 - d) / invweight0``, ``b = 2 / (dmax tc)`` (d, dmax the
    impedance, tc the solref time constant, invweight0 the dof's inverse inertia at qpos0;
    a, v its acceleration and velocity), clipped at F_c. MuJoCo's default (0.02 s, 0.9, 0.95)
    reaches F_c within 1-7 mrad/s on the FR3 (benchmarks/friction_width.py), a near-Coulomb
    kink. With d = dmax = FRICTION_IMPEDANCE it is ``-c v`` up to F_c,
    ``c = 2 / ((1 - d) tc invweight0)`` [N*m*s/rad], and tc is set so that F_c / c is the
    width: the slope at zero of a sigmoid ``F_c tanh(v / width)``.
    """
    if profile.friction_width is None:
        return
    d = FRICTION_IMPEDANCE
    for name, width, level in zip(profile.joint_names, profile.friction_width, profile.frictionloss):
        dof = int(model.joint(name).dofadr[0])
        if level <= 0.0:
            continue
        model.dof_solimp[dof, 0:2] = d
        model.dof_solref[dof, 0] = 2.0 * width / (level * (1.0 - d) * model.dof_invweight0[dof])


def _robot_geoms(spec: mujoco.MjSpec, profile: RobotProfile, urdf: Path) -> None:
    """Robot geoms never collide; meshes MuJoCo cannot read are dropped with their geoms."""
    for geom in list(spec.geoms):
        geom.contype = 0
        geom.conaffinity = 0
        geom.group = 2
    used = {g.meshname for g in spec.geoms}
    for mesh in list(spec.meshes):
        found = _resolve_mesh(mesh.file, profile, urdf.parent)
        if mesh.name not in used:
            spec.delete(mesh)
        elif found is None or found.suffix.lower() not in MESH_FORMATS:
            for geom in [g for g in spec.geoms if g.meshname == mesh.name]:
                spec.delete(geom)
            spec.delete(mesh)
        else:
            mesh.file = str(found)
    spec.meshdir = ""


def _add_contact_sensor(spec: mujoco.MjSpec) -> None:
    """MuJoCo's contact sensor between the blade's edge disk and the board: every physics step
    it reduces all their contacts to one net force and point (``netforce``), in C."""
    bits = 0
    for name in CONTACT_FIELDS:
        bits |= 1 << int(getattr(mujoco.mjtConDataField, f"mjCONDATA_{name.upper()}"))
    sensor = spec.add_sensor(name="blade_board", type=mujoco.mjtSensor.mjSENS_CONTACT,
                             objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=EDGE_GEOM,
                             reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=BOARD_GEOM)
    sensor.intprm[0] = bits
    sensor.intprm[1] = 3  # reduce: net force over all contacts of the pair
    sensor.intprm[2] = 1


def _contact_options(model: ModelSpec) -> dict:
    c = model.contact
    return dict(condim=3, friction=[c.friction, 0.0, 0.0], solref=list(c.solref),
                solimp=list(c.solimp) + [0.5, 2.0])


def _add_body(spec: mujoco.MjSpec, link_body, body: ToolBody, model: ModelSpec):
    """A tool body on the link with explicit inertia and its geoms: visual ones in group 1,
    the edge disk (collision) in group 3, colliding with the board only."""
    b = link_body.add_body(name=body.name, pos=body.pos, quat=quat(body.rot))
    if body.name == KNIFE_BODY:
        b.fuse = 0  # the wrist sensor measures the wrench between this body and the link
    mp = body.inertia
    b.explicitinertial = True
    b.mass = mp.mass
    b.ipos = mp.com
    i = mp.inertia
    b.fullinertia = [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]
    for g in body.geoms:
        args = dict(name=g.tags["geom"], type=_GEOM_TYPES[g.kind], rgba=list(g.rgba))
        if g.kind == "mesh":
            spec.add_mesh(name=g.tags["geom"], uservert=g.vertices.reshape(-1).tolist(),
                          userface=g.faces.reshape(-1).tolist())
            args["meshname"] = g.tags["geom"]
        else:
            args.update(size=g.size, pos=g.pos)
        if not np.array_equal(g.rot, np.eye(3)):
            args["quat"] = quat(g.rot)
        if g.tags["role"] == "collision":
            args.update(contype=BLADE_BIT, conaffinity=0, group=3, **_contact_options(model))
        else:
            args.update(contype=0, conaffinity=0, group=1)
        b.add_geom(**args)
    return b


def _add_world(spec: mujoco.MjSpec, model: ModelSpec) -> None:
    world = spec.worldbody
    for shape in model.world:
        world.add_geom(name=shape.name.replace("/", "_"), type=mujoco.mjtGeom.mjGEOM_BOX, size=shape.size,
                       pos=shape.pos, rgba=list(shape.rgba), contype=0, conaffinity=0, group=1)
    b = model.board
    if b is None:
        return
    common = dict(name=BOARD_GEOM, contype=0, conaffinity=BLADE_BIT, group=3, rgba=[0.5, 0.5, 0.5, 0.2],
                  **_contact_options(model))
    if model.contact.board_collision == "plane":  # the top face as a half-space: analytic, cheaper
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[*b.center, b.top],
                       size=[b.size[0] / 2, b.size[1] / 2, 0.01], **common)
    else:
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[*b.center, b.height_offset + b.size[2] / 2],
                       size=[b.size[0] / 2, b.size[1] / 2, b.size[2] / 2], **common)
