"""What makes a run periodic, from its log alone: the cut -> raise switches of its ``mode``
column and their rate (the paper's f_cut), and the crossings of a Poincare section.

One implementation for every reader of a run: the cutting metrics
(:mod:`vmdsl.sim.metrics`, which re-exports these names), the recording
(:mod:`vmdsl.record`), the summary and the plots. Light on purpose (numpy only), so that a
recording written outside a simulation does not import the simulator.

- The switches: a row in the cutting mode followed by one in the raising mode (any other
  mode, or none, when the raising mode is not given); f_cut = (N_switch - 1) / T.
- The section q_j = qbar, dq_j > 0 (the paper's Sigma = {q1 = qbar, dq1 > 0}): upward
  crossings, the state interpolated linearly between the two rows around each; its level by
  default the coordinate's mean over the second half of the run (:func:`section_level`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def cut_switches(mode, cut_mode: int, raise_mode: int | None = None) -> np.ndarray:
    """The rows where a cut -> raise switch lands (the first raising row of each), from the
    ``mode`` column: a row in ``cut_mode`` followed by one in ``raise_mode`` (None: in any
    other mode, or none)."""
    cutting, raising = mode_rows(mode, cut_mode, raise_mode)
    return np.flatnonzero(cutting[:-1] & raising[1:]) + 1


def mode_rows(mode, cut_mode: int, raise_mode: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(cutting, raising) row masks of the ``mode`` column (raising: in ``raise_mode``, or in
    any other mode or none when it is None)."""
    mode = np.asarray(mode, dtype=float).ravel()
    cutting = np.isfinite(mode) & (np.rint(mode) == cut_mode)
    raising = ~cutting if raise_mode is None else np.isfinite(mode) & (np.rint(mode) == raise_mode)
    return cutting, raising


def true_runs(mask) -> list[tuple[int, int]]:
    """(start, stop) row ranges of the runs of True in ``mask`` (e.g. the cutting phases of
    :func:`mode_rows`' cutting rows)."""
    mask = np.asarray(mask, dtype=bool).ravel()
    if not len(mask):
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[False], mask, [False]]).astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def switch_rate(n_switch: int, duration: float) -> float:
    """The paper's f_cut = (N_switch - 1) / T [Hz] for ``n_switch`` cut -> raise switches in
    ``duration`` [s]; 0 with no switch or no duration."""
    return (n_switch - 1) / duration if n_switch >= 1 and duration > 0 else 0.0


def cut_mode_indices(mode_names, cut: str | None = None) -> tuple[int, int | None] | None:
    """(cutting, raising) mode indices of a mechanism with modes ``mode_names``: the mode
    ``cut`` (default ``cut`` if there is one) and the first other mode (None if there is
    none); None without a cutting mode."""
    names = list(mode_names)
    cut = cut or ("cut" if "cut" in names else None)
    if cut not in names:
        return None
    return names.index(cut), next((i for i, m in enumerate(names) if m != cut), None)


@dataclass
class Crossings:
    """Upward crossings of a Poincare section q_j = qbar: ``times`` [s] (linear
    interpolation), ``index`` k (the crossing lies between rows k and k+1), ``fraction`` in
    (0, 1], and the interpolated ``q`` (n, nq) [rad] and ``dq`` (n, nq) [rad/s] (None if no
    velocities were given); ``joint`` and ``qbar`` [rad] name the section."""

    times: np.ndarray
    index: np.ndarray
    fraction: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None
    joint: int = 0  # the section: joint index and level qbar [rad]
    qbar: float = math.nan

    def __len__(self) -> int:
        return len(self.times)

    def periods(self) -> np.ndarray:
        """Return times between consecutive crossings [s]."""
        return np.diff(self.times)


def section_crossings(t, q, qbar: float, *, joint: int = 0, dq=None) -> Crossings:
    """Times where joint ``joint`` passes ``qbar`` [rad] upwards (the section
    q_1 = qbar, dq_1 > 0 of the paper), from samples ``t`` (n,) and ``q`` (n,) or (n, nq).

    A crossing is q[k] < qbar <= q[k+1]; with velocities ``dq`` it must also have an
    interpolated dq_joint > 0. The state is interpolated linearly between rows k and k+1.
    """
    t = np.asarray(t, dtype=float)
    q2 = np.asarray(q, dtype=float)
    q2 = q2[:, None] if q2.ndim == 1 else q2
    dq2 = None if dq is None else np.asarray(dq, dtype=float)
    if dq2 is not None and dq2.ndim == 1:
        dq2 = dq2[:, None]
    if q2.shape[0] != t.shape[0]:
        raise ValueError("t and q need the same number of rows")
    if not 0 <= joint < q2.shape[1]:
        raise ValueError(f"joint {joint} out of range 0..{q2.shape[1] - 1}")
    x = q2[:, joint]
    k = np.flatnonzero((x[:-1] < qbar) & (x[1:] >= qbar))
    frac = (qbar - x[k]) / (x[k + 1] - x[k])
    times = t[k] + frac * (t[k + 1] - t[k])
    qi = q2[k] + frac[:, None] * (q2[k + 1] - q2[k])
    dqi = None
    if dq2 is not None:
        dqi = dq2[k] + frac[:, None] * (dq2[k + 1] - dq2[k])
        keep = dqi[:, joint] > 0
        k, frac, times, qi, dqi = k[keep], frac[keep], times[keep], qi[keep], dqi[keep]
    return Crossings(times, k, frac, qi, dqi, joint, float(qbar))


def log_crossings(log, qbar: float, *, joint: int = 0, with_dq: bool = True) -> Crossings:
    """:func:`section_crossings` of a run log's ``t``, ``q`` and (``with_dq`` and present)
    ``dq``, reading joint ``joint``'s angle and only the rows around each crossing of the
    other columns (a long run's ``q`` and ``dq`` never whole in memory); the same numbers."""
    t = np.asarray(log["t"], dtype=float)
    x = log.column("q", joint)
    k = np.flatnonzero((x[:-1] < qbar) & (x[1:] >= qbar))
    rows = np.unique(np.concatenate([k, k + 1]))  # sorted: each crossing's k and k + 1 side by side
    q = log.take_rows("q", rows)
    dq = log.take_rows("dq", rows) if with_dq and "dq" in log else None
    sub = section_crossings(t[rows], q, qbar, joint=joint, dq=dq)
    pairs = np.searchsorted(rows, k)  # in the rows taken, crossing k starts at pairs[i]
    kept = np.isin(pairs, sub.index)
    return Crossings(sub.times, k[kept], sub.fraction, sub.q, sub.dq, sub.joint, sub.qbar)


def section_level(values) -> float | None:
    """The level of a Poincare section through a periodic coordinate: its mean over the
    second half of the samples ``values`` (n,) (a motion settled on its cycle crosses it
    upwards once a cycle); None without a finite value there."""
    x = np.asarray(values, dtype=float).ravel()
    half = x[len(x) // 2:]
    half = half[np.isfinite(half)]
    return float(half.mean()) if half.size else None
