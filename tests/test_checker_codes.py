"""Every diagnostic code is documented where it is raised: the docstring of each function of
the front end (``vmdsl/checker/``, ``loader.py``, ``parser.py``, ``overrides.py``, ``startload.py``) names, after
``Emits:``, exactly the codes its own body raises (string literals such as ``"E302"``, not
those it only compares), and together the functions name every code of docs/errors.md.

A code is named by each function that raises it itself (E302 by many), so a reader of a check
sees what it can report, and a reader of docs/errors.md can find every place a code comes from
(``codes_by_function()`` lists them).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from regen_errors_doc import ERRORS_MD, sections
from vmdsl.diagnostics import CODES

VMDSL = Path(__file__).resolve().parent.parent / "vmdsl"
FRONT_END = sorted((VMDSL / "checker").glob("*.py")) + [VMDSL / n for n in ("loader.py", "parser.py", "overrides.py",
                                                                  "startload.py")]
CODE = re.compile(r"[EW]\d{3}")
EMITS = re.compile(r"Emits\b[^:]*:\s*((?:[EW]\d{3}\b[,\s]*)+)")


def _raised(fn: ast.AST) -> set[str]:
    """The code literals in a function's own body: not in nested functions (each is counted on
    its own), not in comparisons (``diag.code in ("E100", "E102")`` raises nothing)."""
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Compare)):
                continue
            if isinstance(child, ast.Constant) and isinstance(child.value, str) and CODE.fullmatch(child.value):
                out.add(child.value)
            visit(child)

    visit(fn)
    return out


def _named(fn: ast.AST) -> set[str]:
    doc = ast.get_docstring(fn) or ""
    return {code for m in EMITS.finditer(" ".join(doc.split())) for code in CODE.findall(m.group(1))}


def codes_by_function() -> dict[str, tuple[set[str], set[str]]]:
    """``file:function`` -> (codes its docstring names, codes its body raises), for every
    function of the front end that does either."""
    out = {}
    for path in FRONT_END:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                named, raised = _named(node), _raised(node)
                if named or raised:
                    out[f"{path.relative_to(VMDSL.parent)}:{node.lineno}:{node.name}"] = (named, raised)
    return out


FUNCTIONS = codes_by_function()


def test_the_front_end_has_documented_checks():
    assert len(FUNCTIONS) >= 40
    assert any(path.parent.name == "checker" for path in FRONT_END)


@pytest.mark.parametrize("where", sorted(FUNCTIONS))
def test_docstring_names_the_codes_the_function_raises(where):
    named, raised = FUNCTIONS[where]
    assert named == raised, (f"{where}: the docstring's 'Emits:' names {sorted(named)}, the body raises "
                             f"{sorted(raised)}")


def test_every_documented_code_is_raised_somewhere_and_every_raised_code_documented():
    documented = {s.code for s in sections(ERRORS_MD.read_text(encoding="utf-8"))}
    assert documented == set(CODES)
    named = set().union(*(named for named, _ in FUNCTIONS.values()))
    assert named == documented, (f"named by no docstring: {sorted(documented - named)}; "
                                 f"not in docs/errors.md: {sorted(named - documented)}")


def test_the_scan_sees_codes_and_ignores_comparisons():
    """The scanner itself, on a small module: a raised code counts, a compared one does not, a
    nested function's codes are its own."""
    tree = ast.parse('def f(r, d):\n'
                     '    """Emits: E200."""\n'
                     '    if d.code in ("E100",):\n'
                     '        r.error("E200", "x")\n'
                     '    def g():\n'
                     '        """Emits: W101."""\n'
                     '        return ("W101", "y")\n')
    f = tree.body[0]
    g = f.body[2]
    assert (_named(f), _raised(f)) == ({"E200"}, {"E200"})
    assert (_named(g), _raised(g)) == ({"W101"}, {"W101"})
