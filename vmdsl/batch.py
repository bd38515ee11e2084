"""Closed-loop runs in C: the compiled controller stepped inside the MuJoCo physics loop
(``vmdsl/_batch.c``), no Python per tick and the GIL released, so many runs share one process
across threads without file output. What :mod:`vmdsl.sweep` runs its rows with and what
:mod:`vmdsl.poincare` can run its rollouts with (docs/sweep.md, "Runs in C").

A tick in C is the tick of ``vmdsl simulate`` (:mod:`vmdsl.simulate`, :class:`vmdsl.sim.plant.Plant`)
operation for operation: the controller's kinematics come from MuJoCo (joint axes and anchors:
the world Jacobian pinocchio gives, equal to ~1e-15; body frames: the host joints), then the
kernel's step, the torque limits, ``mj_step``, the wrist sensor's window, sample, tare and noise
(the plant's own noise blocks, so the same seed gives the same noise), the joint limits and the
reflex. Whatever is out of the ordinary (a switch, a fault, a new noise block) goes back to
Python, to the plant's and the mechanism's own code, and the loop resumes.

What it does not cover is refused with the reason (:func:`refusal`); :func:`simulate` then runs
the Python loop and says so: a mechanism without a robot, a scene with food (the cutting
model steps in Python), a sensor tared against gravity, joints other than hinges and slides, a
robot whose MuJoCo frames are not pinocchio's. A rollout locating its switches inside the
tick (:mod:`vmdsl.rollout`, what :mod:`vmdsl.poincare` uses) runs in C between its switches;
the rollout's own code locates each one.

    result, loop = batch.simulate(mech, scene, 20.0, seed=0)       # = vmdsl.simulate(..., record=False)
    results = batch.run_many([Rollout(mech, scene, seed=s) for s in range(4)], 5.0, threads=2)
    before, after = batch.CRollout(ro).next_crossing(0, qbar, 100, 5000)   # a Poincare section
"""

from __future__ import annotations

import copy
import glob
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

#: Kinematics of MuJoCo and pinocchio at the start pose must agree to this (else refused).
FRAME_TOL = 1e-9
#: The arrays a C loop reads and writes, in the order of _batch.c's B_* (views into MuJoCo's
#: data, the plant's sensor and limits, the context; ``kin_*``: the controller's kinematics).
_BUFFERS = ("ctx", "qpos", "qvel", "ctrl", "ft", "contact", "wrist_xmat", "window", "wrench", "bias", "tau_max",
            "step_max", "q_low", "q_high", "dq_cap", "kin_qpos", "kin_xaxis", "kin_xanchor", "kin_xpos", "kin_xmat",
            "xpos", "xmat", "site_xpos", "qfrc")
#: What the log rows are copied from (the C loop's order; :func:`c_plan` maps the run loop's plans onto it).
_SOURCES = ("qpos", "qvel", "ctx", "wrench", "contact")

_bound = False


class Refused(Exception):
    """The C loop does not cover this run; ``reason`` says what (one line)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def _bind() -> None:
    """Look up MuJoCo's functions in the libmujoco the mujoco package loaded."""
    global _bound
    if _bound:
        return
    import mujoco

    from . import _batch

    found = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    if not found:
        raise Refused(f"no libmujoco.so next to the mujoco package ({os.path.dirname(mujoco.__file__)})")
    try:
        _batch.bind(found[-1])
    except OSError as exc:
        raise Refused(str(exc)) from None
    _bound = True


#: Why the C loop does not run a mechanism without a robot, or a scene with food.
NO_ROBOT = "a mechanism without a robot (its loop is the kernel alone)"
WITH_FOOD = "the scene has food (the cutting model steps in Python)"


