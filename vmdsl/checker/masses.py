"""Checks of ``mass`` declarations: a virtual mass, its motion in a fixed frame, its fixed
coordinates and the point it starts near."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .. import ir
from .. import nodes as n
from ..ir import ANY, AXIS, ERROR, FRAME, PLANE, SCALAR, Type, Var
from ..units import LENGTH, MASS, NONE

if TYPE_CHECKING:
    from .core import Checker
    from .scope import Scope, Sym

MOTIONS = {  # motion kind -> the target's type, the statement in words
    "free": (FRAME, "'free in <frame>'"),
    "along": (AXIS, "'slides along <frame>.<axis>' (task.y)"),
    "within": (PLANE, "'slides in <frame>.<plane>' (task.yz)"),
}


def check_mass(ck: "Checker", sym: "Sym"):
    """``mass m1 = 0.5 kg slides along task.y at (0, _, -0.1) m near tip``. Emits: E308, E302."""
    node: n.MassDecl = sym.node
    scope = sym.scope
    mass = ck.expr(node.mass, scope)
    ok = ck.typer.expect_quantity(mass, MASS, node.mass.span, f"mass of '{node.name}'", max_var=Var.PARAM)
    mass_value = ck.default_value(mass) if ok else None
    if mass_value is not None and mass_value <= 0:
        ck.error("E308", f"the mass of '{node.name}' must be positive, got {mass_value:g} kg"
                 + ("" if isinstance(mass, ir.Const) else " (with the params' defaults)"), node.mass.span)
    motion = node.motion
    target = ck.expr(motion.target, scope)
    frame_name, free = None, ()
    want, words = MOTIONS[motion.kind]
    if target.type.kind != ERROR:
        if target.type.kind != want:
            ck.error("E302", f"{words} needs {'an' if want == AXIS else 'a'} {want}, "
                     f"got {ck.typer.tdesc(target)}", motion.target.span)
        else:
            frame_expr = target if want == FRAME else target.args[0]
            frame_name = ck.typer.frame_name(frame_expr)
            if target.var == Var.STATE:
                ck.error("E302", f"virtual mass '{node.name}' must move in a fixed frame; "
                         f"'{motion.target.span.text}' moves with the robot", motion.target.span,
                         hint="declare a frame fixed in the world (frame task = world * move(...))")
            elif frame_name is None and not scope.dry:
                ck.error("E302", f"virtual mass '{node.name}' needs a named frame or world", motion.target.span)
            if want == FRAME:
                free = (0, 1, 2)
            elif want == AXIS:
                free = (target.index,)
            else:
                free = tuple(i for i in range(3) if i != target.index)
    fixed: list = [None, None, None]
    for i in range(3):
        if i not in free:
            fixed[i] = ir.Const(Type(SCALAR, ANY), Var.CONST, None, 0.0)
    if node.at is not None:
        fixed = mass_position(ck, node, scope, free, fixed)
    near = None
    if node.near is not None:
        near = ck.typer.point_expr(node.near, scope, f"'near' of mass '{node.name}'")
        if near is not None and ck.names.depends_on_mass(near):
            ck.error("E302", f"'near' of mass '{node.name}' must not depend on a virtual mass",
                     node.near.span, hint="use a robot point or a fixed point")
            near = None
    if frame_name is None and not scope.dry:
        return None
    m = ir.MassDef(sym.name, mass, frame_name or "world", free, tuple(fixed), near, node.span)
    ck.record(scope, ck.mech.masses, sym.name, m)
    return m


def mass_position(ck: "Checker", node: n.MassDecl, scope: "Scope", free, fixed):
    """``at (0, _, -0.1) m``: the fixed coordinates [m], '_' for the free ones. Emits: E302, E306."""
    at = node.at
    axes = "xyz"
    if not isinstance(at, n.Vector):
        ck.error("E302", "'at' takes the mass's coordinates with '_' for the free ones, "
                 "e.g. at (0, _, -0.1) m", at.span)
        return fixed
    factor, udim = 1.0, NONE
    if at.unit:
        found = ck.typer.unit(at.unit, at.unit_span)
        if found is None:
            return fixed
        factor, udim = found
    out = list(fixed)
    for i, item in enumerate(at.items):
        if isinstance(item, n.Blank):
            if i not in free:
                want = ", ".join("_" if j in free else "v" for j in range(3))
                ck.error("E306", f"'{node.name}' cannot move along {axes[i]}: it {motion_words(free)}; "
                         f"write a fixed value there", item.span, hint=f"the pattern is ({want})")
            continue
        if i in free:
            ck.error("E306", f"'{node.name}' is free along {axes[i]}: write '_' there", item.span,
                     hint=f"{node.name} {motion_words(free)}")
            continue
        e = ck.expr(item, scope)
        if e.type.kind == ERROR:
            continue
        if at.unit:
            e = ck.typer.scale_const(e, factor, udim)
        if ck.typer.expect_quantity(e, LENGTH, item.span, f"coordinate {axes[i]} of '{node.name}'",
                                    max_var=Var.PARAM):
            out[i] = e
    return tuple(out)


def motion_words(free) -> str:
    if len(free) == 3:
        return "is free in 3D"
    if len(free) == 1:
        return f"slides along {'xyz'[free[0]]}"
    return f"slides in the {''.join('xyz'[i] for i in free)} plane"
