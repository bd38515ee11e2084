"""What a run shows a person: its outcome, its trends over cycles, and a result line.

One module for every front end: `vmdsl simulate` prints :func:`report` of the run it just
made, `vmdsl summary RUN_DIR` of a run folder, `vmdsl compare` reads the same :class:`Run`s,
and a notebook calls ``Run.load("runs/rock_chop")`` and the functions below.

Trends. The cycles after the first ``skip`` (the metrics' own, 2 by default) are judged one
quantity at a time (period, F_peak, work):

- *drift*: the least-squares line through the values over the cycle index changes by more than
  :data:`DRIFT_LIMIT` (10 %) of their mean over the judged cycles, and its slope is at least
  :data:`DRIFT_T` (3) standard errors from zero, so that cycle-to-cycle scatter alone does not
  count; the means of the first and second half are shown beside it;
- *not periodic* (the period only, when it does not drift): the scatter of the period about
  that line, as a relative standard deviation, is above :data:`APERIODIC_LIMIT` (10 %);
- *stopped*: no cycle ended in the last :data:`STALL_PERIODS` (3) median periods of the run.

Fewer than :data:`MIN_CYCLES` (6) judged cycles are too few to judge, and the report says so.
A run without a cutting task takes its cycles from the switch rule that fired most often (the
1-DoF model's ``high -> low``), and ends with a result line: the final distance of each spring's
two named points, the energies, and the faults.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .exitcodes import UserError

DRIFT_LIMIT = 0.10
"""A trend counts as drift beyond this change over the judged cycles, relative to their mean."""
DRIFT_T = 3.0
"""... and only when its slope is this many standard errors from zero."""
APERIODIC_LIMIT = 0.10
"""The period's relative scatter about its trend line above which the motion is not periodic."""
STALL_PERIODS = 3.0
"""No cycle ended in this many median periods before the end of the run: the motion stopped."""
MIN_CYCLES = 6
"""Fewer judged cycles than this are too few for a trend."""

METRICS, TIMESERIES, EVENTS = "metrics.json", "timeseries.parquet", "events.json"


class RunError(UserError):
    """A folder that is not (or not yet) a readable run: an input error with a hint."""

    outcome = "input_error"


# --------------------------------------------------------------------------------------------
# A run, from its folder or from memory


@dataclass
class Run:
    """One run's record. name: how tables and legends call it (the folder's name);
    info: the content of ``metrics.json`` (status, reason, message, meta, metrics, files, ...);
    events: the switch and fault events; path: the run folder (None for a run in memory).
    :attr:`log` is the time series, read from ``timeseries.parquet`` when first used."""

    name: str
    info: dict
    events: list[dict]
    path: Path | None = None
    _log: object | None = field(default=None, repr=False)
    fresh: bool = False  # made by this process (its files were just written)

    @classmethod
    def load(cls, path: str | Path, name: str | None = None) -> "Run":
        """The run in the folder ``path`` (as `vmdsl simulate` or `vmdsl run` left it);
        :class:`RunError` when it is not a folder, holds no finished run, or a file is unreadable."""
        path = Path(path)
        if not path.is_dir():
            hint = "give the folder a run wrote, e.g. runs/rock_chop"
            if path.name == METRICS and path.is_file():
                hint = f"give the folder: {path.parent}"
            raise RunError(f"{path} is not a run folder" + (" (no such folder)" if not path.exists() else ""), hint)
        info = _read_json(path / METRICS, path)
        if not isinstance(info, dict) or "status" not in info:
            raise RunError(f"{path / METRICS} is not a vmdsl metrics.json (no 'status')",
                           "give a folder written by vmdsl simulate or vmdsl run")
        events_file = path / EVENTS
        events = _read_json(events_file, path) if events_file.exists() else info.get("meta", {}).get("events", [])
        return cls(name or path.resolve().name, info, list(events or []), path)

    @classmethod
    def from_result(cls, result, mech, name: str | None = None) -> "Run":
        """The run :func:`vmdsl.simulate.simulate` returned, without reading its files back (so
        it works when a file could not be written)."""
        from .outputs import run_summary

        info = run_summary(result.log, mech, result.metrics, result)
        info["files"] = {k: str(p) for k, p in result.files.items()}
        info["errors"] = list(result.write_errors)
        info["wall"] = result.wall
        out = result.out_dir
        return cls(name or (Path(out).name if out else "run"), info, list(result.log.events),
                   Path(out) if out else None, result.log, fresh=True)

    @property
    def log(self):
        """The run's :class:`vmdsl.runlog.RunLog` (read from ``timeseries.parquet`` once)."""
        if self._log is None:
            if self.path is None or not (self.path / TIMESERIES).is_file():
                raise RunError(f"run {self.name} has no {TIMESERIES}",
                               "the run was written with an error; see its metrics.json 'errors'")
            from .runlog import RunLog

            try:
                self._log = RunLog.load(self.path / TIMESERIES)
            except Exception as exc:  # a truncated or foreign parquet file: say which
                raise RunError(f"cannot read {self.path / TIMESERIES}: {exc}",
                               "the file is damaged; simulate the run again") from None
        return self._log

    @property
    def has_log(self) -> bool:
        return self._log is not None or (self.path is not None and (self.path / TIMESERIES).is_file())

    @property
    def meta(self) -> dict:
        return self.info.get("meta") or {}

    @property
    def metrics(self) -> dict | None:
        """The cutting metrics (``metrics.json``'s ``metrics``) or None."""
        return self.info.get("metrics")

    @property
    def status(self) -> str:
        return self.info.get("status", "?")


