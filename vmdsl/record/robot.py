"""What a recording draws of the robot: link visuals, and link placements from pinocchio.

Each URDF joint becomes a transform from its parent link's frame to its child link's frame
(:class:`JointLink`, frame names = link names), computed by pinocchio from the robot's URDF
(:func:`robot_visuals`). A moving joint's transform over a run is exact and vectorised: for
a one-degree-of-freedom joint with a fixed motion axis (revolute, continuous, prismatic,
helical) the 4x4 placement is ``A + B sin(v) + C cos(v) + D v`` in the joint value ``v``;
pinocchio gives it at four values, and each joint's basis is checked against pinocchio at two
more before it is used (any other joint is evaluated by pinocchio at every sample).

Link visuals come from the URDF's ``<visual>`` (or ``<collision>``) elements: meshes
(:mod:`vmdsl.record.meshes`, simplified and cached) placed by the element's origin and
coloured by its material, primitives as :class:`~vmdsl.geometry.Shape`.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from vmdsl.geometry import Shape
from vmdsl.record.columns import RecordError, rotation_quaternions
from vmdsl.record.meshes import NO_COLOUR, MeshBundle, MeshPart, floats, rgba255
from vmdsl.robots import RobotProfile, rpy_matrix

BASIS_VALUES = (0.0, math.pi / 2, math.pi, -math.pi / 2)
"""Joint values [rad or m] at which pinocchio gives a joint's placement basis."""

CHECK_VALUES = (0.7, -2.3)
"""Joint values at which the basis is compared with pinocchio (to 1e-12)."""


@dataclass
class LinkVisual:
    """What is drawn for one link: meshes, primitives (as :class:`Shape`), or nothing."""

    link: str
    parts: list[MeshPart] = field(default_factory=list)
    shapes: list[Shape] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # mesh files that could not be loaded


