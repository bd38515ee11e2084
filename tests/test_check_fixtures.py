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
import os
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
    "W103": "compiling: the first tick's torques at the start pose (tests/test_startload.py)",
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
    "unknown_component_kind": ["spring kinds: limits(k, lower, upper), linear(k, rest=0, deadband=0), tanh(k, sigma)"],
    "unknown_joint_index": ["robot 'arm' (fr3) has 7 joints: arm.q[1] ... arm.q[7] (fr3_joint1,"],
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
    "not_a_coordinate_always_zero": ["acts on '0 * (tip.z - home.z)', which is always zero"],
    "import_absolute_path": ["not absolute", "$VMDSL_IMPORT_PATH"],
    "import_outside_roots": ["outside the import roots", "vmdsl's library (lib/plane.vm)"],
    "invalid_number_overflow": ["the number '1e309 N/m' is too large", "1.798e+308"],
    "template_expansion_too_large": ["more than 2,000 declarations in all: t12 -> t11 -> t10 -> t9 -> ... -> t2 -> t1 -> t0",
                                     "the limit is reached at 'use b = t0(...)'"],
    "paramset_negative_stiffness": ["paramset 'reversed' makes 'k' of spring 'pull' -200 N/m; it must be zero or "
                                    "positive", "'k' of spring 'pull' is computed here", "would inject energy"],
    "paramset_negative_mass": ["paramset 'light' makes the mass of 'z' 0 kg; it must be positive"],
    "fold_literal_point_in_guard": ["cannot add [s] to [m]"],
    "not_constant_time_in_point": ["must not depend on time"],
    "samples_not_increasing": ["not_increasing.csv:4: the time 1 s does not increase (the row before is at 1 s)"],
    "samples_time_not_seconds": ["the first column is the time, in [s]; 't' is in [m]"],
    "samples_not_a_number": ["not_a_number.csv:3: 'abc' is not a number"],
    "samples_unknown_column": ["has no column 'y'", "columns: x"],
    "unknown_member_component_output": ["spring 's' has no output 'forse'", "did you mean 'force'?"],
    "cyclic_integral_without_bounds": ["give integral 'push' bounds 'in [low, high]'"],
    "template_nesting_too_deep": ["more than 16 levels deep: t16 -> t15", "'use inner = t0(...)'"],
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
    assert not list((CHECK / "samples").rglob("*.vm"))  # the samples fixtures' CSV files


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
    assert set(NOT_FROM_FIXTURES) <= written | {"E703", "E705", "W103"}


def test_special_files_are_never_opened(tmp_path):
    """A FIFO (which would block) and a character device (which never ends) are refused by
    their type before anything is read; through the CLI too, under a timeout."""
    import os

    fifo = tmp_path / "pipe.vm"
    os.mkfifo(fifo)
    for path, words in ((fifo, "a named pipe (FIFO)"), (Path("/dev/zero"), "a character device")):
        (diag,) = check(path).diagnostics
        assert diag.code == "E001" and words in diag.message and diag.span is None, diag.render()
        r = run_cli("check", str(path), timeout=60)
        assert r.returncode == 1 and "error[E001]" in r.stdout and "Traceback" not in r.stdout + r.stderr


def test_reads_are_bounded(tmp_path, monkeypatch):
    """A file that grows past the limit after its size was checked is still refused (E003):
    the read itself stops one byte past the limit."""
    import vmdsl.loader as loader

    path = tmp_path / "grows.vm"
    path.write_bytes(b"param a = 1 m\n" * 10)
    reads = []
    real_read = os.read

    def counting_read(fd, n):
        reads.append(n)
        return real_read(fd, n)

    monkeypatch.setattr(loader.os, "read", counting_read)
    result = loader.Loader(loader.Reporter(), max_bytes=100).read(path, "grows.vm")
    assert result is None and sum(reads) <= 101


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


SECRET = "param secret_first_line = 1 m  # must never be shown\n"
USES_GAIN = "param m = 1 kg\nmass z = m slides along world.z\nspring s = linear(gain) on z.z\n"


def test_imports_stay_inside_their_roots(tmp_path):
    """Symlinks are resolved before the containment test, special files are refused, and no
    error shows any of the target's content."""
    import os

    outside = _write(tmp_path / "elsewhere" / "secret.vm", SECRET)
    mech = tmp_path / "mech"
    (mech / "sub").mkdir(parents=True)
    os.symlink(outside, mech / "link.vm")
    os.symlink("/dev/zero", mech / "zero.vm")
    os.mkfifo(mech / "pipe.vm")
    _write(mech / "sub" / "ok.vm", "param gain = 10 N/m\n")
    cases = {
        "link.vm": "E607", "zero.vm": "E607", "pipe.vm": "E001", "../elsewhere/secret.vm": "E607",
        str(outside): "E607", "sub/../../elsewhere/secret.vm": "E607", "sub/ok.vm": None,
    }
    for target, code in cases.items():
        main = _write(mech / "main.vm", f'import gain from "{target}"\n' + USES_GAIN)
        diags = [d for d in check(main).diagnostics if d.severity == "error"]
        assert [d.code for d in diags] == ([code] if code else []), (target, [d.render() for d in diags])
        for d in diags:
            assert "secret_first_line" not in d.render() and (d.span.line, d.span.col) == (1, 18)


