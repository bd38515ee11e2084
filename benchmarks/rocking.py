"""Issue 10's acceptance matrix for the simulated rock chop: does the blade rock on the board?

For the default parameter set (Table 5c) and ``--params sim`` (Table 5a), knives 1 and 2, board
heights +0, +20, +40 mm, 20 s, seed 0; and continuous slicing with the default set on knife 1:
60 s with 2 mm and with 7 mm slices, and 7 mm slices over a given length of travel (the board's,
from slice.x0 = 0.42 m to its far edge at 0.65 m: 33 slices; the food region's, to 0.515 m: 14
slices). Every run has the robot profile's reflex on (the default); a run it stops is run again
with the reflex off for the motion's numbers. The criteria:

- >= 10 complete cycles; period rel. std <= 3 % after the first two cycles (continuous
  slicing: every period from cycle 3 on within 3 % of their median);
- after the first touchdown the blade on the board (MuJoCo contact, or the edge within
  ``vmdsl.sim.metrics.ON_BOARD_TOL`` of the board) >= 95 % of the time, at most one onset in
  any cycle;
- no reflex fault; F_peak <= 1.5 F_avg per cycle (median over cycles).

    python benchmarks/rocking.py [--jobs 2] [--quick] [--scene-set KEY=JSON ...]

Prints one table (docs/simulation.md, "Acceptance") and the knife 2 / knife 1 cut rates.
``--scene-set`` changes the scene for every case (experiments: ``contact.friction=0.3``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: Nominal cycle period [s] used to size the runs that slice a given length (measured
#: 0.73-0.76 s on knife 1, +0 mm; the run is cut at the slice count, not at this time).
NOMINAL_PERIOD = 0.76


@dataclass(frozen=True)
class Case:
    """One run: parameter set (None: the default), knife, board riser [m], duration [s] or
    (``slices``) as many cuts, slice thickness [mm] (None: the mechanism's 2 mm, reported as a
    20 s case)."""

    params: str | None
    knife: str
    height: float
    duration: float = 20.0
    thickness: float | None = None
    slices: int | None = None

    @property
    def continuous(self) -> bool:
        return self.thickness is not None

    def label(self) -> str:
        base = f"{self.params or 'default'} {self.knife} +{round(self.height * 1000)} mm"
        if not self.continuous:
            return f"{base}, {self.duration:g} s"
        if self.slices:
            return f"{base}, {self.slices} x {self.thickness:g} mm slices"
        return f"{base}, {self.duration:g} s, {self.thickness:g} mm slices"


MATRIX = [Case(params, knife, height) for params in (None, "sim")
          for knife in ("knife1", "knife2") for height in (0.0, 0.02, 0.04)]
CONTINUOUS = [Case(None, "knife1", 0.0, 60.0, 2.0), Case(None, "knife1", 0.0, 60.0, 7.0),
              Case(None, "knife1", 0.0, thickness=7.0, slices=33),   # the board's length
              Case(None, "knife1", 0.0, thickness=7.0, slices=14)]   # the food region's


def simulate_case(case: Case, reflex: bool, scene_set: dict):
    """(result, metrics) of one run."""
    import vmdsl
    from vmdsl.sim import load_scene
    from vmdsl.sim.metrics import cutting_metrics
    from vmdsl.simulate import simulate

    scene = load_scene("rock_chop", {"knife": case.knife, "board.height_offset": case.height,
                                     "reflex.enabled": reflex, **scene_set})
    overrides = [f"x0={scene.slice_x0} m"]
    if case.continuous:
        overrides.append(f"thickness={case.thickness} mm")
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", params=case.params, overrides=overrides)
    duration = (case.slices + 2) * NOMINAL_PERIOD if case.slices else case.duration
    result = simulate(mech, scene, duration, seed=0, record=False)
    metrics = result.metrics
    if case.slices and metrics is not None:
        metrics = cutting_metrics(result.log, 0, raise_mode=1, switches=case.slices)
    return result, metrics


def run_case(case: Case, scene_set: dict) -> dict:
    """The criteria's numbers of one case: reflex on, and off if it tripped."""
    result, m = simulate_case(case, True, scene_set)
    outcome = "-" if result.reason != "reflex" else result.message.split(": ", 1)[-1]
    if result.reason == "reflex":
        result, m = simulate_case(case, False, scene_set)
    from vmdsl.sim.metrics import period_deviation

    cycles = m.cycles if m is not None else []
    rel_std, max_dev = period_deviation(cycles, 2)
    contact = m.contact if m is not None else None
    log = result.log
    after = np.asarray(log["t"]).ravel() >= 0.5
    return {
        "case": case, "status": result.status, "reflex": outcome, "cycles": len(cycles),
        "f_cut": m.f_cut if m else 0.0,
        "period": float(np.median([c.period for c in cycles])) if cycles else math.nan,
        "spread": max_dev if case.continuous else rel_std,
        "on_board": contact.on_board if contact else math.nan,
        "contact": contact.contact if contact else math.nan,
        "onsets": contact.onsets_per_cycle if contact else math.nan,
        "max_onsets": max((c.onsets for c in cycles), default=0),
        "max_gap": contact.max_gap if contact else math.nan,
        "f_avg": float(np.median([c.f_avg for c in cycles])) if cycles else math.nan,
        "f_peak": float(np.median([c.f_peak for c in cycles])) if cycles else math.nan,
        "ratio": m.f_ratio_median if m else math.nan,
        "f_ext": float(np.max(log["reflex/f_ext"])), "tau_ext": float(np.max(log["reflex/tau_ext"])),
        "f_ext_p99": float(np.percentile(log["reflex/f_ext"][after], 99)),
        "tau_ext_p99": float(np.percentile(log["reflex/tau_ext"][after], 99)),
    }


