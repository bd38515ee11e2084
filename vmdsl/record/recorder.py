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

import gc
import itertools
import os
import uuid
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from vmdsl.geometry import Shape
from vmdsl.periodic import Crossings
from vmdsl.record.columns import RecordError
from vmdsl.record.layout import ELEMENT_QUANTITIES, MechanismLayout, energy_terms
from vmdsl.record.mechanism import mechanism_scales, write_mechanism
from vmdsl.record.scene import write_contact, write_scene
from vmdsl.record.series import (
    SectionPass,
    mode_runs,
    section_crossings_of,
    write_cycles,
    write_events,
    write_mode,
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
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id, recording_id=recording_id or uuid.uuid4().hex)
    collecting = gc.isenabled()
    # Python's cyclic collector paused while writing: the arrays and columns are freed by
    # reference counting (no cycles worth collecting), and a collection the allocations here
    # trigger walks every object of the process (after a simulation: 0.05-0.14 s, measured;
    # it comes after the recording instead)
    gc.disable()
    try:
        writer = RunWriter(rec, log, layout, profile, opts)  # the whole run: its samples, events, cycles
        samples = np.union1d(writer.i3, writer.iscalar)
        # one batch (a 20 s run) sets the scales itself, and the crossings come from its reads
        scales, cross, section = None, crossings, None
        if len(samples) > BATCH_ROWS:  # several batches: the scales of the whole run first
            scales = writer.force_scale, writer.arrow_scale = mechanism_scales(writer)
        elif cross is None and opts.poincare_angle is not None and {"q", "dq"} <= set(log.groups) \
                and len(log) >= 2 and log.groups["q"] > opts.poincare_joint:
            section = SectionPass(opts.poincare_angle, opts.poincare_joint)  # from the rows read below
        if cross is None and section is None:
            cross = section_crossings_of(log, opts.poincare_joint, opts.poincare_angle)
        modes: list[tuple[np.ndarray, np.ndarray]] = []
        sizes: list[int] = []

        def each_group(start: int, block: dict) -> None:
            if "mode" in block:
                _add_mode_group(modes, sizes, len(block["t"]), mode_runs(block["t"], block["mode"]))
            if section is not None:
                section.add(start, block["t"], block["q"], block["dq"])

        batches = sampled_batches(log, samples, recorded_columns(log, opts), each_group)
        first = next(batches)  # a single batch: every row group read (the crossings complete)
        if section is not None:
            cross = section.crossings()
        blueprint = default_blueprint(
            layout, energy_terms=energy_terms(log.groups), has_cycles=bool(cycles),
            has_crossings=cross is not None and len(cross) > 0, look_at=first_centroid(first[0], layout),
            has_params=any(name.startswith("param/") for name in log.groups))
        rec.save(path, default_blueprint=blueprint)
        path_before = None
        for k, (rows, taken) in enumerate(itertools.chain([first], batches)):
            own = (np.flatnonzero(np.isin(taken, writer.i3)), np.flatnonzero(np.isin(taken, writer.iscalar)))
            part = RunWriter(rec, rows, layout, profile, opts, statics=k == 0, scales=scales, samples=own,
                             robot=writer.robot)
            part.path_before = path_before
            write_scene(part, shapes)
            write_mechanism(part)
            write_contact(part)
            write_series(part, mode=False)
            if k == 0:  # what the robot's visuals lack, once
                writer.missing += part.missing
            if scales is None:
                writer.force_scale, writer.arrow_scale = part.force_scale, part.arrow_scale
            path_before = part.path_after
            if scales is not None:  # several batches: written to the file before the next is read
                rec.flush()  # (rerun would queue it); the last is encoded while the rest is built
            del rows, part  # before the next batch is read
        write_mode_groups(writer, modes)
        write_events(writer)
        write_cycles(writer, cycles or [])
        write_poincare(writer, cross)
        write_summary(writer, cycles or [], cross)
    finally:
        rec.flush()
        rec.disconnect()
        if collecting:
            gc.enable()
    return path


