"""The cutting model coupled to the MuJoCo plant through the plant's public hook
(``Plant.apply_knife_wrench``), as docs/food.md "Coupling to the plant" describes: a test
impedance controller rocks knife 1 down through a carrot on the board; the carrot resists (the
wrist sensor feels it), the cut separates, and the food's books balance. Slow."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from vmdsl.food import FoodState, KnifeEdge, vegetable
from vmdsl.sim import Plant, load_scene
from vmdsl.sim.model import tilt_rotation, yaw_rotation

pytestmark = pytest.mark.slow

KP, KD = np.array([12000.0, 3000.0, 3000.0]), np.array([300.0, 150.0, 150.0])  # [N/m], [N*s/m]
KR, DR = np.array([80.0, 300.0, 300.0]), np.array([4.0, 10.0, 10.0])  # world axes [N*m/rad], [N*m*s/rad]


def rock_down(scene, plant: Plant, food: FoodState | None, seconds: float, below: float = 0.002) -> dict:
    """Rock the blade (roll: the start tilt +- 0.15 rad at 1 Hz) while its belly's centre descends over the
    first 60% of the run to ``below`` [m] under the board (the impedance then presses the
    blade on the board); with ``food``, couple it every step. Returns
    the peak wrist force magnitude [N] while descending and the food's energy taken [J]
    computed from the applied wrench and MuJoCo's twist after each step."""
    k = scene.knife
    m, d = plant.model, plant.data
    body = plant.knife_body
    yc, zc = k.belly_center
    center_k = np.array([0.0, yc, zc + scene.spine_offset()])
    heading = yaw_rotation(scene.start.yaw)
    along = heading[:, 1]
    rot0, pos0 = plant.knife_frame()
    c0 = pos0 + rot0 @ center_k
    depth = c0[2] - k.belly_radius - scene.board.top + below
    twist = np.zeros(6)
    peak, taken = 0.0, 0.0
    for _ in range(int(seconds / plant.dt)):
        t = plant.time
        theta = scene.start.tilt + 0.15 * math.sin(2 * math.pi * t)
        rot_ref = heading @ tilt_rotation(theta)
        sink = depth * min(1.0, t / (0.6 * seconds))
        center = c0 + k.belly_radius * (theta - scene.start.tilt) * along + [0.0, 0.0, -sink]
        pos_ref = center - rot_ref @ center_k
        rot, pos = plant.knife_frame()
        jac = plant.site_jacobian("knife_frame")
        v = jac @ plant.dq
        err = rot_ref @ rot.T
        e = 0.5 * np.array([err[2, 1] - err[1, 2], err[0, 2] - err[2, 0], err[1, 0] - err[0, 1]])
        # stiff across the blade plane (x) and in yaw/pitch, so the plane holds as the paper's
        # orientation springs hold it
        tau = jac[:3].T @ (KP * (pos_ref - pos) - KD * v[:3]) + jac[3:].T @ (
            KR * e - DR * v[3:]) - 0.5 * plant.dq
        w = None
        if food is not None:  # docs/food.md, "Coupling to the plant"; the site calls above
            # brought MuJoCo's kinematics and velocities to the current state
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, body, twist, 0)
            w = food.step_rigid(d.xmat[body], d.xpos[body], twist, plant.dt).copy()
            plant.apply_knife_wrench(w[:3], w[3:], point=d.xpos[body].copy())
        plant.step(tau)
        if w is not None:  # the work done in MuJoCo's step: with the velocity it integrated
            plant.knife_frame()  # (brings MuJoCo's kinematics and cvel to the new state)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, body, twist, 0)
            taken -= (w[:3] @ twist[3:] + w[3:] @ twist[:3]) * plant.dt
        if t < 0.6 * seconds and plant.wrench_fresh:
            peak = max(peak, float(np.linalg.norm(plant.wrench[:3])))
    return {"peak": peak, "taken": taken}


def test_a_carrot_resists_the_plants_knife_and_separates():
    scene = load_scene("rock_chop", {"start.clearance": 0.03, "start.rest_on": "board"})
    item = vegetable("carrot")
    air = rock_down(scene, Plant(scene, seed=0), None, 2.0)
    plant = Plant(scene, seed=0)
    rot, pos = plant.knife_frame()
    k = scene.knife
    yc, zc = k.belly_center  # the carrot under the belly circle's lowest point at the start
    below_belly = pos + rot @ np.array([0.0, yc, zc + scene.spine_offset()])
    # capture 1 mm: this test controller lets the blade plane wander by about 1 mm in a stroke
    # (the paper's orientation springs hold it better); the default 0.4 mm would start new
    # cracks beside the first and leave films between them
    food = FoodState(item, (float(below_belly[0]), float(below_belly[1])), scene.board.top,
                     edge_local=KnifeEdge(k, 80).local, capture=0.001)
    cut = rock_down(scene, plant, food, 2.0)
    report = food.report()
    assert report["planes"] and report["planes"][0]["separated"], report["planes"]
    assert len(food.events) == 1
    # the wrist feels the carrot: at least the pure push-cut force R * 25 mm ~ 7.5 N more
    assert cut["peak"] > air["peak"] + 0.5 * item.toughness * 0.025, (cut, air)
    e = food.energy
    assert food.crack_energy_from_map() == pytest.approx(e.fracture, rel=1e-9)
    # the work MuJoCo's step really did (with the velocity it integrated, O(dt) from the one
    # the wrench was computed with) matches the food's books to a few percent
    assert cut["taken"] == pytest.approx(e.total, rel=0.06), (cut, e)
    # the model tracks that realized work itself (one step behind: the last wrench is not in it)
    assert e.realized == pytest.approx(cut["taken"], rel=1e-3)
