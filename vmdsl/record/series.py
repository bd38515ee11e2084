"""The plotted part of a recording: time series, events, cycles, the Poincaré section, the
summary.

Entities (docs/recording.md): ``/series/...`` (element quantities per category, energy and
power terms, wrist wrench, joints, mode), ``/mode``, ``/events/<kind>``, ``/cycles/<metric>``,
``/poincare/{section,return_step,period}``, ``/poincare`` and ``/summary``. The crossings and
f_cut are :mod:`vmdsl.periodic`'s, as the cutting metrics' (the numbers of ``metrics.json``).
"""

from __future__ import annotations

import json
import math
from typing import Any, Mapping, Sequence

import numpy as np

from vmdsl.periodic import Crossings, cut_mode_indices, cut_switches, log_crossings, section_crossings, switch_rate
from vmdsl.record.columns import (
    cycle_numbers,
    fixed_column,
    pack_rgba,
    scalar_column,
    sim_times,
    text_column,
)
from vmdsl.record.layout import ElementSpec, energy_panels, energy_terms
from vmdsl.record.mechanism import ARROW_LENGTH
from vmdsl.record.writer import RunWriter
from vmdsl.runlog import RunLog

EVENT_LEVELS = {"switch": "INFO", "fault": "ERROR"}
"""TextLog level per event kind; other kinds are logged as DEBUG."""

CYCLE_SUMMARY = ("F_avg", "F_peak", "v_avg", "v_peak", "period", "work")
"""Per-cycle metrics whose mean, min and max the summary tabulates."""

SERIES_MARKERS = {"Circle": 1, "Diamond": 2}
"""rerun's MarkerShape numbers of the markers used."""

STEP_AFTER = 2
"""rerun's InterpolationMode number of a step plot (StepAfter)."""


def write_series(w: RunWriter, mode: bool = True) -> None:
    """Element quantities (one entity per quantity and category, one instance per element
    in layout order: ``/series/elements/force/spring`` holds k1, k2, ...), energy and power
    terms, the wrist wrench, joint values, the params switch actions set and (``mode``) the
    mode, from the writer's rows (a recording sends the mode from every row instead:
    :func:`write_mode`)."""
    rows = w.iscalar
    categories: dict[str, list[ElementSpec]] = {}
    for e in w.layout.elements:
        categories.setdefault(e.category, []).append(e)
    for quantity in w.opts.quantities:
        for category, elements in categories.items():
            present = [e for e in elements if f"element/{e.name}/{quantity}" in w.log]
            if present:
                entity = "/series/elements/" + "/".join(
                    w.rr.escape_entity_path_part(p) for p in (quantity, category))
                w.series(entity, w.columns_at(rows, [f"element/{e.name}/{quantity}"
                                                     for e in present]), [e.name for e in present])
    terms = energy_terms(w.log.groups, after_run=w.opts.after_run_energy)
    for entity, _title, group in energy_panels(terms):
        w.series(entity, w.columns_at(rows, [f"energy/{t}" for t in group]), group)
    _wrench(w, rows)
    joints = list(w.profile.joint_names)
    for group in ("q", "dq", "tau") if w.opts.joint_series else ():
        if group in w.log:
            v = w.block(group)[rows]
            labels = (joints if len(joints) == v.shape[1]
                      else [f"{group}{i + 1}" for i in range(v.shape[1])])
            w.series(f"/series/joints/{group}", v, labels)
    for name in w.log.groups:  # params that switch actions set (an adapted k2), one entity each
        if name.startswith("param/"):
            w.series("/series/params/" + w.rr.escape_entity_path_part(name[len("param/"):]),
                     w.block(name)[rows, 0], [name[len("param/"):]])
    modes = w.column("mode") if mode else None
    if modes is not None:
        write_mode(w, w.t, modes)