def _read_json(file: Path, folder: Path):
    if not file.is_file():
        marker = folder / "INCOMPLETE"
        if marker.exists():
            raise RunError(f"the run in {folder} did not finish (it has INCOMPLETE and no {file.name})",
                           "it was killed or a file failed; run it again with --force")
        raise RunError(f"{folder} holds no {file.name}", "give the folder a run wrote, e.g. runs/rock_chop")
    try:
        return json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise RunError(f"cannot read {file}: {exc}", "the file is damaged; simulate the run again") from None


def cutting_metrics_of(run: Run):
    """The run's :class:`vmdsl.sim.metrics.CuttingMetrics`, rebuilt from ``metrics.json``
    (None without a cutting task)."""
    from .sim import metrics as m

    data = run.metrics
    return None if data is None else _from_dict(m.CuttingMetrics, data)


def _from_dict(cls, data: dict):
    """A dataclass ``cls`` from its ``to_dict()`` form: nested dataclasses and lists of them
    rebuilt, None back to NaN for float fields, keys the class does not know ignored."""
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            kwargs[f.name] = _value(hints[f.name], data[f.name])
    return cls(**kwargs)


def _value(hint, value):
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if value is None:
        return math.nan if hint is float else None
    if dataclasses.is_dataclass(hint):
        return _from_dict(hint, value)
    origin = typing.get_origin(hint)
    if origin is list and args and dataclasses.is_dataclass(args[0]):
        return [_from_dict(args[0], v) for v in value]
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)) and len(args) == 1:
        return _value(args[0], value)
    return value


# --------------------------------------------------------------------------------------------
# Cycles and their trends


@dataclass
class Series:
    """One per-cycle quantity: ``label`` (with its unit), ``key`` (a column name for tables
    and CSV files), ``values`` per cycle."""

    key: str
    label: str
    values: np.ndarray


@dataclass
class Cycles:
    """The cycles of a run. source: where they come from (``cutting`` or ``switch 'RULE'``);
    start [s] and period [s] per cycle; series: the per-cycle quantities (period first);
    skip: cycles left out of the trends (the transient); t_end [s]: the end of the run."""

    source: str
    start: np.ndarray
    period: np.ndarray
    series: list[Series]
    skip: int
    t_end: float

    def __len__(self) -> int:
        return len(self.period)

    def get(self, key: str) -> Series | None:
        return next((s for s in self.series if s.key == key), None)


