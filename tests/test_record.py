"""Tests of the rerun recording, replay and live stream (vmdsl.record).

A synthetic rock-chop run (oscillating knife points, springs and dampers, switch events,
a fault) stands in for the simulator; recordings are read back with rerun's own reader and
checked with the ``rerun`` binary. ``-m slow`` adds the headless screenshot test.
"""

from __future__ import annotations

import inspect
import shutil
import socket
import subprocess
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from vmdsl.geometry import Shape
from vmdsl.record import (
    ENERGY_PANELS,
    ElementSpec,
    LiveStream,
    MechanismLayout,
    PointSpec,
    RecordError,
    ReplayError,
    decimation_indices,
    energy_panels,
    energy_term_unit,
    energy_terms,
    entity_path,
    event_text,
    replay,
    rerun_binary,
    write_recording,
)
from vmdsl.record.blueprint import blueprint_part, default_blueprint
from vmdsl.record.series import section_crossings_of
from vmdsl.robots import load_profile
from vmdsl.runlog import RunLog

# ---------------------------------------------------------------------------------------------
# A synthetic rock chop
# ---------------------------------------------------------------------------------------------

ROBOT_POINTS = ["p1", "p2", "p3", "p4", "p5", "p6"]
VIRTUAL_POINTS = ["pa", "pb", "m3", "m4", "m5", "m6"]
REFERENCE_POINTS = ["r21", "r22"]


def rock_chop_layout() -> MechanismLayout:
    """14 points and 15 elements shaped like the paper's mechanism (template instances are
    dotted: ``p3.spring``)."""
    points = (
        [PointSpec(n, "robot") for n in ROBOT_POINTS]
        + [PointSpec(n, "virtual") for n in VIRTUAL_POINTS]
        + [PointSpec(n, "reference") for n in REFERENCE_POINTS]
    )
    elements = [
        ElementSpec("k1", "spring", ("p1", "pa")),
        ElementSpec("c1", "damper", ("p1", "pa")),
        ElementSpec("k2", "spring", ("p2", "pb")),
        ElementSpec("c2", "damper", ("p2", "pb")),
        ElementSpec("kb", "spring", ("pb", "r21")),
        ElementSpec("cb", "damper", ("pb", "r21")),
    ]
    for i in range(3, 7):
        elements.append(ElementSpec(f"p{i}.spring", "spring", (f"p{i}", f"m{i}")))
        elements.append(ElementSpec(f"p{i}.damper", "damper", (f"p{i}", f"m{i}")))
    elements.append(ElementSpec("pa.slide", "follower", None))
    return MechanismLayout(tuple(points), tuple(elements), ("cut", "raise"), "fr3")


