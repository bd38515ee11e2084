"""`vmdsl simulate`: a compiled mechanism on the MuJoCo plant of a scene, with the paper's
metrics, a columnar time series and a rerun recording.

A mechanism without a robot (``switching_1dof.vm``) is simulated alone: its virtual masses are
the whole system.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from . import exitcodes
from .exitcodes import UserError
from .hardware.loop import collector_paused
from .runlog import DEFAULT_LOG_LEVEL, RunLog, check_log_size, column_type
from .stopsignals import StopRequests

#: Seeds of the sensor noise: numpy's generators take any non-negative integer; we keep
#: them to 32 bits so a seed is the same number in every tool that reads metrics.json.
SEED_RANGE = (0, 2**32 - 1)
LOOPS = ("auto", "c", "python")  # what ticks a run with a robot (simulate's ``loop``, --loop)
LIVE_REFUSAL = "a live viewer (fed from the Python loop every tick)"  # why --live runs in Python


@dataclass
class SimResult:
    """The outcome of :func:`simulate`. status: completed | fault | no_cycles | interrupted;
    reason: a short key (``joint_velocity_limit``, ``non_finite``, ...), message: one line;
    write_errors: files of ``out_dir`` that could not be written (one line each)."""

    status: str
    reason: str
    message: str
    log: RunLog
    duration: float  # simulated [s]
    wall: float  # [s]
    metrics: object | None = None  # vmdsl.sim.metrics.CuttingMetrics
    out_dir: Path | None = None
    files: dict[str, Path] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)  # [s] e.g. "post": the kinematics after the loop
    write_errors: list[str] = field(default_factory=list)
    section: float | None = None  # the Poincare section q1 [rad] of the analyses (vmdsl.analysis)
    food: dict | None = None  # the cutting model's report (FoodState.report()) when the scene has food
    loop: str = "python"  # what ticked it: "c" (vmdsl.batch.run_c) or "python" (the run loop)

    @property
    def ok(self) -> bool:
        return self.status == "completed" and not self.write_errors

    @property
    def exit_code(self) -> int:
        """The process exit code (:mod:`vmdsl.exitcodes`): a failed write first, then the
        reason the run ended."""
        return exitcodes.OUTPUT_ERROR if self.write_errors else exitcodes.code_of(self.reason)

    @property
    def realtime_factor(self) -> float:
        return self.duration / self.wall if self.wall > 0 else float("inf")


class Progress:
    """What a run is doing, on one terminal line redrawn in place (nothing at all on a pipe or a
    file): the set-up stages with their elapsed time (``stage``), the bar while simulating
    (``update``), then the write phase. Every redraw returns to the line's start and clears to
    its end, so a shorter text never leaves the tail of a longer one; a background thread
    redraws every ``interval`` [s] so that a long stage still shows its time passing.

    total: the simulated duration the bar runs to [s]; stream: the terminal (stderr).
    Use as a context manager, or call :meth:`close` (it clears the line)."""

    def __init__(self, total: float = 0.0, stream: TextIO | None = None, *, interval: float = 0.2):
        self.total, self.stream, self.interval = total, stream, interval
        self.enabled = stream is not None and hasattr(stream, "isatty") and stream.isatty()
        self._text, self._since, self._t, self._extra = "", time.perf_counter(), None, ""
        self._sim_start = None
        self._drawn = False  # the progress line is on the screen
        self._paused = False  # another writer left a line unfinished: do not draw over it
        self._lock = threading.RLock()
        self._done = threading.Event()
        self._thread = None
        if self.enabled:
            self._thread = threading.Thread(target=self._tick, name="vmdsl-progress", daemon=True)
            self._thread.start()

    def stage(self, text: str) -> None:
        """A new stage (``compiling rock_chop.vm``): shown at once, with its elapsed time."""
        self._text, self._since, self._t = text, time.perf_counter(), None
        self._draw()

    def update(self, t: float, extra: str = "") -> None:
        """The simulated time ``t`` [s] reached (and a note, e.g. the mode): the bar's state,
        drawn by the next redraw (cheap enough for the simulation loop)."""
        first = self._t is None
        if first:
            self._sim_start = time.perf_counter()
        self._t, self._extra = t, extra
        if first:  # the bar replaces the set-up stage at once
            self._draw()

    def println(self, text: str) -> None:
        """A line that stays (``output: runs/...``) above the progress line."""
        if self.stream is None:
            return
        with self._lock:
            self._clear()
            self.stream.write(text + "\n")
            self.stream.flush()
        self._draw()

    def _clear(self) -> None:
        if self._drawn:
            self.stream.write("\r\x1b[K")
            self._drawn = False

    @contextmanager
    def above(self):
        """While inside, anything printed to ``sys.stderr`` (an error, a note) appears on lines
        of its own above the progress line, as :meth:`println` does."""
        if not self.enabled:
            yield self
            return
        real = sys.stderr
        sys.stderr = _Above(self, real)
        try:
            yield self
        finally:
            sys.stderr = real

    def line(self) -> str:
        """The text of the progress line now."""
        now = time.perf_counter()
        if self._t is None:
            return f"{self._text} ... {now - self._since:.1f} s"
        t = self._t
        frac = min(t / self.total, 1.0) if self.total > 0 else 1.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        wall = now - (self._sim_start or now)
        rtf = f"{t / wall:5.1f}x real time" if wall > 0.05 else " " * 14
        return f"simulating [{bar}] {t:6.2f}/{self.total:.2f} s  {rtf}  {self._extra}".rstrip()

    def _draw(self) -> None:
        if not self.enabled or self._done.is_set():
            return
        import shutil

        width = shutil.get_terminal_size((100, 24)).columns - 1  # never wrap: \r must reach the line's start
        with self._lock:
            if self._paused or (self._t is None and not self._text):
                return
            self.stream.write("\r" + self.line()[:width] + "\x1b[K")
            self.stream.flush()
            self._drawn = True

    def _tick(self) -> None:
        while not self._done.wait(self.interval):
            try:
                self._draw()
            except (OSError, ValueError):  # the terminal went away: stop drawing
                return

    def close(self) -> None:
        """Stop redrawing and clear the line."""
        if self._done.is_set():
            return
        self._done.set()
        if self._thread is not None:
            self._thread.join()
        if self.enabled:
            with self._lock:
                self._clear()
                self.stream.flush()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Above:
    """``sys.stderr`` while a :class:`Progress` shows: each write first clears the progress
    line; the line is drawn again once the text ends a line."""

    def __init__(self, progress: Progress, real: TextIO):
        self._progress, self._real = progress, real

    def write(self, text: str) -> int:
        p = self._progress
        with p._lock:
            p._clear()
            n = self._real.write(text)
            p._paused = not text.endswith("\n")
        return n

    def __getattr__(self, name):  # flush, isatty, encoding, fileno: the terminal's
        return getattr(self._real, name)


def as_progress(progress, total: float) -> tuple[Progress, bool]:
    """``progress`` (a :class:`Progress`, a stream or None) as a Progress running to ``total``
    [s], and whether it was made here (then the caller closes it)."""
    if isinstance(progress, Progress):
        progress.total = total
        return progress, False
    return Progress(total, progress), True


def simulate(mech, scene=None, duration: float = 20.0, *, seed: int = 0, out_dir: Path | None = None,
             record: bool = True, live: bool | str = False, cut_mode: str | None = None,
             progress: "Progress | TextIO | None" = None, meta: dict | None = None, force: bool = False,
             stop: StopRequests | None = None, analyses: tuple[str, ...] | None = None,
             log_level: str = DEFAULT_LOG_LEVEL, loop: str = "auto") -> SimResult:
    """Run ``mech`` (a compiled :class:`vmdsl.runtime.Mechanism`) for ``duration`` [s] on
    ``scene`` (a :class:`vmdsl.sim.scene.Scene`; ignored without a robot). ``cut_mode``
    names the cutting phase for the metrics (default: a mode called ``cut``, if any).
    ``analyses``: the task analyses to run (names of :data:`vmdsl.analysis.ANALYSES`; None: the
    scene's ``analyses``).

    out_dir: the run's folder, opened as a :class:`vmdsl.outputs.RunFolder` (checked, locked,
    marked) before the run; it must be new or empty, or hold an earlier run and ``force``. Bad
    arguments, a scene without a start pose and an unusable folder raise
    :class:`vmdsl.exitcodes.UserError` (or :class:`vmdsl.sim.scene.SceneError`) before the run.
    Never raises for a physical fault: the result says what happened and keeps everything
    logged up to it. ``stop``: an active :class:`vmdsl.stopsignals.StopRequests` (the CLI's):
    a SIGINT or SIGTERM then stops the run at the next check (every 0.2 s of simulated time,
    0.5 s without a robot) and what it has is saved, marked ``interrupted`` and ``partial``;
    without it, the run loop's own handlers do the same with a robot (without one, Ctrl-C raises
    KeyboardInterrupt as usual; no final file is left half written).
    A failed write is in ``result.write_errors``. ``log_level``: what timeseries.parquet holds
    (vmdsl.runlog.LOG_LEVELS); while running, the rows are streamed into the folder's
    ``timeseries.partial`` (what a killed run leaves). ``live``: stream to a rerun viewer while running
    (True spawns one; a string is the URL of a running viewer). ``loop``: what ticks a run
    with a robot (:data:`LOOPS`): ``auto`` the C loop (:func:`vmdsl.batch.run_c`, the same rows
    without the per-tick timing columns) where it covers the run (no live viewer, no food, ...:
    :func:`vmdsl.batch.refusal`), else the Python run loop; ``c`` that or a UserError saying
    why not; ``python`` the run loop of `vmdsl run` (:func:`vmdsl.hardware.loop.run`), timed per
    tick. ``result.loop`` says which ran."""
    if loop not in LOOPS:
        raise UserError(f"loop {loop!r} is not one of {', '.join(LOOPS)}")
    with_plant = mech.profile is not None
    if with_plant and scene is None:
        from .sim.scene import load_scene

        scene = load_scene("rock_chop")
    rate = 1.0 / (scene.physics.control_period if with_plant else mech.control_period)
    with_food = with_plant and getattr(scene.food, "cutting", None) is not None
    if loop == "c":  # what the C loop does not cover and is known now: an error before the folder is taken
        from .batch import NO_ROBOT, WITH_FOOD

        why = NO_ROBOT if not with_plant else LIVE_REFUSAL if live else WITH_FOOD if with_food else None
        if why:
            raise UserError(f"--loop c: the C loop does not run this: {why}", "leave --loop out (auto) or use "
                            "--loop python")
    width = sum(log_groups(mech, with_plant, with_food=with_food).values())
    rows = check_log_size(duration, rate, width, "--duration", streamed=out_dir is not None)
    column_type("t", log_level)  # a bad level: ValueError before the run
    check_seed(seed)
    bar, own_bar = as_progress(progress, duration)
    try:
        if with_plant:
            from .sim.model import model_spec
            from .sim.startpose import start_pose

            bar.stage("finding the start pose")
            start_pose(model_spec(scene))  # no start pose: a SceneError now, not after the folder is taken
        folder = result = None
        if out_dir is not None:
            from .outputs import RunFolder, estimate_bytes

            folder = RunFolder.open(out_dir, force=force, need_bytes=estimate_bytes(rows, width, record),
                                    command=" ".join(["vmdsl", *(meta or {}).get("argv", ["simulate"])]))
            bar.println(folder.describe())
        try:
            from .outputs import PARTIAL, TIMESERIES, temporary_name

            # streamed: the parts, and timeseries.parquet a row group at a time (under its temporary name)
            partial = ((folder.file(PARTIAL), log_level, temporary_name(folder.file(TIMESERIES)))
                       if folder is not None else None)
            # the recording's libraries (rerun: ~0.35 s) load while the run goes on (the C loop
            # frees the interpreter; the Python loop shares it): out of the wait for the files
            preload = _Preload(RECORDING_MODULES) if folder is not None and record else None
            result = _run(mech, scene, duration, seed, bar, live, stop, partial, loop)
            if preload is not None:
                preload.wait()
            if stop is not None:
                stop.saving()
            bar.stage("computing the metrics")
            _finish(result, mech, scene, duration, seed, cut_mode, meta, analyses)
            if folder is not None:
                _write(result, folder, mech, scene, record, bar, log_level)
        finally:
            if folder is not None:  # INCOMPLETE stays unless every file is in place
                folder.close(complete=result is not None and bool(result.files) and not result.write_errors)
    finally:
        if own_bar:
            bar.close()
    return result


#: What writing the recording imports that costs (rerun and its blueprints: ~0.35 s), none of
#: which imports vmdsl (an import in two threads at once cannot then wait on each other).
RECORDING_MODULES = ("rerun", "rerun.blueprint")


class _Preload:
    """Import ``modules`` in a thread of their own (an import that fails is left to the code
    that needs the module, which then reports it)."""

    def __init__(self, modules: tuple[str, ...]):
        self.modules = modules
        self.thread = threading.Thread(target=self._load, name="vmdsl-preload", daemon=True)
        self.thread.start()

    def _load(self) -> None:
        import importlib

        for name in self.modules:
            try:
                importlib.import_module(name)
            except Exception:
                return

    def wait(self) -> None:
        self.thread.join()


def check_seed(seed: int, option: str = "--seed") -> int:
    """``seed`` if it is a whole number in :data:`SEED_RANGE`; else a UserError."""
    lo, hi = SEED_RANGE
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not lo <= seed <= hi:
        raise UserError(f"{option} {seed!r} is outside the seeds {lo} .. {hi} (2**32 - 1)",
                        "the seed picks the sensor noise; any whole number in that range, e.g. --seed 1")
    return int(seed)


def _run(mech, scene, duration, seed, progress, live, stop, partial=None, loop="auto") -> SimResult:
    if mech.profile is None:
        return _simulate_virtual(mech, duration, progress, stop, partial)
    return _simulate_plant(mech, scene, duration, seed, progress, live, stop, partial, loop)


def _finish(result: SimResult, mech, scene, duration, seed, cut_mode, meta, analyses) -> None:
    """The run's metadata, its energy split and its task analyses (:mod:`vmdsl.analysis`: the
    scene's, or ``analyses``)."""
    from .analysis import DEFAULT_ANALYSES, Options, run_analyses

    cut = cut_mode or ("cut" if "cut" in mech.mode_names else None)
    result.log.meta.update(meta or {})
    result.log.meta.update({"duration": duration, "seed": seed, "status": result.status, "reason": result.reason,
                            "modes": mech.mode_names, "cut_mode": cut})
    if analyses is None:
        analyses = scene.analyses if scene is not None and mech.profile is not None else DEFAULT_ANALYSES
    found = run_analyses(analyses, result.log, mech, Options(duration, ok=result.ok, cut_mode=cut_mode))
    result.metrics, result.section = found.metrics, found.section
    if found.outcome is not None:
        result.status, result.reason, result.message = found.outcome
        result.log.meta.update({"status": result.status, "reason": result.reason})


