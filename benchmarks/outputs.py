"""What a run's output costs as the run grows: the peak memory (RSS) of `vmdsl simulate
rock_chop.vm --no-record` for a short and a long duration and their ratio, the size of
timeseries.parquet per simulated second at each --log level, and the command's wall time.

    PYTHONPATH=. python benchmarks/outputs.py [--short 20] [--long 600] [--levels default,full]
                                             [--against DIR]

Each run is a new process; its peak RSS is the kernel's (``wait4``). ``--against DIR`` runs
another checkout (e.g. ``git archive main | tar -x -C DIR``, kernel built) at the short
duration too, for a before/after ratio in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run(root: Path, duration: float, level: str | None, out: Path) -> dict:
    """One `vmdsl simulate` of rock_chop.vm: peak RSS [B], wall [s], timeseries.parquet [B], the
    last logged time [s] and the run's status (a long rock chop may stop early, e.g. by the
    arm's reflex: the log is allocated for the whole duration all the same)."""
    cmd = [sys.executable, "-m", "vmdsl", "simulate", "mechanisms/rock_chop.vm", "--duration", str(duration),
           "--no-record", "--out", str(out), "--force"] + (["--log", level] if level else [])
    env = dict(os.environ, PYTHONPATH=str(root))
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    err = proc.stderr.read().decode()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode in range(1, 10):  # an error before or instead of the run; a run's outcome is fine
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{err}")
    info = json.loads((out / "metrics.json").read_text())
    return {"rss": usage.ru_maxrss * 1024, "wall": wall, "parquet": (out / "timeseries.parquet").stat().st_size,
            "t_end": info["t_end"], "status": info["status"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", type=float, default=20.0, help="the short run [s]")
    ap.add_argument("--long", type=float, default=600.0, help="the long run [s]")
    ap.add_argument("--levels", default="default,elements,full", help="--log levels to size at the short duration")
    ap.add_argument("--against", type=Path, help="another checkout, run at the short duration")
    args = ap.parse_args()
    levels = args.levels.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        sized = {level: run(ROOT, args.short, level, out) for level in levels}
        before = run(args.against.resolve(), args.short, None, out) if args.against else None
        long = run(ROOT, args.long, "default", out)
    short = sized.get("default") or next(iter(sized.values()))
    print(f"vmdsl simulate rock_chop.vm --no-record (new processes)")
    for level, r in sized.items():
        print(f"  {args.short:g} s, --log {level:<8}: peak RSS {r['rss'] / 1e6:6.0f} MB, wall {r['wall']:5.2f} s, "
              f"timeseries.parquet {r['parquet'] / 1e6:6.2f} MB = {r['parquet'] / 1e6 / r['t_end']:.3f} MB per "
              f"simulated second ({r['status']} at {r['t_end']:g} s)")
    if before:
        print(f"  {args.short:g} s, {args.against}: peak RSS {before['rss'] / 1e6:6.0f} MB, wall {before['wall']:5.2f} s, "
              f"timeseries.parquet {before['parquet'] / 1e6 / before['t_end']:.3f} MB per simulated second; "
              f"ratios (this / that): RSS {short['rss'] / before['rss']:.2f}, wall {short['wall'] / before['wall']:.2f}, "
              f"parquet {short['parquet'] / before['parquet']:.2f}")
    print(f"  {args.long:g} s, --log default : peak RSS {long['rss'] / 1e6:6.0f} MB, wall {long['wall']:5.2f} s, "
          f"timeseries.parquet {long['parquet'] / 1e6 / long['t_end']:.3f} MB per simulated second "
          f"({long['status']} at {long['t_end']:g} s)")
    print(f"peak RSS {args.long:g} s / {args.short:g} s: {long['rss'] / short['rss']:.2f} "
          f"(+{(long['rss'] - short['rss']) / 1e6 / (args.long - args.short):.2f} MB per simulated second)")


if __name__ == "__main__":
    main()
