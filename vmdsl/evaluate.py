"""Evaluate CONST- and PARAM-level expressions in plain Python (no numpy, so ``vmdsl check``
starts fast), with the reference implementations of :data:`vmdsl.table.OPS`.

``compile_expr(e, env)`` turns an IR expression into a closure of no arguments; the checker
uses it to fold constants and to compute values with the parameters' defaults. A compiled
mechanism evaluates the same expressions in C (parameter instructions, vmdsl/kernel/vm.c),
which ``tests/test_program.py`` compares with this, bit for bit.

Values: scalars are floats; vectors, points, axes and plane normals tuples of 3 floats [m];
frames and transforms ``(R, p)`` with R a row-major tuple of 9 floats and p a 3-tuple [m];
conditions bools.
"""

from __future__ import annotations

from typing import Callable, Protocol

from . import ir
from .table import ALIASES, IDENTITY, OP, EvalError

Vec = tuple  # (x, y, z)

__all__ = ["CONST_ENV", "ConstEnv", "Env", "EvalError", "IDENTITY", "compile_expr", "evaluate_const"]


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
    if e.op == "origin":
        (frame,) = args
        return lambda: frame()[1]
    spec = OP.get(ALIASES.get(e.op, e.op))
    if spec is None or spec.reference is None:
        raise EvalError(f"'{e.op}' cannot be evaluated before the robot moves")
    f = spec.reference
    if spec.indexed:
        (a,) = args
        i = e.index
        return lambda: f(a(), index=i)
    if len(args) == 1:
        (a,) = args
        return lambda: f(a())
    if len(args) == 2:
        a, b = args
        return lambda: f(a(), b())
    return lambda: f(*(x() for x in args))
