"""`vmdsl compare RUN_A RUN_B [...]`: runs side by side: how their set-ups differ, their metrics
with the differences to the first run (absolute and relative), and one figure with their
per-cycle period and forces and their phase coordinate over time, overlaid.

    from vmdsl.compare import compare, compare_figure
    table = compare(["runs/seed0", "runs/seed1"])    # a Comparison
    print(table.text())
    compare_figure(table.runs).savefig("compare.png")
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .exitcodes import UserError
from .summary import Run, cycles_of, findings


@dataclass(frozen=True)
class Metric:
    """One row of the comparison: ``label`` (with its unit) and how to read it from a run."""

    label: str
    read: Callable[[Run], float | None]


def _m(*keys):
    def read(run: Run):
        value = run.metrics
        for k in keys:
            if not isinstance(value, dict) or value.get(k) is None:
                return None
            value = value[k]
        return float(value)

    return read


def _trend(key):
    def read(run: Run):
        f = findings(run)
        labels = {"period": "period [s]", "f_peak": "F_peak [N]", "work": "work E_C [J]", "injected": "injected [J]"}
        tr = next((t for t in f.trends if t.label == labels[key]), None)
        return None if tr is None or not math.isfinite(tr.change) else 100 * tr.change

    return read


def _cycle_period(run: Run):
    cyc = cycles_of(run)
    if cyc is None or len(cyc) <= cyc.skip:
        return None
    return float(np.mean(cyc.period[cyc.skip:]))


def _log_last(column):
    def read(run: Run):
        if not run.has_log or column not in run.log:
            return None
        values = run.log[column]
        values = values[np.isfinite(values)]
        return float(values[-1]) if len(values) else None

    return read


def _total_without_split(column):
    """A run-log total, only for runs without the per-tick energy split (vmdsl.sim.energy):
    with a robot, the totals are dominated by the followers' bookkeeping of the reference
    transition, so the split's rows stand in for them."""
    last = _log_last(column)

    def read(run: Run):
        if run.has_log and "energy/port_work" in run.log:
            return None
        return last(run)

    return read


METRICS = (
    Metric("simulated [s]", lambda r: r.info.get("t_end")),
    Metric("cycles", lambda r: None if cycles_of(r) is None else float(len(cycles_of(r)))),
    Metric("f_cut [Hz]", _m("f_cut")),
    Metric("period, mean after the transient [s]", _cycle_period),
    Metric("period, rel std [%]", lambda r: None if _m("period", "rel_std")(r) is None
           else 100 * _m("period", "rel_std")(r)),
    Metric("period trend over the cycles [%]", _trend("period")),
    Metric("F_peak, mean per cycle [N]", _m("f_peak", "mean")),
    Metric("F_peak trend over the cycles [%]", _trend("f_peak")),
    Metric("F_avg, mean per phase [N]", _m("f_avg_mean")),
    Metric("work E_C, mean per cycle [J]", _m("work", "mean")),
    Metric("v_avg, mean per phase [m/s]", _m("v_avg_mean")),
    Metric("v_peak, mean per phase [m/s]", _m("v_peak_mean")),
    Metric("energy injected, total [J]", _total_without_split("energy/injected")),
    Metric("energy dissipated, total [J]", _total_without_split("energy/dissipated")),
    Metric("work of the virtual torques on the arm [J]", _log_last("energy/port_work")),
    Metric("dissipated by the dampers acting on the robot [J]", _log_last("energy/acting_dissipated")),
    Metric("followers' reference transition, dissipated [J]", _log_last("energy/follower_dissipated")),
    Metric("energy stored at the end [J]", _log_last("energy/stored")),
)
"""The rows, in order; a row no run has is left out."""