def verdict(r: dict) -> list[str]:
    """The failed criteria of one row, as short labels."""
    bad = []
    if r["status"] != "completed":
        bad.append(r["status"])
    if r["cycles"] < 10:
        bad.append("cycles")
    if not r["spread"] <= 0.03:
        bad.append("period")
    if not r["on_board"] >= 0.95:
        bad.append("on board")
    if r["max_onsets"] > 1:
        bad.append("onsets")
    if r["reflex"] != "-":
        bad.append("reflex")
    if not r["ratio"] <= 1.5:
        bad.append("F_peak/F_avg")
    return bad


def table(rows: list[dict]) -> str:
    lines = ["| case | cycles | f_cut [1/s] | period [s] | spread | on board | onsets/cycle (max) | "
             "MuJoCo contact | largest gap [mm] | F_avg [N] | F_peak [N] | F_peak/F_avg | "
             "max F_ext [N] / tau_ext [N*m] | reflex | fails |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['case'].label()} | {r['cycles']} | {r['f_cut']:.2f} | {r['period']:.3f} | "
            f"{100 * r['spread']:.1f}% | {100 * r['on_board']:.1f}% | {r['onsets']:.2f} ({r['max_onsets']}) | "
            f"{100 * r['contact']:.0f}% | {1e3 * r['max_gap']:.1f} | {r['f_avg']:.1f} | {r['f_peak']:.1f} | "
            f"{r['ratio']:.2f} | {r['f_ext']:.0f} / {r['tau_ext']:.0f} | {r['reflex']} | "
            f"{', '.join(verdict(r)) or '-'} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="the 20 s matrix only")
    ap.add_argument("--scene-set", action="append", default=[], metavar="KEY=JSON",
                    help="a scene value for every case, e.g. contact.friction=0.3")
    args = ap.parse_args()
    scene_set = {}
    for item in args.scene_set:
        key, _, value = item.partition("=")
        scene_set[key] = json.loads(value)
    cases = MATRIX + ([] if args.quick else CONTINUOUS)
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(run_case, cases, [scene_set] * len(cases)))
    if scene_set:
        print(f"scene changes: {scene_set}")
    print(table(rows))
    after = [r for r in rows if not r["case"].continuous]
    print(f"\nreflex quantities over the 20 s runs: max external force {min(r['f_ext'] for r in after):.0f}.."
          f"{max(r['f_ext'] for r in after):.0f} N, joint torque {min(r['tau_ext'] for r in after):.0f}.."
          f"{max(r['tau_ext'] for r in after):.0f} N*m; p99 after 0.5 s "
          f"{min(r['f_ext_p99'] for r in after):.0f}..{max(r['f_ext_p99'] for r in after):.0f} N, "
          f"{min(r['tau_ext_p99'] for r in after):.1f}..{max(r['tau_ext_p99'] for r in after):.1f} N*m")
    rates = {(r["case"].params, r["case"].knife, r["case"].height): r["f_cut"] for r in after}
    print("\nknife 2 / knife 1 cut rate (the paper: knife 2 faster):")
    for params in (None, "sim"):
        for height in (0.0, 0.02, 0.04):
            k1, k2 = rates[(params, "knife1", height)], rates[(params, "knife2", height)]
            print(f"  {params or 'default':7s} +{round(height * 1000):2d} mm: {k2:.2f} / {k1:.2f} = "
                  f"{k2 / k1 if k1 else math.nan:.3f}")


if __name__ == "__main__":
    main()
