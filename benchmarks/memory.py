"""Memory of `vmdsl simulate` against the simulated duration (issue 16): peak RSS of whole
commands (recording on) for runs of given durations, each in a fresh process, the ratio of the
longest to the shortest, the time series on disk per simulated second and the wall time
(medians of ``--repeat`` runs; not a timed test: the machine's load moves the times).

    PYTHONPATH=. python benchmarks/memory.py [--durations 20 120 600] [--repeat 3]
    PYTHONPATH=. python benchmarks/memory.py --python /work/main/.venv/bin/python --cwd /work/main  # another checkout

The runs disable the arm's collision reflex (``--scene-set reflex.enabled=False``): the rock
chop's peak force drifts up and trips it after ~150 s, and the memory of a run that stops
early says nothing about a long one. Peak RSS is the child's ``ru_maxrss`` (``os.wait4``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MECHANISM = "mechanisms/rock_chop.vm"
RATIO_LIMIT = 1.5  # peak RSS of the longest run over the shortest (issue 16's acceptance) [-]
DISK_LIMIT = 0.6  # timeseries.parquet per simulated second at the default level [MB/s]


def one_run(python: str, cwd: Path, seconds: float, out: Path, record: bool = True) -> dict:
    """Peak RSS [MB], wall time [s], exit code and file sizes of one `vmdsl simulate` run."""
    shutil.rmtree(out, ignore_errors=True)
    command = [python, "-m", "vmdsl", "simulate", MECHANISM, "--duration", f"{seconds:g}s",
               "--scene-set", "reflex.enabled=False", "--out", str(out), *([] if record else ["--no-record"])]
    env = dict(os.environ, PYTHONPATH=str(cwd), NO_COLOR="1")
    start = time.perf_counter()
    proc = subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    stderr = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    series = out / "timeseries.parquet"
    info = {}
    if (out / "metrics.json").is_file():
        info = json.loads((out / "metrics.json").read_text())
    return {"seconds": seconds, "peak_mb": usage.ru_maxrss / 1024, "wall": wall, "exit": proc.returncode,
            "t_end": info.get("t_end"), "status": info.get("status"),
            "parquet_mb": series.stat().st_size / 1e6 if series.is_file() else None,
            "recording_mb": (out / "recording.rrd").stat().st_size / 1e6 if (out / "recording.rrd").is_file() else None,
            "error": stderr.strip().splitlines()[-1] if proc.returncode not in (0,) and stderr.strip() else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[20.0, 120.0, 600.0], help="simulated [s]")
    ap.add_argument("--repeat", type=int, default=3, help="runs per duration (medians)")
    ap.add_argument("--python", default=sys.executable, help="the Python of the checkout to measure")
    ap.add_argument("--cwd", type=Path, default=ROOT, help="the checkout (its mechanisms/ and vmdsl/)")
    ap.add_argument("--no-record", action="store_true", help="without the rerun recording")
    ap.add_argument("--json", type=Path, help="write the runs here")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="vmdsl-memory-") as tmp:
        for seconds in args.durations:
            runs = [one_run(args.python, args.cwd, seconds, Path(tmp) / "run", not args.no_record)
                    for _ in range(args.repeat)]
            med = {k: statistics.median([r[k] for r in runs]) for k in ("peak_mb", "wall")}
            last = runs[-1]
            per_second = last["parquet_mb"] / seconds if last["parquet_mb"] else float("nan")
            rows.append({**last, **med, "parquet_mb_per_s": per_second, "peaks": [r["peak_mb"] for r in runs]})
            peaks = ", ".join(f"{r['peak_mb']:.0f}" for r in runs)
            print(f"{seconds:7.0f} s: peak RSS {med['peak_mb']:7.1f} MB (runs {peaks}), "
                  f"wall {med['wall']:6.2f} s, timeseries {per_second:.3f} MB/s, status {last['status']} "
                  f"at {last['t_end']} s" + (f", error: {last['error']}" if last["error"] else ""), flush=True)
    base = rows[0]["peak_mb"]
    for r in rows[1:]:
        print(f"peak RSS {r['seconds']:g} s / {rows[0]['seconds']:g} s: {r['peak_mb'] / base:.2f} "
              f"(limit {RATIO_LIMIT:g} for the longest)")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    ratio = rows[-1]["peak_mb"] / base
    disk_ok = all(r["parquet_mb_per_s"] <= DISK_LIMIT for r in rows if r["parquet_mb"])
    return 0 if ratio <= RATIO_LIMIT and disk_ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
