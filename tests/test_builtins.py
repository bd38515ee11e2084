"""The builtin functions' table (vmdsl/checker/builtins.py): docs/language.md shows it as it is,
each builtin types and evaluates to hand-computed values, each entry's ``ops`` are what its calls
become, and a new entry is all the typer needs."""

from __future__ import annotations

import math

import pytest

from regen_errors_doc import LANGUAGE_MD
from vmdsl import ir
from vmdsl.checker import check
from vmdsl.checker.builtins import BUILTINS, NUMBERS, TABLE, Builtin
from vmdsl.checker.scope import Scope
from vmdsl.checker.typer import Typer
from vmdsl.diagnostics import Reporter
from vmdsl.evaluate import evaluate_const
from vmdsl.parser import parse_expression
from vmdsl.units import NONE, parse_unit

HALF_TURN = 0.5 * math.pi
IDENTITY = (1, 0, 0, 0, 1, 0, 0, 0, 1)
ROT_X90 = (1, 0, 0, 0, 0, -1, 0, 1, 0)  # row-major
ROT_Y90 = (0, 0, 1, 0, 1, 0, -1, 0, 0)
ROT_Z90 = (0, -1, 0, 1, 0, 0, 0, 0, 1)


def typed(text: str) -> tuple[ir.E, Reporter]:
    """``text`` typed by the typer alone (no declarations), and what it reported."""
    reporter = Reporter()
    node, _source = parse_expression(text)
    return Typer.alone(reporter).expr(node, Scope()), reporter


def dim(unit: str | None):
    return NONE if unit is None else parse_unit(unit)[1]


# expression, type kind, unit of the result (None: dimensionless), value (SI) by hand or None
CASES = [
    ("abs(-2.5 m)", ir.SCALAR, "m", 2.5),
    ("min(3 N, 1 N, 2 N)", ir.SCALAR, "N", 1.0),
    ("max(3 N, 1 N, 2 N)", ir.SCALAR, "N", 3.0),
    ("sqrt(16 m^2)", ir.SCALAR, "m", 4.0),
    ("sin(30 deg)", ir.SCALAR, None, 0.5),
    ("cos(pi)", ir.SCALAR, None, -1.0),
    ("tan(45 deg)", ir.SCALAR, None, 1.0),
    ("tanh(0.5)", ir.SCALAR, None, 0.46211715726000974),
    ("exp(2)", ir.SCALAR, None, 7.38905609893065),
    ("log(8)", ir.SCALAR, None, 2.0794415416798357),
    ("atan2(1 m, 1 m)", ir.SCALAR, None, 0.25 * math.pi),
    ("clamp(5 N, 0 N, 2 N)", ir.SCALAR, "N", 2.0),
    ("clamp(-1 N, 0 N, 2 N)", ir.SCALAR, "N", 0.0),
    ("clamp(1.5 N, 0 N, 2 N)", ir.SCALAR, "N", 1.5),
    ("norm((3, 4, 12) m)", ir.SCALAR, "m", 13.0),
    ("dist(world(1, 2, 3) m, world(4, 6, 15) m)", ir.SCALAR, "m", 13.0),
    ("dot((1, 2, 3) m, (4, 5, 6) N)", ir.SCALAR, "N*m", 32.0),
    ("dot((1, 2, 3) m, world.y)", ir.SCALAR, "m", 2.0),
    ("proj((1, 2, 3) m, world.y)", ir.VECTOR, "m", (0.0, 2.0, 0.0)),
    ("proj((1, 2, 3) m, world.xy)", ir.VECTOR, "m", (1.0, 2.0, 0.0)),
    ("rate(2 m)", ir.SCALAR, "m/s", None),
    ("initial(world(0, 0, 1) m)", ir.POINT, None, None),
    ("move(1 m, 2 m, 3 m)", ir.TRANSFORM, None, (IDENTITY, (1.0, 2.0, 3.0))),
    ("move((1, 2, 3) m)", ir.TRANSFORM, None, (IDENTITY, (1.0, 2.0, 3.0))),
    ("rot_x(90 deg)", ir.TRANSFORM, None, (ROT_X90, (0.0, 0.0, 0.0))),
    ("rot_y(90 deg)", ir.TRANSFORM, None, (ROT_Y90, (0.0, 0.0, 0.0))),
    ("rot_z(90 deg)", ir.TRANSFORM, None, (ROT_Z90, (0.0, 0.0, 0.0))),
    ("rpy(0, 0, 90 deg)", ir.TRANSFORM, None, (ROT_Z90, (0.0, 0.0, 0.0))),
    ("rpy(90 deg, 0, 0)", ir.TRANSFORM, None, (ROT_X90, (0.0, 0.0, 0.0))),
    ("rotvec(world, world * rot_z(30 deg))", ir.VECTOR, None, None),  # computed by the kernel
]


