"""Where the blade touches the board, from a run log: the rocking analysis of a rock chop.

The edge is one circle arc (:mod:`vmdsl.sim.knife`); with the blade in a vertical plane (the
plane keepers hold it there) its pose in that plane follows from the two logged edge points,
``knife_tip`` and ``knife_heel`` (world [m]). The point of the edge circle lowest in the world
is where the blade meets a flat board; it touches when that point is within ``tol`` of the
board top. Its position along the blade is reported as ``s``, the spine-frame y [m] (heel at
``knife.heel``, tip at ``knife.heel + knife.length``, the edge's lowest point at
``knife.low_point[0]`` when the spine is level): s decreasing is the contact moving from the
tip towards the heel.

    track = edge_contact_track(log, scene)             # per row: s [m], gap [m]
    phases = rolling_phases(log, scene, cut_mode=0)    # per complete cutting phase
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from vmdsl.periodic import mode_rows, true_runs
from vmdsl.sim.knife import Knife

#: The edge touches the board when its lowest point is within this of the board top [m]
#: (MuJoCo's soft contact penetrates ~0.01-0.1 mm at 10-60 N; 2 mm also keeps the 1-3 ms
#: micro-hops of a landing inside one touching interval).
CONTACT_TOL = 0.002


@dataclass
class ContactTrack:
    """Per log row: ``s`` the lowest edge point's position along the blade (spine-frame y
    [m]), ``gap`` its height above the board top [m], ``touching`` gap <= tol, and ``tilt``
    the spine's angle, tip below heel positive [rad]."""

    s: np.ndarray
    gap: np.ndarray
    touching: np.ndarray
    tilt: np.ndarray


@dataclass
class RollingPhase:
    """The contact during one complete cutting phase (rows in the cutting mode, up to the
    cut -> raise switch). Lengths along the blade [m] (spine-frame y), times [s].

    s_first / s_tip / s_last: contact position at the first touching row, furthest towards
    the tip (a blade still rocking forward when the cut starts reaches it a little after the
    first touch), and at the last touching row; travel = s_tip - s_last, the roll towards
    the heel; heelward: fraction of the contact's path from s_tip on (sum of |ds| between
    consecutive touching rows) that went towards the heel; touching: fraction of the rows
    from the first touch on that touch; t_touch: first touch."""

    index: int
    t_start: float
    t_end: float
    t_touch: float
    n_touching: int
    s_first: float
    s_tip: float
    s_last: float
    travel: float
    heelward: float
    touching: float

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}


def edge_contact(tip: np.ndarray, heel: np.ndarray, knife: Knife, board_top: float,
                 tol: float = CONTACT_TOL) -> ContactTrack:
    """The lowest edge point for world tip and heel-edge positions ``tip``, ``heel`` ((n, 3)
    or (3,) [m]), a knife and the board top height [m]."""
    tip = np.atleast_2d(np.asarray(tip, dtype=float))
    heel = np.atleast_2d(np.asarray(heel, dtype=float))
    v = tip - heel
    horiz = np.hypot(v[:, 0], v[:, 1])
    (yt, zt), (yh, zh) = knife.tip, knife.heel_edge
    # phi: world elevation of the spine-frame y axis (tip up positive)
    phi = np.arctan2(v[:, 2], horiz) - math.atan2(zt - zh, yt - yh)
    yc, zc = knife.belly_center
    r = knife.belly_radius
    # the circle centre's height above the heel edge point, rotated into the world
    dy, dz = yc - yh, zc - zh
    center_z = heel[:, 2] + dy * np.sin(phi) + dz * np.cos(phi)
    gap = center_z - r - board_top
    s = yc - r * np.sin(phi)
    return ContactTrack(s=s, gap=gap, touching=gap <= tol, tilt=-phi)


def edge_contact_track(log, scene, tol: float = CONTACT_TOL) -> ContactTrack:
    """:func:`edge_contact` for every row of a run log with ``knife_tip`` and ``knife_heel``
    columns, on the scene's board."""
    return edge_contact(log["knife_tip"], log["knife_heel"], scene.knife, scene.board.top, tol)


def rolling_phases(log, scene, cut_mode: int, tol: float = CONTACT_TOL) -> list[RollingPhase]:
    """The contact's course in every complete cutting phase of a run log (a phase that ends
    with the end of the log is left out)."""
    track = edge_contact_track(log, scene, tol)
    t = np.asarray(log["t"], dtype=float).ravel()
    cutting, _ = mode_rows(log["mode"], cut_mode)
    out = []
    for i, (a, b) in enumerate(true_runs(cutting)):
        if b >= len(t):
            continue
        touch = track.touching[a:b]
        rows = np.flatnonzero(touch)
        if not len(rows):
            out.append(RollingPhase(i, float(t[a]), float(t[b - 1]), math.nan, 0, math.nan,
                                    math.nan, math.nan, math.nan, math.nan, 0.0))
            continue
        s = track.s[a:b]
        first, last = rows[0], rows[-1]
        tip = rows[int(np.argmax(s[rows]))]
        both = (touch[1:] & touch[:-1])[tip:]
        ds = np.diff(s[tip:])[both]
        path = float(np.abs(ds).sum())
        heelward = float(-ds[ds < 0].sum() / path) if path > 0 else math.nan
        out.append(RollingPhase(
            index=i, t_start=float(t[a]), t_end=float(t[b - 1]), t_touch=float(t[a + first]),
            n_touching=int(len(rows)), s_first=float(s[first]), s_tip=float(s[tip]),
            s_last=float(s[last]), travel=float(s[tip] - s[last]), heelward=heelward,
            touching=float(touch[first:].mean()),
        ))
    return out
