"""Cost of recording a run: write time of a 20 s rock-chop recording as a fraction of the
simulation it records (the loop of a real 20 s rock chop, ``vmdsl.simulate`` without output,
measured in the same run: ``SimResult.wall``, median of up to 3 runs), and the live stream's
cost per tick.

    PYTHONPATH=. python benchmarks/record.py [--repeat 5] [--json out.json] [--command]
    PYTHONPATH=. python benchmarks/record.py --write-example rock_chop.rrd   # just write it

Two runs are recorded. The synthetic rock chop of tests/test_record.py (14 points, 15
elements, 7 joints, ~45 events, ~21 cycles, a log in memory) in several configurations;
robot meshes are timed cold (empty mesh cache: the URDF's meshes are parsed and simplified)
and warm (cache filled, the normal case). And the recording ``vmdsl simulate
mechanisms/rock_chop.vm`` writes (issue 16: at most 10% of a 1.0 s command, 0.1 s): in each
of ``--repeat`` new processes, a real 20 s rock chop streamed into a run folder as the command
streams it (its rows read back from the parts), then ``import rerun`` timed, then the first
``write_recording`` of the process with rerun already imported (what the command pays once
the import is off its critical path) and the median of three more (warm in-process caches).
``--command`` also times ``write_recording`` inside the command (``vmdsl.cli.main`` in a new
process, rerun imported before the run) and the whole command with and without
``--no-record`` (medians of ``--repeat``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

SIM_SECONDS = 20.0
BUDGET = 0.25  # recording may slow a simulation by at most this fraction


def timed(fn, repeat: int) -> tuple[float, float]:
    """Median wall and CPU time (all threads) of ``fn`` over ``repeat`` calls [s]."""
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def simulation_loop(seconds: float, repeat: int) -> float:
    """Median wall time [s] of the simulation loop of ``repeat`` rock chop runs of ``seconds``
    (mechanisms/rock_chop.vm in its scene, no output files: the loop alone, SimResult.wall)."""
    import vmdsl
    from vmdsl.sim.scene import load_scene
    from vmdsl.simulate import simulate

    scene = load_scene("rock_chop")
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", overrides=[f"x0={scene.slice_x0!r} m"])
    return statistics.median(simulate(mech, scene, seconds, record=False).wall for _ in range(repeat))


COMMAND_BUDGET = 1.0  # issue 16: the whole `vmdsl simulate` command [s]
RECORDING_SHARE = 0.10  # ... of which the recording at most this fraction


def command_recording(folder: Path) -> dict:
    """One new process's numbers for the recording the command writes (run in a child by
    :func:`real_recordings`): the run streamed into ``folder`` as `vmdsl simulate` streams it,
    its loop [s], ``import rerun`` [s], the process's first recording [s] and the median of
    three more [s], the file's size [MB]."""
    import vmdsl
    from vmdsl.outputs import cycles_for_recording, layout_of
    from vmdsl.sim.model import model_spec
    from vmdsl.sim.scene import load_scene
    from vmdsl.simulate import simulate

    scene = load_scene("rock_chop")
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", overrides=[f"x0={scene.slice_x0!r} m"])
    result = simulate(mech, scene, SIM_SECONDS, out_dir=folder / "run", record=False)
    spec = model_spec(scene)
    t0 = time.perf_counter()
    import rerun  # noqa: F401  (what the command imports beside the run)
    import rerun.blueprint  # noqa: F401

    t_import = time.perf_counter() - t0
    from vmdsl.record import write_recording

    out = folder / "recording.rrd"

    def record() -> float:
        t1 = time.perf_counter()
        write_recording(out, result.log, layout_of(mech), mech.profile, shapes=spec.shapes(),
                        cycles=cycles_for_recording(result.metrics), hidden_links=spec.replaced_links,
                        poincare_angle=result.section)
        return time.perf_counter() - t1

    first = record()
    warm = statistics.median(record() for _ in range(3))
    return {"loop": result.wall, "import": t_import, "first": first, "warm": warm,
            "size_MB": out.stat().st_size / 1e6, "rows": len(result.log)}


def real_recordings(repeat: int, tmp: Path) -> dict:
    """Medians over ``repeat`` new processes of :func:`command_recording`'s numbers."""
    import subprocess

    runs = []
    for k in range(repeat):
        folder = tmp / f"real{k}"
        folder.mkdir()
        res = subprocess.run([sys.executable, __file__, "--child-real", str(folder)],
                             capture_output=True, text=True, env=dict(os.environ), check=True)
        runs.append(json.loads(res.stdout.splitlines()[-1]))
    return {key: statistics.median(r[key] for r in runs) for key in runs[0]} | {"runs": runs}


