"""A real `vmdsl simulate` leaves a recording that rerun accepts, with every element of the
mechanism, and `vmdsl replay --web` serves it."""

from __future__ import annotations

import json
import socket
import subprocess
import time
import urllib.request

import numpy as np
import pytest

from conftest import MECHANISMS, ROOT, run_cli, vmdsl_command
from runs import shared_run
from test_record import read_store, section_points, static_strings, store_rows, text_rows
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


def _entity_rows(path, entity: str, component: str, with_frame: bool = True) -> tuple[list[int], list, list]:
    """(sim_time [ns] per row, that row's ``component`` values, static CoordinateFrame (if
    ``with_frame``)) of ``entity``, read from the recording's chunks."""
    from rerun.chunk import RrdReader

    times, values, frame = [], [], None
    for chunk in RrdReader(path).stream().filter(content=entity):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if chunk.is_static:
            frame = batch.column("CoordinateFrame:frame").to_pylist()[0] if with_frame else None
            continue
        times += batch.column("sim_time").cast("int64").to_pylist()
        values += batch.column(next(n for n in names if n.endswith(component))).to_pylist()
    return times, values, frame


def test_recording_shows_the_contact_point_its_force_and_its_path_on_the_blade(simulated):
    """The board contact in the recording: the point on the board and the board's force as an
    arrow on the rows MuJoCo reports a contact (none elsewhere), equal to the time series; and
    its path over the last second in the knife link's frame, every point of it on the blade's
    edge arc (the knife geometry, indented at most 0.3 mm), rolling along the blade."""
    from vmdsl.record.scene import CONTACT_ARROW
    from vmdsl.sim import load_scene

    rrd = simulated / "recording.rrd"
    log = RunLog.load(simulated / "timeseries.parquet")
    row_of = {round(t * 1e9): i for i, t in enumerate(np.asarray(log["t"]).ravel())}
    found = np.asarray(log["contact/found"]).ravel() > 0
    times, points, frame = _entity_rows(rrd, "/scene/contact/point", "Points3D:positions")
    assert len(times) >= 300 and frame == ["base"]
    rows = [row_of[t] for t in times]
    assert [len(p) for p in points] == [int(found[i]) for i in rows]
    on = [k for k, i in enumerate(rows) if found[i]]
    assert len(on) > 200
    assert np.allclose([points[k][0] for k in on], log["contact/point"][[rows[k] for k in on]], atol=1e-6)
    _, vectors, _ = _entity_rows(rrd, "/scene/contact/force", "Arrows3D:vectors")
    expect = log["contact/force"][[rows[k] for k in on]] * CONTACT_ARROW
    assert np.allclose([vectors[k][0] for k in on], expect, atol=1e-6)
    _, strips, frame = _entity_rows(rrd, "/scene/contact/path", "LineStrips3D:strips")
    scene = load_scene("rock_chop")
    assert frame == [scene.knife_link]
    rot, pos = scene.spine_frame()  # the spine frame S in the link's frame
    knife = scene.knife
    yc, zc = knife.belly_center
    last = np.array(strips[-1][0])
    assert len(last) >= 50  # a second at the 100 Hz of the 3D view, nearly all in contact
    in_spine = (last - pos) @ rot
    radius = np.hypot(in_spine[:, 1] - yc, in_spine[:, 2] - zc)
    assert np.abs(radius - knife.belly_radius).max() < 3e-4
    assert knife.heel < in_spine[:, 1].min() and in_spine[:, 1].max() < knife.heel + knife.length
    assert np.ptp(in_spine[:, 1]) > 0.05  # it rolls along the blade within a cycle


