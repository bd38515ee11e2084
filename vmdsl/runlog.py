"""A run's time series, buffered in memory and saved as one columnar (Parquet) file.

Columns are *groups*: a name and a width (``q`` has one value per joint, ``t`` has one).
Storage is a preallocated float64 matrix, so a control tick writes a row with a few slice
assignments and never allocates. Names follow one convention, shared by the simulator, the
hardware loop and the recorder:

- ``t`` [s], ``q`` [rad], ``dq`` [rad/s], ``tau`` [N*m] (commanded, after clipping),
  ``loop/tau_request`` [N*m] (the controller's torque before clipping; ``tau_cmd`` in the
  simulator's logs before it took the loop's name, renamed by :meth:`RunLog.load`),
  ``wrench`` [N, N*m] (wrist sensor, world axes: fx fy fz tx ty tz), ``mode`` (index),
- ``point/<name>`` [m] world position of a mechanism point,
- ``element/<name>/<quantity>`` for quantity in extension, rate, force, power, energy,
- ``energy/<name>`` [J] totals (``energy/stored``, ``energy/virtual_kinetic``, ...).

Events (switches, faults) are a list of dicts kept beside the matrix and saved in the file's
metadata, as is ``meta`` (free-form run description).

**What the file holds** (:data:`LOG_LEVELS`, ``vmdsl simulate --log LEVEL``; the memory log
always has every column in float64):

- ``default``: every column but the element details (``element/*``). The state and the energy
  balances in float64 (``t``, ``q``, ``dq``, ``tau``, ``loop/tau_request``, ``wrench``, ``mode``,
  ``x_virtual``, ``v_virtual``, ``energy/*`` and any column not named below); the geometry
  computed from the state in float32 (``point/*``, ``wrist_pos``, ``wrist_vel``,
  ``knife_tip``, ``knife_heel``, ``contact/*``, ``reflex/*``, ``wrench_fresh``): 1e-7 relative,
  0.1 um on a point 1 m from the base. rock_chop.vm: 0.45 MB per simulated second.
- ``elements``: also ``element/*`` in float32 (what a plot of one spring's force needs).
- ``full``: every column in float64, bit for bit the memory log (about 2 MB a second).

Every column is compressed (zstd, byte-stream split: the bytes of the floats stored by
significance) and written in row groups of :data:`ROW_GROUP_ROWS` rows, converted one group at
a time.

**Bounded memory.** A log that streams (:meth:`RunLog.stream_to`, what every run with an output
folder does) holds only the rows not yet flushed: when a row group is complete it is taken out
(:meth:`RunLog.take`), its after-run columns are filled by the log's ``fillers`` (functions of
the rows alone, given the group and the row before it: the plant's kinematics and contact
geometry, the energy split), and it is written as its own Parquet file in the folder (every
column in float64, under a temporary name and renamed, so a killed run leaves every group
before the one being written readable: :meth:`RunLog.load` on the folder) and appended to the
final file being written (``final``), then dropped. ``log[name]`` reads a dropped column back
from the parts (that column only, float64: the same numbers as the whole log);
:meth:`RunLog.blocks`, :meth:`RunLog.column`, :meth:`RunLog.take_rows` and
:meth:`RunLog.chunks` read a row group at a time. A log without a folder keeps every row and
fills them once at the end (the same fillers, on one group). Measured on ``vmdsl simulate
mechanisms/rock_chop.vm`` with the reflex off (``benchmarks/memory.py``, docs/performance.md;
whole command, recording on, medians of 3): peak RSS 332 MB for 20 s, 354 MB for 120 s, 414 MB
for 600 s (1.25x the 20 s run; before: 275, 523 and 1920 MB for 590 s, 6.99x); the default
level's file 0.46 MB per simulated second (0.39 for 600 s), the float64 parts 1.4 MB until the
end; the 20 s command 8-21 % slower than before on this loaded 2-core machine.
"""

from __future__ import annotations

