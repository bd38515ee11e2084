"""The model specification: the second stage of the plant pipeline

    scene description (scene.py, knife.py) -> model specification (here) -> running plant

:func:`model_spec` turns a :class:`~vmdsl.sim.scene.Scene` into a :class:`ModelSpec`: plain data
saying what the simulated plant is made of: the robot (its profile), the rigid bodies the tool
adds to the robot's tool link (mass properties and shapes in each body's own frame), named
sites, the blade-board contact, the world's shapes, the wrist sensor, the physics options and
the start target. Everything after it (the MuJoCo model ``mjcf.py``, the plant ``plant.py``,
its pinocchio twin ``pinmodel.py``, the start pose ``startpose.py``, the recorder's shapes)
reads the specification alone and never the scene or the knife.

Frames: world = robot base, z up; the tool link is the profile's ``knife_mount`` link; the
knife frame K is that frame; the knife's bodies sit in its spine frame S (K shifted along z,
see :class:`~vmdsl.sim.scene.Scene`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from vmdsl.food.loader import PlacedFood
from vmdsl.food.model import KnifeEdge
from vmdsl.geometry import Shape
from vmdsl.robots import RobotProfile
from vmdsl.sim.knife import MassProperties
from vmdsl.sim.scene import Board, ContactSpec, PhysicsSpec, Scene, SensorSpec
from vmdsl.sim.schema import SceneError

#: The knife's bodies: the wrist F/T sensor (flange side of the measuring face) and the knife
#: (everything below the face: adapter, blade, handle), whose wrench the sensor measures.
SENSOR_BODY, KNIFE_BODY = "ft_sensor", "knife"
#: The geom of the blade's edge disk, the only one that collides (with the board).
EDGE_GEOM = "knife_edge"


@dataclass(frozen=True)
class ToolBody:
    """A rigid body fixed to the tool link. rot, pos: its pose in the link's frame [m];
    inertia: its mass properties in its own frame; geoms: its shapes in its own frame
    (``tags["geom"]`` names the MuJoCo geom, ``tags["role"]`` is visual or collision)."""

    name: str
    rot: np.ndarray
    pos: np.ndarray
    inertia: MassProperties
    geoms: tuple[Shape, ...]


@dataclass(frozen=True)
class StartTarget:
    """Where the start pose puts the knife frame K: (rot, pos) in the world [m], and the IK
    seed posture [rad] (empty: the profile's q_start turned towards the target); or, with
    ``q``, the start pose itself as joint angles [rad] (rot and pos None: no IK); with
    ``frame`` (a :class:`~vmdsl.robots.FrameSpec`), (rot, pos) is where that frame goes."""

    rot: np.ndarray | None
    pos: np.ndarray | None
    seed: tuple[float, ...] = ()
    q: tuple[float, ...] = ()
    frame: object | None = None


#: Points the knife's edge is sampled at for the cutting model (docs/food.md: 50-100).
EDGE_POINTS = 80


@dataclass(frozen=True)
class FoodSpec:
    """The food the knife cuts (docs/food.md, "Coupling to the plant"): the placed item and
    the knife's edge, (n, 3) points heel to tip in the knife body's frame [m]."""

    placed: PlacedFood
    edge: np.ndarray


@dataclass(frozen=True)
class ModelSpec:
    """One plant, as data (see the module docstring).

    name: the scene's name; profile: the robot; link: the tool link; replaced_links: the URDF
    links below it (the Franka hand and fingers) that the tool replaces; tool_frame: the
    knife frame K, (rot, pos) in the link frame; bodies: the tool's bodies (none without a
    knife); sites: name -> (body or None for the link, position in that frame [m]); world:
    shapes fixed to the world; board, contact: the board (None in the empty scene) and the
    blade-board contact (only with a knife and a board); sensor, physics: the wrist sensor
    and the MuJoCo options; reflex: the profile's collision reflex stops the arm;
    tool_gravity_compensated: the arm compensates the tool's weight; start: the start target;
    values: the scene's resolved values (for run metadata); food: the cutting model's food
    (None: the food is drawn only and costs nothing)."""

    name: str
    profile: RobotProfile
    link: str
    replaced_links: tuple[str, ...]
    tool_frame: tuple[np.ndarray, np.ndarray]
    bodies: tuple[ToolBody, ...]
    sites: dict[str, tuple[str | None, np.ndarray]]
    world: tuple[Shape, ...]
    board: Board | None
    contact: ContactSpec
    sensor: SensorSpec
    physics: PhysicsSpec
    reflex: bool
    tool_gravity_compensated: bool
    start: StartTarget
    values: dict = field(default_factory=dict)
    food: FoodSpec | None = None

    def body(self, name: str) -> ToolBody:
        return next(b for b in self.bodies if b.name == name)

    @property
    def has_contact(self) -> bool:
        """A blade and a board that touch (their contact sensor and geoms exist)."""
        return self.board is not None and any(b.name == KNIFE_BODY for b in self.bodies)

    @property
    def tool_bodies(self) -> tuple[str, ...]:
        """The bodies the tool adds (their weight is compensated only as a configured load)."""
        return tuple(b.name for b in self.bodies)

    def shapes(self) -> list[Shape]:
        """The world's shapes, then every tool body's shapes placed in the tool link's frame
        (``parent_link`` = the link; names ``knife/<part>``), as the recorder draws them."""
        out = list(self.world)
        for body in self.bodies:
            for g in body.geoms:
                out.append(Shape(g.tags["shape"], g.kind, self.link, body.pos + body.rot @ g.pos, body.rot @ g.rot,
                                 g.size, g.rgba, vertices=g.vertices, faces=g.faces,
                                 tags={"role": g.tags["role"]}))
        return out


def as_model(scene_or_spec) -> ModelSpec:
    """A :class:`ModelSpec` as it is, a :class:`Scene` turned into one."""
    return scene_or_spec if isinstance(scene_or_spec, ModelSpec) else model_spec(scene_or_spec)


#: The last scene made into a specification and its specification: one run asks for it
#: several times (the start pose, the plant, the recording's shapes); both are immutable.
_LAST_SPEC: list[tuple[Scene, ModelSpec]] = []


def model_spec(scene: Scene) -> ModelSpec:
    """The plant of ``scene`` as a :class:`ModelSpec` (the same object for the same scene).
    Raises :class:`SceneError` when the start target does not fit (a blade longer than the
    board)."""
    if _LAST_SPEC and _LAST_SPEC[0][0] is scene:
        return _LAST_SPEC[0][1]
    spec = _model_spec(scene)
    _LAST_SPEC[:] = [(scene, spec)]
    return spec


def _model_spec(scene: Scene) -> ModelSpec:
    if scene.knife is None:
        return _bare_spec(scene)
    k = scene.knife
    rot, pos = scene.spine_frame()
    eye = np.eye(3)
    smp = k.sensor_mass_properties()
    sensor = ToolBody(SENSOR_BODY, rot, pos, smp, (
        _geom("ft_sensor", "knife/sensor", "cylinder", smp.com, eye, [k.sensor_radius, k.sensor_height / 2, 0.0],
              (0.25, 0.25, 0.28, 1.0)),))
    center, size = k.adapter_box()
    verts, faces = k.blade_mesh()
    yc, zc = k.belly_center
    knife = ToolBody(KNIFE_BODY, rot, pos, k.tool_mass(), (
        _geom("knife_mount", "knife/mount", "box", center, eye, size / 2, (0.9, 0.9, 0.85, 1.0)),
        _geom("knife_blade", "knife/blade", "mesh", np.zeros(3), eye, np.ones(3), (0.80, 0.82, 0.85, 1.0),
              vertices=verts, faces=faces),
        _geom("knife_handle", "knife/handle", "box", k.handle_center(), eye,
              np.array([k.handle_width, k.handle_length, k.handle_height]) / 2, (0.15, 0.10, 0.08, 1.0)),
        _geom(EDGE_GEOM, "knife/edge_disk", "cylinder", np.array([0.0, yc, zc]), Z_TO_X,
              [k.belly_radius, k.thickness / 2, 0.0], (1.0, 0.3, 0.3, 0.15), role="collision"),
    ))
    spine_z = scene.spine_offset()
    sites = {"wrist": (KNIFE_BODY, k.sensor_face), "knife_frame": (KNIFE_BODY, np.array([0.0, 0.0, -spine_z])),
             "knife_tip": (KNIFE_BODY, np.array([0.0, *k.tip])),
             "knife_heel": (KNIFE_BODY, np.array([0.0, *k.heel_edge])), "flange": (None, np.zeros(3))}
    return ModelSpec(
        name=scene.name, profile=scene.profile, link=scene.knife_link,
        replaced_links=tuple(replaced_links(scene.profile, scene.knife_link)), tool_frame=scene.knife_frame(),
        bodies=(sensor, knife), sites=sites, world=tuple(world_shapes(scene)), board=scene.board,
        contact=scene.contact, sensor=scene.sensor, physics=scene.physics, reflex=scene.reflex,
        tool_gravity_compensated=scene.tool_gravity_compensated, start=start_target(scene),
        values=dict(scene.values), food=food_spec(scene))


def _bare_spec(scene: Scene) -> ModelSpec:
    """A scene without a knife: no tool bodies; the ``flange`` and ``wrist`` sites at the tool
    link's frame (:func:`vmdsl.sim.scene.tool_frame`), the wrist sensor measuring what the
    links beyond the last joint exert there; the start pose as joint angles (or by IK onto the
    board, which needs the knife: the scene's ``start.q`` then)."""
    rot, pos = scene.knife_frame()
    sites = {"flange": (None, pos), "wrist": (None, pos)}
    return ModelSpec(
        name=scene.name, profile=scene.profile, link=scene.knife_link,
        replaced_links=tuple(replaced_links(scene.profile, scene.knife_link)), tool_frame=(rot, pos),
        bodies=(), sites=sites, world=tuple(world_shapes(scene)), board=scene.board,
        contact=scene.contact, sensor=scene.sensor, physics=scene.physics, reflex=scene.reflex,
        tool_gravity_compensated=scene.tool_gravity_compensated, start=start_target(scene),
        values=dict(scene.values), food=None)


def food_spec(scene: Scene) -> FoodSpec | None:
    """The scene's cutting-model food with the knife's edge in the knife body's frame (the
    spine frame S), or None."""
    placed = scene.food.cutting if scene.food is not None else None
    if placed is None:
        return None
    return FoodSpec(placed, KnifeEdge(scene.knife, EDGE_POINTS).local)


#: Rotation taking a shape's local z axis onto the parent's x axis (the edge disk's axis).
Z_TO_X = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _geom(geom: str, shape: str, kind: str, pos, rot, size, rgba, *, role: str = "visual",
          vertices=None, faces=None) -> Shape:
    return Shape(geom, kind, None, np.asarray(pos, dtype=float), rot, np.asarray(size, dtype=float), rgba,
                 vertices=vertices, faces=faces, tags={"role": role, "geom": geom, "shape": shape})


#: The floor of a scene without a board: a square [m] under the robot's base, top at z = 0.
FLOOR_SIZE, FLOOR_THICKNESS = 2.0, 0.01


def world_shapes(scene: Scene) -> list[Shape]:
    """Board, riser (when raised) and food region: boxes fixed to the world; ``tags["role"]``
    ``visual`` or ``food_region``. Without a board: the floor (visual)."""
    b, f = scene.board, scene.food
    eye = np.eye(3)
    if b is None:
        return [Shape("floor", "box", None, np.array([0.0, 0.0, -FLOOR_THICKNESS / 2]), eye,
                      np.array([FLOOR_SIZE / 2, FLOOR_SIZE / 2, FLOOR_THICKNESS / 2]), (0.55, 0.55, 0.52, 1.0),
                      tags={"role": "visual"})]
    out = [Shape("board", "box", None, np.array([b.center[0], b.center[1], b.height_offset + b.size[2] / 2]),
                 eye, np.array(b.size) / 2, (0.76, 0.60, 0.42, 1.0), tags={"role": "visual", "collides": True})]
    if b.height_offset > 1e-9:
        out.append(Shape("board/riser", "box", None, np.array([b.center[0], b.center[1], b.height_offset / 2]), eye,
                         np.array([b.size[0] / 2, b.size[1] / 2, b.height_offset / 2]),
                         (0.55, 0.45, 0.35, 1.0), tags={"role": "visual"}))
    out.append(Shape("food_region", "box", None, f.position, eye, np.array(f.size) / 2,
                     (0.3, 0.8, 0.3, 0.35), tags={"role": "food_region", "physics": False}))
    return out


def replaced_links(profile: RobotProfile, link: str) -> list[str]:
    """URDF links below ``link`` (the Franka hand and fingers): the tool replaces them, so the
    plant, its pinocchio model and recordings leave them out."""
    root = ET.parse(profile.urdf_path).getroot()
    children: dict[str, list[str]] = {}
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is not None and child is not None:
            children.setdefault(parent.get("link"), []).append(child.get("link"))
    out, stack = [], [link]
    while stack:
        for child in children.get(stack.pop(), []):
            out.append(child)
            stack.append(child)
    return out


# --------------------------------------------------------------------------------------------
# The start target


def tilt_rotation(tilt: float) -> np.ndarray:
    """Rotation about x lowering the +y axis (the tip) by ``tilt`` [rad]."""
    c, s = math.cos(tilt), math.sin(tilt)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def yaw_rotation(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def start_target(scene: Scene) -> StartTarget:
    """The knife frame K at the start: world-aligned but for a heading of ``start.yaw`` [rad]
    about world z and a tilt of ``start.tilt`` [rad] about its x axis (tip down); its origin in
    the slicing plane x = ``slice.x0``, the edge's lowest point above the food region's centre
    line (y) and ``start.clearance`` [m] above :func:`rest_surface` (z), the whole edge over
    the board. The IK seed is ``start.seed``. A scene's start pose in joint angles
    (``start.q``, or the profile's without a knife on a board) is taken as it is."""
    if scene.start_q:
        return StartTarget(None, None, q=tuple(scene.start_q))
    if scene.start_frame is not None:  # start.frame at start.position, start.rpy
        return StartTarget(scene.start_frame.rotation(), np.array(scene.start_frame.xyz, dtype=float),
                           tuple(scene.start.seed), frame=scene.profile.frame_spec(scene.start_frame.name))
    rot = yaw_rotation(scene.start.yaw) @ tilt_rotation(scene.start.tilt)
    edge = scene.knife.edge_points(200) + np.array([0.0, 0.0, scene.spine_offset()])
    edge_w = edge @ rot.T  # edge points relative to K's origin, world axes
    low = int(np.argmin(edge_w[:, 2]))
    board, food = scene.board, scene.food
    y = food.center[1] - edge_w[low, 1]
    lo = board.center[1] - board.size[1] / 2 - edge_w[:, 1].min()
    hi = board.center[1] + board.size[1] / 2 - edge_w[:, 1].max()
    if lo > hi:
        raise SceneError(
            f"the blade ({np.ptp(edge_w[:, 1]):.3f} m) is longer than the board "
            f"({board.size[1]:.3f} m along y)"
        )
    y = min(max(y, lo), hi)
    z = rest_surface(scene) + scene.start.clearance - edge_w[low, 2]
    return StartTarget(rot, np.array([scene.slice_x0, y, z]), tuple(scene.start.seed))


def rest_surface(scene: Scene) -> float:
    """World z [m] the start clearance is measured from: the board's top
    (``start.rest_on = "board"``) or the food region's (``"food"``, at least the board's)."""
    board, food = scene.board, scene.food
    return board.top if scene.start.rest_on == "board" else max(food.top, board.top)
