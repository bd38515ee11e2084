"""Real-time factor of a 20 s rock chop on the default FR3 scene: controller plus physics, the
time series kept in memory, and the CPU time per tick of the whole call (the figure to compare
between two trees on a loaded machine); the same run driven by the run loop directly (`vmdsl run
--backend mujoco`; simulate runs that loop with --loop python, the figures here, and its C twin by
default, also given); the share of the loop spent in physics, the
controller and logging; the cost of the blade-board contact columns (row gather, MuJoCo contact sensor) with and
without them; and the cost of writing the rerun recording relative to the simulation.

    python benchmarks/sim.py [--duration 20] [--repeat 3]
    python benchmarks/sim.py --against DIR [--pairs 7]

Medians over the repeats, all measured in this one run. ``--against DIR`` measures only the CPU
time per tick of simulate() in this tree against another checkout DIR (its C extensions built
in place: ``python setup.py build_ext --inplace``), each run in a fresh process, the two trees
interleaved pair by pair (the order alternating), and prints both medians and their ratio.
``--tree DIR --child`` is one such run (DIR's vmdsl; it prints the CPU and the loop's wall time
per tick): under ``valgrind --tool=cachegrind --cache-sim=no``, the difference of its
instruction counts at ``--duration 2.5`` and ``0.5`` over the 2000 ticks between is a cost per
tick that the machine's load does not change (docs/architecture.md, "Cost of the one loop").
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if "--tree" in sys.argv:  # a child of --against: that checkout's vmdsl
    ROOT = Path(sys.argv[sys.argv.index("--tree") + 1])
sys.path.insert(0, str(ROOT))


def replay_controller(mech, scene, log) -> float:
    """Wall time [s] of mech.step over the logged joint states (same switches)."""
    ctx = mech.new_context(log["q"][0].copy())
    q, dq, t = log["q"].copy(), log["dq"].copy(), log["t"].copy()
    a = time.perf_counter()
    for k in range(len(t)):
        mech.step(ctx, t[k], q[k], dq[k])
    return time.perf_counter() - a


def replay_physics(mech, scene, log) -> float:
    """Wall time [s] of plant.step with the logged commands from the same start."""
    from vmdsl.sim.plant import Plant

    plant = Plant(scene, seed=0)
    plant.reset(log["q"][0].copy())
    cmds = log["loop/tau_request"].copy()
    a = time.perf_counter()
    for k in range(len(cmds) - 1):
        plant.step(cmds[k])
    return time.perf_counter() - a


def replay_logging(mech, scene, log, contact: bool = True) -> float:
    """Wall time [s] of filling the rows (the C gathers of vmdsl.simulate) for the whole run;
    ``contact`` False leaves out the blade-board contact columns (the cost before them)."""
    from vmdsl.hardware.loop import mechanism_plan, row_gather
    from vmdsl.runlog import RunLog
    from vmdsl.sim.backend import plant_plan
    from vmdsl.sim.plant import Plant
    from vmdsl.simulate import log_groups

    plant = Plant(scene, seed=0)
    ctx = mech.new_context(log["q"][0].copy())
    out = RunLog(log_groups(mech, True), capacity=len(log))
    sl, nq, data = out.slices, mech.profile.nq, plant.data
    sources, pieces = plant_plan(plant, sl)
    pieces = [p for p in pieces if contact or p[0] != 3]  # 3: the contact sensor
    fill = row_gather(sl["t"].start, (sources, pieces), mechanism_plan(mech, ctx, sl)).run
    applied = row_gather(sl["t"].start, ([data.ctrl], [(0, 0, sl["tau"].start, nq)])).run
    table = out.data
    a = time.perf_counter()
    for k in range(len(log)):
        fill(table, k, 0.0)
        applied(table, k, 0.0)
    return time.perf_counter() - a


def robot_loop_wall(mech, scene, duration: float) -> float:
    """Wall time [s] of the robot run loop driving the MuJoCo plant (its loop alone: from the
    first tick's start to the last one's end, ``loop/wall`` of the log)."""
    from vmdsl.hardware.loop import run
    from vmdsl.runlog import RunLog
    from vmdsl.sim.backend import MujocoBackend
    from vmdsl.sim.model import model_spec
    from vmdsl.sim.plant import Plant
    from vmdsl.sim.startpose import start_pose

    spec = model_spec(scene)
    with tempfile.TemporaryDirectory() as tmp:
        backend = MujocoBackend(Plant(spec, seed=0), start_pose(spec))
        result = run(mech, backend, duration, tmp, energy_bound=1e9, max_deadline_misses=backend.max_deadline_misses)
        log = RunLog.load(Path(tmp) / "timeseries.parquet")
    assert result.status == "completed", result.summary()
    return float(log["loop/wall"][-1] + log["loop/compute"][-1])


def replay_mj_step(scene, log, contact: bool = True) -> float:
    """Wall time [s] of MuJoCo's own step over the logged commands, with or without the
    blade-board contact sensor in the model (its evaluation every physics step)."""
    import mujoco

    from vmdsl.sim.mjcf import build_spec
    from vmdsl.sim.model import model_spec

    spec = build_spec(model_spec(scene))
    if not contact:
        spec.delete(spec.sensor("blade_board"))
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:] = log["q"][0]
    mujoco.mj_forward(model, data)
    cmds = log["tau"].copy()
    a = time.perf_counter()
    for k in range(len(cmds) - 1):
        data.ctrl[:] = cmds[k]
        mujoco.mj_step(model, data)
    return time.perf_counter() - a


def cpu_per_tick(duration: float, scene_name: str) -> tuple[float, float]:
    """CPU time [us] per tick of one simulate() of the rock chop (record off, nothing written),
    and the wall time [us] per tick of its loop alone (``SimResult.wall``), with the vmdsl first
    on sys.path (this tree, or the one ``--tree`` put there)."""
    import vmdsl
    from vmdsl.sim.scene import load_scene
    from vmdsl.simulate import simulate

    scene = load_scene(scene_name)
    mech = vmdsl.compile(Path(vmdsl.__file__).parent.parent / "mechanisms" / "rock_chop.vm",
                         overrides=[f"x0={scene.slice_x0!r} m"])
    a = time.thread_time()
    result = simulate(mech, scene, duration, seed=0, record=False)
    cpu = time.thread_time() - a
    assert result.status in ("completed", "no_cycles"), result.message  # run to the end (a short one cuts no cycle)
    return cpu / len(result.log) * 1e6, result.wall / len(result.log) * 1e6


def against(other: Path, pairs: int, duration: float, scene_name: str) -> None:
    """The A/B of :func:`cpu_per_tick`: this tree against ``other``, interleaved pairs."""
    trees = {"this": ROOT, "other": other.resolve()}

    def one(tree: Path) -> tuple[float, float]:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--tree", str(tree), "--child",
               "--duration", str(duration), "--scene", scene_name]
        env = {**os.environ, "PYTHONPATH": str(tree)}
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
        cpu, wall = out.split()[-2:]
        return float(cpu), float(wall)

    times: dict[str, list[tuple[float, float]]] = {"this": [], "other": []}
    for i in range(pairs):
        for name in (("this", "other") if i % 2 == 0 else ("other", "this")):
            times[name].append(one(trees[name]))
        print(f"pair {i + 1}: CPU this {times['this'][-1][0]:.2f} us/tick, other {times['other'][-1][0]:.2f} us/tick; "
              f"loop wall this {times['this'][-1][1]:.2f}, other {times['other'][-1][1]:.2f}", flush=True)
    for j, what in enumerate(("CPU per tick of simulate()", "wall per tick of its loop alone")):
        this = statistics.median(p[j] for p in times["this"])
        base = statistics.median(p[j] for p in times["other"])
        print(f"{what} ({scene_name}, {duration:g} s, record off): this tree {this:.2f} us, {trees['other']} "
              f"{base:.2f} us (medians of {pairs} interleaved pairs): ratio {this / base:.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scene", default="rock_chop")
    ap.add_argument("--against", type=Path, help="another checkout: the A/B of the CPU per tick only")
    ap.add_argument("--pairs", type=int, default=7, help="interleaved pairs of the A/B")
    ap.add_argument("--tree", type=Path, help="the checkout whose vmdsl a --child run imports")
    ap.add_argument("--child", action="store_true", help="one simulate() only: its CPU and loop wall per tick [us]")
    args = ap.parse_args()
    if args.child:
        print("%.4f %.4f" % cpu_per_tick(args.duration, args.scene))
        return
    if args.against is not None:
        against(args.against, args.pairs, args.duration, args.scene)
        return

    import vmdsl
    from vmdsl.outputs import cycles_for_recording, layout_of
    from vmdsl.sim.scene import load_scene
    from vmdsl.simulate import simulate

    scene = load_scene(args.scene)
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", overrides=[f"x0={scene.slice_x0!r} m"])
    runs, cpu = [], []
    for _ in range(args.repeat):
        a = time.thread_time()
        runs.append(simulate(mech, scene, args.duration, seed=0, loop="python"))
        cpu.append(time.thread_time() - a)
    ticks = len(runs[0].log)
    rtf = statistics.median(r.realtime_factor for r in runs)
    wall = statistics.median(r.wall for r in runs)
    print(f"rock chop, scene {scene.name}, {args.duration:g} s simulated, {ticks} ticks, "
          f"{runs[0].metrics.n_cycles if runs[0].metrics else 0} cycles, status {runs[0].status}")
    print(f"real-time factor (controller + physics, time series in memory): {rtf:.1f}x "
          f"(median of {args.repeat}, loop wall {wall:.2f} s = {wall / ticks * 1e6:.1f} us/tick)")
    print(f"CPU time of simulate() (plant, loop, kinematics, metrics): {statistics.median(cpu) / ticks * 1e6:.1f} "
          f"us/tick (median of {args.repeat})")

    # the same loop called directly (vmdsl run --backend mujoco), interleaved with simulate
    c_runs = [simulate(mech, scene, args.duration, seed=0, loop="c") for _ in range(args.repeat)]
    c_wall = statistics.median(r.wall for r in c_runs)
    print(f"the C loop (vmdsl simulate's default, --loop c; its row groups written by another thread): "
          f"{statistics.median(r.realtime_factor for r in c_runs):.1f}x real time ({c_wall / ticks * 1e6:.1f} us/tick, "
          f"{wall / c_wall:.2f}x the Python loop's speed)")
    pairs = [(simulate(mech, scene, args.duration, seed=0, loop="python").wall, robot_loop_wall(mech, scene, args.duration))
             for _ in range(args.repeat)]
    sim_wall, loop_wall = (statistics.median(p[i] for p in pairs) for i in (0, 1))
    print(f"the run loop called directly (vmdsl.hardware.loop.run, MuJoCo backend): {loop_wall / ticks * 1e6:.1f} "
          f"us/tick against {sim_wall / ticks * 1e6:.1f} through simulate (ratio {loop_wall / sim_wall:.3f}, "
          f"medians of {args.repeat})")

    # the shares: replay the first run's inputs through each part alone
    split = {name: statistics.median(f(mech, scene, runs[0].log) for _ in range(args.repeat)) / ticks * 1e6
             for name, f in (("controller", replay_controller), ("physics", replay_physics),
                             ("logging", replay_logging))}
    total = sum(split.values())
    print(f"{'each part alone [us/tick]':<28} {'median':>8} {'share':>7}")
    for key, value in split.items():
        print(f"  {key:<26} {value:8.2f} {value / total:7.1%}")
    print(f"after the loop: wrist/knife kinematics {statistics.median(r.timing['post'] for r in runs) / ticks * 1e6:.2f}"
          f" us/tick (not in the real-time factor)")

    # the contact columns' cost: the row gather and MuJoCo's contact sensor, with and without
    log = runs[0].log
    rows = []
    for label, f in (("row gather", lambda c: replay_logging(mech, scene, log, c)),
                     ("mj_step (contact sensor)", lambda c: replay_mj_step(scene, log, c))):
        pairs = [(f(False), f(True)) for _ in range(args.repeat)]  # interleaved: the same load
        without = statistics.median(p[0] for p in pairs) / ticks * 1e6
        with_c = statistics.median(p[1] for p in pairs) / ticks * 1e6
        rows.append((label, without, with_c))
    print(f"{'contact columns [us/tick]':<28} {'without':>8} {'with':>8} {'ratio':>7}")
    for label, without, with_c in rows:
        print(f"  {label:<26} {without:8.2f} {with_c:8.2f} {with_c / without:7.3f}")

    try:
        from vmdsl.record import write_recording
        from vmdsl.sim.model import model_spec
    except ImportError as exc:  # pragma: no cover - the recorder is part of the package
        print(f"recording: not available ({exc})")
        return
    times = []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            a = time.perf_counter()
            write_recording(Path(tmp) / "run.rrd", runs[0].log, layout_of(mech), mech.profile.name,
                            shapes=model_spec(scene).shapes(), cycles=cycles_for_recording(runs[0].metrics))
            times.append(time.perf_counter() - a)
    rec = statistics.median(times)
    print(f"recording: written in {rec:.2f} s = {rec / wall:.1%} of the simulation's wall time "
          f"(limit 25%)")


if __name__ == "__main__":
    main()