BATCH_ROWS = 8192
"""The most sampled rows (the 3D and the series samples together) sent in one batch [-]: a
20 s run at 1 kHz is one batch (6,000 rows, every entity one ``send_columns`` call), a longer
run several, each at most this many rows of the log's width in memory (16 MB for 250 columns)."""


def sampled_batches(log: RunLog, rows: np.ndarray, names: list[str], each_group=None):
    """The log's ``rows`` (sorted indices: the 3D and series samples) as in-memory logs of at
    most :data:`BATCH_ROWS` rows (the columns ``names``, the others NaN; always one, empty
    for an empty log), each with the log rows it took, read a row group at a time
    (:meth:`RunLog.blocks`: one read of each part); ``each_group(start, block)`` sees every
    row group read (its first row, its columns: every row, not only the samples)."""
    names = [n for n in names if n in log]
    done, start, batch = 0, 0, None
    for block in log.blocks(names) if names else ():
        n = len(block["t"])
        if each_group is not None:
            each_group(start, block)
        lo, hi = np.searchsorted(rows, [start, start + n])
        take = rows[lo:hi] - start
        at = 0
        while at < len(take):
            if batch is None:
                batch = RunLog(log.groups, capacity=min(BATCH_ROWS, len(rows) - done), meta=log.meta)
            k = min(len(take) - at, batch.capacity - batch.n)
            picked = take[at: at + k]
            for name in names:
                batch.data[batch.n: batch.n + k, log.slices[name]] = block[name][picked].reshape(k, -1)
            batch.n = batch.filled = batch.n + k
            at += k
            done += k
            if batch.n == batch.capacity:
                yield batch, rows[done - batch.n: done]
                batch = None
        start += n
    if batch is not None or done == 0:
        yield (batch, rows[done - batch.n: done]) if batch is not None else (
            RunLog(log.groups, capacity=1, meta=log.meta), rows[:0])


def _add_mode_group(modes: list, sizes: list[int], rows: int, runs: tuple[np.ndarray, np.ndarray]) -> None:
    """Append a row group's mode changes (:func:`mode_runs`: the mode is drawn a row group at
    a time, as since the run log streams them); a group shorter than half the first (the
    run's tail) joins the one before instead (only the last group can be short)."""
    if sizes and rows < sizes[0] // 2:
        t0, m0 = modes.pop()
        runs = mode_runs(np.concatenate([t0, runs[0]]), np.concatenate([m0, runs[1]]))
        rows += sizes.pop()
    modes.append(runs)
    sizes.append(rows)


def write_mode_groups(w: RunWriter, modes: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """The mode lane and step plot, a row group's changes at a time (:func:`write_mode`)."""
    if "mode" not in w.log:
        w.missing.append("mode")
        return
    for k, (t, mode) in enumerate(modes):
        write_mode(w, t, mode, statics=k == 0)
    if not modes:
        write_mode(w, np.zeros(0), np.zeros(0))


def recorded_columns(log: RunLog, opts: RecordOptions) -> list[str]:
    """The columns a recording reads per row (what :func:`write_scene`, :func:`write_mechanism`,
    :func:`write_contact` and :func:`write_series` plot): a long run's parts are read back with
    these only."""
    quantities = set(opts.quantities) | {"force", "force_vec"}
    contact = {"contact/found", "contact/point", "contact/force", "contact/point_link", "contact/normal_force"}
    return [name for name in log.groups
            if name in ("t", "mode", "q", "dq", "tau", "wrench", "food/force") or name in contact
            or name.startswith(("point/", "energy/", "param/"))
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


def first_centroid(log: RunLog, layout: MechanismLayout) -> tuple[float, float, float] | None:
    """Mean position of the mechanism's points at the log's first row [m] (the run's first
    tick: the first batch of :func:`sampled_batches`), None if unknown."""
    if len(log) == 0:
        return None
    names = [f"point/{p.name}" for p in layout.points if f"point/{p.name}" in log]
    rows = [np.asarray(log.data[0, log.slices[name]], dtype=float) for name in names]
    rows = [r for r in rows if np.all(np.isfinite(r))]
    if not rows:
        return None
    c = np.mean(rows, axis=0)
    return (float(c[0]), float(c[1]), float(c[2]))
