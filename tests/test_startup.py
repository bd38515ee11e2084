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
    (["check", "mechanisms/rock_chop.vm"], {"lark"}),
    (["check", "mechanisms/rock_chop.vm", "--set", "k2=150 N/m"], {"lark"}),
    (["simulate", "mechanisms/switching_1dof.vm", "--duration", "0.01", "--no-record", "--out", "{tmp}"],
     {"numpy", "lark", "pyarrow"}),
    (["simulate", "mechanisms/rock_chop.vm", "--duration", "0.001", "--no-record", "--out", "{tmp}"],
     {"numpy", "lark", "mujoco", "pinocchio", "pyarrow"}),
], ids=["help", "check", "check-set", "simulate-no-robot", "simulate-robot"])
def test_a_command_loads_what_it_needs(tmp_path, argv, needs):
    argv = [a.replace("{tmp}", str(tmp_path / "run")) for a in argv]
    r, loaded = run_loading(argv)
    assert r.returncode in (0, 33), r.stderr  # 33: no_cycles in a short rock chop
    assert loaded == needs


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
