"""Cost of the cutting model in `vmdsl simulate`: the carrot scene's rock chop (rock_chop.vm,
``--params carrot``), each run's logged commands replayed on its plant, with the food and on
the same plant without it (``Plant.step`` per tick [us]), and the whole run's real-time factor with and
without the food, both through the Python run loop (a food run's: without food `vmdsl simulate`
ticks in C by default, `benchmarks/batch.py`).

    python benchmarks/food_sim.py [--duration 10] [--repeat 5]

Medians over the repeats, all measured in this one run; the replays alternate (food, no food,
food, ...), and "paired" is the median of each repeat's difference. On a shared machine the
minimum over the repeats is the least disturbed replay: the difference of the minima is given
too.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def replay(scene, log) -> float:
    """Wall time per tick [s] of Plant.step with the logged commands from the same start."""
    from sim import replay_physics  # benchmarks/sim.py

    return replay_physics(None, scene, log) / (len(log["loop/tau_request"]) - 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    import vmdsl
    from vmdsl.sim.scene import load_scene
    from vmdsl.simulate import simulate

    carrot = load_scene("rock_chop_carrot")
    bare = replace(carrot, food=replace(carrot.food, cutting=None))
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", params="carrot",
                         overrides=[f"x0={carrot.slice_x0} m"])
    rtf = {"food": [], "no food": []}
    logs = {}
    scenes = {"food": carrot, "no food": bare}
    for _ in range(args.repeat):
        for name, scene in scenes.items():
            result = simulate(mech, scene, args.duration, seed=0, record=False, loop="python")  # both: one loop
            rtf[name].append(result.realtime_factor)
            logs[name] = result.log
    tick = {"food": [], "no food": []}
    for _ in range(args.repeat):
        for name, scene in scenes.items():
            tick[name].append(replay(scene, logs[name]))
    med = {k: statistics.median(v) for k, v in tick.items()}
    low = {k: min(v) for k, v in tick.items()}
    paired = statistics.median(a - b for a, b in zip(tick["food"], tick["no food"]))
    print(f"carrot rock chop, {args.duration:g} s, medians of {args.repeat}")
    for name in ("no food", "food"):
        print(f"  Plant.step {name:8s} {1e6 * med[name]:6.2f} us/tick (min {1e6 * low[name]:6.2f})   "
              f"run {statistics.median(rtf[name]):5.1f}x real time")
    print(f"  the food adds {1e6 * (med['food'] - med['no food']):.2f} us/tick "
          f"(ratio {med['food'] / med['no food']:.2f}; paired {1e6 * paired:.2f}; "
          f"minima {1e6 * (low['food'] - low['no food']):.2f}, ratio {low['food'] / low['no food']:.2f})")


if __name__ == "__main__":
    main()
