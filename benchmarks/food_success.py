"""The paper's success table (Table "vegetable success"): each of the five vegetables cut with
the uniform and with its own tuned parameter set of mechanisms/rock_chop.vm, 10 slices each,
in the cutting model (docs/food.md, "Success table").

    PYTHONPATH=. python benchmarks/food_success.py [--slices 10] [--keepers stiff|paper]
                                                   [--duration 22] [--only carrot,potato]
    PYTHONPATH=. python benchmarks/food_success.py --only potato --at 0.43,0.135 --films
        # the food's centre moved (x, y [m]); the planes not severed across it, with their films
    PYTHONPATH=. python benchmarks/food_success.py --sway   # the blade's x against its plane
    PYTHONPATH=. python benchmarks/food_success.py --accuracy [--keepers stiffer]
        # courgette at 1, 3, 5, 7 mm, fast/slow, each set's courgette under its blade

Each row is one run of ``vmdsl simulate`` on ``robots/scenes/rock_chop_<vegetable>.toml``
(seed 0); a slice counts when it separated (both its cut planes severed across the food, a film
left is a failure); the first ``--slices`` slices of the run are counted, and slices the run
did not reach count as failures. ``--keepers stiff`` (default) sets the plane keepers to
k_ori = 4000 N/m, c_ori = 60 N*s/m on top of each set: with the paper's values (``paper``)
the simulated arm sways about +-3 mm along x in every cycle, with or without food, more than a
slice (docs/food.md, "Why slices merged"). Prints a markdown table beside the paper's 10/10.
Not a timing benchmark: every number is a count or a length from the runs.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VEGETABLES = ("spring_onion", "cucumber", "courgette", "carrot", "potato")
KEEPERS = {"stiff": ["k_ori=4000 N/m", "c_ori=60 N*s/m"], "stiffer": ["k_ori=8000 N/m", "c_ori=120 N*s/m"],
           "paper": []}
#: Where the courgette lies for each set of the accuracy experiment (x, y [m]): under the part
#: of the edge that set rocks onto the board. The sets' raise references differ (r22y 0.73 m
#: fast, 0.58 m slow, 0.83 m the courgette's own), so each rocks the edge onto the board at
#: another y: without food the slow set's contact point stays at y = 0.114-0.120 m, short of the
#: courgette scene's food (y 0.155-0.19 m), which it never severs. Measured (stiff keepers,
#: 24 s, x = 0.475 m, slices separated of 10): slow at 7 mm: y 0.10 -> 5, 0.11 -> 9, 0.115 -> 9,
#: 0.13 -> 0; at 3 mm: 0.11 -> 9, 0.115 -> 3, 0.12 -> 0; fast at 3 mm: 0.12 -> 1, 0.145 -> 5,
#: 0.15 -> 7, 0.155 -> 8, 0.16 -> 7, 0.18 -> 3, 0.20 -> 2 (docs/food.md, "Accuracy").
ACCURACY_AT = {"fast": (0.475, 0.155), "slow": (0.475, 0.11)}
PAPER = "10/10"  # every vegetable, both sets (the paper's table)


def run_row(vegetable: str, params: str, keepers: str, duration: float, slices: int,
            sets: tuple[str, ...] = (), at: tuple[float, float] | None = None) -> dict:
    """One run: the vegetable's scene with ``params`` (a paramset of rock_chop.vm) and ``sets``
    (more ``NAME=VALUE UNIT``), its food centred at ``at`` (x, y [m]) if given; the counts,
    lengths and accuracy of its food report, and ``films``: (x [m], severed fraction, film [m])
    of the planes among the first ``slices`` + 1 that were not severed across the food."""
    import vmdsl
    from vmdsl.sim import load_scene
    from vmdsl.simulate import simulate

    scene = load_scene(f"rock_chop_{vegetable}", {"food.center": list(at)} if at else None)
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", params=params,
                         overrides=[f"x0={scene.slice_x0} m", *KEEPERS[keepers], *sets])
    result = simulate(mech, scene, duration, seed=0, record=False)
    food = result.food
    counted = food["slices"][:slices]
    separated = sum(s["separated"] for s in counted)
    cuts = sum(1 for e in result.log.events if e.get("kind") == "switch" and e.get("from") == "cut")
    thick = [sum(s["thickness"]) / len(s["thickness"]) for s in counted if s["separated"] and s["thickness"]]
    from vmdsl.food.metrics import accuracy

    measured = accuracy([tuple(s["thickness"]) for s in counted if s["separated"]])
    return {"vegetable": vegetable, "params": params, "separated": separated, "of": slices,
            "status": result.status if result.status == "completed" else f"{result.status}: {result.message}",
            "planes": len(food["planes"]), "grazes": food["grazes"], "cut_rate": cuts / result.duration,
            "delta": sum(thick) / len(thick) if thick else math.nan, "time": result.duration,
            "accuracy": measured,
            "films": [(p["x"], p["severed_fraction"], p["film"]) for p in food["planes"][:slices + 1]
                      if not p["separated"]]}


def sway(keepers: str, food: bool, duration: float = 6.0) -> tuple[float, float, float]:
    """The carrot scene with --params carrot: the edge's mean x where it is inside the food's
    region (below its top, over its width) minus the slicing plane's x (r21), in cut mode after
    the first 2 s: its 5th percentile, median and 95th percentile [m]. ``food=False``: the
    carrot's resistance off (toughness 0.001, friction 0), the same geometry."""
    import numpy as np

    import vmdsl
    from vmdsl.sim import Plant, load_scene
    from vmdsl.sim.startpose import start_pose

    off = {} if food else {"food.model.toughness": 1e-3, "food.model.skin_toughness": 1e-3,
                           "food.model.friction": 0.0}
    scene = load_scene("rock_chop_carrot", off)
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", params="carrot",
                         overrides=[f"x0={scene.slice_x0} m", *KEEPERS[keepers]])
    plant = Plant(scene, seed=0)
    q0 = start_pose(plant.spec)
    plant.reset(q0)
    ctx = mech.new_context(q0)
    cutter, g = plant.food, plant.food.grid
    top, y0, y1 = cutter.ztop.max(), g.y0, g.y0 + g.ny * g.dy
    errors = []
    for k in range(int(round(duration / plant.dt))):
        plant.step(mech.step(ctx, k * plant.dt, plant.q, plant.dq, plant.wrench))
        p = cutter.points
        inside = (p[:, 2] < top) & (p[:, 1] > y0) & (p[:, 1] < y1)
        if k * plant.dt > 2.0 and ctx.mode == "cut" and inside.any():
            errors.append(p[inside, 0].mean() - mech.point(ctx, "r21")[0])
    return tuple(float(v) for v in np.percentile(errors, [5, 50, 95]))


