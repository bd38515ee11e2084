"""Issue 10's acceptance matrix for the simulated rock chop: does the blade rock on the board?

For the default parameter set (Table 5c) and ``--params sim`` (Table 5a), knives 1 and 2, board
heights +0, +20, +40 mm, 20 s, seed 0, and continuous slicing (60 s, 2 mm and 7 mm slices),
one run with the reflex on (does a real FR3 at the profile's thresholds keep going?) and one
with it off (what the motion does when nothing stops it), and the criteria:

- >= 10 complete cycles, period rel. std <= 3 % after the first two cycles (continuous
  slicing: every period from cycle 3 on within 3 % of their median);
- after the first touchdown the blade on the board >= 95 % of the time, at most one contact
  onset per cycle (the first touchdown excepted);
- no reflex fault; F_peak <= 1.5 F_avg per cycle (median over cycles).

    python benchmarks/rocking.py [--jobs 2] [--quick]

Prints one table (docs/simulation.md, "Rocking on the board: acceptance").
"""

from __future__ import annotations

import argparse
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CASES = [(params, knife, height, 20.0, None)
         for params in (None, "sim") for knife in ("knife1", "knife2") for height in (0.0, 0.02, 0.04)]
CASES += [(None, "knife1", 0.0, 60.0, "2 mm"), (None, "knife1", 0.0, 60.0, "7 mm")]


def run_case(case, reflex: bool) -> dict:
    """Simulate one case; the criteria's numbers."""
    import vmdsl
    from vmdsl.sim import load_scene
    from vmdsl.simulate import simulate

    params, knife, height, duration, thickness = case
    scene = load_scene("rock_chop", {"knife": knife, "board.height_offset": height,
                                     "reflex.enabled": reflex})
    overrides = [f"x0={scene.slice_x0} m"] + ([f"thickness={thickness}"] if thickness else [])
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", params=params, overrides=overrides)
    result = simulate(mech, scene, duration, seed=0, record=False)
    m = result.metrics
    cycles = m.cycles if m is not None else []
    periods = np.array([c.period for c in cycles])
    if thickness:  # continuous slicing: every period from cycle 3 on within 3 % of their median
        tail = periods[2:]
        spread = float(np.abs(tail / np.median(tail) - 1).max()) if len(tail) else math.nan
    else:
        tail = periods[2:]
        spread = float(tail.std() / tail.mean()) if len(tail) > 1 else math.nan
    ratio = [c.f_peak / c.f_avg for c in cycles if c.f_avg and math.isfinite(c.f_avg) and c.f_avg > 0]
    onsets = [c.onsets for c in cycles]
    contact = m.contact if m is not None else None
    return {
        "case": case, "reflex": reflex, "status": result.status, "reason": result.reason,
        "message": result.message, "cycles": len(cycles), "f_cut": m.f_cut if m else 0.0,
        "period": float(np.median(periods)) if len(periods) else math.nan, "spread": spread,
        "on_board": contact.on_board if contact else math.nan,
        "max_onsets": max(onsets[1:], default=0) if onsets else 0,
        "max_gap": contact.max_gap if contact else math.nan,
        "f_avg": float(np.median([c.f_avg for c in cycles])) if cycles else math.nan,
        "ratio": float(np.median(ratio)) if ratio else math.nan,
    }


def verdict(r: dict) -> list[str]:
    """The failed criteria of one (reflex-off) row, as short labels."""
    bad = []
    if r["cycles"] < 10:
        bad.append("cycles")
    if not r["spread"] <= 0.03:
        bad.append("period")
    if not r["on_board"] >= 0.95:
        bad.append("on board")
    if r["max_onsets"] > 1:
        bad.append("onsets")
    if not r["ratio"] <= 1.5:
        bad.append("F_peak/F_avg")
    return bad


def label(case) -> str:
    params, knife, height, duration, thickness = case
    slices = f", {thickness} slices" if thickness else ""
    return f"{params or 'default':7s} {knife} +{round(height * 1000):2d} mm {duration:2.0f} s{slices}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="the 20 s matrix only")
    args = ap.parse_args()
    cases = [c for c in CASES if not (args.quick and c[4])]
    with ProcessPoolExecutor(args.jobs) as pool:
        on = list(pool.map(run_case, cases, [True] * len(cases)))
        off = list(pool.map(run_case, cases, [False] * len(cases)))
    print("| case | reflex on: outcome | cycles | f_cut [1/s] | period [s] | spread | on board | "
          "max onsets/cycle | largest gap [mm] | F_avg [N] | F_peak/F_avg | fails (reflex off) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for a, b in zip(on, off):
        outcome = "completed" if a["status"] == "completed" else a["message"].split(": ", 1)[-1]
        print(f"| {label(a['case'])} | {outcome} | {b['cycles']} | {b['f_cut']:.2f} | {b['period']:.3f} | "
              f"{100 * b['spread']:.1f}% | {100 * b['on_board']:.0f}% | {b['max_onsets']} | "
              f"{1e3 * b['max_gap']:.0f} | {b['f_avg']:.1f} | {b['ratio']:.1f} | "
              f"{', '.join(verdict(b) + ([] if a['status'] == 'completed' else ['reflex'])) or '-'} |")
    rates = {(r["case"][0], r["case"][1], r["case"][2]): r["f_cut"] for r in off if not r["case"][4]}
    print("\nknife 2 / knife 1 cut rate (reflex off; the paper: knife 2 faster):")
    for params in (None, "sim"):
        for height in (0.0, 0.02, 0.04):
            k1, k2 = rates[(params, "knife1", height)], rates[(params, "knife2", height)]
            print(f"  {params or 'default':7s} +{round(height * 1000):2d} mm: {k2:.2f} / {k1:.2f} = "
                  f"{k2 / k1 if k1 else math.nan:.3f}")


if __name__ == "__main__":
    main()
