"""Checks of ``integral`` declarations: a state of the controller that integrates an
expression over time (a force-error integral for force control, an accumulated error).

``integral push = (f_target - press.force) in [0 N*s, 30 N*s]`` starts at 0 when a context
starts and advances by ``h * EXPR`` each tick (EXPR at the tick's start, as guards see it),
clamped to its bounds. Its dimension is EXPR's times a second. Like ``time`` it changes during
the run without moving with the robot: it may be used in guards, coordinates and points of
fixed frames; the integrand may read anything a guard may (component outputs, ``rate()``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .. import ir
from .. import nodes as n
from ..ir import ANY, ERROR, SCALAR
from ..units import TIME, describe

if TYPE_CHECKING:
    from .core import Checker
    from .scope import Sym


def integral_dim(ck: "Checker", sym: "Sym"):
    """An integral's dimension: its bounds', which an integrand may then use the integral
    through (``push`` feeding back through a spring's force), else its integrand's times a
    second; None after an error."""
    node: n.IntegralDecl = sym.node
    for bound in (node.lower, node.upper):
        if bound is not None:
            b = ck.expr(bound, ck.globals)
            if isinstance(b, ir.Const) and b.type.kind == SCALAR and b.type.dim != ANY:
                return b.type.dim
    d = ck.check_sym(sym)
    return None if d is None else _integral_unit(d.expr)


def _integral_unit(e: ir.E):
    return (e.type.dim if e.type.dim != ANY else TIME / TIME) * TIME


def check_integral(ck: "Checker", sym: "Sym"):
    """``integral NAME = EXPR [in [lower, upper]]``: a scalar integrand; constant bounds of the
    integral's dimension, lower <= upper. Emits: E302, E301, E701."""
    node: n.IntegralDecl = sym.node
    value = ck.expr(node.value, sym.scope)
    if value.type.kind == ERROR:
        return None
    if value.type.kind != SCALAR:
        ck.error("E302", f"integral '{node.name}' integrates a number, got {ck.typer.tdesc(value)}", node.value.span,
                 hint="integrate one component at a time: integral ex = (tip - home).x")
        return None
    dim = _integral_unit(value)
    bounds = []
    for bound in (node.lower, node.upper):
        if bound is None:
            bounds.append(None)
            continue
        b = ck.expr(bound, ck.globals)
        if b.type.kind == ERROR:
            return None
        if not isinstance(b, ir.Const) or b.type.kind != SCALAR:
            ck.error("E701", "the bounds of an integral must be constant numbers", bound.span)
            return None
        if b.type.dim not in (ANY, dim):
            ck.error("E301", f"the bounds of integral '{node.name}' must be {describe(dim)} (the integrand's unit "
                     f"times a second), got {describe(b.type.dim)}", bound.span)
            return None
        bounds.append(float(b.value))
    lower, upper = bounds
    if lower is not None and upper is not None and lower > upper:
        ck.error("E701", f"bounds of integral '{node.name}' are reversed: {lower:g} > {upper:g} (SI units)",
                 node.lower.span.to(node.upper.span))
        return None
    integral = ir.IntegralDef(sym.name, value, lower, upper, node.span)
    ck.record(sym.scope, ck.mech.integrals, sym.name, integral)
    return integral
