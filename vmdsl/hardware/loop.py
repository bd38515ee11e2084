"""The real-time run loop: one controller, one backend, one RunLog, one stop reason.

Per control cycle (1 kHz on an FR3)::

    state = backend.read_state()          # blocks until the next measurement
    check state (finite, joint position/velocity limits with a margin)
    tau = controller.step(ctx, t, q, dq)  # [N*m], gravity excluded
    check tau (finite), clip to tau_max, clip the step to dtau_max / rate
    backend.write_torque(tau)
    fill one RunLog row; count deadline misses

The last cycle (robot time ``duration``) logs its state and the controller's torque and sends
nothing: the robot is stopped next, and ``tau`` there is the torque it holds.

Before the first cycle the loop refuses to start when the start pose is outside the limits,
the controller's stored energy exceeds ``energy_bound``, or its first torque exceeds
``tau_max``. Every way out (completion, a safety stop, a lost connection, a robot error, an
exception in the controller, Ctrl-C or SIGTERM, also while connecting) stops the robot, saves
``out_dir/timeseries.parquet``, calls ``on_finish(log, result)`` and returns a
:class:`RunResult` whose ``reason`` is one of :data:`REASONS`; nothing raises to the caller.
From the connect until the outputs are written, SIGINT/SIGTERM never raise: the first one
ends the run, later ones cannot abort the safe stop or the flush.
See ``docs/hardware.md``.
"""

from __future__ import annotations

import gc
import shutil
import math
import queue
import signal
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, TextIO

import numpy as np

from vmdsl import exitcodes
from vmdsl.hardware.backend import Backend, BackendError, Controller, RobotState
from vmdsl.runlog import ROW_GROUP_ROWS, SLACK_ROWS, RunLog
from vmdsl.safety import Guard, Limits, position_problem, velocity_problem
from vmdsl.stopsignals import holding_signals

TIMESERIES_NAME = "timeseries.parquet"
TRACEBACK_NAME = "traceback.txt"
MAX_PREALLOCATED_ROWS = 600_000  # 10 min at 1 kHz; longer runs grow the log by doubling


@dataclass(frozen=True)
class StopReason:
    """Why a run ended. status: completed | refused | stopped | interrupted; exit_code: what
    ``vmdsl run`` should exit with (from the one table, :mod:`vmdsl.exitcodes`)."""

    code: str
    status: str
    exit_code: int
    summary: str


#: The stop reasons of a run: the ``run`` and ``simulate`` rows of :data:`vmdsl.exitcodes.TABLE`
#: (a simulated arm stops for its own reasons: ``reflex``, ``non_finite``, ``bad_command``).
REASONS: dict[str, StopReason] = {
    e.name: StopReason(e.name, {"success": "completed", "error": "stopped"}.get(e.kind, e.kind), e.code, e.meaning)
    for e in exitcodes.TABLE
    if {"run", "simulate", "all"} & set(e.commands.split(", ")) and e.kind != "failed"
    and (e.kind != "error" or e.name == "internal_error")
}
#: Ticks between the checks of an outside stop request and the ``on_check`` hook (0.2 s at 1 kHz).
CHECK_TICKS = 200


@dataclass(frozen=True)
class LoopStats:
    """Loop timing over a run; times in [s].

    period: wall-clock time between the starts of consecutive ticks (the robot's pace plus
    the loop's lateness); compute: state received -> torque sent, controller included;
    overhead: compute minus controller time (the loop's own cost: checks, clipping, send).

    A tick *misses its deadline* when its compute time exceeds ``compute_deadline`` or more
    than ``period_deadline`` of robot time passed since the previous tick (a robot cycle
    went by without a new torque). On a real robot the robot clock is the wall clock; a
    simulator that runs slower than real time (franky-sim on a busy machine) stretches the
    wall-clock period without skipping cycles: such ticks are counted as ``late_states``,
    not as misses. robot_cycles_skipped: robot measurements the loop never saw;
    torque_clipped / rate_limited: ticks where the magnitude / rate clip changed the torque.
    """

    ticks: int
    period_median: float
    period_p99: float
    period_max: float
    compute_median: float
    compute_p99: float
    compute_max: float
    controller_median: float
    controller_p99: float
    overhead_median: float
    overhead_p99: float
    deadline_misses: int
    late_states: int
    period_deadline: float
    compute_deadline: float
    robot_cycles_skipped: int
    torque_clipped: int
    rate_limited: int

    @classmethod
    def from_log(
        cls, log: RunLog, limits: Limits, rate: float, period_deadline: float, compute_deadline: float
    ) -> "LoopStats | None":
        """Statistics of the completed ticks in ``log`` (rows with a commanded torque)."""
        if len(log) == 0:
            return None
        tau = log["tau"]
        done = np.isfinite(tau).all(axis=1)
        if not done.any():
            return None
        t = log["t"]
        robot_dt = np.concatenate([[0.0], np.diff(t)])[done]
        period = log["loop/period"][done]
        period = period[np.isfinite(period)]
        compute = log["loop/compute"][done]
        ctrl = log["loop/controller"][done]
        wall = log["loop/period"][done]
        req = log["loop/tau_request"][done]
        tau = tau[done]
        tau_max = np.asarray(limits.tau_max)
        magnitude = np.minimum(np.maximum(req, -tau_max), tau_max)
        skipped = robot_dt > period_deadline
        steps = np.rint(robot_dt[1:] * rate)

        def pct(values: np.ndarray, p: float) -> float:
            return float(np.percentile(values, p)) if values.size else float("nan")

        return cls(
            ticks=int(done.sum()),
            period_median=pct(period, 50),
            period_p99=pct(period, 99),
            period_max=float(period.max()) if period.size else float("nan"),
            compute_median=pct(compute, 50),
            compute_p99=pct(compute, 99),
            compute_max=float(compute.max()),
            controller_median=pct(ctrl, 50),
            controller_p99=pct(ctrl, 99),
            overhead_median=pct(compute - ctrl, 50),
            overhead_p99=pct(compute - ctrl, 99),
            deadline_misses=int((skipped | (compute > compute_deadline)).sum()),
            late_states=int(((wall > period_deadline) & ~skipped).sum()),
            period_deadline=period_deadline,
            compute_deadline=compute_deadline,
            robot_cycles_skipped=int(np.clip(steps - 1, 0, None).sum()),
            torque_clipped=int((np.abs(req) > tau_max).any(axis=1).sum()),
            rate_limited=int((np.abs(tau - magnitude) > 1e-12).any(axis=1).sum()),
        )

    def format(self) -> str:
        ms = 1e3
        return "\n".join(
            [
                f"loop timing over {self.ticks} ticks (deadline miss: compute > "
                f"{ms * self.compute_deadline:.2f} ms or > {ms * self.period_deadline:.2f} ms of "
                "robot time since the previous tick)",
                f"  period      median {ms * self.period_median:.3f} ms  p99 "
                f"{ms * self.period_p99:.3f} ms  max {ms * self.period_max:.3f} ms",
                f"  compute     median {ms * self.compute_median:.3f} ms  p99 "
                f"{ms * self.compute_p99:.3f} ms  max {ms * self.compute_max:.3f} ms",
                f"  controller  median {ms * self.controller_median:.3f} ms  p99 "
                f"{ms * self.controller_p99:.3f} ms; loop overhead median "
                f"{ms * self.overhead_median:.3f} ms  p99 {ms * self.overhead_p99:.3f} ms",
                f"  deadline misses {self.deadline_misses} (robot cycles skipped "
                f"{self.robot_cycles_skipped}); late robot states {self.late_states} (period > "
                f"{ms * self.period_deadline:.2f} ms, no cycle skipped)",
                f"  torque clipped on {self.torque_clipped} ticks, rate-limited on "
                f"{self.rate_limited} ticks",
            ]
        )


