"""Warnings, reported only for files without errors (errors leave things unused): unused
params, unconnected masses, components without effect, springs too stiff for the control rate.
Also the values of parameter-level expressions with the params' defaults, which the W102 test
and the range checks of arguments read."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .. import ir
from .. import nodes as n
from ..diagnostics import Diagnostic
from ..evaluate import ConstEnv, EvalError, compile_expr
from ..ir import SCALAR, VECTOR, Var
from ..robots import ProfileError
from ..units import LENGTH
from .places import reached

if TYPE_CHECKING:
    from .core import Checker

# The control tick resolves a virtual mass's motion up to omega h = 2 (docs/semantics.md,
# "Stability"); the runtime refuses a step beyond it (vmdsl.runtime.UnstableError), and check
# warns (W102) where the springs on a mass exceed it with the parameters' defaults.
OMEGA_H_LIMIT = 2.0
DEFAULT_CONTROL_RATE = 1000.0  # [Hz] without a robot, as vmdsl.compile


def warn_unused(ck: "Checker") -> None:
    """The warnings, when the file has no error: the held-back ones (W101), params nothing
    uses, masses no component connects, springs too stiff for the rate. Emits: W100."""
    report = ck.report
    if report.has_errors:
        return
    for code, message, span in report.pending:
        ck.error(code, message, span)
    for name, sym in ck.globals.symbols.items():
        if sym.kind == "param" and name not in ck.names.used and isinstance(sym.node, n.ParamDecl) \
                and sym.node.span.source is ck.source:
            in_set = any(name in vals for vals in ck.mech.paramsets.values())
            ck.error("W100", f"param '{name}' is never used" + (" (only set by a paramset)" if in_set else ""),
                     sym.node.name_span)
    connected = set()
    for comp in ck.mech.components.values():
        for e in ir.walk(comp.coord):
            if isinstance(e, ir.PointRef):
                connected.add(e.name)
    for name, m in ck.mech.masses.items():
        if name not in connected:
            ck.error("W100", f"mass '{name}' is not connected to any component; it will not move", m.span)
    ck.mech.robot = ck.robot
    for d in stiffness_warnings(ck.mech, rate=control_rate(ck.mech)):
        ck.error(d.code, d.message, d.span, hint=d.hint)


class ParamValues(ConstEnv):
    """An environment of the params at ``chosen`` values [SI] or their defaults; frames, points
    and the robot are not known."""

    def __init__(self, params: dict[str, ir.Param], chosen: dict):
        self.params, self.chosen = params, chosen

    def param(self, name):
        if name not in self.params:
            return super().param(name)
        params, chosen = self.params, self.chosen
        return lambda: chosen.get(name, params[name].default)


def param_value(mech: ir.CheckedMechanism, e: ir.E, values: dict | None = None):
    """The value of a constant or parameter-level expression, with the params at ``values``
    (SI, from vmdsl.overrides.resolve_params) or their defaults; None when it cannot be known
    when checking (frames, points, robot state) or cannot be computed."""
    if isinstance(e, ir.Const):
        return e.value
    if e.var > Var.PARAM or e.type.kind not in (SCALAR, VECTOR):
        return None
    try:
        value = compile_expr(e, ParamValues(mech.params, values or {}))()
    except (EvalError, ArithmeticError, ValueError, TypeError, KeyError):
        return None
    return tuple(float(v) for v in value) if e.type.kind == VECTOR else float(value)


def control_rate(mech: ir.CheckedMechanism) -> float:
    """The control rate [Hz] of the mechanism's robot profile, or vmdsl.compile's default."""
    if mech.robot is None or mech.robot.profile is None:
        return DEFAULT_CONTROL_RATE
    from ..robots import profile_control_rate

    try:
        return profile_control_rate(mech.robot.target)
    except ProfileError:
        return DEFAULT_CONTROL_RATE


def stiffness_warnings(mech: ir.CheckedMechanism, values: dict | None = None,
                       rate: float = DEFAULT_CONTROL_RATE) -> list[Diagnostic]:
    """W102 where the springs on a virtual mass (their stiffness k summed: a tanh spring's
    tangent stiffness at zero extension, a follower's k or m/tau^2) give a stiffness/mass ratio
    above (OMEGA_H_LIMIT * rate)^2 [1/s^2], with the params at ``values`` or their defaults.
    Coordinates that are lengths only; the runtime test (vmdsl.runtime.UnstableError) covers
    every coordinate exactly. rate: the control rate [Hz]. Emits: W102."""
    limit = (OMEGA_H_LIMIT * rate) ** 2
    held: dict[str, list[tuple[float, ir.ComponentDef]]] = {}
    for comp in mech.components.values():
        if comp.coord.type.dim != LENGTH:
            continue
        first = mech.masses.get(comp.ends[0]) if comp.spec.first_end_mass and comp.ends else None
        laws = comp.spec.lower(comp.args, comp.coord, first.mass if first else None)
        ks = [param_value(mech, law.params["k"], values) for law in laws if "k" in law.params]
        k = max((max(abs(x) for x in (v if isinstance(v, tuple) else (v,))) for v in ks if v is not None),
                default=0.0)
        if k > 0:
            for name in reached(mech, comp.coord, mech.masses):
                held.setdefault(name, []).append((k, comp))
    out = []
    for name, springs in held.items():
        mass = param_value(mech, mech.masses[name].mass, values)
        total = sum(k for k, _ in springs)
        if not isinstance(mass, float) or mass <= 0 or total / mass <= limit:
            continue
        k, comp = max(springs, key=lambda item: item[0])
        others = f" (with {len(springs) - 1} more, {total:g} N/m in all)" if len(springs) > 1 else ""
        out.append(Diagnostic(
            "W102", f"{comp.category} '{comp.name}' holds mass '{name}' ({mass:g} kg) with {k:g} N/m{others}: "
            f"stiffness/mass {total / mass:.3g} 1/s^2 is above {limit:.3g} 1/s^2, what a {rate:g} Hz control "
            f"rate can integrate (omega h = {math.sqrt(total / mass) / rate:.3g} > {OMEGA_H_LIMIT:g})", comp.span,
            hint="simulate and run stop at the first tick with an 'unstable' fault: soften the spring, give the "
            "mass more inertia, or raise the control rate"))
    return out

