"""A run log whose memory does not grow with the run (vmdsl/runlog.py, issue 16): a streaming
log holds one row group at most, fills each group's after-run columns as it completes, and
gives the same columns, metrics and events as the same run held whole in memory."""

from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest

from conftest import MECHANISMS
from vmdsl.exitcodes import UserError
from vmdsl.outputs import PARTIAL, TIMESERIES
from vmdsl.runlog import MAX_LOG_BYTES, SLACK_ROWS, RunLog, check_log_size

GROUPS = {"t": 1, "q": 7, "dq": 7, "mode": 1, "energy/stored": 1, "point/tip": 3}
WIDTH = sum(GROUPS.values())


@pytest.fixture
def small_groups(monkeypatch):
    """Row groups of ``rows`` rows for every RunLog.stream_to of the test (the runs stream as
    `vmdsl simulate` does, only in many more groups)."""
    def use(rows: int) -> int:
        defaults = dict(RunLog.stream_to.__kwdefaults__)
        monkeypatch.setattr(RunLog.stream_to, "__kwdefaults__", {**defaults, "rows": rows})
        return rows
    return use


def test_a_streaming_log_holds_one_group_whatever_the_length(tmp_path):
    """20,000 rows in groups of 100: the rows held (a counter) never pass one group, the buffer
    never grows, and what Python allocates while filling (tracemalloc, not a timing; from the
    second group on, once pyarrow is imported) stays a few groups' worth, a tenth of what the
    whole log takes."""
    rows, total = 100, 20_000
    log = RunLog(GROUPS, capacity=rows + SLACK_ROWS)
    log.stream_to(tmp_path / PARTIAL, "full", rows=rows)
    seen = []
    log.fillers.append(lambda chunk: seen.append((chunk.start, len(chunk), chunk.prev is not None)))

    def fill(i):
        row = log.new_row()
        row[:] = i
        row[log.slices["t"]] = i * 1e-3
        log.flush()
        assert log.n <= rows and log.data.shape[0] == rows + SLACK_ROWS

    for i in range(rows):  # the first group: the imports
        fill(i)
    tracemalloc.start()
    for i in range(rows, total):
        fill(i)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    log.finish()
    whole = total * WIDTH * 8  # [B] 4.2 MB
    assert log.held_max == rows and log.n == 0 and len(log) == total
    assert peak < whole / 10, (peak, whole)
    # every row handed to the fillers once, in order, each group with the row before it
    assert seen == [(k * rows, rows, k > 0) for k in range(total // rows)]
    t = log["t"]  # read back from the parts
    assert np.array_equal(t, np.arange(total) * 1e-3) and np.array_equal(log["q"][:, 3], np.arange(total))


def test_the_memory_limit_is_on_what_is_held():
    """A streamed run of any length fits (it holds one row group); a run held whole in memory
    is refused beyond MAX_LOG_BYTES, before it starts."""
    width, rate = 252, 1000.0
    assert check_log_size(3600.0, rate, width, streamed=True) == 3_600_001
    longest = MAX_LOG_BYTES / (8 * width * rate)  # [s]
    assert check_log_size(longest * 0.99, rate, width) > 0
    with pytest.raises(UserError, match="held in memory without an output folder"):
        check_log_size(longest * 1.01, rate, width)


def non_timing(log) -> list[str]:
    """The columns a run computes (the loop's wall-clock timings differ from run to run)."""
    return [name for name in log.groups if name not in ("loop/period", "loop/compute", "loop/controller", "loop/wall")]


def test_a_plant_run_in_many_groups_equals_the_run_held_whole(tmp_path, small_groups):
    """rock_chop.vm for 2.5 s streamed in groups of 300 rows (9 groups, the kinematics, the
    contact columns and the energy split filled per group) against the same run without an
    output folder (every row in memory, filled once): every column bit for bit, the metrics,
    the events and the files."""
    import vmdsl
    from vmdsl.simulate import simulate

    rows = small_groups(300)
    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm")
    whole = simulate(mech, duration=2.5)
    streamed = simulate(mech, duration=2.5, out_dir=tmp_path / "run", record=True)
    assert streamed.ok and whole.ok and streamed.log.held_max <= rows + 1 and whole.log.held_max == 2501
    assert streamed.log.offset == 2501 and whole.log.offset == 0  # the streamed rows were dropped
    for name in non_timing(whole.log):
        assert np.array_equal(streamed.log[name], whole.log[name], equal_nan=True), name
    assert np.isfinite(streamed.log["wrist_pos"]).all() and np.isfinite(streamed.log["energy/port_work"]).all()
    assert streamed.metrics.to_dict() == whole.metrics.to_dict() and streamed.log.events == whole.log.events
    files = sorted(p.name for p in (tmp_path / "run").iterdir())
    assert files == ["events.json", "metrics.json", "recording.rrd", TIMESERIES]  # no partial left
    back = RunLog.load(tmp_path / "run" / TIMESERIES)
    assert back.level == "default" and len(back) == 2501
    assert np.array_equal(back["q"], whole.log["q"]) and np.array_equal(back["wrist_pos"], whole.log["wrist_pos"].astype(np.float32))
    saved = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert saved["metrics"]["n_switch"] == whole.metrics.n_switch > 0


def test_a_virtual_run_in_many_groups_equals_the_run_held_whole(tmp_path, small_groups):
    """switching_1dof.vm (no robot) for 5 s in groups of 400 rows: its virtual state and its
    energy split equal the run held whole, and the file holds every row."""
    import vmdsl
    from vmdsl.simulate import simulate

    rows = small_groups(400)
    mech = vmdsl.compile(MECHANISMS / "switching_1dof.vm")
    whole = simulate(mech, duration=5.0)
    streamed = simulate(mech, duration=5.0, out_dir=tmp_path / "run", record=False)
    assert streamed.ok and streamed.log.held_max <= rows
    for name in whole.log.groups:
        assert np.array_equal(streamed.log[name], whole.log[name], equal_nan=True), name
    assert len(RunLog.load(tmp_path / "run" / TIMESERIES)) == 5001


def test_rows_whose_part_fails_stay_in_the_log(tmp_path, monkeypatch):
    """The disk fills after the first part: the later groups stay in memory (the run goes on),
    stream_error says where streaming stopped, and every row reads back in order."""
    log = RunLog(GROUPS, capacity=10 + SLACK_ROWS)
    log.stream_to(tmp_path / PARTIAL, "full", rows=10)
    write = RunLog._write_part

    def full_disk(self, st, rows):
        if st.parts >= 1:
            raise OSError(28, "No space left on device")
        write(self, st, rows)

    monkeypatch.setattr(RunLog, "_write_part", full_disk)
    for i in range(35):
        log.new_row()[:] = i
        log.flush()
    log.finish()
    assert log.stream_error == "streaming stopped at row 10: No space left on device"
    assert log.offset == 10 and len(log) == 35 and np.array_equal(log["t"], np.arange(35.0))


def entity_rows(path) -> dict[str, int]:
    """Temporal rows per entity path of a recording (its chunks read back)."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def test_a_recording_sent_a_group_at_a_time_has_the_whole_runs_entities(tmp_path, small_groups):
    """rock_chop.vm for 2.5 s in groups of 700 rows: the recording written a row group at a
    time has the entities, and the same rows on each, as one written from the log held whole
    (the mode lane and step plot get a row more at each group's start)."""
    import vmdsl
    from vmdsl.outputs import cycles_for_recording, layout_of
    from vmdsl.record import write_recording
    from vmdsl.simulate import plant_shapes, simulate
    from vmdsl.sim.scene import load_scene

    small_groups(700)
    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm")
    whole = simulate(mech, duration=2.5)
    streamed = simulate(mech, duration=2.5, out_dir=tmp_path / "run", record=True)
    shapes = plant_shapes(load_scene("rock_chop"))
    write_recording(tmp_path / "whole.rrd", whole.log, layout_of(mech), mech.profile, shapes=shapes,
                    cycles=cycles_for_recording(whole.metrics), poincare_angle=streamed.section)
    a, b = entity_rows(tmp_path / "whole.rrd"), entity_rows(tmp_path / "run" / "recording.rrd")
    assert set(a) == set(b) and len(a) > 40
    per_group = {"/series/mode", "/mode"}
    assert {e: n for e, n in a.items() if e not in per_group} == {e: n for e, n in b.items() if e not in per_group}
    assert a["/series/joints/q"] == 626 and 0 < b["/mode"] - a["/mode"] <= 4  # 250 Hz over 2.5 s; 4 groups
