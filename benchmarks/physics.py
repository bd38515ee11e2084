"""Cost of the simulation plant per 1 ms of simulated time (one control tick).

    PYTHONPATH=. python benchmarks/physics.py [--scene rock_chop] [--repeats 15]

Rows: ``mj_step`` alone and ``Plant.step`` (torque limits, physics, 100 Hz sensor, fault
checks, the reflex's external-load estimate while in contact) with the knife held in the air
(its weight compensated, 3 cm above the board) and with the blade on the board (pressed
statically, and rolling under a test impedance controller whose own cost is not counted), for
both board collision shapes; then start-pose IK and model construction. Times are medians over
``--repeats`` batches [us per call]; the machine's load shows in the spread (min..max).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import mujoco
import numpy as np

from vmdsl.sim import Plant, load_scene, model_spec, start_pose
from vmdsl.sim.model import rest_surface, start_target, tilt_rotation, yaw_rotation
from vmdsl.sim.startpose import solve_ik


def batches(fn, n: int, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t0) / n * 1e6)
    return out


def pressed(plant: Plant, scene, depth: float = 0.0005) -> np.ndarray:
    """Put the blade on the board and return a constant torque pressing it with ~20 N at the
    edge's lowest point (no moment about the contact, so it stays put)."""
    target = start_target(scene)
    rot, pos = target.rot, target.pos.copy()
    pos[2] -= rest_surface(scene) - scene.board.top + scene.start.clearance + depth
    plant.reset(solve_ik(scene.profile, rot, pos, q_seed=start_pose(plant.spec)))
    k_rot, k_pos = plant.knife_frame()
    edge = scene.knife.edge_points(400) + [0.0, 0.0, scene.spine_offset()]
    low = k_pos + edge[int(np.argmin((edge @ k_rot.T)[:, 2]))] @ k_rot.T
    jac = np.zeros((3, plant.model.nv))
    mujoco.mj_jac(plant.model, plant.data, jac, None, low, plant.knife_body)
    tau = jac.T @ np.array([0.0, 0.0, -20.0])
    for _ in range(300):
        plant.step(tau)
    assert plant.blade_contact().in_contact
    return tau


def rolling_step_times(plant: Plant, scene, seconds: float) -> list[float]:
    """Per-tick Plant.step times [us] while an impedance controller rolls the blade."""
    k = scene.knife
    plant.reset()
    yc, zc = k.belly_center
    center_k = np.array([0.0, yc, zc + scene.spine_offset()])
    heading = yaw_rotation(scene.start.yaw)  # the knife's y axis (to the tip) in the world
    along = heading[:, 1]
    y0 = plant.knife_frame()[1][1]
    c0 = np.array([scene.slice_x0, y0 + yc * along[1], scene.board.top + k.belly_radius])
    times = []
    for _ in range(int(seconds / plant.dt)):
        t = plant.time
        theta = 0.17 + 0.25 * math.sin(math.pi * t)
        rot_ref = heading @ tilt_rotation(theta)
        center = c0 + k.belly_radius * theta * along + [0.0, 0.0, -0.015 * min(1.0, t / 0.5)]
        pos_ref = center - rot_ref @ center_k
        rot, pos = plant.knife_frame()
        jac = plant.site_jacobian("knife_frame")
        v = jac @ plant.dq
        err = rot_ref @ rot.T
        e = 0.5 * np.array([err[2, 1] - err[1, 2], err[0, 2] - err[2, 0], err[1, 0] - err[0, 1]])
        tau = jac[:3].T @ (2000.0 * (pos_ref - pos) - 126.0 * v[:3]) + jac[3:].T @ (
            60.0 * e - 3.5 * v[3:]) - 0.5 * plant.dq
        t0 = time.perf_counter()
        plant.step(tau)
        times.append((time.perf_counter() - t0) * 1e6)
    return times[int(0.5 / plant.dt):]


def row(label: str, values: list[float]) -> str:
    return (f"  {label:<44}{statistics.median(values):>8.1f}"
            f"{min(values):>8.1f} .. {max(values):<8.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="rock_chop")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--ticks", type=int, default=1000, help="ticks per batch")
    args = ap.parse_args()
    n, r = args.ticks, args.repeats
    print(f"plant cost per 1 ms tick, scene {args.scene!r}: median, min .. max of {r} batches "
          f"of {n} [us]")
    zero = np.zeros(7)
    # the knife held in the air: the tool's weight compensated, the blade 3 cm above the board
    held = {"tool.gravity_compensated": True, "start.clearance": 0.03}
    for collision in ("plane", "box"):
        scene = load_scene(args.scene, {"contact.board_collision": collision, **held})
        plant = Plant(scene, seed=0)
        m, d = plant.model, plant.data
        print(f" board collision = {collision!r}")
        plant.reset()
        print(row("mj_step, knife in the air", batches(lambda: mujoco.mj_step(m, d), n, r)))
        plant.reset()
        print(row("Plant.step(0), knife in the air", batches(lambda: plant.step(zero), n, r)))
        tau = pressed(plant, scene)
        state = plant.get_state()
        print(row("mj_step, blade pressed on the board",
                  batches(lambda: mujoco.mj_step(m, d), n, r)))
        plant.set_state(state)
        print(row("Plant.step, blade pressed on the board", batches(lambda: plant.step(tau), n, r)))
        roll = rolling_step_times(plant, scene, 3.0)
        print(row("Plant.step, blade rolling (per tick)",
                  [statistics.median(roll[i::r]) for i in range(r)]))
    scene = load_scene(args.scene, held)
    plant = Plant(scene)
    print(" other")
    print(row("Plant.step(0) + wrist_state()",
              batches(lambda: (plant.step(zero), plant.wrist_state()), n, r)))
    print(row("Plant.step(0) alone, same plant", batches(lambda: plant.step(zero), n, r)))
    print(row("start_pose (IK) [us per solve]",
              batches(lambda: start_pose(plant.spec), 20, r)))
    print(row("Plant(scene) construction [us]", batches(lambda: Plant(scene), 3, 5)))


if __name__ == "__main__":
    main()