import json
import os
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: The rows a run log holds in memory at once: at most this many bytes [B]. A log that streams
#: to a folder (:meth:`RunLog.stream_to`) holds one row group (rock_chop.vm: 252 values per
#: tick, 20 MB), whatever the duration; one that does not (no output folder) holds every row:
#: rock_chop.vm at 1 kHz 2.0 MB per simulated second, ~595 s.
MAX_LOG_BYTES = 1.2e9
LOG_LEVELS = ("default", "elements", "full")
DEFAULT_LOG_LEVEL = "default"
ROW_GROUP_ROWS = 10_000  # rows per Parquet row group (10 s at 1 kHz) [-]
#: What the columns read back from a streamed log's parts may keep in memory together [B].
READ_CACHE_BYTES = 16e6
#: Parts a finished log keeps open to read back once their folder is removed (one file each;
#: 10 h at 1 kHz in groups of 10 s is 3,600), and at most half the files the process may open.
MAX_OPEN_PARTS = 4096
SLACK_ROWS = 64  # rows a streaming log holds beyond one group before its buffer grows [-]
#: Columns computed from the state, stored in float32 below ``full`` (see the module text).
SINGLE_PREFIXES = ("point/", "element/", "contact/", "reflex/")
SINGLE_NAMES = ("wrist_pos", "wrist_vel", "knife_tip", "knife_heel", "wrench_fresh")
PART_PATTERN = "part-{:06d}.parquet"
#: Column names of older run folders -> today's (:meth:`RunLog.load` reads them so).
RENAMED = {"tau_cmd": "loop/tau_request"}


def check_log_size(duration: float, rate: float, width: int, option: str = "duration",
                   streamed: bool = False) -> int:
    """The rows of a run of ``duration`` [s] at ``rate`` [Hz] with ``width`` values per row;
    raises :class:`vmdsl.exitcodes.UserError` for a negative or non-finite duration and when the
    rows the log holds would exceed :data:`MAX_LOG_BYTES`: every row, or (``streamed``: the
    log streams to a folder) one row group."""
    from .exitcodes import UserError

    if not (isinstance(duration, (int, float)) and 0 <= duration < float("inf")):
        raise UserError(f"{option} {duration!r} is not a finite time >= 0 [s]",
                        "give seconds or a time with a unit, e.g. 20s, 500ms, 2min")
    rows = int(round(duration * rate)) + 1
    held = min(rows, ROW_GROUP_ROWS + SLACK_ROWS) if streamed else rows
    per_second = 8.0 * width * rate  # [B/s]
    if not 8.0 * width * held <= MAX_LOG_BYTES:
        longest = MAX_LOG_BYTES / per_second
        raise UserError(
            f"{option} {duration:g} s needs {8.0 * width * held / 1e9:.3g} GB of memory for the "
            f"run log ({width} values per tick at {rate:g} Hz, {per_second / 1e6:.2f} MB per second, "
            f"held in memory without an output folder); the limit is {MAX_LOG_BYTES / 1e9:g} GB, "
            f"at most {longest:.0f} s for this mechanism",
            f"give an output folder (its rows are then streamed to disk), or split the run into "
            f"runs of at most {longest:.0f} s")
    return rows


def column_type(name: str, level: str):
    """The numpy type ``name`` is stored with at ``level`` (None: not stored)."""
    if level not in LOG_LEVELS:
        raise ValueError(f"log level {level!r} is not one of {', '.join(LOG_LEVELS)}")
    if level == "full":
        return np.float64
    if name.startswith("element/") and level == "default":
        return None
    single = name.startswith(SINGLE_PREFIXES) or name in SINGLE_NAMES
    return np.float32 if single else np.float64


@dataclass
class Chunk:
    """Rows [start, start + len) of a run log, as its fillers (:attr:`RunLog.fillers`) see them:
    ``data`` the rows (fill the after-run columns in place), ``slices`` the column groups,
    ``prev`` a copy of the row just before them (None for the run's first rows)."""

    data: np.ndarray
    slices: dict[str, slice]
    start: int
    prev: np.ndarray | None
    ext: np.ndarray | None = None  # prev and the rows, one view (a streaming log's buffer), or None
    buffer: np.ndarray | None = None  # the buffer the rows are in (reused for a later group)

    def __len__(self) -> int:
        return len(self.data)

    def __contains__(self, name: str) -> bool:
        return name in self.slices

    def __getitem__(self, name: str) -> np.ndarray:
        s = self.slices[name]
        block = self.data[:, s]
        return block[:, 0] if s.stop - s.start == 1 else block

    @property
    def in_place(self) -> bool:
        """:meth:`with_prev` is a view of the rows (what is written into it is theirs)."""
        return self.ext is not None or self.prev is None

    def with_prev(self) -> np.ndarray:
        """The rows with ``prev`` first (the rows alone when there is no ``prev``): a view when
        the log's buffer keeps the row before in front of them or there is no row before
        (:attr:`in_place`), else a copy."""
        if self.ext is not None:
            return self.ext
        return self.data if self.prev is None else np.vstack([self.prev[None, :], self.data])


