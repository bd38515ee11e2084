"""One user-facing control tick of mechanisms/rock_chop.vm on the FR3 (state in, torques out,
switch rules included): vmdsl against the hand-written numpy + pinocchio controller
(tests/reference_rock_chop.py) in the same run, plus compile times.

    python benchmarks/tick.py [--ticks 20000]

The joint trajectory moves the knife as in a rock chop (down and rolling level, then up and
tilting back, every 2 s), so the switch rules fire as they do while cutting.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def trajectory(profile, n, dt, period=2.0):
    """Joint states that move the knife as in a rock chop: down and rolling level while
    cutting, up and tilting back while raising (inverse kinematics with pinocchio), so the
    guards fire about twice per period."""
    import pinocchio as pin

    model = profile.pin_model()
    data = model.createData()
    spec = profile.frames["knife_mount"]
    link = model.getFrameId(spec.link)
    mount = model.frames[link].placement * pin.SE3(spec.rotation(), np.array(spec.xyz))
    fid = model.addFrame(pin.Frame("knife", model.frames[link].parentJoint, link, mount, pin.FrameType.OP_FRAME))
    data = model.createData()
    steps = int(round(period / dt))
    q = profile.q_start.copy()
    qs, cut = [], 0.6 * period
    for k in range(steps):
        s = k * dt
        if s < cut:  # descend, roll from tip-down to level
            u = s / cut
            z, tilt = 0.25 - 0.2 * u, np.radians(15.0) * (1 - u)
        else:  # rise, tilt back
            u = (s - cut) / (period - cut)
            z, tilt = 0.05 + 0.2 * u, np.radians(15.0) * u
        target = pin.SE3(pin.rpy.rpyToMatrix(-tilt, 0, 0), np.array([0.45, 0.45, z]))
        for _ in range(30):
            pin.framesForwardKinematics(model, data, q)
            err = pin.log6(data.oMf[fid].actInv(target)).vector
            if np.linalg.norm(err) < 1e-8:
                break
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), err)
        qs.append(q.copy())
    qs = np.array(qs)
    dqs = np.gradient(qs, dt, axis=0)
    reps = int(np.ceil(n / steps))
    return np.arange(n) * dt, np.tile(qs, (reps, 1))[:n], np.tile(dqs, (reps, 1))[:n]


def time_ticks(step, t, q, dq):
    times = np.empty(len(t))
    clock = time.perf_counter
    for i in range(len(t)):
        a = clock()
        step(t[i], q[i], dq[i])
        times[i] = clock() - a
    return times * 1e6  # [us]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=20000)
    args = ap.parse_args()

    t0 = time.perf_counter()
    import vmdsl  # noqa: F401 (cold start includes imports of lark, numpy, pinocchio)

    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm")
    cold = time.perf_counter() - t0
    warm_runs = []
    for _ in range(5):
        a = time.perf_counter()
        vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm")
        warm_runs.append(time.perf_counter() - a)

    from reference_rock_chop import RockChopController

    prof = mech.profile
    spec = prof.frames["knife_mount"]
    ref = RockChopController(prof.pin_model(), spec.link, spec.xyz, spec.rpy, prof.frames["elbow"].link)
    t, q, dq = trajectory(prof, args.ticks, mech.control_period)

    ctx = mech.new_context(prof.q_start)
    ref.reset(prof.q_start)
    time_ticks(lambda a, b, c: mech.step(ctx, a, b, c), t[:2000], q[:2000], dq[:2000])  # warm up
    ctx = mech.new_context(prof.q_start)
    ours = time_ticks(lambda a, b, c: mech.step(ctx, a, b, c), t, q, dq)
    switches = len(ctx.events)
    ref.reset(prof.q_start)
    theirs = time_ticks(ref.step, t, q, dq)

    def row(name, x):
        return f"{name:<34} {np.median(x):>9.2f} {np.percentile(x, 99):>9.2f} {x.mean():>9.2f}"

    print(f"rock_chop.vm on {prof.name}: {args.ticks} ticks, {switches} switches, "
          f"{mech.program.nv} virtual DoFs, {len(mech.program.nodes)} nodes, {len(mech.program.components)} components")
    print(f"{'tick [us]':<34} {'median':>9} {'p99':>9} {'mean':>9}")
    print(row("vmdsl Mechanism.step", ours))
    print(row("hand-written numpy + pinocchio", theirs))
    print(f"ratio reference / vmdsl (median)    {np.median(theirs) / np.median(ours):.1f}x")
    print(f"compile: first {cold * 1e3:.0f} ms (with imports), then median {statistics.median(warm_runs) * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
