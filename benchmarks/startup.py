"""Start-up cost of the vmdsl commands: `vmdsl check`, the set-up of `vmdsl simulate` (a run of
one tick, so the command is its set-up, output and summary) with and without a robot, and what
the libraries they may load cost to import. Each a new process, as a user runs it; medians of
``--runs`` runs; which of the heavy libraries each command loaded.

    PYTHONPATH=. python benchmarks/startup.py [--runs 7] [--against DIR]
    PYTHONPATH=. python benchmarks/startup.py --phases [--runs 5] [--against DIR]

``--phases`` times the phases of the whole 20 s rock chop, recording on (`vmdsl simulate
mechanisms/rock_chop.vm`), each run a new process whose functions are wrapped with
``perf_counter`` stamps (:data:`PHASE_RUNNER`): python's start, the imports before the check,
the check (``vmdsl.cli._check_only``), the set-up from the check to the first tick (with the
progress bar's stages in it), the run, the analyses (``vmdsl.simulate._finish``), the files and
the summary, the interpreter's exit. The stamps of two processes compare: ``perf_counter`` is
the system's monotonic clock on Linux. Run it with ``env -u PYTHONDONTWRITEBYTECODE`` (a user's
install has its .pyc files; without them each run compiles vmdsl's modules again).

``--against DIR`` times another checkout the same way, each run of the two trees in turn, and
prints the ratios (``git archive main | tar -x -C DIR``; for the simulate rows its kernel must be
built: ``pip wheel --no-deps -w W DIR`` and unzip ``vmdsl/_kernel*.so`` from the wheel into
``DIR/vmdsl``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from test_startup import HEAVY, run_loading  # noqa: E402
FAILED = range(1, 8)  # the error exit codes of vmdsl.exitcodes (input, usage, internal, output, ...)


def commands(tmp: Path) -> dict[str, list[str]]:
    out = str(tmp / "run")
    return {
        "vmdsl check rock_chop.vm": ["check", "mechanisms/rock_chop.vm"],
        "vmdsl simulate switching_1dof.vm (1 tick, no record)": [
            "simulate", "mechanisms/switching_1dof.vm", "--duration", "0.001", "--no-record", "--out", out, "--force"],
        "vmdsl simulate rock_chop.vm (1 tick, no record)": [
            "simulate", "mechanisms/rock_chop.vm", "--duration", "0.001", "--no-record", "--out", out, "--force"],
        "vmdsl simulate rock_chop.vm (1 tick, recording)": [
            "simulate", "mechanisms/rock_chop.vm", "--duration", "0.001", "--out", out, "--force"],
    }


class Tree:
    """One checkout of vmdsl: its command and import timings [s]."""

    def __init__(self, root: Path, tmp: Path):
        self.root = root
        self.env = {"PYTHONPATH": str(root), "MPLBACKEND": "Agg"}
        self.has_kernel = any((root / "vmdsl").glob("_kernel*.so"))
        self.cmds = {k: v for k, v in commands(tmp).items() if self.has_kernel or "simulate" not in k}
        self.times: dict[str, list[float]] = {k: [] for k in self.cmds}
        self.cpu: dict[str, list[float]] = {k: [] for k in self.cmds}  # user + system [s]
        self.loaded: dict[str, str] = {}

    def run_once(self) -> None:
        for name, argv in self.cmds.items():
            start, cpu = time.perf_counter(), children_cpu()
            result, loaded = run_loading(argv, cwd=self.root, env=self.env)
            self.times[name].append(time.perf_counter() - start)
            self.cpu[name].append(children_cpu() - cpu)
            self.loaded[name] = " ".join(m for m in HEAVY if m in loaded)
            if result.returncode in FAILED or "Traceback" in result.stderr:  # a run's outcome (no_cycles: 33) is fine
                raise SystemExit(f"{self.root}: vmdsl {' '.join(argv)} failed:\n{result.stderr}")

    def median(self, name: str, cpu: bool = False) -> float | None:
        times = (self.cpu if cpu else self.times).get(name)
        return statistics.median(times) if times else None


def children_cpu() -> float:
    """User + system time of the waited-for child processes so far [s] (on a shared machine
    the CPU time a command needs is steadier than its wall time)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def import_times(runs: int) -> dict[str, float]:
    """Median time [s] of `python -c "import X"` minus that of `python -c "pass"`, per installed
    library."""
    times: dict[str, list[float]] = {m: [] for m in ("pass",) + HEAVY if m == "pass" or importlib.util.find_spec(m)}
    for _ in range(runs):
        for name in times:
            code = "pass" if name == "pass" else f"import {name}"
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], check=True, env=dict(os.environ, MPLBACKEND="Agg"))
            times[name].append(time.perf_counter() - start)
    base = statistics.median(times.pop("pass"))
    return {"python start-up": base} | {m: statistics.median(v) - base for m, v in times.items()}