def recording_in_the_command(folder: Path) -> dict:
    """One new process's ``vmdsl simulate mechanisms/rock_chop.vm`` (``vmdsl.cli.main``, run in
    a child by :func:`in_command`) with rerun imported before the run (as a background import
    would leave it): the import [s], ``write_recording`` in it [s] (wall and CPU), the garbage
    collector's time during the recording and during the whole command [s]."""
    import contextlib
    import gc
    import io

    spent = {"gc": 0.0, "since": 0.0}

    def on_gc(phase, _info):
        if phase == "start":
            spent["since"] = time.perf_counter()
        else:
            spent["gc"] += time.perf_counter() - spent["since"]

    gc.callbacks.append(on_gc)
    t0 = time.perf_counter()
    import rerun  # noqa: F401
    import rerun.blueprint  # noqa: F401

    out = {"import": time.perf_counter() - t0}
    import vmdsl.record
    from vmdsl.cli import main as cli

    write = vmdsl.record.write_recording

    def timed(*args, **kwargs):  # what vmdsl.outputs calls
        gc0, c0, t1 = spent["gc"], time.process_time(), time.perf_counter()
        try:
            return write(*args, **kwargs)
        finally:
            out.update(recording=time.perf_counter() - t1, cpu=time.process_time() - c0,
                       gc_during=spent["gc"] - gc0)

    vmdsl.record.write_recording = timed
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            cli(["simulate", str(ROOT / "mechanisms" / "rock_chop.vm"), "--out", str(folder), "--force"])
        except SystemExit:
            pass
    out["gc_command"] = spent["gc"]
    return out


def in_command(repeat: int, tmp: Path) -> dict:
    """Medians over ``repeat`` new processes of :func:`recording_in_the_command`."""
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    runs = []
    for k in range(repeat):
        res = subprocess.run([sys.executable, __file__, "--child-command", str(tmp / f"cmd{k}")],
                             capture_output=True, text=True, env=env, check=True)
        runs.append(json.loads(res.stdout.splitlines()[-1]))
    return {key: statistics.median(r[key] for r in runs) for key in runs[0]}


