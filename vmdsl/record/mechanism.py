"""The mechanism part of a recording: points, elements and the virtual forces on the robot.

Entities (docs/recording.md): ``/mechanism/points/<point>`` (Points3D), ``/mechanism/elements/
<element>`` (a segment between the element's ends, coloured by its force) and
``/mechanism/forces/<robot point>`` (the resultant virtual force as an arrow), all at the 3D
rate on ``sim_time``.
"""

from __future__ import annotations

import numpy as np

from vmdsl.record.columns import (
    fixed_column,
    pack_rgba,
    scalar_column,
    segment_column,
)
from vmdsl.record.layout import ElementSpec, entity_path
from vmdsl.record.writer import RunWriter

POINT_COLORS = {
    "robot": (255, 150, 30, 255),
    "virtual": (40, 200, 255, 255),
    "reference": (235, 70, 200, 255),
}
"""Point colours per kind (RGBA)."""

POINT_RADII = {"robot": 0.012, "virtual": 0.014, "reference": 0.010}
"""Point radii per kind [m]."""

ELEMENT_RADII = {"spring": 0.004, "damper": 0.0025, "follower": 0.0015, "inertance": 0.006}
"""Line radius per element category [m]; other categories use the spring radius."""

FORCE_RAMP = np.array(
    [[40, 60, 200], [30, 170, 230], [60, 200, 80], [250, 210, 40], [230, 40, 30]], dtype=float
)
"""Element colour ramp: no force (blue) ... largest |force| of the run (red)."""

ARROW_LENGTH = 0.15
"""Length of the longest force arrow of the run [m]."""

ARROW_STYLE = ((255, 230, 80, 255), 0.003)
"""Colour and radius [m] of the force arrows."""


def write_mechanism(w: RunWriter) -> None:
    """Points, elements (coloured by |force| up to ``w.force_scale``) and, if
    ``w.opts.arrows``, the resultant force arrows (``w.arrow_scale`` [m/N]); sets both scales
    from the run unless ``w.scales`` fixes them."""
    pos = _points(w)
    ended = [e for e in w.layout.elements if e.ends is not None]
    vecs = {e.name: np.asarray(w.log[f"element/{e.name}/force_vec"])[w.i3] for e in ended
            if f"element/{e.name}/force_vec" in w.log}
    forces = {e.name: force_magnitude(w.log, e, w.i3) for e in ended}
    w.force_scale = _nanmax([f for f in forces.values() if f is not None])
    resultants = _resultants(w, vecs)
    vmax = _nanmax([np.sqrt(np.einsum("ij,ij->i", v, v)) for v in resultants.values()])
    w.arrow_scale = ARROW_LENGTH / vmax if vmax > 0 else 0.0
    if w.scales is not None:
        w.force_scale, w.arrow_scale = w.scales
    for e in ended:
        a, b = pos.get(e.ends[0]), pos.get(e.ends[1])
        if a is None or b is None:
            continue
        entity = entity_path("/mechanism/elements", e.name)
        radius = ELEMENT_RADII.get(e.category, ELEMENT_RADII["spring"])
        w.static_fields(entity, "LineStrips3D", True, radii=[radius], labels=[e.name],
                        show_labels=[False])
        mag = forces[e.name]
        mag = np.zeros(len(w.i3)) if mag is None else mag
        w.send(entity, [w.times3], [
            segment_column(a, b),
            scalar_column("LineStrips3D", "colors", force_colors(mag, w.force_scale)),
        ])
    if w.arrow_scale > 0 and w.opts.arrows:
        for name, vec in resultants.items():
            if name in pos:
                _arrow(w, name, pos[name], vec)


def _points(w: RunWriter) -> dict[str, np.ndarray]:
    """Send every point the log has; their positions at the 3D samples [m] by name."""
    pos: dict[str, np.ndarray] = {}
    for p in w.layout.points:
        xyz = w.column(f"point/{p.name}")
        if xyz is None:
            continue
        pos[p.name] = xyz = xyz[w.i3]
        entity = entity_path("/mechanism/points", p.name)
        w.static_fields(entity, "Points3D", True, rgba=POINT_COLORS[p.kind],
                        radii=[POINT_RADII[p.kind]], labels=[p.name], show_labels=[False])
        w.send(entity, [w.times3], [fixed_column("Points3D", "positions", xyz)])
    return pos


