"""Evaluate CONST- and PARAM-level expressions in Python.

``compile_expr(e, env)`` turns an IR expression into a closure of no arguments, so the
runtime can re-evaluate parameter-level values (gains, fixed points, frame placements) quickly
whenever a parameter is set or a frame is shifted. The checker uses it to fold constants.

Values: scalars are floats; vectors and points numpy arrays (3,) [m]; axes unit arrays (3,);
planes their unit normal; frames and transforms ``(R, p)`` with R (3, 3) and p (3,) [m];
conditions bools.
"""

from __future__ import annotations

import math
from typing import Callable, Protocol

import numpy as np

from . import ir
from .robots import rpy_matrix


class EvalError(ArithmeticError):
    """A value that cannot be computed (division by zero, sqrt of a negative, ...)."""


class Env(Protocol):
    def param(self, name: str) -> Callable[[], object]: ...
    def frame(self, name: str) -> Callable[[], tuple]: ...
    def point(self, name: str) -> Callable[[], np.ndarray]: ...
    def robot_frame(self, e: ir.RobotFrame) -> Callable[[], tuple]: ...


class ConstEnv:
    """An environment without parameters: only constants can be evaluated."""

    def _none(self, what):
        raise EvalError(f"{what} is not a constant")

    def param(self, name):
        return lambda: self._none(f"parameter '{name}'")

    def frame(self, name):
        return lambda: self._none(f"frame '{name}'")

    def point(self, name):
        return lambda: self._none(f"point '{name}'")

    def robot_frame(self, e):
        return lambda: self._none(f"robot frame '{e.frame}'")


CONST_ENV = ConstEnv()


def evaluate_const(e: ir.E):
    return compile_expr(e, CONST_ENV)()


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    if axis == 0:
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)
    if axis == 1:
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)


def _div(a, b):
    if np.any(np.asarray(b) == 0.0):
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


def _unit(v):
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.zeros(3)


_SCALAR1 = {
    "abs": abs, "sqrt": _sqrt, "sin": math.sin, "cos": math.cos, "tan": math.tan,
    "exp": math.exp, "log": _log, "tanh": math.tanh, "neg": lambda a: -a,
}

_BINARY = {
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "scale": lambda a, b: a * b,
    "div": _div,
    "vdiv": _div,
    "pdiff": lambda a, b: a - b,
    "padd": lambda a, b: a + b,
    "psub": lambda a, b: a - b,
    "lt": lambda a, b: a < b, "le": lambda a, b: a <= b, "gt": lambda a, b: a > b,
    "ge": lambda a, b: a >= b, "eq": lambda a, b: a == b, "ne": lambda a, b: a != b,
    "and": lambda a, b: bool(a) and bool(b), "or": lambda a, b: bool(a) or bool(b),
    "atan2": math.atan2,
    "dot": lambda a, b: float(np.dot(a, b)),
    "proj_axis": lambda v, a: float(np.dot(v, a)) * a,
    "proj_plane": lambda v, n: v - float(np.dot(v, n)) * n,
    "pow": lambda a, b: a**b,
    "compose": lambda A, B: (A[0] @ B[0], A[0] @ B[1] + A[1]),
}


def compile_expr(e: ir.E, env: Env) -> Callable[[], object]:
    """A closure computing ``e`` from the environment's current values."""
    if isinstance(e, ir.Const):
        value = np.array(e.value, dtype=float) if isinstance(e.value, tuple) else e.value
        return lambda: value
    if isinstance(e, ir.ParamRef):
        return env.param(e.name)
    if isinstance(e, ir.PointRef):
        return env.point(e.name)
    if isinstance(e, ir.FrameRef):
        return env.frame(e.name)
    if isinstance(e, ir.World):
        ident = (np.eye(3), np.zeros(3))
        return lambda: ident
    if isinstance(e, ir.RobotFrame):
        return env.robot_frame(e)
    if not isinstance(e, ir.Op):
        raise EvalError(f"{type(e).__name__} cannot be evaluated before the robot moves")
    args = [compile_expr(a, env) for a in e.args]
    op = e.op
    if op in _SCALAR1:
        f, (a,) = _SCALAR1[op], args
        if op == "neg":
            return lambda: -a()
        return lambda: f(a())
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
    if op == "clamp":
        x, lo, hi = args
        return lambda: min(max(x(), lo()), hi())
    if op == "norm":
        (a,) = args
        return lambda: float(np.linalg.norm(a()))
    if op == "comp":
        (a,) = args
        i = e.index
        return lambda: float(a()[i])
    if op == "vector":
        x, y, z = args
        return lambda: np.array([x(), y(), z()], dtype=float)
    if op == "point_in":
        frame, coords = args
        return lambda: _apply(frame(), coords())
    if op == "axis":
        (frame,) = args
        i = e.index
        return lambda: frame()[0][:, i].copy()
    if op == "plane":
        (frame,) = args
        i = e.index
        return lambda: frame()[0][:, i].copy()
    if op == "origin":
        (frame,) = args
        return lambda: frame()[1].copy()
    if op == "move":
        (v,) = args
        return lambda: (np.eye(3), np.asarray(v(), dtype=float))
    if op in ("rot_x", "rot_y", "rot_z"):
        (a,) = args
        axis = "xyz".index(op[-1])
        zero = np.zeros(3)
        return lambda: (_rot(axis, a()), zero)
    if op == "rpy":
        r, p, y = args
        zero = np.zeros(3)
        return lambda: (rpy_matrix(r(), p(), y()), zero)
    if op == "unit":
        (a,) = args
        return lambda: _unit(a())
    raise EvalError(f"'{op}' cannot be evaluated before the robot moves")


def _apply(frame, coords):
    R, p = frame
    return R @ np.asarray(coords, dtype=float) + p