def cycles_of(run: Run) -> Cycles | None:
    """The run's cycles: the cutting metrics' (period, F_peak, F_avg, work E_C, v_peak) or,
    without a cutting task, those between firings of the most frequent switch rule (period,
    and the energy the switches injected per cycle when the time series is at hand). None
    when there is neither."""
    t_end = _t_end(run)
    m = run.metrics
    if m is not None and m.get("cycles") is not None:
        rows = m["cycles"]
        col = lambda k: np.array([_num(c.get(k)) for c in rows], dtype=float)  # noqa: E731
        series = [Series("period", "period [s]", col("period")), Series("f_peak", "F_peak [N]", col("f_peak")),
                  Series("f_avg", "F_avg [N]", col("f_avg")), Series("work", "work E_C [J]", col("work")),
                  Series("v_peak", "v_peak [m/s]", col("v_peak"))]
        return Cycles("cutting", col("t_start"), col("period"), series, int(m.get("skip", 2)), t_end)
    rule, times = _cycle_rule(run.events)
    if rule is None:
        return None
    start, period = times[:-1], np.diff(times)
    series = [Series("period", "period [s]", period)]
    if run.has_log and "energy/injected" in run.log:
        log = run.log
        injected = np.interp(times, log["t"], log["energy/injected"])
        series.append(Series("injected", "injected [J]", np.diff(injected)))
    return Cycles(f"switch '{rule}'", start, period, series, 2, t_end)


def _cycle_rule(events: list[dict]) -> tuple[str | None, np.ndarray]:
    """The switch rule that fired most often (the first of equals) and its firing times [s],
    without a firing at t = 0 (the start deciding its mode is no cycle boundary)."""
    fired: dict[str, list[float]] = {}
    for e in events:
        if e.get("kind") == "switch" and e.get("rule") is not None and e.get("t", 0) > 0:
            fired.setdefault(e["rule"], []).append(float(e["t"]))
    if not fired:
        return None, np.zeros(0)
    rule = max(fired, key=lambda r: len(fired[r]))
    times = np.array(fired[rule])
    return (rule, times) if len(times) >= 2 else (None, np.zeros(0))


def _t_end(run: Run) -> float:
    t = run.info.get("t_end")
    return float(t) if t is not None else math.nan


def _num(v) -> float:
    return math.nan if v is None else float(v)


@dataclass
class Trend:
    """How one per-cycle quantity moves over the judged cycles (see the module's docstring).
    change: the fitted line's change over the judged cycles relative to their mean; t: its
    slope over its standard error; halves: the means of the first and second half;
    scatter: the relative std about the line; verdict: ``drift``, ``steady`` or ``too few``."""

    label: str
    values: np.ndarray
    n: int
    mean: float
    change: float
    t: float
    halves: tuple[float, float]
    scatter: float
    verdict: str

    @property
    def drifting(self) -> bool:
        return self.verdict == "drift"


def trend(values, label: str = "") -> Trend:
    """The :class:`Trend` of ``values`` (the judged cycles only, NaNs dropped)."""
    y = np.asarray(values, dtype=float)
    y = y[np.isfinite(y)]
    n = len(y)
    mean = float(y.mean()) if n else math.nan
    if n < 3 or mean == 0:
        return Trend(label, y, n, mean, math.nan, math.nan, (math.nan, math.nan), math.nan, "too few")
    k = np.arange(n, dtype=float)
    slope, intercept = np.polyfit(k, y, 1)
    residual = y - (intercept + slope * k)
    sxx = float(np.sum((k - k.mean()) ** 2))
    se = math.sqrt(float(np.sum(residual**2)) / (n - 2) / sxx) if n > 2 else math.inf
    t = abs(slope) / se if se > 0 else (math.inf if slope != 0 else 0.0)
    change = float(slope * (n - 1) / abs(mean))
    half = n // 2
    halves = (float(y[:half].mean()), float(y[n - half:].mean()))
    scatter = float(residual.std() / abs(mean))
    if n < MIN_CYCLES:
        verdict = "too few"
    elif abs(change) > DRIFT_LIMIT and t >= DRIFT_T:
        verdict = "drift"
    else:
        verdict = "steady"
    return Trend(label, y, n, mean, change, float(t), halves, scatter, verdict)


@dataclass
class Findings:
    """The judgement of a run's cycles: trends per quantity and the warnings they raise."""

    cycles: Cycles | None
    trends: list[Trend] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    first: int = 0  # the first judged cycle
    last: int = -1  # the last judged cycle

    @property
    def ok(self) -> bool:
        return not self.warnings