def _wrench(w: RunWriter, rows: np.ndarray) -> None:
    """Wrist force (components and norm) and torque; the board's normal force and the food's
    force (a scene with food) beside them."""
    if w.column("wrench") is None:
        return
    wrench = w.block("wrench")[rows]
    w.series("/series/wrench/force", wrench[:, :3], ["fx", "fy", "fz"])
    w.series("/series/wrench/force_norm", np.linalg.norm(wrench[:, :3], axis=1), ["|F|"])
    if wrench.shape[1] >= 6:
        w.series("/series/wrench/torque", wrench[:, 3:6], ["tx", "ty", "tz"])
    if "contact/normal_force" in w.log:  # the board's push, for comparison
        w.series("/series/wrench/contact_normal", w.block("contact/normal_force")[rows, 0],
                 ["board normal force"])
    if "food/force" in w.log:  # the food's resistance (docs/food.md), felt by the wrist
        w.series("/series/wrench/food_force", np.linalg.norm(w.block("food/force")[rows], axis=1),
                 ["|food force|"])


def mode_runs(t: np.ndarray, mode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(times [s], modes) of the rows where the finite ``mode`` changes (its first finite row
    included) and of its last finite row: all :func:`write_mode` draws of them (the same
    from these rows as from all)."""
    t, mode = np.asarray(t, dtype=float), np.asarray(mode, dtype=float)
    ok = np.flatnonzero(np.isfinite(mode))
    if ok.size == 0:
        return np.zeros(0), np.zeros(0)
    m = mode[ok]
    starts = np.flatnonzero(np.concatenate([[True], m[1:] != m[:-1]]))
    keep = ok[np.unique(np.append(starts, ok.size - 1))]
    return t[keep], mode[keep]


def write_mode(w: RunWriter, t: np.ndarray, mode: np.ndarray, statics: bool = True) -> None:
    """Mode index as a step plot and mode names as a state lane, one row per change (and the
    last tick) of ``mode`` at times ``t`` [s]; ``statics``: the plot's style too."""
    if statics:
        w.static_fields("/series/mode", "SeriesLines", names=["mode"], interpolation_mode=[STEP_AFTER])
    ok = np.flatnonzero(np.isfinite(mode))
    if ok.size == 0:
        return
    m = mode[ok]
    idx = ok[np.concatenate([[0], np.flatnonzero(m[1:] != m[:-1]) + 1])]
    w.send("/series/mode", [sim_times(np.append(t[idx], t[ok[-1]]))],
           [scalar_column("Scalars", "scalars", np.append(mode[idx], mode[ok[-1]]))])
    names = [mode_name(w.layout.modes, v) for v in mode[idx]]
    w.send("/mode", [sim_times(t[idx])], [text_column("StateChange", "state", names)])


def mode_name(modes: Sequence[str], index: float) -> str:
    """The name of mode ``index`` (its number if the layout has no such mode)."""
    i = int(index)
    return modes[i] if 0 <= i < len(modes) else str(i)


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


def write_events(w: RunWriter) -> None:
    """One TextLog row per event at its time (the first tick, marked, if it has none)."""
    t0 = float(w.t[0]) if len(w.t) else 0.0
    by_kind: dict[str, list[tuple[float, str]]] = {}
    for ev in w.log.events:
        text = event_text(ev)
        try:
            t = float(ev.get("t"))
        except (TypeError, ValueError):
            t = math.nan
        if not math.isfinite(t):
            t, text = t0, "[time unknown] " + text
        by_kind.setdefault(str(ev.get("kind", "event")), []).append((t, text))
    for kind, rows in by_kind.items():
        level = EVENT_LEVELS.get(kind, "DEBUG")
        w.send("/events/" + w.rr.escape_entity_path_part(kind), [sim_times([r[0] for r in rows])], [
            text_column("TextLog", "text", [r[1] for r in rows]),
            text_column("TextLog", "level", [level] * len(rows)),
        ])


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def write_cycles(w: RunWriter, cycles: Sequence[Mapping[str, Any]]) -> None:
    """One row per cycle and numeric metric, on ``cycle`` (its index) and ``sim_time`` (its
    end)."""
    if not cycles:
        return
    index = np.array([int(c.get("index", i)) for i, c in enumerate(cycles)])
    t_end = np.array([float(c.get("t_end", np.nan)) for c in cycles])
    times = [cycle_numbers(index), sim_times(np.where(np.isfinite(t_end), t_end, 0.0))]
    keys: list[str] = []
    for c in cycles:
        keys += [k for k, v in c.items()
                 if k not in ("index", "t_start", "t_end") and k not in keys and _is_number(v)]
    for k in keys:
        values = np.array([float(c[k]) if _is_number(c.get(k)) else np.nan for c in cycles])
        _points_series(w, "/cycles/" + w.rr.escape_entity_path_part(k), k, "Circle", times,
                       values)


def _points_series(w: RunWriter, entity: str, name: str, marker: str, times, values) -> None:
    """A series drawn as markers (per-cycle and per-crossing values)."""
    w.static_fields(entity, "SeriesPoints", names=[name], markers=[SERIES_MARKERS[marker]],
                    marker_sizes=[3.0])
    w.send(entity, times, [scalar_column("Scalars", "scalars", values)])


def section_crossings_of(log: RunLog, joint: int = 0, angle: float | None = None) -> Crossings | None:
    """The Poincaré crossings of a run (:func:`vmdsl.periodic.section_crossings`): joint
    ``joint`` passing ``angle`` [rad] (default: the middle of its range over the run)
    upwards; the velocities are the log's ``dq``, else ``q`` differentiated. None without
    ``q`` or with fewer than two rows."""
    if "q" not in log or len(log) < 2 or log.groups["q"] <= joint:
        return None
    if angle is None:
        x = log.column("q", joint)
        finite = x[np.isfinite(x)]
        angle = float((finite.min() + finite.max()) / 2) if finite.size else 0.0
    if "dq" in log:  # the rows around each crossing only (a long run's q and dq are read back)
        return log_crossings(log, angle, joint=joint)
    t = np.asarray(log["t"], dtype=float)
    q = np.asarray(log["q"], dtype=float).reshape(len(t), -1)
    return section_crossings(t, q, angle, joint=joint, dq=np.gradient(q, t, axis=0))


class SectionPass:
    """The crossings :func:`section_crossings_of` finds (with ``dq``), gathered a row group at
    a time from the groups a recording reads anyway (:meth:`add`, in row order): each group
    with the row before it, so that a crossing between two groups counts once; the same
    numbers as :func:`vmdsl.periodic.log_crossings`, without reading ``q`` and ``dq`` again."""

    def __init__(self, angle: float, joint: int = 0) -> None:
        self.angle, self.joint = float(angle), int(joint)
        self.found: list[Crossings] = []
        self.offsets: list[int] = []
        self.last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # the row before the next group

    def add(self, start: int, t: np.ndarray, q: np.ndarray, dq: np.ndarray) -> None:
        """The group of rows ``start`` .. of times ``t`` [s], ``q`` (n, nq) [rad] and ``dq``."""
        if not len(t):
            return
        if self.last is not None:
            t, q, dq = (np.concatenate([np.asarray(before)[None], now]) for before, now in zip(self.last, (t, q, dq)))
            start -= 1
        self.found.append(section_crossings(t, q, self.angle, joint=self.joint, dq=dq))
        self.offsets.append(start)
        self.last = t[-1], q[-1], dq[-1]

    def crossings(self) -> Crossings:
        """Every crossing of the groups added (index: the run's row before each crossing)."""
        nq = self.last[1].shape[0] if self.last is not None else self.joint + 1
        parts = self.found or [section_crossings(np.zeros(0), np.zeros((0, nq)), self.angle,
                                                 joint=self.joint, dq=np.zeros((0, nq)))]
        offsets = self.offsets or [0]
        return Crossings(np.concatenate([c.times for c in parts]),
                         np.concatenate([c.index + o for c, o in zip(parts, offsets)]),
                         np.concatenate([c.fraction for c in parts]),
                         np.concatenate([c.q for c in parts]).reshape(-1, nq),
                         np.concatenate([c.dq for c in parts]).reshape(-1, nq), self.joint, self.angle)


def write_poincare(w: RunWriter, cross: Crossings | None) -> None:
    """The section: one Points2D row per crossing k (on ``cycle`` = k and its time), the
    return step |x_k - x_(k-1)| and the period between crossings."""
    if cross is None or len(cross) == 0:
        return
    k = len(cross)
    q = np.asarray(cross.q, dtype=float).reshape(k, -1)
    dq = (np.zeros_like(q) if cross.dq is None
          else np.asarray(cross.dq, dtype=float).reshape(k, -1))
    j = w.opts.poincare_projection
    if j is None:
        j = 1 if cross.joint != 1 else 0
    j = min(j, q.shape[1] - 1)
    w.send("/poincare/section", [cycle_numbers(np.arange(k)), sim_times(cross.times)], [
        fixed_column("Points2D", "positions", np.column_stack([q[:, j], dq[:, j]])),
        scalar_column("Points2D", "colors", _crossing_colors(k)),
        scalar_column("Points2D", "radii", np.where(np.arange(k) == k - 1, -6.0, -3.5)),
    ])
    w.static("/poincare", w.rr.TextDocument(
        f"Poincaré section: joint {cross.joint + 1} passing {cross.qbar:.4g} rad upwards. "
        f"Points: (q, dq) of joint {j + 1} [rad, rad/s] at each crossing (2D view: +y is "
        f"drawn downwards). return_step: |x_k - x_(k-1)| of the state without "
        f"q{cross.joint + 1}.",
        media_type="text/markdown"))
    if k >= 2:
        keep = [i for i in range(q.shape[1]) if i != cross.joint]
        step = np.linalg.norm(np.diff(np.column_stack([q[:, keep], dq]), axis=0), axis=1)
        later = [cycle_numbers(np.arange(1, k)), sim_times(cross.times[1:])]
        _points_series(w, "/poincare/return_step", "return_step", "Diamond", later, step)
        _points_series(w, "/poincare/period", "period", "Diamond", later, cross.periods())


def _crossing_colors(count: int) -> np.ndarray:
    """Earlier crossings grey-blue, the last one bright orange."""
    c = np.tile(np.array([[120, 140, 190, 200]]), (count, 1))
    c[-1] = (255, 150, 30, 255)
    return pack_rgba(c)


def cut_frequency_of(w: RunWriter) -> float:
    """The run's f_cut [Hz] as ``metrics.json`` has it (:func:`vmdsl.periodic.switch_rate`
    over the cut -> raise switches of the ``mode`` column; the cutting mode is the log's
    ``meta["cut_mode"]``, else ``cut``); NaN without a cutting mode or a ``mode`` column."""
    modes = cut_mode_indices(w.layout.modes, w.log.meta.get("cut_mode"))
    if modes is None or "mode" not in w.log or len(w.log) < 2:
        return math.nan
    return switch_rate(len(cut_switches(w.log["mode"], *modes)), float(w.t[-1] - w.t[0]))


def _rate(rate: float | None) -> str:
    return "every tick" if not rate else f"{rate:g} Hz"


def write_summary(w: RunWriter, cycles: Sequence[Mapping[str, Any]], cross: Crossings | None) -> None:
    """``/summary``: robot, ticks, rates, switch and fault counts, f_cut, cycle-metric means,
    scales, what the log lacks, the run's meta."""
    n = len(w.log)
    duration = float(w.t[-1] - w.t[0]) if n > 1 else 0.0
    kinds = [e.get("kind") for e in w.log.events]
    lines = [
        "# Run summary",
        "",
        f"- robot: `{w.profile.name}`, {n} ticks, {duration:.3f} s",
        f"- 3D rate: {_rate(w.opts.decimate_3d)}, series rate: {_rate(w.opts.scalar_rate)}",
        f"- switches: {kinds.count('switch')}, faults: {kinds.count('fault')}, "
        f"f_cut: {_fmt(cut_frequency_of(w))} Hz",
        f"- cycles: {len(cycles)}, Poincaré crossings: {0 if cross is None else len(cross)}",
        f"- force arrows: {_fmt(w.arrow_scale)} m/N (longest = {ARROW_LENGTH} m); "
        f"element colour red = {_fmt(w.force_scale)} N",
    ]
    if cycles:
        lines += ["", "| metric | mean | min | max |", "|---|---|---|---|"]
        for key in CYCLE_SUMMARY:
            vals = np.array([float(c[key]) for c in cycles if _is_number(c.get(key))])
            if vals.size:
                lines.append(f"| {key} | {_fmt(vals.mean())} | {_fmt(vals.min())} "
                             f"| {_fmt(vals.max())} |")
    if w.missing:
        lines += ["", "Not in the log (not drawn): " + ", ".join(sorted(set(w.missing)))]
    if w.log.meta:
        lines += ["", "## meta", "", "```json",
                  json.dumps(w.log.meta, indent=2, default=str, sort_keys=True), "```"]
    w.static("/summary", w.rr.TextDocument("\n".join(lines), media_type="text/markdown"))