def test_the_contact_path_goes_on_across_batches(simulated, tmp_path, monkeypatch):
    """The 3 s run streamed in row groups of 500 rows and sent in batches of 200 sampled rows:
    the contact path (the last second of contact points on the blade) continues from one batch
    into the next, as in the recording of the log held whole; nothing else differs but the
    mode lane and step plot (drawn a row group at a time)."""
    import vmdsl
    import vmdsl.record.recorder as recorder
    from test_record import recorded_differences, streamed_copy
    from vmdsl.outputs import layout_of
    from vmdsl.record import write_recording

    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm")
    log = RunLog.load(simulated / "timeseries.parquet")
    whole = write_recording(tmp_path / "whole.rrd", log, layout_of(mech), mech.profile)
    monkeypatch.setattr(recorder, "BATCH_ROWS", 200)  # 901 samples: 5 batches of 0.67 s
    parts = write_recording(tmp_path / "parts.rrd", streamed_copy(log, tmp_path / "parts", 500),
                            layout_of(mech), mech.profile)
    assert {d.split(" ")[0].rstrip(":") for d in recorded_differences(whole, parts)} == {"/mode", "/series/mode"}
    _, strips, _ = _entity_rows(parts, "/scene/contact/path", "LineStrips3D:strips")
    assert len(strips) == 301 and len(strips[-1][0]) >= 50  # the last: a second, from three batches


@pytest.fixture(scope="module")
def recorded_rock_chop(tmp_path_factory):
    """The rock chop for 8 s, seed 0, with its recording (several complete cycles)."""
    return shared_run(tmp_path_factory, "rock_chop.vm", 8.0, seed=0, record=True)


def test_the_recording_has_the_numbers_of_metrics_json(recorded_rock_chop):
    """f_cut, the cycles and the Poincare section of the recording are vmdsl.sim.metrics': the
    summary's f_cut is metrics.json's, each cycle's F_peak and period too, and the section's
    points are metrics.poincare_crossings of the saved time series at the section
    vmdsl.analysis.section_angle chooses."""
    from vmdsl.analysis import section_angle
    from vmdsl.sim.metrics import poincare_crossings

    run = recorded_rock_chop
    rrd = run / "recording.rrd"
    metrics = json.loads((run / "metrics.json").read_text())["metrics"]
    assert metrics["n_switch"] >= 5
    summary = static_strings(rrd, "/summary", "TextDocument:text")[0]
    assert f"f_cut: {metrics['f_cut']:.6g} Hz" in summary
    for entity, key in (("/cycles/F_peak", "f_peak"), ("/cycles/period", "period")):
        _, values, _ = _entity_rows(rrd, entity, "Scalars:scalars", with_frame=False)
        assert np.allclose([v[0] for v in values], [c[key] for c in metrics["cycles"]], rtol=1e-12, equal_nan=True)
    log = RunLog.load(run / "timeseries.parquet")
    cross = poincare_crossings(log, section_angle(log))
    times, points = section_points(rrd)
    assert len(cross) >= 3 and times == [round(t * 1e9) for t in cross.times]
    assert np.allclose([p[0] for p in points], np.column_stack([cross.q[:, 1], cross.dq[:, 1]]), atol=1e-6)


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


def test_a_sigterm_as_the_url_appears_leaves_no_viewer(simulated):
    """SIGTERM the moment `vmdsl replay --web` prints its URL (a caller that read it and is done):
    the viewer goes too. The URL is printed while the viewer starts, so the SIGTERM handler must
    be in place before (it was installed after, and a SIGTERM in between orphaned the viewer)."""
    for _ in range(3):
        port = _free_port()
        proc = subprocess.Popen(vmdsl_command() + ["replay", str(simulated / "recording.rrd"), "--web", "--port",
                                                   str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, cwd=ROOT)
        deadline = time.time() + 60
        while time.time() < deadline and "http://" not in proc.stdout.readline():
            pass
        proc.terminate()
        assert proc.wait(timeout=30) == 0
        left = "?"
        for _ in range(20):  # the viewer is stopped before vmdsl replay exits; allow the kernel a moment
            left = subprocess.run(["pgrep", "-f", "--", f"--web-viewer-port {port}"], capture_output=True,
                                  text=True).stdout.strip()
            if not left:
                break
            time.sleep(0.1)
        if left:
            subprocess.run(["pkill", "-f", "--", f"--web-viewer-port {port}"], check=False)
        assert not left, "the rerun viewer outlived `vmdsl replay`"


def test_replay_of_a_missing_file_is_an_error(tmp_path):
    r = run_cli("replay", str(tmp_path / "nope.rrd"))
    assert r.returncode == 1 and "no such recording" in r.stderr and "Traceback" not in r.stderr
