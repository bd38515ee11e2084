"""Write a run as a rerun recording (``.rrd``) that replays without the simulator.

:func:`write_recording` takes a :class:`~vmdsl.runlog.RunLog`, the mechanism's
:class:`~vmdsl.record.layout.MechanismLayout`, the robot profile and the scene shapes, and
writes one file with a default blueprint. Everything time-varying goes through
``send_columns`` with prebuilt Arrow columns (one call per entity), so a 20 s run at 1 kHz
writes in a fraction of its simulation time. ``docs/recording.md`` lists the entity paths
and timelines.

The robot is drawn from its URDF: each link's visual meshes (``.dae``, ``.obj``, ``.stl``)
are read once, simplified by vertex clustering and cached on disk (see :func:`load_mesh`);
links are placed by named-frame transforms (frame name = URDF link name), one entity per
joint, computed here from the URDF joint origins and axes.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import uuid
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import pyarrow as pa

from vmdsl.geometry import Shape
from vmdsl.record.layout import (
    ELEMENT_QUANTITIES,
    Crossings,
    ElementSpec,
    MechanismLayout,
    energy_panels,
    energy_terms,
    entity_path,
)
from vmdsl.robots import RobotProfile, load_profile, rpy_matrix
from vmdsl.runlog import RunLog

MESH_CELL = 0.004
"""Vertex-clustering grid for robot meshes [m]; 4 mm keeps the FR3 recognisable with ~43k
triangles instead of ~230k."""

POINT_COLORS = {
    "robot": (255, 150, 30, 255),
    "virtual": (40, 200, 255, 255),
    "reference": (235, 70, 200, 255),
}
"""Point colours per kind (RGBA)."""

POINT_RADII = {"robot": 0.012, "virtual": 0.014, "reference": 0.010}
"""Point radii per kind [m]."""

ELEMENT_RADII = {"spring": 0.004, "damper": 0.0025, "follower": 0.0015}
"""Line radius per element category [m]; other categories use the spring radius."""

FORCE_RAMP = np.array(
    [[40, 60, 200], [30, 170, 230], [60, 200, 80], [250, 210, 40], [230, 40, 30]], dtype=float
)
"""Element colour ramp: no force (blue) ... largest |force| of the run (red)."""

ARROW_LENGTH = 0.15
"""Length of the longest force arrow of the run [m]."""

CONTACT_ARROW = 0.004
"""Length of the board's contact force arrow per newton [m/N] (25 N: 10 cm)."""

CONTACT_PATH = 1.0
"""The contact's path along the blade spans this much of the recent run [s]."""

EVENT_LEVELS = {"switch": "INFO", "fault": "ERROR"}
"""TextLog level per event kind; other kinds are logged as DEBUG."""


class RecordError(Exception):
    """The recording cannot be written; the message says why."""


# ---------------------------------------------------------------------------------------------
# Arrow columns for send_columns (rerun's ComponentBatchLike / TimeColumnLike protocols)
# ---------------------------------------------------------------------------------------------


class _Column:
    """A prebuilt component column: what ``rr.send_columns`` needs, without conversions."""

    __slots__ = ("descriptor", "array")

    def __init__(self, descriptor, array: pa.Array) -> None:
        self.descriptor = descriptor
        self.array = array

    def component_descriptor(self):
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


class _Times:
    """A prebuilt index column (``sim_time`` durations or ``cycle`` sequence numbers)."""

    __slots__ = ("name", "array")

    def __init__(self, name: str, array: pa.Array) -> None:
        self.name = name
        self.array = array

    def timeline_name(self) -> str:
        return self.name

    def as_arrow_array(self) -> pa.Array:
        return self.array


def sim_times(t: np.ndarray) -> _Times:
    """``sim_time`` index column from times [s]."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return _Times("sim_time", pa.array(ns.astype("timedelta64[ns]"), pa.duration("ns")))


def cycle_numbers(k: np.ndarray) -> _Times:
    """``cycle`` index column from cycle (or crossing) numbers."""
    return _Times("cycle", pa.array(np.asarray(k, dtype=np.int64), pa.int64()))


_SPECS: dict[tuple[str, str], tuple[Any, pa.DataType]] = {}

_SAMPLES: dict[str, dict[str, Any]] = {
    "Points3D": dict(positions=np.zeros((1, 3)), colors=[(0, 0, 0, 255)], radii=[0.1],
                     labels=["a"], show_labels=[False]),
    "LineStrips3D": dict(strips=[np.zeros((2, 3))], colors=[(0, 0, 0, 255)], radii=[0.1],
                         labels=["a"], show_labels=[False]),
    "Arrows3D": dict(origins=np.zeros((1, 3)), vectors=np.ones((1, 3)), colors=[(0, 0, 0, 255)],
                     radii=[0.1]),
    "Scalars": dict(scalars=np.zeros((1, 1))),
    "SeriesLines": dict(names=["a"], interpolation_mode=["StepAfter"]),
    "SeriesPoints": dict(names=["a"], markers=["Circle"], marker_sizes=[1.0]),
    "TextLog": dict(text=["a"], level=["INFO"]),
    "StateChange": dict(state=["a"]),
    "Points2D": dict(positions=np.zeros((1, 2)), colors=[(0, 0, 0, 255)], radii=[0.1]),
    "Transform3D": dict(translation=np.zeros((1, 3)), quaternion=[(0, 0, 0, 1)],
                        parent_frame=["a"], child_frame=["b"]),
    "CoordinateFrame": dict(frame=["a"]),
    "Mesh3D": dict(vertex_positions=np.zeros((1, 3)), vertex_normals=np.zeros((1, 3)),
                   triangle_indices=np.zeros((1, 3), dtype=np.uint32),
                   albedo_factor=[(0, 0, 0, 255)]),
}
"""One sample value per component the recorder sends, to read descriptors and types."""


def _spec(archetype: str, component: str):
    """(descriptor, list type) of ``archetype``'s ``component``, read once from rerun."""
    key = (archetype, component)
    if key not in _SPECS:
        import rerun as rr

        cls = getattr(rr, archetype)
        sample = _SAMPLES[archetype]
        if archetype == "Mesh3D":
            batches = [c.partition([1]) for c in cls(**{k: v for k, v in sample.items()})
                       .as_component_batches()]
        else:
            batches = list(cls.columns(**sample))
        for col in batches:
            desc = col.component_descriptor()
            _SPECS[(archetype, desc.component.split(":")[-1])] = (desc, col.as_arrow_array().type)
    return _SPECS[key]


@functools.cache
def numpy_dtype(arrow_type: pa.DataType) -> np.dtype:
    """The numpy dtype of a primitive arrow type (float32, uint32, ...), without pandas."""
    return pa.array([], type=arrow_type).to_numpy().dtype


def static_columns(archetype: str, **fields) -> list[_Column]:
    """One row of ``archetype`` components: lists of primitive values (strings, packed
    colours, radii, enum numbers) or (k, d) arrays for fixed-size vectors."""
    cols = []
    for name, values in fields.items():
        desc, typ = _spec(archetype, name)
        item = typ.value_type
        if pa.types.is_fixed_size_list(item):
            arr = np.ascontiguousarray(values, dtype=numpy_dtype(item.value_type))
            k = arr.shape[0]
            inner = pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), type=item)
        else:
            k = len(values)
            inner = pa.array(list(values), type=item)
        cols.append(_Column(desc, pa.ListArray.from_arrays(
            pa.array([0, k], pa.int32()), inner, type=typ)))
    return cols


_OFFSETS: dict[tuple[int, int], pa.Array] = {}


def _offsets(n_rows: int, per_row: int = 1) -> pa.Array:
    """List offsets for ``n_rows`` rows of ``per_row`` items (cached: batches repeat sizes)."""
    key = (n_rows, per_row)
    arr = _OFFSETS.get(key)
    if arr is None:
        arr = pa.array(np.arange(n_rows + 1, dtype=np.int32) * per_row, pa.int32())
        if len(_OFFSETS) < 256:
            _OFFSETS[key] = arr
    return arr


def fixed_column(archetype: str, component: str, values: np.ndarray) -> _Column:
    """One fixed-size vector per row: ``values`` (n, k), e.g. Points3D positions."""
    desc, typ = _spec(archetype, component)
    fsl = typ.value_type
    values = np.ascontiguousarray(values, dtype=numpy_dtype(fsl.value_type))
    n = values.shape[0]
    inner = pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), type=fsl)
    return _Column(desc, pa.ListArray.from_arrays(_offsets(n), inner, type=typ))


def scalar_column(archetype: str, component: str, values: np.ndarray) -> _Column:
    """``values`` (n,) or (n, k): k primitive values per row (Scalars, colours, radii)."""
    desc, typ = _spec(archetype, component)
    values = np.asarray(values)
    n = values.shape[0]
    per = 1 if values.ndim == 1 else values.shape[1]
    dtype = numpy_dtype(typ.value_type)
    flat = pa.array(np.ascontiguousarray(values).reshape(-1).astype(dtype))
    return _Column(desc, pa.ListArray.from_arrays(_offsets(n, per), flat, type=typ))


def text_column(archetype: str, component: str, values: Sequence[str]) -> _Column:
    """One string per row."""
    desc, typ = _spec(archetype, component)
    flat = pa.array(list(values), pa.string())
    return _Column(desc, pa.ListArray.from_arrays(_offsets(len(values)), flat, type=typ))


