"""What every run leaves in its output folder: the time series (``timeseries.parquet``, with
the switch log and run metadata inside), ``events.json``, a rerun recording
(``recording.rrd``) and, last, ``metrics.json`` (the outcome and the list of files). Shared by
`vmdsl simulate` and `vmdsl run`.

Outputs never lie:

- A folder holds one run. :meth:`RunFolder.open` refuses a folder with an earlier run unless
  ``force`` (then the earlier run's files are removed first) and never touches a file vmdsl did
  not write.
- One writer at a time: the open folder is locked (``flock`` on the folder, released by the
  kernel even when the process is killed); a second writer gets :class:`OutputError` with the
  ``output_locked`` exit code.
- Every file is written under a temporary name (``.tmp-<pid>-<name>``) in the same folder,
  fsync'd and renamed into place when complete, so a final name never holds a truncated file.
- ``INCOMPLETE`` is written first and removed when every file is in place: a folder that still
  has it was killed, or lost a file (``metrics.json``, written last, says which).
- A failure to write is an :class:`OutputError`, never a warning.
"""

from __future__ import annotations

import errno
import json
import os
import socket
import sys
import time
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Iterator

from .exitcodes import UserError
from .runlog import DEFAULT_LOG_LEVEL, RunLog, to_json

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no folder lock
    fcntl = None

POINT_KIND = {"robot": "robot", "virtual": "virtual", "reference": "reference", "fixed": "reference"}

TIMESERIES, EVENTS, METRICS, RECORDING = "timeseries.parquet", "events.json", "metrics.json", "recording.rrd"
#: The time series streamed while the run goes on (a folder of row groups, vmdsl.runlog):
#: removed once timeseries.parquet is in place, the partial data of a killed run.
PARTIAL = "timeseries.partial"
TRACEBACK = "traceback.txt"
MARKER = "INCOMPLETE"
TMP_PREFIX = ".tmp-"
#: The names a run may leave in its folder; ``--force`` removes only these.
RUN_FILES = (TIMESERIES, PARTIAL, EVENTS, METRICS, RECORDING, TRACEBACK, MARKER)
#: Disk use of a run: the time series takes at most 1.06 x its raw float64 size (the ``full``
#: level), the streamed parts (every column in float64, fastest zstd) as much again until the
#: end, a recording a quarter of that plus its static part, the robot's meshes (measured on
#: rock_chop.vm: 1.85 + 1.84 MB for 1 s, 38.2 + 9.0 MB for 20 s).
PARQUET_SHARE, PARTIAL_SHARE, RECORDING_SHARE, RECORDING_STATIC = 1.06, 1.0, 0.25, 2e6  # [-], [-], [-], [B]


class OutputError(UserError):
    """The output folder cannot be used, or a file of the run could not be written."""

    outcome = "output_error"

    @classmethod
    def for_files(cls, errors: list[str]) -> "OutputError":
        """The error for files that could not be written (one line each, see :class:`Outputs`)."""
        full = any(os.strerror(errno.ENOSPC) in e for e in errors)
        return cls("; ".join(errors), ("the disk is full: free some space; " if full else "") +
                   "the files listed in metrics.json are complete; the folder stays marked INCOMPLETE")


def _fsync(fd: int) -> None:
    with suppress(OSError):  # some file systems do not sync folders; the data is still written
        os.fsync(fd)


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        _fsync(fd)
    finally:
        os.close(fd)


def temporary_name(final: Path) -> Path:
    """Where ``final`` is written before it is complete (same folder, so the rename is atomic)."""
    return final.with_name(f"{TMP_PREFIX}{os.getpid()}-{final.name}")