def refusal(mech, plant=None) -> str | None:
    """Why the C loop cannot run ``mech`` on ``plant`` (a :class:`vmdsl.sim.plant.Plant`), or
    None when it can."""
    if mech.profile is None:
        return NO_ROBOT
    if plant is None:
        return None
    if plant.food is not None:
        return WITH_FOOD
    if plant.spec.sensor.tare not in ("reset", "none"):
        return f"the sensor's tare {plant.spec.sensor.tare!r} (C covers 'reset' and 'none')"
    if plant._xfrc_set:
        return "a knife wrench applied by hand"
    if not hasattr(plant.model, "_address"):
        return "this mujoco package does not give its model's address (MjModel._address)"
    import mujoco

    kinds = {int(plant.model.jnt_type[_joint_id(plant, j)]) for j in plant.profile.joint_names}
    if not kinds <= {int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)}:
        return "joints other than hinges and slides"
    try:
        _bind()
    except Refused as exc:
        return exc.reason
    return None


def _joint_id(plant, name: str) -> int:
    import mujoco

    return mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_JOINT, name)


class CLoop:
    """A mechanism (its compiled ``stepper``, default ``mech``), its context ``ctx`` and a
    plant, ticked in C. ``table``: a log table (rows x width, float64) filled as ``vmdsl
    simulate`` fills it, with the copy ``plan`` (rows ``(source, offset, column, count)``,
    sources as :data:`_SOURCES`, see :func:`c_plan`) after the controller and the ``applied``
    torque columns after the plant; None: no log. Raises :class:`Refused`."""

    def __init__(self, mech, plant, ctx, *, stepper=None, table=None, plan=(), applied=None):
        import mujoco

        from . import _batch

        why = refusal(mech, plant)
        if why:
            raise Refused(why)
        self.mech, self.plant, self.ctx = mech, plant, ctx
        self.stepper = stepper or mech
        self.kdata = mujoco.MjData(plant.model)  # the controller's kinematics, apart from the plant's
        m, d, kd, spec = plant.model, plant.data, self.kdata, plant.spec
        sensor = plant.sensor
        names = plant.profile.joint_names
        jnt = [_joint_id(plant, j) for j in names]
        slide = [int(m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE) for j in jnt]
        hosts = self._host_bodies(jnt)
        self._qfrc = np.zeros(m.nv)
        guard = plant.guard  # the plant's limits (its torque interface and its state check)
        arrays = dict(ctx=ctx.buf, qpos=d.qpos, qvel=d.qvel, ctrl=d.ctrl, ft=sensor.ft, contact=plant._contact,
                      wrist_xmat=d.site_xmat[sensor.site], window=sensor.window_sum, wrench=sensor.wrench,
                      bias=sensor.bias, tau_max=guard.tau_max, step_max=guard.step_max, q_low=guard.q_low,
                      q_high=guard.q_high, dq_cap=guard.dq_cap, kin_qpos=kd.qpos, kin_xaxis=kd.xaxis,
                      kin_xanchor=kd.xanchor, kin_xpos=kd.xpos, kin_xmat=kd.xmat, xpos=d.xpos, xmat=d.xmat,
                      site_xpos=d.site_xpos, qfrc=self._qfrc)
        buffers = tuple(arrays[name] for name in _BUFFERS)
        reflex = plant.reflex
        ints = [len(names), spec.physics.substeps, plant._sample_every, int(sensor.mean),
                int(spec.sensor.tare == "reset"), int(plant.check_faults), int(reflex.on),
                int(reflex.torque is not None), int(reflex.force is not None), plant.knife_body, plant._k_site,
                int(reflex.load_weight is not None), len(hosts), *jnt, *slide, *hosts]
        weight, com = reflex.load_weight if reflex.load_weight is not None else (np.zeros(3), [0.0] * 3)
        reals = np.array([plant.dt, reflex.torque or 0.0, reflex.force or 0.0, *weight, *com], dtype=float)
        plan = [(_BUFFERS.index(_SOURCES[s]) if s >= 0 else -1, off, col, n) for s, off, col, n in plan]
        applied = [(_BUFFERS.index("ctrl"), 0, col, n) for col, n in applied or []]
        self._loop = _batch.Loop(self.stepper.image, (m._address, d._address, kd._address), buffers,
                                 np.array(ints, dtype=np.int32), reals, table,
                                 np.array(plan, dtype=np.int32).reshape(-1), np.array(applied, dtype=np.int32).reshape(-1))
        self._check_frames(jnt, hosts)

    def _host_bodies(self, jnt: list[int]) -> list[int]:
        """The MuJoCo body of each host joint of the program (-1: pinocchio's universe, the world)."""
        m, names = self.plant.model, self.plant.profile.joint_names
        pin_names = list(self.mech.model.names)
        bodies = []
        for h in self.mech.program.hosts:
            if h.joint == 0:
                bodies.append(-1)
                continue
            name = pin_names[h.joint]
            if name not in names:
                raise Refused(f"host joint {name!r} is not one of the plant's joints")
            bodies.append(int(m.jnt_bodyid[jnt[names.index(name)]]))
        return bodies

    def _check_frames(self, jnt: list[int], hosts: list[int]) -> None:
        """MuJoCo's Jacobian and host frames at the current pose against pinocchio's."""
        import mujoco
        import pinocchio as pin

        q = np.array(self.plant.q)
        kd = self.kdata
        kd.qpos[:] = q
        mujoco.mj_kinematics(self.plant.model, kd)
        model, data = self.mech.model, self.mech.data
        pin.computeJointJacobians(model, data, q)
        err = 0.0
        for k, j in enumerate(jnt):
            a, p = kd.xaxis[j], kd.xanchor[j]
            col = np.concatenate([a, np.zeros(3)]) if self.plant.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE \
                else np.concatenate([np.cross(p, a), a])
            err = max(err, float(np.abs(col - data.J[:, k]).max()))
        for h, body in zip(self.mech.program.hosts, hosts):
            if body >= 0:
                placement = data.oMi[h.joint]
                err = max(err, float(np.abs(kd.xmat[body].reshape(3, 3) - placement.rotation).max()),
                          float(np.abs(kd.xpos[body] - placement.translation).max()))
        if not err <= FRAME_TOL:
            raise Refused(f"the plant's MuJoCo frames differ from the robot's pinocchio model by {err:.3g} "
                          f"(more than {FRAME_TOL:g}): its base is not the world frame")

    def log_into(self, table: np.ndarray, row0: int) -> None:
        """From now on fill ``table`` (as wide as the first), tick ``row0``'s row its first: a
        log held a row group at a time."""
        self._loop.set_table(table, int(row0))

    def keep_history(self) -> None:
        """From now on keep the whole state at the start of the last two ticks
        (:meth:`snapshot`): what locating a switch inside its tick needs."""
        import mujoco

        sig = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state_size = mujoco.mj_stateSize(self.plant.model, sig)
        self._loop.keep_history(int(sig), self._state_size)
        self._blocks = {}

    def snapshot(self, back: int = 0):
        """The :class:`vmdsl.rollout.Snapshot` at the start of the last tick C began
        (``back`` 1: the tick before), or None when not kept (:meth:`keep_history`)."""
        from .rollout import Snapshot
        from .sim.plant import PlantState

        if not hasattr(self, "_state_size"):
            return None
        arrays = (np.empty(len(self.ctx.buf)), np.empty(self._state_size), np.empty(self.plant.nq), np.empty(6),
                  np.empty(6))
        got = self._loop.history(back, *arrays)
        if got is None:
            return None
        k, tick, steps, noise_next, fresh, gen = got
        rng, noise = self._blocks[gen]
        buf, mj, ctrl, wrench, window = arrays
        before = (k - 0.5) * self.plant.dt  # the switches logged before that tick
        n_events = sum(1 for e in self.ctx.events if e.t < before)
        return Snapshot(k, buf, n_events, PlantState(mj, tick, ctrl, wrench, bool(fresh), copy.deepcopy(rng),
                                                      noise.copy(), noise_next, window, steps))

    def watch(self, index: int, level: float, from_k: int) -> None:
        """Stop :meth:`advance` (returning the tick count) after a tick that takes coordinate
        ``index`` of the state ``[q, x_virtual, dq, v_virtual]`` from below ``level`` to at or
        above it, once ``from_k`` ticks are done; ``index`` -1: no watch."""
        if index < 0:
            self._loop.watch(-1, 0, 0.0, 0)
            return
        nq, lay = self.plant.nq, self.mech.lay
        rates, i = divmod(index, nq + self.mech.program.nv)
        if i < nq:
            buffer, offset = ("qvel" if rates else "qpos"), i
        else:
            buffer, offset = "ctx", lay["v" if rates else "x"] + i - nq
        self._loop.watch(_BUFFERS.index(buffer), offset, float(level), int(from_k))

    def _resume(self, k: int, at: int) -> None:
        """Hand the plant's state (as Python left it) back to the C loop at tick k, stage ``at``."""
        plant, sensor = self.plant, self.plant.sensor
        gen = 0
        if hasattr(self, "_blocks"):  # the noise block, numbered for the kept states
            gen = max(self._blocks, default=-1) + 1
            self._blocks[gen] = (copy.deepcopy(sensor.rng.bit_generator.state), sensor.noise.copy())
            for old in [g for g in self._blocks if g < gen - 3]:
                del self._blocks[old]
        self._loop.set_noise(sensor.noise, gen)
        self._loop.set_state(k, at, plant._tick, sensor.window_steps, sensor.noise_next, sensor.fresh)

    def advance(self, k: int, end: int, on_row=None, on_switch=None) -> int:
        """Ticks ``k .. end - 1`` (each: controller, plant), from the plant's and the context's
        state now; returns the tick count reached (``end``; less at a watched crossing, more
        when ``on_switch`` moved on). ``on_row(k)``: fill log row k after a switch handled in
        Python; ``on_switch(k)``: called once the tick whose switch fired is done (k ticks
        done), returns the tick count to go on from (the state may have been moved) and
        whether to stop there. Raises
        what the Python loop raises (PlantFault, UnstableError, ParameterError) at the tick it
        does; :attr:`k` is then that tick."""
        from . import _batch
        from .runtime import STATUS

        loop, plant, sensor, mech = self._loop, self.plant, self.plant.sensor, self.stepper
        self._resume(k, _batch.AT_CONTROLLER)
        self.k = k
        pending = False
        while True:
            code = loop.run(self.k + 1 if pending else end)
            k, at, tick, steps, noise_next, fresh, status = loop.state()
            self.k = k
            plant._tick, sensor.window_steps, sensor.noise_next, sensor.fresh = tick, steps, noise_next, bool(fresh)
            self.crossed = code == _batch.RUN_CROSSED and not pending
            if self.crossed:
                return k
            if code in (_batch.RUN_DONE, _batch.RUN_CROSSED):
                if not pending:
                    return end
                pending = False
                k, stop = on_switch(k)
                self.k = k
                self._resume(k, _batch.AT_CONTROLLER)
                if stop or k >= end:
                    return k
                continue
            if code == _batch.RUN_CONTROLLER:
                t = k * plant.dt
                if status == STATUS["BAD_INPUT"]:
                    mech._step_checked(self.ctx, t, plant.q, plant.dq, plant.wrench)
                else:
                    mech._after(self.ctx, status)  # the switch's event; raises for a refused step
                if on_row is not None:
                    on_row(k)
                pending = on_switch is not None and status == STATUS["SWITCHED"]
            elif code == _batch.RUN_NOISE:
                sensor._refill_noise()
            elif code == _batch.RUN_BAD_COMMAND:
                plant.step(self.ctx.tau)  # raises the plant's bad_command fault
            elif code == _batch.RUN_RANGE:
                plant.check()  # raises the plant's fault
            elif code == _batch.RUN_REFLEX:
                plant.check_reflex()  # raises the reflex fault
            self._resume(k, at)