TREND_KEYS = ("period", "f_peak", "work", "injected")
"""The quantities whose trends are judged (those the run has)."""


def findings(run: Run) -> Findings:
    """Trends of period, forces and work over the run's cycles, and warnings: drift, not
    periodic, stopped, too few cycles to judge."""
    cyc = cycles_of(run)
    if cyc is None:
        return Findings(None)
    out = Findings(cyc, first=cyc.skip, last=len(cyc) - 1)
    for key in TREND_KEYS:
        s = cyc.get(key)
        if s is not None:
            out.trends.append(trend(s.values[cyc.skip:], s.label))
    judged = len(cyc) - cyc.skip
    if judged < MIN_CYCLES:
        out.warnings.append(f"{max(judged, 0)} cycle{'s' * (judged != 1)} after the first {cyc.skip}: too few "
                            f"to judge drift (at least {MIN_CYCLES}; simulate longer, e.g. --duration 60s)")
    for tr in out.trends:
        if tr.drifting:
            a, b = tr.halves
            out.warnings.append(
                f"{_name(tr.label)} drifts: {100 * tr.change:+.0f}% over cycles {cyc.skip}..{len(cyc) - 1} "
                f"(first half {a:.4g}, second half {b:.4g} {_unit(tr.label)}); its mean hides it")
    period = out.trends[0] if out.trends else None
    if period is not None and period.verdict == "steady" and period.scatter > APERIODIC_LIMIT:
        out.warnings.append(f"the motion is not periodic: the period scatters by {100 * period.scatter:.0f}% "
                            f"about its trend (limit {100 * APERIODIC_LIMIT:.0f}%)")
    stalled = _stalled(cyc)
    if stalled:
        out.warnings.append(stalled)
    return out


def _stalled(cyc: Cycles) -> str | None:
    if not len(cyc) or not math.isfinite(cyc.t_end):
        return None
    last_end = float(cyc.start[-1] + cyc.period[-1])
    typical = float(np.median(cyc.period))
    idle = cyc.t_end - last_end
    if idle > STALL_PERIODS * typical:
        return (f"the motion stopped: no cycle ended in the last {idle:.1f} s "
                f"(since t = {last_end:.2f} s; the median period is {typical:.3f} s)")
    return None


def _name(label: str) -> str:
    return {"period": "the period"}.get(label.split(" [")[0], label.split(" [")[0])


def _unit(label: str) -> str:
    return label[label.index("[") + 1:label.index("]")] if "[" in label else ""


# --------------------------------------------------------------------------------------------
# Text


SPARK = "▁▂▃▄▅▆▇█"
SPARK_ASCII = "_.-=+*#@"


def sparkline(values, width: int = 32, chars: str = SPARK, min_span: float = 0.0) -> str:
    """``values`` as a row of at most ``width`` characters, low to high (bins averaged when
    there are more values than characters; a NaN is a space). The rows span at least
    ``min_span`` (in the values' unit, centred on their range), so that a change far
    smaller than that draws flat."""
    y = np.asarray(values, dtype=float)
    if not len(y):
        return ""
    if len(y) > width:
        edges = np.linspace(0, len(y), width + 1).astype(int)
        y = np.array([np.nanmean(y[a:b]) if np.any(np.isfinite(y[a:b])) else np.nan
                      for a, b in zip(edges[:-1], edges[1:])])
    finite = y[np.isfinite(y)]
    if not len(finite):
        return " " * len(y)
    lo, hi = float(finite.min()), float(finite.max())
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    span = hi - lo
    out = []
    for v in y:
        if not math.isfinite(v):
            out.append(" ")
        else:
            level = 0 if span <= 1e-12 * max(abs(hi), 1.0) else int(round((v - lo) / span * (len(chars) - 1)))
            out.append(chars[level])
    return "".join(out)


def can_draw(stream=None) -> bool:
    """Whether ``stream`` (default stdout) can print the sparkline's block characters."""
    stream = stream or sys.stdout
    try:
        SPARK.encode(getattr(stream, "encoding", None) or "ascii")
        return True
    except (UnicodeEncodeError, LookupError):
        return False


