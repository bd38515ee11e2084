"""Stream a running simulation to a rerun viewer, tick by tick, without slowing it down.

The simulator calls :meth:`LiveStream.push` with every RunLog row. ``push`` keeps one row
per ``1/rate_3d`` and per ``1/rate_scalars`` seconds of simulated time (the same buckets as
:func:`~vmdsl.record.columns.decimation_indices`) in small numpy buffers; a full buffer
(``batch_seconds`` of simulated time) is handed to a sender that builds the same entities as
:func:`~vmdsl.record.recorder.write_recording` and sends them as column batches.

By default the sender runs in a child process (``process=True``): the simulation thread only
copies rows and pickles a batch a few times a second, and the encoding, compression and
network work happens on another core. ``process=False`` sends from the caller's thread
(needed for the in-memory sink; costs more per tick).

Sinks (choose one): ``spawn=True`` (a new native viewer), ``connect="rerun+http://HOST:PORT/proxy"``
(a running viewer or ``rerun --serve-grpc``), ``save=PATH`` (an ``.rrd`` file, e.g. for tests),
``memory=True`` (a :class:`rerun.MemoryRecording` in :attr:`LiveStream.memory`).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import queue as queue_mod
import signal
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from vmdsl.geometry import Shape
from vmdsl.record.layout import MechanismLayout, energy_terms
from vmdsl.record.mechanism import largest_force, write_mechanism
from vmdsl.record.scene import write_robot, write_scene
from vmdsl.record.series import write_events, write_series
from vmdsl.record.writer import NO_ROBOT, RecordOptions, RunWriter
from vmdsl.robots import RobotProfile
from vmdsl.runlog import RunLog


class LiveStreamError(RuntimeError):
    """The live stream cannot start or its sender failed."""


@dataclass
class LiveConfig:
    """Everything the sender needs, picklable for the child process."""

    layout: MechanismLayout
    groups: dict[str, int]
    profile: RobotProfile | str | None
    shapes: list[Shape] = field(default_factory=list)
    sink: tuple[str, Any] = ("spawn", None)
    application_id: str = "vmdsl"
    recording_id: str | None = None
    robot_meshes: str = "visual"
    quantities: tuple[str, ...] = ("force",)


class LiveStream:
    """A cheap per-tick feed of a run into a rerun viewer.

    layout: the mechanism; groups: the RunLog's column groups (``log.groups``, or the RunLog
    itself), so ``push`` can take its rows as they are; profile: robot profile or name (None:
    no robot drawn); shapes: scene shapes; rate_3d / rate_scalars: viewer rates [Hz];
    batch_seconds: simulated time per batch [s]; quantities: element quantities plotted
    (``force`` by default; any of extension, rate, force, power, energy).

    Counters: ``rows_3d``, ``rows_scalars`` (rows kept), ``batches`` (sent), ``dropped``
    (batches lost because the sender could not keep up).
    """

    def __init__(
        self,
        layout: MechanismLayout,
        groups: Mapping[str, int] | RunLog,
        *,
        profile: RobotProfile | str | None = None,
        shapes: Sequence[Shape] = (),
        spawn: bool = False,
        connect: str | None = None,
        save: str | os.PathLike | None = None,
        memory: bool = False,
        rate_3d: float = 30.0,
        rate_scalars: float = 100.0,
        batch_seconds: float = 0.25,
        process: bool = True,
        application_id: str = "vmdsl",
        recording_id: str | None = None,
        robot_meshes: str = "visual",
        quantities: Sequence[str] = ("force",),
    ) -> None:
        if isinstance(groups, RunLog):
            groups = groups.groups
        chosen = [name for name, on in (("spawn", spawn), ("connect", connect is not None),
                                        ("save", save is not None), ("memory", memory)) if on]
        if len(chosen) > 1:
            raise LiveStreamError(f"choose one sink, got {chosen}")
        sink = {"connect": ("connect", connect), "save": ("save", str(save) if save else None),
                "memory": ("memory", None)}.get(chosen[0] if chosen else "spawn", ("spawn", None))
        if rate_3d <= 0 or rate_scalars <= 0 or batch_seconds <= 0:
            raise LiveStreamError("rates [Hz] and batch_seconds [s] must be positive")
        self.config = LiveConfig(layout, dict(groups), profile, list(shapes), sink,
                                 application_id, recording_id, robot_meshes, tuple(quantities))
        width = sum(int(w) for w in groups.values())
        self.rate_3d = float(rate_3d)
        self.rate_scalars = float(rate_scalars)
        self._buf3 = np.empty((max(1, math.ceil(batch_seconds * rate_3d)), width))
        self._bufs = np.empty((max(1, math.ceil(batch_seconds * rate_scalars)), width))
        self._n3 = self._ns = 0
        self._t0: float | None = None
        self._next3 = self._nexts = -math.inf
        self.rows_3d = self.rows_scalars = self.batches = self.dropped = 0
        self.memory = None
        self.failed = False
        self._closed = False
        self._proc = None
        self._queue = None
        self._sender = None
        if sink[0] == "memory":
            process = False
        if process:
            ctx = mp.get_context("spawn")
            self._queue = ctx.Queue(maxsize=256)
            self._proc = ctx.Process(target=_child_main, args=(self.config, self._queue),
                                     name="vmdsl-live", daemon=True)
            self._proc.start()
        else:
            self._sender = _Sender(self.config)
            self.memory = self._sender.memory

    # -- the per-tick path ----------------------------------------------------------------

    def push(self, t: float, row: np.ndarray) -> None:
        """Offer one RunLog row at time ``t`` [s]; keeps it only at the viewer rates."""
        if t >= self._next3:
            self._keep3(t, row)
        if t >= self._nexts:
            self._keeps(t, row)

    def _keep3(self, t: float, row: np.ndarray) -> None:
        if self._t0 is None:
            self._t0 = t
        b = math.floor((t - self._t0) * self.rate_3d + 1e-9)
        self._next3 = self._t0 + (b + 1 - 1e-9) / self.rate_3d
        self._buf3[self._n3] = row
        self._n3 += 1
        self.rows_3d += 1
        if self._n3 == self._buf3.shape[0]:
            self._flush3()

    def _keeps(self, t: float, row: np.ndarray) -> None:
        if self._t0 is None:
            self._t0 = t
        b = math.floor((t - self._t0) * self.rate_scalars + 1e-9)
        self._nexts = self._t0 + (b + 1 - 1e-9) / self.rate_scalars
        self._bufs[self._ns] = row
        self._ns += 1
        self.rows_scalars += 1
        if self._ns == self._bufs.shape[0]:
            self._flushs()

    def _flush3(self) -> None:
        if self._n3:
            self._send(("3d", self._buf3[: self._n3].copy()))
            self._n3 = 0

    def _flushs(self) -> None:
        if self._ns:
            self._send(("scalars", self._bufs[: self._ns].copy()))
            self._ns = 0

    def _send(self, message: tuple) -> None:
        self.batches += 1
        if self._sender is not None:
            self._sender.handle(message)
            return
        if self.failed:
            self.dropped += 1
            return
        if not self._proc.is_alive():
            self._sender_died()
            self.dropped += 1
            return
        try:
            self._queue.put_nowait(message)
        except queue_mod.Full:
            self.dropped += 1

    def _sender_died(self) -> None:
        self.failed = True
        self._queue.cancel_join_thread()  # never block on a pipe nobody reads
        warnings.warn(f"the live sender stopped (exit code {self._proc.exitcode}); "
                      "the simulation goes on without the live view", RuntimeWarning,
                      stacklevel=4)

    # -- events and shutdown --------------------------------------------------------------

    def event(self, event: Mapping[str, Any]) -> None:
        """Log a switch/fault event dict (same text as in recordings) right away."""
        self._flush3()
        self._flushs()
        self._send(("event", dict(event)))

    def flush(self) -> None:
        """Send what is buffered now (e.g. when the simulation pauses)."""
        self._flush3()
        self._flushs()

    def close(self, timeout: float = 60.0) -> None:
        """Send the rest, flush the sink and stop the sender (waits at most ``timeout`` [s])."""
        if self._closed:
            return
        self._closed = True
        self.flush()
        if self._sender is not None:
            self._sender.close()
            return
        if not self.failed and self._proc.is_alive():
            try:
                self._queue.put(("close", None), timeout=timeout)
            except queue_mod.Full:
                pass
        self._proc.join(timeout)
        self._queue.cancel_join_thread()
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5)
            raise LiveStreamError(f"the live sender did not finish within {timeout:.0f} s")
        if self._proc.exitcode not in (0, None):
            raise LiveStreamError(f"the live sender failed (exit code {self._proc.exitcode})")

    def __enter__(self) -> "LiveStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# The sender (in the child process or the caller's thread)
# ---------------------------------------------------------------------------------------------


def _child_main(config: LiveConfig, q) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent's close() ends the stream
    sender = _Sender(config)
    try:
        while True:
            message = q.get()
            if message[0] == "close":
                break
            sender.handle(message)
    finally:
        sender.close()


class _Sender:
    """Owns the recording stream: static scene once, then one column batch per message."""

    def __init__(self, config: LiveConfig) -> None:
        import rerun as rr

        from vmdsl.record.blueprint import default_blueprint
        from vmdsl.robots import load_profile

        self.config = config
        profile = config.profile
        if profile is not None and not isinstance(profile, RobotProfile):
            profile = load_profile(profile)
        self.profile = profile
        self.rec = rr.RecordingStream(config.application_id,
                                      recording_id=config.recording_id or None)
        bp = default_blueprint(config.layout, energy_terms=energy_terms(config.groups, after_run=False),
                               has_cycles=False, has_crossings=False,
                               has_params=any(name.startswith("param/") for name in config.groups))
        kind, arg = config.sink
        self.memory = None
        if kind == "spawn":
            self.rec.spawn(default_blueprint=bp)
        elif kind == "connect":
            self.rec.connect_grpc(arg, default_blueprint=bp)
        elif kind == "save":
            Path(arg).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(arg, default_blueprint=bp)
        else:
            self.memory = self.rec.memory_recording()
        self.opts = RecordOptions(decimate_3d=None, scalar_rate=None,
                                  robot_meshes=config.robot_meshes if profile else "none",
                                  quantities=config.quantities, joint_series=False,
                                  arrows=False, after_run_energy=False)
        self.fmax = 0.0
        writer = self._writer(RunLog(config.groups, capacity=1), statics=True)
        write_scene(writer, config.shapes)
        write_mechanism(writer)
        write_series(writer)
        self.opts.robot_meshes = "none"  # batches only need the joints

    def _writer(self, log: RunLog, statics: bool = False) -> RunWriter:
        return RunWriter(self.rec, log, self.config.layout, self.profile or NO_ROBOT, self.opts,
                         statics=statics, scales=None if statics else (self.fmax, 0.0))

    def _rows(self, rows: np.ndarray) -> RunLog:
        log = RunLog(self.config.groups, capacity=len(rows))
        log.data[: len(rows)] = rows
        log.n = len(rows)
        return log

    def handle(self, message: tuple) -> None:
        kind, payload = message
        if kind == "3d":
            log = self._rows(payload)
            self.fmax = max(self.fmax, largest_force(log, self.config.layout.elements))
            w = self._writer(log)
            if self.profile is not None:
                write_robot(w)
            write_mechanism(w)
        elif kind == "scalars":
            write_series(self._writer(self._rows(payload)))
        elif kind == "event":
            log = RunLog({"t": 1}, capacity=1)
            log.events.append(payload)
            write_events(self._writer(log))

    def close(self) -> None:
        self.rec.flush()
        if self.memory is None:
            self.rec.disconnect()
