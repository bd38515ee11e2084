"""The paper's cutting performance metrics, computed from a :class:`vmdsl.runlog.RunLog`.

Columns read: ``t`` [s], ``mode`` (mechanism mode index), ``wrench`` (6, world axes
[N, N*m], the force the knife exerts on the wrist first), ``wrist_pos`` [m] and ``wrist_vel``
[m/s] (3 each), and optionally ``wrench_fresh`` (1 on rows where a new sensor sample
arrived). Sensor quantities use only the fresh samples: the rows with ``wrench_fresh`` set,
or every ``sample_every``-th row, or every row if the log has neither (a log at the sensor
rate). Velocities use every row of a phase (the robot state is sampled at the control rate).

Definitions (Zhang et al., "Periodic robust robotic rock chop via virtual model control"):

- Cutting phase i: a maximal run of rows in the cutting mode, with sensor sampling times
  C_cut,i = {t_1..t_Ni}:  F_avg,i = sum_{t in C_cut,i} |F(t)| / N_i,
  F_peak,i = max_{t in C_cut,i} |F(t)|, and v_avg,i, v_peak,i the same for |v| of the wrist.
- f_cut = (N_switch - 1) / T, N_switch the number of cut -> raise transitions in the run,
  T its duration (t_last - t_first). With no switch at all f_cut is 0.
- Cycle j runs from one cut -> raise switch to the next (so a run with N_switch switches has
  N_switch - 1 cycles, and each cycle ends with one complete cutting phase). Its work is
  E_C,j = sum_{t_i in C_j \\ {t_N}} F(t_i)^T (x(t_{i+1}) - x(t_i)) over the cycle's sensor
  samples C_j = {t_1..t_N}, x the wrist position, and F the force the robot applies to the
  environment: F = -wrench[:3] (``force_sign``), so dissipation by food and board counts
  positive.
- Periodicity: after skipping the first ``skip`` cycles, mean, population std and relative std
  of the cycle period and of the cycles' F_peak (and of E_C).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from vmdsl.periodic import (  # the switches and the section: one implementation, re-exported here
    Crossings,
    cut_mode_indices,
    cut_switches,
    mode_rows,
    section_crossings,
    section_level,
    switch_rate,
    true_runs,
)
from vmdsl.runlog import RunLog

__all__ = [
    "ContactSummary", "Crossings", "CuttingMetrics", "CycleMetrics", "MetricsError", "PhaseMetrics",
    "Spread", "beyond_board_rows", "cut_mode_indices", "cut_switches", "cutting_metrics", "format_summary", "mode_rows",
    "on_board_rows", "period_deviation", "poincare_crossings", "section_crossings", "section_level",
    "switch_rate", "true_runs",
]


class MetricsError(Exception):
    """The run log lacks what the metrics need; the message names the missing columns."""


@dataclass
class PhaseMetrics:
    """One cutting phase: times [s], forces [N], speeds [m/s]; ``complete`` if it ended with
    a cut -> raise switch (rather than with the end of the log)."""

    index: int
    t_start: float
    t_end: float
    n_samples: int
    f_avg: float
    f_peak: float
    v_avg: float
    v_peak: float
    complete: bool


@dataclass
class CycleMetrics:
    """One cycle between consecutive cut -> raise switches: times [s], work [J], and the
    cutting phase that ends it."""

    index: int
    t_start: float
    t_end: float
    period: float
    work: float
    n_samples: int
    f_avg: float
    f_peak: float
    v_avg: float
    v_peak: float
    # blade on the board (logs with contact columns; NaN otherwise): fraction of the cycle's
    # rows with a MuJoCo contact, fraction on the board (contact, or the edge within
    # ON_BOARD_TOL of it), onsets (airborne -> on the board), airborne time [s], roll travel
    # of the contact point along the blade [m] (max - min of its position)
    contact: float = math.nan
    on_board: float = math.nan
    onsets: int = 0
    airborne: float = math.nan
    roll_travel: float = math.nan


#: The blade counts as on the board when MuJoCo reports a blade-board contact or the edge's
#: lowest point is within this gap [m] of the board: the contact model's indentation scale.
#: The rock-chop scenes' board contact lets the edge sink ~0.1 mm at 5-25 N (median 0.08-0.10
#: mm, 95th percentile 0.26-0.28 mm, measured), as a steel edge sinks into polyethylene;
#: MuJoCo's soft contact has no surface that springs back, so its force vanishes as soon as the
#: edge rises to the undeformed surface (distance 0), while a real board's surface would follow
#: an edge that rises by less than its indentation. Such unloadings (median 9 um, at most
#: 0.17 mm high, measured) are not the blade leaving the board; a lift-off before a landing
#: is millimetres to centimetres.
ON_BOARD_TOL = 0.0002


#: A contact point further than this outside the board's top face [m] is beyond its edge.
EDGE_TOL = 0.001


@dataclass
class ContactSummary:
    """The run's contact after the first touchdown (at ``t_first`` [s]): fractions of the rows
    on the board (MuJoCo contact or the edge within :data:`ON_BOARD_TOL`) and with a MuJoCo
    contact alone; onsets (off -> on the board) after it, also per complete cycle, and the
    MuJoCo contact's own onsets; the largest gap [m]. Beyond the board's edge
    (:func:`beyond_board_rows`): the fraction of the rows after the first touchdown whose
    contact lies outside the board's top face (not counted as on the board), the first such
    time [s] (NaN: none) and how far past the edge the contact went [m]."""

    t_first: float
    contact: float
    on_board: float
    onsets: int
    max_gap: float
    onsets_per_cycle: float = math.nan
    contact_onsets: int = 0
    beyond_edge: float = 0.0
    t_beyond_edge: float = math.nan
    max_beyond_edge: float = 0.0


@dataclass
class Spread:
    """Cycle-to-cycle spread of one quantity over ``n`` cycles: mean, population std,
    relative std (std / |mean|)."""

    n: int
    mean: float
    std: float
    rel_std: float


@dataclass
class CuttingMetrics:
    """Everything :func:`cutting_metrics` computes; :meth:`to_dict` is JSON-ready."""

    duration: float
    n_switch: int
    f_cut: float
    n_cycles: int
    skip: int
    cut_mode: int
    phases: list[PhaseMetrics] = field(default_factory=list)
    cycles: list[CycleMetrics] = field(default_factory=list)
    period: Spread | None = None
    f_peak: Spread | None = None
    work: Spread | None = None
    f_avg_mean: float = math.nan
    f_peak_mean: float = math.nan
    v_avg_mean: float = math.nan
    v_peak_mean: float = math.nan
    f_ratio_median: float = math.nan  # median over cycles of F_peak / F_avg of their cut
    contact: ContactSummary | None = None
    energy: list = field(default_factory=list)  # per cycle: vmdsl.sim.energy.CycleEnergy dicts

    def to_dict(self) -> dict:
        """Plain data (NaN becomes None) for ``metrics.json``."""
        return _clean(asdict(self))

    def save_json(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path


def _clean(value):
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


REQUIRED = ("t", "mode", "wrench", "wrist_pos", "wrist_vel")


def cutting_metrics(
    log: RunLog,
    cut_mode: int,
    *,
    raise_mode: int | None = None,
    skip: int = 2,
    sample_every: int | None = None,
    force_sign: float = -1.0,
    switches: int | None = None,
) -> CuttingMetrics:
    """The paper's metrics for one run.

    cut_mode: mode index of the cutting phase; raise_mode: index of the raising phase (None:
    any other mode counts as raising for the switch count); skip: cycles ignored by the
    periodicity spread; sample_every: use every k-th row as a sensor sample instead of the
    ``wrench_fresh`` column; force_sign: F = force_sign * wrench[:3] in the work (-1: the
    force the robot applies to the environment); switches: only the log up to its
    ``switches``-th cut -> raise switch (e.g. the cuts of a given length of slicing).
    """
    missing = [c for c in REQUIRED if c not in log]
    if missing:
        raise MetricsError(
            f"the run log lacks column(s) {', '.join(missing)}; it has {', '.join(log.names())}"
        )
    if skip < 0:
        raise ValueError("skip must be >= 0")
    if switches is not None:
        log = _up_to_switch(log, cut_mode, raise_mode, switches)
    n = len(log)
    t = np.asarray(log["t"], dtype=float)
    duration = float(t[-1] - t[0]) if n > 1 else 0.0
    mode = np.asarray(log["mode"], dtype=float)
    cutting, raising = mode_rows(mode, cut_mode, raise_mode)
    force, speed, wrench_f = [], [], []  # a row group at a time: a long run's columns are read back
    for block in log.blocks(["wrench", "wrist_vel"]):
        force.append(np.linalg.norm(block["wrench"][:, :3], axis=1))
        speed.append(np.linalg.norm(block["wrist_vel"], axis=1))
        wrench_f.append(force_sign * block["wrench"][:, :3])
    force, speed = (np.concatenate(x) if x else np.zeros(0) for x in (force, speed))
    wrench_f = np.concatenate(wrench_f) if wrench_f else np.zeros((0, 3))
    fresh = _fresh_rows(log, n, sample_every)

    switches = cut_switches(mode, cut_mode, raise_mode)
    n_switch = int(len(switches))
    f_cut = switch_rate(n_switch, duration)

    phases = []
    phase_by_stop = {}
    for i, (a, b) in enumerate(true_runs(cutting)):  # rows a..b-1
        complete = bool(b < n and raising[b])
        phases.append(_phase(i, t, a, b, force, speed, fresh, complete))
        phase_by_stop[b] = phases[-1]

    pos = np.asarray(log["wrist_pos"], dtype=float)
    cycles = []
    for j in range(n_switch - 1):
        a, b = int(switches[j]), int(switches[j + 1])  # rows a..b-1
        rows = np.flatnonzero(fresh[a:b]) + a
        work = float(np.sum(np.einsum("ij,ij->i", wrench_f[rows[:-1]],
                                      pos[rows[1:]] - pos[rows[:-1]]))) if len(rows) > 1 else 0.0
        cut = phase_by_stop.get(b)  # the cutting phase whose last row is b - 1
        cycles.append(CycleMetrics(
            index=j, t_start=float(t[a]), t_end=float(t[b]), period=float(t[b] - t[a]),
            work=work, n_samples=int(len(rows)),
            f_avg=cut.f_avg if cut else math.nan, f_peak=cut.f_peak if cut else math.nan,
            v_avg=cut.v_avg if cut else math.nan, v_peak=cut.v_peak if cut else math.nan,
        ))

    contact = None
    if "contact/found" in log and "contact/gap" in log:
        contact = _add_contact(log, t, switches, cycles)
    used = cycles[skip:]
    complete = [p for p in phases if p.complete]
    return CuttingMetrics(
        duration=duration,
        n_switch=n_switch,
        f_cut=f_cut,
        n_cycles=len(cycles),
        skip=skip,
        cut_mode=int(cut_mode),
        phases=phases,
        cycles=cycles,
        period=_spread([c.period for c in used]),
        f_peak=_spread([c.f_peak for c in used]),
        work=_spread([c.work for c in used]),
        f_avg_mean=_mean([p.f_avg for p in complete]),
        f_peak_mean=_mean([p.f_peak for p in complete]),
        v_avg_mean=_mean([p.v_avg for p in complete]),
        v_peak_mean=_mean([p.v_peak for p in complete]),
        f_ratio_median=_median([c.f_peak / c.f_avg for c in cycles if c.f_avg > 0]),
        contact=contact,
    )


def _up_to_switch(log: RunLog, cut_mode: int, raise_mode: int | None, k: int) -> RunLog:
    """A view of ``log`` ending at the first row after its ``k``-th cut -> raise switch (the
    whole log if it has fewer)."""
    if k < 1:
        raise ValueError("switches must be >= 1")
    rows = cut_switches(log["mode"], cut_mode, raise_mode)
    return log.head(int(rows[k - 1]) + 1) if len(rows) >= k else log


def period_deviation(cycles: list[CycleMetrics], start: int = 2) -> tuple[float, float]:
    """The periods of ``cycles[start:]``: (relative std, largest relative deviation from their
    median) [-]; NaN with fewer than two."""
    periods = np.array([c.period for c in cycles[start:]], dtype=float)
    if len(periods) < 2:
        return math.nan, math.nan
    median = float(np.median(periods))
    return float(periods.std() / periods.mean()), float(np.abs(periods / median - 1.0).max())


def beyond_edge_warning(c: ContactSummary) -> str:
    """The report's line for a run whose blade rocked beyond the board's edge."""
    return (f"warning: from t = {c.t_beyond_edge:.2f} s the blade touched the board's plane beyond its edge "
            f"(up to {1e3 * c.max_beyond_edge:.0f} mm past it, {100 * c.beyond_edge:.1f}% of the rows): the "
            f"board collides as a half-space there (contact.board_collision = \"plane\"), so the rocking "
            f"went on as if it continued; those rows do not count as on the board. Keep the slicing plane "
            f"over the board (a shorter run or thinner slices) or set --scene-set contact.board_collision=box")


def last_cut_plane(log, cut_mode: int, until: float | None = None, point: str = "r21") -> float:
    """World x [m] of the slicing plane of the last cut (rows of ``cut_mode``) up to time
    ``until`` [s] (None: the whole log), from a mechanism point that lies in that plane (the
    rock chop's cut reference r21). A board that collides as a half-space would let a blade
    rock beyond its edge: compare this with the board's extent."""
    t = np.asarray(log["t"], dtype=float).ravel()
    cutting = np.rint(np.asarray(log["mode"], dtype=float).ravel()) == cut_mode
    if until is not None:
        cutting &= t <= until
    return float(np.asarray(log[f"point/{point}"])[cutting, 0].max())


def beyond_board_rows(log) -> tuple[np.ndarray, np.ndarray] | None:
    """(beyond the edge, distance past it [m]) per row: a blade-board contact whose point lies
    more than :data:`EDGE_TOL` outside the board's top face (its x, y extent, from the run's
    scene values in ``log.meta``). A board that collides as a half-space (the scenes'
    ``contact.board_collision = "plane"``) holds the blade up there as if it went on, so such a
    contact is not the blade on the board. None: the log names no board."""
    values = (getattr(log, "meta", None) or {}).get("scene_values") or {}
    center, size = values.get("board.center"), values.get("board.size")
    if center is None or size is None or not values.get("board.enabled", True) or "contact/point" not in log:
        return None
    point = np.asarray(log["contact/point"], dtype=float)
    found = np.asarray(log["contact/found"], dtype=float).ravel() > 0
    with np.errstate(invalid="ignore"):
        past = np.maximum(np.abs(point[:, 0] - center[0]) - size[0] / 2,
                          np.abs(point[:, 1] - center[1]) - size[1] / 2)
        beyond = found & (past > EDGE_TOL)
    return beyond, np.where(beyond, past, 0.0)


def on_board_rows(log) -> tuple[np.ndarray, np.ndarray]:
    """(MuJoCo contact, on the board) per row: a contact found, or the edge's lowest point
    within ON_BOARD_TOL of the board; a contact beyond the board's edge
    (:func:`beyond_board_rows`) is not on the board."""
    found = np.asarray(log["contact/found"], dtype=float).ravel() > 0
    gap = np.asarray(log["contact/gap"], dtype=float).ravel()
    on = found | (gap <= ON_BOARD_TOL)
    beyond = beyond_board_rows(log)
    if beyond is not None:
        on &= ~beyond[0]
    return found, on


def _add_contact(log, t, switches, cycles) -> ContactSummary | None:
    found, on = on_board_rows(log)
    gap = np.asarray(log["contact/gap"], dtype=float).ravel()
    s = np.asarray(log["contact/s"], dtype=float).ravel()
    onset, found_onset = _onsets(on), _onsets(found)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    for j, c in enumerate(cycles):
        a, b = int(switches[j]), int(switches[j + 1])
        c.contact = float(found[a:b].mean())
        c.on_board = float(on[a:b].mean())
        c.onsets = int(onset[a:b].sum())
        c.airborne = float((~on[a:b]).sum() * dt)
        touching = s[a:b][found[a:b] & np.isfinite(s[a:b])]  # a force-free contact has no point
        c.roll_travel = float(np.ptp(touching)) if len(touching) else math.nan
    if not on.any():
        return None
    first = int(np.argmax(on))
    summary = ContactSummary(float(t[first]), float(found[first:].mean()), float(on[first:].mean()),
                             int(onset[first + 1:].sum()), float(gap[first:].max()),
                             _mean([c.onsets for c in cycles]), int(found_onset[first + 1:].sum()))
    beyond = beyond_board_rows(log)
    if beyond is not None and beyond[0][first:].any():
        rows, past = beyond[0][first:], beyond[1][first:]
        summary.beyond_edge = float(rows.mean())
        summary.t_beyond_edge = float(t[first + int(np.argmax(rows))])
        summary.max_beyond_edge = float(past.max())
    return summary


def _onsets(on: np.ndarray) -> np.ndarray:
    """Rows where ``on`` becomes true."""
    out = np.zeros(len(on), dtype=bool)
    out[1:] = on[1:] & ~on[:-1]
    return out


def _fresh_rows(log: RunLog, n: int, sample_every: int | None) -> np.ndarray:
    if sample_every is not None:
        if sample_every < 1:
            raise ValueError("sample_every must be >= 1")
        fresh = np.zeros(n, dtype=bool)
        fresh[::sample_every] = True
        return fresh
    if "wrench_fresh" in log:
        col = np.asarray(log["wrench_fresh"], dtype=float)
        return np.isfinite(col) & (col > 0.5)
    return np.ones(n, dtype=bool)


def _phase(i, t, a, b, force, speed, fresh, complete) -> PhaseMetrics:
    samples = force[a:b][fresh[a:b]]
    v = speed[a:b]
    return PhaseMetrics(
        index=i,
        t_start=float(t[a]),
        t_end=float(t[b - 1]),
        n_samples=int(len(samples)),
        f_avg=float(samples.mean()) if len(samples) else math.nan,
        f_peak=float(samples.max()) if len(samples) else math.nan,
        v_avg=float(v.mean()),
        v_peak=float(v.max()),
        complete=bool(complete),
    )


def _mean(values) -> float:
    vals = [v for v in values if math.isfinite(v)]
    return float(np.mean(vals)) if vals else math.nan


def _median(values) -> float:
    vals = [v for v in values if math.isfinite(v)]
    return float(np.median(vals)) if vals else math.nan


def _spread(values) -> Spread | None:
    vals = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if not len(vals):
        return None
    mean = float(vals.mean())
    std = float(vals.std())  # population std, as the paper's variances (1/N)
    return Spread(int(len(vals)), mean, std, std / abs(mean) if mean != 0 else math.nan)


def format_summary(m: CuttingMetrics, *, per_cycle: bool = False) -> str:
    """A terminal table of the summary (and optionally one line per cycle)."""

    def num(v, fmt):
        return "-" if v is None or not math.isfinite(v) else format(v, fmt)

    lines = [
        f"cutting metrics: {m.duration:.2f} s, cutting mode {m.cut_mode}",
        f"  cut->raise switches {m.n_switch:5d}    f_cut = (N_switch - 1) / T = "
        f"{num(m.f_cut, '.3f')} Hz",
        f"  cycles              {m.n_cycles:5d}    periodicity over cycles {m.skip}.."
        f"{max(m.n_cycles - 1, m.skip)}",
        "",
        f"  {'quantity':<16}{'mean':>10}{'std':>10}{'rel std':>10}",
    ]
    for label, spread in (("period [s]", m.period), ("F_peak [N]", m.f_peak),
                          ("work E_C [J]", m.work)):
        if spread is None:
            lines.append(f"  {label:<16}{'-':>10}{'-':>10}{'-':>10}")
        else:
            rel = "-" if not math.isfinite(spread.rel_std) else f"{100 * spread.rel_std:.1f}%"
            lines.append(f"  {label:<16}{spread.mean:>10.4g}{spread.std:>10.3g}{rel:>10}")
    lines += [
        "",
        f"  per cutting phase (mean of {sum(p.complete for p in m.phases)} complete phases): "
        f"F_avg {num(m.f_avg_mean, '.2f')} N, F_peak {num(m.f_peak_mean, '.2f')} N, "
        f"v_avg {num(m.v_avg_mean, '.3f')} m/s, v_peak {num(m.v_peak_mean, '.3f')} m/s",
    ]
    if m.contact is not None:
        c = m.contact
        lines.append(f"  blade on the board after the first touchdown (t = {c.t_first:.3f} s): "
                     f"{100 * c.on_board:.1f}% (MuJoCo contact {100 * c.contact:.1f}%), "
                     f"{c.onsets} onsets ({num(c.onsets_per_cycle, '.2f')} a cycle), largest gap "
                     f"{1e3 * c.max_gap:.1f} mm")
        if c.beyond_edge > 0:
            lines.append(f"  {beyond_edge_warning(c)}")
    if math.isfinite(m.f_ratio_median):
        lines.append(f"  F_peak / F_avg per cycle: median {m.f_ratio_median:.2f}")
    if per_cycle and m.cycles:
        lines += ["", f"  {'cycle':>5}{'start [s]':>11}{'period [s]':>12}{'F_avg [N]':>11}"
                      f"{'F_peak [N]':>12}{'v_peak [m/s]':>14}{'E_C [J]':>10}"]
        for c in m.cycles:
            lines.append(f"  {c.index:>5}{c.t_start:>11.3f}{c.period:>12.3f}"
                         f"{num(c.f_avg, '.2f'):>11}{num(c.f_peak, '.2f'):>12}"
                         f"{num(c.v_peak, '.3f'):>14}{c.work:>10.4f}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Poincare section


def poincare_crossings(log: RunLog, qbar: float, *, joint: int = 0) -> Crossings:
    """:func:`section_crossings` on a run log's ``t``, ``q`` and (if present) ``dq``."""
    missing = [c for c in ("t", "q") if c not in log]
    if missing:
        raise MetricsError(f"the run log lacks column(s) {', '.join(missing)}")
    from vmdsl.periodic import log_crossings

    return log_crossings(log, qbar, joint=joint)