def _write(result: SimResult, folder, mech, scene, record: bool, bar: Progress | None = None,
           log_level: str = DEFAULT_LOG_LEVEL) -> None:
    from .outputs import write_outputs
    from .sim.model import model_spec

    with_scene = scene is not None and mech.profile is not None
    result.out_dir = folder.path
    spec = model_spec(scene) if with_scene else None
    written = write_outputs(folder, result.log, mech, shapes=spec.shapes() if with_scene else [],
                            metrics=result.metrics, record=record, result=result,
                            hidden_links=spec.replaced_links if with_scene else (), section=result.section,
                            on_file=(lambda name: bar.stage(f"writing {name}")) if bar is not None else None,
                            log_level=log_level)
    result.files, result.write_errors = written.files, written.errors


def log_groups(mech, with_plant: bool, with_food: bool = False) -> dict[str, int]:
    """The run log's columns: per tick (with a plant, the run loop's: the state, the torque,
    the request and the tick's timing), the mechanism's, the energy split filled in after the run,
    then (plant) :mod:`vmdsl.sim.backend`'s plant columns; ``with_food``: the cutting model's
    ``FOOD_GROUPS``."""
    groups = {"t": 1}
    if with_plant:
        n = mech.profile.nq
        groups.update({"q": n, "dq": n, "tau": n, "wrench": 6, "loop/tau_request": n, "loop/period": 1,
                       "loop/compute": 1, "loop/controller": 1, "loop/wall": 1})
    else:
        groups.update({"x_virtual": mech.program.nv, "v_virtual": mech.program.nv})
    groups.update(mech.log_groups())
    from .sim.energy import split_groups

    groups.update(split_groups(with_plant))
    if with_plant:
        from .sim.backend import CONTACT_GROUPS, FOOD_GROUPS, KINEMATICS_GROUPS

        groups.update({**KINEMATICS_GROUPS, **CONTACT_GROUPS, **(FOOD_GROUPS if with_food else {})})
    return groups


