"""The state one recording is written with: options, the run's samples, the stream.

:class:`RunWriter` holds what every part of a recording needs (the log at the 3D and series
rates, the robot's visuals, the world frame) and the three ways they send: temporal columns
(:meth:`RunWriter.send`), static components (:meth:`RunWriter.static_fields`, or built:
:meth:`RunWriter.static_cols`) and static archetypes (:meth:`RunWriter.static`); the static
ones only when the writer writes statics (a live stream's batches do not, and build none). The parts themselves are functions of a writer:
:mod:`~vmdsl.record.scene` (robot, shapes, contact), :mod:`~vmdsl.record.mechanism` (points,
elements, force arrows) and :mod:`~vmdsl.record.series` (time series, events, cycles, the
Poincaré section, the summary).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from vmdsl.record.columns import (
    Column,
    Times,
    decimation_indices,
    pack_rgba,
    scalar_column,
    sim_times,
    static_columns,
)
from vmdsl.record.layout import MechanismLayout
from vmdsl.record.robot import robot_visuals
from vmdsl.robots import RobotProfile
from vmdsl.runlog import RunLog


@dataclass
class RecordOptions:
    """How :func:`~vmdsl.record.write_recording` samples and draws a run.

    decimate_3d: rate of the 3D entities (robot joints, points, elements, arrows) [Hz];
    scalar_rate: rate of the time series [Hz], None = every tick of the log;
    robot_meshes: ``visual`` | ``collision`` | ``none``;
    poincare_joint / poincare_angle: the section (joint index, angle [rad]; None = middle of
    the joint's range) used when crossings are not given;
    poincare_projection: joint index whose (q, dq) places each crossing in the 2D section
    view (None: joint 2, or joint 1 if the section is on joint 2);
    quantities: element quantities plotted (from :data:`~vmdsl.record.layout.ELEMENT_QUANTITIES`);
    joint_series: plot ``q``, ``dq``, ``tau``; arrows: draw force arrows at robot points;
    hidden_links: URDF links not drawn; after_run_energy: plot the energy terms filled after
    the run (False for a live stream).
    """

    decimate_3d: float | None = 100.0
    scalar_rate: float | None = 250.0
    robot_meshes: str = "visual"
    poincare_joint: int = 0
    poincare_angle: float | None = None
    poincare_projection: int | None = None
    quantities: tuple[str, ...] = ("extension", "force", "power", "energy")
    joint_series: bool = True
    arrows: bool = True
    hidden_links: tuple[str, ...] = ()
    after_run_energy: bool = True


class NoRobot:
    """Stand-in profile for a mechanism without a robot."""

    name = "none"
    joint_names: tuple[str, ...] = ()
    locked_joints: dict[str, float] = {}
    q_start = np.zeros(0)
    urdf_path = ""


NO_ROBOT = NoRobot()


class RunWriter:
    """Sends one run to one recording stream.

    statics: False sends only time-varying data (the live stream's batches, a recording's
    later row groups); scales: fixed (element force [N], arrow [m/N]) scales instead of the
    log's largest values; origin: the time [s] the 3D and series samples are counted from
    (None: the log's first); samples: the log's rows of the 3D and of the series samples (a
    batch of a run's samples: the run's, default: the log's own times decimated from
    ``origin``); robot: the robot's visuals when already loaded."""

    def __init__(self, rec, log: RunLog, layout: MechanismLayout, profile: RobotProfile | NoRobot,
                 opts: RecordOptions, *, statics: bool = True,
                 scales: tuple[float, float] | None = None, origin: float | None = None,
                 samples: tuple[np.ndarray, np.ndarray] | None = None, robot=None) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.log = log
        self.layout = layout
        self.profile = profile
        self.opts = opts
        self.t = np.asarray(log["t"], dtype=float)
        self.i3, self.iscalar = samples if samples is not None else (
            decimation_indices(self.t, opts.decimate_3d, origin),
            decimation_indices(self.t, opts.scalar_rate, origin))
        self.times3 = sim_times(self.t[self.i3])
        self.times_scalar = sim_times(self.t[self.iscalar])
        self.robot = robot if robot is not None else robot_visuals(profile, opts.robot_meshes)
        self.world = self.robot.root or None  # None: no robot, entity-path frames only
        self.missing: list[str] = []
        self.arrow_scale = 0.0
        self.force_scale = 0.0
        self.statics = statics
        self.scales = scales
        #: the contact path's last second of 3D rows (times [s], in contact, points [m]) of the
        #: batch before, and of this one (set by write_contact): a path across batches
        self.path_before: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.path_after: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def send(self, entity: str, times: Sequence[Times], columns: Sequence[Column]) -> None:
        """Temporal rows of ``entity`` (nothing when there are no rows)."""
        if len(times[0].array) == 0:
            return
        self.rr.send_columns(entity, indexes=list(times), columns=list(columns),
                             recording=self.rec, strict=True)

    def static(self, entity: str, *archetypes) -> None:
        """Static archetypes (rerun's conversion: for the few one-off primitives)."""
        if self.statics:
            self.rec.log(entity, *archetypes, static=True, strict=True)

    def static_cols(self, entity: str, *groups: list[Column]) -> None:
        """Static components already built (:func:`~vmdsl.record.columns.static_columns`)."""
        if self.statics:
            cols = [c for g in groups for c in g]
            self.rr.send_columns(entity, indexes=[], columns=cols, recording=self.rec, strict=True)

    def static_fields(self, entity: str, archetype: str, frame: str | bool = False, **fields) -> None:
        """Static components of ``archetype`` (``fields`` as for
        :func:`~vmdsl.record.columns.static_columns`; ``rgba``: one colour, 0..255) and, with
        ``frame``, its ``CoordinateFrame`` (True: the world). In a batch (``statics`` False)
        nothing is built."""
        if not self.statics:
            return
        if "rgba" in fields:
            fields["colors"] = pack_rgba(np.array([fields.pop("rgba")]))
        groups = [static_columns(archetype, **fields)]
        if frame:
            groups.append(self.frame(None if frame is True else frame))
        self.static_cols(entity, *groups)

    def frame(self, name: str | None = None) -> list[Column]:
        """Static ``CoordinateFrame`` naming ``name`` (default: the world = URDF root link)."""
        name = name or self.world
        return static_columns("CoordinateFrame", frame=[name]) if name else []

    def style(self, entity: str, archetype: str, rgba: tuple, radius: float,
              frame: str | None = None) -> None:
        """Static colour, radius [m] and frame (default: the world) of a 3D entity."""
        self.static_fields(entity, archetype, frame or True, rgba=rgba, radii=[radius])

    def block(self, name: str) -> np.ndarray:
        """Column group ``name`` as an (n, width) float array (also for an empty log)."""
        s = self.log.slices[name]
        return np.asarray(self.log[name], dtype=float).reshape(len(self.log), s.stop - s.start)

    def column(self, name: str) -> np.ndarray | None:
        """Column group ``name``, or None (and noted as missing in the summary)."""
        if name in self.log:
            return np.asarray(self.log[name], dtype=float)
        self.missing.append(name)
        return None

    def rows_of(self, names: Sequence[str], rows: np.ndarray) -> dict[str, np.ndarray]:
        """Column groups ``names`` at the sorted log ``rows``, each (len(rows), width), read
        a row group at a time (one read of each part of a long run for all of them)."""
        out = {name: np.empty((len(rows), self.log.slices[name].stop - self.log.slices[name].start))
               for name in names}
        start = 0
        for block in self.log.blocks(list(names)) if names else ():
            n = len(block[names[0]])
            lo, hi = np.searchsorted(rows, [start, start + n])
            for name in names:
                out[name][lo:hi] = block[name][rows[lo:hi] - start].reshape(hi - lo, -1)
            start += n
        return out

    def columns_at(self, rows: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """(len(rows), k) values of the width-1 groups ``names`` at log rows ``rows``."""
        out = np.empty((len(rows), len(names)))
        for j, name in enumerate(names):  # one column at a time (a long run's are read back)
            out[:, j] = np.asarray(self.log[name], dtype=float).reshape(len(self.log), -1)[rows, 0] if len(self.log) else 0.0
        return out

    def series(self, entity: str, values: np.ndarray, names: Sequence[str]) -> None:
        """One Scalars entity, one instance per name; ``values`` already at the series rate."""
        self.static_fields(entity, "SeriesLines", names=list(names))
        self.send(entity, [self.times_scalar], [scalar_column("Scalars", "scalars", values)])
