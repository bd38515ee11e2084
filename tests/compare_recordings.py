"""Compare two rerun recordings entity by entity: what a change to the recorder changed.

    python tests/compare_recordings.py BEFORE.rrd AFTER.rrd [--atol 1e-5]
    python tests/compare_recordings.py --fingerprint OUT.json [--note TEXT] RECORDING.rrd

Reads both files with rerun's chunk reader and prints, per entity path, what differs: the
entity itself (in one file only), static or not, the components, the timelines, the number of
temporal rows, and the values (numbers to ``--atol``, relative to the column's largest
magnitude; quaternions up to sign, since q and -q are one rotation; text exactly, with the
first differing line). Exits 0 when nothing differs, 1 otherwise. ``/__properties`` (the
recording's start time) is left out.

A recording's fingerprint (:func:`fingerprint`, ``--fingerprint``) is a small JSON of the same
per entity (components, timelines, rows) with each component's values summarised (count, sum,
sum of magnitudes, min, max; a digest of text): tests/fixtures/record keeps the one of the
synthetic rock chop as written before the recorder was split, and test_record compares
today's with it (:func:`compare_fingerprints`).
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import json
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


def summarise(component: str, rows: list) -> dict:
    """One component's values over ``rows`` (arrow cells): numbers as count, sum, sum of
    magnitudes, min and max (quaternions with w >= 0 first: q and -q are one rotation); text as
    its count and a SHA-1 of the lines."""
    values = [flat_values(r) for r in rows]
    if any(isinstance(v, list) for v in values):
        text = "\n".join(str(x) for v in values for x in v)
        return {"count": text.count("\n") + 1 if text else 0,
                "sha1": hashlib.sha1(text.encode()).hexdigest()}
    flat = np.concatenate([np.ravel(v) for v in values]) if values else np.zeros(0)
    if component.endswith("quaternion") and flat.size % 4 == 0:
        quats = flat.reshape(-1, 4)
        flat = (quats * np.where(quats[:, 3:] < 0, -1.0, 1.0)).ravel()
    finite = flat[np.isfinite(flat)]
    return {"count": int(flat.size), "nan": int(flat.size - finite.size),
            "sum": float(finite.sum()), "abs": float(np.abs(finite).sum()),
            "min": float(finite.min()) if finite.size else None,
            "max": float(finite.max()) if finite.size else None}


def fingerprint(entities: dict[str, EntityData]) -> dict:
    """entity -> its components, timelines, row count, row times (count, sum [ns]) and each
    component's :func:`summarise`."""
    return {entity: {
        "static": {k: summarise(k, [v]) for k, v in sorted(e.static.items())},
        "temporal": {k: summarise(k, v) for k, v in sorted(e.temporal.items())},
        "timelines": sorted(e.timelines), "rows": e.rows, "time_sum": int(sum(e.times)),
    } for entity, e in sorted(entities.items())}


def compare_fingerprints(a: dict, b: dict, rtol: float = 1e-6) -> list[str]:
    """One line per difference of fingerprints ``a`` and ``b`` (numbers to ``rtol`` of the
    component's sum of magnitudes)."""
    out = [f"{e}: only in the first" for e in sorted(set(a) - set(b))]
    out += [f"{e}: only in the second" for e in sorted(set(b) - set(a))]
    for entity in sorted(set(a) & set(b)):
        ea, eb = a[entity], b[entity]
        for key in ("timelines", "rows", "time_sum"):
            if ea[key] != eb[key]:
                out.append(f"{entity} {key}: {ea[key]} vs {eb[key]}")
        for part in ("static", "temporal"):
            if set(ea[part]) != set(eb[part]):
                out.append(f"{entity} {part}: {sorted(ea[part])} vs {sorted(eb[part])}")
            for name in sorted(set(ea[part]) & set(eb[part])):
                why = _summary_difference(ea[part][name], eb[part][name], rtol)
                if why:
                    out.append(f"{entity} {part} {name}: {why}")
    return out


def _summary_difference(a: dict, b: dict, rtol: float) -> str | None:
    if set(a) != set(b):
        return f"{sorted(a)} vs {sorted(b)}"
    scale = max(1.0, abs(a.get("abs") or 0.0))
    for key in a:
        va, vb = a[key], b[key]
        if isinstance(va, float) and isinstance(vb, float):
            if abs(va - vb) > rtol * scale:
                return f"{key} {va!r} vs {vb!r}"
        elif va != vb:
            return f"{key} {va!r} vs {vb!r}"
    return None


def write_fingerprint(path: Path, entities: dict, note: str) -> None:
    """The fixture test_record reads: ``note`` (what wrote the recording), the versions of
    rerun-sdk and franky-sim (the robot's meshes) and ``entities``, one entity a line."""
    from importlib.metadata import version

    versions = {name: version(name) for name in ("franky-sim", "rerun-sdk")}
    lines = [f"  {json.dumps(k)}: {json.dumps(v, sort_keys=True)}" for k, v in sorted(entities.items())]
    path.write_text("{\n" + f' "written_by": {json.dumps(note)},\n "versions": {json.dumps(versions)},\n'
                    + ' "entities": {\n' + ",\n".join(lines) + "\n }\n}\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path, nargs="?")
    parser.add_argument("--atol", type=float, default=1e-5,
                        help="largest difference of numbers relative to the column's scale")
    parser.add_argument("--fingerprint", type=Path, metavar="OUT",
                        help="write the fingerprint of the one recording given to OUT")
    parser.add_argument("--note", default="", help="with --fingerprint: what wrote the recording")
    args = parser.parse_args(argv)
    if args.fingerprint:
        write_fingerprint(args.fingerprint, fingerprint(read_entities(args.before)), args.note)
        return 0
    if args.after is None:
        parser.error("give two recordings to compare (or --fingerprint OUT and one)")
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