@dataclass
class Comparison:
    """Runs and their metrics. rows: (label, values per run, None where a run lacks it);
    setup: what differs between the runs' set-ups (key, value per run)."""

    runs: list[Run]
    rows: list[tuple[str, list[float | None]]] = field(default_factory=list)
    setup: list[tuple[str, list[str]]] = field(default_factory=list)

    def differences(self, i: int) -> list[tuple[float | None, float | None]]:
        """Per row, run ``i`` minus the first run: (absolute, relative [%])."""
        out = []
        for _, values in self.rows:
            a, b = values[0], values[i]
            if a is None or b is None:
                out.append((None, None))
            else:
                out.append((b - a, 100 * (b - a) / abs(a) if a != 0 else None))
        return out

    def text(self) -> str:
        """The table: one column per run (the first is the reference), then for two runs the
        difference B - A and (B - A) / |A|; with more runs each value carries its relative
        difference to the first in brackets."""
        names = [f"{chr(65 + i)}: {r.name}" if i < 26 else r.name for i, r in enumerate(self.runs)]
        label_w = max(len(label) for label, _ in self.rows) if self.rows else 10
        lines = []
        for i, (name, run) in enumerate(zip(names, self.runs)):
            where = f" ({run.path})" if run.path else ""
            lines.append(f"{name}{where}: {run.status}")
        if self.setup:
            lines.append("set-ups differ in:")
            for key, values in self.setup:
                lines.append(f"  {key}: " + " | ".join(values))
        else:
            lines.append("set-ups: the same (mechanism, parameters, scene, seed, duration)")
        lines.append("")
        two = len(self.runs) == 2
        head = [""] + [chr(65 + i) for i in range(len(self.runs))] + (["B - A", "(B - A)/A"] if two else [])
        grid = [head]
        diffs = [self.differences(i) for i in range(len(self.runs))]
        for r, (label, values) in enumerate(self.rows):
            relative = not label.endswith("[%]")  # a change of a percentage: in points only
            cells = [label]
            for i, v in enumerate(values):
                rel = diffs[i][r][1]
                extra = f" ({rel:+.1f}%)" if not two and i > 0 and relative and rel is not None else ""
                cells.append(_num(v) + extra)
            if two:
                d, rel = diffs[1][r]
                cells += [_num(d, sign=True), _pct(rel) if relative else "-"]
            grid.append(cells)
        widths = [max(len(row[c]) for row in grid) for c in range(len(head))]
        for row in grid:
            lines.append((row[0].ljust(widths[0]) + "".join(f"  {cell:>{w}}" for cell, w in zip(row[1:], widths[1:])))
                         .rstrip())
        return "\n".join(lines)

    def write_csv(self, path: str | Path) -> Path:
        """The table as CSV: metric, each run's value, and each run's difference to the first
        (absolute and relative [%])."""
        from .outputs import atomic_file

        names = [r.name for r in self.runs]
        header = ["metric"] + names
        for n in names[1:]:
            header += [f"{n} - {names[0]}", f"({n} - {names[0]}) / {names[0]} [%]"]
        diffs = [self.differences(i) for i in range(1, len(self.runs))]
        with atomic_file(path) as tmp:
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                out = csv.writer(fh)
                out.writerow(header)
                for r, (label, values) in enumerate(self.rows):
                    row = [label] + [_cell(v) for v in values]
                    for d in diffs:
                        row += [_cell(d[r][0]), _cell(d[r][1])]
                    out.writerow(row)
        return Path(path)


def _num(v, sign: bool = False) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:+.4g}" if sign else f"{v:.4g}"


def _pct(v) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:+.1f}%"


def _cell(v) -> str:
    return "" if v is None or not math.isfinite(v) else repr(float(v))


def load_runs(paths) -> list[Run]:
    """Runs from folders (or Runs), named by their folder; two folders of the same name are
    told apart by their parents."""
    runs = [p if isinstance(p, Run) else Run.load(p) for p in paths]
    if len(runs) < 2:
        raise UserError("compare needs at least two run folders", "vmdsl compare runs/a runs/b")
    names = [r.name for r in runs]
    for r in runs:
        if names.count(r.name) > 1 and r.path is not None:
            r.name = f"{r.path.resolve().parent.name}/{r.path.resolve().name}"
    return runs


def compare(paths) -> Comparison:
    """The :class:`Comparison` of the runs in ``paths`` (folders or Runs; the first is the
    reference of the differences)."""
    runs = load_runs(paths)
    rows = []
    for metric in METRICS:
        values = [_finite(metric.read(r)) for r in runs]
        if any(v is not None for v in values):
            rows.append((metric.label, values))
    rows += _spring_rows(runs)
    return Comparison(runs, rows, setup_differences(runs))


def _finite(v):
    return None if v is None or not math.isfinite(float(v)) else float(v)