@contextmanager
def atomic_file(final: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``final``; when the block succeeds, fsync it and rename
    it to ``final`` (then fsync the folder). On any failure the temporary file is removed and
    ``final`` is left as it was."""
    final = Path(final)
    tmp = temporary_name(final)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, final)
    except BaseException:
        with suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(final.parent)


def write_text(final: str | Path, text: str) -> Path:
    """Write ``text`` to ``final`` atomically (see :func:`atomic_file`)."""
    with atomic_file(final) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(final)


def save_log(log: RunLog, final: str | Path, level: str = "full") -> Path:
    """``log.save`` at ``level`` (vmdsl.runlog.LOG_LEVELS) to ``final`` atomically."""
    with atomic_file(final) as tmp:
        log.save(tmp, level)
    return Path(final)


def remove_partial(folder: Path) -> None:
    """Remove the streamed copy of the time series (:data:`PARTIAL`), once the complete file
    is in place."""
    import shutil

    shutil.rmtree(folder / PARTIAL, ignore_errors=True)


def estimate_bytes(rows: int, width: int, record: bool) -> int:
    """About how much disk a run of ``rows`` x ``width`` log values takes [B]."""
    table = 8 * rows * width * PARQUET_SHARE
    return int(table * (1 + PARTIAL_SHARE + RECORDING_SHARE) + RECORDING_STATIC if record
               else table * (1 + PARTIAL_SHARE) + 1e5)


class RunFolder:
    """The output folder of one run, locked for writing while open.

    path: the folder; state: ``new`` (created here), ``empty`` (existed, empty) or
    ``replaced`` (held an earlier run, removed with ``force``); replaced: the removed names.
    Use :meth:`open`, then :meth:`close` (``complete``: every file was written).
    """

    def __init__(self, path: Path, fd: int | None, state: str, replaced: list[str]):
        self.path, self._fd, self.state, self.replaced = path, fd, state, replaced
        self.written_to = False  # set by write_outputs: from then on a failure keeps the mark

    @classmethod
    def open(cls, path: str | Path, *, force: bool = False, need_bytes: int = 0,
             command: str = "vmdsl") -> "RunFolder":
        """Create or check ``path``, lock it, mark it ``INCOMPLETE`` and (``force``) remove an
        earlier run. need_bytes: refuse when the disk has less free space [B]. Raises
        :class:`OutputError` (exit code ``output_error``, ``output_locked`` or
        ``output_not_empty``) before anything is changed."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise OutputError(f"--out {path} is a file, not a folder",
                              "give a folder for the run's files (created if missing)")
        existed = path.exists()
        try:
            path.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDONLY)
        except OSError as exc:
            raise OutputError(f"cannot create the output folder {path}: {exc.strerror or exc}",
                              _space_hint(exc)) from None
        try:
            _lock(fd, path)
            names = sorted(os.listdir(path))
            replaced = _earlier_run(path, names, force)
            free = _free_bytes(path) + sum(_size(path / n) for n in replaced)
            if need_bytes and free < need_bytes:
                raise OutputError(
                    f"the output folder {path} has {_mb(free)} free; this run needs about "
                    f"{_mb(need_bytes)}", "free some space, choose another --out, or shorten --duration")
            try:
                write_text(path / MARKER, json.dumps(_marker(command), indent=1) + "\n")
            except OSError as exc:
                raise OutputError(f"cannot write into the output folder {path}: {exc.strerror or exc}",
                                  _space_hint(exc)) from None
            for name in replaced:
                if name != MARKER:
                    _remove(path / name)
        except BaseException:
            os.close(fd)
            if not existed:  # refused (no room, ...): the folder made here goes again
                with suppress(OSError):
                    (path / MARKER).unlink()
                with suppress(OSError):
                    path.rmdir()
            raise
        state = "replaced" if replaced else ("empty" if existed else "new")
        return cls(path, fd, state, replaced)

    def describe(self) -> str:
        """One line for the terminal: where the files go and what happened to the folder."""
        how = {"new": "a new folder", "empty": "an empty folder",
               "replaced": f"--force: replaced the earlier run, {', '.join(self.replaced)}"}
        return f"output: {self.path} ({how[self.state]})"

    def file(self, name: str) -> Path:
        return self.path / name

    def close(self, complete: bool) -> None:
        """Release the lock; remove ``INCOMPLETE`` if ``complete`` (every file written) or if
        no file was ever written (stopped before the run: the folder holds no run)."""
        if self._fd is None:
            return
        for leftover in self.path.glob(f"{TMP_PREFIX}{os.getpid()}-*"):  # this run's unfinished files
            if leftover.is_file():  # (a folder of parts the log still reads stays: RunLog.retire_parts)
                with suppress(OSError):
                    leftover.unlink()
        try:
            if complete or (not self.written_to and os.listdir(self.path) == [MARKER]):
                with suppress(FileNotFoundError):
                    (self.path / MARKER).unlink()
                fsync_dir(self.path)
        finally:
            os.close(self._fd)
            self._fd = None


def _lock(fd: int, path: Path) -> None:
    if fcntl is None:  # pragma: no cover
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise OutputError(f"cannot lock the output folder {path}: {exc.strerror or exc}") from None
        raise OutputError(f"the output folder {path} is in use by another run{_holder(path)}",
                          "wait for that run to finish, or choose another --out",
                          outcome="output_locked") from None


