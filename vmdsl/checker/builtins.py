"""The builtin functions: one table (:data:`BUILTINS`) of name, arity, argument kinds, result
rule, the IR ops a call becomes, and the words docs/language.md shows.

Adding a builtin is one :class:`Builtin` entry here (with its rule, when no existing rule fits),
its row in docs/language.md's table (``tests/test_builtins.py`` compares the two) and a test
case; plus an evaluation and kernel entry only when its ``ops`` are new (the ops a table entry
names are what :mod:`vmdsl.evaluate` and the lowering must implement).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, NamedTuple, Sequence

from .. import ir
from .. import nodes as n
from ..ir import ANY, AXIS, FRAME, PLANE, POINT, SCALAR, T_POINT, T_TRANSFORM, VECTOR, Type, Var
from ..units import LENGTH, NONE, TIME, Dim, format_dim
from .operators import mul_dim, same_dim
from .report import error_value

if TYPE_CHECKING:
    from .typer import Typer

Rule = Callable[["Typer", n.Call, list[ir.E]], ir.E]


class Takes(NamedTuple):
    """What an argument position accepts (type kinds) and, when it gets something else, the
    message after ``f() `` and a hint by the wrong kind."""

    kinds: tuple[str, ...]
    words: str
    hints: tuple[tuple[str, str], ...] = ()


class Builtin(NamedTuple):
    """One builtin function. ``takes`` gives the argument kinds by position, the last one
    repeating (empty: the rule checks them); the ``rule`` then computes the result's type,
    dimension and variability (or reports E300/E301/E302/E303) from arguments of the right
    kinds. ``usage``, ``arguments`` and ``result`` are docs/language.md's table row."""

    name: str
    arity: Sequence[int]  # the accepted numbers of arguments
    takes: tuple[Takes, ...]
    rule: Rule
    ops: tuple[str, ...]  # the ir.Op names a call can become
    usage: tuple[str, ...]  # "min(a, b, ...)"
    arguments: str
    result: str
    arity_words: str | None = None  # "takes 3 lengths or one vector": replaces the counted message
    guard_only: bool = False  # only guards may use it (E305): it depends on the run


NUMBERS = Takes((SCALAR,), "takes numbers")
POINTS_HINT = "the distance between points is norm(p - q)"
A_VECTOR = Takes((VECTOR,), "takes a vector first")


def at_least(k: int) -> range:
    return range(k, 1000)


# ---------------------------------------------------------------- result rules


def common_dim(t: "Typer", node: n.Call, args: list[ir.E], words: str):
    """The one dimension of scalar arguments (ANY when all are zero), or None after an error;
    ``words`` formats the message with the two dimensions. Emits: E300."""
    dim = ANY
    for a, src in zip(args, node.args):
        if a.type.dim != ANY:
            if dim != ANY and a.type.dim != dim:
                t.error("E300", words.format(f=node.func, a=format_dim(dim), b=format_dim(a.type.dim)),
                        src.value.span)
                return None
            dim = a.type.dim
    return dim


