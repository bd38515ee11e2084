"""A scripted rock chop for the cutting model without a robot: the knife's belly rolls on the
board while it descends through the food, rises, and moves on by one slice (tests,
benchmarks/food.py, calibration).

The knife is rigid; its blade plane stays normal to world x. The belly circle (radius r,
centre c in the knife's body frame, from :class:`vmdsl.sim.knife.Knife`) rolls without
slipping: with roll angle theta(t) about world x, the circle's centre is at
``(x(t), y0 - r * theta(t), board_z + r + h(t))``; h is the lowest edge point's height above
the board (negative: pressed into it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _smooth(u: float) -> tuple[float, float]:
    """(s, ds/du) of the cosine ramp from 0 at u <= 0 to 1 at u >= 1."""
    if u <= 0.0:
        return 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0
    return 0.5 - 0.5 * math.cos(math.pi * u), 0.5 * math.pi * math.sin(math.pi * u)


@dataclass(frozen=True)
class RockingCut:
    """Cuts at ``planes`` (world x [m]), each ``cut_time`` [s] descending from ``h_start`` to
    ``h_end`` [m] above the board in the first ``descent`` fraction of it, then rocking on,
    all the while rocking ``amplitude`` [rad] at ``frequency`` [Hz], then
    ``raise_time`` [s] rising back and moving to the next plane. ``belly_center`` (y, z) and
    ``belly_radius`` [m] in the body frame; ``y0``: world y of the belly's lowest point at
    theta = 0 [m]; ``wobble`` [m]: the blade's x wanders by this much (sinusoidally) in a cut."""

    planes: tuple[float, ...]
    board_z: float
    belly_center: tuple[float, float]
    belly_radius: float
    y0: float
    h_start: float = 0.03
    h_end: float = -0.0001
    cut_time: float = 0.6
    raise_time: float = 0.4
    amplitude: float = 0.12
    frequency: float = 2.0
    wobble: float = 0.0
    descent: float = 0.6

    @property
    def duration(self) -> float:
        return len(self.planes) * (self.cut_time + self.raise_time)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rot (3, 3) body to world, pos [m], twist (6,): angular [rad/s] then linear [m/s]
        velocity of the body origin), as :meth:`vmdsl.food.FoodState.step_rigid` takes them."""
        period = self.cut_time + self.raise_time
        k = min(int(t // period), len(self.planes) - 1)
        tau = t - k * period
        x_here = self.planes[k]
        x_next = self.planes[k + 1] if k + 1 < len(self.planes) else x_here
        if tau < self.cut_time:
            down = self.descent * self.cut_time
            s, ds = _smooth(tau / down)
            h = self.h_start + (self.h_end - self.h_start) * s
            dh = (self.h_end - self.h_start) * ds / down
            x, dx = x_here, 0.0
        else:
            s, ds = _smooth((tau - self.cut_time) / self.raise_time)
            h = self.h_end + (self.h_start - self.h_end) * s
            dh = (self.h_start - self.h_end) * ds / self.raise_time
            x = x_here + (x_next - x_here) * s
            dx = (x_next - x_here) * ds / self.raise_time
        w = 2 * math.pi * self.frequency
        theta, dtheta = self.amplitude * math.sin(w * t), self.amplitude * w * math.cos(w * t)
        wob, dwob = self.wobble * math.sin(3.1 * w * t), self.wobble * 3.1 * w * math.cos(3.1 * w * t)
        r = self.belly_radius
        center = np.array([x + wob, self.y0 - r * theta, self.board_z + r + h])
        v_center = np.array([dx + dwob, -r * dtheta, dh])
        c, sn = math.cos(theta), math.sin(theta)
        rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -sn], [0.0, sn, c]])
        arm = rot @ np.array([0.0, *self.belly_center])
        pos = center - arm
        omega = np.array([dtheta, 0.0, 0.0])
        return rot, pos, np.concatenate([omega, v_center - np.cross(omega, arm)])


def rocking_for(knife, planes, board_z: float, food_y: float, **kw) -> RockingCut:
    """A :class:`RockingCut` for a :class:`vmdsl.sim.knife.Knife` with the belly's lowest
    point over ``food_y`` at theta = 0."""
    yc, zc = knife.belly_center
    return RockingCut(tuple(planes), board_z, (float(yc), float(zc)), float(knife.belly_radius), food_y, **kw)