def simulate(mech, scene=None, duration: float = 20.0, *, seed: int = 0, cut_mode: str | None = None,
             analyses: tuple[str, ...] | None = None):
    """``vmdsl.simulate(mech, scene, duration, seed=seed, record=False)`` without output, the
    loop in C: the same log, metrics and analyses. Returns ``(result, loop)``: the
    :class:`vmdsl.simulate.SimResult` and ``"c"``, or ``"python: <why>"`` when the C loop
    does not cover the run (:func:`refusal`) and the Python loop ran it."""
    from .sim.plant import Plant
    from .simulate import check_seed
    from .simulate import simulate as simulate_py

    check_seed(seed)
    why = refusal(mech)
    plant = None
    if why is None:
        if scene is None:
            from .sim.scene import load_scene

            scene = load_scene("rock_chop")
        plant = Plant(scene, seed=seed, control_period=mech.control_period)  # the controller's rate
        why = refusal(mech, plant)
    if why is not None:
        return (simulate_py(mech, scene, duration, seed=seed, record=False, cut_mode=cut_mode, analyses=analyses,
                            loop="python"),
                f"python: {why}")
    from .simulate import _finish

    result = run_c(mech, scene, plant, duration)
    _finish(result, mech, scene, duration, seed, cut_mode, None, analyses)
    return result, "c"


