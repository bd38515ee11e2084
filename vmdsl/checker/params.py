"""Checks of ``param``, ``let`` and ``paramset`` declarations, and of a value given for a param
(by a paramset or ``--set``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .. import ir
from .. import nodes as n
from ..diagnostics import did_you_mean
from ..ir import ANY, ERROR, SCALAR, T_ERROR, VECTOR, Type, Var
from ..source import Span
from ..units import NONE, Dim, describe, format_dim
from .report import Report

if TYPE_CHECKING:
    from .core import Checker
    from .scope import Sym


def unit_suffix(dim) -> str:
    """`` N/m`` after a value in SI units, nothing for a dimensionless one."""
    return "" if not isinstance(dim, Dim) or dim == NONE else f" {format_dim(dim)}"


def quantity(value: float, dim) -> str:
    return f"{value:g}{unit_suffix(dim)}"


def check_param(ck: "Checker", sym: "Sym"):
    """``param k = 100 N/m in [0 N/m, 1000 N/m]``: a constant default within its bounds.
    Emits: E303, E302, E701, E700."""
    node: n.ParamDecl = sym.node
    value = ck.expr(node.value, ck.globals if sym.scope is None else sym.scope)
    if value.type.kind == ERROR:
        return value
    if value.var != Var.CONST or value.type.kind not in (SCALAR, VECTOR):
        if value.type.kind in (SCALAR, VECTOR):
            ck.error("E303", f"the default of param '{node.name}' must be a constant", node.value.span,
                     hint=f"for a value computed from other params use 'let {node.name} = ...'")
        else:
            ck.error("E302", f"param '{node.name}' must be a number or a vector, not a {value.type.kind}",
                     node.value.span, hint="points, frames and masses are declared with point, frame, mass")
        return ir.Const(T_ERROR, Var.CONST, node.span, 0.0)
    dim = value.type.dim if value.type.dim != ANY else NONE
    typ = Type(value.type.kind, dim)
    default = value.value if isinstance(value, ir.Const) else 0.0
    lower = upper = None
    if node.lower is not None and typ.kind != SCALAR:
        ck.error("E701", f"only scalar params have bounds; '{node.name}' is a {typ.kind}",
                 node.lower.span.to(node.upper.span))
    elif node.lower is not None:
        lower = check_bound(ck, node, node.lower, typ)
        upper = check_bound(ck, node, node.upper, typ)
        if lower is not None and upper is not None:
            if lower > upper:
                ck.error("E701", f"bounds of '{node.name}' are reversed: {lower:g} > {upper:g} (SI units)",
                         node.lower.span.to(node.upper.span))
                lower = upper = None
            elif not lower <= default <= upper:
                ck.error("E700", f"'{node.name}' = {quantity(default, dim)} is outside its bounds "
                         f"[{lower:g}, {upper:g}]{unit_suffix(dim)}", node.value.span)
        if lower is None or upper is None:  # a bad bound was reported: check no bounds at all
            lower = upper = None
    param = ir.Param(node.name, typ, default, lower, upper, node.span, origin=node.span.source.name)
    ck.record(sym.scope or ck.globals, ck.mech.params, node.name, param)
    return param


def check_bound(ck: "Checker", node: n.ParamDecl, expr: n.Expr, typ: Type) -> float | None:
    """One bound of a scalar param [SI], or None after an error. Emits: E701, E301."""
    e = ck.expr(expr, ck.globals)
    if e.type.kind == ERROR:
        return None
    if not isinstance(e, ir.Const) or e.type.kind != SCALAR or typ.kind != SCALAR:
        ck.error("E701", "bounds must be constant numbers", expr.span)
        return None
    if e.type.dim not in (ANY, typ.dim):
        ck.error("E301", f"bound of '{node.name}' is {describe(e.type.dim)}, the param is "
                 f"{describe(typ.dim)}", expr.span)
        return None
    return float(e.value)


def check_let(ck: "Checker", sym: "Sym"):
    """``let d = ...``: any expression, inlined where it is used."""
    node: n.LetDecl = sym.node
    value = ck.expr(node.value, sym.scope)
    ck.record(sym.scope, ck.mech.lets, sym.name, ir.Let(sym.name, value, node.span))
    return value


def check_paramset(ck: "Checker", sym: "Sym"):
    """``paramset sim { k = 150 N/m }``: values for declared params. Emits: E201, E704, E702."""
    node: n.ParamSet = sym.node
    values: dict[str, object] = {}
    seen: set[str] = set()
    for a in node.items:
        if a.name in seen:
            ck.error("E201", f"paramset '{node.name}' sets '{a.name}' twice", a.name_span)
        seen.add(a.name)
        target = ck.names.lookup(a.name, ck.globals)
        if target is None or target.kind != "param":
            if target is not None and target.kind == "let":
                ck.error("E704", f"'{a.name}' is a let, computed from other params; set those instead",
                         a.name_span)
            else:
                declared = [s for s, v in ck.globals.symbols.items() if v.kind == "param"]
                ck.error("E702", f"paramset '{node.name}' sets '{a.name}', which is not a param",
                         a.name_span, hint=did_you_mean(a.name, declared))
            ck.expr(a.value, ck.globals)
            continue
        param = ck.check_sym(target)
        value = ck.expr(a.value, ck.globals)
        if not isinstance(param, ir.Param) or value.type.kind == ERROR:
            continue
        checked = param_value(ck.report, param, value, a.value.span, f"paramset '{node.name}'")
        if checked is not None:
            values[a.name] = checked
    ck.mech.paramsets[node.name] = values
    return values


def param_value(report: Report, param: ir.Param, value: ir.E, span: Span, where: str):
    """A constant value for ``param`` (from a paramset or --set), or None after an error.
    Emits: E303, E302, E301, E700."""
    if not isinstance(value, ir.Const):
        report.error("E303", f"{where}: the value of '{param.name}' must be a constant", span)
        return None
    if value.type.kind != param.type.kind:
        report.error("E302", f"{where}: '{param.name}' is a {param.type.kind}, got a {value.type.kind}", span)
        return None
    if value.type.dim not in (ANY, param.type.dim):
        report.error("E301", f"{where}: '{param.name}' is {describe(param.type.dim)}, got "
                     f"{describe(value.type.dim)}", span)
        return None
    v = value.value
    if param.type.kind == SCALAR and param.lower is not None and not param.lower <= v <= param.upper:
        report.error("E700", f"{where}: '{param.name}' = {quantity(v, param.type.dim)} is outside its "
                     f"bounds [{param.lower:g}, {param.upper:g}]{unit_suffix(param.type.dim)}", span)
        return None
    return v