def trend_lines(f: Findings, *, unicode: bool = True) -> list[str]:
    """The trend block: one line per quantity (sparkline over every cycle, first and last
    judged value, the fitted change, the halves, the verdict), then the warnings."""
    cyc = f.cycles
    if cyc is None or not len(cyc):
        return []
    chars = SPARK if unicode else SPARK_ASCII
    arrow = "→" if unicode else "->"
    lines = [f"trends over cycles {cyc.skip}..{len(cyc) - 1} of {len(cyc)} ({cyc.source} cycles; drift: a "
             f"fitted change > {100 * DRIFT_LIMIT:.0f}% of the mean, {DRIFT_T:g} std errors from zero)"]
    for tr in f.trends:
        min_span = DRIFT_LIMIT * abs(tr.mean) if math.isfinite(tr.mean) else 0.0
        spark = sparkline(tr.values, chars=chars, min_span=min_span)
        if tr.n:
            span = f"{tr.values[0]:.4g} {arrow} {tr.values[-1]:.4g}"
        else:
            span = "-"
        change = "-" if not math.isfinite(tr.change) else f"{100 * tr.change:+.0f}%"
        halves = "-" if not math.isfinite(tr.halves[0]) else f"{tr.halves[0]:.4g} | {tr.halves[1]:.4g}"
        lines.append(f"  {tr.label:<14} {spark:<32}  {span:<17} trend {change:>6}  halves {halves:<17} {tr.verdict}")
    lines += [f"warning: {w}" for w in f.warnings]
    return lines


def cycle_table(cyc: Cycles) -> list[str]:
    """Every cycle, one line each (skipped cycles marked), for runs without cutting metrics
    (those print :func:`vmdsl.sim.metrics.format_summary`'s table)."""
    head = f"  {'cycle':>5}{'start [s]':>11}" + "".join(f"{s.label:>16}" for s in cyc.series)
    lines = [head]
    for i in range(len(cyc)):
        mark = "  (transient)" if i < cyc.skip else ""
        lines.append(f"  {i:>5}{cyc.start[i]:>11.3f}" + "".join(f"{_fmt(s.values[i]):>16}" for s in cyc.series)
                     + mark)
    return lines


def _fmt(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.4g}"


def result_line(run: Run) -> str | None:
    """For a run without cutting metrics: where it ended (the distance between each spring's
    two named points), its energies and its faults; None without a time series."""
    if not run.has_log:
        return None
    log = run.log
    t = log["t"]
    finite = np.isfinite(t)
    if "energy/stored" in log:  # a fault's row holds the robot state, not the mechanism's
        evaluated = finite & np.isfinite(log["energy/stored"])
        finite = evaluated if evaluated.any() else finite
    ok = np.flatnonzero(finite)
    if not len(ok):
        return None
    last = int(ok[-1])
    parts = []
    for name, category, ends in run.info.get("elements") or []:
        if category != "spring" or not ends:
            continue
        a, b = (f"point/{e}" for e in ends)
        if a in log and b in log:
            d = float(np.linalg.norm(log[a][last] - log[b][last]))
            parts.append(f"{ends[0]} -> {ends[1]} {_length(d)} ({name})")
    energy = []
    split = "energy/acting_stored" in log and np.isfinite(log["energy/acting_stored"][last])
    stored_key = "energy/acting_stored" if split else "energy/stored"
    if stored_key in log:
        stored = log[stored_key][: last + 1]
        peak = int(np.nanargmax(stored)) if np.any(np.isfinite(stored)) else 0
        word = "stored acting on the robot" if split else "stored"
        energy.append(f"{word} {stored[-1]:.4g} J (peak {stored[peak]:.4g} J at {t[peak]:.2f} s)")
    terms = ((("energy/port_work", "port work on the arm", False), ("energy/acting_dissipated", "dissipated", False),
              ("energy/follower_dissipated", "followers' bookkeeping (not felt by the robot): dissipated", False),
              ("energy/follower_stored", "peak stored", True))
             if split else
             (("energy/virtual_kinetic", "virtual kinetic", False), ("energy/injected", "injected", False),
              ("energy/dissipated", "dissipated", False)))
    for key, word, peak in terms:  # the value at the last row, or the largest up to it
        if key in log:
            v = log[key]
            value = float(np.nanmax(v[: last + 1])) if peak else v[last]
            energy.append(f"{word} {value:.4g} J")
    faults = [e for e in run.events if e.get("kind") in ("fault", "stop")]
    fault = ("; " + "; ".join(f"{e.get('kind')} at {e.get('t', 0):.3f} s: {e.get('reason')}" for e in faults)
             if faults else "; no faults")
    where = ("final distances: " + ", ".join(parts) + "; ") if parts else ""
    return f"result at t = {t[last]:.2f} s: {where}energy: {', '.join(energy) or '-'}{fault}"


