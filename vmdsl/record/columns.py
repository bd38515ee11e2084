"""Arrow columns for ``rerun.send_columns``, built straight from numpy.

rerun's archetype ``.columns()`` conversion costs 0.2-0.6 ms a call; these helpers build the
Arrow list arrays a component column is made of (one list per row) directly, reading each
component's descriptor and Arrow type once from rerun (:func:`component_spec`). A column of
``n`` rows: :func:`fixed_column` (one fixed-size vector a row, e.g. positions),
:func:`scalar_column` (k numbers a row), :func:`text_column` (one string a row; the same
on every row: :func:`repeated_text_column`), :func:`segment_column` (one
2-point line strip a row), :func:`ragged_column` (a varying number of vectors a row),
:func:`strip_column` (one line strip a row); :func:`static_columns` makes the single row of
a static chunk. Index columns: :func:`sim_times`, :func:`cycle_numbers`; which rows a rate
keeps: :func:`decimation_indices`.
"""

from __future__ import annotations

import functools
from typing import Any, Sequence

import numpy as np
import pyarrow as pa


class RecordError(Exception):
    """The recording cannot be written; the message says why."""


class Column:
    """A prebuilt component column: what ``rr.send_columns`` needs, without conversions."""

    __slots__ = ("descriptor", "array")

    def __init__(self, descriptor, array: pa.Array) -> None:
        self.descriptor = descriptor
        self.array = array

    def component_descriptor(self):
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


class Times:
    """A prebuilt index column (``sim_time`` durations or ``cycle`` sequence numbers)."""

    __slots__ = ("name", "array")

    def __init__(self, name: str, array: pa.Array) -> None:
        self.name = name
        self.array = array

    def timeline_name(self) -> str:
        return self.name

    def as_arrow_array(self) -> pa.Array:
        return self.array


def sim_times(t: np.ndarray) -> Times:
    """``sim_time`` index column from times [s]."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return Times("sim_time", pa.array(ns.astype("timedelta64[ns]"), pa.duration("ns")))


def cycle_numbers(k: np.ndarray) -> Times:
    """``cycle`` index column from cycle (or crossing) numbers."""
    return Times("cycle", pa.array(np.asarray(k, dtype=np.int64), pa.int64()))


_SPECS: dict[tuple[str, str], tuple[Any, pa.DataType]] = {}

_SAMPLES: dict[str, dict[str, Any]] = {
    "Points3D": dict(positions=np.zeros((1, 3)), colors=[(0, 0, 0, 255)], radii=[0.1],
                     labels=["a"], show_labels=[False]),
    "LineStrips3D": dict(strips=[np.zeros((2, 3))], colors=[(0, 0, 0, 255)], radii=[0.1],
                         labels=["a"], show_labels=[False]),
    "Arrows3D": dict(origins=np.zeros((1, 3)), vectors=np.ones((1, 3)), colors=[(0, 0, 0, 255)],
                     radii=[0.1]),
    "Scalars": dict(scalars=np.zeros((1, 1))),
    "SeriesLines": dict(names=["a"], interpolation_mode=["StepAfter"]),
    "SeriesPoints": dict(names=["a"], markers=["Circle"], marker_sizes=[1.0]),
    "TextLog": dict(text=["a"], level=["INFO"]),
    "StateChange": dict(state=["a"]),
    "Points2D": dict(positions=np.zeros((1, 2)), colors=[(0, 0, 0, 255)], radii=[0.1]),
    "Transform3D": dict(translation=np.zeros((1, 3)), quaternion=[(0, 0, 0, 1)],
                        parent_frame=["a"], child_frame=["b"]),
    "CoordinateFrame": dict(frame=["a"]),
    "Mesh3D": dict(vertex_positions=np.zeros((1, 3)), vertex_normals=np.zeros((1, 3)),
                   triangle_indices=np.zeros((1, 3), dtype=np.uint32),
                   albedo_factor=[(0, 0, 0, 255)]),
}
"""One sample value per component the recorder sends, to read descriptors and types."""


def component_spec(archetype: str, component: str):
    """(descriptor, list type) of ``archetype``'s ``component``, read once from rerun."""
    key = (archetype, component)
    if key not in _SPECS:
        import rerun as rr

        cls = getattr(rr, archetype)
        sample = _SAMPLES[archetype]
        if archetype == "Mesh3D":
            batches = [c.partition([1]) for c in cls(**{k: v for k, v in sample.items()})
                       .as_component_batches()]
        else:
            batches = list(cls.columns(**sample))
        for col in batches:
            desc = col.component_descriptor()
            _SPECS[(archetype, desc.component.split(":")[-1])] = (desc, col.as_arrow_array().type)
    return _SPECS[key]