def same_as_argument(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    return t.fold(ir.Op(args[0].type, args[0].var, node.span, node.func, tuple(args)))


def chain_of_one_dimension(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """``min(a, b, c)`` as ``min(min(a, b), c)``, all of one dimension."""
    dim = common_dim(t, node, args, "{f}() of [{a}] and [{b}]")
    if dim is None:
        return error_value(node.span)
    e: ir.E = args[0]
    for a in args[1:]:
        e = ir.Op(Type(SCALAR, dim), max(e.var, a.var), node.span, node.func, (e, a))
    return t.fold(e) if isinstance(e, ir.Op) else e


def clamp(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """``min(max(x, lo), hi)``, all of one dimension. Emits: E300."""
    x, lo, hi = args
    if not (same_dim(x, lo) and same_dim(x, hi)):
        t.error("E300", "clamp() needs three values of one dimension", node.span)
        return error_value(node.span)
    low = ir.Op(x.type, max(x.var, lo.var), node.span, "max", (x, lo))
    return t.fold(ir.Op(x.type, max(low.var, hi.var), node.span, "min", (low, hi)))


def square_root(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """Half the dimension's powers. Emits: E301."""
    (a,) = args
    dim = a.type.dim
    if dim != ANY:
        root = dim.root(2)
        if root is None:
            t.error("E301", f"sqrt() of [{format_dim(dim)}] has no dimension with integer powers",
                    node.args[0].value.span)
            return error_value(node.span)
        dim = root
    return t.fold(ir.Op(Type(SCALAR, dim), a.var, node.span, "sqrt", (a,)))


def dimensionless(what: str) -> Rule:
    """A dimensionless function of a dimensionless number (an angle is one)."""

    def rule(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
        """Emits: E301."""
        (a,) = args
        if a.type.dim not in (ANY, NONE):
            t.error("E301", f"{node.func}() takes {what}, got [{format_dim(a.type.dim)}]", node.args[0].value.span)
            return error_value(node.span)
        return t.fold(ir.Op(Type(SCALAR, NONE), a.var, node.span, node.func, (a,)))

    return rule


def angle_of(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """``atan2(y, x)``: an angle from two scalars of one dimension. Emits: E300."""
    if not same_dim(*args):
        t.error("E300", f"atan2() of [{format_dim(args[0].type.dim)}] and [{format_dim(args[1].type.dim)}]",
                node.span)
        return error_value(node.span)
    return t.fold(ir.Op(Type(SCALAR, NONE), max(a.var for a in args), node.span, "atan2", tuple(args)))


def length_of(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    (a,) = args
    return t.fold(ir.Op(Type(SCALAR, a.type.dim), a.var, node.span, "norm", (a,)))


def distance(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """``dist(p, q)``: the length of ``p - q`` [m]."""
    a, b = args
    var = max(a.var, b.var)
    gap = ir.Op(Type(VECTOR, LENGTH), var, node.span, "pdiff", (a, b))
    return ir.Op(Type(SCALAR, LENGTH), var, node.span, "norm", (gap,))


def dot_product(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """Of two vectors (product of the dimensions), or a vector's component along an axis."""
    a, b = args
    if b.type.kind == AXIS:
        return ir.Op(Type(SCALAR, a.type.dim), max(a.var, b.var), node.span, "dot", (a, b))
    return t.fold(ir.Op(Type(SCALAR, mul_dim(a, b)), max(a.var, b.var), node.span, "dot", (a, b)))


def projection(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    v, target = args
    op = "proj_axis" if target.type.kind == AXIS else "proj_plane"
    return ir.Op(v.type, max(v.var, target.var), node.span, op, (v, target))


def derivative(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """The time derivative: dimension / s; a point's is a velocity [m/s]."""
    (a,) = args
    kind = VECTOR if a.type.kind in (VECTOR, POINT) else SCALAR
    dim = LENGTH if a.type.kind == POINT else a.type.dim
    dim = dim / TIME if isinstance(dim, Dim) else dim
    return ir.Op(Type(kind, dim), Var.STATE, node.span, "rate", (a,))


def frozen_point(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """The point where it is when the context starts. Emits: E302."""
    (a,) = args
    if t.names.depends_on_mass(a):
        t.error("E302", "initial() needs a point that does not depend on virtual masses or refs",
                node.args[0].value.span)
        return error_value(node.span)
    return ir.Op(T_POINT, Var.PARAM, node.span, "initial", (a,))


def translation(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """``move(x, y, z)`` or ``move(v)``: a fixed translation by lengths. Emits: E302, E301, E303."""
    if len(args) == 3:
        for a, src in zip(args, node.args):
            if a.type.kind != SCALAR:
                t.error("E302", f"{node.func}() takes numbers, got {t.tdesc(a)}", src.value.span)
                return error_value(node.span)
        dim = common_dim(t, node, args, "{f}() arguments have different dimensions: [{a}] and [{b}]")
        if dim is None:
            return error_value(node.span)
        vec = t.fold(ir.Op(Type(VECTOR, dim), max(a.var for a in args), node.span, "vector", tuple(args)))
    else:
        vec = args[0]
    if vec.type.kind == ir.ERROR:
        return vec
    if vec.type.kind != VECTOR or vec.type.dim not in (ANY, LENGTH):
        t.error("E301", f"move() takes lengths [m], got {t.tdesc(vec)}", node.span, hint="e.g. move(0, 0, 0.1 m)")
        return error_value(node.span)
    if vec.var == Var.STATE:
        t.error("E303", f"a frame offset must not depend on {t.names.state_cause(vec)}", node.span)
        return error_value(node.span)
    return ir.Op(T_TRANSFORM, vec.var, node.span, "move", (vec,))


def rotation(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """A fixed rotation about one axis by an angle. Emits: E301, E303."""
    (a,) = args
    if a.type.dim not in (ANY, NONE):
        t.error("E301", f"{node.func}() takes an angle (deg or rad), got [{format_dim(a.type.dim)}]",
                node.args[0].value.span)
        return error_value(node.span)
    if a.var == Var.STATE:
        t.error("E303", f"a frame rotation must not depend on {t.names.state_cause(a)}", node.span)
        return error_value(node.span)
    return ir.Op(T_TRANSFORM, a.var, node.span, node.func, (a,))


def roll_pitch_yaw(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """A fixed rotation by three angles (URDF convention). Emits: E301, E303."""
    for a, src in zip(args, node.args):
        if a.type.dim not in (ANY, NONE):
            t.error("E301", f"rpy() takes angles, got [{format_dim(a.type.dim)}]", src.value.span)
            return error_value(node.span)
        if a.var == Var.STATE:
            t.error("E303", f"a frame rotation must not depend on {t.names.state_cause(a)}", src.value.span)
            return error_value(node.span)
    return ir.Op(T_TRANSFORM, max(a.var for a in args), node.span, "rpy", tuple(args))


def rotation_vector(t: "Typer", node: n.Call, args: list[ir.E]) -> ir.E:
    """The rotation vector turning frame F onto frame G [rad] (world axes): a state value, as
    the kernel computes it from the frames' axes."""
    F, G = args
    return ir.Op(Type(VECTOR, NONE), Var.STATE, node.span, "rotvec", (F, G))


# ---------------------------------------------------------------- the table

_ANGLE = dimensionless("an angle or a number")
_NUMBER = dimensionless("a dimensionless number")
_MINMAX = ("two or more scalars of one dimension", "that dimension")
_TRIG = ("an angle (dimensionless)", "dimensionless")
_TRANSCENDENTAL = ("dimensionless", "dimensionless")
_ROTATION = ("an angle", "a transform")

TABLE: tuple[Builtin, ...] = (
    Builtin("abs", (1,), (NUMBERS,), same_as_argument, ("abs",), ("abs(x)",), "a scalar", "same dimension"),
    Builtin("min", at_least(2), (NUMBERS,), chain_of_one_dimension, ("min",), ("min(a, b, ...)",), *_MINMAX),
    Builtin("max", at_least(2), (NUMBERS,), chain_of_one_dimension, ("max",), ("max(a, b, ...)",), *_MINMAX),
    Builtin("sqrt", (1,), (NUMBERS,), square_root, ("sqrt",), ("sqrt(x)",),
            "a scalar whose dimension has even powers", "half the powers: `sqrt(4 m^2)` is [m]"),
    Builtin("sin", (1,), (NUMBERS,), _ANGLE, ("sin",), ("sin(a)",), *_TRIG),
    Builtin("cos", (1,), (NUMBERS,), _ANGLE, ("cos",), ("cos(a)",), *_TRIG),
    Builtin("tan", (1,), (NUMBERS,), _ANGLE, ("tan",), ("tan(a)",), *_TRIG),
    Builtin("tanh", (1,), (NUMBERS,), _NUMBER, ("tanh",), ("tanh(x)",), *_TRANSCENDENTAL),
    Builtin("exp", (1,), (NUMBERS,), _NUMBER, ("exp",), ("exp(x)",), *_TRANSCENDENTAL),
    Builtin("log", (1,), (NUMBERS,), _NUMBER, ("log",), ("log(x)",), *_TRANSCENDENTAL),
    Builtin("atan2", (2,), (NUMBERS,), angle_of, ("atan2",), ("atan2(y, x)",),
            "two scalars of one dimension", "an angle [rad]"),
    Builtin("clamp", (3,), (NUMBERS,), clamp, ("max", "min"), ("clamp(x, lo, hi)",),
            "three scalars of one dimension", "that dimension"),
    Builtin("norm", (1,), (Takes((VECTOR,), "takes a vector", ((POINT, POINTS_HINT),)),), length_of, ("norm",),
            ("norm(v)",), "a vector", "a scalar of its dimension"),
    Builtin("dist", (2,), (Takes((POINT,), "takes a point first"), Takes((POINT,), "takes a point second")),
            distance, ("pdiff", "norm"), ("dist(p, q)",), "two points", "the distance between them [m]"),
    Builtin("dot", (2,), (A_VECTOR, Takes((VECTOR, AXIS), "takes a vector or an axis second")), dot_product,
            ("dot",), ("dot(a, b)",), "two vectors / a vector and an axis",
            "product of the dimensions / the component along the axis"),
    Builtin("proj", (2,), (A_VECTOR, Takes((AXIS, PLANE), "projects onto an axis (task.y) or a plane (task.yz)")),
            projection, ("proj_axis", "proj_plane"), ("proj(v, target)",), "a vector and an axis or a plane",
            "the vector's projection, same dimension"),
    Builtin("rate", (1,), (Takes((SCALAR, VECTOR, POINT), "takes a number, a vector or a point"),), derivative,
            ("rate",), ("rate(x)",), "a scalar, a vector or a point",
            "its time derivative: dimension / s (a point gives a velocity [m/s]); **guards only**", guard_only=True),
    Builtin("initial", (1,), (Takes((POINT,), "takes a point"),), frozen_point, ("initial",), ("initial(p)",),
            "a point", "a fixed point (see [points](#points))"),
    Builtin("move", (1, 3), (), translation, ("vector", "move"), ("move(x, y, z)", "move(v)"), "lengths",
            "a transform", arity_words="takes 3 lengths or one vector"),
    Builtin("rot_x", (1,), (NUMBERS,), rotation, ("rot_x",), ("rot_x(a)",), *_ROTATION),
    Builtin("rot_y", (1,), (NUMBERS,), rotation, ("rot_y",), ("rot_y(a)",), *_ROTATION),
    Builtin("rot_z", (1,), (NUMBERS,), rotation, ("rot_z",), ("rot_z(a)",), *_ROTATION),
    Builtin("rpy", (3,), (NUMBERS,), roll_pitch_yaw, ("rpy",), ("rpy(roll, pitch, yaw)",), "three angles",
            "a transform"),
    Builtin("rotvec", (2,), (Takes((FRAME,), "takes two frames"),), rotation_vector, ("rotvec",),
            ("rotvec(F, G)",), "two frames",
            "the rotation vector [rad] turning `F` onto `G` (world axes; its norm is the angle between them)"),
)

BUILTINS: dict[str, Builtin] = {b.name: b for b in TABLE}  # the registry: every lookup reads it
GUARD_ONLY_OPS = {op: b.name for b in TABLE if b.guard_only for op in b.ops}  # op -> the builtin it comes from


def call_builtin(t: "Typer", builtin: Builtin, node: n.Call, args: list[ir.E]) -> ir.E:
    """A call with typed arguments (none an error): its arity, its argument kinds, then its
    rule. Emits: E205, E302."""
    count = len(args)
    if count not in builtin.arity:
        if builtin.arity_words is not None:
            t.error("E205", f"{node.func}() {builtin.arity_words}, got {count} arguments", node.span)
        else:
            lo, hi = min(builtin.arity), max(builtin.arity)
            want = f"{lo}" if lo == hi else (f"at least {lo}" if hi > 99 else f"{lo} to {hi}")
            t.error("E205", f"{node.func}() takes {want} argument{'s' if hi != 1 else ''}, got {count}", node.span)
        return error_value(node.span)
    takes = builtin.takes
    for i, (a, src) in enumerate(zip(args, node.args)):
        want = takes[min(i, len(takes) - 1)] if takes else None
        if want is not None and a.type.kind not in want.kinds:
            t.error("E302", f"{node.func}() {want.words}, got {t.tdesc(a)}", src.value.span,
                    hint=dict(want.hints).get(a.type.kind))
            return error_value(node.span)
    return builtin.rule(t, node, args)