def command_times(repeat: int, tmp: Path) -> dict:
    """Median wall time [s] of ``vmdsl simulate mechanisms/rock_chop.vm`` (20 s) with and
    without ``--no-record``, alternating, over ``repeat`` runs each (pyc files written, as a
    user's install has them)."""
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    base = [sys.executable, "-m", "vmdsl", "simulate", str(ROOT / "mechanisms" / "rock_chop.vm"),
            "--out", str(tmp / "cmd"), "--force"]
    walls: dict[str, list[float]] = {"with recording": [], "--no-record": []}
    for _ in range(repeat):
        for name, extra in (("with recording", []), ("--no-record", ["--no-record"])):
            t0 = time.perf_counter()
            subprocess.run(base + extra, capture_output=True, env=env, check=True, cwd=ROOT)
            walls[name].append(time.perf_counter() - t0)
    return {name: statistics.median(w) for name, w in walls.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", help="also write the numbers to this file")
    parser.add_argument("--write-example", metavar="RRD",
                        help="only write the synthetic 20 s recording to RRD and exit")
    parser.add_argument("--command", action="store_true",
                        help="also time the whole `vmdsl simulate` command with and without recording")
    parser.add_argument("--child-real", metavar="DIR", help=argparse.SUPPRESS)
    parser.add_argument("--child-command", metavar="DIR", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child_real:
        print(json.dumps(command_recording(Path(args.child_real))))
        return 0
    if args.child_command:
        print(json.dumps(recording_in_the_command(Path(args.child_command))))
        return 0
    if args.write_example:
        from test_record import rock_chop_cycles, rock_chop_layout, rock_chop_log, rock_chop_shapes

        from vmdsl.record import write_recording

        log = rock_chop_log(SIM_SECONDS)
        print(write_recording(args.write_example, log, rock_chop_layout(), "fr3",
                              rock_chop_shapes(log), cycles=rock_chop_cycles(log)))
        return 0

    tmp = Path(tempfile.mkdtemp(prefix="vmdsl-bench-"))
    os.environ["VMDSL_CACHE_DIR"] = str(tmp / "cache")

    from test_record import rock_chop_cycles, rock_chop_layout, rock_chop_log, rock_chop_shapes

    from vmdsl.record import LiveStream, write_recording

    log = rock_chop_log(SIM_SECONDS)
    layout = rock_chop_layout()
    cycles = rock_chop_cycles(log)
    shapes = rock_chop_shapes(log)
    sim = simulation_loop(SIM_SECONDS, max(1, min(args.repeat, 3)))
    out = tmp / "bench.rrd"
    results: dict[str, dict] = {}

    def record(**kw):
        return lambda: write_recording(out, log, layout, "fr3", shapes, cycles=cycles, **kw)

    wall, cpu = timed(record(), 1)
    results["cold mesh cache (first run on a machine)"] = {"wall": wall, "cpu": cpu}
    configs = {
        "default (3D 100 Hz, series 250 Hz)": {},
        "series at every tick (1 kHz)": {"scalar_rate": None},
        "3D 30 Hz, series 100 Hz": {"decimate_3d": 30.0, "scalar_rate": 100.0},
        "default without robot meshes": {"robot_meshes": "none"},
    }
    for name, kw in configs.items():
        wall, cpu = timed(record(**kw), args.repeat)
        results[name] = {"wall": wall, "cpu": cpu, "size_MB": out.stat().st_size / 1e6}

    # The first recording in a fresh process (mesh cache on disk), and `import rerun` itself.
    probe = (
        "import sys, time; sys.path[:0] = [%r, %r]; t0 = time.perf_counter(); import rerun, "
        "rerun.blueprint; t1 = time.perf_counter(); from test_record import *; "
        "log = rock_chop_log(%r); sh = rock_chop_shapes(log); c = rock_chop_cycles(log); "
        "t2 = time.perf_counter(); write_recording(%r, log, rock_chop_layout(), 'fr3', sh, "
        "cycles=c); print(t1 - t0, time.perf_counter() - t2)"
    ) % (str(ROOT), str(ROOT / "tests"), SIM_SECONDS, str(out))
    import subprocess

    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         env=dict(os.environ), check=True)
    t_import, t_first = (float(v) for v in res.stdout.split()[-2:])
    results["first recording in a new process"] = {"wall": t_first, "cpu": float("nan")}
    results["import rerun (once per process)"] = {"wall": t_import, "cpu": float("nan")}

    rows = log.data[: len(log)]
    times = rows[:, 0].copy()
    for mode in ("process", "thread"):
        path = tmp / f"live_{mode}.rrd"
        stream = LiveStream(layout, log.groups, profile="fr3", shapes=shapes, save=path,
                            process=(mode == "process"))
        t0 = time.perf_counter()
        for i in range(len(rows)):
            stream.push(times[i], rows[i])
        push = time.perf_counter() - t0
        t1 = time.perf_counter()
        stream.close()
        results[f"live push ({mode})"] = {"per_tick_us": push / len(rows) * 1e6,
                                          "close": time.perf_counter() - t1}

    print(f"20 s run: {len(log)} ticks, {len(layout.points)} points, {len(layout.elements)} "
          f"elements; the simulation loop of a 20 s rock chop, measured: {sim:.2f} s "
          f"({sim / len(log) * 1e6:.1f} us/tick)")
    print(f"{'configuration':44s} {'wall [s]':>9s} {'cpu [s]':>8s} {'of sim':>7s} {'size':>8s}")
    for name, r in results.items():
        if "wall" in r:
            size = f"{r['size_MB']:.1f} MB" if "size_MB" in r else ""
            r["fraction"] = r["wall"] / sim
            print(f"{name:44s} {r['wall']:9.3f} {r['cpu']:8.3f} {r['fraction']:7.1%} {size:>8s}")
    for name, r in results.items():
        if "per_tick_us" in r:
            print(f"{name:44s} {r['per_tick_us']:6.2f} us/tick (close {r['close']:.2f} s)")
    default = results["default (3D 100 Hz, series 250 Hz)"]["fraction"]
    print(f"default recording costs {default:.1%} of the simulation (budget {BUDGET:.0%})")

    real = real_recordings(max(1, args.repeat), tmp)
    results["the command's recording"] = real
    budget = COMMAND_BUDGET * RECORDING_SHARE
    print(f"\nthe recording `vmdsl simulate mechanisms/rock_chop.vm` writes (a real 20 s run, "
          f"{real['rows']:.0f} rows read back from its parts, {real['size_MB']:.1f} MB), medians of "
          f"{args.repeat} new processes:")
    print(f"  loop of the run {real['loop']:.3f} s; import rerun {real['import']:.3f} s")
    print(f"  first recording, rerun imported {real['first']:.3f} s "
          f"({real['first'] / real['loop']:.1%} of the loop, {real['first'] / budget:.2f}x the "
          f"{budget:.2f} s budget); with the import {real['first'] + real['import']:.3f} s")
    print(f"  warm (later recordings in the process) {real['warm']:.3f} s")
    ok = real["first"] <= budget
    if args.command:
        inside = in_command(max(1, args.repeat), tmp)
        results["recording inside the command"] = inside
        print(f"  inside the command (rerun imported before the run): {inside['recording']:.3f} s "
              f"(CPU {inside['cpu']:.3f} s, of which the garbage collector {inside['gc_during']:.3f} s; "
              f"the collector over the whole command {inside['gc_command']:.3f} s)")
        cmd = command_times(max(1, args.repeat), tmp)
        results["command"] = cmd
        extra = cmd["with recording"] - cmd["--no-record"]
        print(f"  the command: {cmd['with recording']:.2f} s with the recording, "
              f"{cmd['--no-record']:.2f} s with --no-record: the recording adds {extra:.2f} s "
              f"({extra / cmd['with recording']:.1%} of the command)")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0 if default < BUDGET and ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