@functools.cache
def numpy_dtype(arrow_type: pa.DataType) -> np.dtype:
    """The numpy dtype of a primitive arrow type (float32, uint32, ...), without pandas."""
    return pa.array([], type=arrow_type).to_numpy().dtype


def static_columns(archetype: str, **fields) -> list[Column]:
    """One row of ``archetype`` components: lists of primitive values (strings, packed
    colours, radii, enum numbers) or (k, d) arrays for fixed-size vectors."""
    cols = []
    for name, values in fields.items():
        desc, typ = component_spec(archetype, name)
        item = typ.value_type
        if pa.types.is_fixed_size_list(item):
            arr = np.ascontiguousarray(values, dtype=numpy_dtype(item.value_type))
            k = arr.shape[0]
            inner = pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), type=item)
        else:  # a few values: one Arrow conversion (2-3x faster than building the offsets)
            values = values.tolist() if isinstance(values, np.ndarray) else list(values)
            cols.append(Column(desc, pa.array([values], type=typ)))
            continue
        cols.append(Column(desc, pa.ListArray.from_arrays(
            pa.array([0, k], pa.int32()), inner, type=typ)))
    return cols


_OFFSETS: dict[tuple[int, int], pa.Array] = {}


def _offsets(n_rows: int, per_row: int = 1) -> pa.Array:
    """List offsets for ``n_rows`` rows of ``per_row`` items (cached: batches repeat sizes)."""
    key = (n_rows, per_row)
    arr = _OFFSETS.get(key)
    if arr is None:
        arr = pa.array(np.arange(n_rows + 1, dtype=np.int32) * per_row, pa.int32())
        if len(_OFFSETS) < 256:
            _OFFSETS[key] = arr
    return arr


def fixed_column(archetype: str, component: str, values: np.ndarray) -> Column:
    """One fixed-size vector per row: ``values`` (n, k), e.g. Points3D positions."""
    desc, typ = component_spec(archetype, component)
    fsl = typ.value_type
    values = np.ascontiguousarray(values, dtype=numpy_dtype(fsl.value_type))
    n = values.shape[0]
    inner = pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), type=fsl)
    return Column(desc, pa.ListArray.from_arrays(_offsets(n), inner, type=typ))


def scalar_column(archetype: str, component: str, values: np.ndarray) -> Column:
    """``values`` (n,) or (n, k): k primitive values per row (Scalars, colours, radii)."""
    desc, typ = component_spec(archetype, component)
    values = np.asarray(values)
    n = values.shape[0]
    per = 1 if values.ndim == 1 else values.shape[1]
    dtype = numpy_dtype(typ.value_type)
    flat = pa.array(np.ascontiguousarray(values).reshape(-1).astype(dtype))
    return Column(desc, pa.ListArray.from_arrays(_offsets(n, per), flat, type=typ))


def text_column(archetype: str, component: str, values: Sequence[str]) -> Column:
    """One string per row."""
    desc, typ = component_spec(archetype, component)
    flat = pa.array(list(values), pa.string())
    return Column(desc, pa.ListArray.from_arrays(_offsets(len(values)), flat, type=typ))


def repeated_text_column(archetype: str, component: str, value: str, rows: int) -> Column:
    """The string ``value`` on each of ``rows`` rows (built from numpy, without a Python list)."""
    desc, typ = component_spec(archetype, component)
    raw = value.encode()
    offsets = pa.py_buffer((np.arange(rows + 1, dtype=np.int32) * len(raw)).tobytes())
    flat = pa.StringArray.from_buffers(rows, offsets, pa.py_buffer(raw * rows))
    return Column(desc, pa.ListArray.from_arrays(_offsets(rows), flat, type=typ))


def segment_column(a: np.ndarray, b: np.ndarray) -> Column:
    """One 2-point line strip per row, from ``a`` (n, 3) to ``b`` (n, 3)."""
    desc, typ = component_spec("LineStrips3D", "strips")
    strip_type = typ.value_type
    n = a.shape[0]
    pts = np.empty((n, 2, 3), dtype=np.float32)
    pts[:, 0] = a
    pts[:, 1] = b
    inner = pa.FixedSizeListArray.from_arrays(pa.array(pts.reshape(-1)), type=strip_type.value_type)
    strips = pa.ListArray.from_arrays(_offsets(n, 2), inner, type=strip_type)
    return Column(desc, pa.ListArray.from_arrays(_offsets(n), strips, type=typ))