@dataclass
class RunLog:
    """The rows of one run. ``capacity``: rows preallocated (more grow the buffer); ``meta``
    and ``events`` go into the file's metadata.

    Memory: ``data[:n]`` holds the rows not yet flushed; with :meth:`stream_to`, each complete
    group of rows gets its after-run columns (the ``fillers``) and is written to a part file,
    then dropped (``offset`` rows before ``data[0]`` are on disk only). ``len(log)`` counts
    every row; ``log[name]`` is the whole column either way (read back from the parts, only that
    column, when rows were dropped)."""

    groups: dict[str, int]  # name -> width, in column order
    capacity: int = 1024
    meta: dict = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.slices: dict[str, slice] = {}
        start = 0
        for name, width in self.groups.items():
            self.slices[name] = slice(start, start + int(width))
            start += int(width)
        self.width = start
        self.data = np.full((max(self.capacity, 1), self.width), np.nan)
        self.n = 0  # rows held: data[:n]
        self.offset = 0  # rows written to the parts and dropped from memory, before data[0]
        #: functions ``(chunk: Chunk) -> None`` that fill the after-run columns of a group of
        #: rows (a plant's kinematics, the energy split), called once per row, in row order
        self.fillers: list = []
        self.filled = 0  # rows the fillers have seen (from the run's first)
        self.fill_errors: list[str] = []  # what a filler raised (once each; the run goes on)
        self.held_max = 0  # the most rows held at once (the memory bound's counter)
        self.stream_error: str | None = None  # why streaming stopped (see stream_to)
        self._stream: _Stream | None = None
        self._prev: np.ndarray | None = None  # the last row handed to the fillers (a copy)
        self._spare: np.ndarray | None = None  # a buffer of a flushed group, for the next
        self._written: list[Path] = []  # the part files holding the rows before data[0]
        self._files: list = []  # the parts opened to read back (pyarrow.parquet.ParquetFile)
        self._final: _Final | None = None  # the complete file written while running (stream_to)
        self._limit: int | None = None  # a view's last row (head)
        self._buf: np.ndarray | None = None  # streaming: data is _buf[1:], _buf[0] the row before
        self._kept: list[np.ndarray] = []  # groups whose part could not be written (in order)
        self._cache: OrderedDict = OrderedDict()  # (name, offset) -> a column read back

    def new_row(self) -> np.ndarray:
        """The next row (a view to fill in place), growing the buffer when full."""
        if self.n == self.data.shape[0]:
            grown = np.full((2 * self.data.shape[0], self.width), np.nan)
            grown[: self.n] = self.data[: self.n]
            self.data = grown
        row = self.data[self.n]
        self.n += 1
        return row

    def append(self, **values) -> None:
        """Convenience (slower) form of :meth:`new_row`: ``log.append(t=0.1, q=q)``."""
        row = self.new_row()
        for name, value in values.items():
            row[self.slices[name]] = value

    def __len__(self) -> int:
        return self.offset + self.n if self._limit is None else min(self.offset + self.n, self._limit)

    def __getitem__(self, name: str) -> np.ndarray:
        """The column group as an (n,) or (n, width) array: a view of the rows in memory, or
        (rows were flushed) the column read back from the parts (read-only) followed by the
        rows held."""
        s = self.slices[name]
        block = self.data[: self.n, s]
        if self.offset:
            back = self._read_back(name)
            block = np.concatenate([back, block]) if self.n else back
        if self._limit is not None:
            block = block[: self._limit]
        return block[:, 0] if s.stop - s.start == 1 else block

    def head(self, rows: int) -> "RunLog":
        """A view of the first ``rows`` rows (for reading: its columns end there)."""
        import copy

        view = copy.copy(self)
        view._limit = int(rows) if self._limit is None else min(int(rows), self._limit)
        return view

    def column(self, name: str, index: int) -> np.ndarray:
        """Value ``index`` of column group ``name`` over every row, (n,) float64, read a row
        group at a time (a long run's whole group never in memory at once)."""
        parts = [b[name].reshape(len(b[name]), -1)[:, index].copy() for b in self.blocks([name])]
        return np.concatenate(parts) if parts else np.zeros(0)

    def take_rows(self, name: str, rows: np.ndarray) -> np.ndarray:
        """Column group ``name`` at the (sorted) ``rows``, (len(rows), width) float64, read a
        row group at a time."""
        rows = np.asarray(rows, dtype=np.int64)
        width = self.slices[name].stop - self.slices[name].start
        out = np.empty((len(rows), width))
        start = 0
        for block in self.blocks([name]):
            values = block[name].reshape(len(block[name]), width)
            lo, hi = np.searchsorted(rows, [start, start + len(values)])
            out[lo:hi] = values[rows[lo:hi] - start]
            start += len(values)
        return out

    def blocks(self, names: list[str]):
        """The columns ``names`` a row group at a time: dicts name -> (rows,) or (rows, width)
        float64 arrays, one per part read back (those columns only), then the rows held. For a
        quantity computed row by row over a long run without its inputs whole in memory."""
        left = len(self)
        if self.offset:
            for part in self._open_parts():
                table = part.read(columns=list(names))
                out = {}
                for name in names:
                    width = self.slices[name].stop - self.slices[name].start
                    values = _values(table.column(name), width)[:left]
                    out[name] = values if width > 1 else values[:, 0]
                left -= len(out[names[0]]) if names else 0
                yield out
                if left <= 0:
                    return
        if self.n and left > 0:
            yield {name: self.data[: min(self.n, left), self.slices[name]].reshape(-1, self.slices[name].stop - self.slices[name].start)
                   if self.slices[name].stop - self.slices[name].start > 1 else self.data[: min(self.n, left), self.slices[name].start]
                   for name in names}

    def __contains__(self, name: str) -> bool:
        return name in self.slices

    def names(self, prefix: str = "") -> list[str]:
        return [g for g in self.groups if g.startswith(prefix)]

    def save(self, path: str | Path, level: str = "full") -> Path:
        """Write the log to ``path`` as Parquet at ``level`` (:data:`LOG_LEVELS`; ``full``: every
        column in float64) in row groups, with ``meta`` and ``events`` in the file's metadata:
        the parts written while running (one row group each, converted one at a time), then the
        rows held. Never more than one group in memory beyond the log."""
        import pyarrow.parquet as pq

        path = Path(path)
        self.finish()
        if self.n == 0 and self._close_final(path, level):  # every row is in it already
            return path
        self._drop_final()
        schema = self._schema(level)
        with pq.ParquetWriter(path, schema, **WRITE_OPTIONS) as writer:
            for part in self._open_parts():
                writer.write_table(self._convert(part.read(), schema, level))
            for start in range(0, self.n, ROW_GROUP_ROWS):
                writer.write_table(self._rows(schema, level, start, min(start + ROW_GROUP_ROWS, self.n)))
            if len(self) == 0:
                writer.write_table(self._rows(schema, level, 0, 0))
        return path

    def _schema(self, level: str, meta: dict | None = None, events: list | None = None):
        import pyarrow as pa

        fields = []
        for name, s in self.slices.items():
            kind = column_type(name, level)
            if kind is None:
                continue
            item = pa.float32() if kind is np.float32 else pa.float64()
            width = s.stop - s.start
            fields.append(pa.field(name, item if width == 1 else pa.list_(item, width)))
        return pa.schema(fields, metadata={
            "vmdsl.meta": json.dumps(self.meta if meta is None else meta, default=to_json),
            "vmdsl.events": json.dumps(self.events if events is None else events, default=to_json),
            "vmdsl.log_level": level,
        })

    def _rows(self, schema, level: str, start: int, stop: int, data: np.ndarray | None = None):
        """Rows [start, stop) of ``data`` (default: the rows held) as an Arrow table of
        ``schema`` (one copy of those rows)."""
        import pyarrow as pa

        data = self.data if data is None else data
        arrays = []
        for f in schema:
            s = self.slices[f.name]
            block = np.ascontiguousarray(data[start:stop, s], dtype=column_type(f.name, level))
            width = s.stop - s.start
            if width == 1:
                arrays.append(pa.array(block[:, 0]))
            else:
                arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(block.reshape(-1)), width))
        return pa.Table.from_arrays(arrays, schema=schema)

    def _convert(self, table, schema, level: str):
        """A part's table (every column in float64) as a table of ``schema`` at ``level``."""
        import pyarrow as pa

        arrays = []
        for f in schema:
            col = table.column(f.name).combine_chunks()
            kind = column_type(f.name, level)
            if kind is np.float64:
                arrays.append(col)
                continue
            width = self.slices[f.name].stop - self.slices[f.name].start
            values = _values(col, width).reshape(-1).astype(kind)
            arrays.append(pa.array(values) if width == 1 else pa.FixedSizeListArray.from_arrays(pa.array(values), width))
        return pa.Table.from_arrays(arrays, schema=schema)

    # ------------------------------------------------------------ streaming while running

    def stream_to(self, folder: str | Path, level: str = DEFAULT_LOG_LEVEL, final: str | Path | None = None, *,
                  rows: int = ROW_GROUP_ROWS) -> None:
        """From now on, each completed group of ``rows`` rows (:meth:`flush`) gets its after-run
        columns and is written into ``folder`` (created) as a Parquet file of its own, every
        column in float64 (what the analyses read back), under a hidden temporary name and
        renamed, so a killed run loses at most the group being filled; then the group is
        dropped from memory. The files carry ``meta`` as it is now.

        final: where :meth:`save` will write the complete file at ``level`` (checked here); each
        group is then also appended to it as its row group while running, so that saving only
        adds the last rows and the metadata (a save elsewhere or at another level converts the
        parts instead)."""
        folder = Path(folder)
        folder.mkdir(exist_ok=True)
        column_type("t", level)  # a bad level fails here, before the run
        self._stream = _Stream(folder, int(rows), self._schema("full"), 0)
        if final is not None:
            import pyarrow.parquet as pq

            schema = self._schema(level)
            self._final = _Final(Path(final), level, schema, pq.ParquetWriter(final, schema, **WRITE_OPTIONS))
        # a group and a few rows more (new_row grows it), after a row for the one before them
        self._buf = np.full((max(self.n, rows + SLACK_ROWS) + 1, self.width), np.nan)
        self._buf[1: 1 + self.n] = self.data[: self.n]
        self.data = self._buf[1:]

    @property
    def streaming(self) -> bool:
        return self._stream is not None

    @property
    def group_rows(self) -> int:
        """Rows per group while streaming (0: not streaming)."""
        return self._stream.rows if self._stream is not None else 0

    def take(self) -> "Chunk | None":
        """The first complete group of the rows held, taken out of the log (None: no complete
        group or not streaming): the rows behind it move into a fresh buffer. Cheap (the rows
        of one tick or so are copied): the loop's thread calls it, :meth:`write_chunk` may run
        in another."""
        st = self._stream
        if st is None or self.n < st.rows:
            return None
        rows = st.rows
        buf = self._buf if self._buf is not None and self.data.base is self._buf else None  # None: grown
        shape = (self.data.shape[0] + 1, self.width)
        spare = self._spare if self._spare is not None and self._spare.shape == shape else None
        fresh = np.full(shape, np.nan) if spare is None else spare
        rest = self.n - rows
        fresh[0] = self.data[rows - 1]  # the row before the next group's
        fresh[1: 1 + rest] = self.data[rows: self.n]
        if buf is not None:  # its row 0 is the row before this group (the run's first: none)
            chunk = Chunk(self.data[:rows], self.slices, self.offset, buf[0] if self.offset else None,
                          buf[: rows + 1] if self.offset else buf[1: rows + 1], buf)
        else:
            chunk = Chunk(self.data[:rows], self.slices, self.offset, self._prev)
        self._prev = self.data[rows - 1].copy()
        self._buf, self.data, self._spare = fresh, fresh[1:], None
        self.offset += rows
        self.n = rest
        return chunk

    def write_chunk(self, chunk: Chunk) -> None:
        """Fill a taken group's after-run columns and write it as the next part file; its
        buffer is kept for the next group. A write that fails ends the streaming and leaves
        ``stream_error`` saying why (the group is then kept in memory, as every later row)."""
        self._fill(chunk)
        st = self._stream
        try:
            if st is None:
                raise OSError("streaming had stopped")
            self._write_part(st, chunk.data)
            self._append_final(chunk.data)
        except OSError as exc:
            self.stream_error = self.stream_error or f"streaming stopped at row {chunk.start}: {exc.strerror or exc}"
            self._stream = None
            self._keep(chunk)
            return
        import pyarrow as pa

        pa.default_memory_pool().release_unused()  # the encoders' buffers: back to the system
        buffer = chunk.buffer
        if buffer is not None and self._buf is not None and buffer.shape == self._buf.shape:
            buffer.fill(np.nan)  # rows a tick leaves unwritten stay NaN, as in a new buffer
            self._spare = buffer

    def flush(self) -> int:
        """Write and drop every complete group held (a no-op when there is none: call it as
        often as is convenient); the rows dropped."""
        self.held_max = max(self.held_max, self.n)
        dropped = 0
        while (chunk := self.take()) is not None:
            self.write_chunk(chunk)
            dropped += len(chunk)
        return dropped

    def finish(self) -> None:
        """The run ended: streaming, the rows held are written as a last, shorter part;
        without it, the fillers fill the rows held. Calling it again does nothing."""
        self.held_max = max(self.held_max, self.n)
        st = self._stream
        self.flush()
        if st is not None and self._stream is not None and self.n:
            self._stream.rows = self.n
            self.flush()
        self._stream = None
        self._take_back()
        if self.filled < len(self):  # not streamed (or streaming failed): the rows in memory
            first = self.filled - self.offset
            self._fill(Chunk(self.data[first: self.n], self.slices, self.filled,
                             self.data[first - 1].copy() if first > 0 else self._prev))

    def _fill(self, chunk: Chunk) -> None:
        if len(chunk) == 0 or chunk.start + len(chunk) <= self.filled:
            return
        for filler in self.fillers:
            try:
                filler(chunk)
            except Exception as exc:  # its columns stay NaN; the caller reports it
                text = f"{type(exc).__name__}: {exc}"
                if text not in self.fill_errors:
                    self.fill_errors.append(text)
        self.filled = chunk.start + len(chunk)

    def _keep(self, chunk: Chunk) -> None:
        """Keep a taken group whose part was not written (put back in front of the rows held
        when the run finishes: the writer may be another thread than the loop's)."""
        self._kept.append(chunk.data.copy())

    def _take_back(self) -> None:
        """The kept groups back in front of the rows held (the loop's thread, at the end)."""
        kept, self._kept = self._kept, []
        if not kept:
            return
        rows = sum(len(k) for k in kept)
        data = np.full((rows + self.n, self.width), np.nan)
        data[:rows] = np.concatenate(kept)
        data[rows:] = self.data[: self.n]
        self.data, self._buf = data, None
        self.n += rows
        self.offset -= rows

    def _append_final(self, rows: np.ndarray) -> None:
        """``rows`` as the next row group of the complete file being written (if any; a write
        that fails drops that file: :meth:`save` then converts the parts)."""
        final = self._final
        if final is None or final.writer is None:
            return
        try:
            for start in range(0, len(rows), ROW_GROUP_ROWS):
                final.writer.write_table(self._rows(final.schema, final.level, start,
                                                    min(start + ROW_GROUP_ROWS, len(rows)), rows))
        except OSError:
            self._drop_final()

    def _drop_final(self) -> None:
        final, self._final = self._final, None
        if final is not None and final.writer is not None:
            try:
                final.writer.close()
            except OSError:
                pass
            final.path.unlink(missing_ok=True)

    def _close_final(self, path: Path, level: str) -> bool:
        """Complete the file written while running if it is ``path`` at ``level``: the metadata
        as it is now, then closed (True); else drop it (False)."""
        import base64

        final = self._final
        if final is None or final.path != path or final.level != level:
            self._drop_final()
            return False
        schema = self._schema(level)
        # the schema Arrow reads back is the one stored under ARROW:schema (serialized, base64)
        md = {k.decode(): v.decode() for k, v in schema.metadata.items()}
        md["ARROW:schema"] = base64.b64encode(schema.serialize().to_pybytes()).decode()
        try:
            final.writer.add_key_value_metadata(md)
            final.writer.close()
        finally:
            final.writer = None
            self._final = None
        return True

    def _write_part(self, st: "_Stream", rows: np.ndarray) -> None:
        import pyarrow.parquet as pq

        final = st.folder / PART_PATTERN.format(st.parts)
        tmp = final.with_name(f".tmp-{os.getpid()}-{final.name}")
        pq.write_table(self._rows(st.schema, "full", 0, len(rows), rows), tmp, **PART_OPTIONS)
        os.replace(tmp, final)
        st.parts += 1
        self._written.append(final)

    def _read_back(self, name: str) -> np.ndarray:
        """Column group ``name`` of the flushed rows, (offset, width) float64, read from the
        parts (that column only; the files stay open). The last columns read are kept while
        they take at most :data:`READ_CACHE_BYTES` together (the analyses and the recording
        read ``t`` and ``mode`` again and again)."""
        cache = self._cache
        key = (name, self.offset)
        if key in cache:
            cache.move_to_end(key)
            return cache[key]
        width = self.slices[name].stop - self.slices[name].start
        out = np.empty((self.offset, width))
        at = 0
        for part in self._open_parts():
            values = _values(part.read(columns=[name]).column(0), width)
            out[at: at + len(values)] = values
            at += len(values)
        out.flags.writeable = False  # kept for the next reader: nobody writes into it
        cache[key] = out
        used = sum(v.nbytes for v in cache.values())
        while used > READ_CACHE_BYTES and len(cache) > 1:
            used -= cache.popitem(last=False)[1].nbytes
        return out

    def chunks(self, names: list[str] | None = None):
        """The rows as consecutive in-memory logs: each part read back (every column in float64;
        a last short part, the run's tail, with the part before it), then the rows held; each
        with this log's ``meta`` and no events; ``names``: only those columns are read back (the
        others are NaN in the parts' chunks). A log that never
        flushed is one chunk, itself. For what goes through a run a group at a time (the
        recording)."""
        if not self._written:
            yield self
            return
        import pyarrow as pa

        names = list(self.slices) if names is None else [n for n in self.slices if n in names]
        files = self._open_parts()
        last = len(files) - 1  # a short last part (the run's tail) goes with the one before
        merge = last > 0 and files[last].metadata.num_rows < files[0].metadata.num_rows // 2
        for k, f in enumerate(files):
            if merge and k == last:
                continue
            both = [f, files[last]] if merge and k == last - 1 else [f]
            rows = sum(x.metadata.num_rows for x in both)
            part = RunLog(self.groups, capacity=max(rows, 1), meta=self.meta)
            for at in range(0, len(names), 32):  # 32 columns at a time: little beyond the rows
                start = 0
                for x in both:
                    table = x.read(columns=names[at: at + 32])
                    for name, col in zip(table.column_names, table.columns):
                        s = self.slices[name]
                        part.data[start: start + table.num_rows, s] = _values(col, s.stop - s.start)
                    start += table.num_rows
                    del table
            part.n = part.filled = rows
            pa.default_memory_pool().release_unused()
            yield part
        if self.n:
            held = RunLog(self.groups, capacity=self.n, meta=self.meta)
            held.data[: self.n] = self.data[: self.n]
            held.n = held.filled = self.n
            yield held

    def retire_parts(self, folder: str | Path) -> None:
        """The complete file is in place: the streamed ``folder`` goes. Its parts still hold
        the rows this log dropped: they are opened first, and an open file stays readable
        after its name is removed (the disk space is freed when the log is dropped). With more
        parts than :data:`MAX_OPEN_PARTS`, the folder is renamed to a hidden temporary name
        beside it instead (``.tmp-<pid>-...``, what a run folder's rules ignore), removed when
        the log is dropped or the process exits."""
        import shutil

        import resource

        folder = Path(folder)
        if len(self._written) <= min(MAX_OPEN_PARTS, resource.getrlimit(resource.RLIMIT_NOFILE)[0] // 2):
            self._open_parts()
            shutil.rmtree(folder, ignore_errors=True)
            return
        import weakref

        hidden = folder.with_name(f".tmp-{os.getpid()}-{id(self):x}-{folder.name}")
        os.replace(folder, hidden)
        self._written = [hidden / p.name for p in self._written]
        self._files = []
        weakref.finalize(self, shutil.rmtree, str(hidden), True)

    def _open_parts(self) -> list:
        """The parts, opened (pyarrow.parquet.ParquetFile, kept open)."""
        import pyarrow.parquet as pq

        while len(self._files) < len(self._written):
            self._files.append(pq.ParquetFile(self._written[len(self._files)]))
        return self._files

    @classmethod
    def load(cls, path: str | Path) -> "RunLog":
        """A log saved by :meth:`save`, or the folder :meth:`stream_to` filled (its complete
        row groups in order; a killed run's temporary file is left out). Columns stored in
        float32 come back as float64, an older name under today's (:data:`RENAMED`); ``level`` says what the file held (:data:`LOG_LEVELS`,
        None for a file written before the levels)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = Path(path)
        if path.is_dir():
            parts = sorted(path.glob(PART_PATTERN.replace("{:06d}", "*")))
            tables = [pq.read_table(p) for p in parts]
            table = pa.concat_tables(tables) if tables else pa.table({})
            schema_md = tables[-1].schema.metadata if tables else {}
        else:
            table = pq.read_table(path)
            schema_md = table.schema.metadata
        groups: dict[str, int] = {}
        blocks = []
        for name in table.column_names:
            col = table.column(name)
            width = getattr(col.type, "list_size", 1)
            block = _values(col, width)
            groups[RENAMED.get(name, name)] = width
            blocks.append(block)
        md = schema_md or {}
        log = cls(groups, capacity=max(table.num_rows, 1), meta=json.loads(md.get(b"vmdsl.meta", b"{}")),
                  events=json.loads(md.get(b"vmdsl.events", b"[]")))
        log.level = md[b"vmdsl.log_level"].decode() if b"vmdsl.log_level" in md else None
        if blocks:
            log.data[: table.num_rows] = np.hstack(blocks)
        log.n = table.num_rows
        log.filled = log.n
        return log


def _values(col, width: int) -> np.ndarray:
    """An Arrow column of a run log file (plain, or fixed-size lists of ``width``) as a
    (rows, width) float64 array."""
    col = col.combine_chunks() if hasattr(col, "combine_chunks") else col
    if width > 1:  # the list's values, sliced as the column is (flatten() would import pyarrow.compute: ~50 ms)
        start = col.offset * width
        col = np.asarray(col.values)[start: start + len(col) * width]
    return np.asarray(col, dtype=np.float64).reshape(-1, width)


#: How every run log file is written: zstd, floats split by byte significance (smooth signals
#: then compress), no dictionaries (float columns rarely repeat).
WRITE_OPTIONS = {"compression": "zstd", "use_dictionary": False, "use_byte_stream_split": True}
#: The parts streamed while running: the same, at zstd's fastest level (they are read back
#: once and removed when the final file is in place).
PART_OPTIONS = {**WRITE_OPTIONS, "compression_level": 1}


@dataclass
class _Stream:
    """Where :meth:`RunLog.flush` writes: the folder, rows per group, the schema (every column
    in float64), the files written."""

    folder: Path
    rows: int
    schema: object
    parts: int


@dataclass
class _Final:
    """The complete file written while running: its path, level, schema and open writer."""

    path: Path
    level: str
    schema: object
    writer: object


def to_json(value):
    """``json.dumps(default=...)`` for run data: numpy arrays and scalars, paths."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} in a run log")
