"""Malformed-input fixtures for `vmdsl check`, kept as data (sqlfluff style).

Each ``tests/fixtures/check/*.vm`` holds one mistake and starts with one header line per
expected diagnostic::

    # expect: E301 8:19

(the code, then the 1-based line:column of the diagnostic in the file as written, header
included). Helper files that the import fixtures import live in ``fixtures/check/imports/``
and are not fixtures themselves. Inputs that cannot be committed as text (binary, not UTF-8,
empty, huge, nested too deeply) are written to ``tmp_path`` by the tests below, and the codes
only reachable from the command line (``--set``, ``--params``) are tested through
:func:`vmdsl.overrides.resolve_params` and the real ``vmdsl`` entry point.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from conftest import FIXTURES, MECHANISMS, run_cli
from vmdsl.checker import check
from vmdsl.diagnostics import CODES
from vmdsl.overrides import resolve_params

CHECK = FIXTURES / "check"
CASES = sorted(CHECK.glob("*.vm"))
HEADER = re.compile(r"# expect: ([EW]\d{3}) (\d+):(\d+)\s*$")

# Codes no fixture file can show, each with where it is tested instead. A code belongs here
# only when a .vm file cannot produce it at a line and column.
NOT_FROM_FIXTURES = {
    "E002": "file system: binary or not UTF-8 (test_unusable_files)",
    "E003": "file system: larger than the input limit (test_unusable_files)",
    "E004": "file system: empty or only comments; the span is the whole file (test_unusable_files)",
    "E005": "file system: nested too deeply; no position (test_unusable_files)",
    "E703": "command line: a --set value that does not parse (test_command_line_codes)",
    "E705": "command line: --params of an unknown set (test_command_line_codes)",
}


def expectations(path: Path) -> list[tuple[str, int, int]]:
    """The (code, line, col) of the header lines; the header ends at the first other line."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("# expect:"):
            break
        m = HEADER.fullmatch(line)
        assert m, f"{path.name}: malformed header line {line!r}"
        out.append((m.group(1), int(m.group(2)), int(m.group(3))))
    return out


def located(diags, path: Path, warnings: bool) -> set[tuple[str, int, int]]:
    return {(d.code, d.span.line, d.span.col) for d in diags
            if d.span is not None and (warnings or d.severity == "error")}


def wants_warnings(expected) -> bool:
    return any(code.startswith("W") for code, _, _ in expected)


def test_there_are_enough_fixtures():
    assert len(CASES) >= 40


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_fixture(path):
    expected = expectations(path)
    assert expected, f"{path.name} has no '# expect:' header"
    assert all(code in CODES for code, _, _ in expected), expected
    result = check(path)  # never raises: an exception here fails the test
    diags = result.diagnostics
    assert not result.ok or wants_warnings(expected)
    for d in diags:
        assert d.span is not None and d.span.source.name == str(path), \
            f"{path.name}: a diagnostic outside the fixture: {d.render()}"
    got = located(diags, path, wants_warnings(expected))
    assert got == set(expected), "\n\n".join(d.render() for d in diags)
    text = path.read_text(encoding="utf-8")
    for d in diags:
        rendered = d.render()
        line, col = d.span.line, d.span.col
        assert rendered.startswith(f"{path}:{line}:{col}: {d.severity}[{d.code}]: {d.message}")
        source_line = text.splitlines()[line - 1].replace("\t", " ")
        lines = rendered.splitlines()
        excerpt = f"{line:>4} | {source_line}"
        assert excerpt in lines, rendered
        caret = lines[lines.index(excerpt) + 1]
        gutter = f"{' ' * len(str(line)):>4} | "
        assert caret.startswith(gutter) and caret.index("^") == len(gutter) + col - 1, rendered
        data = d.to_json()
        assert (data["code"], data["line"], data["column"]) == (d.code, line, col)
        json.dumps(data)


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_positions_move_with_the_text(path):
    """hy-style: one more line before everything moves every diagnostic one line down, and one
    more space before every line moves it one column right, so no position passes by luck."""
    expected = expectations(path)
    warnings = wants_warnings(expected)
    text = path.read_text(encoding="utf-8")
    shifted_down = check(path, text="\n" + text).diagnostics
    assert located(shifted_down, path, warnings) == {(c, line + 1, col) for c, line, col in expected}
    indented = "".join(" " + line for line in text.splitlines(keepends=True))
    shifted_right = check(path, text=indented).diagnostics
    assert located(shifted_right, path, warnings) == {(c, line, col + 1) for c, line, col in expected}


