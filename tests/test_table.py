"""vmdsl/table.py, the one table of operations, laws and program records: codes are unique,
every operation says how it is evaluated, and the C header generated from it is current."""

from __future__ import annotations

from conftest import ROOT
from vmdsl import table
from vmdsl.components.laws import LAWS


def test_header_is_generated_from_the_table():
    assert table.HEADER.read_text(encoding="utf-8") == table.render_header(), \
        "vmdsl/kernel/vm_table.h is stale: run python -m vmdsl.table --write (and rebuild the kernel)"
    assert table.main([]) == 0


def test_codes_are_unique_and_complete():
    for rows in (table.OPS, LAWS):
        assert len({r.code for r in rows}) == len(rows) and len({r.name for r in rows}) == len(rows)
        assert all(r.code > 0 for r in rows)
    for op in table.OPS:
        ins, out = op.shape.split(">")
        assert set(ins + out) <= set(table.WIDTH), op.name
        assert op.state or op.param, op.name
        assert (op.reference is not None) == op.param, f"{op.name}: a parameter instruction needs its reference"
        if op.state and op.a == table.NODE:
            assert len(ins) >= 1 + (op.b == table.NODE), op.name
    for law in LAWS:
        assert 0 < len(law.params) <= table.MAX_LAW_PARAMS


def test_aliases_name_operations():
    assert set(table.ALIASES.values()) <= set(table.OP)
    assert table.OP[table.ALIASES["pdiff"]].reference((1.0, 2.0, 3.0), (0.5, 0.5, 0.5)) == (0.5, 1.5, 2.5)


def test_docs_tables_are_generated_from_the_table():
    text = (ROOT / "docs" / "program.md").read_text(encoding="utf-8")  # the repo's (also for a wheel)
    assert text == table.render_docs(text), "docs/program.md's tables are stale: run python -m vmdsl.table --write"
    for op in table.OPS:
        assert f"| `{op.name}` | {op.code} |" in text


def test_every_op_a_builtin_becomes_has_a_row():
    """The front end's builtin registry names the IR ops its calls become; each is an operation
    of this table (or an alias of one), so the lowering and the kernel can run it. initial() is
    the one op lowered on its own: a point frozen when a context starts."""
    from vmdsl.checker.builtins import BUILTINS

    made = {op for b in BUILTINS.values() for op in b.ops}
    assert made - set(table.OP) - set(table.ALIASES) == {"initial"}
