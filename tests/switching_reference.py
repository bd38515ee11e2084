"""An independent return map of mechanisms/switching_1dof.vm: the paper's switched 1-DoF model

    m z'' + c z' + k (z - r) = 0,   r = r2 in mode high, r1 in mode low,

solved in closed form between switches (an underdamped oscillator about r), with each switch
and the section crossing located by bisection on the closed-form z(t) to 1e-14 s. It shares
nothing with vmdsl's kernel or vmdsl.poincare (used by tests/test_poincare.py).

The limit cycle, from the section z = qbar rising in mode high: up through z2 (switch to low),
over the top, down through z1 (switch to high), through the bottom and up to the section.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class Oscillator:
    m: float = 1.0  # [kg]
    k: float = 1.0  # [N/m]
    c: float = 0.5  # [N*s/m]

    def flow(self, z0: float, v0: float, r: float, t: float) -> tuple[float, float]:
        """(z, z') after time t [s] from (z0, v0) about the rest position r (underdamped)."""
        g = self.c / (2 * self.m)
        wd = math.sqrt(self.k / self.m - g * g)
        a, b = z0 - r, (v0 + g * (z0 - r)) / wd
        e, cs, sn = math.exp(-g * t), math.cos(wd * t), math.sin(wd * t)
        z = r + e * (a * cs + b * sn)
        v = e * ((-g * a + wd * b) * cs + (-g * b - wd * a) * sn)
        return z, v

    def until(self, z0: float, v0: float, r: float, level: float, rising: bool,
              scan: float = 1e-3, horizon: float = 60.0) -> tuple[float, float, float]:
        """The first time [s] z passes ``level`` in the given direction, and (z, z') there."""
        sign = 1.0 if rising else -1.0
        t0, f0 = 0.0, sign * (z0 - level)
        t = scan
        while t < horizon:
            z, _ = self.flow(z0, v0, r, t)
            f = sign * (z - level)
            if f0 < 0.0 <= f:
                lo, hi = t0, t
                while hi - lo > 1e-14:
                    mid = 0.5 * (lo + hi)
                    if sign * (self.flow(z0, v0, r, mid)[0] - level) < 0.0:
                        lo = mid
                    else:
                        hi = mid
                z, v = self.flow(z0, v0, r, hi)
                return hi, z, v
            t0, f0 = t, f
            t += scan
        raise RuntimeError(f"z does not reach {level} within {horizon} s")


def return_map(v0: float, qbar: float = 0.0, r1: float = -1.0, r2: float = 1.0, z1: float = -0.8,
               z2: float = 0.8, osc: Oscillator | None = None) -> tuple[float, float]:
    """(z' at the next rising crossing of qbar, the time it took [s]) from z = qbar, z' = v0 > 0."""
    osc = osc or Oscillator()
    t1, z, v = osc.until(qbar, v0, r2, z2, rising=True)  # high: up to z2, switch to low
    t2, z, v = osc.until(z, v, r1, z1, rising=False)  # low: over the top, down to z1, switch to high
    t3, z, v = osc.until(z, v, r2, qbar, rising=True)  # high: through the bottom, up to the section
    return v, t1 + t2 + t3


def fixed_point(v: float = 1.5, qbar: float = 0.0, **kw) -> float:
    """The section velocity v* = P(v*) [m/s] by fixed-point iteration (the map contracts)."""
    for _ in range(200):
        v_next, _ = return_map(v, qbar, **kw)
        if abs(v_next - v) < 1e-13:
            return v_next
        v = v_next
    return v


def multiplier(qbar: float = 0.0, h: float = 1e-6, **kw) -> float:
    """dP/dv at the fixed point, by central differences of the closed-form map."""
    v = fixed_point(qbar=qbar, **kw)
    return (return_map(v + h, qbar, **kw)[0] - return_map(v - h, qbar, **kw)[0]) / (2 * h)
