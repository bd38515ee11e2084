"""``spring NAME = limits(k, lower, upper) on COORDINATE``: a spring that acts only outside a
range, as joint limits do (``on arm.q[4]``), or a one-sided floor (``lower`` only).

With z the scalar coordinate: F = k (z - upper) above the range, k (z - lower) below it, 0
inside; V = k e^2 / 2 with e the distance outside the range. It is the linear spring law with
its rest at the middle of the range and a dead band of half its width, so it needs no law of
its own.
"""

from __future__ import annotations

from . import ArgSpec, ComponentKind, Law, const, op


class LimitSpring(ComponentKind):
    category = "spring"
    kind = "limits"
    doc = "spring outside a range [lower, upper] of a scalar coordinate (joint limits, a floor)"
    coordinate = "scalar"
    args = (
        ArgSpec("k", "stiffness", doc="stiffness outside the range [N/m, N*m per rad on an angle]"),
        ArgSpec("lower", "coordinate", minimum="any", doc="lower end of the range"),
        ArgSpec("upper", "coordinate", minimum="any", doc="upper end of the range"),
    )

    def check(self, args, coord, report):
        from .. import ir

        lower, upper = args["lower"], args["upper"]
        if isinstance(lower, ir.Const) and isinstance(upper, ir.Const) and lower.value > upper.value:
            report(f"the range is reversed: lower {lower.value:g} > upper {upper.value:g} (SI units)", "lower", "E308")

    def lower(self, args, coord, mass):
        lo, hi = args["lower"], args["upper"]
        half = const(0.5)
        return [Law("linear_spring", {"k": args["k"], "rest": op("mul", half, op("add", lo, hi)),
                                      "deadband": op("mul", half, op("sub", hi, lo))})]