@dataclass
class RunResult:
    """The outcome of :func:`run`.

    status: completed | refused | stopped | interrupted; reason: a key of :data:`REASONS`;
    message: one line saying what happened; exit_code: for the CLI; ticks: completed control
    ticks; t_end: robot time of the last tick since the start [s]; initial_energy [J];
    stats: loop timing (None if no tick completed); log_path: the saved time series (None if
    saving failed); notes: problems after the stop (saving, on_finish); write_error: a file
    that could not be written (then ``exit_code`` is ``output_error``, whatever the reason).
    """

    status: str
    reason: str
    message: str
    exit_code: int
    out_dir: Path
    ticks: int = 0
    t_end: float = 0.0
    initial_energy: float | None = None
    stats: LoopStats | None = None
    log_path: Path | None = None
    notes: list[str] = field(default_factory=list)
    write_error: str | None = None
    traceback: str | None = None  # of an error, when there was no output folder to write it to

    @property
    def ok(self) -> bool:
        return self.status == "completed" and self.write_error is None

    def fail_to_write(self, message: str) -> None:
        """A file of the run could not be written: the exit code says so, whatever the reason."""
        self.write_error = message if self.write_error is None else f"{self.write_error}; {message}"
        self.exit_code = exitcodes.OUTPUT_ERROR

    def summary(self) -> str:
        """One line with the outcome, then the loop timing statistics and any notes."""
        lines = [f"run {self.status}: {self.reason}: {self.message} (exit code {self.exit_code})"]
        if self.write_error is not None:
            lines.append(f"error: the run's files are incomplete: {self.write_error}")
        if self.stats is not None:
            lines.append(self.stats.format())
        if self.log_path is not None:
            lines.append(f"time series: {self.log_path}")
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def as_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "stats"}
        d["out_dir"] = str(self.out_dir)
        d["log_path"] = None if self.log_path is None else str(self.log_path)
        d["stats"] = None if self.stats is None else asdict(self.stats)
        return d


@contextmanager
def collector_paused(collect: bool = True):
    """No garbage-collector pauses inside a control loop (which makes no reference cycles): the
    collector off until the loop ends (both run loops), after one full collection with
    ``collect`` (~20 ms with pinocchio and MuJoCo loaded: worth it before a robot's first tick,
    not before a short simulation)."""
    enabled = gc.isenabled()
    if collect:
        gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


Plan = tuple[list, list[tuple[int, int, int, int]]]  # (sources, pieces (source, offset, column, count))


def row_gather(scalar_columns: int | tuple[int, ...], *plans: Plan):
    """One log row's copy plan compiled (``vmdsl._kernel.Gather``): ``run(table, row, t, ...)``
    writes ``t`` and the scalars after it into the columns ``scalar_columns`` (one column: ``t``
    alone) and copies each plan's pieces from its sources, all in one C call. A piece
    ``(source, offset, column, count)`` copies ``count`` values of that plan's
    ``sources[source]`` from ``offset`` on into the row's columns from ``column`` on."""
    from vmdsl import _kernel

    columns = (scalar_columns,) if isinstance(scalar_columns, (int, np.integer)) else tuple(scalar_columns)
    sources, pieces = [], [(-1, j, column, 1) for j, column in enumerate(columns)]
    for plan_sources, plan_pieces in plans:
        pieces += [(src + len(sources), offset, column, count) for src, offset, column, count in plan_pieces]
        sources += plan_sources
    return _kernel.Gather(sources, np.array(pieces, dtype=np.int32).reshape(-1))


def mechanism_pieces(mech, source: int, slices: dict[str, slice]) -> list[tuple[int, int, int, int]]:
    """Copy plan rows for a mechanism's log groups (``mech.log_groups()``, from the column of
    ``mode`` on): runs of consecutive context indices."""
    idx = mech.log_index()
    start = slices["mode"].start
    pieces, i = [], 0
    while i < len(idx):
        j = i
        while j + 1 < len(idx) and idx[j + 1] == idx[j] + 1:
            j += 1
        pieces.append((source, int(idx[i]), start + i, j - i + 1))
        i = j + 1
    return pieces


def mechanism_plan(mech, ctx, slices: dict[str, slice]) -> Plan:
    """A compiled mechanism's part of a row's copy plan: from its context, the torque it asked
    for (``loop/tau_request``) and its log groups (what ``write_log`` fills)."""
    nq = mech.profile.nq
    return [ctx.buf], [(0, mech.lay["tau"], slices["loop/tau_request"].start, nq)] + mechanism_pieces(mech, 0, slices)