def segment_column(a: np.ndarray, b: np.ndarray) -> _Column:
    """One 2-point line strip per row, from ``a`` (n, 3) to ``b`` (n, 3)."""
    desc, typ = _spec("LineStrips3D", "strips")
    strip_type = typ.value_type
    n = a.shape[0]
    pts = np.empty((n, 2, 3), dtype=np.float32)
    pts[:, 0] = a
    pts[:, 1] = b
    inner = pa.FixedSizeListArray.from_arrays(pa.array(pts.reshape(-1)), type=strip_type.value_type)
    strips = pa.ListArray.from_arrays(_offsets(n, 2), inner, type=strip_type)
    return _Column(desc, pa.ListArray.from_arrays(_offsets(n), strips, type=typ))


def ragged_column(archetype: str, component: str, values: np.ndarray, counts: np.ndarray) -> _Column:
    """``counts[i]`` fixed-size vectors in row i (0 clears the entity there), taken in order
    from ``values`` (sum(counts), k), e.g. Points3D positions present only on some rows."""
    desc, typ = _spec(archetype, component)
    fsl = typ.value_type
    values = np.ascontiguousarray(values, dtype=numpy_dtype(fsl.value_type)).reshape(-1)
    inner = pa.FixedSizeListArray.from_arrays(pa.array(values), type=fsl)
    offsets = pa.array(np.concatenate([[0], np.cumsum(counts)]).astype(np.int32), pa.int32())
    return _Column(desc, pa.ListArray.from_arrays(offsets, inner, type=typ))


def strip_column(strips: Sequence[np.ndarray]) -> _Column:
    """One line strip per row through the (k_i, 3) points ``strips[i]``; a row with fewer
    than two points has none."""
    desc, typ = _spec("LineStrips3D", "strips")
    strip_type = typ.value_type
    kept = [np.asarray(p, dtype=np.float32).reshape(-1, 3) for p in strips]
    per_row = np.array([1 if len(p) >= 2 else 0 for p in kept])
    points = [p for p in kept if len(p) >= 2]
    flat = np.concatenate(points).reshape(-1) if points else np.zeros(0, np.float32)
    inner = pa.FixedSizeListArray.from_arrays(pa.array(flat), type=strip_type.value_type)
    point_offsets = np.concatenate([[0], np.cumsum([len(p) for p in points])]).astype(np.int32)
    lines = pa.ListArray.from_arrays(pa.array(point_offsets, pa.int32()), inner, type=strip_type)
    row_offsets = np.concatenate([[0], np.cumsum(per_row)]).astype(np.int32)
    return _Column(desc, pa.ListArray.from_arrays(pa.array(row_offsets, pa.int32()), lines, type=typ))


def pack_rgba(rgba: np.ndarray) -> np.ndarray:
    """(n, 4) uint8-range colours -> rerun's packed uint32 0xRRGGBBAA."""
    c = np.asarray(rgba).astype(np.uint32)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3]


def force_colors(magnitude: np.ndarray, scale: float) -> np.ndarray:
    """Packed colours along :data:`FORCE_RAMP` for ``magnitude / scale`` in [0, 1]."""
    x = np.clip(np.nan_to_num(magnitude / scale if scale > 0 else magnitude * 0), 0, 1)
    pos = x * (len(FORCE_RAMP) - 1)
    i = np.minimum(pos.astype(int), len(FORCE_RAMP) - 2)
    w = (pos - i)[:, None]
    rgb = FORCE_RAMP[i] * (1 - w) + FORCE_RAMP[i + 1] * w
    rgba = np.column_stack([np.round(rgb), np.full(len(x), 255)])
    return pack_rgba(rgba)
# ---------------------------------------------------------------------------------------------
# Robot model: URDF visuals as compact meshes, joints as named-frame transforms
# ---------------------------------------------------------------------------------------------

MESH_CACHE_VERSION = 2


@dataclass
class MeshPart:
    """One single-colour triangle mesh in its link frame.

    positions: (v, 3) float32 [m]; triangles: (f, 3) uint32; normals: (v, 3) float32;
    rgba: colour, 0..255.
    """

    positions: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    rgba: tuple[int, int, int, int]


@dataclass
class LinkVisual:
    """What is drawn for one link: meshes, primitives (as :class:`Shape`), or nothing."""

    link: str
    parts: list[MeshPart] = field(default_factory=list)
    shapes: list[Shape] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # mesh files that could not be loaded


@dataclass
class JointSpec:
    """A URDF joint: origin (xyz [m], rpy [rad]) and axis in the parent frame."""

    name: str
    kind: str  # revolute | continuous | prismatic | fixed | ...
    parent: str
    child: str
    xyz: np.ndarray
    rpy: np.ndarray
    axis: np.ndarray


@dataclass
class RobotModel:
    """The parts of a URDF the recorder draws."""

    name: str
    root: str
    joints: list[JointSpec]
    visuals: list[LinkVisual]


def rotation_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix -> quaternion (x, y, z, w)."""
    m = np.asarray(rot, dtype=float).reshape(3, 3)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) xyzw quaternions."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def joint_transforms(joint: JointSpec, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parent-from-child transforms of a joint at ``values`` [rad or m], as URDF defines them
    (origin, then motion about/along ``axis``): translations (k, 3) [m], quaternions (k, 4) xyzw.
    """
    values = np.atleast_1d(np.asarray(values, dtype=float))
    rot0 = rpy_matrix(*joint.rpy)
    q0 = rotation_to_quaternion(rot0)
    k = values.shape[0]
    trans = np.broadcast_to(joint.xyz, (k, 3)).copy()
    quat = np.broadcast_to(q0, (k, 4)).copy()
    axis = joint.axis / (np.linalg.norm(joint.axis) or 1.0)
    if joint.kind in ("revolute", "continuous"):
        half = values / 2
        qa = np.column_stack([axis[0] * np.sin(half), axis[1] * np.sin(half),
                              axis[2] * np.sin(half), np.cos(half)])
        quat = _quat_mul(quat, qa)
    elif joint.kind == "prismatic":
        trans = trans + values[:, None] * (rot0 @ axis)[None, :]
    return trans, quat


def _floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    if not text:
        return np.array(default, dtype=float)
    return np.array([float(v) for v in text.split()], dtype=float)


def load_robot_model(profile: RobotProfile, meshes: str = "visual") -> RobotModel:
    """Read the URDF of ``profile``: joints, and per link the ``visual`` or ``collision``
    geometry (``meshes="none"`` keeps only the joints). Meshes are simplified and cached,
    per file (:func:`load_mesh`) and per robot (one bundle file read at once)."""
    if meshes not in ("visual", "collision", "none"):
        raise RecordError(f"robot_meshes must be 'visual', 'collision' or 'none', got {meshes!r}")
    urdf = Path(profile.urdf_path)
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise RecordError(f"cannot read URDF {urdf}: {exc}") from None
    materials: dict[str, tuple[int, int, int, int]] = {}
    for mat in root.findall("material"):
        color = mat.find("color")
        if mat.get("name") and color is not None:
            materials[mat.get("name")] = _rgba255(_floats(color.get("rgba"), (0.7, 0.7, 0.7, 1)))
    joints: list[JointSpec] = []
    children: set[str] = set()
    for el in root.iter("joint"):
        origin = el.find("origin")
        axis = el.find("axis")
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None:
            continue
        joints.append(
            JointSpec(
                name=el.get("name", ""),
                kind=el.get("type", "fixed"),
                parent=parent.get("link"),
                child=child.get("link"),
                xyz=_floats(origin.get("xyz") if origin is not None else None, (0, 0, 0)),
                rpy=_floats(origin.get("rpy") if origin is not None else None, (0, 0, 0)),
                axis=_floats(axis.get("xyz") if axis is not None else None, (1, 0, 0)),
            )
        )
        children.add(child.get("link"))
    links = [el for el in root.iter("link")]
    roots = [ln.get("name") for ln in links if ln.get("name") not in children]
    visuals: list[LinkVisual] = []
    if meshes != "none":
        files = []
        for ln in links:
            for vis in ln.findall(meshes):
                g = vis.find("geometry/mesh")
                if g is not None:
                    f = _resolve_mesh(g.get("filename", ""), profile, urdf)
                    if f is not None and f not in files:
                        files.append(f)
        bundle = _MeshBundle(files)
        for ln in links:
            visuals.append(_link_visual(ln, meshes, profile, urdf, materials, bundle))
        bundle.save()
    return RobotModel(root.get("name", urdf.stem), roots[0] if roots else "", joints, visuals)


def _rgba255(rgba: np.ndarray) -> tuple[int, int, int, int]:
    rgba = np.clip(np.asarray(rgba, dtype=float).ravel(), 0, 1)
    if rgba.size == 3:
        rgba = np.append(rgba, 1.0)
    return tuple(int(round(v * 255)) for v in rgba[:4])