def ragged_column(archetype: str, component: str, values: np.ndarray, counts: np.ndarray) -> Column:
    """``counts[i]`` fixed-size vectors in row i (0 clears the entity there), taken in order
    from ``values`` (sum(counts), k), e.g. Points3D positions present only on some rows."""
    desc, typ = component_spec(archetype, component)
    fsl = typ.value_type
    values = np.ascontiguousarray(values, dtype=numpy_dtype(fsl.value_type)).reshape(-1)
    inner = pa.FixedSizeListArray.from_arrays(pa.array(values), type=fsl)
    offsets = pa.array(np.concatenate([[0], np.cumsum(counts)]).astype(np.int32), pa.int32())
    return Column(desc, pa.ListArray.from_arrays(offsets, inner, type=typ))


def strip_column(points: np.ndarray, counts: np.ndarray) -> Column:
    """One line strip per row through ``counts[i]`` points, taken in order from ``points``
    (sum(counts), 3); a row with fewer than two points has none (its points are skipped)."""
    desc, typ = component_spec("LineStrips3D", "strips")
    strip_type = typ.value_type
    counts = np.asarray(counts, dtype=np.int64)
    drawn = counts >= 2
    keep = np.repeat(drawn, counts)  # the points of the rows drawn
    flat = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 3)[keep]).reshape(-1)
    inner = pa.FixedSizeListArray.from_arrays(pa.array(flat), type=strip_type.value_type)
    point_offsets = np.concatenate([[0], np.cumsum(counts[drawn])]).astype(np.int32)
    lines = pa.ListArray.from_arrays(pa.array(point_offsets, pa.int32()), inner, type=strip_type)
    row_offsets = np.concatenate([[0], np.cumsum(drawn)]).astype(np.int32)
    return Column(desc, pa.ListArray.from_arrays(pa.array(row_offsets, pa.int32()), lines, type=typ))


def pack_rgba(rgba: np.ndarray) -> np.ndarray:
    """(n, 4) uint8-range colours -> rerun's packed uint32 0xRRGGBBAA."""
    c = np.asarray(rgba).astype(np.uint32)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3]


def rotation_quaternions(rot: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) in rerun's order (x, y, z,
    w). The matrix gives every product 4 q_i q_j; the row of the largest q_i^2 is q times
    4 q_i, which is accurate for every rotation (Shepperd's method)."""
    m = np.asarray(rot, dtype=float)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    outer = np.empty(m.shape[:-2] + (4, 4))
    for i in range(3):
        outer[..., i, i] = 1 + 2 * m[..., i, i] - trace
    outer[..., 3, 3] = 1 + trace
    for i, j in ((0, 1), (0, 2), (1, 2)):
        outer[..., i, j] = outer[..., j, i] = m[..., i, j] + m[..., j, i]
    for i, (j, k) in enumerate(((2, 1), (0, 2), (1, 0))):
        outer[..., i, 3] = outer[..., 3, i] = m[..., j, k] - m[..., k, j]
    diagonal = np.diagonal(outer, axis1=-2, axis2=-1)
    row = np.take_along_axis(outer, np.argmax(diagonal, axis=-1)[..., None, None], axis=-2)[..., 0, :]
    return row / np.linalg.norm(row, axis=-1, keepdims=True)


def decimation_indices(t: np.ndarray, rate: float | None, origin: float | None = None) -> np.ndarray:
    """Indices of the first sample in each ``1/rate`` [s] bucket of ``t`` (all indices when
    ``rate`` is None or 0), the buckets counted from ``origin`` [s] (None: ``t[0]``; a run's
    later rows give the run's first time). With 20,000 ticks at 1 kHz, ``rate=100`` keeps
    2,000 rows."""
    t = np.asarray(t, dtype=float)
    n = t.shape[0]
    if n == 0 or not rate:
        return np.arange(n)
    if rate < 0:
        raise RecordError(f"a sample rate must be positive, got {rate} [Hz]")
    bucket = np.floor((t - (t[0] if origin is None else origin)) * rate + 1e-9).astype(np.int64)
    keep = np.ones(n, dtype=bool)
    keep[1:] = bucket[1:] != bucket[:-1]
    return np.flatnonzero(keep)