def c_plan(mech, plant, ctx, slices: dict[str, slice]) -> list[tuple[int, int, int, int]]:
    """The run loop's row copy plan (:func:`vmdsl.hardware.loop.mechanism_plan` and
    :func:`vmdsl.sim.backend.plant_plan`, the time first) with its sources renumbered to the C
    loop's (:data:`_SOURCES`, matched by the memory each source views)."""
    from .hardware.loop import mechanism_plan
    from .sim.backend import plant_plan

    data = plant.data
    arrays = dict(qpos=data.qpos, qvel=data.qvel, ctx=ctx.buf, wrench=plant.wrench, contact=plant._contact)
    where = {(a.__array_interface__["data"][0], a.size): i for i, a in enumerate(arrays[n] for n in _SOURCES)}
    pieces = [(-1, 0, slices["t"].start, 1)]
    for sources, plan in (mechanism_plan(mech, ctx, slices), plant_plan(plant, slices)):
        for source, offset, column, count in plan:
            a = sources[source]
            key = (a.__array_interface__["data"][0], a.size)
            if key not in where:
                raise Refused(f"a log source the C loop does not copy ({a.size} values)")
            pieces.append((where[key], offset, column, count))
    return pieces


def run_c(mech, scene, plant, duration: float, *, partial=None, stop=None, on_check=None):
    """The loop of vmdsl.simulate._simulate_plant (the run loop, :func:`vmdsl.hardware.loop.run`)
    with its ticks in C: the same columns, rows and events; the loop's per-tick timing columns
    (``loop/period``, ``loop/compute``, ``loop/controller``, ``loop/wall``) are NaN, a C tick is
    not timed on its own. Returns a :class:`vmdsl.simulate.SimResult`.

    ``partial``: ``(folder, level, final)`` of :meth:`vmdsl.runlog.RunLog.stream_to`: the log
    then holds one row group; each complete group gets its after-run columns (the plant's
    kinematics, the energy split) and is written in a thread of its own while C ticks on (the
    loop runs without the GIL), as the run loop does for a robot. Without it the whole log is
    held and those columns are filled at the end. ``stop`` (a
    :class:`vmdsl.stopsignals.StopRequests`) is looked at and ``on_check(t, ctx)`` called every
    :data:`vmdsl.hardware.loop.CHECK_TICKS` ticks; a stop request ends the run there,
    ``interrupted``, its last row complete."""
    from .hardware.loop import CHECK_TICKS, MechanismController, _GroupWriter, controller_fault, loop_groups
    from .runlog import ROW_GROUP_ROWS, SLACK_ROWS, RunLog, check_log_size
    from .runtime import ParameterError
    from .sim.backend import MujocoBackend, fill_chunk, plant_groups
    from .sim.energy import SplitFiller, split_groups
    from .sim.plant import PlantFault
    from .sim.startpose import start_pose
    from .simulate import SimResult, _warn_first_tick

    q0 = start_pose(plant.spec)
    plant.reset(q0)
    ctx = mech.new_context(q0)
    dt = plant.dt
    n = int(round(duration / dt))
    nq = mech.profile.nq
    groups = {**loop_groups(nq, MujocoBackend.has_wrench, MujocoBackend.has_tau_ext, False),  # no energy monitor in simulate
              **MechanismController(mech, extra_groups=split_groups(True)).log_groups(), **plant_groups(plant)}
    check_log_size(duration, 1.0 / dt, sum(groups.values()), "--duration", streamed=partial is not None)
    held = n + 1 if partial is None else min(n + 1, ROW_GROUP_ROWS + SLACK_ROWS)  # streaming: one row group
    log = RunLog(groups, capacity=held, meta={"scene": scene.name, "scene_values": dict(scene.values),
                                              "q0": q0.tolist(), "control_period": dt,
                                              "contact_link": scene.knife_link})
    post = [0.0]

    def kinematics(chunk):  # the plant's after-run columns (vmdsl.sim.backend.fill_chunk), timed
        start = time.perf_counter()
        fill_chunk(plant, chunk, scene)
        post[0] += time.perf_counter() - start

    log.fillers += [kinematics, SplitFiller(mech)]  # the run loop's order: the backend's, then the split
    sl = log.slices
    pieces = c_plan(mech, plant, ctx, sl)  # this and the loop may refuse: before anything is written
    fill = _gather([plant.data.qpos, plant.data.qvel, ctx.buf, plant.wrench, plant._contact], pieces).run
    applied_fill = _gather([plant.data.ctrl], [(0, 0, sl["tau"].start, nq)]).run
    loop = CLoop(mech, plant, ctx, table=log.data, plan=pieces, applied=[(sl["tau"].start, nq)])
    _warn_first_tick(mech, q0, scene)
    if partial is not None:
        log.stream_to(*partial)
    writer = _GroupWriter(log, background=partial is not None)  # the groups written while C ticks on

    def fill_row(k: int) -> None:  # row k from the plant and the context as they are now
        fill(log.data, k - log.offset, k * dt)

    status, reason, message = "completed", "completed", f"simulated {duration:g} s"
    k = 0
    wall0 = time.perf_counter()
    try:
        try:
            while k < n:
                end = min(n, k + CHECK_TICKS, log.offset + min(writer.due, log.data.shape[0]))
                loop.log_into(log.data, log.offset)
                k = loop.advance(k, end, on_row=fill_row)
                log.n = k - log.offset
                if log.n >= writer.due:
                    writer.push()  # a complete row group: written (another thread) and dropped
                if on_check is not None:
                    on_check(k * dt, ctx)
                if stop is not None and stop.reason and k < n:
                    status, reason = "interrupted", "interrupted"
                    message = f"interrupted by {stop.reason} at t = {k * dt:.3f} s"
                    break
            mech.step(ctx, k * dt, plant.q, plant.dq, plant.wrench)  # the last row: the controller only
            fill_row(k)
            applied_fill(log.data, k - log.offset, k * dt)  # the torque held
        except PlantFault as fault:
            k = loop.k
            status, reason = "fault", fault.reason
            message = f"stopped at t = {fault.time:.3f} s: {fault}"
            if fault.reason == "reflex":  # the row of the tick that tripped it
                fill_row(k + 1)
                k += 1
        except (ParameterError, FloatingPointError, ValueError) as exc:
            k = loop.k if k < n else n
            status = "fault"
            reason, message = controller_fault(exc, f"at t={k * dt:.3f} s")
        log.n = k + 1 - log.offset
    finally:
        writer.close()
    wall = time.perf_counter() - wall0
    log.finish()  # the rows since the last complete group: their after-run columns, their part
    log.events.extend(ev.to_dict() for ev in ctx.events)
    if status != "completed":
        log.events.append({"t": k * dt, "kind": "fault" if status == "fault" else "stop", "reason": reason,
                           "message": message})
    return SimResult(status, reason, message, log, k * dt, wall, timing={"post": post[0]})


