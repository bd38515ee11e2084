"""Spontaneous stops of `vmdsl run` against franky-sim, and the gaps between robot states.

Runs the README's hardware command ``--runs`` times against one franky-sim server started as
the README shows (``python -m vmdsl.hardware.simserver --hostname ADDR``), optionally with
``--busy N`` CPU-bound shell loops competing for the cores, and reports

- the outcome of every run (stop reason, exit code, message of a stop);
- the wall-clock gap between consecutive robot states as the loop saw them (``loop/period``)
  over all runs: median, p99, p99.9, max, and how many exceeded 20 / 40 / 100 ms;
- how many ticks skipped robot cycles (robot clock advanced > 1.5 ms: *our* process was late)
  versus ticks that came late with no cycle skipped (the *server* was late).

    PYTHONPATH=. python benchmarks/hardware_soak.py [--runs 20] [--busy 2] [--duration 10s]
        [-- extra vmdsl run options, e.g. --state-timeout 20ms]
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vmdsl.hardware.simserver import READY, free_loopback_address
from vmdsl.runlog import RunLog

ROOT = Path(__file__).resolve().parent.parent
THRESHOLDS = (0.02, 0.04, 0.1)  # [s] gaps counted in the report


def start_server(hostname: str, log_path: Path) -> subprocess.Popen:
    """``python -m vmdsl.hardware.simserver --hostname ADDR &`` as in the README, ready."""
    log = open(log_path, "w")
    proc = subprocess.Popen([sys.executable, "-m", "vmdsl.hardware.simserver", "--hostname", hostname],
                            stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True)
    deadline = time.monotonic() + 60
    while READY not in log_path.read_text(errors="replace"):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"franky-sim did not start: {log_path.read_text()[-500:]}")
        time.sleep(0.05)
    return proc


def start_busy_loops(n: int) -> list[subprocess.Popen]:
    """``for i in 1..n; do (while :; do :; done) & done``: n shells spinning on a core each."""
    return [subprocess.Popen(["sh", "-c", "while :; do :; done"], start_new_session=True) for _ in range(n)]


def stop_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def run_once(hostname: str, duration: str, out: Path, extra: list[str]) -> tuple[int, str]:
    cmd = [sys.executable, "-m", "vmdsl", "run", "mechanisms/reach.vm", "--robot-ip", hostname,
           "--realtime", "ignore", "--duration", duration, "--no-record", "--out", str(out), *extra]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    outcome = next((ln for ln in r.stderr.splitlines() if ln.startswith("run ")), r.stderr.strip()[-300:])
    return r.returncode, outcome


def ticks_of(out: Path) -> dict:
    """The timing of one run's completed ticks: wall-clock gaps between them [s] and the
    robot time between them [s], and when each tick started [s]."""
    log = RunLog.load(out / "timeseries.parquet")
    done = np.isfinite(log["tau"]).all(axis=1)
    gap = log["loop/period"][done]
    robot_dt = np.diff(log["t"][done], prepend=np.nan)
    wall = log["loop/wall"][done]
    compute = log["loop/compute"][done]
    ok = np.isfinite(gap) & np.isfinite(robot_dt)
    return {"gap": gap[ok], "robot_dt": robot_dt[ok], "wall": wall[ok], "compute": compute[ok]}


def worst_miss_window(ticks: dict, window: float = 1.0) -> int:
    """Most deadline misses (a skipped robot cycle or compute > 1 ms) within ``window`` [s]."""
    miss_t = ticks["wall"][(ticks["robot_dt"] > 0.0015) | (ticks["compute"] > 0.001)]
    if miss_t.size == 0:
        return 0
    return int((np.searchsorted(miss_t, miss_t + window, side="right") - np.arange(miss_t.size)).max())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--busy", type=int, default=2, help="CPU-bound shell loops running meanwhile")
    parser.add_argument("--duration", default="10s")
    parser.add_argument("extra", nargs="*", help="more `vmdsl run` options (after --)")
    args = parser.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="vmdsl-soak-"))
    hostname = free_loopback_address()
    server = start_server(hostname, work / "server.log")
    busy = start_busy_loops(args.busy)
    reasons: collections.Counter = collections.Counter()
    runs: list[dict] = []
    try:
        print(f"franky-sim on {hostname}; {args.busy} busy loops; {args.runs} runs of {args.duration}"
              f"{' with ' + ' '.join(args.extra) if args.extra else ''}; load {os.getloadavg()[0]:.1f}")
        for i in range(args.runs):
            out = work / f"run{i:02d}"
            code, outcome = run_once(hostname, args.duration, out, args.extra)
            match = re.match(r"run \w+: (\w+):", outcome)
            reasons[match.group(1) if match else f"exit {code}"] += 1
            line = f"  {i + 1:2d}: exit {code:3d}  {outcome[:150]}"
            if (out / "timeseries.parquet").exists():
                ticks = ticks_of(out)
                runs.append(ticks)
                if ticks["gap"].size:
                    k = int(np.argmax(ticks["gap"]))
                    line += (f"\n      max gap {1e3 * ticks['gap'][k]:.1f} ms (robot time "
                             f"{1e3 * ticks['robot_dt'][k]:.0f} ms), most misses in 1 s: {worst_miss_window(ticks)}")
            print(line, flush=True)
    finally:
        for proc in busy:
            stop_group(proc)
        stop_group(server)
    g = np.concatenate([r["gap"] for r in runs]) if runs else np.zeros(0)
    robot_dt = np.concatenate([r["robot_dt"] for r in runs]) if runs else np.zeros(0)
    skipped = int((robot_dt > 0.0015).sum())
    late = int(((g > 0.0015) & (robot_dt <= 0.0015)).sum())
    print(f"outcomes: {dict(reasons)}; load at the end {os.getloadavg()[0]:.1f}")
    if g.size:
        ms = 1e3
        print(f"state gaps over {g.size} ticks: median {ms * np.median(g):.3f} ms  p99 "
              f"{ms * np.percentile(g, 99):.3f} ms  p99.9 {ms * np.percentile(g, 99.9):.2f} ms  max "
              f"{ms * g.max():.1f} ms")
        print("  gaps above " + ", ".join(f"{ms * th:.0f} ms: {int((g > th).sum())}" for th in THRESHOLDS))
        print(f"  ticks that skipped robot cycles (our process late): {skipped}; late states with no "
              f"cycle skipped (the server late): {late}")
        slow = g > 0.02
        print(f"  of the {int(slow.sum())} gaps above 20 ms, {int((slow & (robot_dt <= 0.0015)).sum())} "
              "skipped no robot cycle (the server stalled)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