@dataclass
class JointLink:
    """A URDF joint as a transform from link ``parent`` to link ``child``.

    value: the joint's value when it does not follow the run (a fixed or locked joint, or no
    ``q`` in the log) [rad or m]; column: its index among the profile's joints (the log's
    ``q`` column), None for a joint that never moves; placement(values) -> (n, 4, 4)."""

    name: str
    parent: str
    child: str
    column: int | None
    value: float
    placement: Callable[[np.ndarray], np.ndarray]

    def transforms(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Translations (n, 3) [m] and quaternions (n, 4) (x, y, z, w) at ``values``."""
        h = self.placement(np.atleast_1d(np.asarray(values, dtype=float)))
        return h[:, :3, 3], rotation_quaternions(h[:, :3, :3])


@dataclass
class RobotVisuals:
    """The parts of a robot a recording draws: the root link (the world frame), the joints
    and each link's visuals."""

    name: str
    root: str
    joints: list[JointLink]
    visuals: list[LinkVisual]

    def child_offsets(self, link: str) -> list[np.ndarray]:
        """Origins [m] of the child links of ``link`` in its frame, at the joints' values."""
        return [j.placement(np.array([j.value]))[0, :3, 3] for j in self.joints
                if j.parent == link]


NO_VISUALS = RobotVisuals("none", "", [], [])
"""What is drawn of a mechanism without a robot."""


@functools.lru_cache(maxsize=8)
def _urdf_model(urdf: str):
    """The URDF's full pinocchio model (no joint locked: its frames keep the URDF's tree)."""
    import pinocchio as pin

    return pin.buildModelFromUrdf(urdf)


_VISUALS: dict[tuple, RobotVisuals] = {}


def robot_visuals(profile: RobotProfile, meshes: str = "visual") -> RobotVisuals:
    """The joints and link visuals of ``profile``'s URDF, kept per process: ``meshes`` is
    ``visual``, ``collision`` or ``none`` (joints only)."""
    if meshes not in ("visual", "collision", "none"):
        raise RecordError(f"robot_meshes must be 'visual', 'collision' or 'none', got {meshes!r}")
    if not str(profile.urdf_path):
        return NO_VISUALS
    key = (str(profile.urdf_path), meshes, tuple(profile.joint_names),
           tuple(sorted(profile.locked_joints.items())), tuple(np.asarray(profile.q_start)))
    if key not in _VISUALS:
        root, joints = joint_links(profile)
        visuals = link_visuals(profile, meshes) if meshes != "none" else []
        _VISUALS[key] = RobotVisuals(Path(profile.urdf_path).stem, root, joints, visuals)
    return _VISUALS[key]


def joint_links(profile: RobotProfile) -> tuple[str, list[JointLink]]:
    """The root link and every URDF joint of ``profile`` as a link-to-link transform, read from
    the frames of the URDF's pinocchio model (each link's frame hangs from its joint's frame,
    which hangs from the parent link's)."""
    import pinocchio as pin

    try:
        model = _urdf_model(str(profile.urdf_path))
    except (RuntimeError, ValueError) as exc:
        raise RecordError(f"cannot read URDF {profile.urdf_path}: {exc}") from None
    names = list(profile.joint_names)
    frames = model.frames
    root, joints = "", []
    for frame in frames:
        if frame.type != pin.FrameType.BODY:
            continue
        joint = frames[frame.parentFrame]
        if joint.type not in (pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT) or \
                joint.name == "universe":
            root = root or frame.name
            continue
        parent = frames[joint.parentFrame]
        if joint.type == pin.FrameType.JOINT and joint.name in names:
            column = names.index(joint.name)
            value = float(profile.q_start[column])
        else:
            column = None
            value = float(profile.locked_joints.get(joint.name, 0.0))
        joints.append(JointLink(joint.name, parent.name, frame.name, column, value,
                                _placement(model, parent, frame)))
    return root, joints


def _placement(model, parent, child):
    """values (n,) -> (n, 4, 4) placements of frame ``child`` in frame ``parent``."""
    import pinocchio as pin

    left = parent.placement.inverse()
    if parent.parentJoint == child.parentJoint:  # a fixed joint
        fixed = (left * child.placement).homogeneous
        return lambda values: np.broadcast_to(fixed, (len(values), 4, 4)).copy()
    jid = int(child.parentJoint)
    joint = model.joints[jid]
    data = joint.createData()
    neutral = pin.neutral(model)

    def exact(value: float) -> np.ndarray:
        v = np.zeros(model.nv)
        v[joint.idx_v: joint.idx_v + joint.nv] = value
        joint.calc(data, pin.integrate(model, neutral, v))
        return (left * model.jointPlacements[jid] * data.M * child.placement).homogeneous

    def sampled(values: np.ndarray) -> np.ndarray:
        return np.array([exact(float(v)) for v in values]).reshape(-1, 4, 4)

    if joint.nv != 1:
        return sampled
    t0, t1, t2, t3 = (exact(v) for v in BASIS_VALUES)  # at 0, pi/2, pi, -pi/2
    a = (t1 + t3) / 2
    d = (t0 + t2 - 2 * a) / math.pi
    c = t0 - a
    b = t1 - a - d * math.pi / 2

    def basis(values: np.ndarray) -> np.ndarray:
        v = np.asarray(values, dtype=float)[:, None, None]
        return a + b * np.sin(v) + c * np.cos(v) + d * v

    checks = np.array(CHECK_VALUES)
    if np.abs(basis(checks) - sampled(checks)).max() > 1e-12:
        return sampled
    return basis


def link_visuals(profile: RobotProfile, which: str) -> list[LinkVisual]:
    """Per URDF link its ``which`` (``visual`` | ``collision``) geometry: meshes read once per
    robot (:class:`MeshBundle`), primitives as shapes."""
    urdf = Path(profile.urdf_path)
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise RecordError(f"cannot read URDF {urdf}: {exc}") from None
    materials = {m.get("name"): rgba255(floats(m.find("color").get("rgba"), (0.7, 0.7, 0.7, 1)))
                 for m in root.findall("material") if m.get("name") and m.find("color") is not None}
    links = list(root.iter("link"))
    files = []
    for ln in links:
        for g in ln.findall(f"{which}/geometry/mesh"):
            f = resolve_mesh(g.get("filename", ""), profile)
            if f is not None and f not in files:
                files.append(f)
    bundle = MeshBundle(files)
    visuals = [_link_visual(ln, which, profile, materials, bundle) for ln in links]
    bundle.save()
    return visuals


def _material(vis, materials) -> tuple[int, int, int, int] | None:
    """The colour a ``<visual>`` names (inline or by a top-level material), else None."""
    mat = vis.find("material")
    if mat is None:
        return None
    color = mat.find("color")
    if color is not None:
        return rgba255(floats(color.get("rgba"), (0.7, 0.7, 0.7, 1)))
    return materials.get(mat.get("name"), NO_COLOUR)


def _link_visual(link, which: str, profile, materials, bundle: MeshBundle) -> LinkVisual:
    out = LinkVisual(link.get("name"))
    for i, vis in enumerate(link.findall(which)):
        origin = vis.find("origin")
        xyz = floats(origin.get("xyz") if origin is not None else None, (0, 0, 0))
        rot = rpy_matrix(*floats(origin.get("rpy") if origin is not None else None, (0, 0, 0)))
        named = _material(vis, materials)
        geom = vis.find("geometry")
        if geom is None or len(geom) == 0:
            continue
        g = geom[0]
        if g.tag == "mesh":
            file = resolve_mesh(g.get("filename", ""), profile)
            parts = bundle.get(file) if file is not None else None
            if parts is None:
                out.missing.append(g.get("filename", ""))
                continue
            scale = np.broadcast_to(floats(g.get("scale"), (1, 1, 1)), (3,))
            for part in parts:
                colour = part.rgba if named is None or part.rgba != NO_COLOUR else named
                out.parts.append(MeshPart(((part.positions * scale) @ rot.T + xyz).astype(np.float32),
                                          part.triangles, (part.normals @ rot.T).astype(np.float32),
                                          colour))
        elif g.tag in ("box", "cylinder", "sphere", "capsule"):
            out.shapes.append(Shape(f"{which}_{i}", g.tag, out.link, xyz, rot, _primitive_size(g),
                                    tuple(c / 255 for c in named or NO_COLOUR)))
    return out


def _primitive_size(g) -> np.ndarray:
    """A URDF primitive's :class:`Shape` size: half sizes (box), radius (sphere), radius and
    half length (cylinder, capsule) [m]."""
    if g.tag == "box":
        return floats(g.get("size"), (0.1, 0.1, 0.1)) / 2
    if g.tag == "sphere":
        return np.array([float(g.get("radius", 0.05)), 0, 0])
    return np.array([float(g.get("radius", 0.05)), float(g.get("length", 0.1)) / 2, 0])


def resolve_mesh(filename: str, profile: RobotProfile) -> Path | None:
    """A URDF mesh URI as a file: ``package://pkg/rest`` under the profile's package dirs,
    ``file://`` absolute, relative names next to the URDF or under the profile's mesh root."""
    urdf = Path(profile.urdf_path)
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        tail = rest.partition("/")[2]
        candidates = [Path(d) / rest for d in profile.package_dirs]
        candidates += [Path(d) / tail for d in profile.package_dirs]
        candidates += [Path(profile.mesh_root) / tail]
    elif filename.startswith("file://"):
        candidates = [Path(filename[len("file://"):])]
    else:
        candidates = [urdf.parent / filename, Path(profile.mesh_root) / filename]
    return next((c for c in candidates if c.is_file()), None)
