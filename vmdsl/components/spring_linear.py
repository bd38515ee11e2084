"""``spring NAME = linear(k, rest=0, deadband=0) from A to B``: a linear spring.

On a vector coordinate z with a scalar k and no rest length: V = k |z|^2 / 2, force k z.
With a per-axis k = (kx, ky, kz) [N/m] (world axes): V = sum k_i z_i^2 / 2.
With a rest length r or a dead band d (scalar k): e = |z| - r shrunk by d towards 0,
V = k e^2 / 2, force k e z/|z|. On a scalar coordinate the same with z in place of |z|.
"""

from __future__ import annotations

from . import ArgSpec, ComponentKind, Law, const


class LinearSpring(ComponentKind):
    category = "spring"
    kind = "linear"
    doc = "linear spring: force k*(extension - rest), optional dead band"
    args = (
        ArgSpec("k", "stiffness", per_axis=True, doc="stiffness [N/m] (or per axis)"),
        ArgSpec("rest", "coordinate", default=0.0, minimum="any",
                doc="rest length [m]; on a scalar coordinate its rest value (an angle for arm.q[i])"),
        ArgSpec("deadband", "coordinate", default=0.0, doc="no force within this band [m]"),
    )

    def check(self, args, coord, report):
        from .. import ir

        per_axis = args["k"].type.kind == ir.VECTOR
        shaped = not _is_zero(args["rest"]) or not _is_zero(args["deadband"])
        if per_axis and shaped:
            report("a rest length or dead band needs a scalar stiffness", "k")

    def lower(self, args, coord, mass):
        return [Law("linear_spring", {"k": args["k"], "rest": args["rest"], "deadband": args["deadband"]})]


def _is_zero(e) -> bool:
    from .. import ir

    return isinstance(e, ir.Const) and e.value == 0.0


__all__ = ["LinearSpring", "const"]
