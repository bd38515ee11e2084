"""The `vmdsl` command through its real entry point: exit codes, formats, hostile inputs."""

from __future__ import annotations

import json
import os

import pytest

from conftest import MECHANISMS, run_cli


def test_check_mechanisms_exit_0():
    files = [str(p) for p in sorted(MECHANISMS.glob("*.vm"))]
    r = run_cli("check", *files)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 errors" in r.stdout


def test_check_errors_exit_1_and_are_located(tmp_path):
    bad = tmp_path / "bad.vm"
    bad.write_text("robot arm = fr3\nparam k = 30 N\nparam c = 1 N*s/m\npoint p = arm.flang(0, 0, 0) m\n"
                   "point q = world(0, 0, 0) m\nspring s = linear(k) from p to q\n")
    r = run_cli("check", str(bad))
    assert r.returncode == 1
    assert f"{bad}:4:15: error[E401]" in r.stdout
    assert "did you mean 'flange'?" in r.stdout
    assert "^^^^^" in r.stdout
    assert "Traceback" not in r.stdout + r.stderr


def test_json_format(tmp_path):
    bad = tmp_path / "bad.vm"
    bad.write_text("param a = 1 m + 2 N\n")
    r = run_cli("check", "--format", "json", str(bad))
    assert r.returncode == 1
    data = json.loads(r.stdout)
    assert data[0]["code"] == "E300" and data[0]["line"] == 1 and data[0]["column"] == 11
    assert data[0]["severity"] == "error" and data[0]["name"] == "dimension-mismatch"


@pytest.mark.parametrize("args", [[], ["check"], ["check", "--format", "xml", "x.vm"], ["nonsense"]])
def test_usage_errors_exit_2(args):
    r = run_cli(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr


def _hostile_inputs(tmp_path):
    binary = tmp_path / "binary.vm"
    binary.write_bytes(bytes(range(256)) * 4)
    latin = tmp_path / "latin1.vm"
    latin.write_bytes("param caf\xe9 = 1 m\n".encode("latin-1"))
    empty = tmp_path / "empty.vm"
    empty.write_text("")
    truncated = tmp_path / "truncated.vm"
    truncated.write_text((MECHANISMS / "rock_chop.vm").read_text()[:1500])
    huge = tmp_path / "huge.vm"
    huge.write_text("param a = 1 m\n" * 300_000)
    deep = tmp_path / "deep.vm"
    deep.write_text("param a = " + "(" * 5000 + "1" + ")" * 5000 + "\n")
    negations = tmp_path / "negations.vm"
    negations.write_text("param a = " + "-" * 5000 + "1\n")
    long_sum = tmp_path / "long_sum.vm"
    long_sum.write_text("param a = 1" + " + 1" * 20000 + "\n")
    unreadable = tmp_path / "unreadable.vm"
    unreadable.write_text("param a = 1 m\n")
    unreadable.chmod(0)
    directory = tmp_path / "dir.vm"
    directory.mkdir()
    return [binary, latin, empty, truncated, huge, deep, negations, long_sum, unreadable, directory,
            tmp_path / "missing.vm"]


def test_hostile_inputs_never_traceback(tmp_path):
    files = _hostile_inputs(tmp_path)
    r = run_cli("check", *map(str, files))
    assert r.returncode == 1
    assert "Traceback" not in r.stdout + r.stderr
    assert "internal error" not in r.stdout + r.stderr
    codes = {"binary.vm": "E002", "latin1.vm": "E002", "empty.vm": "E004", "huge.vm": "E003",
             "dir.vm": "E001", "missing.vm": "E001",
             "negations.vm": "E005", "long_sum.vm": "E005"}
    if os.geteuid() != 0:  # root reads everything
        codes["unreadable.vm"] = "E001"
    for name, code in codes.items():
        assert any(name in line and f"error[{code}]" in line for line in r.stdout.splitlines()), (name, r.stdout)


def test_set_and_params_are_checked(tmp_path):
    r = run_cli("check", str(MECHANISMS / "rock_chop.vm"), "--params", "sim", "--set", "k2=150N/m")
    assert r.returncode == 0, r.stdout
    r = run_cli("check", str(MECHANISMS / "rock_chop.vm"), "--set", "k2=150N", "--set", "kk=1", "--params", "sime")
    assert r.returncode == 1
    assert "error[E301]" in r.stdout and "error[E702]" in r.stdout and "error[E705]" in r.stdout
    assert "did you mean 'sim'?" in r.stdout


def test_graph_text_and_dot():
    r = run_cli("graph", str(MECHANISMS / "rock_chop.vm"))
    assert r.returncode == 0, r.stderr
    assert "p1" in r.stdout and "cut -> raise" in r.stdout and "virtual masses" in r.stdout
    r = run_cli("graph", str(MECHANISMS / "rock_chop.vm"), "--format", "dot")
    assert r.returncode == 0 and r.stdout.startswith("digraph")


def test_graph_reports_compile_errors():
    r = run_cli("graph", str(MECHANISMS / "rock_chop.vm"), "--set", "k1=3N")
    assert r.returncode == 1 and "error[E301]" in r.stderr and "Traceback" not in r.stderr


def test_version():
    r = run_cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("vmdsl ")
