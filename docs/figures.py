"""Regenerate the figures in docs/img/ from fresh runs, so they show what the code does today.

    python docs/figures.py            # about a minute: three 20 s runs, then `vmdsl plot/compare`

The runs go to a temporary folder; the figures overwrite docs/img/plot-*.png.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
IMG = DOCS / "img"
VMDSL = [sys.executable, "-m", "vmdsl"]


def vmdsl(*args: str) -> None:
    """Run one vmdsl command; stop at the first failure."""
    print("$ vmdsl", " ".join(args), flush=True)
    subprocess.run([*VMDSL, *args], check=True, cwd=ROOT)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp)
        rock, rock_k2, one_dof = runs / "rock_chop_20s", runs / "rock_chop_k2_160", runs / "switching_1dof"
        vmdsl("simulate", "mechanisms/rock_chop.vm", "--no-record", "--out", str(rock))
        vmdsl("simulate", "mechanisms/rock_chop.vm", "--no-record", "--set", "k2=160 N/m", "--out", str(rock_k2))
        vmdsl("simulate", "mechanisms/switching_1dof.vm", "--no-record", "--duration", "20 s", "--out", str(one_dof))
        vmdsl("plot", str(rock), "--what", "cycles", "-o", str(IMG / "plot-cycles.png"))
        vmdsl("plot", str(rock), "--what", "phase", "-o", str(IMG / "plot-phase-rock-chop.png"))
        vmdsl("plot", str(rock), "--what", "return-map", "-o", str(IMG / "plot-return-map.png"))
        vmdsl("plot", str(one_dof), "--what", "phase", "-o", str(IMG / "plot-phase.png"))
        vmdsl("plot", str(one_dof), "--what", "energy", "-o", str(IMG / "plot-energy.png"))
        vmdsl("compare", str(rock), str(rock_k2), "-o", str(IMG / "plot-compare.png"))


if __name__ == "__main__":
    main()