def _spring_rows(runs: list[Run]) -> list[tuple[str, list[float | None]]]:
    """The final distance of each spring's two named points [mm], for runs without cycles."""
    if any(cycles_of(r) is not None for r in runs):
        return []
    springs = {}
    for r in runs:
        for name, category, ends in r.info.get("elements") or []:
            if category == "spring" and ends:
                springs.setdefault(name, ends)
    rows = []
    for name, (a, b) in springs.items():
        values = []
        for r in runs:
            log = r.log if r.has_log else None
            if log is None or f"point/{a}" not in log or f"point/{b}" not in log:
                values.append(None)
                continue
            d = np.linalg.norm(log[f"point/{a}"] - log[f"point/{b}"], axis=1)
            d = d[np.isfinite(d)]
            values.append(1000 * float(d[-1]) if len(d) else None)
        rows.append((f"{a} -> {b} at the end ({name}) [mm]", values))
    return rows


SETUP_KEYS = ("mechanism", "params", "set", "seed", "duration", "scene")


def setup_differences(runs: list[Run]) -> list[tuple[str, list[str]]]:
    """What differs between the runs' set-ups: mechanism, parameter set, --set overrides (one
    row per parameter), seed, duration, scene and each scene value."""
    out = []
    metas = [r.meta for r in runs]
    for key in SETUP_KEYS:
        if key == "set":
            continue
        values = [_show(m.get(key)) for m in metas]
        if len(set(values)) > 1:
            out.append((key, values))
    sets = [_overrides(m.get("set") or []) for m in metas]
    for name in sorted(set().union(*sets)):
        values = [s.get(name, "(default)") for s in sets]
        if len(set(values)) > 1:
            out.append((f"--set {name}", values))
    scene = [m.get("scene_values") or {} for m in metas]
    for name in sorted(set().union(*scene)):
        values = [_show(s.get(name)) for s in scene]
        if len(set(values)) > 1:
            out.append((f"scene {name}", values))
    return out


def _overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        name, _, value = str(item).partition("=")
        out[name.strip()] = value.strip()
    return out


def _show(v) -> str:
    return "-" if v is None else str(v)


# --------------------------------------------------------------------------------------------
# The figure


@dataclass
class Overlay:
    """One run's overlaid numbers: ``cycles`` (cycle index and per-cycle quantities, each
    with its unit) and ``phase`` (t [s], the phase coordinate, its label) or None."""

    name: str
    cycles: dict[str, np.ndarray]
    phase: tuple[np.ndarray, np.ndarray, str] | None


def compare_data(runs) -> list[Overlay]:
    """Per run: the period [s] and F_peak [N] (or the injected energy [J]) per cycle, and the
    phase coordinate over time (wrist height, or the virtual mass)."""
    from .plot import PlotError, phase_of

    out = []
    for run in load_runs(runs):
        cyc = cycles_of(run)
        cols = {}
        if cyc is not None:
            cols["cycle"] = np.arange(len(cyc), dtype=float)
            cols.update({s.label: s.values for s in cyc.series})
        try:
            ph = phase_of(run)
            phase = (ph.t, ph.x, ph.x_label)
        except PlotError:
            phase = None
        out.append(Overlay(run.name, cols, phase))
    return out


STYLES = ("-", "--", ":", "-.")
"""Line styles by run, so that runs that coincide still show as several."""


def compare_figure(runs):
    """One figure, the runs overlaid: the period and F_peak (or the injected energy) per
    cycle, and the phase coordinate (wrist height, or the virtual mass) over time."""
    from .plot import new_figure

    overlays = compare_data(runs)
    per_cycle = [k for k in ("period [s]", "F_peak [N]", "injected [J]")
                 if any(k in o.cycles for o in overlays)][:2]
    with_phase = any(o.phase is not None for o in overlays)
    n = len(per_cycle) + with_phase
    if n == 0:
        raise UserError("these runs have neither cycles nor a phase coordinate to overlay")
    fig, axes = new_figure(n, 1, size=(10.0, 2.4 * n + 1.0))
    for ax, key in zip(axes, per_cycle):
        for i, o in enumerate(overlays):
            if key in o.cycles:
                ax.plot(o.cycles["cycle"], o.cycles[key], marker="o", ms=3, lw=1.1, color=f"C{i}",
                        ls=STYLES[i % len(STYLES)], label=o.name)
        ax.set_xlabel("cycle")
        ax.set_ylabel(key)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if with_phase:
        ax = axes[-1]
        label = None
        for i, o in enumerate(overlays):
            if o.phase is not None:
                tt, x, label = o.phase
                ax.plot(tt, x, lw=0.8, color=f"C{i}", ls=STYLES[i % len(STYLES)], alpha=0.85, label=o.name)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle("compare: " + " | ".join(o.name for o in overlays), fontsize=11)
    return fig
