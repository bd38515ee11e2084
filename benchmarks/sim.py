"""Real-time factor of a 20 s rock chop on the default FR3 scene: controller plus physics, the
time series kept in memory; the share of the loop spent in physics, the controller and
logging; and the cost of writing the rerun recording relative to the simulation.

    python benchmarks/sim.py [--duration 20] [--repeat 3]

Medians over the repeats, all measured in this one run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scene", default="rock_chop")
    args = ap.parse_args()

    import vmdsl
    from vmdsl.outputs import cycles_for_recording, layout_of
    from vmdsl.sim.scene import load_scene
    from vmdsl.simulate import simulate

    scene = load_scene(args.scene)
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", overrides=[f"x0={scene.slice_x0!r} m"])
    runs = []
    for _ in range(args.repeat):
        result = simulate(mech, scene, args.duration, seed=0)
        runs.append(result)
    ticks = len(runs[0].log)

    def med(key):
        return statistics.median(r.timing[key] for r in runs) / ticks * 1e6  # [us/tick]

    rtf = statistics.median(r.realtime_factor for r in runs)
    wall = statistics.median(r.wall for r in runs)
    loop = {k: med(k) for k in ("controller", "physics", "logging")}
    total = sum(loop.values())
    print(f"rock chop, scene {scene.name}, {args.duration:g} s simulated, {ticks} ticks, "
          f"{runs[0].metrics.n_cycles if runs[0].metrics else 0} cycles, status {runs[0].status}")
    print(f"real-time factor (controller + physics, time series in memory): {rtf:.1f}x "
          f"(median of {args.repeat}, loop wall {wall:.2f} s)")
    print(f"{'per tick [us]':<28} {'median':>8} {'share':>7}")
    for key, value in loop.items():
        print(f"  {key:<26} {value:8.2f} {value / total:7.1%}")
    print(f"  {'loop total':<26} {total:8.2f}")
    print(f"after the loop: wrist/knife kinematics {med('post'):.2f} us/tick")

    try:
        from vmdsl.record import write_recording
    except ImportError as exc:  # pragma: no cover - the recorder is part of the package
        print(f"recording: not available ({exc})")
        return
    times = []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            a = time.perf_counter()
            write_recording(Path(tmp) / "run.rrd", runs[0].log, layout_of(mech), mech.profile.name,
                            shapes=scene.shapes(), cycles=cycles_for_recording(runs[0].metrics))
            times.append(time.perf_counter() - a)
    rec = statistics.median(times)
    print(f"recording: written in {rec:.2f} s = {rec / wall:.1%} of the simulation's wall time "
          f"(limit 25%)")


if __name__ == "__main__":
    main()
