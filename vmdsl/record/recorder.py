"""Write a run as a rerun recording (``.rrd``) that replays without the simulator.

:func:`write_recording` takes a :class:`~vmdsl.runlog.RunLog`, the mechanism's
:class:`~vmdsl.record.layout.MechanismLayout`, the robot profile and the scene shapes, and
writes one file with a default blueprint. Everything time-varying goes through
``send_columns`` with prebuilt Arrow columns (:mod:`~vmdsl.record.columns`, one call per
entity), so a 20 s run at 1 kHz writes in a fraction of its simulation time. The parts:
:mod:`~vmdsl.record.scene` (robot from :mod:`~vmdsl.record.robot`, shapes, contact),
:mod:`~vmdsl.record.mechanism`, :mod:`~vmdsl.record.series`. ``docs/recording.md`` lists the
entity paths and timelines.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from vmdsl.geometry import Shape
from vmdsl.periodic import Crossings
from vmdsl.record.columns import RecordError
from vmdsl.record.layout import ELEMENT_QUANTITIES, MechanismLayout, energy_terms
from vmdsl.record.mechanism import mechanism_scales, write_mechanism
from vmdsl.record.scene import write_contact, write_scene
from vmdsl.record.series import (
    section_crossings_of,
    write_cycles,
    write_events,
    write_poincare,
    write_series,
    write_summary,
)
from vmdsl.record.writer import NO_ROBOT, RecordOptions, RunWriter
from vmdsl.robots import RobotProfile, load_profile
from vmdsl.runlog import RunLog


def write_recording(
    path: str | os.PathLike,
    log: RunLog,
    layout: MechanismLayout,
    profile: RobotProfile | str | None,
    shapes: Iterable[Shape] = (),
    cycles: Sequence[Mapping[str, Any]] | None = None,
    crossings: Crossings | None = None,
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
    crossings: Poincaré crossings (:class:`vmdsl.periodic.Crossings`), computed from
    ``q`` when None;
    decimate_3d / scalar_rate / robot_meshes / poincare_*: see :class:`RecordOptions`;
    recording_id: rerun recording id (default: a new UUID); hidden_links: URDF links not drawn
    (those a mounted tool replaces, such as the Franka hand under a knife).

    No viewer is started. The file is flushed and closed even when writing fails.
    """
    opts = RecordOptions(decimate_3d, scalar_rate, robot_meshes, poincare_joint,
                         poincare_angle, poincare_projection, tuple(quantities),
                         hidden_links=tuple(hidden_links))
    path, profile = _checked(path, log, profile, opts)
    if crossings is not None and not isinstance(crossings, Crossings):
        raise RecordError("crossings must be a vmdsl.periodic.Crossings (or None: computed "
                          f"from the log's q), got {type(crossings).__name__}")
    import rerun as rr

    from vmdsl.record.blueprint import default_blueprint

    shapes = list(shapes)
    cross = crossings if crossings is not None else section_crossings_of(
        log, opts.poincare_joint, opts.poincare_angle)
    path.parent.mkdir(parents=True, exist_ok=True)
    blueprint = default_blueprint(
        layout, energy_terms=energy_terms(log.groups), has_cycles=bool(cycles),
        has_crossings=cross is not None and len(cross) > 0, look_at=mechanism_centroid(log, layout),
        has_params=any(name.startswith("param/") for name in log.groups))
    rec = rr.RecordingStream(application_id, recording_id=recording_id or uuid.uuid4().hex)
    try:
        rec.save(path, default_blueprint=blueprint)
        writer = RunWriter(rec, log, layout, profile, opts)  # the whole run: its scales, events, cycles
        scales = writer.force_scale, writer.arrow_scale = mechanism_scales(writer)
        origin = float(writer.t[0]) if len(writer.t) else None
        for k, rows in enumerate(log.chunks(recorded_columns(log, opts))):  # the entities a row group at a time
            part = RunWriter(rec, rows, layout, profile, opts, statics=k == 0, scales=scales, origin=origin,
                             robot=writer.robot)
            write_scene(part, shapes)
            write_mechanism(part)
            write_contact(part)
            write_series(part)
            if k == 0:  # what the robot's visuals lack, once
                writer.missing += part.missing
            rec.flush()  # written to the file before the next group is read (rerun would queue it)
            del rows, part  # before the next group is read
        write_events(writer)
        write_cycles(writer, cycles or [])
        write_poincare(writer, cross)
        write_summary(writer, cycles or [], cross)
    finally:
        rec.flush()
        rec.disconnect()
    return path


def recorded_columns(log: RunLog, opts: RecordOptions) -> list[str]:
    """The columns a recording reads per row (what :func:`write_scene`, :func:`write_mechanism`,
    :func:`write_contact` and :func:`write_series` plot): a long run's parts are read back with
    these only."""
    quantities = set(opts.quantities) | {"force", "force_vec"}
    contact = {"contact/found", "contact/point", "contact/force", "contact/point_link", "contact/normal_force"}
    return [name for name in log.groups
            if name in ("t", "mode", "q", "dq", "tau", "wrench", "food/force") or name in contact
            or name.startswith(("point/", "energy/"))
            or (name.startswith("element/") and name.rsplit("/", 1)[-1] in quantities)]


def _checked(path, log, profile, opts: RecordOptions) -> tuple[Path, RobotProfile]:
    """The output path and the profile, or a :class:`RecordError` saying what is wrong."""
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
        return path, NO_ROBOT
    if isinstance(profile, RobotProfile):
        return path, profile
    from vmdsl.robots import ProfileError

    try:
        return path, load_profile(profile)
    except ProfileError as exc:
        raise RecordError(str(exc)) from None


def mechanism_centroid(log: RunLog, layout: MechanismLayout) -> tuple[float, float, float] | None:
    """Mean position of the mechanism's points at the first tick [m], None if unknown."""
    import numpy as np

    if len(log) == 0:
        return None
    names = [f"point/{p.name}" for p in layout.points if f"point/{p.name}" in log]
    first = next(log.blocks(names), {}) if names else {}  # the first row group only
    rows = [np.asarray(first[name][0], dtype=float) for name in names if name in first]
    rows = [r for r in rows if np.all(np.isfinite(r))]
    if not rows:
        return None
    c = np.mean(rows, axis=0)
    return (float(c[0]), float(c[1]), float(c[2]))
