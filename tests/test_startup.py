"""Fast start (issue 16): each command loads the heavy libraries it needs and no other, so
`vmdsl check` costs Python, lark and the check, and a run without a robot does not load MuJoCo
or pinocchio. (benchmarks/startup.py measures the times.)"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import MECHANISMS, ROOT

HEAVY = ("numpy", "lark", "mujoco", "pinocchio", "pyarrow", "rerun", "matplotlib", "scipy", "glfw")

# runs the vmdsl command of argv[1:], then writes the heavy libraries it loaded to the pipe $LOADED_FD
RUNNER = r"""
import os, sys
HEAVY = %r
sys.argv = ["vmdsl"] + sys.argv[1:]
from vmdsl.cli import main
try:
    code = main()
except SystemExit as exc:
    code = exc.code
with os.fdopen(int(os.environ["LOADED_FD"]), "w") as out:
    out.write(" ".join(m for m in HEAVY if m in sys.modules))
sys.exit(code)
""" % (HEAVY,)


def run_loading(argv, cwd=ROOT, env=None) -> tuple[subprocess.CompletedProcess, set[str]]:
    """Run ``vmdsl ARGV`` in a new process: its result and the heavy libraries it loaded."""
    read, write = os.pipe()
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), "NO_COLOR": "1", **(env or {}), "LOADED_FD": str(write)}
    proc = subprocess.Popen([sys.executable, "-c", RUNNER, *argv], cwd=cwd, env=full_env, pass_fds=(write,),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    os.close(write)
    out, err = proc.communicate(timeout=120)
    with os.fdopen(read) as pipe:
        loaded = set(pipe.read().split())
    return subprocess.CompletedProcess(argv, proc.returncode, out, err), loaded


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "one"
    r, _ = run_loading(["simulate", str(MECHANISMS / "switching_1dof.vm"), "--duration", "0.05", "--no-record",
                        "--out", str(out)])
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.parametrize("argv,needs", [
    (["--help"], set()),
    (["check", "mechanisms/rock_chop.vm"], set()),
    (["check", "mechanisms/rock_chop.vm", "--set", "k2=150 N/m"], set()),
    (["simulate", "mechanisms/switching_1dof.vm", "--duration", "0.01", "--no-record", "--out", "{tmp}", "--force"],
     {"numpy", "pyarrow"}),
    (["simulate", "mechanisms/rock_chop.vm", "--duration", "0.001", "--no-record", "--out", "{tmp}", "--force"],
     {"numpy", "mujoco", "pinocchio", "pyarrow"}),
], ids=["help", "check", "check-set", "simulate-no-robot", "simulate-robot"])
def test_a_command_loads_what_it_needs(tmp_path, argv, needs):
    """Once the files' syntax trees are cached (the second run), lark is not loaded either: a
    number with a unit (--set, a scene's [provides]) is read without it."""
    argv = [a.replace("{tmp}", str(tmp_path / "run")) for a in argv]
    cache = {"VMDSL_CACHE_DIR": str(tmp_path / "cache")}
    first, loaded_first = run_loading(argv, env=cache)
    r, loaded = run_loading(argv, env=cache)
    assert first.returncode == r.returncode and r.returncode in (0, 33), r.stderr  # 33: no_cycles in a short rock chop
    assert loaded == needs
    assert loaded_first == needs | ({"lark"} if argv[0] in ("check", "simulate") else set())


def test_a_check_without_a_cache_loads_lark():
    r, loaded = run_loading(["check", "mechanisms/rock_chop.vm"], env={"VMDSL_CACHE_DIR": ""})
    assert r.returncode == 0, r.stderr
    assert loaded == {"lark"}


def test_a_summary_loads_no_simulator(run_dir):
    r, loaded = run_loading(["summary", str(run_dir)])
    assert r.returncode == 0, r.stderr
    assert loaded.isdisjoint({"mujoco", "pinocchio", "rerun", "matplotlib", "lark"})


@pytest.mark.parametrize("argv", [
    ["simulate", str(MECHANISMS / "switching_1dof.vm"), "--duration", "0.01"],
    ["simulate", str(MECHANISMS / "rock_chop.vm"), "--duration", "0.001"],  # the robot from the scene, as the file's
])
def test_simulate_checks_the_file_once(tmp_path, monkeypatch, argv):
    import vmdsl.checker
    from vmdsl.cli import main

    calls = []
    check = vmdsl.checker._check

    def counted(path, *args):
        calls.append(str(path))
        return check(path, *args)

    monkeypatch.setattr(vmdsl.checker, "_check", counted)
    assert main(argv + ["--no-record", "--out", str(tmp_path / "run")]) in (0, 33)
    assert calls == [argv[1]]


# ---------------------------------------------------------------- the parser's cache


@pytest.fixture
def parser_cache(monkeypatch, tmp_path):
    """vmdsl.parser with its parser made again and cached in ``tmp_path/cache``; ``built``
    counts the parsers built from the grammar (not loaded)."""
    from vmdsl import parser

    import lark

    built = []
    real = lark.Lark

    class Counting:
        load = staticmethod(real.load)

        def __new__(cls, *args, **kwargs):
            built.append(1)
            return real(*args, **kwargs)

    monkeypatch.setattr(lark, "Lark", Counting)
    monkeypatch.setenv("VMDSL_CACHE_DIR", str(tmp_path / "cache"))
    parser._parser.cache_clear()
    yield parser, built
    parser._parser.cache_clear()


def lark_class():
    import lark

    return getattr(lark.Lark, "load").__self__  # the real class behind the fixture's counter


def _cache_path(parser):
    return parser.cache_file(parser._GRAMMAR.read_text().replace("__UNIT__", parser.UNIT_PATTERN.replace("/", "\\/")))


def _parses(lark_parser) -> list:
    """The trees of every bundled mechanism (and its imports)."""
    files = sorted(MECHANISMS.rglob("*.vm")) + sorted((ROOT / "vmdsl" / "library").rglob("*.vm"))
    return [lark_parser.parse(f.read_text(), start="start") for f in files]


def test_the_parser_is_built_once_then_loaded_from_the_users_cache(parser_cache):
    parser, built = parser_cache
    first = parser._parser()
    path = _cache_path(parser)
    assert built == [1] and path.is_file()
    assert path.stat().st_mode & 0o777 == 0o600 and path.parent.stat().st_mode & 0o777 == 0o700
    parser._parser.cache_clear()
    loaded = parser._parser()
    assert built == [1]  # loaded, not built
    fresh = lark_class()(parser._GRAMMAR.read_text().replace("__UNIT__", parser.UNIT_PATTERN.replace("/", "\\/")),
                 **parser._LARK_OPTIONS)
    expected = _parses(fresh)
    assert len(expected) > 20 and _parses(loaded) == expected and _parses(first) == expected


def test_a_cache_that_cannot_be_written_only_costs_time(parser_cache, monkeypatch, tmp_path):
    parser, built = parser_cache
    (tmp_path / "a_file").write_text("")
    monkeypatch.setenv("VMDSL_CACHE_DIR", str(tmp_path / "a_file" / "cache"))  # its folder cannot be made
    from vmdsl.checker import check

    assert check(MECHANISMS / "rock_chop.vm").ok
    parser._parser.cache_clear()
    assert check(MECHANISMS / "rock_chop.vm").ok
    assert built == [1, 1]
    monkeypatch.setenv("VMDSL_CACHE_DIR", "")  # no cache
    assert parser.cache_file("grammar") is None


def test_a_changed_cache_file_runs_no_code_and_is_replaced(parser_cache, tmp_path):
    import pickle

    parser, built = parser_cache
    path = _cache_path(parser)
    path.parent.mkdir(mode=0o700)
    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))  # would create the marker file when unpickled

    path.write_bytes(pickle.dumps({"data": Payload(), "memo": {}}))
    path.chmod(0o600)
    assert parser._parser().parse("robot arm = fr3", start="start") is not None
    assert not marker.exists() and built == [1]
    parser._parser.cache_clear()
    parser._parser()
    assert built == [1]  # the rebuilt parser replaced it


