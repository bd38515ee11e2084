"""Checks of ``frame``, ``point`` and ``ref`` declarations."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .. import ir
from .. import nodes as n
from ..ir import ERROR, FRAME, POINT, VECTOR, Var

if TYPE_CHECKING:
    from .core import Checker
    from .scope import Sym

FRAME_HINT = ("frames are built from world, a robot frame or another frame: "
              "'world * move(0.4 m, 0, 0)', 'arm.flange * rot_z(-45 deg)'")


def typed_value(ck: "Checker", sym: "Sym", want: str, hint) -> ir.E | None:
    """The checked value of a ``frame`` or ``point`` declaration, or None after an error;
    ``hint`` is a string, or a function of the wrong value's type kind. Emits: E302."""
    node = sym.node
    value = ck.expr(node.value, sym.scope)
    if value.type.kind == ERROR:
        return None
    if value.type.kind != want:
        ck.error("E302", f"{want} '{node.name}' needs a {want}, got {ck.typer.tdesc(value)}", node.value.span,
                 hint=hint(value.type.kind) if callable(hint) else hint)
        return None
    ck.typer.guard_only(value, f"{want} '{node.name}'")
    return value


def check_frame(ck: "Checker", sym: "Sym"):
    """``frame task = world * move(...)``: fixed, or moving with the robot."""
    node: n.FrameDecl = sym.node
    value = typed_value(ck, sym, FRAME, FRAME_HINT)
    if value is None:
        return None
    frame = ir.FrameDef(sym.name, value, value.var == Var.STATE, node.span)
    ck.record(sym.scope, ck.mech.frames, sym.name, frame)
    return frame


def _point_hint(kind: str) -> str | None:
    return "a vector becomes a point in a frame: world(0, 0.4, 0) m or task(...)" if kind == VECTOR else None


def check_point(ck: "Checker", sym: "Sym"):
    """``point tip = arm.flange(0, 0, 0.1) m``."""
    node: n.PointDecl = sym.node
    value = typed_value(ck, sym, POINT, _point_hint)
    if value is None:
        return None
    point = ir.PointDef(sym.name, value, node.span)
    ck.record(sym.scope, ck.mech.points, sym.name, point)
    return point


def check_ref(ck: "Checker", sym: "Sym"):
    """``ref target = home``: a point bound per mode, with an optional default."""
    node: n.RefDecl = sym.node
    default = None
    if node.default is not None:
        default = ck.typer.point_expr(node.default, sym.scope, f"ref '{node.name}'")
        if default is None:  # reported: the modes do not report it unbound as well
            ck.report.failed.add(sym.name)
    ref = ir.RefDef(sym.name, default, node.span)
    ck.record(sym.scope, ck.mech.refs, sym.name, ref)
    return ref


def reached(mech: ir.CheckedMechanism, e: ir.E, names: dict, seen: set | None = None) -> set[str]:
    """The entries of ``names`` (the mechanism's refs, or its masses) whose points an expression
    depends on, directly or through named points."""
    seen = set() if seen is None else seen
    out = set()
    for sub in ir.walk(e):
        if isinstance(sub, ir.PointRef) and sub.name not in seen:
            seen.add(sub.name)
            if sub.name in names:
                out.add(sub.name)
            elif sub.name in mech.points:
                out |= reached(mech, mech.points[sub.name].expr, names, seen)
    return out