def flat(value) -> list[float]:
    if isinstance(value, (tuple, list)):
        return [x for v in value for x in flat(v)]
    return [float(value)]


@pytest.mark.parametrize("text,kind,unit,value", CASES, ids=[c[0] for c in CASES])
def test_builtin_types_and_values(text, kind, unit, value):
    e, reporter = typed(text)
    assert not reporter.diagnostics, [d.render() for d in reporter.diagnostics]
    assert e.type.kind == kind
    if kind in (ir.SCALAR, ir.VECTOR):
        assert e.type.dim == dim(unit), (e.type, unit)
    if value is None:
        assert e.var != ir.Var.CONST  # rate() is state, initial() is fixed when a context starts
        return
    got = evaluate_const(e)
    assert flat(got) == pytest.approx(flat(value), abs=1e-12)


def test_every_builtin_has_a_case():
    assert {text.split("(")[0] for text, *_ in CASES} == set(BUILTINS)


# ---------------------------------------------------------------- the table as data

PARAMS = ("param a = 1 m\nparam b = 2 m\nparam c = 3 m\nparam area = 2 m^2\nparam v = (1, 2, 3) m\n"
          "param w = (0, 1, 0) m\nparam ang = 30 deg\nparam x = 0.5\nframe tilted = world * rot_x(ang)\n")
CALLS = {  # calls on parameters, so nothing is folded away
    "abs": ["abs(a)"], "min": ["min(a, b, c)"], "max": ["max(a, b)"], "sqrt": ["sqrt(area)"],
    "sin": ["sin(ang)"], "cos": ["cos(ang)"], "tan": ["tan(ang)"], "tanh": ["tanh(x)"], "exp": ["exp(x)"],
    "log": ["log(x)"], "atan2": ["atan2(a, b)"], "clamp": ["clamp(a, b, c)"], "norm": ["norm(v)"],
    "dist": ["dist(world(v), world(w))"],
    "dot": ["dot(v, v)", "dot(v, world.z)"], "proj": ["proj(v, world.y)", "proj(v, world.xy)"],
    "rate": ["rate(a)"], "initial": ["initial(world(v))"], "move": ["move(a, b, c)", "move(v)"],
    "rot_x": ["rot_x(ang)"], "rot_y": ["rot_y(ang)"], "rot_z": ["rot_z(ang)"], "rpy": ["rpy(ang, ang, ang)"],
    "rotvec": ["rotvec(world, tilted)"],
}
ARGUMENT_OPS = {"axis", "plane", "point_in"}  # what world.y, world.xy and world(v) make


def test_ops_are_what_calls_become():
    """``ops`` is what the lowering and evaluation must implement for a builtin: every op its
    calls produce (besides their arguments'), and no other."""
    assert set(CALLS) == set(BUILTINS)
    lets = {f"l_{name}_{i}": call for name, calls in CALLS.items() for i, call in enumerate(calls)}
    text = PARAMS + "".join(f"let {name} = {call}\n" for name, call in lets.items())
    result = check("builtins.vm", text=text)
    assert not [d for d in result.diagnostics if d.severity == "error"], [d.render() for d in result.diagnostics]
    made: dict[str, set[str]] = {}
    for name in lets:
        ops = {e.op for e in ir.walk(result.mechanism.lets[name].expr) if isinstance(e, ir.Op)}
        made.setdefault(name.split("_", 1)[1].rsplit("_", 1)[0], set()).update(ops - ARGUMENT_OPS)
    assert made == {name: set(b.ops) for name, b in BUILTINS.items()}