def test_a_cache_file_others_may_write_is_not_loaded(parser_cache):
    parser, built = parser_cache
    parser._parser()
    path = _cache_path(parser)
    path.chmod(0o666)
    parser._parser.cache_clear()
    parser._parser()
    assert built == [1, 1] and path.stat().st_mode & 0o777 == 0o600


def test_simulate_builds_the_plant_specification_and_finds_the_start_pose_once(tmp_path, monkeypatch):
    """One run asks for its scene's specification and start pose several times (before taking
    the folder, for the plant, the backend and the recording's shapes): each is made once."""
    import vmdsl.sim.model
    import vmdsl.sim.startpose
    from vmdsl.cli import main

    calls = {"spec": 0, "ik": 0}
    make_spec, solve = vmdsl.sim.model._model_spec, vmdsl.sim.startpose.solve_ik

    def counted_spec(scene):
        calls["spec"] += 1
        return make_spec(scene)

    def counted_ik(*args, **kwargs):
        calls["ik"] += 1
        return solve(*args, **kwargs)

    monkeypatch.setattr(vmdsl.sim.model, "_model_spec", counted_spec)
    monkeypatch.setattr(vmdsl.sim.startpose, "solve_ik", counted_ik)
    argv = ["simulate", str(MECHANISMS / "rock_chop.vm"), "--duration", "0.001", "--out", str(tmp_path / "run")]
    assert main(argv) == 33  # no_cycles, with its recording (the shapes)
    assert calls == {"spec": 1, "ik": 1}
    assert (tmp_path / "run" / "recording.rrd").is_file()


