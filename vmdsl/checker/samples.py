"""Checks of ``samples`` declarations: a CSV table of values over time, for replaying a recorded
trajectory (``samples traj = "recorded.csv"``, then ``world(traj.x, traj.y, traj.z)``).

The file: a header row naming the columns with their units in brackets, the first column the
time, then one row of numbers per sample, times strictly increasing::

    t [s], x [m], y [m], z [m]
    0.0,   0.45,  0.30,  0.25
    0.1,   0.46,  0.31,  0.25

A column is read between the samples linearly; before the first and after the last sample it
holds the first and the last value.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import stat
from pathlib import Path
from typing import TYPE_CHECKING

from .. import ir
from .. import nodes as n
from ..loader import MAX_BYTES
from ..units import NONE, TIME, UnitError, format_dim, parse_unit

if TYPE_CHECKING:
    from .core import Checker
    from .scope import Sym

HEADER_CELL = re.compile(r"\s*([A-Za-z][A-Za-z0-9_]*)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")
FORMAT_HINT = "a header 't [s], x [m], ...' then one row of numbers per sample, times increasing"


class SamplesError(ValueError):
    """Why a samples file cannot be used; the message names the line."""


def check_samples(ck: "Checker", sym: "Sym"):
    """``samples traj = "recorded.csv"``: read and check the file. Emits: E608."""
    node: n.SamplesDecl = sym.node
    source = node.span.source
    base = source.path.parent if source.path is not None else Path.cwd()
    path = (base / node.path) if not Path(node.path).is_absolute() else Path(node.path)
    try:
        times, columns, dims = read_samples(path)
    except SamplesError as exc:
        ck.error("E608", f"samples '{node.name}': {exc}", node.path_span, hint=FORMAT_HINT)
        return None
    table = ir.SamplesDef(sym.name, node.path, times, columns, dims, node.span)
    ck.record(sym.scope, ck.mech.samples, sym.name, table)
    return table


def read_samples(path: Path) -> tuple[tuple[float, ...], dict[str, tuple[float, ...]], dict[str, object]]:
    """(times [s], values by column [SI], dimensions by column) of a samples file, or
    :class:`SamplesError`."""
    text = _read(path)
    rows = [row for row in csv.reader(io.StringIO(text)) if any(cell.strip() for cell in row)]
    if len(rows) < 2:
        raise SamplesError(f"{path.name} needs a header row and at least one row of samples")
    names, factors, dims = _header(rows[0], path.name)
    values: list[list[float]] = [[] for _ in names]
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(names):
            raise SamplesError(f"{path.name}:{number}: {len(row)} values, the header names {len(names)} columns")
        for k, cell in enumerate(row):
            try:
                v = float(cell) * factors[k]
            except ValueError:
                raise SamplesError(f"{path.name}:{number}: '{cell.strip()}' is not a number") from None
            if not math.isfinite(v):
                raise SamplesError(f"{path.name}:{number}: '{cell.strip()}' is not finite")
            values[k].append(v)
    times = values[0]
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            raise SamplesError(f"{path.name}:{i + 2}: the time {times[i]:g} s does not increase "
                               f"(the row before is at {times[i - 1]:g} s)")
    columns = {name: tuple(v) for name, v in zip(names[1:], values[1:])}
    return tuple(times), columns, dict(zip(names[1:], dims[1:]))


def _read(path: Path) -> str:
    try:
        info = os.stat(path)
    except OSError as exc:
        raise SamplesError(f"cannot read '{path}': {exc.strerror or exc}") from None
    if not stat.S_ISREG(info.st_mode):
        raise SamplesError(f"'{path}' is not a regular file")
    if info.st_size > MAX_BYTES:
        raise SamplesError(f"'{path}' is {info.st_size:,} bytes; the limit is {MAX_BYTES:,}")
    try:
        return path.read_bytes()[:MAX_BYTES + 1].decode("utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise SamplesError(f"cannot read '{path}' as UTF-8 text: {exc}") from None


def _header(cells: list[str], name: str):
    names, factors, dims = [], [], []
    for k, cell in enumerate(cells):
        m = HEADER_CELL.fullmatch(cell)
        if m is None:
            raise SamplesError(f"{name}:1: the header cell '{cell.strip()}' is not 'name [unit]'")
        column, unit = m.group(1), m.group(2)
        try:
            factor, dim = parse_unit(unit) if unit else (1.0, NONE)
        except UnitError:
            raise SamplesError(f"{name}:1: unknown unit '{unit}' of column '{column}'") from None
        if column in names:
            raise SamplesError(f"{name}:1: two columns are called '{column}'")
        names.append(column)
        factors.append(factor)
        dims.append(dim)
    if len(names) < 2:
        raise SamplesError(f"{name}:1: the header needs the time and at least one column")
    if dims[0] != TIME:
        raise SamplesError(f"{name}:1: the first column is the time, in [s]; '{names[0]}' is in "
                           f"[{format_dim(dims[0])}]")
    return names, factors, dims