def test_docs_table_is_the_registry():
    """docs/language.md's table of builtin functions, row by row, from the table's words;
    consecutive entries with the same words share a row."""
    rows: list[tuple[list[str], str, str]] = []
    for b in TABLE:
        if rows and rows[-1][1:] == (b.arguments, b.result):
            rows[-1][0].extend(b.usage)
        else:
            rows.append((list(b.usage), b.arguments, b.result))
    want = [f"| {', '.join(f'`{u}`' for u in usage)} | {args} | {result} |" for usage, args, result in rows]
    text = LANGUAGE_MD.read_text(encoding="utf-8")
    start = text.index("| function | arguments | result and dimension rule |")
    have = text[start:text.index("\n\n", start)].splitlines()[2:]
    assert have == want, "docs/language.md's builtin table should read:\n" + "\n".join(want)


def test_dist_compiles_to_the_torques_of_norm(tmp_path):
    """``dist(p, q)`` is ``norm(p - q)``: the same torques at random states, in a coordinate and
    in a guard, through the real lowering and kernel."""
    import numpy as np

    import vmdsl

    def mechanism(length: str) -> str:
        return ("robot arm = fr3\npoint tip = arm.flange(0, 0, 0.1) m\npoint elbow = arm.elbow(0, 0, 0) m\n"
                f"spring s = linear(80 N/m, rest = 5 cm) on {length.format('tip', 'elbow')}\n"
                "damper d = linear(3 N*s/m) from tip to elbow\ninitial mode near\nmode far\n"
                f"switch near -> far when {length.format('tip', 'elbow')} > 0.3 m\n")

    paths = {}
    for name, length in (("dist", "dist({}, {})"), ("norm", "norm({} - {})")):
        paths[name] = tmp_path / f"{name}.vm"
        paths[name].write_text(mechanism(length), encoding="utf-8")
    mechs = {name: vmdsl.compile(path) for name, path in paths.items()}
    rng = np.random.default_rng(11)
    for _ in range(20):
        q, dq = rng.uniform(-1.5, 1.5, 7), rng.normal(0, 1, 7)
        taus = [np.array(m.step(m.new_context(q), 0.0, q, dq)) for m in mechs.values()]
        assert np.allclose(*taus, rtol=0, atol=1e-12) and np.abs(taus[0]).max() > 0


# ---------------------------------------------------------------- adding one


def test_a_new_builtin_is_one_table_entry(monkeypatch):
    """Registering a builtin (a test-only ``twice(x)``, made of an existing op) is all the typer
    needs: calls type and fold, wrong calls are reported, files check."""
    def twice_rule(t, node, args):
        (a,) = args
        return t.fold(ir.Op(a.type, a.var, node.span, "add", (a, a)))

    twice = Builtin("twice", (1,), (NUMBERS,), twice_rule, ("add",), ("twice(x)",), "a scalar", "twice the value")
    monkeypatch.setitem(BUILTINS, "twice", twice)
    e, reporter = typed("twice(1.5 m)")
    assert not reporter.diagnostics and e.type.dim == dim("m") and evaluate_const(e) == 3.0
    for text, message in (("twice(1 m, 2 m)", "twice() takes 1 argument, got 2"),
                          ("twice((1, 2, 3) m)", "twice() takes numbers, got a vector [m]")):
        _, reporter = typed(text)
        assert [(d.code, d.message) for d in reporter.diagnostics] == [
            ("E205" if "argument" in message else "E302", message)]
    result = check("twice.vm", text="robot arm = fr3\npoint tip = arm.flange(0, 0, 0.1) m\n"
                   "point home = initial(tip)\nspring s = linear(twice(50 N/m)) from tip to home\n")
    assert result.ok, [d.render() for d in result.diagnostics]
    assert result.mechanism.components["s"].args["k"].value == 100.0
    assert check("clash.vm", text="param twice = 1 m\n").diagnostics[0].code == "E201"
