"""Compare two rerun recordings entity by entity: what a change to the recorder changed.

    python tests/compare_recordings.py BEFORE.rrd AFTER.rrd [--atol 1e-5]

Reads both files with rerun's chunk reader and prints, per entity path, what differs: the
entity itself (in one file only), static or not, the components, the timelines, the number of
temporal rows, and the values (numbers to ``--atol``, relative to the column's largest
magnitude; quaternions up to sign, since q and -q are one rotation; text exactly, with the
first differing line). Exits 0 when nothing differs, 1 otherwise. ``/__properties`` (the
recording's start time) is left out.
"""

from __future__ import annotations

import argparse
import difflib
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

SKIPPED = ("/__properties",)


@dataclass
class EntityData:
    """One entity of a recording: its static components and its temporal columns.

    static: component -> the static row's values; temporal: component -> the values of every
    temporal row, in time order; rows: temporal row count; timelines: index names."""

    static: dict[str, object] = field(default_factory=dict)
    temporal: dict[str, list] = field(default_factory=dict)
    times: list = field(default_factory=list)
    rows: int = 0
    timelines: set[str] = field(default_factory=set)


def read_entities(path: Path) -> dict[str, EntityData]:
    """entity path -> :class:`EntityData` of the recording at ``path`` (its data store only,
    not the blueprint)."""
    from rerun.chunk import RrdReader

    out: dict[str, EntityData] = {}
    for chunk in RrdReader(path).stream():
        entity = str(chunk.entity_path)
        if entity in SKIPPED:
            continue
        info = out.setdefault(entity, EntityData())
        batch = chunk.to_record_batch()
        components = [n for n in batch.schema.names if ":" in n]
        if chunk.is_static:
            for name in components:
                info.static[name] = batch.column(name)[batch.num_rows - 1]
            continue
        timelines = [n for n in batch.schema.names if ":" not in n and n != "rerun.controls.RowId"]
        info.timelines |= set(timelines)
        info.rows += batch.num_rows
        key = "sim_time" if "sim_time" in timelines else timelines[0]
        info.times += batch.column(key).cast(pa.int64()).to_pylist()
        for name in components:
            info.temporal.setdefault(name, []).extend(batch.column(name)[i]
                                                      for i in range(batch.num_rows))
    for info in out.values():  # rows in time order (chunks may come in any order)
        order = np.argsort(info.times, kind="stable")
        info.times = [info.times[i] for i in order]
        info.temporal = {k: [v[i] for i in order] for k, v in info.temporal.items()}
    return out


def flat_values(value) -> np.ndarray | list:
    """The leaf values of one arrow cell (lists of lists of ... of numbers or strings)."""
    array = pa.array([value.as_py()]) if not isinstance(value, pa.Array) else value
    while pa.types.is_list(array.type) or pa.types.is_large_list(array.type) or \
            pa.types.is_fixed_size_list(array.type):
        array = pc.list_flatten(array)
    if pa.types.is_string(array.type) or pa.types.is_large_string(array.type):
        return array.to_pylist()
    if pa.types.is_struct(array.type) or pa.types.is_union(array.type):
        return [str(v) for v in array.to_pylist()]
    return np.asarray(array.to_numpy(zero_copy_only=False), dtype=float)


def compare_values(component: str, a_rows: list, b_rows: list, atol: float) -> str | None:
    """Why the rows of ``component`` differ, or None."""
    if len(a_rows) != len(b_rows):
        return f"{len(a_rows)} vs {len(b_rows)} rows"
    worst, worst_row = 0.0, -1
    for i, (ra, rb) in enumerate(zip(a_rows, b_rows)):
        va, vb = flat_values(ra), flat_values(rb)
        if isinstance(va, list) or isinstance(vb, list):
            if va != vb:
                return f"row {i}: {_text_diff(va, vb)}"
            continue
        if va.shape != vb.shape:
            return f"row {i}: {va.size} vs {vb.size} values"
        if not va.size:
            continue
        if not np.array_equal(np.isnan(va), np.isnan(vb)):
            return f"row {i}: NaN in one file only"
        va, vb = np.nan_to_num(va), np.nan_to_num(vb)
        scale = max(1.0, float(np.abs(va).max()))
        if component.endswith("quaternion") and va.size % 4 == 0:  # q and -q: one rotation
            diff = np.minimum(np.abs(va - vb).reshape(-1, 4).max(axis=1),
                              np.abs(va + vb).reshape(-1, 4).max(axis=1))
        else:
            diff = np.abs(va - vb)
        d = float(diff.max()) / scale
        if d > worst:
            worst, worst_row = d, i
    if worst > atol:
        return f"largest relative difference {worst:.3g} (row {worst_row})"
    return None


def _text_diff(a: list, b: list) -> str:
    lines_a = "\n".join(map(str, a)).splitlines()
    lines_b = "\n".join(map(str, b)).splitlines()
    changed = [d for d in difflib.unified_diff(lines_a, lines_b, lineterm="", n=0)
               if d[:1] in "+-" and not d.startswith(("+++", "---"))]
    return "; ".join(changed[:6]) + (" ..." if len(changed) > 6 else "")


def compare(a: dict[str, EntityData], b: dict[str, EntityData], atol: float) -> list[str]:
    """One line per difference between recordings ``a`` and ``b``."""
    out = []
    for entity in sorted(set(a) - set(b)):
        out.append(f"{entity}: only in the first file")
    for entity in sorted(set(b) - set(a)):
        out.append(f"{entity}: only in the second file")
    for entity in sorted(set(a) & set(b)):
        ea, eb = a[entity], b[entity]
        if set(ea.static) != set(eb.static):
            out.append(f"{entity}: static components {sorted(ea.static)} vs {sorted(eb.static)}")
        if set(ea.temporal) != set(eb.temporal):
            out.append(f"{entity}: temporal components {sorted(ea.temporal)} vs "
                       f"{sorted(eb.temporal)}")
        if ea.timelines != eb.timelines:
            out.append(f"{entity}: timelines {sorted(ea.timelines)} vs {sorted(eb.timelines)}")
        if ea.rows != eb.rows:
            out.append(f"{entity}: {ea.rows} vs {eb.rows} temporal rows")
        elif ea.times != eb.times:
            out.append(f"{entity}: the rows are at other times")
        for name in sorted(set(ea.static) & set(eb.static)):
            why = compare_values(name, [ea.static[name]], [eb.static[name]], atol)
            if why:
                out.append(f"{entity} static {name}: {why}")
        for name in sorted(set(ea.temporal) & set(eb.temporal)):
            why = compare_values(name, ea.temporal[name], eb.temporal[name], atol)
            if why:
                out.append(f"{entity} {name}: {why}")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--atol", type=float, default=1e-5,
                        help="largest difference of numbers relative to the column's scale")
    args = parser.parse_args(argv)
    a, b = read_entities(args.before), read_entities(args.after)
    differences = compare(a, b, args.atol)
    rows = sum(e.rows for e in a.values()), sum(e.rows for e in b.values())
    print(f"{len(a)} vs {len(b)} entities, {rows[0]} vs {rows[1]} temporal rows")
    for line in differences:
        print(line)
    print("no differences" if not differences else f"{len(differences)} differences")
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main())