def mechanism_scales(w: RunWriter) -> tuple[float, float]:
    """(element force scale [N], arrow scale [m/N]) of the writer's whole log: what
    :func:`write_mechanism` sets from it (reads the element forces at the 3D samples only,
    one read of each row group)."""
    ended = [e for e in w.layout.elements if e.ends is not None]
    vec_names = {e.name: f"element/{e.name}/force_vec" for e in ended
                 if f"element/{e.name}/force_vec" in w.log}
    force_names = {e.name: f"element/{e.name}/force" for e in ended
                   if e.name not in vec_names and f"element/{e.name}/force" in w.log}
    at = w.rows_of([*vec_names.values(), *force_names.values()], w.i3)
    vecs = {name: at[column] for name, column in vec_names.items()}
    forces = [np.sqrt(np.einsum("ij,ij->i", vecs[e.name], vecs[e.name])) if e.name in vecs
              else np.abs(at[force_names[e.name]][:, 0]) if e.name in force_names
              else None for e in ended]
    force_scale = _nanmax(forces)
    vmax = _nanmax([np.sqrt(np.einsum("ij,ij->i", v, v)) for v in _resultants(w, vecs).values()])
    return force_scale, (ARROW_LENGTH / vmax if vmax > 0 else 0.0)


def force_magnitude(log, e: ElementSpec, rows: np.ndarray | None = None) -> np.ndarray | None:
    """|force| of element ``e`` at log ``rows`` (all rows: None) [N]: the norm of its
    ``force_vec``, else the absolute value of its ``force``; None if the log has neither."""
    if f"element/{e.name}/force_vec" in log:
        v = np.asarray(log[f"element/{e.name}/force_vec"])
        v = v if rows is None else v[rows]
        return np.sqrt(np.einsum("ij,ij->i", v, v))
    if f"element/{e.name}/force" in log:
        f = np.abs(np.asarray(log[f"element/{e.name}/force"]))
        return f if rows is None else f[rows]
    return None


def largest_force(log, elements) -> float:
    """The largest finite |force| [N] of the ``elements`` with ends over the whole log."""
    return _nanmax([force_magnitude(log, e) for e in elements if e.ends is not None])


def force_colors(magnitude: np.ndarray, scale: float) -> np.ndarray:
    """Packed colours along :data:`FORCE_RAMP` for ``magnitude / scale`` in [0, 1]."""
    x = np.clip(np.nan_to_num(magnitude / scale if scale > 0 else magnitude * 0), 0, 1)
    pos = x * (len(FORCE_RAMP) - 1)
    i = np.minimum(pos.astype(int), len(FORCE_RAMP) - 2)
    w = (pos - i)[:, None]
    rgb = FORCE_RAMP[i] * (1 - w) + FORCE_RAMP[i + 1] * w
    rgba = np.column_stack([np.round(rgb), np.full(len(x), 255)])
    return pack_rgba(rgba)


def _resultants(w: RunWriter, vecs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Robot point -> total virtual force on it at the 3D samples [N]: ``force_vec`` of
    every element whose first end it is, minus that of every element whose second end
    it is (the reaction)."""
    kinds = {p.name: p.kind for p in w.layout.points}
    out: dict[str, np.ndarray] = {}
    for e in w.layout.elements:
        if e.ends is None or e.name not in vecs:
            continue
        for end, sign in ((e.ends[0], 1.0), (e.ends[1], -1.0)):
            if kinds.get(end) == "robot":
                v = np.nan_to_num(vecs[e.name]) * sign
                out[end] = out[end] + v if end in out else v
    return out


def _arrow(w: RunWriter, point: str, origin: np.ndarray, vec: np.ndarray) -> None:
    """The resultant force at a robot point as an arrow, scaled so the longest arrow of
    the run is :data:`ARROW_LENGTH`."""
    entity = entity_path("/mechanism/forces", point)
    w.style(entity, "Arrows3D", *ARROW_STYLE)
    w.send(entity, [w.times3], [
        fixed_column("Arrows3D", "origins", origin),
        fixed_column("Arrows3D", "vectors", vec * w.arrow_scale),
    ])


def _nanmax(arrays) -> float:
    """Largest finite value over ``arrays`` (0 when there is none)."""
    best = 0.0
    for a in arrays:
        if a is not None and a.size:
            finite = a[np.isfinite(a)]
            if finite.size:
                best = max(best, float(finite.max()))
    return best
