"""The bundled mechanisms on a Franka arm through the real protocol: `vmdsl run` against a
franky-sim server (started by the command or by the test on a free loopback address)."""

from __future__ import annotations

import importlib.util
import os
import re
import signal

import numpy as np
import pytest

import vmdsl
from conftest import FIXTURES, MECHANISMS, run_cli
from vmdsl.runlog import RunLog

pytestmark = [
    pytest.mark.hardware,
    pytest.mark.skipif(not (importlib.util.find_spec("franky") and importlib.util.find_spec("franky_sim")),
                       reason="needs franky-control and franky-sim (pip install -e '.[hardware]')"),
]

REACH_TOLERANCE = 0.01  # [m] after 4 s; franky-sim's joint friction leaves a few mm


def test_reach_converges_to_its_target(tmp_path):
    r = run_cli("run", str(MECHANISMS / "reach.vm"), "--sim", "--duration", "4s", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "loop timing" in r.stderr and "deadline misses" in r.stderr
    assert "result at t = " in r.stdout and "tool -> target" in r.stdout  # the summary (vmdsl.summary)
    log = RunLog.load(tmp_path / "timeseries.parquet")
    dist = np.linalg.norm(log["point/tool"] - log["point/target"], axis=1)
    assert dist[0] > 0.05  # it had somewhere to go
    assert dist[-1] < REACH_TOLERANCE, f"tool is {dist[-1]:.4f} m from its target"
    assert (tmp_path / "recording.rrd").exists() and (tmp_path / "metrics.json").exists()


def test_rock_chop_runs_without_faults(tmp_path):
    """franky-sim has neither board nor knife, so each cut pulls the arm down through where the
    board would be. With the paper's slow set (pb follows r2 with tau = 0.5 s) that stays within
    the limits for seconds."""
    r = run_cli("run", str(MECHANISMS / "rock_chop.vm"), "--sim", "--scene", "rock_chop", "--params", "slow",
                "--duration", "3s", "--out", str(tmp_path), "--no-record")
    assert r.returncode == 0, r.stderr
    log = RunLog.load(tmp_path / "timeseries.parquet")
    # it ran the whole 3 s; how many of the 3000 ticks franky-sim's loopback delivers depends on
    # the machine's load (each tick it misses is a row fewer), so the rows are bounded loosely
    assert log["t"][-1] >= 2.99 and len(log) > 1500 and np.all(np.isfinite(log["tau"][:-1]))
    assert set(np.unique(log["mode"][np.isfinite(log["mode"])])) <= {0.0, 1.0}


class KillsTheServer:
    """A compiled mechanism that SIGKILLs the franky-sim server from inside its ``at``-th step
    (the first step is the loop's probe of the first torque)."""

    def __init__(self, mech, server, at):
        self._mech, self._server, self._at, self.ticks = mech, server, at, 0

    def __getattr__(self, name):
        return getattr(self._mech, name)

    def step(self, ctx, t, q, dq):
        self.ticks += 1
        if self.ticks == self._at:
            os.killpg(self._server.proc.pid, signal.SIGKILL)
        return self._mech.step(ctx, t, q, dq)


def test_lost_connection_stops_safely_and_keeps_the_recording(tmp_path):
    from vmdsl.hardware.session import run_on_robot
    from vmdsl.hardware.simserver import SimServer

    mech = vmdsl.compile(MECHANISMS / "reach.vm")
    with SimServer(q0=mech.profile.q_start) as server:
        result = run_on_robot(KillsTheServer(mech, server, at=801), server.hostname, 10.0, tmp_path,
                              realtime="ignore", out=None)
    assert result.reason == "connection_lost" and result.exit_code != 0
    log = RunLog.load(tmp_path / "timeseries.parquet")
    assert 800 <= len(log) < 810  # the ticks up to the failure (and states already on their way), not more
    assert (tmp_path / "recording.rrd").stat().st_size > 0
    assert any(e.get("kind") == "stop" and e.get("reason") == "connection_lost" for e in log.events)


def test_nan_from_a_parameter_override_stops_safely(tmp_path):
    r = run_cli("run", str(FIXTURES / "hardware" / "nan_floor.vm"), "--sim", "--duration", "5s",
                "--set", "floor=0.36m", "--out", str(tmp_path))
    assert r.returncode == 21, r.stderr  # nonfinite_torque
    assert "Traceback" not in r.stderr
    log = RunLog.load(tmp_path / "timeseries.parquet")
    assert 100 < len(log) < 5000
    assert (tmp_path / "recording.rrd").exists()


def test_rock_chop_without_a_board_stops_at_the_velocity_limit(tmp_path):
    """The paper's fast set with a 5 ms follower, k2 doubled and nothing to cut into: the arm
    speeds up towards the cut reference under the missing board until a joint passes 90% of its
    speed limit (joint 3 at ~0.87 s, its velocity still rising by ~11 rad/s^2); the loop stops it,
    keeps the log, and says so. With the set's own k2 = 200 N/m the first stroke peaks just
    under the threshold and a later one may or may not cross it, depending on the loop's timing;
    the default set, tau = 0.1 s, stays well below it without a board. The result line reports
    the last row the mechanism evaluated, not the fault's row (which holds the robot state only)."""
    r = run_cli("run", str(MECHANISMS / "rock_chop.vm"), "--sim", "--scene", "rock_chop", "--duration", "4s",
                "--params", "fast", "--set", "tau=5 ms", "--set", "k2=400 N/m", "--out", str(tmp_path))
    assert r.returncode == 23 and "joint_velocity_limit" in r.stderr, r.stderr
    log = RunLog.load(tmp_path / "timeseries.parquet")
    assert 500 < len(log) < 1500 and (tmp_path / "recording.rrd").exists()
    result = next(line for line in r.stdout.splitlines() if line.startswith("result at t"))
    assert not re.search(r"\bnan\b", result) and re.search(r"p1 -> pa [0-9.]+ mm", result), result
    # the energy it reports is what acts on the robot, apart from the followers' bookkeeping
    assert re.search(r"stored acting on the robot [0-9.]+ J \(peak [0-9.]+ J", result), result
    assert "followers' bookkeeping (not felt by the robot)" in result, result


def test_rock_chop_from_its_profile_pose_is_refused(tmp_path):
    """At the profile's start pose the knife is far from the cut reference: the first torque
    on the wrist exceeds its 12 N*m limit, so the run must not start."""
    r = run_cli("run", str(MECHANISMS / "rock_chop.vm"), "--sim", "--duration", "2s", "--out", str(tmp_path),
                "--no-record")
    assert r.returncode == 15 and "initial_torque" in r.stderr


def test_run_usage_errors():
    r = run_cli("run", str(MECHANISMS / "reach.vm"))
    assert r.returncode == 2 and "--robot-ip" in r.stderr
    r = run_cli("run", str(MECHANISMS / "switching_1dof.vm"), "--sim")
    assert r.returncode == 1 and "no robot" in r.stderr