def _warn_first_tick(mech, q0, scene) -> None:
    """W103 on stderr where the first tick from the scene's start pose asks the robot for more
    torque than its limits (the run then saturates or faults at once)."""
    from .startload import start_warnings

    for warning in start_warnings(mech, q0, where=f"the scene {scene.name!r}'s start pose"):
        print(warning.render(color=False), file=sys.stderr)


def _simulate_plant(mech, scene, duration, seed, bar, live, stop=None, partial=None, loop="auto") -> SimResult:
    """The scene's MuJoCo plant driven in C (``loop`` auto or c, :func:`_simulate_plant_c`) or by
    the run loop of `vmdsl run` (:func:`vmdsl.hardware.loop.run`,
    the plant a :class:`vmdsl.sim.backend.MujocoBackend`): the plant's own limits (no margins,
    no refusal at the start: the plant checks its state), its faults named as the plant names
    them, the progress bar and the stop requests checked every 0.2 s, the live viewer fed
    every tick; the log described as simulate describes it."""
    from .hardware.loop import MechanismController, run
    from .safety import Limits
    from .sim.backend import MujocoBackend
    from .sim.energy import SplitFiller, split_groups
    from .sim.plant import Plant
    from .sim.startpose import start_pose

    bar.stage("building the MuJoCo plant")
    plant = Plant(scene, seed=seed, control_period=mech.control_period)  # the controller's rate (issue 13)
    if loop != "python":
        result = _simulate_plant_c(mech, scene, plant, duration, bar, live, stop, partial, loop)
        if result is not None:
            return result
    q0 = start_pose(plant.spec)
    _warn_first_tick(mech, q0, scene)
    backend = MujocoBackend(plant, q0, scene, stage=bar.stage)
    controller = MechanismController(mech, extra_groups=split_groups(True))
    meta = {"scene": scene.name, "scene_values": dict(scene.values), "q0": q0.tolist(), "control_period": plant.dt,
            "contact_link": scene.knife_link}
    live_feed = {}

    def on_start(log):
        live_feed["log"] = log
        log.fillers.append(SplitFiller(mech))  # the energy split, a row group at a time
        if live:
            live_feed["stream"] = _live_stream(mech, log, scene, live)

    def on_tick(t, row, ctx):
        streamer = live_feed["stream"]
        streamer.push(t, row)
        while live_feed.setdefault("sent", 0) < len(ctx.events):
            streamer.event(ctx.events[live_feed["sent"]].to_dict())
            live_feed["sent"] += 1

    def on_finish(log, result):
        if "stream" in live_feed:
            live_feed["stream"].close()
        log.meta = dict(meta)  # simulate's description of the run (vmdsl.simulate._finish adds to it)
        log.events = []

    result = run(controller, backend, duration, None, limits=Limits.exact(mech.profile), start_checks=False,
                 max_deadline_misses=None, stop=stop, collect=False, loop_stats=False, partial=partial, on_start=on_start,
                 on_check=lambda t, ctx: bar.update(t, f"mode {ctx.mode}"), on_tick=on_tick if live else None,
                 on_finish=on_finish, meta=meta)
    log = live_feed["log"]
    ctx = controller.contexts[-1] if controller.contexts else None
    status = {"completed": "completed", "interrupted": "interrupted"}.get(result.status, "fault")
    message = f"simulated {duration:g} s" if status == "completed" else result.message
    if result.reason == "internal_error":  # a bug: the CLI's internal error, with its traceback
        raise RuntimeError(f"{result.message}\n{getattr(result, 'traceback', '')}")
    n = len(log)
    t_end = (n - 1) * plant.dt if n else 0.0  # the last row's tick (a controller fault leaves that row empty)
    wall = float(log["loop/wall"][n - 1] + log["loop/compute"][n - 1]) if n else 0.0
    if not np.isfinite(wall):  # the last tick did not complete: up to the one before
        wall = float(np.nanmax(log["loop/wall"][:n])) if n > 1 else 0.0
    if ctx is not None:
        log.events.extend(ev.to_dict() for ev in ctx.events)
    food = None
    if plant.food is not None:
        food = plant.food.report()
        log.events.extend({"t": ev["time"], "kind": "separation", "plane": ev["plane"], "x": ev["x"]}
                          for ev in food["events"])
        log.events.sort(key=lambda e: e.get("t", 0.0))
    if status != "completed":
        kind = "stop" if status == "interrupted" else "fault"
        log.events.append({"t": t_end, "kind": kind, "reason": result.reason, "message": message})
    return SimResult(status, result.reason, message, log, t_end, wall, timing={"post": backend.after_run_time},
                     food=food)


