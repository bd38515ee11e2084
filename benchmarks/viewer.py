"""What the rerun viewer's first frame of a vmdsl recording costs with software rendering, and
what dominates it: the robot's meshes, the number of entities and time series, or the renderer.

    PYTHONPATH=. python benchmarks/viewer.py RUN_DIR [--repeat 3] [--json out.json]

RUN_DIR: a `vmdsl simulate` run folder of the rock chop (its timeseries.parquet is recorded
again). Each variant is written as its own recording, then the viewer that rerun-sdk ships
renders it headless (``xvfb-run rerun --renderer vulkan --screenshot-to``, Mesa's software
Vulkan: what a machine without a GPU has; the browser's WebGL on software rendering is the same
kind of work). The time to the screenshot (load, first layout, first frame) is reported as the
median of ``--repeat`` runs, with the recording's size:

- ``visual``: what `vmdsl simulate` writes (the URDF's visual meshes, simplified);
- ``collision``: the URDF's collision meshes instead;
- ``no meshes``: the robot drawn as its joint frames only;
- ``3D only``: the default recording, opened with a blueprint of its 3D view alone (no plots);
- ``no time series``: the 3D entities without any scalar plot data.

Needs xvfb-run and mesa-vulkan-drivers (apt). The machine's load changes every number: compare
the variants within one run.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def write_variant(run: Path, out: Path, *, meshes: str = "visual", scalars: bool = True) -> Path:
    """The run's recording as `vmdsl simulate` writes it, with these meshes (and without the
    time series columns when not ``scalars``)."""
    import vmdsl
    from vmdsl.analysis import section_angle
    from vmdsl.outputs import cycles_for_recording, layout_of
    from vmdsl.record import write_recording
    from vmdsl.runlog import RunLog
    from vmdsl.sim.model import model_spec
    from vmdsl.sim.scene import load_scene
    from vmdsl.summary import Run, cutting_metrics_of

    info = Run.load(run)
    log = RunLog.load(run / "timeseries.parquet")
    scene = load_scene(log.meta.get("scene") or "rock_chop")
    mech = vmdsl.compile(info.info["mechanism"], overrides=log.meta.get("set") or None,
                         params=log.meta.get("params"))
    if not scalars:  # keep what the 3D view draws: time, joints, points, the mode
        keep = {"t", "q", "mode"} | {g for g in log.groups if g.startswith("point/")}
        log = _only(log, keep)
    write_recording(out, log, layout_of(mech), mech.profile, shapes=model_spec(scene).shapes(),
                    cycles=cycles_for_recording(cutting_metrics_of(info)) if scalars else None,
                    robot_meshes=meshes, hidden_links=model_spec(scene).replaced_links,
                    poincare_angle=section_angle(log) if scalars else None)
    return out


def _only(log, keep):
    from vmdsl.runlog import RunLog

    groups = {g: w for g, w in log.groups.items() if g in keep}
    small = RunLog(groups, capacity=len(log), meta=log.meta, events=log.events)
    for g in groups:
        small.data[: len(log), small.slices[g]] = log.data[: len(log), log.slices[g]]
    small.n = len(log)
    return small


def three_d_blueprint(out: Path) -> Path:
    """A blueprint of the 3D view alone, for the application id vmdsl records with."""
    import rerun.blueprint as rrb

    rrb.Blueprint(rrb.Spatial3DView(origin="/", name="3D"), collapse_panels=True).save("vmdsl", str(out))
    return out


def screenshot_time(rrd: Path, extra: list[str], shot: Path, timeout: float = 600.0) -> float:
    """Seconds from starting the viewer to its screenshot of ``rrd`` (plus ``extra`` files)."""
    from vmdsl.record.replay import rerun_binary

    cmd = ["xvfb-run", "-a", "-s", "-screen 0 3000x1800x24", rerun_binary(), "--renderer", "vulkan",
           "--screenshot-to", str(shot), "--window-size", "1400x800", str(rrd), *extra]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    took = time.perf_counter() - t0
    if res.returncode != 0 or not shot.is_file():
        raise RuntimeError(f"screenshot failed ({res.returncode}): {res.stderr[-800:]}")
    return took


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a rock chop run folder")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    if shutil.which("xvfb-run") is None:
        print("needs xvfb-run (apt-get install xvfb mesa-vulkan-drivers)", file=sys.stderr)
        return 2
    work = Path(tempfile.mkdtemp(prefix="vmdsl-viewer-"))
    variants = {
        "visual": (write_variant(args.run, work / "visual.rrd"), []),
        "collision": (write_variant(args.run, work / "collision.rrd", meshes="collision"), []),
        "no meshes": (write_variant(args.run, work / "none.rrd", meshes="none"), []),
        "3D only": (work / "visual.rrd", [str(three_d_blueprint(work / "3d.rbl"))]),
        "no time series": (write_variant(args.run, work / "no_scalars.rrd", scalars=False), []),
    }
    rows = {}
    for name, (rrd, extra) in variants.items():
        times = [screenshot_time(rrd, extra, work / f"{name.replace(' ', '_')}-{i}.png") for i in range(args.repeat)]
        rows[name] = {"seconds_median": statistics.median(times), "seconds": times,
                      "megabytes": rrd.stat().st_size / 1e6}
        print(f"{name:<16} {rows[name]['seconds_median']:6.1f} s to the first frame "
              f"(runs: {', '.join(f'{t:.1f}' for t in times)}), {rows[name]['megabytes']:.1f} MB", flush=True)
    base = rows["visual"]["seconds_median"]
    for name, row in rows.items():
        print(f"  {name:<16} {row['seconds_median'] / base:5.2f} x the default")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    print(f"screenshots in {work}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