def test_import_search_path(tmp_path, monkeypatch):
    """A name not next to the importing file is looked up in the import_path folders, then in
    $VMDSL_IMPORT_PATH, then in vmdsl's bundled library; each folder is a root of its own."""
    shared = _write(tmp_path / "shared" / "gains.vm", "param gain = 10 N/m\n").parent
    env_dir = _write(tmp_path / "env" / "more.vm", "param gain = 20 N/m\n").parent
    main = _write(tmp_path / "mech" / "main.vm", 'import gain from "gains.vm"\n' + USES_GAIN)
    assert [d.code for d in check(main).diagnostics if d.severity == "error"] == ["E600"]
    result = check(main, import_path=[shared])
    assert result.ok and result.mechanism.params["gain"].default == 10
    monkeypatch.setenv("VMDSL_IMPORT_PATH", str(env_dir))
    main.write_text('import gain from "more.vm"\n' + USES_GAIN)
    assert check(main).mechanism.params["gain"].default == 20
    main.write_text('import gain from "../shared/gains.vm"\n' + USES_GAIN)  # out of mech/, into no root
    assert [d.code for d in check(main).diagnostics] == ["E607"]
    assert check(main, import_path=[shared]).ok  # into the import_path root: inside a root
    lib = _write(tmp_path / "mech" / "keeper.vm", 'import plane_keeper from "lib/plane.vm"\n'
                 "robot arm = fr3\nuse k = plane_keeper(arm.flange(0, 0, 0.1) m, world.yz, 800 N/m, 50 N, 10 N*s/m)\n")
    assert check(lib).ok  # the bundled library, from any folder


def test_template_expansion_is_bounded():
    """A 1.6 KB file whose unused templates nest 24 levels, each using the one below twice:
    checking every unused template would expand 2^24 bodies. The check stops at the limit."""
    from vmdsl.checker import MAX_TEMPLATE_DECLARATIONS, templates

    lines = ["template t0(a: point) {", "  mass q = 1 kg slides along world.z near a",
             "  spring s = linear(1 N/m) from a to q", "}"]
    for i in range(1, 25):
        lines += [f"template t{i}(a: point) {{", f"  use x = t{i - 1}(a)", f"  use y = t{i - 1}(a)", "}"]
    text = "\n".join(lines + ["param unused = 1 m"]) + "\n"
    assert len(text) < 1700
    counted = []
    original = templates.expansion_allowed

    def spy(checker, node, tmpl):
        allowed = original(checker, node, tmpl)
        counted.append(checker.expanded)
        return allowed

    templates.expansion_allowed = spy
    try:
        result = check(CHECK / "bomb.vm", text=text)
    finally:
        templates.expansion_allowed = original
    assert [d.code for d in result.diagnostics if d.severity == "error"] == ["E606"]
    assert max(counted) <= MAX_TEMPLATE_DECLARATIONS + 2 and len(counted) <= MAX_TEMPLATE_DECLARATIONS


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


# --set values are checked like the file's literals: ranges of arguments and masses, bounds
SET_CASES = {
    "k=-5 N/m": ("E308", "--set k", "with this value 'k' of spring 's' is -5 N/m; it must be zero or positive"),
    "m=0 kg": ("E308", "--set m", "with this value the mass of 'z' is 0 kg; it must be positive"),
    "k=600 N/m": ("E700", "--set k", "'k' = 600 N/m is outside its bounds [-1000, 500] N/m"),
    "k=5 N/m": (None, None, None),
}
RANGED = ("param m = 1 kg\nparam k = 10 N/m in [-1000 N/m, 500 N/m]\nmass z = m slides along world.z\n"
          "spring s = linear(k) on z.z\n")


@pytest.mark.parametrize("setting", sorted(SET_CASES))
def test_set_values_are_checked_like_literals(tmp_path, setting):
    code, file, message = SET_CASES[setting]
    path = _write(tmp_path / "ranged.vm", RANGED)
    mech = check(path).mechanism
    _, diags = resolve_params(mech, None, [setting.replace(" ", "", 1)])
    assert [(d.code, d.filename) for d in diags] == ([(code, file)] if code else []), [d.render() for d in diags]
    if code:
        assert message in diags[0].render() and (diags[0].span.line, diags[0].span.col) == (1, 1)
        r = run_cli("check", str(path), "--set", setting)
        assert r.returncode == 1 and f"{file}:1:1: error[{code}]" in r.stdout and "Traceback" not in r.stdout + r.stderr
    name, number = setting.split("=")[0], float(setting.split("=")[1].split()[0])
    _, diags = resolve_params(mech, None, {name: number})  # from Python, SI numbers: no text to point at
    assert [(d.code, d.filename) for d in diags] == ([(code, f"set {name}")] if code else [])


def test_command_line_codes_through_the_cli():
    r = run_cli("check", str(MECHANISMS / "rock_chop.vm"), "--set", "k2=150 N/", "--params", "sime")
    assert r.returncode == 1
    assert "error[E703]" in r.stdout and "error[E705]" in r.stdout
    assert "Traceback" not in r.stdout + r.stderr
