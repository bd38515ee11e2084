"""Evaluate CONST- and PARAM-level expressions in plain Python (no numpy, so ``vmdsl check``
starts fast).

``compile_expr(e, env)`` turns an IR expression into a closure of no arguments, so the
runtime can re-evaluate parameter-level values (gains, fixed points, frame placements)
whenever a parameter is set or a frame is shifted; the checker uses it to fold constants.

Values: scalars are floats; vectors, points, axes and plane normals tuples of 3 floats [m];
frames and transforms ``(R, p)`` with R a row-major tuple of 9 floats and p a 3-tuple [m];
conditions bools.
"""

from __future__ import annotations

import math
from typing import Callable, Protocol

from . import ir

Vec = tuple  # (x, y, z)
IDENTITY = ((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0))


class EvalError(ArithmeticError):
    """A value that cannot be computed (division by zero, sqrt of a negative, ...)."""


class Env(Protocol):
    def param(self, name: str) -> Callable[[], object]: ...
    def frame(self, name: str) -> Callable[[], tuple]: ...
    def point(self, name: str) -> Callable[[], Vec]: ...
    def robot_frame(self, e: ir.RobotFrame) -> Callable[[], tuple]: ...
    def initial(self, e: ir.Op) -> Callable[[], Vec]: ...


class ConstEnv:
    """An environment without parameters: only constants can be evaluated."""

    @staticmethod
    def _fail(what):
        def f():
            raise EvalError(f"{what} is not a constant")

        return f

    def param(self, name):
        return self._fail(f"parameter '{name}'")

    def frame(self, name):
        return self._fail(f"frame '{name}'")

    def point(self, name):
        return self._fail(f"point '{name}'")

    def robot_frame(self, e):
        return self._fail(f"robot frame '{e.frame}'")

    def initial(self, e):
        return self._fail("initial()")


CONST_ENV = ConstEnv()


def evaluate_const(e: ir.E):
    return compile_expr(e, CONST_ENV)()


# ---------------------------------------------------------------- small linear algebra


def matmul(A, B):
    return tuple(sum(A[3 * i + k] * B[3 * k + j] for k in range(3)) for i in range(3) for j in range(3))


def matvec(A, v):
    return (A[0] * v[0] + A[1] * v[1] + A[2] * v[2],
            A[3] * v[0] + A[4] * v[1] + A[5] * v[2],
            A[6] * v[0] + A[7] * v[1] + A[8] * v[2])


def transpose(A):
    return (A[0], A[3], A[6], A[1], A[4], A[7], A[2], A[5], A[8])


def column(A, j):
    return (A[j], A[3 + j], A[6 + j])


