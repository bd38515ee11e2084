"""``spring NAME = tanh(k, sigma) from A to B``: the paper's saturating spring

    f(k, sigma, z) = sigma * tanh(k |z| / sigma) * z / |z|,   f = 0 at z = 0,

stiffness k near rest, force bounded by sigma. Stored energy
V = (sigma^2 / k) * ln cosh(k |z| / sigma).
"""

from __future__ import annotations

from . import ArgSpec, ComponentKind, Law


class TanhSpring(ComponentKind):
    category = "spring"
    kind = "tanh"
    doc = "saturating spring: force sigma*tanh(k*|z|/sigma) along z"
    args = (
        ArgSpec("k", "stiffness", minimum="positive", doc="stiffness at rest [N/m]"),
        ArgSpec("sigma", "force", minimum="positive", doc="maximum force [N]"),
    )

    def lower(self, args, coord, mass):
        return [Law("tanh_spring", {"k": args["k"], "sigma": args["sigma"]})]
