"""Loop timing of the hardware backend: a multi-point Cartesian spring mechanism on the FR3,
driven through franky against a franky-sim server for a few seconds, then the same loop on
an in-process null robot to isolate the loop's own overhead.

    PYTHONPATH=. python benchmarks/hardware_loop.py [--duration 5] [--points 6]

Prints each run's loop statistics, then one table of the figures docs/hardware.md quotes:
tick period median / p99, compute median / p99, controller median, deadline misses (a skipped
robot cycle or compute > 1 ms) and late robot states, with the load average. The loop's
timing is not asserted by any test (it depends on the machine): this is where it is measured.
Starts and stops its own headless franky-sim server unless ``--hostname`` names a running one;
the backend uses the target's defaults (a loopback address: the simulator's).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin

from vmdsl.hardware import Backend, FrankaBackend, FrankaConfig, LoopStats, RobotState, run
from vmdsl.robots import RobotProfile, load_profile

POINT_LINKS = ("fr3_link8", "fr3_link7", "fr3_link6", "fr3_link5", "fr3_link4", "fr3_link3",
               "fr3_link8", "fr3_link8")
POINT_OFFSETS = ((0, 0, 0.1), (0, 0, 0), (0.05, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0),
                 (0.05, 0, 0.1), (-0.05, 0, 0.1))


class PointSprings:
    """``n`` points fixed to robot links, each tied to its start position by a spring-damper
    (k [N/m], d [N*s/m]); tau = sum_i J_i^T f_i - joint_damping * dq [N*m]. A stand-in for
    a compiled virtual mechanism of the paper's size (6 points plus an elbow spring)."""

    def __init__(self, profile: RobotProfile, n: int = 6, k: float = 300.0, d: float = 30.0,
                 joint_damping: float = 0.5):
        self.profile = profile
        self.model = profile.pin_model().copy()
        self.fids = []
        for i in range(n):
            link = POINT_LINKS[i % len(POINT_LINKS)]
            parent = self.model.getFrameId(link)
            frame = self.model.frames[parent]
            placement = frame.placement * pin.SE3(np.eye(3), np.array(POINT_OFFSETS[i % 8], float))
            self.fids.append(int(self.model.addFrame(
                pin.Frame(f"point{i}", frame.parentJoint, parent, placement, pin.FrameType.OP_FRAME)
            )))
        self.data = self.model.createData()
        self.k, self.d, self.joint_damping = k, d, joint_damping
        self.anchors = self._positions(profile.q_start)

    def _positions(self, q) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return np.array([self.data.oMf[f].translation for f in self.fids])

    def new_context(self, q0):
        return SimpleNamespace(p=self._positions(q0), energy=0.0)

    def step(self, ctx, t, q, dq):
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        tau = -self.joint_damping * dq
        energy = 0.0
        for i, fid in enumerate(self.fids):
            J = pin.getFrameJacobian(m, d, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
            p = d.oMf[fid].translation
            e = self.anchors[i] - p
            ctx.p[i] = p
            tau += J.T @ (self.k * e - self.d * (J @ dq))
            energy += 0.5 * self.k * float(e @ e)
        ctx.energy = energy
        return tau

    def stored_energy(self, ctx) -> float:
        e = self.anchors - ctx.p
        return 0.5 * self.k * float(np.sum(e * e))

    def log_groups(self):
        return {"energy/stored": 1}

    def write_log(self, ctx, row, slices):
        row[slices["energy/stored"]] = ctx.energy


class NullRobot(Backend):
    """A robot that stands still and answers at once: isolates the loop's own cost."""

    realtime = False
    has_wrench = True
    has_tau_ext = True

    def __init__(self, q0):
        self.state = RobotState(0.0, 0, np.array(q0, dtype=float), np.zeros(7), np.zeros(7), np.zeros(6))
        self._connected = False

    @property
    def connected(self):
        return self._connected

    def connect(self, interrupted=None):
        self._connected = True

    def read_state(self):
        self.state.seq += 1
        self.state.t = self.state.seq * 1e-3
        return self.state

    def start_torque_control(self):
        pass

    def write_torque(self, tau):
        pass

    def stop(self):
        pass

    def close(self):
        self._connected = False


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="run length [s]")
    parser.add_argument("--points", type=int, default=6, help="spring points in the mechanism")
    parser.add_argument("--hostname", default=None, help="a running franky-sim server (default: start one)")
    args = parser.parse_args(argv)

    profile = load_profile("fr3")
    controller = PointSprings(profile, n=args.points)
    out = Path(tempfile.mkdtemp(prefix="vmdsl-bench-"))

    print(f"== franky-sim, {args.points}-point spring mechanism, {args.duration:g} s ==")
    server = None
    if args.hostname is None:
        from vmdsl.hardware import SimServer

        t0 = time.monotonic()
        server = SimServer(q0=profile.q_start).start()
        print(f"franky-sim up on {server.hostname} in {time.monotonic() - t0:.1f} s")
    try:
        backend = FrankaBackend(args.hostname or server.hostname, FrankaConfig(realtime="ignore"))
        result = run(controller, backend, args.duration, out / "sim", out=sys.stdout,
                     max_deadline_misses=backend.target.max_deadline_misses)
    finally:
        if server is not None:
            server.stop()

    print(f"\n== loop overhead on a null robot (no I/O), {args.duration:g} s of ticks ==")
    null = run(controller, NullRobot(profile.q_start), args.duration, out / "null", out=sys.stdout)

    print(f"\n== figures (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores) ==")
    print(table({"franky-sim": result.stats, "null robot": null.stats}))
    if result.stats and null.stats:
        print(f"compute franky-sim / null robot (median): {result.stats.compute_median / null.stats.compute_median:.2f}")
    return 0 if result.ok and null.ok else 1


def table(stats: dict[str, LoopStats | None]) -> str:
    """One Markdown row per run: period and compute median / p99 [ms], controller median [ms],
    deadline misses, late robot states."""
    lines = ["| run | ticks | period median / p99 | compute median / p99 | controller median | deadline misses "
             "| late states |", "|---|---|---|---|---|---|---|"]
    for name, s in stats.items():
        if s is None:
            lines.append(f"| {name} | 0 | - | - | - | - | - |")
            continue
        lines.append(f"| {name} | {s.ticks} | {1e3 * s.period_median:.3f} / {1e3 * s.period_p99:.3f} ms "
                     f"| {1e3 * s.compute_median:.3f} / {1e3 * s.compute_p99:.3f} ms | "
                     f"{1e3 * s.controller_median:.3f} ms | {s.deadline_misses} | {s.late_states} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
