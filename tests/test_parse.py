"""Parse goldens: each tests/fixtures/parse/*.vm parses to exactly its .golden tree
(regenerate with `python tests/regen_goldens.py`)."""

from __future__ import annotations

import pytest

from regen_goldens import PARSE, golden_text
from vmdsl.diagnostics import DiagnosticError
from vmdsl.parser import parse, parse_expression
from vmdsl.source import Source

CASES = sorted(PARSE.glob("*.vm"))


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_golden(path):
    golden = path.with_suffix(".golden")
    assert golden.exists(), f"missing {golden.name}: run python tests/regen_goldens.py"
    assert golden_text(path) == golden.read_text()


def test_goldens_exist_for_every_fixture():
    assert {p.stem for p in PARSE.glob("*.golden")} == {p.stem for p in CASES}


@pytest.mark.parametrize("text,expected", [
    ("30 N/m", "Number"),
    ("(0, 0.6, 0.4) m", "Vector"),
    ("-0.1 m", "UnaryOp"),
    ("abs(p1.z - p2.z) < delta1", "BinOp"),
])
def test_parse_expression(text, expected):
    node, _ = parse_expression(text)
    assert type(node).__name__ == expected


def test_unit_binds_to_its_literal():
    # 1 / 2 s is 1 / (2 s), not (1/2) s
    node, _ = parse_expression("1 / 2 s")
    assert node.op == "/" and node.right.unit == "s"


def test_precedence():
    node, _ = parse_expression("a + b * c ^ 2")
    assert node.op == "+" and node.right.op == "*" and node.right.right.op == "^"
    node, _ = parse_expression("not a < b or c > d and e == f")
    assert node.op == "or" and node.left.op == "not" and node.right.op == "and"


def test_statements_need_no_separators():
    module = parse(Source("x.vm", "param a = 1 m param b = 2 m; param c = 3 m"))
    assert [s.name for s in module.items] == ["a", "b", "c"]


@pytest.mark.parametrize("text,code", [
    ("param k = 30 Nm", "E103"),
    ("param k = 30 N/m m", "E102"),
    ("param k 30", "E100"),
    ("param k = 3 @", "E101"),
    ("point p = knife(0, 0, 0", "E102"),
])
def test_first_syntax_error_is_located(text, code):
    with pytest.raises(DiagnosticError) as info:
        parse(Source("bad.vm", text))
    (diag,) = info.value.diagnostics
    assert diag.code == code
    assert diag.span.line == 1 and 1 <= diag.span.col <= len(text)