# What some fixtures must say, word for word (Jinja style): the suggestions and lists the
# language promises. fixture -> texts that appear in its rendered diagnostics.
SAYS = {
    "unit_nm": ["unknown unit 'Nm'", "did you mean 'N*m'?"],
    "unit_ns_per_m": ["unknown unit 'Ns/m'", "did you mean 'N*s/m'?"],
    "unit_capitalised": ["did you mean 'deg'?"],
    "unit_in_template_type": ["did you mean 'N*m'?"],
    "unit_after_parenthesis": ["the unit 'm' at 6:22 is read as the start of a new statement"],
    "undefined_name_did_you_mean": ["undefined name 'stifness'", "did you mean 'stiffness'?"],
    "undefined_unit_with_spaces": ["not '30 N / m'"],
    "undefined_global_in_template": ["templates only see their own parameters"],
    "unknown_component_category": ["did you mean 'spring'?"],
    "unknown_component_kind": ["spring kinds: linear(k, rest=0, deadband=0), tanh(k, sigma)"],
    "unknown_function": ["did you mean 'sqrt'?"],
    "unknown_member_instance": ["did you mean 'anchor'?"],
    "unknown_robot_profile": ["did you mean 'fr3'?"],
    "unknown_robot_frame": ["did you mean 'flange'?", "available frames: base, flange, elbow, knife_mount, fr3_link0"],
    "no_robot_frame": ["declare the robot first: 'robot arm = fr3'"],
    "undefined_mode": ["did you mean 'down'?"],
    "import_unknown_name": ["did you mean 'keeper'?"],
    "import_cycle_two_files": ["import_cycle_two_files.vm -> ", "imports/cycle_partner.vm -> ",
                               "which imports "],
    "import_cycle_three_files": ["imports/ring_a.vm -> ", "imports/ring_b.vm -> "],
    "duplicate_param": ["first defined here"],
    "robot_twice": ["first declared here"],
    "several_errors": ["must be a stiffness [N/m]", "did you mean 'home'?", "undefined mode 'dwn'"],
    "syntax_missing_value": ["line 6 ends with '='"],
    "syntax_chained_comparison": ["comparisons do not chain"],
    "wrong_dimension_angle_coordinate": ["for a coordinate in [1]"],
}


@pytest.mark.parametrize("name", sorted(SAYS))
def test_messages(name):
    path = CHECK / f"{name}.vm"
    text = "\n\n".join(d.render() for d in check(path).diagnostics)
    for expected in SAYS[name]:
        assert expected in text, f"{name}: {expected!r} not in\n{text}"


def test_every_code_is_exercised():
    from_fixtures = {code for path in CASES for code, _, _ in expectations(path)}
    assert set(NOT_FROM_FIXTURES) <= set(CODES)
    assert not from_fixtures & set(NOT_FROM_FIXTURES), "listed as unreachable from a file, but a fixture has it"
    missing = set(CODES) - from_fixtures - set(NOT_FROM_FIXTURES)
    assert not missing, f"codes without a fixture: {sorted(missing)}"


def test_helper_files_are_not_fixtures():
    assert all(not expectations(p) for p in (CHECK / "imports").rglob("*.vm"))


# ---------------------------------------------------------------- inputs written by the test


def _unusable_inputs(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    files = {}

    def add(name, code, data: bytes):
        path = tmp_path / name
        path.write_bytes(data)
        files[name] = (path, code)

    add("binary.vm", "E002", bytes(range(256)))
    add("nul_byte.vm", "E002", b"param a = 1 m\x00\n")
    add("latin1.vm", "E002", "param caf\xe9 = 1 m\n".encode("latin-1"))
    add("truncated_utf8.vm", "E002", "param a = 1 m # \u00b5".encode("utf-8")[:-1])
    add("empty.vm", "E004", b"")
    add("blank.vm", "E004", b"\n  \n\t\n")
    add("comments_only.vm", "E004", b"# a mechanism, one day\n# not yet\n")
    add("huge.vm", "E003", b"param a = 1 m\n" * 150_000)
    add("deep.vm", "E005", b"param a = " + b"-" * 5000 + b"1\n")
    directory = tmp_path / "directory.vm"
    directory.mkdir()
    files["directory.vm"] = (directory, "E001")
    files["missing.vm"] = (tmp_path / "missing.vm", "E001")
    return files


def test_unusable_files(tmp_path):
    for name, (path, code) in _unusable_inputs(tmp_path).items():
        result = check(path)
        assert [d.code for d in result.diagnostics] == [code], (name, [d.render() for d in result.diagnostics])
        (diag,) = result.diagnostics
        assert not result.ok
        rendered = diag.render()
        assert rendered.startswith(f"{path}") and f"error[{code}]" in rendered, rendered
        if code in ("E004",):
            assert (diag.span.line, diag.span.col) == (1, 1)
        else:
            assert diag.span is None


def test_every_exception_is_tested_here(tmp_path):
    written = {code for _, code in _unusable_inputs(tmp_path).values()}
    assert set(NOT_FROM_FIXTURES) <= written | {"E703", "E705"}


def test_bom_is_ignored(tmp_path):
    path = tmp_path / "bom.vm"
    path.write_bytes(b"\xef\xbb\xbf" + (MECHANISMS / "switching_1dof.vm").read_bytes())
    assert check(path).ok


def test_command_line_codes():
    rock_chop = check(MECHANISMS / "rock_chop.vm").mechanism
    _, diags = resolve_params(rock_chop, None, ["k2=150 N/"])
    assert [d.code for d in diags] == ["E703"]
    _, diags = resolve_params(rock_chop, None, ["k2"])
    assert [d.code for d in diags] == ["E703"]
    _, diags = resolve_params(rock_chop, "sime", [])
    assert [d.code for d in diags] == ["E705"] and diags[0].hint == "did you mean 'sim'?"
    for d in diags:
        assert d.render().startswith(f"{d.filename}: error[{d.code}]")


def test_command_line_codes_through_the_cli():
    r = run_cli("check", str(MECHANISMS / "rock_chop.vm"), "--set", "k2=150 N/", "--params", "sime")
    assert r.returncode == 1
    assert "error[E703]" in r.stdout and "error[E705]" in r.stdout
    assert "Traceback" not in r.stdout + r.stderr