# runs `vmdsl simulate ARGV` with perf_counter stamps at the phase boundaries, written as JSON to $PHASES_OUT
PHASE_RUNNER = r"""
import json, os, sys, time
def now():
    return time.perf_counter(), time.process_time()
stamps, stages = {"script": now()}, []
import vmdsl.cli as cli
import vmdsl.simulate as sim

def stamped(owner, name, before, after=None):
    inner = getattr(owner, name)
    def call(*args, **kwargs):
        stamps.setdefault(before, now())
        try:
            return inner(*args, **kwargs)
        finally:
            if after:
                stamps[after] = now()
    setattr(owner, name, call)

stamped(cli, "_check_only", "check", "checked")
stamped(sim, "_finish", "finish", "finished")
import vmdsl.batch as batch
stamped(batch, "run_c", "first_tick")  # the C loop's start (it updates the bar every 200 ticks)
stamped(sim.Progress, "update", "first_tick")  # the Python loop: the bar's first update, after the first tick
stage = sim.Progress.stage
def staged(self, text):
    stages.append((text, *now()))
    return stage(self, text)
sim.Progress.stage = staged
sys.argv = ["vmdsl"] + sys.argv[1:]
try:
    code = cli.main()
finally:
    stamps["returned"] = now()
    with open(os.environ["PHASES_OUT"], "w") as out:
        json.dump({"stamps": stamps, "stages": stages}, out)
sys.exit(code)
"""

#: (name, from stamp, to stamp) of the phases: "start" is before the process, "exit" after it
PHASES = (
    ("python start-up", "start", "script"),
    ("imports before the check", "script", "check"),
    ("check (vmdsl.cli._check_only)", "check", "checked"),
    ("set-up: check to first tick", "checked", "first_tick"),
    ("simulation (first tick to _finish)", "first_tick", "finish"),
    ("analyses (vmdsl.simulate._finish)", "finish", "finished"),
    ("files and summary", "finished", "returned"),
    ("interpreter exit", "returned", "exit"),
    ("whole command", "start", "exit"),
)


class PhaseTree:
    """One checkout's phase times of the 20 s rock chop, and its set-up stages': wall and CPU
    (the process's user + system, all its threads) [s]."""

    def __init__(self, root: Path, tmp: Path):
        self.root, self.tmp = root, tmp
        self.env = {**os.environ, "PYTHONPATH": str(root), "MPLBACKEND": "Agg", "NO_COLOR": "1",
                    "PHASES_OUT": str(tmp / "phases.json")}
        self.times: dict[str, list[tuple[float, float]]] = {name: [] for name, _, _ in PHASES}
        self.stages: dict[str, list[tuple[float, float]]] = {}
        self.outputs: list[str] = []

    def run_once(self) -> None:
        argv = ["simulate", "mechanisms/rock_chop.vm", "--out", str(self.tmp / "run"), "--force"]
        start, cpu = time.perf_counter(), children_cpu()
        result = subprocess.run([sys.executable, "-c", PHASE_RUNNER, *argv], cwd=self.root, env=self.env,
                                capture_output=True, text=True)
        stamps = {"start": (start, 0.0), "exit": (time.perf_counter(), children_cpu() - cpu)}
        if result.returncode != 0:
            raise SystemExit(f"{self.root}: vmdsl {' '.join(argv)} failed:\n{result.stderr}")
        found = json.loads((self.tmp / "phases.json").read_text())
        stamps |= found["stamps"]
        for name, a, b in PHASES:
            self.times[name].append((stamps[b][0] - stamps[a][0], stamps[b][1] - stamps[a][1]))
        checked, first = stamps["checked"], stamps["first_tick"]
        stages = [(text, wall, cpu) for text, wall, cpu in found["stages"] if checked[0] < wall < first[0]]
        before = [s for s in found["stages"] if s[1] <= checked[0]]
        stages = before[-1:] + stages  # the stage shown when the check returned goes on after it
        for (text, *a), (_, *b) in zip(stages, stages[1:] + [("", *first)]):
            a = [max(x, c) for x, c in zip(a, checked)]
            self.stages.setdefault(text.replace(str(self.root) + "/", ""), []).append((b[0] - a[0], b[1] - a[1]))
        self.outputs.append(" | ".join(line.strip() for line in result.stdout.splitlines()
                                       if re.match(r"\s*(period \[s\] +[0-9]|per cutting phase)", line)))


