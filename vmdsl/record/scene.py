"""The scene part of a recording: the robot, the scene shapes and the blade-board contact.

Entities (docs/recording.md): ``/robot/<link>/mesh_<i>`` (static meshes in the link's frame),
``/robot/<link>/missing_mesh``, ``/robot/joints/<joint>`` (link-to-link transforms over
``sim_time``), ``/scene/<shape>`` and ``/scene/contact/{point,force,path}``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from vmdsl.geometry import Shape
from vmdsl.record.columns import (
    RecordError,
    fixed_column,
    pack_rgba,
    ragged_column,
    repeated_text_column,
    rotation_quaternions,
    strip_column,
)
from vmdsl.record.meshes import vertex_normals
from vmdsl.record.writer import RunWriter

CONTACT_ARROW = 0.004
"""Length of the board's contact force arrow per newton [m/N] (25 N: 10 cm)."""

CONTACT_PATH = 1.0
"""The contact's path along the blade spans this much of the recent run [s]."""

MISSING_MESH = (150, 150, 150, 255)
"""Colour of the capsules drawn for a link whose mesh cannot be read."""


def write_scene(w: RunWriter, shapes: Sequence[Shape]) -> None:
    """The world's axes, the robot and the scene shapes (each in its link's frame)."""
    w.static("/", w.rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    write_robot(w)
    for shape in shapes:
        parts = [w.rr.escape_entity_path_part(p) for p in shape.name.split("/") if p]
        write_shape(w, "/scene/" + "/".join(parts), shape, shape.parent_link or w.world)


def write_robot(w: RunWriter) -> None:
    """Link meshes and primitives (static, in the link frames) and the joints: moving joints
    on ``sim_time`` from the log's ``q``, the others static."""
    robot = w.robot
    for vis in robot.visuals:
        if vis.link in w.opts.hidden_links:
            continue
        base = "/robot/" + w.rr.escape_entity_path_part(vis.link)
        for j, part in enumerate(vis.parts):
            w.static_fields(f"{base}/mesh_{j}", "Mesh3D", vis.link, vertex_positions=part.positions,
                            triangle_indices=part.triangles, vertex_normals=part.normals,
                            albedo_factor=pack_rgba(np.array([part.rgba])))
        for shape in vis.shapes:
            write_shape(w, f"{base}/{shape.name}", shape, vis.link)
        if vis.missing:
            w.missing += [f"mesh {m}" for m in vis.missing]
            _stick(w, base, vis.link)
    q = w.block("q") if "q" in w.log else None
    for joint in robot.joints:
        entity = "/robot/joints/" + w.rr.escape_entity_path_part(joint.name)
        if joint.column is not None and q is not None:
            values, times = np.nan_to_num(q[w.i3, joint.column]), [w.times3]
        elif w.statics:
            values, times = np.array([joint.value]), []
        else:
            continue
        if not len(values):
            continue
        trans, quat = joint.transforms(values)
        columns = [fixed_column("Transform3D", "translation", trans),
                   fixed_column("Transform3D", "quaternion", quat),
                   repeated_text_column("Transform3D", "parent_frame", joint.parent, len(values)),
                   repeated_text_column("Transform3D", "child_frame", joint.child, len(values))]
        if times:
            w.send(entity, times, columns)
        else:
            w.static_cols(entity, columns)


def _stick(w: RunWriter, base: str, link: str) -> None:
    """A capsule from the link origin to each child joint: the primitive drawn for a link
    whose mesh is missing (a ball for a link without children)."""
    rr = w.rr
    ends = [e for e in w.robot.child_offsets(link) if np.linalg.norm(e) > 1e-6]
    if not ends:
        w.static(f"{base}/missing_mesh", rr.Ellipsoids3D(half_sizes=[[0.03] * 3],
                                                         colors=[MISSING_MESH]),
                 rr.CoordinateFrame(frame=link))
        return
    lengths = [float(np.linalg.norm(e)) for e in ends]
    quats = [_quat_from_z(e / length) for e, length in zip(ends, lengths)]
    w.static(f"{base}/missing_mesh",
             rr.Capsules3D(lengths=lengths, radii=[0.03] * len(ends),
                           translations=np.zeros((len(ends), 3)), quaternions=quats,
                           colors=[MISSING_MESH] * len(ends)),
             rr.CoordinateFrame(frame=link))


def _quat_from_z(direction: np.ndarray) -> np.ndarray:
    """Quaternion (xyzw) rotating +z onto the unit vector ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, direction))
    if c < -1 + 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.cross(z, direction)
    q = np.array([axis[0], axis[1], axis[2], 1.0 + c])
    return q / np.linalg.norm(q)


def write_shape(w: RunWriter, entity: str, shape: Shape, frame: str | None) -> None:
    """One :class:`Shape` as a static rerun primitive in ``frame``; a colour with alpha < 0.5
    is drawn as a wireframe (regions such as the food volume)."""
    rr = w.rr
    rgba = tuple(int(round(255 * float(c))) for c in shape.rgba)
    rot = np.asarray(shape.rot, dtype=float)
    quat = rotation_quaternions(rot)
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
        w.static(entity, prim, rr.CoordinateFrame(frame=frame))
    else:
        w.static(entity, prim)


def write_contact(w: RunWriter) -> None:
    """The blade-board contact of a simulated run (``contact/*`` columns): the point on the
    board (``/scene/contact/point``), the board's force on the blade as an arrow
    (``/scene/contact/force``, :data:`CONTACT_ARROW`), both only while MuJoCo reports a
    contact, and the point's path along the blade over the last :data:`CONTACT_PATH` seconds,
    drawn in the knife link's frame so it moves with the blade (``/scene/contact/path``; a
    batch's first second continues the batch before's, ``w.path_before``)."""
    log, i3 = w.log, w.i3
    if not all(f"contact/{c}" in log for c in ("found", "point", "force")) or not len(i3):
        return
    found = w.block("contact/found")[i3, 0] > 0
    point, force = w.block("contact/point")[i3], w.block("contact/force")[i3]
    counts = found.astype(np.int64)
    w.style("/scene/contact/point", "Points3D", (255, 40, 40, 255), 0.005)
    w.style("/scene/contact/force", "Arrows3D", (255, 120, 40, 255), 0.0025)
    w.send("/scene/contact/point", [w.times3],
           [ragged_column("Points3D", "positions", point[found], counts)])
    w.send("/scene/contact/force", [w.times3], [
        ragged_column("Arrows3D", "origins", point[found], counts),
        ragged_column("Arrows3D", "vectors", force[found] * CONTACT_ARROW, counts)])
    link = log.meta.get("contact_link")
    if "contact/point_link" not in log or not link:
        return
    # the rows before this batch's (w.path_before: the last second of the batch before) and its own
    t0, found0, blade0 = w.path_before or (np.zeros(0), np.zeros(0, bool), np.zeros((0, 3)))
    times = np.concatenate([t0, w.t[i3]])
    touched = np.concatenate([found0, found])
    on_blade = np.concatenate([blade0, w.block("contact/point_link")[i3]])
    rows = np.arange(len(t0), len(times))
    start = np.searchsorted(times, times[rows] - CONTACT_PATH)  # row b's path: rows start..b in contact
    touching = np.flatnonzero(touched)
    first = np.searchsorted(touching, start)
    counts = np.searchsorted(touching, rows, side="right") - first
    offsets = np.repeat(first - (np.cumsum(counts) - counts), counts)
    points = on_blade[touching[np.arange(int(counts.sum())) + offsets]]
    recent = times >= times[-1] - CONTACT_PATH
    w.path_after = times[recent], touched[recent], on_blade[recent]
    w.style("/scene/contact/path", "LineStrips3D", (255, 40, 40, 255), 0.0015, link)
    w.send("/scene/contact/path", [w.times3], [strip_column(points, counts)])