def _simulate_plant_c(mech, scene, plant, duration, bar, live, stop, partial, loop) -> SimResult | None:
    """The run in C (:func:`vmdsl.batch.run_c`), or None where the C loop does not cover it
    (``loop`` auto: the Python loop runs it; ``loop`` c: a UserError saying why)."""
    from .batch import Refused, refusal, run_c

    why = LIVE_REFUSAL if live else refusal(mech, plant)
    if why is None:
        try:
            bar.stage("simulating")
            result = run_c(mech, scene, plant, duration, partial=partial, stop=stop,
                           on_check=lambda t, ctx: bar.update(t, f"mode {ctx.mode}"))
        except Refused as exc:
            why = exc.reason
        else:
            result.loop = "c"
            return result
    if loop == "c":
        raise UserError(f"--loop c: the C loop does not run this: {why}", "leave --loop out (auto) or use --loop python")
    return None


def _simulate_virtual(mech, duration, stream, stop=None, partial=None) -> SimResult:
    """A mechanism without a robot: the virtual masses alone, at the control rate."""
    dt = mech.control_period
    n = int(round(duration / dt))
    ctx = mech.new_context()
    from .runlog import ROW_GROUP_ROWS, SLACK_ROWS
    from .sim.energy import SplitFiller

    held = n + 1 if partial is None else min(n + 1, ROW_GROUP_ROWS + SLACK_ROWS)  # streaming: one row group
    log = RunLog(log_groups(mech, False), capacity=held, meta={"scene": None, "control_period": dt})
    log.fillers.append(SplitFiller(mech))  # the energy split, a row group at a time
    if partial is not None:
        log.stream_to(*partial)
    due = log.group_rows or math.inf  # the rows held at which a row group is complete
    sl = log.slices
    s_t, s_x, s_v = sl["t"].start, sl["x_virtual"], sl["v_virtual"]
    bar = stream  # a Progress (simulate makes one)
    status, reason, message = "completed", "completed", f"simulated {duration:g} s"
    with collector_paused(collect=False):  # no collector pauses in the loop, as in vmdsl.hardware.loop
        wall0 = time.perf_counter()
        k = 0
        for k in range(n + 1):
            t = k * dt
            row = log.new_row()
            row[s_t] = t
            row[s_x] = ctx.x_virtual
            row[s_v] = ctx.v_virtual
            if k < n:
                try:
                    mech.step(ctx, t, None, None)
                except FloatingPointError as exc:  # vmdsl.runtime.UnstableError: the integration cannot go on
                    status, reason, message = "fault", getattr(exc, "reason", "non_finite"), str(exc)
                    mech.write_log(ctx, row, sl)
                    break
            else:
                mech.kernel.evaluate(ctx.buf, mech._no_dq)
            mech.write_log(ctx, row, sl)
            if not np.all(np.isfinite(ctx.x_virtual)):
                status, reason, message = "fault", "non_finite", f"the virtual state is not finite at t = {t:.3f} s"
                break
            if log.n >= due:
                log.flush()  # the completed row group to timeseries.partial, out of memory
            if k % 500 == 0:
                bar.update(t, f"mode {ctx.mode}")
                if stop is not None and stop.reason and k < n:
                    status, reason, message = "interrupted", "interrupted", f"interrupted by {stop.reason} at t = {t:.3f} s"
                    break
    log.finish()  # the last rows: their energy split, their part
    bar.stage("collecting the log")
    log.events.extend(ev.to_dict() for ev in ctx.events)
    if status != "completed":
        log.events.append({"t": k * dt, "kind": "fault", "reason": reason, "message": message})
    return SimResult(status, reason, message, log, k * dt, time.perf_counter() - wall0)


def _live_stream(mech, log, scene, live):
    """A live feed to a rerun viewer: spawned (``live`` True or "spawn") or at a URL."""
    from .outputs import layout_of
    from .record.live import LiveStream

    where = {"spawn": True} if live in (True, "spawn") else {"connect": live}
    return LiveStream(layout_of(mech), log.groups, profile=mech.profile, shapes=plant_shapes(scene), **where)


def plant_shapes(scene):
    from .sim.model import model_spec

    return model_spec(scene).shapes()


def summary_table(result: SimResult, mech, *, cycles: bool = False) -> str:
    """The terminal summary (:func:`vmdsl.summary.report`): status, switches, metrics, trends
    over the cycles (``cycles``: every cycle), the result line, speed and files."""
    from .summary import Run, report

    return report(Run.from_result(result, mech), cycles=cycles)