def _link_visual(link, which: str, profile, urdf: Path, materials, bundle) -> LinkVisual:
    out = LinkVisual(link.get("name"))
    for i, vis in enumerate(link.findall(which)):
        origin = vis.find("origin")
        xyz = _floats(origin.get("xyz") if origin is not None else None, (0, 0, 0))
        rpy = _floats(origin.get("rpy") if origin is not None else None, (0, 0, 0))
        rot = rpy_matrix(*rpy)
        rgba = (180, 180, 180, 255)
        mat = vis.find("material")
        if mat is not None:
            color = mat.find("color")
            if color is not None:
                rgba = _rgba255(_floats(color.get("rgba"), (0.7, 0.7, 0.7, 1)))
            elif mat.get("name") in materials:
                rgba = materials[mat.get("name")]
        geom = vis.find("geometry")
        if geom is None or len(geom) == 0:
            continue
        g = geom[0]
        name = f"{which}_{i}"
        if g.tag == "mesh":
            file = _resolve_mesh(g.get("filename", ""), profile, urdf)
            scale = _floats(g.get("scale"), (1, 1, 1))
            if scale.size == 1:
                scale = np.repeat(scale, 3)
            parts = bundle.get(file) if file is not None else None
            if parts is None:
                out.missing.append(g.get("filename", ""))
                continue
            for part in parts:
                pos = (part.positions * scale) @ rot.T + xyz
                nrm = part.normals @ rot.T
                color = part.rgba if mat is None or part.rgba != (180, 180, 180, 255) else rgba
                out.parts.append(
                    MeshPart(pos.astype(np.float32), part.triangles, nrm.astype(np.float32), color)
                )
        elif g.tag in ("box", "cylinder", "sphere", "capsule"):
            if g.tag == "box":
                size = _floats(g.get("size"), (0.1, 0.1, 0.1)) / 2
            elif g.tag == "sphere":
                size = np.array([float(g.get("radius", 0.05)), 0, 0])
            else:
                size = np.array([float(g.get("radius", 0.05)), float(g.get("length", 0.1)) / 2, 0])
            out.shapes.append(
                Shape(name, g.tag, out.link, xyz, rot, size, tuple(c / 255 for c in rgba))
            )
    return out


def _resolve_mesh(filename: str, profile, urdf: Path) -> Path | None:
    """A URDF mesh URI as a file: ``package://pkg/rest`` under the profile's package dirs,
    ``file://`` absolute, relative names next to the URDF or under the profile's mesh root."""
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        candidates = [Path(d) / rest for d in profile.package_dirs]
        pkg, _, tail = rest.partition("/")
        candidates += [Path(d) / tail for d in profile.package_dirs]
        candidates += [Path(profile.mesh_root) / tail]
    elif filename.startswith("file://"):
        candidates = [Path(filename[len("file://"):])]
    else:
        candidates = [urdf.parent / filename, Path(profile.mesh_root) / filename]
    for c in candidates:
        if c.is_file():
            return c
    return None


# --- mesh files -------------------------------------------------------------------------------

_MESH_MEMO: dict[tuple, list[MeshPart] | None] = {}


def mesh_cache_dir() -> Path:
    """Where simplified meshes are cached: ``$VMDSL_CACHE_DIR/meshes``, else
    ``$XDG_CACHE_HOME/vmdsl/meshes`` (default ``~/.cache/vmdsl/meshes``)."""
    base = os.environ.get("VMDSL_CACHE_DIR")
    if base:
        return Path(base) / "meshes"
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "vmdsl" / "meshes"


def load_mesh(path: Path, cell: float = MESH_CELL) -> list[MeshPart] | None:
    """Triangle meshes of an ``.stl``, ``.obj`` or ``.dae`` file, one part per colour,
    simplified by vertex clustering on a ``cell`` [m] grid (0 keeps every triangle).

    The result is kept in memory and in :func:`mesh_cache_dir` (keyed by path, size, mtime and
    cell), so a robot's meshes are parsed once per machine. None if the file cannot be read.
    """
    path = Path(path)
    try:
        st = path.stat()
    except OSError:
        return None
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, float(cell), MESH_CACHE_VERSION)
    if key in _MESH_MEMO:
        return _MESH_MEMO[key]
    digest = hashlib.sha1(repr(key).encode()).hexdigest()[:20]
    cache = mesh_cache_dir() / f"{path.stem}-{digest}.npz"
    parts = _read_cached(cache)
    if parts is None:
        try:
            raw = _read_mesh_file(path)
        except (OSError, ValueError, ET.ParseError, IndexError, KeyError):
            raw = None
        if raw is None:
            _MESH_MEMO[key] = None
            return None
        parts = []
        for pos, tri, rgba in raw:
            if cell > 0:
                pos, tri = simplify_mesh(pos, tri, cell)
            if len(tri) == 0:
                continue
            parts.append(MeshPart(pos.astype(np.float32), tri.astype(np.uint32),
                                  vertex_normals(pos, tri).astype(np.float32), rgba))
        _write_cached(cache, parts)
    _MESH_MEMO[key] = parts
    return parts


class _MeshBundle:
    """All mesh files of one robot in one cache file (one read instead of one per mesh):
    ``robot-<digest>.npz`` keyed by every file's path, size and mtime, the cell size and
    :data:`MESH_CACHE_VERSION`; missing or stale bundles are rebuilt through
    :func:`load_mesh`."""

    def __init__(self, files: Sequence[Path], cell: float = MESH_CELL) -> None:
        self.files = [Path(f) for f in files]
        self.cell = cell
        stats = []
        for f in self.files:
            try:
                st = f.stat()
                stats.append((str(f.resolve()), st.st_size, st.st_mtime_ns))
            except OSError:
                stats.append((str(f), -1, -1))
        key = repr((stats, float(cell), MESH_CACHE_VERSION))
        self.path = mesh_cache_dir() / f"robot-{hashlib.sha1(key.encode()).hexdigest()[:20]}.npz"
        self.parts: dict[str, list[MeshPart] | None] = {}
        self.loaded = self._load()

    def get(self, file: Path) -> list[MeshPart] | None:
        name = str(Path(file))
        if name not in self.parts:
            self.parts[name] = load_mesh(file, self.cell)
        return self.parts[name]

    def _load(self) -> bool:
        if not self.path.is_file():
            return False
        try:
            with np.load(self.path) as z:
                table = z["table"]  # per part: file index, vertices, triangles, rgba
                pos, tri, nrm = z["pos"], z["tri"], z["nrm"]
                names = json.loads(bytes(z["names"]).decode())
        except (OSError, ValueError, KeyError):
            return False
        for name in names:
            self.parts[name] = []
        v0 = t0 = 0
        for fi, nv, nt, rgba in table:
            rgba = int(rgba)
            color = ((rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255, rgba & 255)
            self.parts[names[fi]].append(MeshPart(pos[v0: v0 + nv], tri[t0: t0 + nt],
                                                  nrm[v0: v0 + nv], color))
            v0, t0 = v0 + nv, t0 + nt
        return True

    def save(self) -> None:
        if self.loaded or not self.parts or any(v is None for v in self.parts.values()):
            return  # a missing mesh is looked for again next time
        names = list(self.parts)
        rows, pos, tri, nrm = [], [], [], []
        for fi, name in enumerate(names):
            for part in self.parts[name]:
                rgba = pack_rgba(np.array([part.rgba]))[0]
                rows.append((fi, len(part.positions), len(part.triangles), int(rgba)))
                pos.append(part.positions)
                tri.append(part.triangles)
                nrm.append(part.normals)
        arrays = {
            "table": np.array(rows, dtype=np.int64).reshape(-1, 4),
            "pos": np.concatenate(pos) if pos else np.zeros((0, 3), np.float32),
            "tri": np.concatenate(tri) if tri else np.zeros((0, 3), np.uint32),
            "nrm": np.concatenate(nrm) if nrm else np.zeros((0, 3), np.float32),
            "names": np.frombuffer(json.dumps(names).encode(), dtype=np.uint8),
        }
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez(tmp, **arrays)
            os.replace(tmp, self.path)
        except OSError:
            pass


def _read_cached(cache: Path) -> list[MeshPart] | None:
    if not cache.is_file():
        return None
    try:
        with np.load(cache) as z:
            n = int(z["n"])
            return [
                MeshPart(z[f"p{i}"], z[f"t{i}"], z[f"n{i}"], tuple(int(c) for c in z[f"c{i}"]))
                for i in range(n)
            ]
    except (OSError, ValueError, KeyError):
        return None


def _write_cached(cache: Path, parts: list[MeshPart]) -> None:
    arrays = {"n": np.array(len(parts))}
    for i, p in enumerate(parts):
        arrays.update({f"p{i}": p.positions, f"t{i}": p.triangles, f"n{i}": p.normals,
                       f"c{i}": np.array(p.rgba, dtype=np.uint8)})
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, cache)
    except OSError:
        pass  # a read-only cache only costs time


def _read_mesh_file(path: Path) -> list[tuple[np.ndarray, np.ndarray, tuple]] | None:
    suffix = path.suffix.lower()
    grey = (180, 180, 180, 255)
    if suffix == ".stl":
        pos, tri = _read_stl(path)
        return [(pos, tri, grey)]
    if suffix == ".obj":
        pos, tri = _read_obj(path)
        return [(pos, tri, grey)]
    if suffix == ".dae":
        return _read_dae(path)
    return None


def _read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    data = path.read_bytes()
    if len(data) >= 84:
        n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
        if 84 + 50 * n == len(data):
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            v = np.frombuffer(data, dtype=rec, count=n, offset=84)["v"].reshape(-1, 3)
            return _weld(v.astype(np.float64))
    text = data.decode("ascii", errors="replace")
    v = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    return _weld(np.array(v, dtype=float).reshape(-1, 3))