def rock_chop_log(seconds: float = 4.0, rate: float = 1000.0, fault: bool = True) -> RunLog:
    """A fake rock-chop RunLog: the knife rocks at ~1.1 Hz, ``cut -> raise`` when the spine
    is level, ``raise -> cut`` at the top; springs are linear, dampers viscous."""
    layout = rock_chop_layout()
    n = int(round(seconds * rate))
    t = np.arange(n) / rate
    w = 2 * np.pi * 1.1
    phase = w * t
    groups = {"t": 1, "q": 7, "dq": 7, "mode": 1, "wrench": 6}
    for p in layout.points:
        groups[f"point/{p.name}"] = 3
    for e in layout.elements:
        for qty in ("extension", "rate", "force", "power", "energy"):
            groups[f"element/{e.name}/{qty}"] = 1
        if e.ends:
            groups[f"element/{e.name}/force_vec"] = 3
    for term in ("stored", "virtual_kinetic", "dissipation_power", "robot_kinetic", "total"):
        groups[f"energy/{term}"] = 1
    log = RunLog(groups, capacity=max(n, 1), meta={"mechanism": "synthetic_rock_chop.vm",
                                                 "scene": "board_and_knife", "k1": 400.0})
    log.n = n
    if n == 0:
        return log
    profile = load_profile("fr3")
    q0 = profile.q_start
    settle = 1 - 0.6 * np.exp(-t / 1.5)  # amplitude grows into the limit cycle
    q = np.tile(q0, (n, 1))
    q[:, 0] += 0.06 * settle * np.sin(phase)
    q[:, 1] += 0.10 * settle * np.sin(phase + 0.4)
    q[:, 3] += 0.14 * settle * np.sin(phase + 0.2)
    q[:, 5] += 0.12 * settle * np.sin(phase - 0.3)
    dq = np.gradient(q, t, axis=0) if n > 1 else np.zeros_like(q)
    log["t"][:] = t
    log["q"][:] = q
    log["dq"][:] = dq
    mode = (np.sin(phase) > 0).astype(float)  # 0 cut, 1 raise
    log["mode"][:] = mode

    knife_origin, knife_rot = knife_frames(profile, q)
    local = {  # in the knife frame: x normal to the blade, y towards the tip, z up
        "p1": (0.0, 0.10, -0.03), "p2": (0.0, -0.08, -0.03),
        "p3": (0.05, 0.05, 0.06), "p4": (0.05, -0.05, 0.06),
        "p5": (-0.05, 0.05, 0.06), "p6": (-0.05, -0.05, 0.06),
    }
    pos = {name: knife_origin + np.einsum("nij,j->ni", knife_rot, np.array(xyz))
           for name, xyz in local.items()}
    board_top = float(pos["p1"][:, 2].min()) - 0.004
    log.meta["board_top"] = board_top
    x0 = float(pos["p1"][:, 0].mean())
    y2 = float(pos["p2"][:, 1].mean())
    pos["pa"] = np.column_stack([np.full(n, x0), pos["p1"][:, 1], np.full(n, board_top - 0.02)])
    r21 = np.array([x0, y2, board_top - 0.03])
    r22 = np.array([x0, y2, board_top + 0.22])
    pb_target = np.where(mode[:, None] > 0.5, r22, r21)
    pos["pb"] = pos["p2"] * 0.5 + pb_target * 0.5
    pos["r21"] = np.tile(r21, (n, 1))
    pos["r22"] = np.tile(r22, (n, 1))
    for i in range(3, 7):
        plane = x0 + (0.05 if i < 5 else -0.05)
        pos[f"m{i}"] = pos[f"p{i}"] * [0.0, 1.0, 1.0] + [plane, 0.0, 0.0]
    for name, xyz in pos.items():
        log[f"point/{name}"][:] = xyz

    stored = np.zeros(n)
    for e in layout.elements:
        if e.ends is None:
            ext = 0.01 * np.sin(phase)
            force = -50 * ext
            vec = None
        else:
            a, b = pos[e.ends[0]], pos[e.ends[1]]
            d = b - a
            ext = np.linalg.norm(d, axis=1)
            if e.category == "spring":
                k = 400.0
                vec = k * d
                force = k * ext
            else:
                c = 20.0
                vec = c * np.gradient(d, t, axis=0)
                force = np.linalg.norm(vec, axis=1)
            log[f"element/{e.name}/force_vec"][:] = vec
        rate_ = np.gradient(ext, t)
        log[f"element/{e.name}/extension"][:] = ext
        log[f"element/{e.name}/rate"][:] = rate_
        log[f"element/{e.name}/force"][:] = force
        log[f"element/{e.name}/power"][:] = force * rate_
        energy = 0.5 * 400.0 * ext**2 if e.category == "spring" else np.zeros(n)
        log[f"element/{e.name}/energy"][:] = energy
        stored += energy
    kinetic_v = 0.5 * 2.0 * np.sum(np.gradient(pos["pa"], t, axis=0) ** 2, axis=1)
    kinetic_r = 0.5 * np.sum(dq**2, axis=1)
    log["energy/stored"][:] = stored
    log["energy/virtual_kinetic"][:] = kinetic_v
    log["energy/robot_kinetic"][:] = kinetic_r
    log["energy/dissipation_power"][:] = sum(  # c * rate^2 of the dampers [W]
        20.0 * log[f"element/{e.name}/rate"] ** 2 for e in layout.elements if e.category == "damper")
    log["energy/total"][:] = stored + kinetic_v + kinetic_r
    cut = mode < 0.5
    fz = np.where(cut, 8 + 6 * np.abs(np.sin(phase)), 1.0) + 0.2 * np.sin(37 * t)
    log["wrench"][:] = np.column_stack([0.3 * np.sin(3 * t), 0.5 * np.cos(2 * t), fz,
                                        0.01 * np.sin(t), 0.02 * np.cos(t), 0 * t])
    changes = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    for i in changes:
        src, dst = ("cut", "raise") if mode[i] > 0.5 else ("raise", "cut")
        if src == "cut":
            guards = {"abs(p1.z - p2.z)": float(abs(pos["p1"][i, 2] - pos["p2"][i, 2])),
                      "delta1": 0.01}
        else:
            guards = {"abs(p2.z - r22.z)": float(abs(pos["p2"][i, 2] - r22[2])), "delta2": 0.02}
        log.events.append({"t": float(t[i]), "kind": "switch", "rule": f"{src} -> {dst}",
                           "from": src, "to": dst, "guards": guards})
    if fault and n > 10:
        log.events.append({"t": float(t[n * 3 // 4]), "kind": "fault",
                           "reason": "torque rate limit on fr3_joint4 (synthetic)"})
    return log


def knife_frames(profile, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World origin (n, 3) [m] and rotation (n, 3, 3) of the profile's ``knife_mount`` frame
    at joint values ``q`` (pinocchio forward kinematics)."""
    import pinocchio as pin

    from vmdsl.robots import rpy_matrix

    model = profile.pin_model()
    data = model.createData()
    spec = profile.frames["knife_mount"]
    fid = model.getFrameId(spec.link)
    offset_rot = rpy_matrix(*spec.rpy)
    origin = np.empty((len(q), 3))
    rot = np.empty((len(q), 3, 3))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(model, data, qi)
        frame = data.oMf[fid]
        origin[i] = frame.translation + frame.rotation @ np.array(spec.xyz)
        rot[i] = frame.rotation @ offset_rot
    return origin, rot


def rock_chop_cycles(log: RunLog) -> list[dict]:
    """Per-cycle metrics as the lead's analysis produces them: cycles between successive
    ``raise -> cut`` switches, force and velocity over the cut phase, work F.dx."""
    starts = [e["t"] for e in log.events if e.get("kind") == "switch" and e["to"] == "cut"]
    t = log["t"]
    f = np.linalg.norm(log["wrench"][:, :3], axis=1)
    x = log["point/p2"]
    v = np.linalg.norm(np.gradient(x, t, axis=0), axis=1)
    cycles = []
    for i, (a, b) in enumerate(zip(starts[:-1], starts[1:])):
        sel = (t >= a) & (t < b)
        cut = sel & (log["mode"] < 0.5)
        idx = np.flatnonzero(sel)
        dx = np.diff(x[idx], axis=0)
        work = float(np.sum(np.einsum("ij,ij->i", log["wrench"][idx[:-1], :3], dx)))
        cycles.append({"index": i, "t_start": a, "t_end": b, "period": b - a,
                       "F_avg": float(f[cut].mean()), "F_peak": float(f[cut].max()),
                       "v_avg": float(v[cut].mean()), "v_peak": float(v[cut].max()),
                       "work": work})
    return cycles


def rock_chop_shapes(log: RunLog | None = None) -> list[Shape]:
    """Board and food in the world (under the knife of ``log``), blade and handle fixed to
    the flange link ``fr3_link8`` along the profile's knife frame."""
    from vmdsl.robots import rpy_matrix

    eye = np.eye(3)
    spec = load_profile("fr3").frames["knife_mount"]
    knife = rpy_matrix(*spec.rpy)
    top = float(log.meta.get("board_top", 0.3)) if log is not None else 0.3
    x0 = float(log["point/p1"][:, 0].mean()) if log is not None and len(log) else 0.46
    y0 = float(log["point/p1"][:, 1].mean()) if log is not None and len(log) else 0.0
    blade = np.array(spec.xyz) + knife @ np.array([0.0, 0.01, -0.005])
    handle_axis = knife @ rpy_matrix(-np.pi / 2, 0.0, 0.0)  # capsule z along the spine
    return [
        Shape("board", "box", None, np.array([x0, y0, top - 0.012]), eye,
              np.array([0.14, 0.22, 0.012]), (0.72, 0.52, 0.32, 1.0)),
        Shape("knife/blade", "box", spec.link, blade, knife,
              np.array([0.001, 0.11, 0.028]), (0.82, 0.82, 0.86, 1.0)),
        Shape("knife/handle", "capsule", spec.link,
              np.array(spec.xyz) + knife @ np.array([0, -0.13, 0.0]), handle_axis,
              np.array([0.012, 0.04, 0.0]), (0.1, 0.1, 0.1, 1.0)),
        Shape("food", "box", None, np.array([x0, y0 - 0.03, top + 0.025]), eye,
              np.array([0.025, 0.07, 0.025]), (0.9, 0.5, 0.1, 0.3)),
    ]


# ---------------------------------------------------------------------------------------------
# Reading a recording back
# ---------------------------------------------------------------------------------------------


def read_store(path: Path):
    from rerun.chunk import RrdReader

    return RrdReader(path).store()


def store_rows(store) -> dict[str, dict]:
    """entity path -> {"rows": temporal rows, "static": bool, "timelines": set, "cols": set}
    from the store's summary (one line per chunk)."""
    out: dict[str, dict] = {}
    for line in store.summary().splitlines():
        line = line.strip()
        if not line:
            continue
        entity, rest = line.split(" rows=", 1)
        rest = "rows=" + rest
        fields = dict(_summary_fields(rest))
        info = out.setdefault(entity, {"rows": 0, "static": False, "timelines": set(),
                                       "cols": set()})
        if fields.get("static") == "True":
            info["static"] = True
        else:
            info["rows"] += int(fields.get("rows", 0))
        info["timelines"] |= set(_list_field(fields.get("timelines", "[]")))
        info["cols"] |= set(_list_field(fields.get("cols", "[]")))
    return out


def _summary_fields(rest: str):
    key, buf, depth = None, "", 0
    for token in rest.split():
        if key is None and "=" in token:
            key, _, buf = token.partition("=")
        else:
            buf += " " + token
        depth = buf.count("[") - buf.count("]")
        if key is not None and depth == 0:
            yield key, buf
            key, buf = None, ""


def _list_field(text: str) -> list[str]:
    text = text.strip().strip("[]")
    return [s.strip().strip("'\"") for s in text.split(",") if s.strip()]


def static_strings(path: Path, entity: str, component: str) -> list[str]:
    """The strings of a static component (e.g. ``SeriesLines:names``) of ``entity``."""
    from rerun.chunk import RrdReader

    for chunk in RrdReader(path).stream().filter(content=entity):
        if not chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith(component):
                return batch.column(name).to_pylist()[0]
    raise AssertionError(f"no static {component} on {entity}")


def blueprint_entities(path: Path) -> dict[str, dict]:
    """entity -> {component: last value, "_column": arrow column} of the default blueprint
    stored in the recording (views are ``/view/<id>``, the time panel ``/time_panel``)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (store,) = reader.blueprints()
    out: dict[str, dict] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        info = out.setdefault(str(chunk.entity_path), {})
        for name in batch.schema.names:
            if ":" in name:
                info[name.split(":", 1)[1]] = batch.column(name).to_pylist()[-1]
                info["_column:" + name.split(":", 1)[1]] = batch.column(name)
    return out


def blueprint_views(path: Path) -> dict[str, dict]:
    """View name -> {"origin", "kind", "ranges": {timeline: (start kind, end kind)}}."""
    entities = blueprint_entities(path)
    views = {}
    for entity, info in entities.items():
        if "class_identifier" not in info:  # containers have names too
            continue
        ranges = {}
        col = entities.get(entity + "/VisibleTimeRanges", {}).get("_column:ranges")
        if col is not None:
            items = col[len(col) - 1].values  # the last row's list of VisibleTimeRange
            for i in range(len(items)):
                ranges[items.field("timeline")[i].as_py()] = tuple(
                    _union_kind(items.field("range").field(end), i) for end in ("start", "end"))
        assert info["display_name"][0] not in views, f"two views named {info['display_name']}"
        views[info["display_name"][0]] = {"origin": info["space_origin"][0],
                                          "kind": info["class_identifier"][0], "ranges": ranges}
    return views


def _union_kind(union, i: int) -> str:
    """Name of the variant (``Infinite``, ``CursorRelative``, ``Absolute``) of union row i."""
    code = union.type_codes[i].as_py()
    return union.type.field(union.type.type_codes.index(code)).name


def section_points(path: Path) -> tuple[list[int], list[list]]:
    """(sim_time [ns], positions) of each row of ``/poincare/section``."""
    from rerun.chunk import RrdReader

    times, points = [], []
    for chunk in RrdReader(path).stream().filter(content="/poincare/section"):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if chunk.is_static:
            continue
        tcol = next(n for n in names if n.endswith("sim_time"))
        times += batch.column(tcol).cast("int64").to_pylist()
        points += batch.column(next(n for n in names if n.endswith("Points2D:positions"))).to_pylist()
    return times, points


def text_rows(path: Path, entity: str) -> list[tuple[int, str, str]]:
    """(sim_time [ns], text, level) of a TextLog entity, read from the recording's chunks."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(path).stream().filter(content=entity):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        tcol = next(n for n in names if n.endswith("sim_time") or n == "sim_time")
        text = next(n for n in names if n.endswith("TextLog:text"))
        level = next(n for n in names if n.endswith("TextLog:level"))
        times = batch.column(tcol).cast("int64").to_pylist()
        texts, levels = batch.column(text).to_pylist(), batch.column(level).to_pylist()
        for ts, tx, lv in zip(times, texts, levels):
            rows.append((ts, tx[0], lv[0]))
    return sorted(rows)


# ---------------------------------------------------------------------------------------------
# Fixtures
# ---------------------------------------------------------------------------------------------


@pytest.fixture(autouse=True)
def _mesh_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("VMDSL_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "vmdsl-cache"))


@pytest.fixture(scope="module")
def run():
    log = rock_chop_log()
    return log, rock_chop_layout(), rock_chop_cycles(log), rock_chop_shapes(log)


@pytest.fixture(scope="module")
def recording(run, tmp_path_factory):
    log, layout, cycles, shapes = run
    path = tmp_path_factory.mktemp("rec") / "rock_chop.rrd"
    write_recording(path, log, layout, "fr3", shapes, cycles=cycles, decimate_3d=100.0)
    return path


# ---------------------------------------------------------------------------------------------
# Recording contents
# ---------------------------------------------------------------------------------------------


def test_entities_of_layout_robot_and_scene_exist(run, recording):
    log, layout, cycles, shapes = run
    rows = store_rows(read_store(recording))
    for p in layout.points:
        assert entity_path("/mechanism/points", p.name) in rows, p.name
    for e in layout.elements:
        if e.ends:
            assert entity_path("/mechanism/elements", e.name) in rows, e.name
    names = {}
    for e in layout.elements:
        for qty in ("extension", "force", "power", "energy"):
            entity = f"/series/elements/{qty}/{e.category}"
            assert entity in rows, (e.name, qty)
            if entity not in names:
                names[entity] = static_strings(recording, entity, "SeriesLines:names")
            assert e.name in names[entity], (e.name, entity)
    assert names["/series/elements/force/spring"] == [
        e.name for e in layout.elements if e.category == "spring"]
    assert "/mechanism/elements/p3/spring" in rows  # dotted names nest
    profile = load_profile("fr3")
    for link in ("fr3_link0", "fr3_link3", "fr3_link7", "fr3_hand"):
        assert any(k.startswith(f"/robot/{link}/mesh_") for k in rows), link
    for joint in profile.joint_names:
        assert f"/robot/joints/{joint}" in rows
    for shape in ("/scene/board", "/scene/knife/blade", "/scene/knife/handle", "/scene/food"):
        assert shape in rows
    assert static_strings(recording, "/series/energy", "SeriesLines:names") == [
        "stored", "virtual_kinetic", "robot_kinetic", "total"]
    for name in ("/series/wrench/force", "/series/wrench/force_norm", "/series/mode", "/mode",
                 "/summary", "/poincare/section"):
        assert name in rows, name


def test_timelines_and_row_counts(run, recording):
    log, layout, cycles, shapes = run
    store = read_store(recording)
    index_names = {c.name for c in store.schema().index_columns()}
    assert {"sim_time", "cycle"} <= index_names
    rows = store_rows(store)
    n3 = len(decimation_indices(log["t"], 100.0))
    assert n3 == 400  # 4 s at 100 Hz
    assert rows["/mechanism/points/p1"]["rows"] == n3
    assert rows["/mechanism/elements/k1"]["rows"] == n3
    assert rows["/robot/joints/fr3_joint1"]["rows"] == n3
    ns = len(decimation_indices(log["t"], 250.0))
    assert ns == 1000  # series at the default 250 Hz
    assert rows["/series/elements/force/spring"]["rows"] == ns
    assert rows["/series/energy"]["rows"] == ns
    assert rows["/series/wrench/force_norm"]["rows"] == ns
    assert rows["/cycles/F_avg"]["rows"] == len(cycles)
    assert {"sim_time", "cycle"} <= rows["/cycles/F_avg"]["timelines"]
    for p in ROBOT_POINTS:  # resultant virtual force at every robot point
        assert rows[f"/mechanism/forces/{p}"]["rows"] == n3
    assert {k for k in rows if k.startswith("/mechanism/forces/")} == {
        f"/mechanism/forces/{p}" for p in ROBOT_POINTS}
    assert rows["/mechanism/points/p1"]["static"]  # colour, radius, frame


def test_series_at_every_tick(run, tmp_path):
    log, layout, cycles, shapes = run
    path = write_recording(tmp_path / "full.rrd", log, layout, "fr3", scalar_rate=None,
                           decimate_3d=None, robot_meshes="none",
                           quantities=("extension", "rate", "force", "power", "energy"))
    rows = store_rows(read_store(path))
    assert rows["/series/elements/rate/damper"]["rows"] == len(log)
    assert rows["/mechanism/points/pa"]["rows"] == len(log)
    with pytest.raises(RecordError, match="unknown element quantities"):
        write_recording(tmp_path / "bad.rrd", log, layout, "fr3", quantities=("speed",))


def test_switch_events_equal_log_events(run, recording):
    log, *_ = run
    switches = [e for e in log.events if e["kind"] == "switch"]
    logged = text_rows(recording, "/events/switch")
    assert len(logged) == len(switches) > 4
    for (ts, text, level), ev in zip(logged, sorted(switches, key=lambda e: e["t"])):
        assert ts == round(ev["t"] * 1e9)
        assert text == event_text(ev)
        assert level == "INFO"
        for guard in ev["guards"]:
            assert guard in text
    faults = text_rows(recording, "/events/fault")
    assert [(f[1], f[2]) for f in faults] == [
        ("fault: torque rate limit on fr3_joint4 (synthetic)", "ERROR")]


def test_event_text_format():
    ev = {"t": 1.234, "kind": "switch", "rule": "cut -> raise", "from": "cut", "to": "raise",
          "guards": {"abs(p1.z - p2.z)": 0.0093, "delta1": 0.01}}
    assert event_text(ev) == "switch cut -> raise | abs(p1.z - p2.z)=0.0093, delta1=0.01"
    assert event_text({**ev, "energy_jump": 2.5}).endswith("delta1=0.01 ; energy_jump=2.5")
    assert event_text({"t": 0, "kind": "fault", "reason": "x"}) == "fault: x"
    assert event_text({"t": 0, "kind": "note", "a": 1}) == 'note: {"a": 1}'


def test_rerun_verify_accepts_the_file(recording):
    out = subprocess.run([rerun_binary(), "rrd", "verify", str(recording)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]


def test_recording_equals_the_one_before_the_recorder_was_split(recording):
    """Every entity, component, timeline and row of the synthetic rock chop's recording, and
    each component's values (summed, to 1e-6), as the recorder wrote them before it was split
    into parts (tests/fixtures/record, written by tests/compare_recordings.py). The robot's
    meshes are the installed franky-sim's: with another version only their presence counts."""
    import json
    from importlib.metadata import version

    from compare_recordings import compare_fingerprints, fingerprint, read_entities

    before = json.loads((Path(__file__).parent / "fixtures/record/synthetic_rock_chop.json").read_text())
    now = fingerprint(read_entities(recording))
    if before["versions"]["rerun-sdk"] != version("rerun-sdk"):
        pytest.skip(f"the fixture was written with rerun-sdk {before['versions']['rerun-sdk']}")
    differences = compare_fingerprints(before["entities"], now)
    if before["versions"]["franky-sim"] != version("franky-sim"):
        differences = [d for d in differences if "Mesh3D:" not in d]
    assert differences == []
    assert len(now) > 100 and sum(e["rows"] for e in now.values()) > 30000

def test_empty_log_and_missing_columns(tmp_path):
    layout = rock_chop_layout()
    empty = RunLog({"t": 1})
    path = write_recording(tmp_path / "empty.rrd", empty, layout, "fr3")
    rows = store_rows(read_store(path))
    assert "/robot/joints/fr3_joint1" in rows  # robot drawn at its start pose, statically
    assert "/summary" in rows
    # A log with only t and q: no points, no events, no cycles.
    log = RunLog({"t": 1, "q": 7}, capacity=50)
    for i in range(50):
        log.append(t=i * 1e-3, q=np.zeros(7))
    path = write_recording(tmp_path / "q_only.rrd", log, layout, "fr3", robot_meshes="none")
    rows = store_rows(read_store(path))
    assert rows["/robot/joints/fr3_joint1"]["rows"] == 5
    assert not any(k.startswith("/events") for k in rows)
    assert subprocess.run([rerun_binary(), "rrd", "verify", str(path)],
                          capture_output=True).returncode == 0


def streamed_copy(log: RunLog, folder: Path, rows: int) -> RunLog:
    """``log`` as a run log streamed into ``folder`` in row groups of ``rows`` (as `vmdsl
    simulate` streams it: every column read back from the parts)."""
    out = RunLog(dict(log.groups), capacity=1, meta=dict(log.meta), events=list(log.events))
    out.stream_to(folder, rows=rows)
    for row in log.data[: len(log)]:
        out.new_row()[:] = row
        out.flush()
    out.finish()
    assert out.offset == len(log) and out.n == 0  # every row on disk only
    return out


def recorded_differences(a: Path, b: Path) -> list[str]:
    """What differs between two recordings, entity by entity (tests/compare_recordings.py)."""
    from compare_recordings import compare, read_entities

    return compare(read_entities(a), read_entities(b), atol=1e-6)


def test_a_streamed_run_sent_in_batches_is_the_whole_logs_recording(tmp_path, run, monkeypatch):
    """The synthetic run streamed in row groups of 700 rows and sent in batches of at most
    300 sampled rows (4 batches; the scales read first, over the whole run): every entity, row
    and value (element colours, arrows, series) as in the recording of the log held whole, but
    the mode lane and step plot, drawn a row group at a time (a row more at each group's
    start: at most 2 per group after the first)."""
    import vmdsl.record.recorder as recorder

    log, layout, cycles, shapes = run
    whole = write_recording(tmp_path / "whole.rrd", log, layout, "fr3", shapes, cycles=cycles)
    streamed = streamed_copy(log, tmp_path / "parts", 700)
    batches = []
    sampled = recorder.sampled_batches

    def counted(*args):
        for batch, rows in sampled(*args):
            batches.append(len(batch))
            yield batch, rows

    monkeypatch.setattr(recorder, "BATCH_ROWS", 300)
    monkeypatch.setattr(recorder, "sampled_batches", counted)
    parts = write_recording(tmp_path / "parts.rrd", streamed, layout, "fr3", shapes, cycles=cycles)
    assert batches == [300] * 4  # the 3D (100 Hz) and series (250 Hz) samples of 4 s: 1,200
    differences = recorded_differences(whole, parts)
    assert [d.split(":")[0] for d in differences] == ["/mode", "/mode StateChange", "/series/mode",
                                                      "/series/mode Scalars"]
    rows = {e: r["rows"] for e, r in store_rows(read_store(whole)).items()}
    extra = {e: r["rows"] - rows[e] for e, r in store_rows(read_store(parts)).items() if e.endswith("mode")}
    assert extra == {"/mode": 5, "/series/mode": 10}  # 6 groups, 1 + 1 (the last tick) a group


def test_crossings_gathered_a_row_group_at_a_time_are_the_logs(tmp_path, run):
    """SectionPass over the row groups of the synthetic run streamed in groups of 919 rows (the
    5 crossings of its 4 s; the second, between rows 918 and 919, between two groups) finds the crossings
    vmdsl.periodic.log_crossings finds, to the bit: times, rows, states."""
    from vmdsl.periodic import log_crossings
    from vmdsl.record.series import SectionPass

    log = run[0]
    streamed = streamed_copy(log, tmp_path / "parts", 919)
    angle = float(np.mean(log["q"][:, 0]))
    expected = log_crossings(log, angle)
    section, start = SectionPass(angle), 0
    for block in streamed.blocks(["t", "q", "dq"]):
        section.add(start, block["t"], block["q"], block["dq"])
        start += len(block["t"])
    found = section.crossings()
    assert len(expected) == 5 and expected.index[1] == 918  # across the first group's end
    for name in ("times", "index", "fraction", "q", "dq"):
        assert np.array_equal(getattr(found, name), getattr(expected, name)), name
    assert (found.joint, found.qbar) == (expected.joint, expected.qbar)
    assert len(SectionPass(angle).crossings()) == 0


def test_mechanism_without_robot(tmp_path, run):
    log, layout, cycles, shapes = run
    path = write_recording(tmp_path / "norobot.rrd", log, layout, None, cycles=cycles)
    rows = store_rows(read_store(path))
    assert not any(k.startswith("/robot") for k in rows)
    assert rows["/mechanism/points/p1"]["rows"] == 400
    assert static_strings(path, "/series/joints/q", "SeriesLines:names")[0] == "q1"


def test_bad_arguments_give_clear_errors(tmp_path, run):
    log, layout, *_ = run
    with pytest.raises(RecordError, match=r"\.rrd"):
        write_recording(tmp_path / "x.txt", log, layout, "fr3")
    with pytest.raises(RecordError, match="no robot profile"):
        write_recording(tmp_path / "x.rrd", log, layout, "no_such_robot")
    with pytest.raises(RecordError, match="no 't' column"):
        write_recording(tmp_path / "x.rrd", RunLog({"q": 7}), layout, "fr3")
    from vmdsl.record import LayoutError

    with pytest.raises(LayoutError, match="unknown point 'zz'"):
        MechanismLayout((PointSpec("a", "robot"),), (ElementSpec("k", "spring", ("a", "zz")),))
    with pytest.raises(LayoutError, match="kind 'robto'"):
        MechanismLayout((PointSpec("a", "robto"),), ())


def test_file_is_closed_when_writing_fails(tmp_path, run):
    log, layout, *_ = run
    bad = [Shape("blob", "torus", None, np.zeros(3), np.eye(3), np.ones(3))]
    path = tmp_path / "fail.rrd"
    with pytest.raises(RecordError, match="torus"):
        write_recording(path, log, layout, "fr3", bad, robot_meshes="none")
    assert subprocess.run([rerun_binary(), "rrd", "verify", str(path)],
                          capture_output=True).returncode == 0


def test_decimation_and_crossings():
    t = np.arange(20000) * 1e-3
    assert len(decimation_indices(t, 100.0)) == 2000
    assert len(decimation_indices(t, None)) == 20000
    assert list(decimation_indices(t[:25], 100.0)) == [0, 10, 20]
    log = RunLog({"t": 1, "q": 2}, capacity=len(t))
    for ti in t:
        log.append(t=ti, q=[np.sin(2 * np.pi * ti), np.cos(2 * np.pi * ti)])
    # no dq in the log: q differentiated; sin crosses 0.5 upwards at t = 1/12 + k
    cr = section_crossings_of(log, joint=0, angle=0.5)
    assert len(cr) == 20 and (cr.joint, cr.qbar) == (0, 0.5)
    assert np.allclose(cr.times, 1 / 12 + np.arange(20), atol=1e-6)
    assert np.allclose(cr.q[:, 0], 0.5, atol=1e-9)
    assert np.allclose(cr.dq[:, 0], 2 * np.pi * np.cos(2 * np.pi / 12), rtol=1e-3)
    # the default section: the middle of the joint's range (0 for sin), crossed at t = k
    middle = section_crossings_of(log)
    assert abs(middle.qbar) < 1e-6 and np.allclose(middle.times[:3], [1, 2, 3], atol=1e-6)


def test_joint_transforms_match_rerun_urdf():
    import rerun as rr

    from vmdsl.record.robot import robot_visuals

    profile = load_profile("fr3")
    tree = rr.urdf.UrdfTree.from_file_path(profile.urdf_path)
    model = robot_visuals(profile, "none")
    assert len(model.joints) >= 9  # the arm's 7, the flange and the hand's
    values = np.array([-1.2, 0.0, 0.7])
    for joint in model.joints:
        ours_t, ours_q = joint.transforms(values)
        theirs = tree.get_joint_by_name(joint.name).compute_transform_columns(values, clamp=False)
        arrays = {c.component_descriptor().component: c.as_arrow_array() for c in theirs}
        tr = np.array(arrays["Transform3D:translation"].to_pylist()).reshape(-1, 3)
        qt = np.array(arrays["Transform3D:quaternion"].to_pylist()).reshape(-1, 4)
        assert np.allclose(ours_t, tr, atol=1e-6), joint.name
        same = np.minimum(np.abs(ours_q - qt).max(axis=1), np.abs(ours_q + qt).max(axis=1))
        assert np.all(same < 1e-6), joint.name


def test_poincare_view_shows_every_crossing_whatever_the_cursor(run, recording):
    log, _, _, _ = run
    view = blueprint_views(recording)["Poincaré section (q, dq)"]
    assert view["origin"] == "/poincare/section" and view["kind"] == "2D"
    # The view's query spans all time on both timelines: a cursor at t = 0 (the replay opens
    # there), before the first crossing, still shows every crossing.
    assert view["ranges"] == {"sim_time": ("Infinite", "Infinite"),
                              "cycle": ("Infinite", "Infinite")}
    cross = section_crossings_of(log)  # what write_recording uses
    times, points = section_points(recording)
    assert len(cross) >= 3 and len(points) == len(cross)
    assert all(len(p) == 1 for p in points)  # one crossing per row: rows never overlap
    assert times == [round(t * 1e9) for t in cross.times]
    expected = np.column_stack([cross.q[:, 1], cross.dq[:, 1]]).astype(np.float32)
    assert np.allclose([p[0] for p in points], expected, rtol=0, atol=1e-6)


@pytest.mark.parametrize("term, unit", [
    ("stored", "J"), ("virtual_kinetic", "J"), ("dissipated", "J"), ("injected", "J"),
    ("robot_kinetic", "J"), ("total", "J"), ("dissipation_power", "W"), ("friction_power", "W"),
])
def test_energy_terms_take_their_unit_from_their_name(term, unit):
    assert energy_term_unit(term) == unit


def test_energy_and_power_in_separate_panels(run, recording):
    log, _, _, _ = run
    views = blueprint_views(recording)
    panels = {title: entity for _, group, entity, title in ENERGY_PANELS if not group}
    assert panels == {"energy [J]": "/series/energy", "power [W]": "/series/power"}
    for title, entity in panels.items():
        assert views[title]["origin"] == entity and views[title]["kind"] == "TimeSeries"
    assert static_strings(recording, "/series/energy", "SeriesLines:names") == [
        "stored", "virtual_kinetic", "robot_kinetic", "total"]
    assert static_strings(recording, "/series/power", "SeriesLines:names") == ["dissipation_power"]
    rows = store_rows(read_store(recording))
    assert rows["/series/power"]["rows"] == len(decimation_indices(log["t"], 250.0))


@pytest.mark.parametrize("terms, panels", [
    # the mechanism's totals alone (a hardware run): one energy and one power panel
    (["stored", "virtual_kinetic", "dissipated", "injected", "dissipation_power"],
     {"/series/energy": ["stored", "virtual_kinetic", "dissipated", "injected"],
      "/series/power": ["dissipation_power"]}),
    # with the simulation's split: the totals (followers included) give way to what acts on the
    # robot, and the followers' reference transition gets panels of its own
    (["stored", "virtual_kinetic", "dissipated", "injected", "dissipation_power", "acting_stored",
      "acting_dissipated", "port_work", "follower_stored", "follower_dissipated",
      "acting_dissipation_power", "port_power", "follower_dissipation_power"],
     {"/series/energy": ["virtual_kinetic", "acting_stored", "acting_dissipated", "port_work"],
      "/series/power": ["acting_dissipation_power", "port_power"],
      "/series/follower/energy": ["follower_stored", "follower_dissipated"],
      "/series/follower/power": ["follower_dissipation_power"]}),
])
def test_energy_panels_keep_the_followers_apart(terms, panels):
    assert {entity: group for entity, _, group in energy_panels(terms)} == panels
    assert energy_terms([f"energy/{t}" for t in terms], after_run=False) == [
        t for t in terms if not t.startswith(("acting_", "port_", "follower_"))]


def test_blueprint_without_power_terms_has_no_power_panel(tmp_path, run):
    log, layout, _, _ = run
    bp = default_blueprint(layout, energy_terms=["stored", "total"], has_cycles=False,
                           has_crossings=False)
    import rerun as rr

    rec = rr.RecordingStream("vmdsl-test", recording_id="bp")
    rec.save(tmp_path / "bp.rrd", default_blueprint=bp)
    rec.flush()
    rec.disconnect()
    views = blueprint_views(tmp_path / "bp.rrd")
    assert "energy [J]" in views and "power [W]" not in views


def _fake_time_panel(*parameters: str):
    """A class named TimePanel whose __init__ takes the keywords ``parameters``."""
    def init(self, **kwargs):
        self.kwargs = kwargs

    P = inspect.Parameter
    init.__signature__ = inspect.Signature(
        [P("self", P.POSITIONAL_ONLY)] + [P(p, P.KEYWORD_ONLY, default=None) for p in parameters])
    return type("TimePanel", (), {"__init__": init})


@pytest.mark.parametrize("parameters, passed", [
    (("state", "timeline", "play_state"), {"state": "collapsed", "timeline": "sim_time",
                                           "play_state": "paused"}),       # rerun 0.39-0.44
    (("state", "timeline"), {"state": "collapsed", "timeline": "sim_time"}),  # rerun 0.45+
])
def test_time_panel_keywords_follow_the_rerun_version(parameters, passed):
    panel = blueprint_part(_fake_time_panel(*parameters), state="collapsed",
                           timeline="sim_time", play_state="paused")
    assert panel.kwargs == passed


def test_only_version_keywords_are_left_out():
    with pytest.raises(TypeError):  # a misspelt keyword still fails loudly
        import rerun.blueprint as rrb

        blueprint_part(rrb.TimePanel, timelime="sim_time")


def test_time_panel_in_the_recording(recording):
    import rerun.blueprint as rrb

    panel = blueprint_entities(recording)["/time_panel"]
    assert panel["timeline"] == ["sim_time"]
    takes_play_state = "play_state" in inspect.signature(rrb.TimePanel.__init__).parameters
    assert ("play_state" in panel) == takes_play_state


def test_given_crossings_are_used(tmp_path, run):
    log, layout, cycles, _ = run
    from vmdsl.periodic import Crossings

    cr = Crossings(np.array([0.5, 1.4, 2.3]), np.arange(3), np.ones(3), np.zeros((3, 7)),
                   np.ones((3, 7)), joint=0, qbar=0.0)
    path = write_recording(tmp_path / "c.rrd", log, layout, "fr3", crossings=cr,
                           robot_meshes="none")
    rows = store_rows(read_store(path))
    assert rows["/poincare/section"]["rows"] == 3
    assert rows["/poincare/return_step"]["rows"] == 2


# ---------------------------------------------------------------------------------------------
# Replay
# ---------------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_replay_errors(tmp_path, capsys):
    with pytest.raises(ReplayError, match="no such recording"):
        replay(tmp_path / "missing.rrd")
    other = tmp_path / "notes.txt"
    other.write_text("hello")
    with pytest.raises(ReplayError, match="not a rerun recording"):
        replay(other)
    fake = tmp_path / "fake.rrd"
    fake.write_text("not rerun data")
    with pytest.raises(ReplayError, match="not a rerun recording"):
        replay(fake)


def test_replay_web_serves_and_stops(recording):
    port = _free_port()
    url, proc = replay(recording, web=True, port=port, grpc_port=_free_port())
    try:
        assert url.startswith(f"http://127.0.0.1:{port}")
        deadline = time.time() + 30
        status = None
        while time.time() < deadline:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as resp:
                    status = resp.status
                    body = resp.read(2000)
                break
            except OSError:
                time.sleep(0.2)
        assert status == 200
        assert b"<" in body
    finally:
        proc.stop()
    assert proc.poll() is not None


# ---------------------------------------------------------------------------------------------
# Live stream
# ---------------------------------------------------------------------------------------------


def test_live_stream_decimates_and_writes(tmp_path, run):
    log, layout, *_ = run
    path = tmp_path / "live.rrd"
    stream = LiveStream(layout, log.groups, profile="fr3", save=path, rate_3d=30.0,
                        rate_scalars=100.0, batch_seconds=0.2)
    with stream:
        for i in range(len(log)):
            stream.push(float(log.data[i, 0]), log.data[i])
        for ev in log.events:
            stream.event(ev)
    assert stream.rows_3d == len(decimation_indices(log["t"], 30.0)) == 120
    assert stream.rows_scalars == len(decimation_indices(log["t"], 100.0)) == 400
    rows = store_rows(read_store(path))
    assert rows["/mechanism/points/p1"]["rows"] == 120
    assert rows["/robot/joints/fr3_joint2"]["rows"] == 120
    assert rows["/series/elements/force/spring"]["rows"] == 400
    assert len(text_rows(path, "/events/switch")) == sum(
        1 for e in log.events if e["kind"] == "switch")


def test_live_push_is_cheap(run, tmp_path):
    """The default (child-process) sender: the caller only copies rows and queues batches."""
    log, layout, *_ = run
    stream = LiveStream(layout, log.groups, profile="fr3", save=tmp_path / "cheap.rrd")
    rows = log.data[: len(log)]
    times = rows[:, 0].copy()
    t0 = time.perf_counter()
    for i in range(len(rows)):
        stream.push(times[i], rows[i])
    elapsed = time.perf_counter() - t0
    stream.close()
    per_tick = elapsed / len(rows)
    assert per_tick < 10e-6, f"push costs {per_tick * 1e6:.1f} us per tick"
    assert stream.dropped == 0


def test_live_stream_in_memory(run):
    log, layout, *_ = run
    stream = LiveStream(layout, log.groups, profile=None, memory=True, batch_seconds=0.5)
    for i in range(500):
        stream.push(float(log.data[i, 0]), log.data[i])
    stream.close()
    assert stream.rows_3d == 15 and stream.rows_scalars == 50
    assert stream.memory.num_msgs() > 0


def test_live_stream_to_a_grpc_viewer(run):
    log, layout, *_ = run
    grpc = _free_port()
    server = subprocess.Popen(
        [rerun_binary(), "--serve-grpc", "--port", str(grpc), "--bind", "127.0.0.1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 20
        while time.time() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", grpc)) == 0:
                    break
            time.sleep(0.1)
        stream = LiveStream(layout, log.groups, profile="fr3",
                            connect=f"rerun+http://127.0.0.1:{grpc}/proxy")
        with stream:
            for i in range(0, 1000):
                stream.push(float(log.data[i, 0]), log.data[i])
        assert stream.rows_3d == 30
        assert server.poll() is None
    finally:
        server.terminate()
        server.wait(timeout=10)


# ---------------------------------------------------------------------------------------------
# Headless screenshot
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_screenshot_is_not_blank(recording, tmp_path):
    if shutil.which("xvfb-run") is None:
        pytest.skip("xvfb-run is not installed: apt-get install -y xvfb mesa-vulkan-drivers")
    from PIL import Image

    from vmdsl.record import screenshot

    out = screenshot(recording, tmp_path / "shot.png", size=(1400, 800))
    img = np.asarray(Image.open(out).convert("L"), dtype=float)
    assert img.shape[0] >= 800
    assert img.std() > 10.0, f"pixel std {img.std():.1f}: blank screenshot?"


def test_other_robot_and_collision_meshes(tmp_path):
    """A profile whose URDF names meshes by package:// URI (the Panda, if installed), and the
    FR3's collision meshes."""
    from vmdsl.robots import ProfileError

    try:
        panda = load_profile("panda")
    except ProfileError as exc:
        pytest.skip(str(exc))
    log = RunLog({"t": 1, "q": panda.nq}, capacity=20)
    for i in range(20):
        log.append(t=i * 1e-3, q=panda.q_start)
    layout = MechanismLayout((), (), (), "panda")
    rows = store_rows(read_store(write_recording(tmp_path / "panda.rrd", log, layout, panda)))
    assert any(k.startswith("/robot/panda_link3/mesh_") for k in rows)
    assert rows["/robot/joints/panda_joint4"]["rows"] == 2
    fr3 = RunLog({"t": 1}, capacity=1)
    rows = store_rows(read_store(write_recording(tmp_path / "coll.rrd", fr3, layout, "fr3",
                                                 robot_meshes="collision")))
    assert any(k.startswith("/robot/fr3_link4/mesh_") for k in rows)


def test_a_param_set_by_switches_is_plotted_in_its_own_tab(tmp_path, run):
    """``param/<name>`` (the trajectory of a param a switch action sets: the adapted k2 of
    docs/food.md "Adaptation") is a series at the series rate, in a "parameters" tab; a run
    without one has no such tab."""
    log, layout, cycles, shapes = run
    adapted = RunLog({**log.groups, "param/k2": 1}, capacity=len(log), meta=dict(log.meta), events=list(log.events))
    for _ in range(len(log)):
        adapted.new_row()
    for name, cols in log.slices.items():
        adapted.data[: len(log), adapted.slices[name]] = log.data[: len(log), cols]
    t = adapted.data[: len(log), adapted.slices["t"]][:, 0]
    k2 = np.where(t < 2.0, 45.0, 84.0)  # [N/m] one update at 2 s
    adapted.data[: len(log), adapted.slices["param/k2"]] = k2[:, None]
    path = write_recording(tmp_path / "adapted.rrd", adapted, layout, "fr3", robot_meshes="none")
    rows = store_rows(read_store(path))
    assert rows["/series/params/k2"]["rows"] == len(decimation_indices(log["t"], 250.0))
    views = blueprint_views(path)
    assert views["parameters set by switches"]["origin"] == "/series/params"
    # streamed (read back from the parts, as vmdsl simulate's): the same values, not NaN
    streamed = write_recording(tmp_path / "streamed.rrd", streamed_copy(adapted, tmp_path / "parts", 700),
                               layout, "fr3", robot_meshes="none")
    assert [d for d in recorded_differences(path, streamed) if "params" in d] == []
    plain = write_recording(tmp_path / "plain.rrd", log, layout, "fr3", robot_meshes="none")
    assert "parameters set by switches" not in blueprint_views(plain)
