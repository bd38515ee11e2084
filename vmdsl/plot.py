"""The paper's figures from a run folder, with matplotlib: per-cycle force and period, the phase
portrait, energy per cycle, and the return map. Each function takes a :class:`vmdsl.summary.Run`
(or a run folder's path) and returns a :class:`matplotlib.figure.Figure`, no global pyplot
state, so the same calls serve `vmdsl plot`, `vmdsl compare`, notebooks (a Figure shows itself
inline) and the coming `vmdsl sweep` and `vmdsl poincare`. Each figure has a ``*_data``
function giving the plotted numbers as a :class:`PlotData` table (`vmdsl plot --csv`).

    from vmdsl.plot import figure
    fig = figure("runs/rock_chop", "cycles")      # or cycles_figure(run), phase_figure(run), ...
    fig.savefig("cycles.png")
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .exitcodes import UserError
from .summary import DRIFT_LIMIT, Cycles, Run, cycles_of, trend

KINDS = ("cycles", "phase", "energy", "return-map")
"""The figure kinds of `vmdsl plot --what`."""
FORMATS = (".png", ".svg", ".pdf")
"""The files `vmdsl plot -o` writes, by their suffix."""
SIZE = (8.0, 6.0)  # [in] at DPI: 1200 x 900 pixels
DPI = 150
TRANSIENT = "0.9"  # the grey behind the cycles the trends leave out


class PlotError(UserError):
    """A figure this run cannot give (no cycles, no phase coordinate, ...): an input error."""

    outcome = "input_error"


@dataclass
class PlotData:
    """The numbers of one figure: equal-length columns, named with their units."""

    title: str
    columns: dict[str, np.ndarray] = field(default_factory=dict)

    def write_csv(self, path: str | Path) -> Path:
        """The columns as a CSV file (header row of names), written atomically."""
        from .outputs import atomic_file

        names = list(self.columns)
        rows = zip(*(np.asarray(self.columns[n], dtype=float) for n in names))
        with atomic_file(path) as tmp:
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                out = csv.writer(fh)
                out.writerow(names)
                out.writerows([_csv(v) for v in row] for row in rows)
        return Path(path)


def _csv(v: float) -> str:
    return "" if not math.isfinite(v) else repr(float(v))


def as_run(run) -> Run:
    """``run`` as a :class:`Run` (a Run, or a run folder's path)."""
    return run if isinstance(run, Run) else Run.load(run)


def new_figure(rows: int = 1, cols: int = 1, *, sharex: bool = False, size=SIZE):
    """A Figure (constrained layout, no pyplot) and its axes, always a flat list."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    return fig, list(axes.ravel())


def save(fig, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (its suffix picks the format: one of :data:`FORMATS`),
    atomically: a failed write leaves no partial file."""
    from .outputs import atomic_file

    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise UserError(f"-o {path}: cannot write a {path.suffix or 'suffix-less'} figure",
                        f"end the name with one of {', '.join(FORMATS)}")
    with atomic_file(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lower()[1:], dpi=DPI)
    return path


# --------------------------------------------------------------------------------------------
# Per cycle: period and forces


def _cycles(run: Run, need: int = 1) -> Cycles:
    cyc = cycles_of(run)
    if cyc is None or len(cyc) < need:
        have = 0 if cyc is None else len(cyc)
        raise PlotError(f"run {run.name} has {have} complete cycle{'s' * (have != 1)}; this figure needs at "
                        f"least {need}", "simulate longer (e.g. --duration 60s), or pick another --what")
    return cyc


def cycles_data(run) -> PlotData:
    """Per cycle: index, start [s], and every per-cycle quantity of the run."""
    run = as_run(run)
    cyc = _cycles(run)
    cols = {"cycle": np.arange(len(cyc), dtype=float), "start [s]": cyc.start}
    cols.update({s.label: s.values for s in cyc.series})
    return PlotData(f"{run.name}: per cycle ({cyc.source} cycles)", cols)


def cycles_figure(run):
    """The period and the forces per cycle (and the work, or the energy injected), with the
    transient cycles shaded and each quantity's fitted trend over the judged ones."""
    run = as_run(run)
    cyc = _cycles(run)
    if cyc.source == "cutting":
        panels = [("period", ["period"]), ("force", ["f_peak", "f_avg"]), ("work", ["work"])]
    else:
        panels = [("period", ["period"])] + ([("injected", ["injected"])] if cyc.get("injected") else [])
    fig, axes = new_figure(len(panels), 1, sharex=True, size=(10.0, 6.5))
    k = np.arange(len(cyc))
    for ax, (_, keys) in zip(axes, panels):
        if cyc.skip:
            ax.axvspan(-0.5, cyc.skip - 0.5, color=TRANSIENT, zorder=0, label=f"transient (cycles 0..{cyc.skip - 1})")
        for key in keys:
            s = cyc.get(key)
            ax.plot(k, s.values, "o-", ms=3.5, lw=1.2, label=s.label.split(" [")[0])
            _trend_line(ax, k, s.values, cyc.skip)
        ax.set_ylabel(_axis_label(cyc.get(keys[0]).label, len(keys) > 1))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside: never on the data
    axes[-1].set_xlabel("cycle")
    fig.suptitle(f"{run.name}: per cycle ({cyc.source} cycles)", fontsize=11)
    return fig


def _axis_label(label: str, several: bool) -> str:
    if several:  # "F_peak [N]" and "F_avg [N]" on one axis: "force [N]"
        return "force " + label[label.index("["):]
    return label


def _trend_line(ax, k, values, skip) -> None:
    tr = trend(values[skip:])
    if tr.verdict == "too few":
        return
    kk = k[skip:][np.isfinite(values[skip:])]
    slope, intercept = np.polyfit(np.arange(len(kk)), tr.values, 1)
    ax.plot(kk, intercept + slope * np.arange(len(kk)), "--", lw=1, color="0.35",
            label=f"trend {100 * tr.change:+.0f}% ({tr.verdict})")


# --------------------------------------------------------------------------------------------
# The phase portrait


@dataclass
class Phase:
    """A phase coordinate: position ``x`` and velocity ``v`` per row, ``t`` [s], the mode per
    row, and the axis labels."""

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    mode: np.ndarray
    x_label: str
    v_label: str
    what: str


def phase_of(run: Run) -> Phase:
    """The 1-DoF model's coordinate (a virtual mass's first DoF: z and dz) or, on a robot,
    the wrist's height and vertical speed (the handle's vertical motion in the paper)."""
    log = run.log
    t = log["t"]
    mode = log["mode"] if "mode" in log else np.zeros(len(t))
    if "x_virtual" in log:
        x, v = log["x_virtual"], log["v_virtual"]
        x, v = (x, v) if x.ndim == 1 else (x[:, 0], v[:, 0])
        return Phase(t, x, v, mode, "z [m]", "dz/dt [m/s]", "the virtual mass (DoF 0)")
    if "wrist_pos" in log:
        return Phase(t, log["wrist_pos"][:, 2], log["wrist_vel"][:, 2], mode, "wrist height z [m]",
                     "wrist vertical speed dz/dt [m/s]", "the wrist (handle) vertically")
    raise PlotError(f"run {run.name} has no phase coordinate (neither a virtual mass nor a wrist)",
                    "the phase portrait needs a mechanism without a robot (switching_1dof.vm) or a robot run")


@dataclass
class SwitchLine:
    """Where one switch rule fired, for one sign of the velocity: the median position [m] of
    its firings, the half-plane (+1: dz > 0, -1: dz < 0) and how many firings."""

    rule: str
    x: float
    sign: int
    n: int


def switch_lines(run: Run, ph: Phase) -> list[SwitchLine]:
    """The switching lines as the run crossed them: per rule, the median position of its
    firings (after t = 0), in the half-plane of velocity it fired in (sign 0: both, when the
    positions of the two signs' firings lie within 10% of the range of x apart)."""
    out = []
    times: dict[str, list[float]] = {}
    for e in run.events:
        if e.get("kind") == "switch" and e.get("t", 0) > 0:
            times.setdefault(e["rule"], []).append(float(e["t"]))
    for rule, ts in times.items():
        x = np.interp(ts, ph.t, ph.x)
        v = np.interp(ts, ph.t, ph.v)
        up, down = v > 0, v <= 0
        span = float(np.nanmax(ph.x) - np.nanmin(ph.x)) or 1.0
        if up.any() and down.any() and abs(np.median(x[up]) - np.median(x[down])) < 0.1 * span:
            out.append(SwitchLine(rule, float(np.median(x)), 0, len(x)))
            continue
        for sign, pick in ((1, up), (-1, down)):
            if pick.any():
                out.append(SwitchLine(rule, float(np.median(x[pick])), sign, int(pick.sum())))
    return out


def phase_data(run) -> PlotData:
    run = as_run(run)
    ph = phase_of(run)
    return PlotData(f"{run.name}: phase portrait of {ph.what}",
                    {"t [s]": ph.t, ph.x_label: ph.x, ph.v_label: ph.v, "mode": ph.mode})


def phase_figure(run):
    """Position against velocity, coloured by mode, with the switch points and the switching
    lines (each rule at the median position it fired at, in its half-plane of velocity)."""
    run = as_run(run)
    ph = phase_of(run)
    fig, (ax,) = new_figure(size=(7.0, 6.0))
    modes = run.meta.get("modes") or []
    for m in np.unique(ph.mode[np.isfinite(ph.mode)]).astype(int):
        x = np.where(ph.mode == m, ph.x, np.nan)
        name = modes[m] if m < len(modes) else f"mode {m}"
        ax.plot(x, np.where(ph.mode == m, ph.v, np.nan), lw=0.9, label=f"mode {name}")
    ax.plot(ph.x[:1], ph.v[:1], "ko", ms=5, label=f"start (t = {ph.t[0]:g} s)")
    lines = switch_lines(run, ph)
    vmax = float(np.nanmax(np.abs(ph.v))) or 1.0
    for i, sl in enumerate(lines):
        color = f"C{(i + 2) % 10}"
        lo, hi = {1: (0.0, 1.1 * vmax), -1: (-1.1 * vmax, 0.0), 0: (-1.1 * vmax, 1.1 * vmax)}[sl.sign]
        side = {1: "dz > 0", -1: "dz < 0", 0: "either dz"}[sl.sign]
        ax.plot([sl.x, sl.x], [lo, hi], "-", color=color, lw=2.2, alpha=0.8,
                label=f"switch {sl.rule} ({side}) at {sl.x:.3g} m, {sl.n}x")
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_xlabel(ph.x_label)
    ax.set_ylabel(ph.v_label)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(f"{run.name}: phase portrait of {ph.what}", fontsize=11)
    return fig


# --------------------------------------------------------------------------------------------
# Energy per cycle


LEDGER = (("injected", "injected by the switches"), ("dissipated_robot", "dissipated (robot dampers)"),
          ("dissipated_follower", "dissipated (followers)"), ("port_work", "work on the arm (port)"),
          ("board_work", "work of the board on the blade"), ("residual", "balance residual"))
"""The energy ledger's per-cycle keys shown (metrics.json ``metrics.energy``), with labels."""


def energy_data(run) -> PlotData:
    """Energy per cycle [J]: the energy ledger of ``metrics.json`` when the run has one, else
    from the time series' energy columns: injected and dissipated over each cycle, the change
    of stored and kinetic energy, and their balance (zero without a robot: nothing else takes
    energy)."""
    run = as_run(run)
    ledger = (run.metrics or {}).get("energy")
    if ledger:
        cols = {"cycle": np.array([c["index"] for c in ledger], dtype=float),
                "start [s]": np.array([c["t_start"] for c in ledger], dtype=float)}
        for key, label in LEDGER:
            if key in ledger[0]:
                cols[f"{label} [J]"] = np.array([_nan(c.get(key)) for c in ledger], dtype=float)
        return PlotData(f"{run.name}: energy per cycle (the energy ledger)", cols)
    cyc = _cycles(run)
    log = run.log
    for col in ("energy/injected", "energy/dissipated", "energy/stored", "energy/virtual_kinetic"):
        if col not in log:
            raise PlotError(f"run {run.name} has no {col} column", "the energy figure needs a vmdsl run log")
    t = log["t"]
    edges = np.r_[cyc.start, cyc.start[-1] + cyc.period[-1]]

    def at(col):
        return np.interp(edges, t, log[col])

    injected, dissipated = np.diff(at("energy/injected")), np.diff(at("energy/dissipated"))
    held = at("energy/stored") + at("energy/virtual_kinetic")
    cols = {"cycle": np.arange(len(cyc), dtype=float), "start [s]": cyc.start,
            "injected by the switches [J]": injected, "dissipated by the dampers [J]": dissipated,
            "change of stored + kinetic [J]": np.diff(held),
            "stored + kinetic at the start [J]": held[:-1]}
    rest = injected - dissipated - np.diff(held)
    # without a robot nothing else takes energy: the rest is the balance's residual; with one
    # it is what left for the arm (the energy ledger of the cutting metrics splits it)
    cols["neither dissipated nor held [J]" if run.info.get("robot") else "balance residual [J]"] = rest
    return PlotData(f"{run.name}: energy per cycle (from the element energies)", cols)


def _nan(v) -> float:
    return math.nan if v is None else float(v)


def energy_figure(run):
    """Bars per cycle: what the switches inject and where it goes (dampers, the arm, the
    board), with the balance residual; the stored energy at each cycle's start beneath."""
    run = as_run(run)
    data = energy_data(run)
    cols = dict(data.columns)
    k = cols.pop("cycle")
    cols.pop("start [s]")
    held = cols.pop("stored + kinetic at the start [J]", None)
    fig, axes = new_figure(2 if held is not None else 1, 1, sharex=True)
    ax = axes[0]
    names = list(cols)
    width = 0.8 / len(names)
    for i, name in enumerate(names):
        ax.bar(k + (i - (len(names) - 1) / 2) * width, cols[name], width, label=name.replace(" [J]", ""))
    ax.axhline(0, color="0.3", lw=0.7)
    ax.set_ylabel("energy per cycle [J]")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=min(len(names), 3))
    if held is not None:
        axes[1].plot(k, held, "o-", ms=3.5, color="C4")
        axes[1].set_ylabel("stored + kinetic\nat cycle start [J]")
        axes[1].grid(alpha=0.3)
    axes[-1].set_xlabel("cycle")
    fig.suptitle(data.title, fontsize=11)
    return fig


