"""The cutting model's state and its per-physics-step call (docs/food.md).

:class:`FoodState` holds one food item's crack-front height map and steps it with the knife's
edge: ``step(points, velocities, blade_normal, dt, ref)`` for any sampled edge, or
``step_rigid(rot, pos, twist, dt)`` for a rigid knife whose edge was given in its
body frame (one C call), or, coupled to a MuJoCo plant once (:meth:`FoodState.couple`),
``plant_steps(n)``: the plant's physics steps with the food, MuJoCo's stages included, in one
C call (the fast path). The first two return the wrench the food applies to the knife,
``[fx, fy, fz, tx, ty, tz]`` (force [N], world axes; torque [N*m] about ``ref``, or about the
body origin ``pos``), which the plant applies for the next physics step (``mj_applyFT``
into ``qfrc_applied``, or ``xfrc_applied``), so the wrist sensor feels it.

Energy is booked exactly: the work the wrench does against the edge's velocities equals
``fracture`` (toughness x new crack area) + ``friction`` + ``stored`` (indentation energy of
columns whose crack has not started yet) to rounding; see :attr:`FoodState.energy`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vmdsl.food.geometry import NI, Grid, column_extent, intervals, make_grid
from vmdsl.food.items import FoodError, FoodItem
from vmdsl.food.metrics import cut_planes, food_report
from vmdsl.food.reference import ReferenceCutter

try:
    from vmdsl._food import Cutter as _CCutter
except ImportError as exc:  # pragma: no cover - the package builds it (setup.py)
    _CCutter = None
    _IMPORT_ERROR = exc

OUT_FRACTURE, OUT_FRICTION, OUT_STORE, OUT_REALIZED, OUT_TIME, OUT_SEV_LO, OUT_SEV_HI, OUT_SIZE = \
    6, 7, 8, 9, 11, 14, 15, 16
EVENT_WINDOW = 0.006  # planes are looked for this far [m] either side of newly severed columns
EVENT_PERIOD = 0.05  # and at most this often [s] (a check costs ~100 numpy calls)


@dataclass(frozen=True)
class EnergyBalance:
    """Energy the food has taken from the knife since the start [J], by where it went."""

    fracture: float  # toughness x crack area (initiation included)
    friction: float  # flank friction work
    stored: float  # indentation energy held by columns whose crack has not started
    realized: float  # step_rigid only: the work each step's wrench really did, against the
    # velocity the physics step integrated (the twist given at the next call); the books above
    # use the velocity the wrench was computed with

    @property
    def total(self) -> float:
        """What the books say was taken [J]: fracture + friction + stored."""
        return self.fracture + self.friction + self.stored


@dataclass(frozen=True)
class SeparationEvent:
    """A cut plane severed across the food at ``time`` [s]: the plane's mean ``x`` [m], its index
    among the cut planes (ordered by x when it separated)."""

    time: float
    x: float
    plane: int


class FoodState:
    """One food item on the board and its cracks.

    item: the food (:class:`~vmdsl.food.items.FoodItem`); center: its (x, y) on the board [m];
    board_z: the board's top [m]; dx, dy: grid cells [m] (x: slicing direction, y: along the
    blade); capture: an edge within this x distance [m] of an existing crack extends it
    instead of starting a new one (the blade wanders a little in its plane);
    edge_local: (n, 3) edge points in the knife body's frame [m], heel to tip, for
    :meth:`step_rigid`; kernel: ``"c"`` (default) or ``"python"`` (the reference).
    """

    def __init__(self, item: FoodItem, center: tuple[float, float], board_z: float, *,
                 dx: float = 2e-4, dy: float = 5e-4, capture: float = 4e-4,
                 edge_local: np.ndarray | None = None, kernel: str = "c") -> None:
        if not (isinstance(capture, (int, float)) and math.isfinite(capture) and 0.0 <= capture <= 0.005):
            raise FoodError(f"capture = {capture!r} m is out of range: must be in [0, 0.005] m "
                            f"(the blade's wander within one cut, below the thinnest slice)")
        if not (isinstance(center, (tuple, list, np.ndarray)) and len(center) == 2
                and all(isinstance(c, (int, float)) and math.isfinite(c) and abs(c) <= 2.0 for c in center)):
            raise FoodError(f"center = {center!r}: must be two finite numbers x, y [m] within 2 m of the robot")
        if not (isinstance(board_z, (int, float)) and math.isfinite(board_z) and abs(board_z) <= 2.0):
            raise FoodError(f"board_z = {board_z!r} m: must be a finite height within 2 m of the robot's base")
        if kernel not in ("c", "python"):
            raise FoodError(f"kernel = {kernel!r}: must be 'c' or 'python'")
        self.item = item
        self.board_z = float(board_z)
        self.grid: Grid = make_grid(item, center, dx, dy)
        g = self.grid
        self.capture_cells = int(round(capture / g.dx))
        lo, hi, R = intervals(item, g, self.board_z)
        self.lo, self.hi, self.R = lo.reshape(-1), hi.reshape(-1), R.reshape(-1)
        ztop, zbot = column_extent(lo, hi, self.board_z)
        self.ztop, self.zbot = ztop.reshape(-1).copy(), zbot.reshape(-1).copy()
        cells = g.nx * g.ny
        self.zc = self.ztop.copy()
        self.S = np.zeros(cells)
        self.xcut = np.full(cells, np.nan)
        self.tsev = np.full(cells, np.nan)
        self.out = np.zeros(OUT_SIZE)
        self.wrench = self.out[:6]
        self._events: list[SeparationEvent] = []
        self._pending: list[int] | None = None  # x cell range with severances not yet looked at
        self._next_check = 0.0
        params = (item.friction, item.flank_pressure, item.v0, item.initiation_length,
                  item.initiation_depth, item.film)
        args = ((g.nx, g.ny, self.capture_cells), (g.x0, g.y0, g.dx, g.dy), params, self.lo, self.hi,
                self.R, self.ztop, self.zbot, self.zc, self.S, self.xcut, self.tsev, self.out)
        if kernel == "c":
            if _CCutter is None:  # pragma: no cover
                raise ImportError(f"vmdsl._food is not built ({_IMPORT_ERROR}); pip install -e .")
            self._cutter = _CCutter(*args)
        else:
            self._cutter = ReferenceCutter(*args)
        self.kernel = kernel
        self._plant_steps = None  # the C coupling's step, once coupled
        self.edge_local = None
        if edge_local is not None:
            e = np.ascontiguousarray(edge_local, dtype=float)
            if e.ndim != 2 or e.shape[1] != 3 or len(e) < 2:
                raise FoodError(f"edge_local must be (n, 3) with n >= 2 points, got shape {e.shape}")
            self.edge_local = e
            self.points = np.zeros_like(e)
            self.velocities = np.zeros_like(e)
            self._cutter.set_edge(self.edge_local, self.points, self.velocities)

    # --- the per-step calls ------------------------------------------------------------------
    def step(self, points: np.ndarray, velocities: np.ndarray, blade_normal, dt: float, ref) -> np.ndarray:
        """Advance one physics step of ``dt`` [s] with the edge at ``points`` (n, 3) [m] moving
        at ``velocities`` (n, 3) [m/s], heel to tip, world axes; ``blade_normal``: unit normal
        of the blade plane; ``ref``: the point [m] the torque is taken about. Returns the
        wrench on the knife ``[f (N), torque about ref (N*m)]``, a view overwritten by the
        next step."""
        self._check_dt(dt)
        self.time += dt
        new = self._cutter.step(np.ascontiguousarray(points, dtype=float),
                                np.ascontiguousarray(velocities, dtype=float),
                                np.ascontiguousarray(blade_normal, dtype=float),
                                np.ascontiguousarray(ref, dtype=float), dt, self.time)
        if new:
            self._severed()
        return self.wrench

    def step_rigid(self, rot: np.ndarray, pos: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
        """:meth:`step` for a rigid knife: ``rot`` body to world, (9,) row-major or (3, 3) (as
        MuJoCo's ``xmat``), ``pos`` the body origin [m], ``twist`` (6,) its angular [rad/s]
        then linear [m/s] velocity, world axes (``mj_objectVelocity(..., mjOBJ_XBODY, ...,
        0)``). The blade normal is the body's x axis; the torque is about ``pos``.
        :attr:`points` and :attr:`velocities` hold the world edge after the call."""
        if self.edge_local is None:
            raise FoodError("step_rigid needs the knife edge: FoodState(..., edge_local=...)")
        if not 0.0 < dt <= 0.01:
            self._check_dt(dt)
        self.time += dt
        if self._cutter.step_rigid(rot if rot.ndim == 1 else rot.reshape(-1), pos, twist, dt, self.time):
            self._severed()
        return self.wrench

    def couple(self, model, data, body: int, user_wrench: np.ndarray, window_sum: np.ndarray,
               reading: np.ndarray, mean: bool) -> bool:
        """Bind the food to a MuJoCo plant for :meth:`plant_steps`: ``model``, ``data``
        (``mujoco.MjModel``, ``MjData``), the knife ``body`` (id; the edge is in the frame of its
        centre of mass, ``xipos``/``xmat``), the ``user_wrench`` (6,) [N, N*m] added to the
        food's in its ``xfrc_applied`` row, the wrist sensor's ``window_sum`` (6,) to which its
        ``reading`` (6,) is added after each step when ``mean``. False, and nothing bound, when
        the C path is not available (``kernel="python"``, a mujoco package without
        ``_address``, no libmujoco): the caller steps with :meth:`step_rigid` then. A food is
        coupled to one plant: calls after the first change nothing (True)."""
        import mujoco

        if self._plant_steps is not None:
            return True
        if self.kernel != "c" or self.edge_local is None or not _bind_mujoco():
            return False
        if not (hasattr(model, "_address") and hasattr(data, "_address")):
            return False
        self._cutter.couple(model, data, int(body), int(mujoco.mjtObj.mjOBJ_BODY), float(model.opt.timestep),
                            data.xmat[body], data.xipos[body], data.xfrc_applied[body], user_wrench,
                            window_sum, reading, bool(mean))
        self._plant_steps = self._cutter.plant_steps
        return True

    def plant_steps(self, n: int) -> None:
        """Advance the coupled plant (:meth:`couple`) by ``n`` physics steps of MuJoCo's
        timestep, each the food's :meth:`step_rigid` between ``mj_step1`` and ``mj_step2``,
        with :attr:`wrench` + the user's wrench in the knife's ``xfrc_applied``, in C; the
        steps that sever columns come back here for :meth:`_severed`."""
        done = self._plant_steps(n)
        while done:
            self._severed()
            n -= done
            done = self._plant_steps(n) if n else 0

    @property
    def time(self) -> float:
        """The food's time [s]: the physics steps' ``dt`` summed since it was made."""
        return float(self.out[OUT_TIME])

    @time.setter
    def time(self, value: float) -> None:
        self.out[OUT_TIME] = value

    @staticmethod
    def _check_dt(dt: float) -> None:
        if not (isinstance(dt, float) and 0.0 < dt <= 0.01):
            raise FoodError(f"dt = {dt!r} s is out of range: must be a float in (0, 0.01] s (one physics step)")

    # --- bookkeeping -------------------------------------------------------------------------
    @property
    def energy(self) -> EnergyBalance:
        """Where the energy taken so far went [J] (the model's own books)."""
        return EnergyBalance(float(self.out[OUT_FRACTURE]), float(self.out[OUT_FRICTION]), float(self.S.sum()),
                             float(self.out[OUT_REALIZED]))

    def crack_energy_from_map(self) -> float:
        """Toughness x crack area [J] computed from the height map alone: for every cell, the
        material between its top and its crack front, times its toughness and the cell width."""
        zc = np.repeat(self.zc, NI)
        ztop = np.repeat(self.ztop, NI)
        top = np.minimum(self.hi, ztop)
        bot = np.maximum(self.lo, zc)
        return float((self.R * np.clip(top - bot, 0.0, None)).sum() * self.grid.dy)

    def crack_area(self) -> float:
        """Area of the cracks [m^2] from the height map."""
        zc, ztop = np.repeat(self.zc, NI), np.repeat(self.ztop, NI)
        length = np.clip(np.minimum(self.hi, ztop) - np.maximum(self.lo, zc), 0.0, None)
        return float(length.sum() * self.grid.dy)

    def field(self, name: str) -> np.ndarray:
        """A per-cell array as (nx, ny): ``zc``, ``ztop``, ``zbot``, ``xcut``, ``tsev``, ``S``."""
        return getattr(self, name).reshape(self.grid.nx, self.grid.ny)

    @property
    def events(self) -> list[SeparationEvent]:
        """Separation events so far, in the order they were found (each with the time [s] its
        plane's last column was severed)."""
        self._record_separations()
        return self._events

    def _severed(self) -> None:
        """Columns were severed this step: note where; look for separated planes at most every
        :data:`EVENT_PERIOD` (their times come from the columns, so nothing is late)."""
        lo, hi = int(self.out[OUT_SEV_LO]), int(self.out[OUT_SEV_HI])
        p = self._pending
        self._pending = [lo, hi] if p is None else [min(p[0], lo), max(p[1], hi)]
        if self.time >= self._next_check:
            self._record_separations()
            self._next_check = self.time + EVENT_PERIOD

    def _record_separations(self) -> None:
        if self._pending is None:
            return
        margin = int(EVENT_WINDOW / self.grid.dx)
        window = (max(0, self._pending[0] - margin), min(self.grid.nx, self._pending[1] + margin + 1))
        self._pending = None
        for plane in cut_planes(self, window):
            if plane.separated and not any(abs(e.x - plane.x) <= self.grid.dx * (self.capture_cells + 1)
                                           for e in self._events):
                self._events.append(SeparationEvent(plane.time, plane.x, len(self._events)))

    def snapshot(self) -> tuple:
        """A copy of the cracks, the books and the events (for :meth:`restore`)."""
        arrays = tuple(a.copy() for a in (self.zc, self.S, self.xcut, self.tsev, self.out))
        return arrays, self.time, list(self._events), None if self._pending is None else list(self._pending), \
            self._next_check

    def restore(self, snap: tuple) -> None:
        """Go back to a :meth:`snapshot` of this food exactly (in place: the kernel keeps
        the arrays)."""
        arrays, self.time, events, pending, self._next_check = snap
        for dst, src in zip((self.zc, self.S, self.xcut, self.tsev, self.out), arrays):
            dst[:] = src
        self._events = list(events)
        self._pending = None if pending is None else list(pending)

    def report(self) -> dict:
        """Planes, slices, events and the paper's accuracy metrics as plain data (for
        metrics.json); see :func:`vmdsl.food.metrics.food_report`."""
        return food_report(self)


_MUJOCO_BOUND: bool | None = None


def _bind_mujoco() -> bool:
    """Look up mj_step1, mj_step2 and mj_objectVelocity in the libmujoco the mujoco package
    loaded (once); False when there is none or it lacks them."""
    global _MUJOCO_BOUND
    if _MUJOCO_BOUND is None:
        import glob
        import os

        import mujoco

        from vmdsl import _food

        found = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
        try:
            _food.bind(found[-1])
            _MUJOCO_BOUND = True
        except (IndexError, OSError):
            _MUJOCO_BOUND = False
    return _MUJOCO_BOUND


class KnifeEdge:
    """A knife's edge sampled for the cutting model: ``n`` points heel to tip in the knife
    body's frame (the spine frame S of :mod:`vmdsl.sim.knife`) [m]."""

    def __init__(self, knife, n: int = 80) -> None:
        if not (isinstance(n, int) and 2 <= n <= 1000):
            raise FoodError(f"edge points n = {n!r} is out of range: must be an integer in [2, 1000]")
        self.local = np.ascontiguousarray(knife.edge_points(n), dtype=float)
