"""Time `vmdsl check` on a 300-line mechanism: the whole command (a fresh process, as a user
runs it) and the check alone in a warm process. Medians of repeated runs.

    python benchmarks/check.py [--runs 7]
"""

from __future__ import annotations

import argparse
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    text = big_mechanism()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.vm"
        path.write_text(text)
        cmd = [sys.executable, "-m", "vmdsl", "check", str(path)]
        # the first run after installing: vmdsl's own modules compiled from source (a copy of
        # the package without __pycache__, bytecode writing off); installed packages as usual
        fresh = Path(tmp) / "fresh"
        shutil.copytree(ROOT / "vmdsl", fresh / "vmdsl", ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copytree(ROOT / "robots", fresh / "robots")
        cold_env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1",
                        PYTHONPATH=os.pathsep.join([str(fresh), os.environ.get("PYTHONPATH", "")]))
        warm_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        first = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=warm_env)
        assert first.returncode == 0, first.stdout + first.stderr
        whole, cold = [], []
        for _ in range(args.runs):
            a = time.perf_counter()
            subprocess.run(cmd, capture_output=True, cwd=ROOT, check=True, env=warm_env)
            whole.append(time.perf_counter() - a)
            a = time.perf_counter()
            subprocess.run(cmd, capture_output=True, cwd=fresh, check=True, env=cold_env)
            cold.append(time.perf_counter() - a)
        from vmdsl.checker import check

        check(path)
        warm = []
        for _ in range(args.runs):
            a = time.perf_counter()
            result = check(path)
            warm.append(time.perf_counter() - a)
        assert result.ok
        base = []
        for _ in range(args.runs):
            a = time.perf_counter()
            subprocess.run([sys.executable, "-c", "pass"], check=True)
            base.append(time.perf_counter() - a)
    n_lines = text.count("\n")
    print(f"vmdsl check on a {n_lines}-line file ({len(result.mechanism.components)} components, "
          f"{len(result.mechanism.masses)} virtual masses)")
    print(f"  whole command (new process): median {statistics.median(whole) * 1e3:.0f} ms "
          f"(python start-up alone {statistics.median(base) * 1e3:.0f} ms)")
    print(f"  first run after install:     median {statistics.median(cold) * 1e3:.0f} ms "
          f"(vmdsl's modules compiled from source, no .pyc yet)")
    print(f"  check only (warm process):   median {statistics.median(warm) * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
