"""``damper NAME = linear(c) from A to B``: a linear damper, force c * dz/dt (c scalar or per
axis in world axes); it dissipates power c |dz/dt|^2."""

from __future__ import annotations

from . import ArgSpec, ComponentKind, Law


class LinearDamper(ComponentKind):
    category = "damper"
    kind = "linear"
    doc = "linear damper: force c * rate of the coordinate"
    args = (ArgSpec("c", "damping", per_axis=True, doc="damping [N*s/m] (or per axis)"),)

    def lower(self, args, coord, mass):
        return [Law("linear_damper", {"c": args["c"]})]