class _GroupWriter:
    """Hands each completed row group of a run's log to the log's part files (when the log
    streams; else nothing) and drops it from memory (:meth:`RunLog.take`, then
    :meth:`RunLog.write_chunk`: its after-run columns and its file): in the loop's own thread
    for a backend that does not run in real time (a simulation waits for it), in a thread of
    its own for a real-time one, so that a group's write (tens of ms for 10 s of rows) never
    delays a tick (the loop's thread only swaps the buffer). While that thread lives, the
    interpreter's switch interval is :data:`SWITCH_INTERVAL` [s]: the control thread gets the
    interpreter back within it when the robot's next state arrives. ``due``: the rows held at
    which a group is complete."""

    SWITCH_INTERVAL = 1e-4

    def __init__(self, log: RunLog, background: bool):
        self.log = log
        self.rows = log.group_rows
        self.due = self.rows if log.streaming else math.inf
        self._jobs: queue.SimpleQueue | None = None
        if log.streaming and background:
            self._jobs = queue.SimpleQueue()
            self._interval = sys.getswitchinterval()
            sys.setswitchinterval(self.SWITCH_INTERVAL)
            self._thread = threading.Thread(target=self._work, name="vmdsl-stream", daemon=True)
            self._thread.start()

    def push(self) -> int:
        """The rows held are complete: write the complete groups among them and drop them;
        the rows dropped (the loop's row counters move back by as many)."""
        if self._jobs is None:
            return self.log.flush()
        dropped = 0
        while (chunk := self.log.take()) is not None:
            self._jobs.put(chunk)
            dropped += len(chunk)
        return dropped

    def _work(self) -> None:
        while (chunk := self._jobs.get()) is not None:
            self.log.write_chunk(chunk)

    def close(self) -> None:
        """Wait for the groups handed over (the thread's end)."""
        if self._jobs is not None:
            self._jobs.put(None)
            self._thread.join()
            self._jobs = None
            sys.setswitchinterval(self._interval)


@dataclass(frozen=True)
class _Hooks:
    """What a simulation changes in the loop (see :func:`run`): the start checks, an outside
    stop request, the per-check and per-tick calls, the collection before the first tick, the
    loop statistics at the end."""

    start_checks: bool = True
    stop: object | None = None
    on_check: Callable[[float, object], None] | None = None
    on_tick: Callable[[float, np.ndarray, object], None] | None = None
    collect: bool = True
    on_start: Callable[[RunLog], None] | None = None
    loop_stats: bool = True


class _Stop(Exception):
    """Internal: the run ends for ``code`` (a key of REASONS) with a one-line message."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code
        self.message = message


class _StopSignals:
    """While active, SIGINT and SIGTERM only set ``flag[0]`` to the signal's name, so the
    loop stops the robot itself (main thread only; elsewhere signals cannot arrive)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, install: bool = True) -> None:
        self.flag: list[str | None] = [None]
        self._previous: dict = {}
        self._install = install  # False: the caller's handlers stay (vmdsl.stopsignals.StopRequests)

    def __enter__(self) -> "_StopSignals":
        if self._install and threading.current_thread() is threading.main_thread():
            def handler(signum, frame):
                self.flag[0] = "Ctrl-C (SIGINT)" if signum == signal.SIGINT else "SIGTERM"

            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, handler)
        return self

    def __exit__(self, *exc) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous = {}


class MechanismController:
    """A compiled mechanism (:class:`vmdsl.runtime.Mechanism`) as the loop's controller: it
    keeps the contexts the loop makes (``contexts[-1]`` is the one it ran on, for the switch
    log), logs ``extra_groups`` beyond the mechanism's own (columns the caller fills after the
    run, e.g. simulate's energy split) and hands the loop its row copy plan
    (:func:`mechanism_plan`)."""

    def __init__(self, mech, extra_groups: dict[str, int] | None = None):
        self.mech = mech
        self.profile = mech.profile
        self.reads_wrench = mech.reads_wrench  # measured.*: the loop passes the wrist wrench
        self.extra_groups = dict(extra_groups or {})
        self.contexts: list = []
        self.step, self.write_log = mech.step, mech.write_log
        self.stored_energy, self.robot_energy = mech.stored_energy, mech.robot_energy

    def new_context(self, q0):
        ctx = self.mech.new_context(q0)
        self.contexts.append(ctx)
        return ctx

    def log_groups(self) -> dict[str, int]:
        return {**self.mech.log_groups(), **self.extra_groups}

    def log_plan(self, ctx, slices: dict[str, slice]) -> "Plan":
        return mechanism_plan(self.mech, ctx, slices)


LOOP_GROUPS = ("t", "q", "dq", "tau", "wrench", "tau_ext")


def loop_groups(nq: int, has_wrench: bool, has_tau_ext: bool, monitor_energy: bool) -> dict[str, int]:
    """The loop's own log columns, before the controller's and the backend's: the time [s], the
    joint state [rad, rad/s], the torque sent [N*m], the wrist wrench and the external torque
    where the backend gives them, the controller's request ``loop/tau_request`` [N*m], the
    tick's timing ``loop/period``, ``loop/compute``, ``loop/controller``, ``loop/wall`` [s] and,
    with the energy monitor, ``safety/energy`` [J]."""
    groups = {"t": 1, "q": nq, "dq": nq, "tau": nq}
    if has_wrench:
        groups["wrench"] = 6
    if has_tau_ext:
        groups["tau_ext"] = nq
    groups.update({"loop/tau_request": nq, "loop/period": 1, "loop/compute": 1, "loop/controller": 1,
                   "loop/wall": 1})
    if monitor_energy:
        groups["safety/energy"] = 1
    return groups


