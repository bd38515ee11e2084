"""Cost of the cutting model per physics step (vmdsl.food), beside the plant's own step.

    PYTHONPATH=. python benchmarks/food.py [--repeats 7] [--edge 80]

A scripted rock chop (vmdsl.food.scripted: knife 1's belly rolling through a 25 mm carrot,
three 3 mm slices) drives ``FoodState.step_rigid``; each call is timed on its own and sorted
by whether the edge was inside the food (the wrench is non-zero) or outside it. Rows: median
[us per tick] over ``--repeats`` fresh runs, the min .. max of those medians; the mean per
tick over a run, the separation checks included (calls over 2 ms dropped: on a shared
machine they are the scheduler's 4 ms time slices, not the model); then the general
entry ``FoodState.step`` (points and velocities given), and ``Plant.step`` with the knife in the
air: on the carrot scene with its food stepped in C (``Plant.food_coupling = "c"``: MuJoCo's
stages, the food and ``xfrc_applied`` in one call) and through the Python path (``"python"``:
MuJoCo's bindings and ``FoodState.step_rigid``), and on the scene without food, so the ratio of
food to plant comes from one run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from vmdsl.food import FoodState, KnifeEdge, vegetable
from vmdsl.food.scripted import rocking_for
from vmdsl.sim import Plant, load_scene

DT = 1e-3
PREEMPTED = 2000.0  # [us]: a call this slow was descheduled (4 ms time slices), not working


def scripted_states(knife, item, center, board_z):
    script = rocking_for(knife, [center[0] - 0.003, center[0], center[0] + 0.003], board_z, center[1],
                         h_start=item.height + 0.004)
    return [tuple(np.ascontiguousarray(a, dtype=float).reshape(-1) if a.ndim == 2 else a
                  for a in script.state(k * DT))
            for k in range(int(round(script.duration / DT)))]


def timed_run(item, center, board_z, edge, states) -> tuple[list[float], list[float]]:
    """Per-call times [us] of one fresh run, split into (inside, outside) the food (the calls
    that look for separated planes, every 50 ms while columns are being severed, included)."""
    state = FoodState(item, center, board_z, edge_local=edge)
    inside, outside = [], []
    clock = time.perf_counter
    for rot, pos, twist in states:
        t0 = clock()
        w = state.step_rigid(rot, pos, twist, DT)
        t1 = clock()
        (inside if w[0] or w[1] or w[2] else outside).append((t1 - t0) * 1e6)
    return inside, outside


def general_entry(item, center, board_z, edge, states) -> list[float]:
    """Per-call times [us] of FoodState.step with points and velocities given (computed
    beforehand, not timed), inside the food only."""
    state = FoodState(item, center, board_z, edge_local=edge)
    normal = np.array([1.0, 0.0, 0.0])
    out = []
    for rot, pos, twist in states:
        r = edge @ rot.reshape(3, 3).T
        pts, vels = pos + r, twist[3:] + np.cross(twist[:3], r)
        t0 = time.perf_counter()
        w = state.step(pts, vels, normal, DT, pos)
        t1 = time.perf_counter()
        if w[0] or w[1] or w[2]:
            out.append((t1 - t0) * 1e6)
    return out


def row(label: str, medians: list[float]) -> str:
    return f"  {label:<58}{statistics.median(medians):>8.2f}{min(medians):>8.2f} .. {max(medians):<8.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--edge", type=int, default=80, help="edge points")
    args = ap.parse_args()
    air = {"tool.gravity_compensated": True, "start.clearance": 0.03}  # zero torque holds the knife up
    scene = load_scene("rock_chop", air)
    knife = scene.knife
    item = vegetable("carrot")
    center, board_z = (0.5, 0.2), 0.025
    edge = KnifeEdge(knife, args.edge).local
    states = scripted_states(knife, item, center, board_z)
    plant = Plant(scene, seed=0)
    m, d = plant.model, plant.data
    carrot = load_scene("rock_chop_carrot", air)
    fed = {how: Plant(carrot, seed=0) for how in ("c", "python")}
    assert all(p.food is not None for p in fed.values())

    zero = np.zeros(plant.nq)
    rows: dict[str, list[float]] = {k: [] for k in ("in", "out", "mean", "general", "food c", "food python",
                                                    "plant", "mj_step")}
    n_in = n_out = dropped = 0
    for _ in range(args.repeats):  # interleaved, so the machine's load hits every row alike
        inside, outside = timed_run(item, center, board_z, edge, states)
        n_in, n_out = len(inside), len(outside)
        rows["in"].append(statistics.median(inside))
        rows["out"].append(statistics.median(outside))
        every = [t for t in inside + outside if t < PREEMPTED]
        rows["mean"].append(statistics.fmean(every))
        dropped = len(inside) + len(outside) - len(every)
        rows["general"].append(statistics.median(general_entry(item, center, board_z, edge, states)))
        plant.reset()
        for how, p in fed.items():
            p.reset()
            p.food_coupling = how
        for key, fn in (("food c", lambda: fed["c"].step(zero)), ("food python", lambda: fed["python"].step(zero)),
                        ("plant", lambda: plant.step(zero)), ("mj_step", lambda: mujoco.mj_step(m, d))):
            times = []
            for _ in range(1000):
                t0 = time.perf_counter()
                fn()
                times.append((time.perf_counter() - t0) * 1e6)
            rows[key].append(statistics.median(times))
    print(f"cutting model per physics step, carrot 25 mm, knife 1 with {args.edge} edge points: "
          f"median, min .. max of {args.repeats} run medians [us]")
    print(row(f"FoodState.step_rigid, edge inside the food ({n_in} ticks)", rows["in"]))
    print(row(f"FoodState.step_rigid, edge outside the food ({n_out} ticks)", rows["out"]))
    print(row(f"step_rigid, mean per tick of a run ({dropped} calls > 2 ms dropped)", rows["mean"]))
    print(row("FoodState.step (points given), inside", rows["general"]))
    print(row("Plant.step(0) with food, C coupling, knife in the air", rows["food c"]))
    print(row("Plant.step(0) with food, Python coupling, knife in the air", rows["food python"]))
    print(row("Plant.step(0) without food, knife in the air", rows["plant"]))
    print(row("mj_step alone", rows["mj_step"]))
    taken = [p.food.energy.total for p in fed.values()]
    print(f"  (the food plants' knife in the air: food energy taken {taken[0]:.3g}, {taken[1]:.3g} J)")
    inside, plant_step = statistics.median(rows["in"]), statistics.median(rows["plant"])
    print(f"  ratio food inside / Plant.step: {inside / plant_step:.3f}; "
          f"inside / outside: {inside / statistics.median(rows['out']):.2f}")


if __name__ == "__main__":
    main()