# --------------------------------------------------------------------------------------------
# The return map


def return_map_data(run) -> PlotData:
    """The period of cycle k+1 against that of cycle k [s], and the Poincare section's
    crossings: the velocity at crossing k+1 against crossing k."""
    run = as_run(run)
    cyc = _cycles(run, need=3)
    cols = {"k": np.arange(len(cyc) - 1, dtype=float), "period k [s]": cyc.period[:-1],
            "period k+1 [s]": cyc.period[1:]}
    return PlotData(f"{run.name}: return map of the period", cols)


@dataclass
class Section:
    """Upward crossings of a Poincare section: ``label`` says which; ``values`` the velocity
    at each crossing [rad/s or m/s], ``times`` [s]."""

    label: str
    unit: str
    times: np.ndarray
    values: np.ndarray


def section_of(run: Run) -> Section | None:
    """A Poincare section through the phase portrait's coordinate (:func:`phase_of`): z at
    its mean over the second half of the run, crossed upwards (once a cycle, where the wrist
    or the mass rises). None if it is crossed fewer than three times."""
    from .periodic import section_crossings, section_level

    log = run.log
    try:
        ph = phase_of(run)
    except PlotError:
        return None
    q, dq, unit, name = ph.x, ph.v, "m/s", "z"
    level = section_level(q)
    if level is None:
        return None
    cross = section_crossings(log["t"], q, level, dq=dq)
    if len(cross) < 3:
        return None
    shown = f"{level:.4g} m"
    return Section(f"section {name} = {shown}, d{name}/dt > 0", unit, cross.times, cross.dq[:, 0])


