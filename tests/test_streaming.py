"""The run log on disk (vmdsl/runlog.py, issue 16): what each --log level stores and at which
precision, row groups and compression, the rows streamed while a run goes on (one Parquet file
per row group), and what a SIGKILL leaves: the INCOMPLETE folder with every row group before
the one being written, readable, equal to the same run done in one process."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import MECHANISMS, ROOT
from vmdsl.outputs import MARKER, PARTIAL, TIMESERIES, RunFolder
from vmdsl.runlog import LOG_LEVELS, ROW_GROUP_ROWS, RunLog, column_type

GROUPS = {"t": 1, "q": 2, "tau": 2, "mode": 1, "point/tip": 3, "element/s/force": 1, "element/s/force_vec": 3,
          "energy/stored": 1, "contact/gap": 1, "wrist_pos": 3, "loop/t_wall": 1}


def a_log(rows: int, seed: int = 0) -> RunLog:
    rng = np.random.default_rng(seed)
    log = RunLog(GROUPS, capacity=rows)
    for i in range(rows):
        row = log.new_row()
        row[:] = rng.normal(size=log.width) * 10.0
        row[log.slices["t"]] = i * 1e-3
        row[log.slices["loop/t_wall"]] = 1.7e9 + i * 1e-3  # needs float64: an unknown name keeps it
    log.data[3, log.slices["contact/gap"]] = np.nan
    log.meta = {"scene": "x"}
    log.events = [{"t": 0.001, "kind": "switch"}]
    return log


@pytest.mark.parametrize("level,absent,single", [
    ("default", {"element/s/force", "element/s/force_vec"}, {"point/tip", "contact/gap", "wrist_pos"}),
    ("elements", set(), {"point/tip", "contact/gap", "wrist_pos", "element/s/force", "element/s/force_vec"}),
    ("full", set(), set()),
])
def test_each_level_stores_its_columns_at_their_precision(tmp_path, level, absent, single):
    log = a_log(25)
    path = log.save(tmp_path / "log.parquet", level)
    schema = pq.read_schema(path)
    assert set(schema.names) == set(GROUPS) - absent
    for f in schema:
        leaf = getattr(f.type, "value_type", f.type)
        assert str(leaf) == ("float" if f.name in single else "double"), f.name
    back = RunLog.load(path)
    assert back.level == level and back.meta == log.meta and back.events == log.events and len(back) == 25
    for name in schema.names:
        want = log[name]
        if name in single:  # float32: within its rounding, NaN kept
            assert np.allclose(back[name], want, rtol=2 ** -23, atol=0, equal_nan=True)
            assert not np.array_equal(back[name], want, equal_nan=True)
        else:
            assert np.array_equal(back[name], want, equal_nan=True)


def test_an_older_folder_reads_under_todays_names(tmp_path):
    """A log written before simulate's ``tau_cmd`` took the loop's name ``loop/tau_request``
    (vmdsl.runlog.RENAMED) loads under the new name, in the same place, with the same values."""
    import pyarrow as pa

    from vmdsl.runlog import RENAMED

    old = {"t": [0.0, 0.001], "tau_cmd": [1.5, -2.0], "tau": [1.0, -1.0]}
    path = tmp_path / "old.parquet"
    pq.write_table(pa.table(old), path)
    back = RunLog.load(path)
    assert RENAMED == {"tau_cmd": "loop/tau_request"}
    assert list(back.groups) == ["t", "loop/tau_request", "tau"]
    assert np.array_equal(back["loop/tau_request"], old["tau_cmd"]) and np.array_equal(back["tau"], old["tau"])


def test_an_unknown_level_is_refused():
    with pytest.raises(ValueError, match="default, elements, full"):
        column_type("t", "everything")
    assert LOG_LEVELS == ("default", "elements", "full")


def test_row_groups_and_compression(tmp_path):
    rows = 2 * ROW_GROUP_ROWS + 7
    path = a_log(rows).save(tmp_path / "log.parquet")
    md = pq.ParquetFile(path).metadata
    assert md.num_row_groups == 3 and md.num_rows == rows
    assert [md.row_group(i).num_rows for i in range(3)] == [ROW_GROUP_ROWS, ROW_GROUP_ROWS, 7]
    assert {md.row_group(0).column(c).compression for c in range(md.num_columns)} == {"ZSTD"}
    assert np.array_equal(RunLog.load(path).data[:rows], a_log(rows).data[:rows], equal_nan=True)


def test_rows_stream_as_row_groups_while_the_log_fills(tmp_path):
    rows = 25
    full = a_log(rows)
    log = RunLog(GROUPS, capacity=rows)
    folder = tmp_path / PARTIAL
    log.stream_to(folder, "full", rows=10)
    for i in range(rows):
        log.new_row()[:] = full.data[i]
        log.flush()  # the groups complete so far
    assert sorted(p.name for p in folder.iterdir()) == ["part-000000.parquet", "part-000001.parquet"]
    (folder / f".tmp-{os.getpid()}-part-000002.parquet").write_bytes(b"PAR1")  # a kill while writing
    assert np.array_equal(RunLog.load(folder).data[:20], full.data[:20], equal_nan=True) and len(RunLog.load(folder)) == 20
    log.finish()
    back = RunLog.load(folder)
    assert len(back) == rows and np.array_equal(back.data[:rows], full.data[:rows], equal_nan=True) and log.stream_error is None


def test_a_failed_stream_write_stops_streaming_and_says_why(tmp_path):
    log = RunLog(GROUPS, capacity=30)
    folder = tmp_path / PARTIAL
    log.stream_to(folder, rows=10)
    folder.rmdir()  # the folder is gone: the next write fails
    for i in range(30):
        log.new_row()[:] = i
        log.flush()
    assert log.stream_error.startswith("streaming stopped at row 0: ") and len(log) == 30


def test_force_replaces_a_killed_run_with_its_streamed_rows(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / MARKER).write_text("{}")
    a_log(12).stream_to(run / PARTIAL)
    (run / PARTIAL / "part-000000.parquet").write_bytes(b"x")
    folder = RunFolder.open(run, force=True)
    assert PARTIAL in folder.replaced and not (run / PARTIAL).exists()
    folder.close(complete=True)


def test_a_finished_run_keeps_no_streamed_copy(tmp_path):
    import vmdsl
    from vmdsl.simulate import simulate

    mech = vmdsl.compile(MECHANISMS / "switching_1dof.vm")
    result = simulate(mech, duration=25.0, out_dir=tmp_path / "run", record=False)
    assert result.ok and sorted(p.name for p in (tmp_path / "run").iterdir()) == [
        "events.json", "metrics.json", TIMESERIES]
    back = RunLog.load(tmp_path / "run" / TIMESERIES)
    assert back.level == "default" and len(back) == 25001
    assert np.array_equal(back["x_virtual"], result.log["x_virtual"])


def kill_after_two_groups(command: list[str], out) -> None:
    """Start ``vmdsl COMMAND`` and SIGKILL it once two row groups are in ``out``'s
    timeseries.partial (within 120 s)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), NO_COLOR="1")
    proc = subprocess.Popen([sys.executable, "-m", "vmdsl", *command], env=env, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    try:
        while len(list((out / PARTIAL).glob("part-*.parquet"))) < 2 if (out / PARTIAL).is_dir() else True:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no two row groups within 120 s"
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL


def test_a_killed_robot_run_leaves_its_row_groups_readable(tmp_path):
    """`vmdsl run --backend mujoco` streams as simulate does (issue 16): killed once two row
    groups are on disk, its folder keeps INCOMPLETE and the groups, whose joint states are the
    plant's from the scene's start pose on."""
    out = tmp_path / "killed"
    kill_after_two_groups(["run", str(MECHANISMS / "rock_chop.vm"), "--backend", "mujoco", "--duration", "120s",
                           "--no-record", "--out", str(out)], out)
    names = {p.name for p in out.iterdir()}
    assert MARKER in names and TIMESERIES not in names
    back = RunLog.load(out / PARTIAL)
    assert len(back) >= 2 * ROW_GROUP_ROWS and len(back) % ROW_GROUP_ROWS == 0 and back.level == "full"
    assert back.meta["backend"]["backend"] == "mujoco" and back.meta["duration"] == 120.0
    assert np.array_equal(back["t"], np.arange(len(back)) * 1e-3)
    assert np.isfinite(back["loop/tau_request"]).all() and np.isfinite(back["q"]).all()


def test_a_killed_run_leaves_its_row_groups_readable(tmp_path):
    """`vmdsl simulate` of the 1-DoF model for 600 s, killed (SIGKILL) once two row groups are
    on disk: the folder keeps INCOMPLETE and no timeseries.parquet, and the streamed groups
    read back equal to the same rows simulated in this process."""
    import vmdsl
    from vmdsl.simulate import simulate

    out = tmp_path / "killed"
    kill_after_two_groups(["simulate", str(MECHANISMS / "switching_1dof.vm"), "--duration", "600", "--no-record",
                           "--out", str(out)], out)
    names = {p.name for p in out.iterdir()}
    assert MARKER in names and TIMESERIES not in names
    back = RunLog.load(out / PARTIAL)
    n = len(back)
    assert n >= 2 * ROW_GROUP_ROWS and n % ROW_GROUP_ROWS == 0
    assert back.meta["control_period"] == 1e-3 and back.level == "full"
    mech = vmdsl.compile(MECHANISMS / "switching_1dof.vm")
    same = simulate(mech, duration=n * 1e-3).log  # its rows 0 .. n-1 were stepped as the killed run's
    assert np.array_equal(back["t"], same["t"][:n])
    assert np.array_equal(back["x_virtual"], same["x_virtual"][:n])
    assert np.array_equal(back["energy/stored"], same["energy/stored"][:n])
    assert math.isclose(back["point/z"][-1, 2], same["point/z"][n - 1, 2], rel_tol=1e-7)


def test_a_killed_plant_run_leaves_its_groups_with_their_after_run_columns(tmp_path):
    """`vmdsl simulate rock_chop.vm` killed (SIGKILL) once two row groups are on disk: the
    groups read back with every column, the after-run ones included (the wrist and knife
    points, the contact geometry, the energy split: filled as each group completed), equal
    bit for bit to the same rows of a run done in this process."""
    import vmdsl
    from vmdsl.simulate import simulate

    out = tmp_path / "killed"
    kill_after_two_groups(["simulate", str(MECHANISMS / "rock_chop.vm"), "--duration", "120s", "--no-record",
                           "--out", str(out)], out)
    names = {p.name for p in out.iterdir()}
    assert MARKER in names and TIMESERIES not in names and PARTIAL in names
    back = RunLog.load(out / PARTIAL)
    n = len(back)
    assert n >= 2 * ROW_GROUP_ROWS and n % ROW_GROUP_ROWS == 0 and back.level == "full"
    same = simulate(vmdsl.compile(MECHANISMS / "rock_chop.vm"), duration=n * 1e-3).log  # rows 0 .. n
    timing = ("loop/period", "loop/compute", "loop/controller", "loop/wall")
    for name in same.groups:
        if name not in timing:
            assert np.array_equal(back[name], same[name][:n], equal_nan=True), name
    assert np.isfinite(back["wrist_pos"]).all() and np.isfinite(back["energy/port_work"]).all()