def _bundled_files():
    return sorted(MECHANISMS.rglob("*.vm")) + sorted((ROOT / "vmdsl" / "library").rglob("*.vm"))


def test_a_files_syntax_tree_is_parsed_once_then_read_from_the_cache(parser_cache, monkeypatch):
    from vmdsl import nodes
    from vmdsl.source import Source

    parser, _ = parser_cache
    parsed = []
    real = parser._parse
    monkeypatch.setattr(parser, "_parse", lambda source, start: parsed.append(source.name) or real(source, start))
    files = _bundled_files()
    first = [parser.parse(Source(str(f), f.read_text())) for f in files]
    assert len(parsed) == len(files) > 20
    for f, tree in zip(files, first):
        source = Source(str(f), f.read_text())
        again = parser.parse(source)
        assert nodes.dump(again) == nodes.dump(tree) == nodes.dump(real(source, "start"))
        spans = [item.span for item in again.items]
        assert spans and all(span.source is source for span in spans)  # the caller's source, not a copy
    assert len(parsed) == len(files)  # the second time, every tree came from the cache


def test_a_changed_file_or_a_syntax_error_is_parsed_again(parser_cache, monkeypatch):
    from vmdsl.diagnostics import DiagnosticError
    from vmdsl.source import Source

    parser, _ = parser_cache
    parsed = []
    real = parser._parse
    monkeypatch.setattr(parser, "_parse", lambda source, start: parsed.append(source.text) or real(source, start))
    one = parser.parse(Source("m.vm", "param k = 30 N/m\n"))
    other = parser.parse(Source("m.vm", "param k = 40 N/m\n"))  # the same name, another text
    assert (one.items[0].value.value, other.items[0].value.value) == (30.0, 40.0) and len(parsed) == 2
    for _ in range(2):
        with pytest.raises(DiagnosticError):
            parser.parse(Source("bad.vm", "param k = \n"))
    assert len(parsed) == 4


def test_a_changed_tree_cache_runs_no_code(parser_cache, tmp_path):
    import pickle

    from vmdsl.source import Source

    parser, _ = parser_cache
    source = Source("m.vm", "param k = 30 N/m\n")
    path = parser._tree_file(source)
    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    path.parent.mkdir(parents=True, mode=0o700)
    path.write_bytes(pickle.dumps((parser._text_key(source), Payload())))
    path.chmod(0o600)
    assert parser.parse(source).items[0].value.value == 30.0
    assert not marker.exists()


def test_the_tree_cache_keeps_the_last_files(parser_cache, monkeypatch):
    from vmdsl.source import Source

    parser, _ = parser_cache
    monkeypatch.setattr(parser, "TREE_ENTRIES", 3)
    import time

    for i in range(5):
        source = Source(f"m{i}.vm", f"param k = {i} N/m\n")
        parser.parse(source)
        stamp = time.time() - 100 + i  # distinct ages (file times may be coarser than these writes)
        os.utime(parser._tree_file(source), (stamp, stamp))
    kept = sorted(p.name for p in parser._tree_file(Source("m0.vm", "")).parent.glob("*.pickle"))
    assert kept == sorted(parser._tree_file(Source(f"m{i}.vm", "")).name for i in (2, 3, 4))


@pytest.mark.parametrize("text", [
    "0.42 m", "150 N/m", "150N/m", "30", " 2 mm ", "1e-05 m", "1.5e3 N*s/m", "3.", "0.06 rad", "10 N*m/rad",
    "2 m/s^2", "7 ms", "1 kg*m^2", "12 s\t",
])
def test_a_plain_number_is_read_as_the_grammar_reads_it(text):
    """A number with a unit (what a scene provides, most --set values) is read without lark;
    the node is the one the grammar's parse builds, spans included."""
    from lark import Token

    from vmdsl import parser
    from vmdsl.source import Source

    source = Source("--set v", text)
    fast = parser._plain_number(source)
    tree = parser._Build(source, Token).transform(parser._parser().parse(text, start="value"))
    def extent(span):
        return None if span is None else (span.start, span.end)

    assert fast is not None and type(fast) is type(tree)
    assert (fast.value, fast.unit, extent(fast.span), extent(fast.unit_span)) == \
        (tree.value, tree.unit, extent(tree.span), extent(tree.unit_span))


@pytest.mark.parametrize("text", ["-1 m", "(0, 1, 2) m", "k1", "2 * k", "3 mm2", "1 m # note", ".5 m", "1..4", "2 m\n"])
def test_anything_else_goes_to_the_grammar(text):
    from vmdsl import parser
    from vmdsl.source import Source

    assert parser._plain_number(Source("--set v", text)) is None


def test_the_plain_number_is_the_grammars_number():
    import re

    from vmdsl import parser

    grammar = (ROOT / "vmdsl" / "grammar.lark").read_text()
    assert re.search(r"^NUMBER: /(.*?)/ ", grammar, re.M).group(1) == parser._NUMBER.pattern