def _holder(path: Path) -> str:
    """' (pid N: COMMAND, since HH:MM:SS)' from the marker of the run holding ``path``."""
    try:
        info = json.loads((path / MARKER).read_text())
        return f" (pid {info['pid']}: {info['command']}, since {info['started']})"
    except (OSError, ValueError, KeyError, TypeError):
        return ""


def _earlier_run(path: Path, names: list[str], force: bool) -> list[str]:
    """The names ``force`` would remove; raises when the folder is not free for this run."""
    if not names:
        return []
    foreign = [n for n in names if n not in RUN_FILES and not n.startswith(TMP_PREFIX)]
    if foreign:
        shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise OutputError(
            f"the output folder {path} holds files vmdsl did not write ({shown})",
            "give a new or empty folder with --out; --force only replaces an earlier vmdsl run",
            outcome="output_not_empty")
    if not force:
        killed = " that did not finish (INCOMPLETE)" if MARKER in names else ""
        raise OutputError(
            f"the output folder {path} holds an earlier run{killed}: {', '.join(names)}",
            "pass --force to replace it, or choose another --out", outcome="output_not_empty")
    return names


def _marker(command: str) -> dict:
    return {
        "note": "a vmdsl run is writing into this folder, or was killed before it finished; "
                "metrics.json is the last file written",
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "command": command,
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def _free_bytes(path: Path) -> int:
    try:
        st = os.statvfs(path)
    except (OSError, AttributeError):  # pragma: no cover - no statvfs: assume room
        return sys.maxsize
    return st.f_bavail * st.f_frsize


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


def _remove(path: Path) -> None:
    try:
        if path.is_dir() and not path.is_symlink():  # the streamed time series (PARTIAL)
            import shutil

            shutil.rmtree(path)
            return
        path.unlink()
    except FileNotFoundError:
        pass
    except OSError as exc:
        raise OutputError(f"cannot remove {path} of the earlier run: {exc.strerror or exc}") from None


def _mb(n: float) -> str:
    if n >= 1e12:
        return f"{n / 1e12:.3g} TB"
    if n >= 1e9:
        return f"{n / 1e9:.3g} GB"
    return f"{n / 1e6:.1f} MB" if n >= 1e6 else f"{n / 1e3:.0f} kB"


def _space_hint(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "the disk is full: free some space or choose another --out"
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "choose a folder you can write, e.g. --out runs/NAME"
    return "choose another --out"


# --------------------------------------------------------------------------------------------
# The run's files


def layout_of(mech):
    """The recorder's view of a compiled mechanism (names, kinds, element ends, modes)."""
    from .record.layout import ElementSpec, MechanismLayout, PointSpec

    info = mech.describe()
    return MechanismLayout(
        points=tuple(PointSpec(n, POINT_KIND[k]) for n, k in info["points"]),
        elements=tuple(ElementSpec(n, cat, tuple(ends) if ends else None) for n, cat, ends in info["elements"]),
        modes=tuple(info["modes"]),
        robot=info["robot"] or "",
    )


def cycles_for_recording(metrics) -> list[dict] | None:
    if metrics is None:
        return None
    return [{"index": c.index, "t_start": c.t_start, "t_end": c.t_end, "period": c.period, "F_avg": c.f_avg,
             "F_peak": c.f_peak, "v_avg": c.v_avg, "v_peak": c.v_peak, "work": c.work} for c in metrics.cycles]


class Outputs:
    """What :func:`write_outputs` wrote. files: name -> path of every complete file;
    errors: one line per file that could not be written (its final name left untouched)."""

    def __init__(self, on_file=None) -> None:
        self.files: dict[str, Path] = {}
        self.errors: list[str] = []
        self.on_file = on_file

    @property
    def ok(self) -> bool:
        return not self.errors

    def error(self) -> OutputError:
        return OutputError.for_files(self.errors)

    def attempt(self, key: str, path: Path, write) -> None:
        """Run ``write()`` (which writes ``path`` atomically); note a failure."""
        if self.on_file is not None:
            self.on_file(path.name)
        try:
            write()
            self.files[key] = path
        except Exception as exc:  # any failure of a writer is a missing file: say which and why
            self.errors.append(f"{path.name} was not written: {describe_error(exc)}")


def write_outputs(out_dir, log: RunLog, mech, *, shapes=(), metrics=None, record: bool = True, result=None,
                  hidden_links=(), on_file=None, section: float | None = None,
                  log_level: str = DEFAULT_LOG_LEVEL) -> Outputs:
    """Write the run's files into ``out_dir`` (a :class:`RunFolder` or a folder path, which
    must exist): the time series (at ``log_level``, vmdsl.runlog; then the streamed copy,
    :data:`PARTIAL`, is removed), the events, the recording (``record``) and last
    ``metrics.json``, each atomically. A file that fails is reported in the returned
    :class:`Outputs` (and in ``metrics.json``) while the others are still written.
    ``on_file(name)`` is called as each file starts (a progress display). ``metrics`` and
    ``section`` (the recording's Poincare section [rad]) come from the run's analyses
    (:mod:`vmdsl.analysis`)."""
    if isinstance(out_dir, RunFolder):
        out_dir.written_to = True
    out = out_dir.path if isinstance(out_dir, RunFolder) else Path(out_dir)
    done = Outputs(on_file)
    done.attempt("timeseries", out / TIMESERIES, lambda: save_log(log, out / TIMESERIES, log_level))
    if log.stream_error:
        done.errors.append(f"{PARTIAL} was not complete: {log.stream_error}")
    if "timeseries" in done.files:
        log.retire_parts(out / PARTIAL)
    done.attempt("events", out / EVENTS, lambda: write_text(
        out / EVENTS, json.dumps(log.events, indent=1, default=_json_default)))
    if record:
        def recording():
            from .record import write_recording

            with atomic_file(out / RECORDING) as tmp:
                write_recording(tmp, log, layout_of(mech), mech.profile, shapes=shapes,
                                cycles=cycles_for_recording(metrics), hidden_links=hidden_links,
                                poincare_angle=section)

        done.attempt("recording", out / RECORDING, recording)
    summary = run_summary(log, mech, metrics, result)
    summary["files"] = {**{k: p.name for k, p in done.files.items()}, "metrics": METRICS}
    summary["errors"] = list(done.errors)
    done.attempt("metrics", out / METRICS, lambda: write_text(
        out / METRICS, json.dumps(summary, indent=1, default=_json_default)))
    return done


def run_summary(log: RunLog, mech, metrics, result) -> dict:
    """The content of ``metrics.json``: what ran, how it ended, the metrics. ``partial``: the
    run ended before its requested ``duration`` [s]; ``t_end`` [s]: the last logged time."""
    status = getattr(result, "status", log.meta.get("status"))
    summary = {
        "mechanism": str(mech.mech.path),
        "robot": mech.profile.name if mech.profile else None,
        "meta": log.meta,
        "status": status,
        "reason": getattr(result, "reason", log.meta.get("reason")),
        "message": getattr(result, "message", None),
        "partial": status not in ("completed", "no_cycles"),
        "duration": log.meta.get("duration"),
        "t_end": last_time(log),
        "switches": sum(1 for e in log.events if e.get("kind") == "switch"),
        # name, category, end points: what vmdsl summary and compare call a spring's error
        "elements": [[n, cat, list(ends) if ends else None] for n, cat, ends in mech.describe()["elements"]],
    }
    if result is not None and getattr(result, "wall", 0):
        summary["realtime_factor"] = result.realtime_factor
        summary["timing_s"] = result.timing
        if getattr(result, "loop", None):
            summary["loop"] = result.loop  # what ticked it: c or python
    if metrics is not None:
        summary["metrics"] = metrics.to_dict()
        from .success import judge_run  # the run's verdict (docs/fidelity.md, "Success")

        summary["success"] = judge_run(status, summary["reason"], summary["message"], log, metrics,
                                       getattr(result, "food", None)).to_dict()
    if getattr(result, "food", None) is not None:  # the cutting model's report (docs/food.md)
        summary["food"] = result.food
    return summary


def last_time(log: RunLog) -> float | None:
    """The last finite ``t`` of the log [s] (None for an empty log)."""
    if "t" not in log or not len(log):
        return None
    import numpy as np

    t = log["t"]
    t = t[np.isfinite(t)]
    return float(t[-1]) if t.size else None


def describe_error(exc: BaseException) -> str:
    """Why a write failed, in one line (``No space left on device``)."""
    if isinstance(exc, OSError) and exc.errno:
        return os.strerror(exc.errno)
    return f"{type(exc).__name__}: {exc}"


def _json_default(value):
    try:
        return to_json(value)
    except TypeError:
        return str(value)
