"""Typing rules of the operators (``not``, ``-x``, ``and``, ``<``, ``+``, ``*``, ``/``, ``^``):
each function takes the typer, the syntax node and the typed operands (none of them an error)
and returns the typed result, or an error value after a diagnostic."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .. import ir
from .. import nodes as n
from ..ir import ANY, BOOL, ERROR, FRAME, POINT, SCALAR, T_BOOL, T_POINT, TRANSFORM, VECTOR, Type
from ..units import LENGTH, NONE, format_dim
from .report import error_value

if TYPE_CHECKING:
    from .typer import Typer

COMPARISONS = {"<": "lt", "<=": "le", ">": "gt", ">=": "ge", "==": "eq", "!=": "ne"}


def same_dim(a: ir.E, b: ir.E) -> bool:
    return a.type.dim == ANY or b.type.dim == ANY or a.type.dim == b.type.dim


def mul_dim(a: ir.E, b: ir.E):
    if a.type.dim == ANY or b.type.dim == ANY:
        return ANY
    return a.type.dim * b.type.dim


def unit_hint(a: ir.E, b: ir.E) -> str | None:
    """'give the number a unit' when one side is a plain number."""
    for e in (a, b):
        if isinstance(e, ir.Const) and e.type.dim == NONE:
            other = b if e is a else a
            return f"give the number a unit: {e.value:g} {format_dim(other.type.dim)}"
    return None


def unary(t: "Typer", node: n.UnaryOp, a: ir.E) -> ir.E:
    """``not c``, ``-x``, ``+x``. Emits: E302."""
    if a.type.kind == ERROR:
        return a
    if node.op == "not":
        if a.type.kind != BOOL:
            t.error("E302", f"'not' needs a condition, got {t.tdesc(a)}", node.operand.span)
            return error_value(node.span)
        return t.fold(ir.Op(T_BOOL, a.var, node.span, "not", (a,)))
    if a.type.kind not in (SCALAR, VECTOR):
        t.error("E302", f"cannot negate {t.tdesc(a)}", node.span)
        return error_value(node.span)
    if node.op == "+":
        return a
    return t.fold(ir.Op(a.type, a.var, node.span, "neg", (a,)))


def binary(t: "Typer", node: n.BinOp, a: ir.E, b: ir.E) -> ir.E:
    op = node.op
    if op in ("and", "or"):
        return logic(t, node, a, b)
    if op in COMPARISONS:
        return compare(t, node, a, b)
    if op in ("+", "-"):
        return additive(t, node, a, b)
    return {"*": multiply, "/": divide, "^": power}[op](t, node, a, b)


def logic(t: "Typer", node: n.BinOp, a: ir.E, b: ir.E) -> ir.E:
    """``and``, ``or`` of conditions. Emits: E302."""
    ta, tb = a.type.kind, b.type.kind
    if ta != BOOL or tb != BOOL:
        bad = node.left if ta != BOOL else node.right
        t.error("E302", f"'{node.op}' joins conditions, got {t.tdesc(a if ta != BOOL else b)}", bad.span)
        return error_value(node.span)
    return t.fold(ir.Op(T_BOOL, max(a.var, b.var), node.span, node.op, (a, b)))


def compare(t: "Typer", node: n.BinOp, a: ir.E, b: ir.E) -> ir.E:
    """``<`` ``<=`` ``>`` ``>=`` ``==`` ``!=`` of two scalars of one dimension. Emits: E302, E300."""
    ta, tb = a.type.kind, b.type.kind
    if ta != SCALAR or tb != SCALAR:
        bad, be = (node.left, a) if ta != SCALAR else (node.right, b)
        hint = "compare one component: p1.z, or a length: norm(p1 - p2)" if be.type.kind in (
            VECTOR, POINT) else None
        t.error("E302", f"'{node.op}' compares numbers, got {t.tdesc(be)}", bad.span, hint=hint)
        return error_value(node.span)
    if not same_dim(a, b):
        t.error("E300", f"cannot compare [{format_dim(a.type.dim)}] with [{format_dim(b.type.dim)}]",
                node.span, hint=unit_hint(a, b))
        return error_value(node.span)
    return t.fold(ir.Op(T_BOOL, max(a.var, b.var), node.span, COMPARISONS[node.op], (a, b)))


def additive(t: "Typer", node: n.BinOp, a: ir.E, b: ir.E) -> ir.E:
    """``+``, ``-``: numbers and vectors of one dimension; point +- vector; point - point.
    Emits: E302, E300."""
    op, var = node.op, max(a.var, b.var)
    ta, tb = a.type.kind, b.type.kind
    if ta == POINT and tb == POINT:
        if op == "+":
            t.error("E302", "cannot add two points; subtract them to get a vector", node.span)
            return error_value(node.span)
        return ir.Op(Type(VECTOR, LENGTH), var, node.span, "pdiff", (a, b))
    if ta == POINT and tb == VECTOR:
        if b.type.dim not in (ANY, LENGTH):
            t.error("E300", f"cannot move a point by [{format_dim(b.type.dim)}]; a displacement is [m]",
                    node.right.span)
            return error_value(node.span)
        return ir.Op(T_POINT, var, node.span, "padd" if op == "+" else "psub", (a, b))
    if ta == VECTOR and tb == POINT and op == "+":
        if a.type.dim not in (ANY, LENGTH):
            t.error("E300", f"cannot move a point by [{format_dim(a.type.dim)}]", node.left.span)
            return error_value(node.span)
        return ir.Op(T_POINT, var, node.span, "padd", (b, a))
    if ta == tb and ta in (SCALAR, VECTOR):
        if not same_dim(a, b):
            verb = "add" if op == "+" else "subtract"
            t.error("E300", f"cannot {verb} [{format_dim(b.type.dim)}] {'to' if op == '+' else 'from'} "
                    f"[{format_dim(a.type.dim)}]", node.span, hint=unit_hint(a, b))
            return error_value(node.span)
        dim = a.type.dim if a.type.dim != ANY else b.type.dim
        return t.fold(ir.Op(Type(ta, dim), var, node.span, "add" if op == "+" else "sub", (a, b)))
    t.error("E302", f"cannot {'add' if op == '+' else 'subtract'} {t.tdesc(b)} "
            f"{'to' if op == '+' else 'from'} {t.tdesc(a)}", node.span)
    return error_value(node.span)


def multiply(t: "Typer", node: n.BinOp, a: ir.E, b: ir.E) -> ir.E:
    """``*``: numbers, scalar * vector, frame * transform. Emits: E302."""
    var = max(a.var, b.var)
    ta, tb = a.type.kind, b.type.kind
    if ta == FRAME and tb == TRANSFORM or ta == TRANSFORM and tb == TRANSFORM:
        return ir.Op(Type(ta), var, node.span, "compose", (a, b))
    if ta == SCALAR and tb == SCALAR:
        return t.fold(ir.Op(Type(SCALAR, mul_dim(a, b)), var, node.span, "mul", (a, b)))
    if {ta, tb} == {SCALAR, VECTOR}:
        s, v = (a, b) if ta == SCALAR else (b, a)
        return t.fold(ir.Op(Type(VECTOR, mul_dim(s, v)), var, node.span, "scale", (s, v)))
    hint = "use dot(a, b) for the scalar product" if ta == tb == VECTOR else (
        "frames are composed with transforms: frame * move(...) * rot_z(...)" if FRAME in (ta, tb) else None)
    t.error("E302", f"cannot multiply {t.tdesc(a)} by {t.tdesc(b)}", node.span, hint=hint)
    return error_value(node.span)


def divide(t: "Typer", node: n.BinOp, a: ir.E, b: ir.E) -> ir.E:
    """``/``: a number or a vector by a number. Emits: E302, E308."""
    ta, tb = a.type.kind, b.type.kind
    if tb != SCALAR or ta not in (SCALAR, VECTOR):
        t.error("E302", f"cannot divide {t.tdesc(a)} by {t.tdesc(b)}", node.span)
        return error_value(node.span)
    if isinstance(b, ir.Const) and b.value == 0:
        t.error("E308", "division by zero", node.right.span)
        return error_value(node.span)
    dim = ANY if a.type.dim == ANY else (a.type.dim / b.type.dim if b.type.dim != ANY else a.type.dim)
    return t.fold(ir.Op(Type(ta, dim), max(a.var, b.var), node.span, "div" if ta == SCALAR else "vdiv", (a, b)))


def power(t: "Typer", node: n.BinOp, a: ir.E, b: ir.E) -> ir.E:
    """``^``: a number to a constant power; integer powers for a dimensioned base. Emits: E302, E307."""
    var = max(a.var, b.var)
    if a.type.kind != SCALAR:
        t.error("E302", f"cannot raise {t.tdesc(a)} to a power", node.left.span)
        return error_value(node.span)
    if not (isinstance(b, ir.Const) and b.type.kind == SCALAR and b.type.dim in (ANY, NONE)):
        t.error("E307", "an exponent must be a dimensionless constant", node.right.span)
        return error_value(node.span)
    k = float(b.value)
    if a.type.dim in (ANY, NONE):
        return t.fold(ir.Op(a.type, var, node.span, "pow", (a, b)))
    if not k.is_integer():
        t.error("E307", f"[{format_dim(a.type.dim)}] can only be raised to an integer power", node.right.span,
                hint="use sqrt() for square roots")
        return error_value(node.span)
    return t.fold(ir.Op(Type(SCALAR, a.type.dim ** int(k)), var, node.span, "pow", (a, b)))