def rotation(axis: int, angle: float):
    c, s = math.cos(angle), math.sin(angle)
    if axis == 0:
        return (1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
    if axis == 1:
        return (c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
    return (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


def rpy(roll: float, pitch: float, yaw: float):
    """URDF convention: Rz(yaw) Ry(pitch) Rx(roll)."""
    return matmul(matmul(rotation(2, yaw), rotation(1, pitch)), rotation(0, roll))


def compose(A, B):
    """Placement product: frame A, then B expressed in A."""
    RA, pA = A
    RB, pB = B
    q = matvec(RA, pB)
    return matmul(RA, RB), (q[0] + pA[0], q[1] + pA[1], q[2] + pA[2])


def _vec(x):
    return isinstance(x, tuple)


def _lift(f):
    """Apply a binary scalar function elementwise, broadcasting scalars over vectors."""

    def g(a, b):
        if _vec(a) or _vec(b):
            a3 = a if _vec(a) else (a, a, a)
            b3 = b if _vec(b) else (b, b, b)
            return tuple(f(x, y) for x, y in zip(a3, b3))
        return f(a, b)

    return g


def _div(a, b):
    if b == 0 or (_vec(b) and 0 in b):
        raise EvalError("division by zero")
    return a / b


def _sqrt(a):
    if a < 0:
        raise EvalError(f"sqrt of a negative value ({a:g})")
    return math.sqrt(a)


def _log(a):
    if a <= 0:
        raise EvalError(f"log of a non-positive value ({a:g})")
    return math.log(a)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _norm(a):
    return math.sqrt(_dot(a, a))


def _pow(a, b):
    try:
        return a**b
    except ZeroDivisionError:
        raise EvalError("zero to a negative power") from None


_SCALAR1 = {
    "abs": abs, "sqrt": _sqrt, "sin": math.sin, "cos": math.cos, "tan": math.tan,
    "exp": math.exp, "log": _log, "tanh": math.tanh,
}

_BINARY = {
    "add": _lift(lambda a, b: a + b),
    "sub": _lift(lambda a, b: a - b),
    "mul": _lift(lambda a, b: a * b),
    "scale": _lift(lambda a, b: a * b),
    "div": _lift(_div),
    "vdiv": _lift(_div),
    "pdiff": _lift(lambda a, b: a - b),
    "padd": _lift(lambda a, b: a + b),
    "psub": _lift(lambda a, b: a - b),
    "lt": lambda a, b: a < b, "le": lambda a, b: a <= b, "gt": lambda a, b: a > b,
    "ge": lambda a, b: a >= b, "eq": lambda a, b: a == b, "ne": lambda a, b: a != b,
    "and": lambda a, b: bool(a) and bool(b), "or": lambda a, b: bool(a) or bool(b),
    "atan2": math.atan2,
    "dot": _dot,
    "proj_axis": lambda v, a: tuple(_dot(v, a) * x for x in a),
    "proj_plane": lambda v, nrm: tuple(x - _dot(v, nrm) * y for x, y in zip(v, nrm)),
    "pow": _pow,
    "compose": compose,
}


def compile_expr(e: ir.E, env: Env) -> Callable[[], object]:
    """A closure computing ``e`` from the environment's current values."""
    if isinstance(e, ir.Const):
        value = e.value
        return lambda: value
    if isinstance(e, ir.ParamRef):
        return env.param(e.name)
    if isinstance(e, ir.PointRef):
        return env.point(e.name)
    if isinstance(e, ir.FrameRef):
        return env.frame(e.name)
    if isinstance(e, ir.World):
        return lambda: IDENTITY
    if isinstance(e, ir.RobotFrame):
        return env.robot_frame(e)
    if not isinstance(e, ir.Op):
        raise EvalError(f"{type(e).__name__} cannot be evaluated before the robot moves")
    if e.op == "initial":
        return env.initial(e)
    args = [compile_expr(a, env) for a in e.args]
    op = e.op
    if op in _SCALAR1:
        f, (a,) = _SCALAR1[op], args
        return lambda: f(a())
    if op == "neg":
        (a,) = args

        def neg():
            v = a()
            return tuple(-x for x in v) if _vec(v) else -v

        return neg
    if op in _BINARY:
        f = _BINARY[op]
        a, b = args
        return lambda: f(a(), b())
    if op == "not":
        (a,) = args
        return lambda: not a()
    if op == "min":
        return lambda: min(x() for x in args)
    if op == "max":
        return lambda: max(x() for x in args)
    if op == "norm":
        (a,) = args
        return lambda: _norm(a())
    if op == "comp":
        (a,) = args
        i = e.index
        return lambda: float(a()[i])
    if op == "vector":
        x, y, z = args
        return lambda: (float(x()), float(y()), float(z()))
    if op == "point_in":
        frame, coords = args

        def point_in():
            R, p = frame()
            q = matvec(R, coords())
            return (q[0] + p[0], q[1] + p[1], q[2] + p[2])

        return point_in
    if op in ("axis", "plane"):
        (frame,) = args
        i = e.index
        return lambda: column(frame()[0], i)
    if op == "origin":
        (frame,) = args
        return lambda: frame()[1]
    if op == "move":
        (v,) = args
        eye = IDENTITY[0]
        return lambda: (eye, tuple(float(x) for x in v()))
    if op in ("rot_x", "rot_y", "rot_z"):
        (a,) = args
        axis = "xyz".index(op[-1])
        zero = (0.0, 0.0, 0.0)
        return lambda: (rotation(axis, a()), zero)
    if op == "rpy":
        r, p, y = args
        zero = (0.0, 0.0, 0.0)
        return lambda: (rpy(r(), p(), y()), zero)
    raise EvalError(f"'{op}' cannot be evaluated before the robot moves")