def _weld(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle soup (3k, 3) -> shared vertices and (k, 3) indices (corners equal to 1e-7 m
    are merged)."""
    if len(corners) == 0:
        return corners.reshape(0, 3), np.zeros((0, 3), dtype=np.int64)
    keys = np.round(corners * 1e7).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) < 9e18:
        flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, first, inv = np.unique(flat, return_index=True, return_inverse=True)
        return corners[first], inv.reshape(-1, 3)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    return uniq / 1e7, inv.reshape(-1, 3)


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    with open(path, errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append(line.split()[1:4])
            elif line.startswith("f "):
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                for k in range(1, len(idx) - 1):
                    faces.append((idx[0], idx[k], idx[k + 1]))
    pos = np.array(verts, dtype=float).reshape(-1, 3)
    tri = np.array(faces, dtype=np.int64).reshape(-1, 3)
    tri = np.where(tri > 0, tri - 1, tri + len(pos))
    return pos, tri


def _read_dae(path: Path) -> list[tuple[np.ndarray, np.ndarray, tuple]]:
    """The triangles of a COLLADA file, grouped by diffuse colour, in metres, z up.

    Reads ``<triangles>``/``<polylist>``/``<polygons>`` of every geometry instanced in the
    visual scene, node ``<matrix>``/``<translate>``/``<rotate>``/``<scale>`` transforms, the
    ``<unit meter>`` and ``<up_axis>`` of the asset, and phong/lambert diffuse colours.
    """
    tree = ET.parse(path)
    root = tree.getroot()
    ns = root.tag[: root.tag.index("}") + 1] if root.tag.startswith("{") else ""

    def q(tag: str) -> str:
        return "/".join(ns + t for t in tag.split("/"))

    unit = root.find(q("asset/unit"))
    meter = float(unit.get("meter", 1.0)) if unit is not None else 1.0
    up = root.find(q("asset/up_axis"))
    up_axis = (up.text or "Z_UP").strip() if up is not None else "Z_UP"

    effects: dict[str, tuple] = {}
    for eff in root.iter(ns + "effect"):
        color = None
        for diffuse in eff.iter(ns + "diffuse"):
            c = diffuse.find(ns + "color")
            if c is not None and c.text:
                color = _rgba255(_floats(c.text, (0.7, 0.7, 0.7, 1)))
        effects[eff.get("id")] = color or (180, 180, 180, 255)
    materials: dict[str, tuple] = {}
    for mat in root.iter(ns + "material"):
        inst = mat.find(ns + "instance_effect")
        if inst is not None:
            materials[mat.get("id")] = effects.get(inst.get("url", "#")[1:], (180, 180, 180, 255))

    geometries: dict[str, list[tuple[np.ndarray, np.ndarray, str]]] = {}
    for geo in root.iter(ns + "geometry"):
        mesh = geo.find(ns + "mesh")
        if mesh is None:
            continue
        sources = {}
        for src in mesh.findall(ns + "source"):
            arr = src.find(ns + "float_array")
            acc = src.find(q("technique_common/accessor"))
            if arr is None or not arr.text:
                continue
            stride = int(acc.get("stride", 3)) if acc is not None else 3
            sources[src.get("id")] = _numbers(arr.text, float).reshape(-1, stride)
        vert_src = {}
        for v in mesh.findall(ns + "vertices"):
            for inp in v.findall(ns + "input"):
                if inp.get("semantic") == "POSITION":
                    vert_src[v.get("id")] = inp.get("source", "#")[1:]
        out = []
        for prim in list(mesh):
            tag = prim.tag[len(ns):]
            if tag not in ("triangles", "polylist", "polygons"):
                continue
            inputs = prim.findall(ns + "input")
            n_off = max(int(i.get("offset", 0)) for i in inputs) + 1
            vin = next((i for i in inputs if i.get("semantic") == "VERTEX"), None)
            if vin is None:
                continue
            pos = sources[vert_src.get(vin.get("source", "#")[1:], vin.get("source", "#")[1:])]
            voff = int(vin.get("offset", 0))
            ps = prim.findall(ns + "p")
            idx_all = [_numbers(p.text, np.int64) for p in ps if p.text]
            if not idx_all:
                continue
            if tag == "triangles":
                idx = np.concatenate(idx_all).reshape(-1, n_off)[:, voff]
                tri = idx.reshape(-1, 3)
            else:
                if tag == "polylist":
                    vc = prim.find(ns + "vcount")
                    counts = np.array(vc.text.split(), dtype=np.int64)
                    polys = np.split(np.concatenate(idx_all).reshape(-1, n_off)[:, voff],
                                     np.cumsum(counts)[:-1])
                else:
                    polys = [a.reshape(-1, n_off)[:, voff] for a in idx_all]
                tri = np.array([(pl[0], pl[k], pl[k + 1]) for pl in polys
                                for k in range(1, len(pl) - 1)], dtype=np.int64).reshape(-1, 3)
            out.append((pos[:, :3], tri, prim.get("material", "")))
        geometries[geo.get("id")] = out

    by_color: dict[tuple, list[tuple[np.ndarray, np.ndarray]]] = {}

    def visit(node, parent: np.ndarray) -> None:
        m = parent @ _node_matrix(node, ns)
        for inst in node.findall(ns + "instance_geometry"):
            binding = {
                im.get("symbol"): im.get("target", "#")[1:]
                for im in inst.iter(ns + "instance_material")
            }
            for pos, tri, symbol in geometries.get(inst.get("url", "#")[1:], []):
                color = materials.get(binding.get(symbol, symbol), (180, 180, 180, 255))
                p = pos @ m[:3, :3].T + m[:3, 3]
                by_color.setdefault(color, []).append((p, tri))
        for child in node.findall(ns + "node"):
            visit(child, m)

    base = np.eye(4) * meter
    base[3, 3] = 1.0
    if up_axis == "Y_UP":
        base = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]]) @ base
    elif up_axis == "X_UP":
        base = np.array([[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]) @ base
    for scene in root.iter(ns + "visual_scene"):
        for node in scene.findall(ns + "node"):
            visit(node, base)
    result = []
    for color, chunks in by_color.items():
        offsets = np.cumsum([0] + [len(p) for p, _ in chunks[:-1]])
        pos = np.concatenate([p for p, _ in chunks])
        tri = np.concatenate([t + o for (_, t), o in zip(chunks, offsets)])
        result.append((pos, tri, color))
    return result


def _numbers(text: str, dtype) -> np.ndarray:
    """Whitespace-separated numbers of an XML text node."""
    return np.fromstring(text, dtype=dtype, sep=" ")


def _node_matrix(node, ns: str) -> np.ndarray:
    m = np.eye(4)
    for el in node:
        tag = el.tag[len(ns):]
        vals = _floats(el.text, ())
        if tag == "matrix" and vals.size == 16:
            m = m @ vals.reshape(4, 4)
        elif tag == "translate" and vals.size == 3:
            t = np.eye(4)
            t[:3, 3] = vals
            m = m @ t
        elif tag == "scale" and vals.size == 3:
            m = m @ np.diag([*vals, 1.0])
        elif tag == "rotate" and vals.size == 4:
            axis = vals[:3] / (np.linalg.norm(vals[:3]) or 1.0)
            a = np.radians(vals[3])
            k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            r = np.eye(4)
            r[:3, :3] = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)
            m = m @ r
    return m


def simplify_mesh(pos: np.ndarray, tri: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge the vertices in each ``cell`` [m] grid cube into their mean,
    drop triangles that collapse and duplicates. Keeps the silhouette to about one cell."""
    pos = np.asarray(pos, dtype=float)
    tri = np.asarray(tri, dtype=np.int64)
    if len(tri) == 0:
        return pos[:0], tri
    keys = np.floor(pos / cell).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]  # one int per cell
    _, cluster, counts = np.unique(flat, return_inverse=True, return_counts=True)
    cluster = cluster.ravel()
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, cluster, pos)
    new_pos = sums / counts[:, None]
    t = cluster[tri]
    ok = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    t = t[ok]
    st = np.sort(t, axis=1)
    m = int(len(counts))
    if float(m) ** 3 < 9e18:
        _, first = np.unique((st[:, 0] * m + st[:, 1]) * m + st[:, 2], return_index=True)
    else:
        _, first = np.unique(st, axis=0, return_index=True)
    t = t[np.sort(first)]
    used, inv = np.unique(t.ravel(), return_inverse=True)
    return new_pos[used], inv.reshape(-1, 3)