def accuracy_rows(keepers: str, duration: float, slices: int) -> list[dict]:
    """The paper's accuracy experiment: the courgette at 1, 3, 5, 7 mm with the ``fast`` and
    ``slow`` sets (its Table 6: about 0.94 and 0.51 cut/s), placed under each set's blade
    (:data:`ACCURACY_AT`), the metrics over the separated ones of the first ``slices`` slices."""
    rows = []
    for target in (1, 3, 5, 7):
        for params in ("fast", "slow"):
            row = run_row("courgette", params, keepers, duration, slices, (f"thickness={target} mm",),
                          at=ACCURACY_AT[params])
            row["target"] = target * 1e-3
            rows.append(row)
            print(f"courgette {params} {target} mm: {row['separated']}/{row['of']} {row['cut_rate']:.2f} cut/s "
                  f"{row['status']}", file=sys.stderr)
    return rows


def accuracy_table(rows: list[dict]) -> str:
    """Delta, |Delta - target|, sigma2_Delta and the mean within-slice variance per row."""
    out = ["| target [mm] | set | cut rate [cut/s] (paper) | slices measured | Delta [mm] | abs(Delta - target) [mm] "
           "| sigma2_Delta [mm^2] | mean within-slice variance [mm^2] |", "|---|---|---|---|---|---|---|---|"]
    paper = {"fast": 0.94, "slow": 0.51}
    for r in rows:
        a = r["accuracy"]
        num = (lambda v, k=1e3: "-" if v is None or math.isnan(v) else f"{v * k:.3f}")  # noqa: E731
        err = None if math.isnan(a["delta"]) else abs(a["delta"] - r["target"])
        out.append(f"| {r['target'] * 1e3:g} | {r['params']} | {r['cut_rate']:.2f} ({paper[r['params']]}) "
                   f"| {a['slices']} of {r['of']} | {num(a['delta'])} | {num(err)} | {num(a['sigma2_delta'], 1e6)} "
                   f"| {num(a['mean_within_variance'], 1e6)} |")
    return "\n".join(out)