def run(
    controller: Controller,
    backend: Backend,
    duration: float,
    out_dir: str | Path,
    *,
    limits: Limits | None = None,
    energy_bound: float = 10.0,
    max_deadline_misses: int | None = 50,
    miss_window: float = 1.0,
    period_deadline: float | None = None,
    compute_deadline: float | None = None,
    monitor_energy: bool = False,
    on_finish: Callable[[RunLog, RunResult], None] | None = None,
    out: TextIO | None = None,
    close_backend: bool = True,
    meta: dict | None = None,
    clock: Callable[[], float] = time.perf_counter,
    partial: tuple | None = None,
    start_checks: bool = True,
    stop: object | None = None,
    on_check: Callable[[float, object], None] | None = None,
    on_tick: Callable[[float, np.ndarray, object], None] | None = None,
    collect: bool = True,
    on_start: Callable[[RunLog], None] | None = None,
    loop_stats: bool = True,
) -> RunResult:
    """Run ``controller`` on ``backend`` for ``duration`` [s] of robot time.

    limits: safety limits (default: the controller's profile, :meth:`Limits.from_profile`);
    energy_bound: refuse to start if the controller's stored energy exceeds it [J] (and, with
    ``monitor_energy``, stop when it does during the run; logged as ``safety/energy``);
    max_deadline_misses: stop when more than this many ticks miss their deadline within any
    ``miss_window`` [s] (None: never); a tick misses its deadline when more than
    ``period_deadline`` [s] of robot time passed since the previous tick (a skipped robot
    cycle) or its compute time exceeds ``compute_deadline`` [s] (defaults: 1.5 and 1.0
    control periods, 1.5 ms / 1 ms at 1 kHz; see :class:`LoopStats`);
    on_finish: called as ``on_finish(log, result)`` after the log is saved, in every case;
    out: if given, the result summary and loop statistics are printed there;
    close_backend: close the backend at the end (else only stop it); meta: merged into the
    RunLog's metadata; clock: the wall clock [s] the loop times its ticks with (``loop/*``
    columns, deadline misses); tests pass a scripted one; partial: ``(folder, level[, final])``:
    stream the rows while running into ``folder`` as Parquet row groups, every column in float64,
    each with its after-run columns and then dropped from memory, and (``final``) append them at
    ``level`` to the file saved later (:meth:`vmdsl.runlog.RunLog.stream_to`; a kill loses at
    most the group being filled), in a thread of its own for a real-time backend (see
    :class:`_GroupWriter`); removed once the time series is saved.

    For a simulation (`vmdsl simulate`): ``out_dir`` None writes nothing (no time series, no
    traceback file: the caller writes the run's files, e.g. in ``on_finish``); ``start_checks``
    False refuses no start (state, stored energy, first torque: a simulated arm starts where
    its scene puts it and checks its own state); ``stop``: an active
    :class:`vmdsl.stopsignals.StopRequests` whose ``reason`` ends the run at the next check
    (every :data:`CHECK_TICKS` ticks; the loop then installs no signal handlers of its own);
    ``on_check(t, ctx)`` is called at each check (a progress bar), ``on_tick(t, row, ctx)`` after
    every tick (a live viewer), ``on_start(log)`` once the log exists (before connecting);
    ``collect`` False skips the garbage collection before the first tick (~20 ms, worth it only
    before a robot's); ``loop_stats`` False computes no :class:`LoopStats` (``result.stats`` and
    ``result.ticks`` stay unset: a simulation that reports its own speed; ~0.4 us per tick).

    Connects the backend if needed. Never raises for robot, controller or user events: the
    returned :class:`RunResult` says what happened.
    """
    runner = _Runner(
        controller,
        backend,
        float(duration),
        None if out_dir is None else Path(out_dir),
        limits=limits,
        energy_bound=float(energy_bound),
        max_deadline_misses=max_deadline_misses,
        miss_window=float(miss_window),
        period_deadline=period_deadline,
        compute_deadline=compute_deadline,
        monitor_energy=monitor_energy,
        meta=meta or {},
        clock=clock,
        partial=partial,
        hooks=_Hooks(start_checks, stop, on_check, on_tick, collect, on_start, loop_stats),
    )
    result = runner.execute(on_finish, close_backend)
    if out is not None:
        print(result.summary(), file=out, flush=True)
    return result


def wrist_wrench(st: RobotState) -> np.ndarray:
    """What a mechanism's ``measured.force`` / ``measured.torque`` read [N, N*m], world (base)
    axes: the wrench the tool exerts on the wrist, i.e. minus ``wrench_ext`` (the wrench the
    robot applies to the environment); zeros when the state carries none."""
    w = st.wrench_ext
    return np.zeros(6) if w is None else -np.asarray(w, dtype=float)


