"""Run folders that lose nothing, in this process: atomic files, one run per folder, the lock,
the INCOMPLETE marker, full and read-only disks (a small tmpfs), injected writer failures, and
an interrupted simulation that keeps what it has."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

import vmdsl
from conftest import MECHANISMS
from faults import check_files, leftovers, tmpfs
from vmdsl import exitcodes
from vmdsl.cli import main
from vmdsl.outputs import (MARKER, PARTIAL, OutputError, RunFolder, atomic_file, save_log, temporary_name, write_outputs,
                           write_text)
from vmdsl.runlog import RunLog
from vmdsl.simulate import Progress, simulate
from vmdsl.stopsignals import StopRequests

ONE_DOF = MECHANISMS / "switching_1dof.vm"


@pytest.fixture(scope="module")
def one_dof():
    return vmdsl.compile(ONE_DOF)


def a_log(rows: int) -> RunLog:
    log = RunLog({"t": 1, "q": 7}, capacity=rows, meta={"duration": rows * 1e-3})
    for k in range(rows):
        log.append(t=k * 1e-3, q=np.full(7, 0.1 * k))
    return log


# -- atomic files --------------------------------------------------------------------------

@pytest.mark.parametrize("old", [None, "the earlier, complete content"])
def test_a_failed_write_leaves_the_final_name_as_it_was(tmp_path, old):
    final = tmp_path / "metrics.json"
    if old is not None:
        final.write_text(old)
    with pytest.raises(RuntimeError, match="writer died"):
        with atomic_file(final) as tmp:
            tmp.write_text('{"half": ')
            raise RuntimeError("writer died")
    assert (final.read_text() if final.exists() else None) == old
    assert leftovers(tmp_path) == []


def test_a_complete_write_replaces_the_final_name(tmp_path):
    final = tmp_path / "events.json"
    final.write_text("old")
    write_text(final, "[]")
    assert final.read_text() == "[]" and leftovers(tmp_path) == []
    assert temporary_name(final).name == f".tmp-{os.getpid()}-events.json"


def test_a_parquet_writer_failing_halfway_leaves_no_parquet(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    def full_disk(writer, table, *args, **kwargs):  # the file is open (its header written): fail the row group
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pq.ParquetWriter, "write_table", full_disk)
    with pytest.raises(OSError):
        save_log(a_log(10), tmp_path / "timeseries.parquet")
    assert list(tmp_path.iterdir()) == []


# -- one run per folder, the marker and the lock -----------------------------------------------

def test_folder_states_and_the_marker(tmp_path):
    new = RunFolder.open(tmp_path / "new", command="vmdsl simulate x.vm")
    assert new.state == "new" and "(a new folder)" in new.describe()
    marker = json.loads((tmp_path / "new" / MARKER).read_text())
    assert marker["pid"] == os.getpid() and marker["command"] == "vmdsl simulate x.vm"
    write_text(new.file("metrics.json"), "{}")
    new.close(complete=False)  # a file was written, the run did not finish: the mark stays
    assert sorted(os.listdir(tmp_path / "new")) == [MARKER, "metrics.json"]

    (tmp_path / "empty").mkdir()
    empty = RunFolder.open(tmp_path / "empty")
    assert empty.state == "empty"
    empty.close(complete=False)  # nothing written: no run, no mark
    assert os.listdir(tmp_path / "empty") == []

    with pytest.raises(OutputError, match="holds an earlier run that did not finish") as info:
        RunFolder.open(tmp_path / "new")
    assert info.value.exit_code == exitcodes.OUTPUT_NOT_EMPTY and "--force" in info.value.hint
    forced = RunFolder.open(tmp_path / "new", force=True)
    assert forced.state == "replaced" and forced.replaced == [MARKER, "metrics.json"]
    assert os.listdir(tmp_path / "new") == [MARKER]
    write_text(forced.file("metrics.json"), "{}")
    forced.close(complete=True)
    assert os.listdir(tmp_path / "new") == ["metrics.json"]


def test_a_second_writer_is_locked_out(tmp_path):
    first = RunFolder.open(tmp_path / "out", command="vmdsl simulate a.vm")
    try:
        with pytest.raises(OutputError) as info:
            RunFolder.open(tmp_path / "out", force=True)
        assert info.value.exit_code == exitcodes.OUTPUT_LOCKED == 5
        assert f"is in use by another run (pid {os.getpid()}: vmdsl simulate a.vm, since " in info.value.message
        assert "wait for that run to finish" in info.value.hint
    finally:
        first.close(complete=False)
    RunFolder.open(tmp_path / "out").close(complete=False)  # released


def test_a_read_only_disk_is_found_before_the_run(tmp_path):
    with tmpfs(tmp_path / "ro", "64k", read_only=True) as disk:
        with pytest.raises(OutputError, match="Read-only file system") as info:
            RunFolder.open(disk)
        assert info.value.exit_code == exitcodes.OUTPUT_ERROR
        assert os.listdir(disk) == []


def test_a_full_disk_is_found_before_the_run(tmp_path, capsys):
    with tmpfs(tmp_path / "disk", "200k") as disk:
        with pytest.raises(OutputError, match=r"has 20\d kB free; this run needs about 2.0 MB"):
            RunFolder.open(disk, need_bytes=2_000_000)
        code = main(["simulate", str(MECHANISMS / "rock_chop.vm"), "--duration", "2s", "--out", str(disk / "run")])
        out, err = capsys.readouterr()
        assert code == exitcodes.OUTPUT_ERROR and out == ""
        assert "free; this run needs about" in err and "hint: free some space" in err
        assert os.listdir(disk) == [] or os.listdir(disk / "run") == []


def test_a_disk_that_fills_while_writing(tmp_path, one_dof):
    """The time series does not fit: it is missing (never truncated), the small files are
    written, metrics.json lists the error and the folder stays INCOMPLETE."""
    log = a_log(20_000)
    log.data[:20_000, 1:] = np.random.default_rng(0).normal(size=(20_000, 7))  # 1.1 MB that zstd cannot shrink
    log.meta.update({"status": "completed", "reason": "completed"})
    with tmpfs(tmp_path / "disk", "200k") as disk:
        folder = RunFolder.open(disk)
        written = write_outputs(folder, log, one_dof, record=False)
        folder.close(complete=written.ok)
        assert written.errors == ["timeseries.parquet was not written: No space left on device"]
        assert check_files(disk) == {"timeseries.parquet": False, "events.json": True, "metrics.json": True,
                                     "recording.rrd": False}
        assert json.loads((disk / "metrics.json").read_text())["errors"] == written.errors
        assert leftovers(disk) == [] and (disk / MARKER).exists()
        err = written.error()
        assert err.exit_code == exitcodes.OUTPUT_ERROR and err.hint.startswith("the disk is full")


# -- simulate(): a failed recording is an error, an interrupt keeps the data -------------------

def test_without_stop_requests_ctrl_c_raises_and_leaves_no_half_file(tmp_path, one_dof, monkeypatch):
    """A library caller keeps Python's Ctrl-C: KeyboardInterrupt, here while the time series
    is written; its temporary file is removed and no final name is touched. The rows streamed
    while running stay, the folder marked as cut short."""
    import pyarrow.parquet as pq

    write_table = pq.ParquetWriter.write_table

    def interrupted(writer, table, *args, **kwargs):  # the final file is open: its first row group
        if str(writer.where).endswith("timeseries.parquet"):
            raise KeyboardInterrupt
        return write_table(writer, table, *args, **kwargs)

    monkeypatch.setattr(pq.ParquetWriter, "write_table", interrupted)
    with pytest.raises(KeyboardInterrupt):
        simulate(one_dof, None, 1.0, out_dir=tmp_path / "out")
    assert sorted(os.listdir(tmp_path / "out")) == [MARKER, PARTIAL]
    assert len(RunLog.load(tmp_path / "out" / PARTIAL)) == 1001


def test_a_failed_recording_is_an_error(tmp_path, one_dof, monkeypatch):
    import vmdsl.record

    def broken(*args, **kwargs):
        raise TypeError("TimePanel.__init__() got an unexpected keyword argument 'play_state'")

    monkeypatch.setattr(vmdsl.record, "write_recording", broken)
    result = simulate(one_dof, None, 1.0, out_dir=tmp_path / "out")
    assert result.status == "completed" and not result.ok
    assert result.exit_code == exitcodes.OUTPUT_ERROR
    assert result.write_errors == ["recording.rrd was not written: TypeError: TimePanel.__init__() got an "
                                   "unexpected keyword argument 'play_state'"]
    assert check_files(tmp_path / "out") == {"timeseries.parquet": True, "events.json": True,
                                             "metrics.json": True, "recording.rrd": False}
    assert (tmp_path / "out" / MARKER).exists() and leftovers(tmp_path / "out") == []
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert summary["errors"] == result.write_errors and "recording" not in summary["files"]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_run_and_keeps_what_it_has(tmp_path, one_dof, monkeypatch, signum):
    """The signal arrives at the second progress check (t = 0.5 s): the run stops there,
    saves the 501 rows it has, says so, and the handlers are restored afterwards."""
    calls = []

    def update(self, t, extra=""):
        calls.append(t)
        if len(calls) == 2:
            signal.raise_signal(signum)

    monkeypatch.setattr(Progress, "update", update)
    before = signal.getsignal(signum)
    with StopRequests(None) as stop:
        result = simulate(one_dof, None, 5.0, out_dir=tmp_path / "out", stop=stop)
    assert signal.getsignal(signum) is before
    name = "Ctrl-C (SIGINT)" if signum == signal.SIGINT else "SIGTERM"
    assert (result.status, result.reason, result.exit_code) == ("interrupted", "interrupted", 130)
    assert result.message == f"interrupted by {name} at t = 0.500 s"
    check_files(tmp_path / "out")
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert (summary["status"], summary["partial"], summary["t_end"], summary["duration"]) == \
        ("interrupted", True, 0.5, 5.0)
    assert len(RunLog.load(tmp_path / "out" / "timeseries.parquet")) == 501
    assert not (tmp_path / "out" / MARKER).exists()
