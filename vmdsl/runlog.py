"""A run's time series, buffered in memory and saved as one columnar (Parquet) file.

Columns are *groups*: a name and a width (``q`` has one value per joint, ``t`` has one).
Storage is one preallocated float64 matrix, so a control tick writes a row with a few slice
assignments and never allocates. Names follow one convention, shared by the simulator, the
hardware loop and the recorder:

- ``t`` [s], ``q`` [rad], ``dq`` [rad/s], ``tau`` [N*m] (commanded, after clipping),
  ``wrench`` [N, N*m] (wrist sensor, world axes: fx fy fz tx ty tz), ``mode`` (index),
- ``point/<name>`` [m] world position of a mechanism point,
- ``element/<name>/<quantity>`` for quantity in extension, rate, force, power, energy,
- ``energy/<name>`` [J] totals (``energy/stored``, ``energy/virtual_kinetic``, ...).

Events (switches, faults) are a list of dicts kept beside the matrix and saved in the file's
metadata, as is ``meta`` (free-form run description).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: The run log lives in memory until the run ends: at most this many bytes [B]. Saving it
#: needs about twice as much again (Arrow's copy), so a run at the limit peaks near 3.5 GB.
#: rock_chop.vm logs 225 values per tick, 1.8 MB per simulated second at 1 kHz: ~600 s.
MAX_LOG_BYTES = 1.2e9


def check_log_size(duration: float, rate: float, width: int, option: str = "duration") -> int:
    """The rows of a run of ``duration`` [s] at ``rate`` [Hz] with ``width`` values per row;
    raises :class:`vmdsl.exitcodes.UserError` for a negative or non-finite duration and when the
    log would exceed :data:`MAX_LOG_BYTES`."""
    from .exitcodes import UserError

    if not (isinstance(duration, (int, float)) and 0 <= duration < float("inf")):
        raise UserError(f"{option} {duration!r} is not a finite time >= 0 [s]",
                        "give seconds or a time with a unit, e.g. 20s, 500ms, 2min")
    per_second = 8.0 * width * rate  # [B/s]
    longest = MAX_LOG_BYTES / per_second
    if not duration <= longest:
        raise UserError(
            f"{option} {duration:g} s needs {duration * per_second / 1e9:.3g} GB of memory for the "
            f"run log ({width} values per tick at {rate:g} Hz, {per_second / 1e6:.2f} MB per second); "
            f"the limit is {MAX_LOG_BYTES / 1e9:g} GB, at most {longest:.0f} s for this mechanism",
            f"split a longer experiment into runs of at most {longest:.0f} s")
    return int(round(duration * rate)) + 1


@dataclass
class RunLog:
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
        self.n = 0

    def new_row(self) -> np.ndarray:
        """The next row (a view to fill in place), growing the buffer when full."""
        if self.n == self.data.shape[0]:
            grown = np.full((2 * self.data.shape[0], self.width), np.nan)
            grown[: self.n] = self.data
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
        return self.n

    def __getitem__(self, name: str) -> np.ndarray:
        """The column group as an (n,) or (n, width) view."""
        s = self.slices[name]
        block = self.data[: self.n, s]
        return block[:, 0] if s.stop - s.start == 1 else block

    def __contains__(self, name: str) -> bool:
        return name in self.slices

    def names(self, prefix: str = "") -> list[str]:
        return [g for g in self.groups if g.startswith(prefix)]

    def save(self, path: str | Path) -> Path:
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = Path(path)
        arrays, names = [], []
        for name, s in self.slices.items():
            block = np.ascontiguousarray(self.data[: self.n, s])
            width = s.stop - s.start
            if width == 1:
                arrays.append(pa.array(block[:, 0]))
            else:
                flat = pa.array(block.reshape(-1))
                arrays.append(pa.FixedSizeListArray.from_arrays(flat, width))
            names.append(name)
        table = pa.Table.from_arrays(arrays, names=names)
        table = table.replace_schema_metadata(
            {
                "vmdsl.meta": json.dumps(self.meta, default=to_json),
                "vmdsl.events": json.dumps(self.events, default=to_json),
            }
        )
        pq.write_table(table, path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "RunLog":
        import pyarrow.parquet as pq

        table = pq.read_table(path)
        groups: dict[str, int] = {}
        blocks = []
        for name in table.column_names:
            col = table.column(name).combine_chunks()
            if hasattr(col.type, "list_size"):
                width = col.type.list_size
                block = np.asarray(col.flatten()).reshape(-1, width)
            else:
                width = 1
                block = np.asarray(col).reshape(-1, 1)
            groups[name] = width
            blocks.append(block)
        md = table.schema.metadata or {}
        log = cls(
            groups,
            capacity=max(table.num_rows, 1),
            meta=json.loads(md.get(b"vmdsl.meta", b"{}")),
            events=json.loads(md.get(b"vmdsl.events", b"[]")),
        )
        if blocks:
            log.data[: table.num_rows] = np.hstack(blocks)
        log.n = table.num_rows
        return log


def to_json(value):
    """``json.dumps(default=...)`` for run data: numpy arrays and scalars, paths."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} in a run log")