def _gather(sources: list, pieces: list[tuple[int, int, int, int]]):
    """A compiled copy plan (``vmdsl._kernel.Gather``) filling one log row in one call."""
    from . import _kernel

    return _kernel.Gather(sources, np.array(pieces, dtype=np.int32).reshape(-1))


# ---------------------------------------------------------------- rollouts (vmdsl.rollout)

@dataclass
class RolloutResult:
    """What :func:`run_many` did to one rollout: ``loop`` ("c" or "python: <why>"), ``error``
    the exception that stopped it early (a PlantFault, UnstableError, ...) or None."""

    loop: str
    error: Exception | None = None


class CRollout:
    """A :class:`vmdsl.rollout.Rollout` whose ticks run in C: its plant, context and
    snapshots stay the rollout's (:meth:`Rollout.save` / :meth:`Rollout.restore` work between
    calls). With ``locate_switches`` the C loop keeps the state at the start of the last two
    ticks, and a switch is located by the rollout's own code (``Rollout._relocate``, a few
    Python ticks around each switch). Raises :class:`Refused` for a rollout without a plant or
    what :func:`refusal` refuses."""

    def __init__(self, rollout):
        if not rollout.with_plant:
            raise Refused(refusal(rollout.mech) or "a rollout without a plant")
        self.rollout = rollout
        self._loop = CLoop(rollout.mech, rollout.plant, rollout.ctx, stepper=rollout._stepper)
        if rollout.locate_switches:
            self._loop.keep_history()
        self._watch = None  # (index, level, ticks done from which a crossing counts)

    def advance(self, ticks: int) -> int:
        """``ticks`` control periods, as ``ticks`` calls of :meth:`Rollout.tick` (a located
        switch may go a few ticks further, as there); returns the ticks done."""
        ro = self.rollout
        start = ro.tick_count
        on_switch = self._locate if ro.locate_switches else None
        try:
            self._loop.advance(start, start + int(ticks), on_switch=on_switch)
        finally:
            ro.tick_count = self._loop.k
            self._keep_python_history()
        return ro.tick_count - start

    def run(self, duration: float) -> None:
        """Tick for ``duration`` [s] (:meth:`Rollout.run`)."""
        self.advance(int(round(duration / self.rollout.dt)))

    def next_crossing(self, index: int, level: float, min_ticks: int, max_ticks: int):
        """Tick until coordinate ``index`` of the state passes ``level`` upwards, counted from
        the ``min_ticks``-th tick on (as ``vmdsl.poincare.next_crossing`` does with
        :meth:`Rollout.tick`): ``(x_before, x_after)``, the states at the start and the end of
        that tick (the rollout stands at its end), or None after ``max_ticks`` ticks."""
        ro, loop = self.rollout, self._loop
        if not hasattr(loop, "_state_size"):
            loop.keep_history()  # (the state at the crossing tick's start)
        start = ro.tick_count
        self._watch = (index, float(level), start + int(min_ticks))
        self._crossed = None
        loop.watch(index, level, start + int(min_ticks))
        try:
            while ro.tick_count - start < max_ticks:
                self.advance(start + max_ticks - ro.tick_count)
                if self._crossed is not None:  # in a tick whose switch was located
                    return self._crossed, ro.state()
                if loop.crossed:
                    return ro._state_of(loop.snapshot(0)), ro.state()
            return None
        finally:
            self._watch = self._crossed = None
            loop.watch(-1, 0.0, 0)

    _crossed = None

    def _locate(self, k: int) -> tuple[int, bool]:
        """The switch of tick k - 1 fired: the rollout's own relocation (Rollout.tick), with the
        state at that tick's start and the one before from the C loop."""
        ro, loop = self.rollout, self._loop
        ro.tick_count = k
        start = loop.snapshot(0)  # the switch tick's start: the context there is the one after the tick before
        before = loop.snapshot(1)
        if before is not None:
            ro._prev_snap, ro._prev_margin = before, ro._margins.values(start.ctx_buf)
        margins = ro._margins.values(ro.ctx.buf)
        moved = ro._prev_snap is not None and ro._relocate(ro.ctx.events[-1].index, margins)
        if moved:
            loop._loop.forget()
        else:
            ro._prev_snap, ro._prev_margin = start, margins
        stop = False
        if self._watch is not None:  # a crossing in the tick, judged on the state it ends in
            index, level, count_from = self._watch
            was, now = ro._state_of(start)[index], ro.state()[index]
            if ro.tick_count >= count_from and was < level <= now:
                self._crossed, stop = ro._state_of(start), True
            self._loop.watch(index, level, count_from)  # (its value at the end: the state now)
        return ro.tick_count, stop

    def _keep_python_history(self) -> None:
        """Leave the rollout as its own ticks would: the state at the last tick's start and the
        guard margins after it, for a switch in the next tick (Python's or C's)."""
        ro = self.rollout
        if ro.locate_switches:
            snap = self._loop.snapshot(0)
            if snap is not None and snap.tick == ro.tick_count - 1:
                ro._prev_snap, ro._prev_margin = snap, ro._margins.values(ro.ctx.buf)
            else:
                ro._forget_history()
        else:
            ro._forget_history()