class _Runner:
    def __init__(self, controller, backend, duration, out_dir, *, limits, energy_bound,
                 max_deadline_misses, miss_window, period_deadline, compute_deadline,
                 monitor_energy, meta, clock, partial=None, hooks=None):
        self.controller = controller
        self.hooks = hooks or _Hooks()
        self.partial = partial
        self.writer: _GroupWriter | None = None
        self.backend = backend
        self.duration = duration
        self.out_dir = out_dir
        self.limits = limits
        self.energy_bound = energy_bound
        self.max_misses = max_deadline_misses
        self.miss_window = miss_window
        rate = float(getattr(backend, "rate", 1000.0))
        self.rate = rate
        self.period_deadline = 1.5 / rate if period_deadline is None else float(period_deadline)
        self.compute_deadline = 1.0 / rate if compute_deadline is None else float(compute_deadline)
        self.monitor_energy = monitor_energy
        self.meta = meta
        self.clock = clock
        self.log: RunLog | None = None
        self.ctx = None
        self.started = False
        self.initial_energy: float | None = None
        self.t_last = 0.0

    # -- orchestration -------------------------------------------------------------------

    def execute(self, on_finish, close_backend: bool) -> RunResult:
        stop: _Stop
        try:
            if self.out_dir is not None:
                self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            stop = _Stop("bad_config", f"cannot create the output directory {self.out_dir}: {exc}")
            return self._finish(stop, on_finish)
        with _StopSignals(install=self.hooks.stop is None) as signals:
            try:
                self._prepare()
                if self.hooks.on_start is not None:
                    self.hooks.on_start(self.log)
                self._connect(signals)
                self._preflight(signals)
                self._loop(signals)
                stop = _Stop("completed", f"ran {self.duration:g} s")
            except _Stop as exc:
                stop = exc
            except BackendError as exc:  # a simulated arm names its own reason (a reflex, ...)
                reason = getattr(exc, "reason", None)
                stop = _Stop(reason if reason in REASONS else exc.kind, exc.message)
            except KeyboardInterrupt:
                stop = _Stop("interrupted", f"interrupted by Ctrl-C at t={self.t_last:.3f} s")
            except Exception as exc:  # a bug here must still stop the robot
                path = self._write_traceback()
                stop = _Stop(
                    "internal_error",
                    f"{type(exc).__name__}: {_first_line(exc)} (traceback in {path})",
                )
            finally:
                self._stop_backend(close_backend)
            # Still inside _StopSignals: no moment between the safe stop and the flush where a
            # signal could raise; while the files are written, signals are held off.
            with holding_signals():
                return self._finish(stop, on_finish)

    def _stop_backend(self, close_backend: bool) -> None:
        try:
            self.backend.stop()
            if close_backend:
                self.backend.close()
        except Exception:  # Backend.stop/close must not raise; guard anyway
            pass

    def _prepare(self) -> None:
        c, b = self.controller, self.backend
        if not isinstance(c, Controller):
            raise _Stop(
                "bad_config", f"{type(c).__name__} does not implement the Controller protocol"
            )
        profile = c.profile
        if profile.nq != b.nq:
            raise _Stop(
                "bad_config",
                f"the controller's robot {profile.name!r} has {profile.nq} joints, "
                f"the backend {b.nq}",
            )
        if getattr(c, "reads_wrench", False) and not getattr(b, "has_wrench", False):
            raise _Stop(
                "bad_config",
                "the mechanism reads the wrist wrench (measured.force, measured.torque), but "
                f"the backend {type(b).__name__} gives none",
            )
        if self.limits is None:
            self.limits = Limits.from_profile(profile)
        problem = self.limits.check(b.nq)
        if problem:
            raise _Stop("bad_config", problem)
        if not self.duration >= 0:
            raise _Stop("bad_config", f"duration must be >= 0 [s], got {self.duration}")
        if not self.energy_bound >= 0:
            raise _Stop("bad_config", f"energy_bound must be >= 0 [J], got {self.energy_bound}")
        groups = loop_groups(b.nq, b.has_wrench, b.has_tau_ext, self.monitor_energy)
        try:
            extra = dict(c.log_groups())
        except Exception as exc:
            raise self._controller_fault(exc, "in log_groups()") from None
        for name, width in extra.items():
            if name in groups or name in LOOP_GROUPS or name.startswith(("loop/", "safety/")):
                raise _Stop(
                    "bad_config", f"controller log group {name!r} clashes with the loop's columns"
                )
            if int(width) < 1:
                raise _Stop("bad_config", f"controller log group {name!r} has width {width}")
        groups.update(extra)
        own = dict(b.log_groups()) if hasattr(b, "log_groups") else {}  # a plant's contact, knife, food
        for name in own:
            if name in groups:
                raise _Stop("bad_config", f"backend log group {name!r} clashes with the loop's or the "
                            "controller's columns")
        groups.update(own)
        ticks = self.duration * self.rate
        # a simulated backend's clock is exact: its ticks and the row a reflex adds; a robot's drifts
        rows = int(min(math.ceil(ticks) + 2 if not b.realtime else ticks * 1.2 + 64, MAX_PREALLOCATED_ROWS))
        if self.partial is not None:  # a streaming log holds one row group (RunLog.stream_to)
            rows = min(rows, ROW_GROUP_ROWS + SLACK_ROWS)
        self.log = RunLog(groups, capacity=rows)
        filler = getattr(b, "after_run_chunk", None)
        if filler is not None:  # the columns computed from the logged states (a plant's kinematics)
            self.log.fillers.append(filler)
        self.log.meta.update(
            {
                "source": "vmdsl.hardware",
                "robot": profile.name,
                "joint_names": list(profile.joint_names),
                "backend": b.describe(),
                "duration": self.duration,
                "limits": {k: v for k, v in asdict(self.limits).items()},
                "energy_bound": self.energy_bound,
                "deadlines": {
                    "period": self.period_deadline,
                    "compute": self.compute_deadline,
                    "max_misses": self.max_misses,
                    "window": self.miss_window,
                },
                **self.meta,
            }
        )
        if self.partial is not None:
            try:
                self.log.stream_to(*self.partial)
            except OSError as exc:  # the run goes on; the complete file is still written at the end
                self.log.stream_error = f"streaming did not start: {exc.strerror or exc}"

    def _connect(self, signals: _StopSignals) -> None:
        b = self.backend
        if not b.connected:
            started = time.monotonic()
            b.connect(interrupted=lambda: signals.flag[0])
            if signals.flag[0]:
                where = b.describe().get("hostname")
                raise _Stop(
                    "interrupted",
                    f"interrupted by {signals.flag[0]} while connecting"
                    f"{f' to {where}' if where else ''} ({time.monotonic() - started:.1f} s)",
                )
            if not b.connected:
                raise BackendError("connect_failed", f"{type(b).__name__}.connect() returned unconnected")
        if signals.flag[0]:
            raise _Stop("interrupted", f"interrupted by {signals.flag[0]} before the start")

    def _preflight(self, signals: _StopSignals) -> None:
        c, b, lim = self.controller, self.backend, self.limits
        names = c.profile.joint_names
        st = b.read_state()
        q0 = np.array(st.q, dtype=float)
        dq0 = np.array(st.dq, dtype=float)
        if not self.hooks.start_checks:  # a simulation: its arm starts where the scene puts it
            try:
                self.ctx = c.new_context(q0)
            except Exception as exc:
                raise self._controller_fault(exc, "while creating its context") from None
            return
        if q0.shape != (b.nq,) or not (np.isfinite(q0).all() and np.isfinite(dq0).all()):
            raise _Stop(
                "initial_state",
                f"the robot's start state is not finite: q={np.array2string(q0, precision=3)}, "
                f"dq={np.array2string(dq0, precision=3)}",
            )
        problem = position_problem(q0, lim, names) or velocity_problem(dq0, lim, names)
        if problem:
            raise _Stop("initial_state", f"at the start, {problem}")
        try:
            self.ctx = c.new_context(q0)
            energy = float(_energy_bound_of(c)(self.ctx))
        except Exception as exc:
            raise self._controller_fault(exc, "while creating its context") from None
        self.initial_energy = energy
        if not math.isfinite(energy) or energy > self.energy_bound:
            raise _Stop(
                "initial_energy",
                f"initial stored energy {energy:.3g} J exceeds the bound {self.energy_bound:g} J; "
                "start closer to the mechanism's rest pose or raise energy_bound",
            )
        try:
            probe = c.new_context(q0)
            extra = (np.zeros(6),) if getattr(c, "reads_wrench", False) else ()
            tau0 = np.asarray(c.step(probe, 0.0, q0.copy(), dq0.copy(), *extra), dtype=float)
        except Exception as exc:
            raise self._controller_fault(exc, "on the first step") from None
        if tau0.shape != (b.nq,):
            raise _Stop(
                "controller_error",
                f"controller returned a torque of shape {tau0.shape}, expected ({b.nq},)",
            )
        if not np.isfinite(tau0).all():
            raise _Stop(
                "initial_torque",
                f"the first torque is not finite: {np.array2string(tau0, precision=3)}",
            )
        over = np.abs(tau0) > lim.tau_max
        if over.any():
            j = int(np.argmax(over))
            raise _Stop(
                "initial_torque",
                f"the first torque on {names[j]} is {tau0[j]:.3g} N*m, above its limit "
                f"{lim.tau_max[j]:g} N*m",
            )
        if signals.flag[0]:
            raise _Stop("interrupted", f"interrupted by {signals.flag[0]} before the start")

    # -- the real-time part ---------------------------------------------------------------

    def _loop(self, signals: _StopSignals) -> None:
        """The ticks up to ``duration``: :meth:`_loop_simulated` for a backend that is not real
        time (a simulated plant) when the C gather fills its rows and neither the energy monitor,
        a deadline-miss limit nor a per-tick hook is on (`vmdsl simulate` but with a live viewer,
        `vmdsl run --backend mujoco`), else :meth:`_loop_checked`; the two log the same values
        and stop for the same reasons. The two are written out (not one tick function both
        call): a call per tick costs what the simulated one saves."""
        simple = self.max_misses is None and not self.monitor_energy and self.hooks.on_tick is None
        if not self.backend.realtime and simple:
            sl = self.log.slices
            gather = self._row_gather((sl["t"].start, sl["loop/controller"].start))
            if gather is not None:
                return self._loop_simulated(signals, gather.run)
        return self._loop_checked(signals)

    def _loop_checked(self, signals: _StopSignals) -> None:
        """Every check on every tick (a real robot's loop; any backend and controller)."""
        b, c, log = self.backend, self.controller, self.log
        read, write = b.read_state, b.write_torque
        step, write_log, energy_of = c.step, c.write_log, _energy_bound_of(c)
        reads_wrench = getattr(c, "reads_wrench", False)
        new_row = log.new_row
        perf = self.clock
        nq = b.nq
        out_of_range, limit_torque = self._checks()
        applied = np.zeros(nq)  # the torque sent last, limited in place each tick
        sl = log.slices
        s_q, s_dq, s_tau, s_req = sl["q"], sl["dq"], sl["tau"], sl["loop/tau_request"]
        i_t, i_per, i_cmp, i_ctl, i_wall = (
            sl[name].start
            for name in ("t", "loop/period", "loop/compute", "loop/controller", "loop/wall")
        )
        s_w = sl.get("wrench")
        s_te = sl.get("tau_ext")
        i_e = sl["safety/energy"].start if "safety/energy" in sl else None
        monitor, bound = self.monitor_energy, self.energy_bound
        pd, cd = self.period_deadline, self.compute_deadline
        max_misses = self.max_misses
        window = self.miss_window
        ring = [-math.inf] * ((max_misses or 0) + 1)
        ring_i = 0
        duration = self.duration
        flag = signals.flag
        shape = (nq,)
        ctx = self.ctx
        gather = self._row_gather((i_t,))
        fill = gather.run if gather is not None else None
        # with it, the torque sent is copied in C too (after the send)
        put_tau = row_gather(i_t, ([applied], [(0, 0, s_tau.start, nq)])).run if fill is not None else None
        writer = self.writer = _GroupWriter(log, background=b.realtime)
        due = writer.due  # the row count at which the next row group is complete
        hooks = self.hooks
        on_tick = hooks.on_tick
        check = 1 if (hooks.stop is not None or hooks.on_check is not None) else math.inf  # the next row count to check at

        with collector_paused(hooks.collect):
            wall0 = self._start(flag)
            t0 = None
            last_tick = None
            t_prev = 0.0
            while True:
                if flag[0]:
                    raise _Stop("interrupted", f"interrupted by {flag[0]} at t={self.t_last:.3f} s")
                st = read()
                tick = perf()
                q, dq = st.q, st.dq
                if t0 is None:
                    t0 = st.t
                t = st.t - t0
                self.t_last = t
                k = log.n  # the row of this tick
                row = log.data[k] if k < len(log.data) else new_row()  # new_row() without its call when there is room
                log.n = k + 1
                if fill is None:
                    row[i_t] = t
                    row[s_q] = q
                    row[s_dq] = dq
                    if out_of_range(row[s_q], row[s_dq]) >= 0:  # the logged copies; NaN too
                        raise self._state_fault(q, dq, t)
                elif out_of_range(q, dq) >= 0:  # the backend's own arrays, copied below
                    raise self._bad_state(k, t, q, dq)

                c0 = perf()
                try:
                    if reads_wrench:  # measured.*: what the tool exerts on the wrist, the opposite
                        req = step(ctx, t, q, dq, wrist_wrench(st))  # of the robot's push
                    else:
                        req = step(ctx, t, q, dq)
                except Exception as exc:
                    raise self._controller_fault(exc, f"at t={t:.3f} s") from None
                c1 = perf()
                row[i_ctl] = c1 - c0
                if getattr(req, "shape", None) != shape:
                    raise self._shape_fault(req, t)
                if fill is None:
                    row[s_req] = req
                    treq = row[s_req]
                else:  # one C call: t, the state, the request and the columns of backend and controller
                    fill(log.data, k, t)
                    treq = req
                if t < duration:  # the last tick logs its state and request, and sends nothing (the stop follows)
                    if limit_torque(treq, applied) >= 0:  # clipped, then rate-limited, in place
                        raise self._torque_fault(treq, t)
                    try:
                        write(applied)
                    except BackendError as exc:
                        self._log_moved(exc, fill, t0)
                        raise
                done = perf()

                compute = done - tick
                period = 0.0 if last_tick is None else tick - last_tick
                if put_tau is None:
                    row[s_tau] = applied
                else:
                    put_tau(log.data, k, t)
                row[i_cmp] = compute
                row[i_wall] = tick - wall0
                if last_tick is not None:
                    row[i_per] = period
                last_tick = tick
                if fill is None:
                    if s_w is not None and st.wrench_ext is not None:  # the wrench on the wrist, as simulate logs it
                        np.negative(st.wrench_ext, out=row[s_w])
                    if s_te is not None and st.tau_ext is not None:
                        row[s_te] = st.tau_ext
                if monitor:
                    try:
                        energy = energy_of(ctx)
                    except Exception as exc:
                        where = f"in stored_energy() at t={t:.3f} s"
                        raise self._controller_fault(exc, where) from None
                    row[i_e] = energy
                    if not energy <= bound:
                        raise _Stop(
                            "energy_bound",
                            f"stored energy {energy:.3g} J exceeds the bound {bound:g} J at "
                            f"t={t:.3f} s",
                        )
                if fill is None:
                    try:
                        write_log(ctx, row, sl)
                    except Exception as exc:
                        raise self._controller_fault(exc, f"in write_log() at t={t:.3f} s") from None

                # A miss: the compute took too long, or a robot cycle passed without a new
                # torque (the robot clock advanced more than period_deadline since the
                # previous tick). A late state that skipped no cycle is the robot's delay.
                robot_dt = t - t_prev
                t_prev = t
                if (robot_dt > pd or compute > cd) and max_misses is not None:
                    ring[ring_i] = tick
                    ring_i = (ring_i + 1) % len(ring)
                    if tick - ring[ring_i] <= window:
                        raise _Stop(
                            "deadline_misses",
                            f"{max_misses + 1} deadline misses within {window:g} s at "
                            f"t={t:.3f} s (last: {1e3 * robot_dt:.0f} ms of robot time since the "
                            f"previous tick, compute {1e3 * compute:.2f} ms)",
                        )
                if on_tick is not None:
                    on_tick(t, row, ctx)
                if log.n >= due:  # a row group complete: to timeseries.partial, out of memory
                    check -= writer.push()
                if log.n >= check:  # every CHECK_TICKS ticks, from the first on
                    check += CHECK_TICKS
                    self._checkpoint(t, None)
                if t >= duration:
                    return

    def _row_gather(self, scalar_columns: tuple[int, ...]):
        """The row's copy plan in C (:func:`row_gather`, its scalars into ``scalar_columns``, the
        time first) when the backend offers one for its columns (``log_plan(slices)``: a
        simulated plant) and the controller is a compiled mechanism (its ``log_plan(ctx,
        slices)``, or :func:`mechanism_plan`); else None (the loop writes the row's values one by
        one and calls ``write_log``)."""
        b, c, sl = self.backend, self.controller, self.log.slices
        backend_plan = getattr(b, "log_plan", None)
        if backend_plan is None or getattr(b, "has_tau_ext", False):
            return None
        controller_plan = getattr(c, "log_plan", None)
        if controller_plan is None and hasattr(c, "log_index") and hasattr(self.ctx, "buf"):
            return row_gather(scalar_columns, backend_plan(sl), mechanism_plan(c, self.ctx, sl))
        if controller_plan is None:
            return None
        return row_gather(scalar_columns, backend_plan(sl), controller_plan(self.ctx, sl))

    def _loop_simulated(self, signals: _StopSignals, fill) -> None:
        """:meth:`_loop_checked`'s ticks for a backend that is not real time, whose rows the C
        gather ``fill`` writes (``fill(table, row, t, controller_time)``): the same checks on
        every tick and the same log, with less Python per tick: the loop's timing columns
        written by the same C calls as the row's values (no row view, no per-value writes), and
        the stop signals looked at with the stop requests every :data:`CHECK_TICKS` ticks (a
        simulated tick takes ~50 us: a signal ends the run within ~10 ms). The backend's clock
        starts at its state before the first tick (a simulated backend does not move between
        two reads). No energy monitor, no deadline-miss limit and no ``on_tick`` (their per-tick
        calls are :meth:`_loop_checked`'s)."""
        b, c, log = self.backend, self.controller, self.log
        read, write, step = b.read_state, b.write_torque, c.step
        reads_wrench = getattr(c, "reads_wrench", False)
        new_row, perf, nq, ctx = log.new_row, self.clock, b.nq, self.ctx
        out_of_range, limit_torque = self._checks()
        applied = np.zeros(nq)  # the torque sent last, limited in place each tick
        sl = log.slices
        # after the send, one C call: the torque sent and the tick's compute time, wall-clock start and period
        put_tau = row_gather((sl["loop/compute"].start, sl["loop/wall"].start, sl["loop/period"].start),
                             ([applied], [(0, 0, sl["tau"].start, nq)])).run
        writer = self.writer = _GroupWriter(log, background=False)
        due, check = writer.due, 1  # the row counts of the next complete row group and the next check
        duration, shape, flag = self.duration, (nq,), signals.flag
        table = log.data
        rows = len(table)

        with collector_paused(self.hooks.collect):
            wall0 = self._start(flag)
            t0 = read().t
            last_tick = math.nan  # the first tick has no period
            try:
                while True:
                    st = read()
                    tick = perf()
                    t = st.t - t0
                    self.t_last = t
                    k = log.n  # the row of this tick
                    if k == rows:  # the table is full: new_row grows it
                        new_row()
                        table = log.data
                        rows = len(table)
                    else:
                        log.n = k + 1
                    q, dq = st.q, st.dq
                    if out_of_range(q, dq) >= 0:
                        raise self._bad_state(k, t, q, dq)
                    c0 = perf()
                    try:
                        req = step(ctx, t, q, dq, wrist_wrench(st)) if reads_wrench else step(ctx, t, q, dq)
                    except Exception as exc:
                        raise self._controller_fault(exc, f"at t={t:.3f} s") from None
                    c1 = perf()
                    if getattr(req, "shape", None) != shape:
                        raise self._shape_fault(req, t)
                    fill(table, k, t, c1 - c0)  # t, the state, the request, the columns of backend and controller
                    if t < duration:  # the last tick logs its state and request, and sends nothing
                        if limit_torque(req, applied) >= 0:
                            raise self._torque_fault(req, t)
                        write(applied)
                    done = perf()
                    put_tau(table, k, done - tick, tick - wall0, tick - last_tick)
                    last_tick = tick
                    if log.n >= due:  # a row group complete: to timeseries.partial, out of memory
                        check -= writer.push()
                        table = log.data
                        rows = len(table)
                    if log.n >= check:  # every CHECK_TICKS ticks, from the first on
                        check += CHECK_TICKS
                        self._checkpoint(t, flag)
                    if t >= duration:
                        return
            except BackendError as exc:  # from the send (a state read's error has nothing moved)
                self._log_moved(exc, fill, t0, math.nan)
                raise

    # -- what both loops share ------------------------------------------------------------

    def _checks(self) -> tuple:
        """The one safety policy's per-tick checks (:class:`vmdsl.safety.Guard`), each one C
        call without a Python frame: ``state(q, dq)`` (-1, or the first joint out of range) and
        ``limit(cmd, applied)`` (-1, or the first non-finite command)."""
        bounds = Guard(self.limits, 1.0 / self.rate).bounds
        return bounds.state, bounds.limit

    def _start(self, flag: list) -> float:
        """Torque control on, unless a stop signal came first; the wall clock at the start [s]."""
        if flag[0]:
            raise _Stop("interrupted", f"interrupted by {flag[0]} before the start")
        self.backend.start_torque_control()
        self.started = True
        return self.clock()

    def _checkpoint(self, t: float, flag: list | None) -> None:
        """Every :data:`CHECK_TICKS` ticks: the stop signals (``flag``; None: the loop looks at
        them every tick), the ``on_check`` hook and an outside stop request (none after the
        last tick: the run is complete)."""
        hooks = self.hooks
        if flag is not None and flag[0] and t < self.duration:
            raise _Stop("interrupted", f"interrupted by {flag[0]} at t={t:.3f} s")
        if hooks.on_check is not None:
            hooks.on_check(t, self.ctx)
        if hooks.stop is not None and hooks.stop.reason and t < self.duration:
            raise _Stop("interrupted", f"interrupted by {hooks.stop.reason} at t = {t:.3f} s")

    def _bad_state(self, k: int, t: float, q: np.ndarray, dq: np.ndarray) -> _Stop:
        """A state that failed the per-tick check, logged in row ``k`` (the C gather would have
        copied it), and the reason."""
        sl = self.log.slices
        row = self.log.data[k]
        row[sl["t"].start], row[sl["q"]], row[sl["dq"]] = t, q, dq
        return self._state_fault(row[sl["q"]], row[sl["dq"]], t)

    def _shape_fault(self, req, t: float) -> _Stop:
        return _Stop("controller_error", f"controller returned {type(req).__name__} of shape "
                     f"{getattr(req, 'shape', '?')} at t={t:.3f} s, expected ({self.backend.nq},)")

    def _torque_fault(self, req: np.ndarray, t: float) -> _Stop:
        return _Stop("nonfinite_torque", f"controller returned a non-finite torque at t={t:.3f} s: "
                     f"{np.array2string(req, precision=3)}")

    def _log_moved(self, exc: BackendError, fill, t0: float, *more: float) -> None:
        """After a send that failed once the robot had moved (``exc.moved``: a simulated arm's
        reflex), one more row with the state it stopped at (``fill``: the rows' C gather, None:
        none; ``more``: its scalars after the time)."""
        if getattr(exc, "moved", False) and fill is not None:
            after = self.backend.read_state()
            self.log.new_row()
            fill(self.log.data, self.log.n - 1, after.t - t0, *more)
            self.t_last = after.t - t0

    def _state_fault(self, q: np.ndarray, dq: np.ndarray, t: float) -> _Stop:
        """The reason a state failed the per-tick check (slow path, only on failure)."""
        guard = Guard(self.limits, 1.0 / self.rate)
        problem = guard.state_problem(q, dq, self.controller.profile.joint_names)
        if problem is None or problem.joint is None:  # not finite
            state = f"q={np.array2string(q, precision=3)}, dq={np.array2string(dq, precision=3)}"
            return _Stop("nonfinite_state", f"non-finite robot state at t={t:.3f} s: {state}")
        return _Stop(problem.reason, f"at t={t:.3f} s, {problem.message}")

    # -- faults and the end -------------------------------------------------------------

    def _controller_fault(self, exc: Exception, where: str) -> _Stop:
        reason, message = controller_fault(exc, where)
        if reason == "unstable":  # no traceback needed
            return _Stop(reason, message)
        path = self._write_traceback()
        saved = f" (traceback in {path})" if self.out_dir is not None else ""
        return _Stop(reason, message + saved)

    def _write_traceback(self) -> Path | str:
        from vmdsl.outputs import write_text

        if self.out_dir is None:  # kept for the caller (RunResult.traceback)
            self.traceback = traceback.format_exc()
            return "<no output folder>"
        path = self.out_dir / TRACEBACK_NAME
        try:
            return write_text(path, traceback.format_exc())
        except OSError:
            return "<not saved>"

    def _result(self, stop: _Stop) -> RunResult:
        info = REASONS[stop.code]
        status = info.status
        if not self.started and status == "stopped":
            status = "refused"
        return RunResult(
            status=status,
            reason=stop.code,
            message=stop.message,
            exit_code=info.exit_code,
            out_dir=self.out_dir,
            initial_energy=self.initial_energy,
        )

    def _finish(self, stop: _Stop, on_finish) -> RunResult:
        result = self._result(stop)
        result.traceback = getattr(self, "traceback", None)
        log = self.log
        if log is None:  # refused before the log existed: an empty log with the base columns
            nq = getattr(self.backend, "nq", 7)
            log = RunLog({"t": 1, "q": nq, "dq": nq, "tau": nq}, capacity=1)
            self.log = log
        if self.writer is not None:
            self.writer.close()
        log.finish()  # the rows since the last complete group: their after-run columns, their part
        for error in log.fill_errors:
            result.notes.append(f"could not compute the backend's columns after the run: {error}")
        if len(log) and self.limits is not None and self.hooks.loop_stats:
            try:
                result.stats = LoopStats.from_log(
                    log, self.limits, self.rate, self.period_deadline, self.compute_deadline
                )
            except Exception as exc:
                result.notes.append(f"could not compute loop statistics: {exc}")
        if result.stats is not None:
            result.ticks = result.stats.ticks
        t = log["t"] if len(log) else np.zeros(0)
        t = t[np.isfinite(t)]
        result.t_end = float(t[-1]) if t.size else 0.0
        log.events.append(
            {"kind": "stop", "t": result.t_end, "reason": result.reason, "message": result.message}
        )
        log.meta["result"] = result.as_dict()
        from vmdsl.outputs import describe_error, save_log

        try:
            if self.out_dir is not None:
                result.log_path = save_log(log, self.out_dir / TIMESERIES_NAME)
        except Exception as exc:  # the run's data is lost: an error, not a note
            result.fail_to_write(f"could not save {self.out_dir / TIMESERIES_NAME}: {describe_error(exc)}")
        else:
            if self.partial is not None and result.log_path is not None:
                log.retire_parts(self.partial[0])
        if on_finish is not None:
            try:
                on_finish(log, result)
            except (Exception, KeyboardInterrupt) as exc:  # on_finish writes the rest of the files
                result.fail_to_write(f"on_finish failed: {type(exc).__name__}: {_first_line(exc)}")
        return result


def controller_fault(exc: Exception, where: str) -> tuple[str, str]:
    """The stop reason and message for a controller that raised ``exc`` ``where`` ("at t=1.234
    s", "in write_log() at t=..."): ``unstable`` for :class:`vmdsl.runtime.UnstableError`,
    whose message names the mass and the time already, else ``controller_error``."""
    if getattr(exc, "reason", None) == "unstable":
        return "unstable", _first_line(exc)
    return "controller_error", f"controller raised {type(exc).__name__}: {_first_line(exc)} {where}"


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__


__all__ = [
    "Limits",
    "LoopStats",
    "MechanismController",
    "REASONS",
    "RunResult",
    "StopReason",
    "TIMESERIES_NAME",
    "run",
]


def _energy_bound_of(controller):
    """What ``energy_bound`` limits: the energy that can do work on the robot
    (``robot_energy``: the springs but the followers, whose reference transitions book
    hundreds of joules the arm never feels), or ``stored_energy`` for a controller without it."""
    return getattr(controller, "robot_energy", None) or controller.stored_energy