def food_line(food: dict) -> str:
    """One line on the cutting model's food (metrics.json ``food``, docs/food.md): slices
    separated of those between cut planes, planes severed, the mean thickness Delta and the
    two variances, the energy taken."""
    planes = food.get("planes") or []
    severed = sum(1 for p in planes if p.get("separated"))
    acc = food.get("accuracy") or {}
    delta, var, within = acc.get("delta"), acc.get("sigma2_delta"), acc.get("mean_within_variance")
    slices = (f"Delta {1e3 * delta:.2f} mm, sigma^2_Delta {1e6 * (var or 0.0):.3f} mm^2, within-slice "
              f"{1e6 * (within or 0.0):.3f} mm^2" if delta is not None else "no slice measured")
    taken = (food.get("energy") or {}).get("taken")
    energy = f"; energy taken {taken:.3g} J" if taken is not None else ""
    return (f"food ({food.get('food')}): {food.get('separated_slices', 0)} of "
            f"{len(food.get('slices') or [])} slices separated, {severed} of {len(planes)} cut planes "
            f"severed; {slices}{energy}")


def _length(d: float) -> str:
    return f"{1000 * d:.2f} mm" if d < 0.1 else f"{d:.3f} m"


def report(run: Run, *, cycles: bool = False, unicode: bool | None = None) -> str:
    """The terminal summary of a run: its outcome, switches, the cutting metrics (every cycle
    with ``cycles``), the trends and their warnings, a result line for runs without a cutting
    task, the speed and the files."""
    unicode = can_draw() if unicode is None else unicode
    info = run.info
    lines = [f"{info.get('status')}: {info.get('message') or info.get('reason')}"]
    rules: dict[str, int] = {}
    for e in run.events:
        if e.get("kind") == "switch" and e.get("t", 0) >= 0:
            rules[e["rule"]] = rules.get(e["rule"], 0) + 1
    if rules:
        lines.append("switches: " + ", ".join(f"{r} x{c}" for r, c in rules.items()))
    cutting = cutting_metrics_of(run)
    if cutting is not None:
        from .sim.metrics import format_summary

        lines.append(format_summary(cutting, per_cycle=cycles))
    f = findings(run)
    block = trend_lines(f, unicode=unicode)
    if block:
        lines += [""] + block if cutting is not None else block
    if cycles and f.cycles is not None and cutting is None:
        lines += cycle_table(f.cycles)
    if cutting is None:
        line = result_line(run)
        if line:
            lines.append(line)
    if info.get("food"):
        lines.append(food_line(info["food"]))
    lines += _speed_and_files(run)
    return "\n".join(lines)


def _speed_and_files(run: Run) -> list[str]:
    info, out = run.info, []
    rtf, t_end = info.get("realtime_factor"), info.get("t_end")
    wall = info.get("wall") or (t_end / rtf if rtf and t_end else None)
    if wall and t_end is not None and run.meta.get("backend") != "franka":
        loop = {"c": ", C loop", "python": ", Python loop"}.get(info.get("loop"), "")
        out.append(f"simulated {t_end:.2f} s in {wall:.2f} s ({t_end / wall:.1f}x real time{loop})")
    files = info.get("files") or {}
    if files and run.path is not None:
        out.append(("wrote: " if run.fresh else "files: ") + ", ".join(str(run.path / Path(p).name) for p in files.values()))
    return out
