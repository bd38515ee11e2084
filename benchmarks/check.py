"""Time `vmdsl check` on a 300-line mechanism: the whole command (a fresh process, as a user
runs it), the first run after installing (no .pyc yet) and the check alone in a warm process.
Medians of repeated runs.

    python benchmarks/check.py [--runs 7] [--against DIR]

``--against DIR`` times another checkout of vmdsl too (``git archive main | tar -x -C DIR``),
each run of the two trees in turn, and prints the ratios: on a busy machine a before/after
comparison is only fair when the two are measured side by side.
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
sys.path.insert(0, str(ROOT))

# A warm process of one tree: checks the file once per line read, prints the time [s] it took.
WORKER = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
from vmdsl.checker import check
result = check(sys.argv[2])
assert result.ok
print(json.dumps([len(result.mechanism.components), len(result.mechanism.masses)]), flush=True)
for _ in sys.stdin:
    start = time.perf_counter()
    check(sys.argv[2])
    print(time.perf_counter() - start, flush=True)
"""


def big_mechanism(lines: int = 300) -> str:
    """rock_chop.vm, plus more keepers, points, springs and a mode cycle, to `lines` lines."""
    out = (ROOT / "mechanisms" / "rock_chop.vm").read_text().splitlines()  # "lib/plane.vm": the bundled library
    i = 0
    while len(out) < lines - 4:
        out += [
            f"param kx{i} = {10 + i} N/m in [0 N/m, 1000 N/m]",
            f"point q{i} = knife(0, {0.01 * i:.2f}, 0.1) m",
            f"use keep{i} = plane_keeper(q{i}, task.yz, kx{i}, sigma_ori, c_ori, m_ori)",
            f"let d{i} = abs(q{i}.z - p1.z) + norm(q{i} - p2) / 2",
            f"spring s{i} = tanh(kx{i}, 20 N) from q{i} to pa",
        ]
        i += 1
    return "\n".join(out[:lines]) + "\n"


class Tree:
    """One checkout of vmdsl and its timings [s] by measurement."""

    def __init__(self, root: Path, path: Path, tmp: Path):
        self.root, self.path = root, path
        self.cmd = [sys.executable, "-m", "vmdsl", "check", str(path)]
        # the first run after installing: vmdsl's own modules compiled from source (a copy of
        # the package without __pycache__, bytecode writing off); installed packages as usual
        self.fresh = tmp / f"fresh-{len(list(tmp.iterdir()))}"
        shutil.copytree(root / "vmdsl", self.fresh / "vmdsl", ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copytree(root / "robots", self.fresh / "robots")
        self.cold_env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1",
                             PYTHONPATH=os.pathsep.join([str(self.fresh), os.environ.get("PYTHONPATH", "")]))
        self.warm_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        first = subprocess.run(self.cmd, capture_output=True, text=True, cwd=root, env=self.warm_env)
        assert first.returncode == 0, first.stdout + first.stderr
        self.worker = subprocess.Popen([sys.executable, "-c", WORKER, str(root), str(path)], cwd=root,
                                       stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=self.warm_env)
        self.sizes = json.loads(self.worker.stdout.readline())
        self.times: dict[str, list[float]] = {"whole": [], "cold": [], "warm": []}

    def run_once(self) -> None:
        for key, cwd, env in (("whole", self.root, self.warm_env), ("cold", self.fresh, self.cold_env)):
            start = time.perf_counter()
            subprocess.run(self.cmd, capture_output=True, cwd=cwd, check=True, env=env)
            self.times[key].append(time.perf_counter() - start)
        self.worker.stdin.write("check\n")
        self.worker.stdin.flush()
        self.times["warm"].append(float(self.worker.stdout.readline()))

    def close(self) -> None:
        self.worker.stdin.close()
        self.worker.wait()

    def median(self, key: str) -> float:
        return statistics.median(self.times[key])


LABELS = {"whole": "whole command (new process):", "cold": "first run after install:    ",
          "warm": "check only (warm process):  "}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--against", type=Path, help="another checkout of vmdsl, timed in turn with this one")
    args = ap.parse_args()
    text = big_mechanism()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.vm"
        path.write_text(text)
        work = Path(tmp) / "trees"
        work.mkdir()
        trees = [Tree(ROOT, path, work)] + ([Tree(args.against.resolve(), path, work)] if args.against else [])
        base = []
        for i in range(args.runs):
            for tree in trees if i % 2 == 0 else trees[::-1]:
                tree.run_once()
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", "pass"], check=True)
            base.append(time.perf_counter() - start)
        for tree in trees:
            tree.close()
    here = trees[0]
    print(f"vmdsl check on a {text.count(chr(10))}-line file ({here.sizes[0]} components, "
          f"{here.sizes[1]} virtual masses), medians of {args.runs} runs"
          + (f", this tree and {args.against} in turn" if args.against else ""))
    for key, label in LABELS.items():
        line = f"  {label} median {here.median(key) * 1e3:.0f} ms"
        if args.against:
            other = trees[1].median(key)
            line += f", against {other * 1e3:.0f} ms: ratio {here.median(key) / other:.3f}"
        print(line)
    print(f"  python start-up alone:       median {statistics.median(base) * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
