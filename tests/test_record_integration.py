"""A real `vmdsl simulate` leaves a recording that rerun accepts, with every element of the
mechanism, and `vmdsl replay --web` serves it."""

from __future__ import annotations

import json
import socket
import subprocess
import time
import urllib.request

import pytest

from conftest import MECHANISMS, ROOT, run_cli, vmdsl_command
from test_record import read_store, store_rows, text_rows
from vmdsl.record import entity_path, event_text
from vmdsl.record.replay import rerun_binary
from vmdsl.runlog import RunLog


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    r = run_cli("simulate", str(MECHANISMS / "rock_chop.vm"), "--duration", "3s", "--out", str(out))
    assert r.returncode in (0, 33), r.stderr  # 33 no_cycles: too short for a complete cycle is fine here
    assert "Traceback" not in r.stderr
    return out


def test_simulate_leaves_a_verified_recording(simulated):
    rrd = simulated / "recording.rrd"
    assert rrd.exists()
    res = subprocess.run([rerun_binary(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


def test_recording_holds_the_mechanism(simulated):
    import vmdsl

    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm")
    rows = store_rows(read_store(simulated / "recording.rrd"))
    for name, _kind in mech.describe()["points"]:
        assert rows[entity_path("/mechanism/points", name)]["rows"] >= 300, name  # 3 s at 100 Hz
    for name, _category, ends in mech.describe()["elements"]:
        assert entity_path("/mechanism/elements", name) in rows, name
    assert "sim_time" in rows["/mechanism/points/p1"]["timelines"]
    assert any(k.startswith("/scene/knife") for k in rows) and "/scene/board" in rows


def test_recorded_switches_equal_the_controller_log(simulated):
    events = json.loads((simulated / "events.json").read_text())
    switches = sorted((e for e in events if e["kind"] == "switch"), key=lambda e: e["t"])
    assert switches, "the rock chop switches within 3 s"
    log = RunLog.load(simulated / "timeseries.parquet")
    assert [e for e in log.events if e["kind"] == "switch"] == switches
    logged = text_rows(simulated / "recording.rrd", "/events/switch")
    assert [(t, text) for t, text, _ in logged] == [(round(e["t"] * 1e9), event_text(e)) for e in switches]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_replay_web_serves_the_recording(simulated):
    port = _free_port()
    proc = subprocess.Popen(vmdsl_command() + ["replay", str(simulated / "recording.rrd"), "--web", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        url = None
        deadline = time.time() + 60
        while time.time() < deadline and url is None:
            line = proc.stdout.readline()
            if "http://" in line:
                url = line.split(": ", 1)[1].strip()
        assert url and url.startswith(f"http://127.0.0.1:{port}")
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as resp:
            assert resp.status == 200
    finally:
        proc.terminate()  # vmdsl replay stops its viewer on SIGTERM
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    time.sleep(0.5)
    left = subprocess.run(["pgrep", "-f", "--", f"--web-viewer-port {port}"], capture_output=True, text=True)
    if left.stdout.strip():
        subprocess.run(["pkill", "-f", "--", f"--web-viewer-port {port}"], check=False)
    assert not left.stdout.strip(), "the rerun viewer outlived `vmdsl replay`"


def test_replay_of_a_missing_file_is_an_error(tmp_path):
    r = run_cli("replay", str(tmp_path / "nope.rrd"))
    assert r.returncode == 1 and "no such recording" in r.stderr and "Traceback" not in r.stderr
