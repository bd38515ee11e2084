"""Reference followers: a virtual mass pulled to a (possibly mode-switched) reference by a
linear spring and damper, ``follower NAME = KIND(...) from MASS to REF``.

- ``gains(k, c)``: stiffness and damping given directly (scalars or per axis).
- ``tau(tau, k=0)``: the time constant of the slower pole. With a stiffness k (per axis
  allowed) the damping is c = k*tau + m/tau, which puts one pole of m s^2 + c s + k exactly at
  -1/tau and keeps the system overdamped (the paper's choice); without k it is critically
  damped: k = m/tau^2, c = 2m/tau.
"""

from __future__ import annotations

from . import ArgSpec, ComponentKind, Law, const, op


class GainsFollower(ComponentKind):
    category = "follower"
    kind = "gains"
    doc = "mass-spring-damper follower with explicit stiffness and damping"
    coordinate = "vector"
    first_end_mass = True
    args = (
        ArgSpec("k", "stiffness", per_axis=True, doc="stiffness [N/m] (or per axis)"),
        ArgSpec("c", "damping", per_axis=True, doc="damping [N*s/m] (or per axis)"),
    )

    def lower(self, args, coord, mass):
        return [Law("linear_spring", {"k": args["k"], "rest": const(0.0), "deadband": const(0.0)}),
                Law("linear_damper", {"c": args["c"]})]


class TimeConstantFollower(ComponentKind):
    category = "follower"
    kind = "tau"
    doc = "follower whose slower pole has time constant tau"
    coordinate = "vector"
    first_end_mass = True
    args = (
        ArgSpec("tau", "time", minimum="positive", doc="time constant of the slower pole [s]"),
        ArgSpec("k", "stiffness", default=0.0, per_axis=True, doc="stiffness [N/m]; 0: critical damping"),
    )

    def lower(self, args, coord, mass):
        tau, k = args["tau"], args["k"]
        from .. import ir

        if isinstance(k, ir.Const) and k.value == 0.0:
            k = op("div", mass, op("mul", tau, tau))
            c = op("div", op("mul", const(2.0), mass), tau)
        else:
            c = op("add", op("mul", tau, k), op("div", mass, tau))
        return [Law("linear_spring", {"k": k, "rest": const(0.0), "deadband": const(0.0)}),
                Law("linear_damper", {"c": c})]