def return_map_figure(run):
    """Left: period k+1 against period k with the diagonal (a periodic motion sits on it, a
    converging one walks to it). Right: the Poincare section's return map of the velocity at
    each crossing, when the run crosses it at least three times."""
    run = as_run(run)
    data = return_map_data(run)
    sec = section_of(run)
    fig, axes = new_figure(1, 2 if sec is not None else 1, size=(11.0, 5.2) if sec is not None else (6.0, 5.5))
    c = data.columns
    _map_panel(axes[0], c["period k [s]"], c["period k+1 [s]"], "period of cycle k [s]", "period of cycle k+1 [s]",
               "period return map")
    if sec is not None:
        _map_panel(axes[1], sec.values[:-1], sec.values[1:], f"velocity at crossing k [{sec.unit}]",
                   f"velocity at crossing k+1 [{sec.unit}]", sec.label)
    fig.suptitle(f"{run.name}: return maps", fontsize=11)
    return fig


def _map_panel(ax, a, b, xlabel, ylabel, title) -> None:
    k = np.arange(len(a))
    ax.plot(a, b, "-", color="0.75", lw=0.8, zorder=1)
    points = ax.scatter(a, b, c=k, cmap="viridis", s=22, zorder=2)
    lo = float(np.nanmin(np.r_[a, b]))
    hi = float(np.nanmax(np.r_[a, b]))
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi) * DRIFT_LIMIT, 1e-3)
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "--", color="0.4", lw=0.9, label="k+1 = k (periodic)")
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.figure.colorbar(points, ax=ax, label="k", shrink=0.8)


# --------------------------------------------------------------------------------------------
# By name


FIGURES = {"cycles": (cycles_figure, cycles_data), "phase": (phase_figure, phase_data),
           "energy": (energy_figure, energy_data), "return-map": (return_map_figure, return_map_data)}


def figure(run, what: str):
    """The figure ``what`` (one of :data:`KINDS`) of ``run`` (a Run or a run folder)."""
    return FIGURES[_kind(what)][0](as_run(run))


def data(run, what: str) -> PlotData:
    """The numbers of the figure ``what`` of ``run``."""
    return FIGURES[_kind(what)][1](as_run(run))


def _kind(what: str) -> str:
    if what not in FIGURES:
        import difflib

        near = difflib.get_close_matches(what, KINDS, 1)
        raise UserError(f"--what {what!r} is not a figure: {', '.join(KINDS)}",
                        f"did you mean {near[0]!r}?" if near else None)
    return what