def _medians(values: list[tuple[float, float]]) -> tuple[float, float]:
    return statistics.median(v[0] for v in values), statistics.median(v[1] for v in values)


def phases_main(args) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        trees = [PhaseTree(ROOT, Path(tmp) / "here")]
        if args.against:
            trees.append(PhaseTree(args.against.resolve(), Path(tmp) / "against"))
        for tree in trees:
            tree.tmp.mkdir()
        for i in range(args.runs):
            for tree in trees if i % 2 == 0 else trees[::-1]:
                tree.run_once()
    here = trees[0]
    print(f"vmdsl simulate mechanisms/rock_chop.vm (20 s, recording on): phases, medians of {args.runs} runs"
          + (f", this tree and {args.against} in turn" if args.against else "") + ": wall, cpu [ms]")
    report = {}
    for name in list(here.times) + [f"  {s}" for s in here.stages]:
        wall, cpu = _medians(here.times.get(name) or here.stages[name.strip()])
        line = f"  {name:<44} {wall * 1e3:6.0f} {cpu * 1e3:6.0f}"
        entry = {"wall": wall, "cpu": cpu}
        if args.against:
            other = trees[1].times.get(name) or trees[1].stages.get(name.strip())
            if other:
                o_wall, o_cpu = _medians(other)
                line += (f"   against {o_wall * 1e3:6.0f} {o_cpu * 1e3:6.0f}   ratios {wall / o_wall:.2f} "
                         f"{cpu / o_cpu if o_cpu > 0 else math.nan:.2f}")
                entry |= {"against_wall": o_wall, "against_cpu": o_cpu}
        print(line)
        report[name.strip()] = entry
    for tree in trees:
        print(f"  results of {tree.root}: {sorted(set(tree.outputs))}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--against", type=Path, help="another checkout of vmdsl, timed in turn with this one")
    ap.add_argument("--json", type=Path, help="write the medians here")
    ap.add_argument("--phases", action="store_true",
                    help="the phases of the whole 20 s rock chop instead of the commands' start-up")
    args = ap.parse_args()
    if args.phases:
        return phases_main(args)
    with tempfile.TemporaryDirectory() as tmp:
        trees = [Tree(ROOT, Path(tmp))] + ([Tree(args.against.resolve(), Path(tmp))] if args.against else [])
        for i in range(args.runs):
            for tree in trees if i % 2 == 0 else trees[::-1]:
                tree.run_once()
    imports = import_times(args.runs)
    here = trees[0]
    print(f"whole commands, new processes, medians of {args.runs} runs"
          + (f", this tree and {args.against} in turn" if args.against else ""))
    report = {"commands": {}, "imports": imports}
    for name in here.cmds:
        wall, cpu = here.median(name), here.median(name, cpu=True)
        line = f"  {name:<54} wall {wall * 1e3:6.0f} ms, cpu {cpu * 1e3:6.0f} ms"
        entry = {"median": wall, "cpu": cpu, "loaded": here.loaded[name]}
        if args.against:
            other, other_cpu = trees[1].median(name), trees[1].median(name, cpu=True)
            if other is None:
                line += "   (against: no kernel built)"
            else:
                line += (f"   against wall {other * 1e3:6.0f} ms, cpu {other_cpu * 1e3:6.0f} ms: ratios "
                         f"{wall / other:.2f} (wall), {cpu / other_cpu:.2f} (cpu)")
                entry |= {"against": other, "against_cpu": other_cpu, "against_loaded": trees[1].loaded[name]}
        print(line)
        print(f"      loads: {here.loaded[name] or '-'}"
              + (f"   (against: {trees[1].loaded.get(name) or '-'})" if args.against and name in trees[1].loaded else ""))
        report["commands"][name] = entry
    print(f"imports alone (python -c 'import X' minus python's start-up), medians of {args.runs} runs")
    for name, t in imports.items():
        print(f"  {name:<20} {t * 1e3:6.0f} ms")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