def table(rows: list[dict]) -> str:
    """The rows as markdown: per vegetable the uniform and the tuned set beside the paper."""
    by = {(r["vegetable"], r["params"] == "uniform"): r for r in rows}
    out = ["| vegetable | uniform: separated | tuned: separated | paper (both) | cut rate uniform / tuned [cut/s] "
           "| mean thickness uniform / tuned [mm] | planes, grazes uniform / tuned |",
           "|---|---|---|---|---|---|---|"]
    for veg in dict.fromkeys(r["vegetable"] for r in rows):
        u, t = by.get((veg, True)), by.get((veg, False))

        def cell(r, f):
            return "-" if r is None else f(r)

        frac = lambda r: f"{r['separated']}/{r['of']}" + ("" if r["status"] == "completed" else " (stopped)")  # noqa: E731
        rate = lambda r: f"{r['cut_rate']:.2f}"  # noqa: E731
        mm = lambda r: "-" if math.isnan(r["delta"]) else f"{r['delta'] * 1e3:.2f}"  # noqa: E731
        pg = lambda r: f"{r['planes']}, {r['grazes']}"  # noqa: E731
        out.append(f"| {veg} | {cell(u, frac)} | {cell(t, frac)} | {PAPER} | {cell(u, rate)} / {cell(t, rate)} "
                   f"| {cell(u, mm)} / {cell(t, mm)} | {cell(u, pg)} / {cell(t, pg)} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--slices", type=int, default=10, help="slices counted per row (default 10)")
    ap.add_argument("--keepers", choices=sorted(KEEPERS), default="stiff",
                    help="plane keepers: stiff (k_ori 4000 N/m, c_ori 60 N*s/m), stiffer (8000 N/m, "
                         "120 N*s/m) or the paper's")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated time per row [s] (default 22; 36 with --accuracy: the slow set's "
                         "ten slices at 0.36-0.5 cut/s)")
    ap.add_argument("--only", default="", help="comma-separated vegetables (default: all five)")
    ap.add_argument("--at", default="", help="X,Y: the food's centre [m] (one vegetable in --only)")
    ap.add_argument("--films", action="store_true", help="also print the planes not severed and their films")
    ap.add_argument("--sway", action="store_true", help="only the blade's x against its plane (carrot)")
    ap.add_argument("--accuracy", action="store_true", help="only the courgette at 1, 3, 5, 7 mm, fast and slow")
    args = ap.parse_args(argv)
    if args.duration is None:
        args.duration = 36.0 if args.accuracy else 22.0
    if args.accuracy:
        rows = accuracy_rows(args.keepers, args.duration, args.slices)
        places = "; ".join(f"{p} at x, y = {x:g}, {y:g} m" for p, (x, y) in ACCURACY_AT.items())
        print(f"keepers: {args.keepers} ({', '.join(KEEPERS[args.keepers]) or 'the sets own k_ori, c_ori'}); "
              f"the courgette {places}; {args.duration:g} s per row, seed 0; the first {args.slices} slices\n")
        print(accuracy_table(rows))
        return 0
    if args.sway:
        print("| plane keepers | food | edge x - plane x in the cut [mm]: p5 | median | p95 |\n|---|---|---|---|---|")
        for keepers in ("paper", "stiff"):
            for food in (True, False):
                lo, mid, hi = sway(keepers, food)
                print(f"| {keepers} | {'carrot' if food else 'none'} | {lo * 1e3:+.2f} | {mid * 1e3:+.2f} | {hi * 1e3:+.2f} |")
        return 0
    chosen = [v for v in args.only.split(",") if v] or list(VEGETABLES)
    unknown = [v for v in chosen if v not in VEGETABLES]
    if unknown or not 1 <= args.slices <= 100 or not 0.5 <= args.duration <= 120:
        print(f"food_success: vegetables from {', '.join(VEGETABLES)}; --slices in [1, 100]; "
              f"--duration in [0.5, 120] s (got {unknown or ''} {args.slices} {args.duration})", file=sys.stderr)
        return 2
    at = None
    if args.at:
        try:
            at = tuple(float(v) for v in args.at.split(","))
        except ValueError:
            at = ()
        if len(at) != 2 or len(chosen) != 1:
            print(f"food_success: --at takes X,Y [m] with one vegetable in --only (got --at {args.at!r}, "
                  f"{len(chosen)} vegetables)", file=sys.stderr)
            return 2
    rows = []
    for veg in chosen:
        for params in ("uniform", veg):
            a = time.perf_counter()
            row = run_row(veg, params, args.keepers, args.duration, args.slices, at=at)
            rows.append(row)
            print(f"{veg:13s} {params:13s} {row['separated']}/{row['of']}  planes {row['planes']:2d} "
                  f"grazes {row['grazes']}  {row['cut_rate']:.2f} cut/s  {row['status']}  "
                  f"({time.perf_counter() - a:.1f} s)", file=sys.stderr)
            for x, severed, film in row["films"] if args.films else ():
                print(f"    plane x {x * 1e3:.1f} mm: {severed:.0%} severed, film {film * 1e3:.2f} mm", file=sys.stderr)
    print(f"keepers: {args.keepers} ({', '.join(KEEPERS[args.keepers]) or 'the sets own k_ori, c_ori'}); "
          f"{args.duration:g} s per row, seed 0; the first {args.slices} slices of each run"
          + (f"; the food at x, y = {at[0]:g}, {at[1]:g} m" if at else "") + "\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