def run_many(rollouts: list, duration: float, *, threads: int = 2) -> list[RolloutResult]:
    """Advance every :class:`vmdsl.rollout.Rollout` by ``duration`` [s] in place, ``threads``
    at a time (the C loops release the GIL); a rollout the C loop does not cover runs its
    Python ticks (its result says why). A run that faults stops there (its ``error``)."""

    def one(ro) -> RolloutResult:
        try:
            runner = CRollout(ro)
            loop = "c"
        except Refused as exc:
            runner, loop = ro, f"python: {exc.reason}"
        try:
            runner.run(duration)
        except Exception as exc:  # the run's own fault: the result holds it
            return RolloutResult(loop, exc)
        return RolloutResult(loop)

    if threads <= 1 or len(rollouts) <= 1:
        return [one(ro) for ro in rollouts]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(one, rollouts))


_runners: "weakref.WeakKeyDictionary" = None  # Rollout -> its CRollout (next_crossing)


def next_crossing(ro, section, min_ticks: int, max_ticks: int):
    """:func:`vmdsl.poincare.next_crossing` with the ticks in C: the same
    :class:`vmdsl.poincare.Crossing` (the state at the crossing by linear interpolation inside
    the tick, its time, the snapshot after the tick) or :class:`vmdsl.poincare.NoCrossing`; a
    rollout the C loop does not cover ticks in Python (poincare's own function)."""
    import weakref

    from . import poincare

    global _runners
    if _runners is None:
        _runners = weakref.WeakKeyDictionary()
    runner = _runners.get(ro)
    if runner is None:
        try:
            runner = _runners[ro] = CRollout(ro)
        except Refused:
            return poincare.next_crossing(ro, section, min_ticks, max_ticks)
    i, qbar = section.index, section.qbar
    got = runner.next_crossing(i, qbar, min_ticks, max_ticks)
    if got is None:
        raise poincare.NoCrossing(f"no crossing of {section.name} = {qbar:.6g} upwards within "
                                  f"{max_ticks * ro.dt:g} s from t = {(ro.tick_count - max_ticks) * ro.dt:.3f} s")
    before, after = got
    s = (qbar - before[i]) / (after[i] - before[i])
    x = before + s * (after - before)
    x[i] = qbar
    return poincare.Crossing(x, (ro.tick_count - 1 + s) * ro.dt, ro.save())
