"""Faults of a real `vmdsl simulate` / `vmdsl run` process: SIGINT and SIGTERM (also a second
one while the files are written), SIGKILL while a file is written, two writers into one folder,
and a disk that fills during a robot run. Each checks the exit code, the message, and that no
final file is corrupt."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import time
from pathlib import Path

import pytest

from conftest import MECHANISMS, ROOT, run_cli, vmdsl_command
from faults import check_files, fill, leftovers, tmpfs
from vmdsl.outputs import MARKER, OutputError, RunFolder

ROCK = str(MECHANISMS / "rock_chop.vm")
ALL_FILES = {"timeseries.parquet": True, "events.json": True, "metrics.json": True, "recording.rrd": True}


def start(*args: str) -> subprocess.Popen:
    """`vmdsl ARGS` in the background, returned once it has taken its output folder (its
    first stderr line, ``output: ...``)."""
    env = dict(os.environ, NO_COLOR="1", PYTHONPATH=str(ROOT))
    env.pop("VMDSL_DEBUG", None)
    proc = subprocess.Popen(vmdsl_command() + list(args), cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    first = proc.stderr.readline()
    assert first.startswith("output: "), first + proc.stderr.read()
    return proc


def finish(proc: subprocess.Popen, timeout: float = 180) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def wait_for(predicate, timeout: float = 120, every: float = 0.001) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(every)
    return False


def metrics(folder: Path) -> dict:
    return json.loads((folder / "metrics.json").read_text())


#: Long enough that a signal 0.3 s after the folder is taken arrives while the run goes on: the
#: C loop simulates 60 s in ~1 s (vmdsl simulate's default, docs/cli.md).
LONG = "120s"


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_simulate_which_saves_what_it_has(tmp_path, signum):
    out = tmp_path / "out"
    proc = start("simulate", ROCK, "--duration", LONG, "--out", str(out))
    time.sleep(0.3)
    proc.send_signal(signum)
    code, stdout, err = finish(proc)
    name = "Ctrl-C (SIGINT)" if signum == signal.SIGINT else "SIGTERM"
    assert code == 130, err
    assert stdout.startswith(f"interrupted: interrupted by {name} at t = ")
    assert check_files(out) == ALL_FILES
    m = metrics(out)
    assert (m["status"], m["reason"], m["partial"], m["duration"]) == ("interrupted", "interrupted", True, 120.0)
    assert 0 <= m["t_end"] < 120.0 and m["errors"] == []
    assert not (out / MARKER).exists() and leftovers(out) == []
    assert "Traceback" not in err


def test_a_second_ctrl_c_while_saving_loses_nothing(tmp_path):
    out = tmp_path / "out"
    proc = start("simulate", ROCK, "--duration", LONG, "--out", str(out))
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    assert wait_for(lambda: leftovers(out)), "the files were never written"
    proc.send_signal(signal.SIGINT)  # while a file is being written
    proc.send_signal(signal.SIGTERM)
    code, _, err = finish(proc)
    assert code == 130, err
    assert "saving the run's files first; they are complete in a moment" in err
    assert check_files(out) == ALL_FILES and metrics(out)["status"] == "interrupted"
    assert not (out / MARKER).exists() and leftovers(out) == []


@pytest.mark.parametrize("victim", ["timeseries.parquet", "recording.rrd"])
def test_sigkill_while_a_file_is_written(tmp_path, victim):
    """Killed while ``victim`` is half written: that name does not exist, every file that does
    is complete, the folder is marked INCOMPLETE, and the next run needs --force."""
    out = tmp_path / "out"
    proc = start("simulate", ROCK, "--duration", "3s", "--out", str(out))
    tmp = f".tmp-{proc.pid}-{victim}"
    assert wait_for(lambda: (out / tmp).exists()), finish(proc)[2]
    proc.kill()
    finish(proc)
    present = check_files(out)
    assert present[victim] is False and present["metrics.json"] is False
    assert json.loads((out / MARKER).read_text())["pid"] == proc.pid
    with pytest.raises(OutputError, match=r"holds an earlier run that did not finish \(INCOMPLETE\)"):
        RunFolder.open(out)
    RunFolder.open(out, force=True).close(complete=False)  # --force clears it, .tmp-* included
    assert os.listdir(out) == []


@pytest.mark.slow
def test_sigkill_at_random_points_of_the_write_phase(tmp_path):
    """Eight kills at seeded random times between the start of the writes and their end (as
    timed on a first run)."""
    rng = random.Random(9)
    out = tmp_path / "probe"
    t0 = time.monotonic()
    proc = start("simulate", ROCK, "--duration", "20s", "--out", str(out))
    assert wait_for(lambda: leftovers(out))
    t_write = time.monotonic() - t0
    assert wait_for(lambda: (out / "metrics.json").exists())
    t_end = time.monotonic() - t0
    assert finish(proc)[0] == 0
    outcomes = []
    for i in range(8):
        out = tmp_path / f"kill{i}"
        t0 = time.monotonic()
        proc = start("simulate", ROCK, "--duration", "20s", "--out", str(out))
        time.sleep(max(0.0, rng.uniform(t_write, t_end) - (time.monotonic() - t0)))
        proc.kill()
        finish(proc)
        present = check_files(out)  # every final file that exists is complete
        complete = all(present.values())
        assert complete != (out / MARKER).exists(), (i, present)
        outcomes.append(sum(present.values()))
    print("final files present after each kill:", outcomes)
    assert min(outcomes) < 4, "no kill landed in the write phase"


def test_two_writers_into_one_folder(tmp_path):
    out = tmp_path / "out"
    holder = RunFolder.open(out, command="vmdsl simulate other.vm")
    try:
        r = run_cli("simulate", ROCK, "--duration", "1s", "--out", str(out))
    finally:
        holder.close(complete=False)
    assert r.returncode == 5, r.stderr
    assert (f"vmdsl simulate: error: the output folder {out} is in use by another run (pid {os.getpid()}: "
            "vmdsl simulate other.vm, since ") in r.stderr
    assert "hint: wait for that run to finish, or choose another --out" in r.stderr
    assert r.stdout == "" and os.listdir(out) == []


def test_run_on_a_full_disk_is_refused_before_connecting(tmp_path):
    with tmpfs(tmp_path / "disk", "200k") as disk:
        # 192.0.2.1 never answers: the folder check must come first
        r = run_cli("run", str(MECHANISMS / "reach.vm"), "--robot-ip", "192.0.2.1", "--out", str(disk / "run"))
        assert r.returncode == 4, r.stderr
        assert "free; this run needs about" in r.stderr and "connect" not in r.stderr


@pytest.mark.hardware
def test_run_whose_disk_fills_during_the_run_is_an_error(tmp_path):
    pytest.importorskip("franky")
    pytest.importorskip("franky_sim")
    with tmpfs(tmp_path / "disk", "40m") as disk:
        out = disk / "run"
        proc = start("run", str(MECHANISMS / "reach.vm"), "--sim", "--duration", "2s", "--out", str(out))
        fill(disk)  # the robot is running; the disk has no room left for its files
        code, stdout, err = finish(proc)
        assert code == 4, err
        assert "the run's files are incomplete" in err and "No space left on device" in err
        assert "exit code 4" in err
        check_files(out)  # whatever exists is complete
        assert leftovers(out) == [] and (out / MARKER).exists()
