"""The virtual step against the control rate (docs/semantics.md, "Stability"): the paper's
switched 1-DoF mechanism (mechanisms/switching_1dof.vm, m = 1 kg) for a range of stiffnesses,
integrated at 1 kHz and at 200 kHz (the reference), with the switches per second, the largest
|z| and the injected energy per second of each. At 1 kHz the runs beyond omega h = 2 stop at
their first tick with vmdsl.runtime.UnstableError.

    python benchmarks/stability.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

STIFFNESSES = (1.0, 1e2, 1e3, 1e4, 1e5, 1e6, 3.9e6, 4.1e6, 1e9)  # [N/m], m = 1 kg


def run(k: float, rate: float, seconds: float) -> dict:
    """Switches per second, max |z| [m] and injected energy per second [W] of a run, or the
    fault that stopped it."""
    import vmdsl
    from vmdsl.runtime import UnstableError

    mech = vmdsl.compile(ROOT / "mechanisms" / "switching_1dof.vm", overrides={"k": f"{k!r} N/m"},
                         control_rate=rate)
    ctx = mech.new_context()
    h, n = 1.0 / rate, int(round(seconds * rate))
    zmax = 0.0
    try:
        for i in range(n):
            mech.step(ctx, i * h, None, None)
            zmax = max(zmax, abs(float(ctx.x_virtual[0])))
    except UnstableError as exc:
        return {"fault": f"{exc.kind} at t = {exc.t:.3f} s (ratio {exc.ratio:.3g}, limit {exc.limit:.3g})"}
    return {"switches": len(ctx.events) / seconds, "zmax": zmax,
            "injected": mech.energy(ctx)["injected"] / seconds}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    print(f"{'k [N/m]':>9} {'omega h':>8} | {'1 kHz: switches/s':>18} {'max|z|':>7} {'injected/s':>11} | "
          f"{'200 kHz: switches/s':>19} {'max|z|':>7} {'injected/s':>11}")
    for k in STIFFNESSES:
        omega_h = math.sqrt(k) * 1e-3
        coarse = run(k, 1000.0, args.seconds)
        fine = run(k, 200_000.0, min(args.seconds, 3000.0 / math.sqrt(k)))  # about 500 periods at most

        def cells(r):
            if "fault" in r:
                return f"{'unstable: ' + r['fault']:>39}"
            return f"{r['switches']:>18.1f} {r['zmax']:>7.3f} {r['injected']:>11.3g}"

        print(f"{k:>9.3g} {omega_h:>8.3f} | {cells(coarse)} | {cells(fine)}")


if __name__ == "__main__":
    main()