def vertex_normals(pos: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (unit length; zero for unused vertices)."""
    pos = np.asarray(pos, dtype=float)
    a, b, c = pos[tri[:, 0]], pos[tri[:, 1]], pos[tri[:, 2]]
    u, v = b - a, c - a
    fn = np.column_stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
                          u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                          u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]])
    n = np.zeros_like(pos)
    for k in range(3):
        np.add.at(n, tri[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


# ---------------------------------------------------------------------------------------------
# Sampling, Poincaré crossings, event text
# ---------------------------------------------------------------------------------------------


def decimation_indices(t: np.ndarray, rate: float | None) -> np.ndarray:
    """Indices of the first sample in each ``1/rate`` [s] bucket of ``t`` (all indices when
    ``rate`` is None or 0). With 20,000 ticks at 1 kHz, ``rate=100`` keeps 2,000 rows."""
    t = np.asarray(t, dtype=float)
    n = t.shape[0]
    if n == 0 or not rate:
        return np.arange(n)
    if rate < 0:
        raise RecordError(f"a sample rate must be positive, got {rate} [Hz]")
    bucket = np.floor((t - t[0]) * rate + 1e-9).astype(np.int64)
    keep = np.ones(n, dtype=bool)
    keep[1:] = bucket[1:] != bucket[:-1]
    return np.flatnonzero(keep)


def poincare_crossings(
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray | None = None,
    angle: float | None = None,
    joint: int = 0,
) -> Crossings:
    """Times and states where joint ``joint`` passes ``angle`` [rad] upwards
    (q[k] < angle <= q[k+1]), linearly interpolated between ticks.

    ``angle`` None takes the middle of the joint's range over the run. ``dq`` None
    differentiates ``q`` numerically.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[:, None]
    if dq is None:
        dq = np.gradient(q, t, axis=0) if len(t) > 1 else np.zeros_like(q)
    dq = np.asarray(dq, dtype=float).reshape(q.shape)
    if len(t) < 2 or q.shape[1] <= joint:
        empty = np.zeros((0, q.shape[1] if q.ndim == 2 else 0))
        return Crossings(np.zeros(0), empty, empty.copy(), joint, float(angle or 0.0))
    x = q[:, joint]
    if angle is None:
        finite = x[np.isfinite(x)]
        angle = float((finite.min() + finite.max()) / 2) if finite.size else 0.0
    k = np.flatnonzero((x[:-1] < angle) & (x[1:] >= angle))
    w = ((angle - x[k]) / (x[k + 1] - x[k]))[:, None]
    tc = t[k] + w[:, 0] * (t[k + 1] - t[k])
    qc = q[k] + w * (q[k + 1] - q[k])
    dqc = dq[k] + w * (dq[k + 1] - dq[k])
    return Crossings(tc, qc, dqc, joint, float(angle))


def _as_crossings(crossings, log: RunLog, joint: int, angle: float | None) -> Crossings | None:
    if isinstance(crossings, Crossings):
        return crossings
    if crossings is None:
        if "q" not in log or len(log) < 2:
            return None
        q = log["q"]
        dq = log["dq"] if "dq" in log else None
        return poincare_crossings(log["t"], q, dq, angle, joint)
    if isinstance(crossings, Mapping):
        t = np.asarray(crossings["t"], dtype=float)
        if "q" in crossings:
            q = np.asarray(crossings["q"], dtype=float).reshape(len(t), -1)
            dq = np.asarray(crossings.get("dq", np.zeros_like(q)), dtype=float).reshape(q.shape)
        else:
            x = np.asarray(crossings["x"], dtype=float).reshape(len(t), -1)
            half = x.shape[1] // 2
            q, dq = x[:, :half], x[:, half: 2 * half]
        return Crossings(t, q, dq, int(crossings.get("joint", joint)),
                         float(crossings.get("angle", angle or 0.0)))
    rows = list(crossings)
    t = np.array([r[0] for r in rows], dtype=float)
    x = np.array([np.asarray(r[1], dtype=float) for r in rows]).reshape(len(rows), -1)
    half = x.shape[1] // 2
    return Crossings(t, x[:, :half], x[:, half: 2 * half], joint, float(angle or 0.0))


def _fmt(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    return str(value)


def event_text(event: Mapping[str, Any]) -> str:
    """The text logged for an event: ``switch cut -> raise | abs(p1.z - p2.z)=0.0093,
    delta1=0.01`` (then ``; key=value`` for any other keys, e.g. ``energy_jump``),
    ``fault: <reason>``, or ``<kind>: {json of the other keys}``."""
    kind = str(event.get("kind", "event"))
    if kind == "switch":
        text = f"switch {event.get('from', '?')} -> {event.get('to', '?')}"
        rule = event.get("rule")
        if rule and str(rule) != f"{event.get('from')} -> {event.get('to')}":
            text += f" (rule {rule})"
        guards = event.get("guards") or {}
        if guards:
            text += " | " + ", ".join(f"{k}={_fmt(v)}" for k, v in guards.items())
        extra = {k: v for k, v in event.items()
                 if k not in ("t", "kind", "rule", "from", "to", "guards")}
        if extra:
            text += " ; " + ", ".join(f"{k}={_fmt(v)}" for k, v in extra.items())
        return text
    if kind == "fault":
        return f"fault: {event.get('reason', 'unknown')}"
    rest = {k: v for k, v in event.items() if k not in ("t", "kind")}
    return f"{kind}: {json.dumps(rest, default=str, sort_keys=True)}"


def cut_frequency(events: Sequence[Mapping[str, Any]], duration: float,
                  cut: str = "cut", raise_: str = "raise") -> float:
    """The paper's f_cut = (N_switch - 1) / T [Hz], N_switch counting ``cut -> raise``
    switches, T the run duration [s]; nan when undefined."""
    n = sum(1 for e in events if e.get("kind") == "switch"
            and e.get("from") == cut and e.get("to") == raise_)
    return (n - 1) / duration if duration > 0 and n >= 2 else float("nan")


# ---------------------------------------------------------------------------------------------
# The recording
# ---------------------------------------------------------------------------------------------


@dataclass
class RecordOptions:
    """How :func:`write_recording` samples and draws a run.

    decimate_3d: rate of the 3D entities (robot joints, points, elements, arrows) [Hz];
    scalar_rate: rate of the time series [Hz], None = every tick of the log;
    robot_meshes: ``visual`` | ``collision`` | ``none``;
    poincare_joint / poincare_angle: the section (joint index, angle [rad]; None = middle of
    the joint's range) used when crossings are not given;
    poincare_projection: joint index whose (q, dq) places each crossing in the 2D section
    view (None: joint 2, or joint 1 if the section is on joint 2);
    quantities: element quantities plotted (from :data:`ELEMENT_QUANTITIES`);
    joint_series: plot ``q``, ``dq``, ``tau``; arrows: draw force arrows at robot points.
    """

    decimate_3d: float | None = 100.0
    scalar_rate: float | None = 250.0
    robot_meshes: str = "visual"
    poincare_joint: int = 0
    poincare_angle: float | None = None
    poincare_projection: int | None = None
    quantities: tuple[str, ...] = ("extension", "force", "power", "energy")
    joint_series: bool = True
    arrows: bool = True
    hidden_links: tuple[str, ...] = ()


def write_recording(
    path: str | os.PathLike,
    log: RunLog,
    layout: MechanismLayout,
    profile: RobotProfile | str | None,
    shapes: Iterable[Shape] = (),
    cycles: Sequence[Mapping[str, Any]] | None = None,
    crossings: Crossings | Mapping[str, Any] | Sequence | None = None,
    application_id: str = "vmdsl",
    decimate_3d: float | None = 100.0,
    *,
    scalar_rate: float | None = 250.0,
    robot_meshes: str = "visual",
    recording_id: str | None = None,
    poincare_joint: int = 0,
    poincare_angle: float | None = None,
    poincare_projection: int | None = None,
    quantities: Sequence[str] = ("extension", "force", "power", "energy"),
    hidden_links: Sequence[str] = (),
) -> Path:
    """Write ``log`` as a rerun recording at ``path`` (``.rrd``) and return the path.

    log: the run (``t`` [s] required; every other column optional);
    layout: points, elements and modes of the mechanism; profile: robot profile or its name
    (None or "" for a mechanism without a robot: nothing robot-related is drawn);
    shapes: scene shapes (board, knife parts, food); cycles: per-cycle metrics dicts
    (``index``, ``t_start``, ``t_end`` [s] and numeric metrics such as ``F_avg`` [N]);
    crossings: Poincaré crossings (:class:`Crossings`, a dict with ``t`` and ``q``/``dq`` or
    ``x`` = [q, dq], or (t, x) pairs), computed from ``q`` when None;
    decimate_3d / scalar_rate / robot_meshes / poincare_*: see :class:`RecordOptions`;
    recording_id: rerun recording id (default: a new UUID); hidden_links: URDF links not drawn
    (those a mounted tool replaces, such as the Franka hand under a knife).

    No viewer is started. The file is flushed and closed even when writing fails.
    """
    opts = RecordOptions(decimate_3d, scalar_rate, robot_meshes, poincare_joint,
                         poincare_angle, poincare_projection, tuple(quantities),
                         hidden_links=tuple(hidden_links))
    unknown = [q for q in opts.quantities if q not in ELEMENT_QUANTITIES]
    if unknown:
        raise RecordError(
            f"unknown element quantities {unknown}; choose from {list(ELEMENT_QUANTITIES)}")
    path = Path(path)
    if path.suffix != ".rrd":
        raise RecordError(f"a rerun recording must end in .rrd, got {path}")
    if not isinstance(log, RunLog):
        raise RecordError(f"expected a RunLog, got {type(log).__name__}")
    if "t" not in log:
        raise RecordError("the run log has no 't' column; columns: " + ", ".join(log.groups))
    if profile is None or profile == "":
        profile = NO_ROBOT
    elif not isinstance(profile, RobotProfile):
        from vmdsl.robots import ProfileError

        try:
            profile = load_profile(profile)
        except ProfileError as exc:
            raise RecordError(str(exc)) from None
    shapes = list(shapes)
    cross = _as_crossings(crossings, log, opts.poincare_joint, opts.poincare_angle)

    import rerun as rr

    from vmdsl.record.blueprint import default_blueprint

    path.parent.mkdir(parents=True, exist_ok=True)
    blueprint = default_blueprint(
        layout,
        energy_terms=energy_terms(log.groups),
        has_cycles=bool(cycles),
        has_crossings=cross is not None and len(cross) > 0,
        look_at=mechanism_centroid(log, layout),
    )
    rec = rr.RecordingStream(application_id, recording_id=recording_id or uuid.uuid4().hex)
    try:
        rec.save(path, default_blueprint=blueprint)
        writer = _Writer(rec, log, layout, profile, opts)
        writer.scene(shapes)
        writer.mechanism()
        writer.contact()
        writer.series()
        writer.events()
        writer.cycles(cycles or [])
        writer.poincare(cross)
        writer.summary(cycles or [], cross)
    finally:
        rec.flush()
        rec.disconnect()
    return path


class _Writer:
    """Sends one run to one recording stream; each method is one part of the scheme."""

    def __init__(self, rec, log: RunLog, layout: MechanismLayout, profile: RobotProfile,
                 opts: RecordOptions) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.log = log
        self.layout = layout
        self.profile = profile
        self.opts = opts
        self.t = np.asarray(log["t"], dtype=float)
        self.i3 = decimation_indices(self.t, opts.decimate_3d)
        self.iscalar = decimation_indices(self.t, opts.scalar_rate)
        self.times3 = sim_times(self.t[self.i3])
        self.times_scalar = sim_times(self.t[self.iscalar])
        self.model = _robot_model(profile, opts.robot_meshes)
        self.world = self.model.root or None  # None: no robot, entity-path frames only
        self.missing: list[str] = []
        self.arrow_scale = 0.0
        self.force_scale = 0.0
        self.statics = True  # False: send only time-varying data (the live stream's batches)
        self.scales: tuple[float, float] | None = None  # fixed (force, arrow) scales

    # -- helpers --------------------------------------------------------------------------

    def send(self, entity: str, times: Sequence[_Times], columns: Sequence[_Column]) -> None:
        if len(times[0].array) == 0:
            return
        self.rr.send_columns(entity, indexes=list(times), columns=list(columns),
                             recording=self.rec, strict=True)

    def static(self, entity: str, *archetypes) -> None:
        if not self.statics:
            return
        self.rec.log(entity, *archetypes, static=True, strict=True)

    def static_cols(self, entity: str, *groups: list[_Column]) -> None:
        """Static components from :func:`static_columns` (no archetype conversions)."""
        if not self.statics:
            return
        cols = [c for g in groups for c in g]
        self.rr.send_columns(entity, indexes=[], columns=cols, recording=self.rec, strict=True)

    def frame(self, name: str | None = None) -> list[_Column]:
        """Static ``CoordinateFrame`` naming ``name`` (default: the world = URDF root link)."""
        name = name or self.world
        return static_columns("CoordinateFrame", frame=[name]) if name else []

    def block(self, name: str) -> np.ndarray:
        """Column group ``name`` as an (n, width) float array (also for an empty log)."""
        return np.asarray(self.log.data[: len(self.log), self.log.slices[name]], dtype=float)

    def column(self, name: str) -> np.ndarray | None:
        if name in self.log:
            return np.asarray(self.log[name], dtype=float)
        self.missing.append(name)
        return None

    # -- 3D -------------------------------------------------------------------------------

    def scene(self, shapes: Sequence[Shape]) -> None:
        rr = self.rr
        self.static("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        self.robot()
        for shape in shapes:
            parts = [rr.escape_entity_path_part(p) for p in shape.name.split("/") if p]
            _log_shape(self, "/scene/" + "/".join(parts), shape, shape.parent_link or self.world)

    def robot(self) -> None:
        rr = self.rr
        model = self.model
        for vis in model.visuals:
            if vis.link in self.opts.hidden_links:
                continue
            base = "/robot/" + rr.escape_entity_path_part(vis.link)
            for j, part in enumerate(vis.parts):
                if self.statics:
                    self.static_cols(
                        f"{base}/mesh_{j}",
                        static_columns("Mesh3D", vertex_positions=part.positions,
                                       triangle_indices=part.triangles, vertex_normals=part.normals,
                                       albedo_factor=pack_rgba(np.array([part.rgba]))),
                        self.frame(vis.link),
                    )
            for shape in vis.shapes:
                _log_shape(self, f"{base}/{shape.name}", shape, vis.link)
            if vis.missing:
                self.missing += [f"mesh {m}" for m in vis.missing]
                self._stick(base, vis.link)
        q = self.log["q"] if "q" in self.log else None
        names = list(self.profile.joint_names)
        for joint in model.joints:
            entity = "/robot/joints/" + rr.escape_entity_path_part(joint.name)
            moving = joint.kind in ("revolute", "continuous", "prismatic")
            if moving and q is not None and joint.name in names:
                if not len(self.i3):
                    continue
                values = self.block("q")[self.i3, names.index(joint.name)]
                trans, quat = joint_transforms(joint, np.nan_to_num(values))
                n = len(values)
                self.send(entity, [self.times3], [
                    fixed_column("Transform3D", "translation", trans),
                    fixed_column("Transform3D", "quaternion", quat),
                    text_column("Transform3D", "parent_frame", [joint.parent] * n),
                    text_column("Transform3D", "child_frame", [joint.child] * n),
                ])
            elif self.statics:
                value = self.profile.locked_joints.get(joint.name)
                if value is None and joint.name in names:
                    value = float(self.profile.q_start[names.index(joint.name)])
                trans, quat = joint_transforms(joint, np.array([value or 0.0]))
                self.static_cols(entity, [
                    fixed_column("Transform3D", "translation", trans),
                    fixed_column("Transform3D", "quaternion", quat),
                    text_column("Transform3D", "parent_frame", [joint.parent]),
                    text_column("Transform3D", "child_frame", [joint.child]),
                ])

    def _stick(self, base: str, link: str) -> None:
        """A capsule from the link origin to each child joint: the primitive drawn for a
        link whose mesh is missing."""
        rr = self.rr
        ends = [j.xyz for j in self.model.joints
                if j.parent == link and np.linalg.norm(j.xyz) > 1e-6]
        if not ends:
            self.static(f"{base}/missing_mesh", rr.Ellipsoids3D(half_sizes=[[0.03] * 3],
                                                                colors=[(150, 150, 150, 255)]),
                        rr.CoordinateFrame(frame=link))
            return
        quats, lengths = [], []
        for e in ends:
            length = float(np.linalg.norm(e))
            quats.append(_quat_from_z(e / length))
            lengths.append(length)
        self.static(f"{base}/missing_mesh",
                    rr.Capsules3D(lengths=lengths, radii=[0.03] * len(ends),
                                  translations=np.zeros((len(ends), 3)), quaternions=quats,
                                  colors=[(150, 150, 150, 255)] * len(ends)),
                    rr.CoordinateFrame(frame=link))

    def mechanism(self) -> None:
        i3 = self.i3
        pos: dict[str, np.ndarray] = {}
        for p in self.layout.points:
            xyz = self.column(f"point/{p.name}")
            if xyz is None:
                continue
            xyz = xyz[i3]
            pos[p.name] = xyz
            entity = entity_path("/mechanism/points", p.name)
            if self.statics:
                self.static_cols(entity, static_columns(
                    "Points3D", colors=pack_rgba(np.array([POINT_COLORS[p.kind]])),
                    radii=[POINT_RADII[p.kind]], labels=[p.name], show_labels=[False]),
                    self.frame())
            self.send(entity, [self.times3], [fixed_column("Points3D", "positions", xyz)])

        ended = [e for e in self.layout.elements if e.ends is not None]
        vecs = {e.name: np.asarray(self.log[f"element/{e.name}/force_vec"])[i3] for e in ended
                if f"element/{e.name}/force_vec" in self.log}
        forces = {e.name: self._force_magnitude(e, vecs) for e in ended}
        self.force_scale = _nanmax([f for f in forces.values() if f is not None])
        resultants = self._resultants(vecs)
        vmax = _nanmax([np.sqrt(np.einsum("ij,ij->i", v, v)) for v in resultants.values()])
        self.arrow_scale = ARROW_LENGTH / vmax if vmax > 0 else 0.0
        if self.scales is not None:
            self.force_scale, self.arrow_scale = self.scales
        for e in ended:
            a, b = pos.get(e.ends[0]), pos.get(e.ends[1])
            if a is None or b is None:
                continue
            entity = entity_path("/mechanism/elements", e.name)
            radius = ELEMENT_RADII.get(e.category, ELEMENT_RADII["spring"])
            if self.statics:
                self.static_cols(entity, static_columns(
                    "LineStrips3D", radii=[radius], labels=[e.name], show_labels=[False]),
                    self.frame())
            mag = forces[e.name]
            mag = np.zeros(len(i3)) if mag is None else mag
            self.send(entity, [self.times3], [
                segment_column(a, b),
                scalar_column("LineStrips3D", "colors", force_colors(mag, self.force_scale)),
            ])
        if self.arrow_scale > 0 and self.opts.arrows:
            for name, vec in resultants.items():
                if name in pos:
                    self._arrow(name, pos[name], vec)

    def contact(self) -> None:
        """The blade-board contact of a simulated run (``contact/*`` columns): the point on the
        board (``/scene/contact/point``), the board's force on the blade as an arrow
        (``/scene/contact/force``, :data:`CONTACT_ARROW`), both only while MuJoCo reports a
        contact, and the point's path along the blade over the last :data:`CONTACT_PATH`
        seconds, drawn in the knife link's frame so it moves with the blade
        (``/scene/contact/path``)."""
        if not all(f"contact/{c}" in self.log for c in ("found", "point", "force")) or not len(self.i3):
            return
        i3 = self.i3
        found = self.block("contact/found")[i3, 0] > 0
        point, force = self.block("contact/point")[i3], self.block("contact/force")[i3]
        counts = found.astype(np.int64)
        if self.statics:
            self.static_cols("/scene/contact/point", static_columns(
                "Points3D", colors=pack_rgba(np.array([(255, 40, 40, 255)])), radii=[0.005]),
                self.frame())
            self.static_cols("/scene/contact/force", static_columns(
                "Arrows3D", colors=pack_rgba(np.array([(255, 120, 40, 255)])), radii=[0.0025]),
                self.frame())
        self.send("/scene/contact/point", [self.times3],
                  [ragged_column("Points3D", "positions", point[found], counts)])
        self.send("/scene/contact/force", [self.times3], [
            ragged_column("Arrows3D", "origins", point[found], counts),
            ragged_column("Arrows3D", "vectors", force[found] * CONTACT_ARROW, counts)])
        link = self.log.meta.get("contact_link")
        if "contact/point_link" not in self.log or not link:
            return
        on_blade = self.block("contact/point_link")[i3]
        start = np.searchsorted(self.t[i3], self.t[i3] - CONTACT_PATH)
        strips = [on_blade[a:b + 1][found[a:b + 1]] for b, a in enumerate(start)]
        if self.statics:
            self.static_cols("/scene/contact/path", static_columns(
                "LineStrips3D", colors=pack_rgba(np.array([(255, 40, 40, 255)])), radii=[0.0015]),
                self.frame(link))
        self.send("/scene/contact/path", [self.times3], [strip_column(strips)])

    def _force_magnitude(self, e: ElementSpec, vecs: dict) -> np.ndarray | None:
        """|force| of ``e`` at the 3D samples [N]."""
        if e.name in vecs:
            v = vecs[e.name]
            return np.sqrt(np.einsum("ij,ij->i", v, v))
        if f"element/{e.name}/force" in self.log:
            return np.abs(np.asarray(self.log[f"element/{e.name}/force"])[self.i3])
        return None

    def _resultants(self, vecs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Robot point -> total virtual force on it at the 3D samples [N]: ``force_vec`` of
        every element whose first end it is, minus that of every element whose second end
        it is (the reaction)."""
        kinds = {p.name: p.kind for p in self.layout.points}
        out: dict[str, np.ndarray] = {}
        for e in self.layout.elements:
            if e.ends is None or e.name not in vecs:
                continue
            for end, sign in ((e.ends[0], 1.0), (e.ends[1], -1.0)):
                if kinds.get(end) == "robot":
                    v = np.nan_to_num(vecs[e.name]) * sign
                    out[end] = out[end] + v if end in out else v
        return out

    def _arrow(self, point: str, origin: np.ndarray, vec: np.ndarray) -> None:
        """The resultant force at a robot point as an arrow, scaled so the longest arrow of
        the run is :data:`ARROW_LENGTH`."""
        entity = entity_path("/mechanism/forces", point)
        if self.statics:
            self.static_cols(entity, static_columns(
                "Arrows3D", colors=pack_rgba(np.array([(255, 230, 80, 255)])), radii=[0.003]),
                self.frame())
        self.send(entity, [self.times3], [
            fixed_column("Arrows3D", "origins", origin),
            fixed_column("Arrows3D", "vectors", vec * self.arrow_scale),
        ])

    # -- time series ----------------------------------------------------------------------

    def _series(self, entity: str, values: np.ndarray, names: Sequence[str]) -> None:
        """One Scalars entity, one instance per name; ``values`` already at the series rate."""
        if self.statics:
            self.static_cols(entity, static_columns("SeriesLines", names=list(names)))
        self.send(entity, [self.times_scalar], [scalar_column("Scalars", "scalars", values)])

    def _columns_at(self, rows: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """(len(rows), k) values of the width-1 groups ``names`` at log rows ``rows``."""
        cols = [self.log.slices[n].start for n in names]
        return np.asarray(self.log.data[: len(self.log)][np.ix_(rows, cols)], dtype=float)

    def series(self) -> None:
        """Per (quantity, category) one entity whose instances are the elements, in layout
        order: ``/series/elements/force/spring`` holds k1, k2, ... (names in SeriesLines)."""
        rows = self.iscalar
        categories: dict[str, list[ElementSpec]] = {}
        for e in self.layout.elements:
            categories.setdefault(e.category, []).append(e)
        for quantity in self.opts.quantities:
            for category, elements in categories.items():
                present = [e for e in elements if f"element/{e.name}/{quantity}" in self.log]
                if not present:
                    continue
                values = self._columns_at(rows, [f"element/{e.name}/{quantity}" for e in present])
                entity = "/series/elements/" + "/".join(
                    self.rr.escape_entity_path_part(p) for p in (quantity, category))
                self._series(entity, values, [e.name for e in present])
        for entity, _title, group in energy_panels(energy_terms(self.log.groups)):
            self._series(entity, self._columns_at(rows, [f"energy/{t}" for t in group]), group)
        if "wrench" in self.log:
            w = self.block("wrench")[rows]
            self._series("/series/wrench/force", w[:, :3], ["fx", "fy", "fz"])
            self._series("/series/wrench/force_norm", np.linalg.norm(w[:, :3], axis=1), ["|F|"])
            if w.shape[1] >= 6:
                self._series("/series/wrench/torque", w[:, 3:6], ["tx", "ty", "tz"])
            if "contact/normal_force" in self.log:  # the board's push, for comparison
                self._series("/series/wrench/contact_normal",
                             self.block("contact/normal_force")[rows, 0], ["board normal force"])
        else:
            self.missing.append("wrench")
        joints = list(self.profile.joint_names)
        for group in ("q", "dq", "tau") if self.opts.joint_series else ():
            if group in self.log:
                v = self.block(group)[rows]
                labels = (joints if len(joints) == v.shape[1]
                          else [f"{group}{i + 1}" for i in range(v.shape[1])])
                self._series(f"/series/joints/{group}", v, labels)
        if "mode" in self.log:
            self._mode(np.asarray(self.log["mode"], dtype=float))
        else:
            self.missing.append("mode")

    def _mode(self, mode: np.ndarray) -> None:
        """Mode index as a step plot and mode names as a state lane, one row per change."""
        if self.statics:
            self.static_cols("/series/mode", static_columns(
                "SeriesLines", names=["mode"], interpolation_mode=[2]))  # 2 = StepAfter
        ok = np.flatnonzero(np.isfinite(mode))
        if ok.size == 0:
            return
        m = mode[ok]
        change = np.concatenate([[0], np.flatnonzero(m[1:] != m[:-1]) + 1])
        idx = ok[change]
        rows_t = np.append(self.t[idx], self.t[ok[-1]])
        rows_v = np.append(mode[idx], mode[ok[-1]])
        self.send("/series/mode", [sim_times(rows_t)],
                  [scalar_column("Scalars", "scalars", rows_v)])
        names = [self.mode_name(v) for v in mode[idx]]
        self.send("/mode", [sim_times(self.t[idx])], [text_column("StateChange", "state", names)])

    def mode_name(self, index: float) -> str:
        i = int(index)
        return self.layout.modes[i] if 0 <= i < len(self.layout.modes) else str(i)

    # -- events, cycles, section -----------------------------------------------------------

    def events(self) -> None:
        t0 = float(self.t[0]) if len(self.t) else 0.0
        by_kind: dict[str, list[tuple[float, str]]] = {}
        for ev in self.log.events:
            kind = str(ev.get("kind", "event"))
            text = event_text(ev)
            try:
                t = float(ev.get("t"))
            except (TypeError, ValueError):
                t = math.nan
            if not math.isfinite(t):
                t, text = t0, "[time unknown] " + text
            by_kind.setdefault(kind, []).append((float(t), text))
        for kind, rows in by_kind.items():
            level = EVENT_LEVELS.get(kind, "DEBUG")
            entity = "/events/" + self.rr.escape_entity_path_part(kind)
            self.send(entity, [sim_times([r[0] for r in rows])], [
                text_column("TextLog", "text", [r[1] for r in rows]),
                text_column("TextLog", "level", [level] * len(rows)),
            ])

    def cycles(self, cycles: Sequence[Mapping[str, Any]]) -> None:
        rr = self.rr
        if not cycles:
            return
        index = np.array([int(c.get("index", i)) for i, c in enumerate(cycles)])
        t_end = np.array([float(c.get("t_end", np.nan)) for c in cycles])
        t_end = np.where(np.isfinite(t_end), t_end, 0.0)
        times = [cycle_numbers(index), sim_times(t_end)]
        keys: list[str] = []
        for c in cycles:
            for k, v in c.items():
                if k not in ("index", "t_start", "t_end") and k not in keys and _is_number(v):
                    keys.append(k)
        for k in keys:
            values = np.array([float(c[k]) if _is_number(c.get(k)) else np.nan for c in cycles])
            entity = "/cycles/" + rr.escape_entity_path_part(k)
            if self.statics:
                self.static_cols(entity, static_columns("SeriesPoints", names=[k], markers=[1],
                                                        marker_sizes=[3.0]))  # 1 = Circle
            self.send(entity, times, [scalar_column("Scalars", "scalars", values)])

    def poincare(self, cross: Crossings | None) -> None:
        rr = self.rr
        if cross is None or len(cross) == 0:
            return
        k = len(cross)
        q = np.asarray(cross.q, dtype=float).reshape(k, -1)
        dq = np.asarray(cross.dq, dtype=float).reshape(k, -1)
        j = self.opts.poincare_projection
        if j is None:
            j = 1 if cross.joint != 1 else 0
        j = min(j, q.shape[1] - 1)
        xy = np.column_stack([q[:, j], dq[:, j]])
        positions = fixed_column("Points2D", "positions", xy)
        colors = scalar_column("Points2D", "colors", _crossing_colors(k))
        radii = scalar_column("Points2D", "radii", np.where(np.arange(k) == k - 1, -6.0, -3.5))
        times = [cycle_numbers(np.arange(k)), sim_times(cross.t)]
        self.send("/poincare/section", times, [positions, colors, radii])
        joint_label = f"joint {j + 1}"
        self.static("/poincare", rr.TextDocument(
            f"Poincaré section: joint {cross.joint + 1} passing {cross.angle:.4g} rad upwards. "
            f"Points: (q, dq) of {joint_label} [rad, rad/s] at each crossing (2D view: +y is "
            f"drawn downwards). return_step: |x_k - x_(k-1)| of the state without "
            f"q{cross.joint + 1}.",
            media_type="text/markdown"))
        if k >= 2:
            keep = [i for i in range(q.shape[1]) if i != cross.joint]
            x = np.column_stack([q[:, keep], dq])
            step = np.linalg.norm(np.diff(x, axis=0), axis=1)
            later = [cycle_numbers(np.arange(1, k)), sim_times(cross.t[1:])]
            for name, values in (("return_step", step), ("period", np.diff(cross.t))):
                if self.statics:
                    self.static_cols(f"/poincare/{name}", static_columns(
                        "SeriesPoints", names=[name], markers=[2], marker_sizes=[3.0]))  # Diamond
                self.send(f"/poincare/{name}", later, [scalar_column("Scalars", "scalars", values)])

    def summary(self, cycles: Sequence[Mapping[str, Any]], cross: Crossings | None) -> None:
        rr = self.rr
        n = len(self.log)
        duration = float(self.t[-1] - self.t[0]) if n > 1 else 0.0
        switches = [e for e in self.log.events if e.get("kind") == "switch"]
        faults = [e for e in self.log.events if e.get("kind") == "fault"]
        modes = self.layout.modes
        cut, raise_ = modes[:2] if len(modes) >= 2 else ("cut", "raise")
        f_cut = cut_frequency(self.log.events, duration, cut, raise_)
        lines = [
            "# Run summary",
            "",
            f"- robot: `{self.profile.name}`, {n} ticks, {duration:.3f} s",
            f"- 3D rate: {_rate(self.opts.decimate_3d)}, "
            f"series rate: {_rate(self.opts.scalar_rate)}",
            f"- switches: {len(switches)}, faults: {len(faults)}, f_cut: {_fmt(f_cut)} Hz",
            f"- cycles: {len(cycles)}, Poincaré crossings: {0 if cross is None else len(cross)}",
            f"- force arrows: {_fmt(self.arrow_scale)} m/N (longest = {ARROW_LENGTH} m); "
            f"element colour red = {_fmt(self.force_scale)} N",
        ]
        if cycles:
            lines += ["", "| metric | mean | min | max |", "|---|---|---|---|"]
            for key in ("F_avg", "F_peak", "v_avg", "v_peak", "period", "work"):
                vals = np.array([float(c[key]) for c in cycles if _is_number(c.get(key))])
                if vals.size:
                    lines.append(f"| {key} | {_fmt(vals.mean())} | {_fmt(vals.min())} "
                                 f"| {_fmt(vals.max())} |")
        if self.missing:
            lines += ["", "Not in the log (not drawn): " + ", ".join(sorted(set(self.missing)))]
        if self.log.meta:
            lines += ["", "## meta", "", "```json",
                      json.dumps(self.log.meta, indent=2, default=str, sort_keys=True), "```"]
        self.static("/summary", rr.TextDocument("\n".join(lines), media_type="text/markdown"))


def _nanmax(arrays: Sequence[np.ndarray | None]) -> float:
    """Largest finite value over ``arrays`` (0 when there is none)."""
    best = 0.0
    for a in arrays:
        if a is not None and a.size:
            finite = a[np.isfinite(a)]
            if finite.size:
                best = max(best, float(finite.max()))
    return best


def mechanism_centroid(log: RunLog, layout: MechanismLayout) -> tuple[float, float, float] | None:
    """Mean position of the mechanism's points at the first tick [m], None if unknown."""
    if len(log) == 0:
        return None
    rows = [np.asarray(log[f"point/{p.name}"][0], dtype=float) for p in layout.points
            if f"point/{p.name}" in log]
    rows = [r for r in rows if np.all(np.isfinite(r))]
    if not rows:
        return None
    c = np.mean(rows, axis=0)
    return (float(c[0]), float(c[1]), float(c[2]))


def _rate(rate: float | None) -> str:
    return "every tick" if not rate else f"{rate:g} Hz"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _crossing_colors(count: int) -> np.ndarray:
    """Earlier crossings grey-blue, the last one bright orange."""
    c = np.tile(np.array([[120, 140, 190, 200]]), (count, 1))
    c[-1] = (255, 150, 30, 255)
    return pack_rgba(c)


def _quat_from_z(direction: np.ndarray) -> np.ndarray:
    """Quaternion (xyzw) rotating +z onto the unit vector ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, direction))
    if c < -1 + 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.cross(z, direction)
    q = np.array([axis[0], axis[1], axis[2], 1.0 + c])
    return q / np.linalg.norm(q)


def _log_shape(writer: _Writer, entity: str, shape: Shape, frame: str | None) -> None:
    """One :class:`Shape` as a rerun primitive in ``frame``; a colour with alpha < 0.5 is
    drawn as a wireframe (regions such as the food volume)."""
    rr = writer.rr
    rgba = tuple(int(round(255 * float(c))) for c in shape.rgba)
    quat = rotation_to_quaternion(np.asarray(shape.rot, dtype=float))
    pos = np.asarray(shape.pos, dtype=float)
    size = np.asarray(shape.size, dtype=float)
    fill = "majorwireframe" if shape.rgba[3] < 0.5 else "solid"
    if shape.kind == "box":
        prim = rr.Boxes3D(half_sizes=[size], centers=[pos], quaternions=[quat], colors=[rgba],
                          fill_mode=fill)
    elif shape.kind == "cylinder":
        prim = rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=[pos],
                              quaternions=[quat], colors=[rgba], fill_mode=fill)
    elif shape.kind == "capsule":
        rot = np.asarray(shape.rot, dtype=float)
        start = pos - rot @ np.array([0.0, 0.0, size[1]])
        prim = rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[start],
                             quaternions=[quat], colors=[rgba], fill_mode=fill)
    elif shape.kind in ("sphere", "ellipsoid"):
        half = [size[0]] * 3 if shape.kind == "sphere" else size
        prim = rr.Ellipsoids3D(half_sizes=[half], centers=[pos], quaternions=[quat],
                               colors=[rgba], fill_mode=fill)
    elif shape.kind == "mesh":
        if shape.vertices is None or shape.faces is None:
            raise RecordError(f"mesh shape {shape.name!r} has no vertices/faces")
        scale = size if size.size == 3 and np.all(size > 0) else np.ones(3)
        rot = np.asarray(shape.rot, dtype=float)
        verts = (np.asarray(shape.vertices, dtype=float) * scale) @ rot.T + pos
        faces = np.asarray(shape.faces, dtype=np.int64)
        prim = rr.Mesh3D(vertex_positions=verts, triangle_indices=faces,
                         vertex_normals=vertex_normals(verts, faces), albedo_factor=rgba)
    else:
        raise RecordError(
            f"shape {shape.name!r} has kind {shape.kind!r}; expected box, cylinder, sphere, "
            "capsule, ellipsoid or mesh"
        )
    if frame:
        writer.static(entity, prim, rr.CoordinateFrame(frame=frame))
    else:
        writer.static(entity, prim)


class _NoRobot:
    """Stand-in profile for a mechanism without a robot."""

    name = "none"
    joint_names: tuple[str, ...] = ()
    locked_joints: dict[str, float] = {}
    q_start = np.zeros(0)
    urdf_path = ""


NO_ROBOT = _NoRobot()

_MODELS: dict[tuple, RobotModel] = {}


def _robot_model(profile: RobotProfile, meshes: str) -> RobotModel:
    if not str(profile.urdf_path):
        return RobotModel("none", "", [], [])
    key = (str(profile.urdf_path), meshes)
    if key not in _MODELS:
        _MODELS[key] = load_robot_model(profile, meshes)
    return _MODELS[key]
