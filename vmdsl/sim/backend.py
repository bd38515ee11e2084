"""The MuJoCo plant as a robot backend: the run loop of `vmdsl run` (:func:`vmdsl.hardware.run`)
drives it as it drives a Franka arm, and the physics advances one control period in each
:meth:`MujocoBackend.write_torque` (``realtime = False``: the loop never waits for a clock).

    with ExitStack() as stack:
        backend = open_backend(profile, Target(scene="rock_chop", seed=0), stack)
        run(mech, backend, 20.0, "runs/rock_chop-mujoco")

The registry (:mod:`vmdsl.hardware.registry`) knows it as ``mujoco``.
"""

from __future__ import annotations

import time

import numpy as np

from vmdsl.food.model import OUT_FRACTURE
from vmdsl.hardware.backend import Backend, BackendError, RobotState
from vmdsl.runlog import RunLog
from vmdsl.sim.plant import Plant, PlantFault

#: The plant's columns beyond the loop's (t, q, dq, tau, wrench): per tick the wrist sensor's
#: sample flag; filled after the run from the logged joint states (:func:`wrist_and_knife`) the
#: wrist's position and velocity and the knife's tip and heel, world [m, m/s].
KINEMATICS_GROUPS = {"wrench_fresh": 1, "wrist_pos": 3, "wrist_vel": 3, "knife_tip": 3, "knife_heel": 3}


#: The cutting model's columns (docs/food.md), per tick from its output of the last physics
#: step: ``force`` the food's force on the knife, world [N]; ``energy`` what it has taken so
#: far as toughness x crack area and as flank friction [J].
FOOD_GROUPS = {"food/force": 3, "food/energy": 2}


#: Blade-board contact columns (docs/simulation.md, "Contact as data"): per tick, from MuJoCo's
#: contact sensor of the physics step ending at the row's time (``found``: contacts, ``force``:
#: net force of the board on the blade, world [N], ``point`` world [m]); filled in after the
#: run: ``normal_force`` [N], ``s`` the point's position along the blade (spine-frame y [m],
#: NaN without contact), ``point_link`` the point in the knife link's frame (the log's meta
#: ``contact_link`` names the link; NaN without contact) [m], ``gap`` the edge's lowest point
#: above the board [m], and what the arm's reflex compares (``Plant.external_wrench``: the
#: contact and the tool's weight when the arm does not compensate it): the largest |external
#: joint torque| [N*m] and |external end-effector force or moment component| [N, N*m].
CONTACT_GROUPS = {"contact/found": 1, "contact/force": 3, "contact/point": 3, "contact/normal_force": 1,
                  "contact/s": 1, "contact/point_link": 3, "contact/gap": 1, "reflex/tau_ext": 1,
                  "reflex/f_ext": 1}


def plant_groups(plant: Plant) -> dict[str, int]:
    """The plant's own log columns (:data:`KINEMATICS_GROUPS`, :data:`CONTACT_GROUPS`, with food
    :data:`FOOD_GROUPS`), in that order."""
    return {**KINEMATICS_GROUPS, **CONTACT_GROUPS, **(FOOD_GROUPS if plant.food is not None else {})}


def plant_plan(plant: Plant, sl: dict[str, slice]) -> tuple[list, list[tuple[int, int, int, int]]]:
    """The plant's part of a log row's copy plan (:func:`vmdsl.hardware.loop.row_gather`):
    sources ``[qpos, qvel, wrench, contact]`` (and the food's output) and the pieces copying
    the joint state, the wrist sensor's wrench (what the tool exerts on the wrist) and the
    blade-board contact sensor (and the food's force and energies) into their columns."""
    nq, data = plant.nq, plant.data
    sources = [data.qpos, data.qvel, plant.wrench, plant._contact]
    pieces = [(0, 0, sl["q"].start, nq), (1, 0, sl["dq"].start, nq), (2, 0, sl["wrench"].start, 6),
              (3, 0, sl["contact/found"].start, 1), (3, 1, sl["contact/force"].start, 3),
              (3, 4, sl["contact/point"].start, 3)]
    if plant.food is not None and "food/force" in sl:
        sources.append(plant.food.out)
        pieces += [(4, 0, sl["food/force"].start, 3), (4, OUT_FRACTURE, sl["food/energy"].start, 2)]
    return sources, pieces


def wrist_and_knife(plant: Plant, log: RunLog, scene) -> None:
    """Fill the wrist position and velocity, the knife tip and heel, and the sensor-sample
    flag of every row ``log`` holds (a log whose rows are all in memory) from its joint state
    (:func:`fill_kinematics`)."""
    fill_kinematics(plant, log.data[: log.n], log.slices, scene, 0)


def fill_chunk(plant: Plant, chunk, scene) -> None:
    """:func:`fill_kinematics` for a group of rows (a :class:`vmdsl.runlog.Chunk`): the row
    before them comes along, since a row's contact is seen at the pose of the row before."""
    rows = chunk.with_prev()
    first = chunk.start - (chunk.prev is not None)
    fill_kinematics(plant, rows, chunk.slices, scene, first)
    if not chunk.in_place:
        chunk.data[:] = rows[len(rows) - len(chunk):]


def fill_kinematics(plant: Plant, out: np.ndarray, sl: dict[str, slice], scene, first: int,
                    kernel: str = "c") -> None:
    """Fill the plant's after-run columns of the rows ``out`` (run rows ``first`` on; the first
    one's contact is seen at its own pose) from their joint states (MuJoCo kinematics on a
    copy of the plant's data; cheaper after the run than inside the 1 kHz loop), in place.
    ``kernel``: "c" the poses of all rows in one C call (:func:`_poses`), "python" a MuJoCo call
    per row from Python (the reference; also where the C loop's library is not bound)."""
    import mujoco

    model = plant.model
    data = mujoco.MjData(model)
    sites = plant._site
    wrist = sites["wrist"]
    tip, heel = sites.get("knife_tip", wrist), sites.get("knife_heel", wrist)  # no knife: NaN below
    n = len(out)
    q, dq = out[:, sl["q"]], out[:, sl["dq"]]
    force = out[:n, sl["contact/force"]]
    force *= -1.0  # the sensor gives the force on the board: the blade feels minus it
    found = out[:n, sl["contact/found"].start] > 0
    point = out[:n, sl["contact/point"]]
    # a contact that carries no force has no net-force point (MuJoCo's sensor writes 0, 0, 0)
    pointless = found & ~np.any(force != 0.0, axis=1)
    point[pointless] = np.nan
    kframe = sites.get("knife_frame", wrist)
    load = list(plant._unknown_load)  # bodies whose weight the arm does not compensate
    load_mass = float(sum(model.body_mass[b] for b in load))
    link = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, plant.spec.link)
    points = [wrist, tip, heel, kframe]
    site_pos, k_mat, link_pos, link_rot, load_pos, jv, jw = _poses(model, data, np.ascontiguousarray(q[:n]), points,
                                                                     kframe, link, load, wrist, kernel)
    out[:n, sl["wrist_pos"]] = site_pos[:, 0]
    out[:n, sl["knife_tip"]] = site_pos[:, 1]
    out[:n, sl["knife_heel"]] = site_pos[:, 2]
    k_pos, k_y = site_pos[:, 3], k_mat[:, 1::3]  # K's origin and y axis (the second column of its rotation)
    link_rot = link_rot.reshape(n, 3, 3)
    load_com = np.zeros((n, 3))
    if load:  # the mass-weighted mean of their centres of mass, summed in the bodies' order
        total = 0
        for j, b in enumerate(load):
            total = total + model.body_mass[b] * load_pos[:, j]
        load_com = total / load_mass
    out[:n, sl["wrist_vel"]] = np.einsum("nij,nj->ni", jv, dq[:n])
    # a row's contact is from the physics step that ended at it, which MuJoCo evaluated at the
    # step's start: the pose of the row before (row 0: the reset's pose)
    seen = np.concatenate([[0], np.arange(n - 1)]) if n else np.zeros(0, dtype=int)
    jv, jw, k_pos, k_y = jv[seen], jw[seen], k_pos[seen], k_y[seen]
    link_pos, link_rot, load_com = link_pos[seen], link_rot[seen], load_com[seen]
    wrist_pos = out[:n, sl["wrist_pos"]][seen]
    # the contact point's position along the blade (K's y axis = the spine frame's y)
    rel = point - k_pos
    s_along = np.where(found & ~pointless, np.einsum("ni,ni->n", rel, k_y), np.nan)
    # what the arm's estimator sees (Plant.external_wrench): the contact force (zero without
    # one) and the weight it does not compensate, as J_p^T f with J_p = J_wrist - [p - wrist]x
    # J_w at each one's point p, and their sum and moment about K
    contact = np.where(found[:, None], force, 0.0)
    weight = np.broadcast_to(load_mass * model.opt.gravity, (n, 3))
    tau = np.zeros((n, model.nv))
    total, moment = np.zeros((n, 3)), np.zeros((n, 3))
    at = np.where(pointless[:, None], wrist_pos, point)  # a force-free contact adds nothing
    for where, f in ((at, contact), (load_com, weight)):
        tau += np.einsum("nij,ni->nj", jv, f) + np.einsum("nij,ni->nj", jw, np.cross(where - wrist_pos, f))
        total += f
        moment += np.cross(where - k_pos, f)
    tau_ext = np.abs(tau).max(axis=1)
    f_ext = np.maximum(np.abs(total).max(axis=1), np.abs(moment).max(axis=1))
    out[:n, sl["contact/normal_force"].start] = force[:, 2]
    out[:n, sl["contact/s"].start] = s_along
    in_link = np.einsum("nji,nj->ni", link_rot, point - link_pos)  # R^T (p - o)
    out[:n, sl["contact/point_link"]] = np.where(found[:, None], in_link, np.nan)
    out[:n, sl["reflex/tau_ext"].start] = tau_ext
    out[:n, sl["reflex/f_ext"].start] = f_ext
    from vmdsl.sim.rolling import edge_contact

    if scene.knife is None or scene.board is None:  # no blade or no board (the empty scene)
        out[:n, sl["contact/gap"].start] = np.nan
        if scene.knife is None:
            out[:n, sl["knife_tip"]] = out[:n, sl["knife_heel"]] = np.nan
    else:
        out[:n, sl["contact/gap"].start] = edge_contact(out[:n, sl["knife_tip"]], out[:n, sl["knife_heel"]],
                                                        scene.knife, scene.board.top).gap
    every = int(round(1.0 / (plant.spec.sensor.rate * plant.dt)))
    out[:n, sl["wrench_fresh"].start] = (np.arange(first, first + n) % every == 0)


def _poses(model, data, q: np.ndarray, points: list[int], kframe: int, link: int, load: list[int], wrist: int,
           kernel: str = "c"):
    """Per row of ``q`` (n x nq, the arm's joints first in qpos), after MuJoCo's kinematics and
    centre-of-mass stage on ``data``: the positions of the sites ``points`` (n x 4 x 3), the
    site ``kframe``'s rotation (n x 9, row-major), body ``link``'s position (n x 3) and rotation
    (n x 9), the centres of mass of the bodies ``load`` (n x len(load) x 3) and the site
    ``wrist``'s translational and rotational Jacobians (n x 3 x nv each) [m, -]. ``kernel`` "c":
    one call of ``vmdsl._batch.kinematics_rows`` (the GIL released), 2-3 us a row against ~12 us
    for the Python loop of ``kernel`` "python", which it falls back to where vmdsl.batch cannot
    bind MuJoCo's library."""
    import mujoco

    n = len(q)
    jv, jw = np.zeros((n, 3, model.nv)), np.zeros((n, 3, model.nv))
    width = 3 * len(points) + 9 + 3 + 9 + 3 * len(load)
    if kernel == "c":
        from vmdsl import batch

        try:
            batch._bind()
        except batch.Refused:
            kernel = "python"
    if kernel == "c":
        from vmdsl import _batch

        rows = np.empty((n, width))
        pieces = [(0, 3 * p, 3 * i, 3) for i, p in enumerate(points)]
        col = 3 * len(points)
        pieces += [(1, 9 * kframe, col, 9), (2, 3 * link, col + 9, 3), (3, 9 * link, col + 12, 9)]
        pieces += [(4, 3 * b, col + 21 + 3 * j, 3) for j, b in enumerate(load)]
        _batch.kinematics_rows(model._address, data._address, data.qpos, q,
                               (data.site_xpos, data.site_xmat, data.xpos, data.xmat, data.xipos),
                               np.array(pieces, dtype=np.int32).reshape(-1), rows, int(wrist), jv, jw)
        return (rows[:, :col].reshape(n, len(points), 3), rows[:, col: col + 9], rows[:, col + 9: col + 12],
                rows[:, col + 12: col + 21], rows[:, col + 21:].reshape(n, len(load), 3), jv, jw)
    site_pos, k_mat = np.zeros((n, len(points), 3)), np.zeros((n, 9))
    link_pos, link_rot = np.zeros((n, 3)), np.zeros((n, 9))
    load_pos = np.zeros((n, len(load), 3))
    qpos, xpos, xmat, xipos = data.qpos, data.xpos, data.xmat, data.xipos
    site_xpos, site_xmat = data.site_xpos, data.site_xmat
    kinematics, com_pos, jac_site = mujoco.mj_kinematics, mujoco.mj_comPos, mujoco.mj_jacSite
    nq = q.shape[1]
    for i in range(n):
        qpos[:nq] = q[i]
        kinematics(model, data)
        com_pos(model, data)
        jac_site(model, data, jv[i], jw[i], wrist)
        site_pos[i] = site_xpos[points]
        k_mat[i] = site_xmat[kframe]
        link_pos[i] = xpos[link]
        link_rot[i] = xmat[link]
        if load:
            load_pos[i] = xipos[load]
    return site_pos, k_mat, link_pos, link_rot, load_pos, jv, jw


class _PlantState(RobotState):
    """The plant's state as a :class:`RobotState`; ``wrench_ext`` (minus the wrist sensor's
    wrench) is computed when read: most ticks nobody does (the loop copies the sensor's own
    wrench into the log, in C), and a negation costs about 1 us."""

    __slots__ = ("plant",)

    @property
    def wrench_ext(self) -> np.ndarray:
        return -self.plant.wrench

    @wrench_ext.setter
    def wrench_ext(self, value) -> None:  # the dataclass constructor's None: the value is the plant's
        pass


class PlantStopped(BackendError):
    """The simulated arm stopped (a :class:`~vmdsl.sim.plant.PlantFault`): a ``robot_error``
    whose ``reason`` is the plant's (``reflex``, ``joint_velocity_limit``, ``non_finite``, ...;
    the loop's stop reason); ``moved``: the plant stepped before it stopped (a reflex trips on
    the state it reached, which the loop then logs)."""

    def __init__(self, fault: PlantFault):
        super().__init__("robot_error", f"stopped at t = {fault.time:.3f} s: {fault}")
        self.reason = fault.reason
        self.moved = fault.reason == "reflex"


class MujocoBackend(Backend):
    """A :class:`~vmdsl.sim.plant.Plant` behind the :class:`~vmdsl.hardware.backend.Backend`
    contract.

    plant: the plant (its profile's limits clip and rate-limit the torque again, as the arm's
    own torque interface would: a no-op for the loop's already limited command); q0: joint
    positions [rad] ``connect`` resets the plant to (None: the plant's automatic start pose).
    States carry the plant's wrist sensor as ``wrench_ext``, negated to the contract's sign (the
    wrench the robot applies to the environment); it is a force/torque sensor under the knife,
    not the Franka's estimate from joint torques, so it also feels the tool's inertia.
    A plant fault (a reflex, a joint beyond its range) ends the run for the plant's reason
    (:class:`PlantStopped`), as `vmdsl simulate` names it.

    The plant's own columns (:func:`plant_groups`: the contact sensor, the food, the wrist and
    knife points) are the backend's: the loop copies the per-tick ones with the row's other
    values in one C call (:meth:`log_plan`) and has the rest filled after the run
    (:meth:`after_run`, from the logged joint states; needs ``scene``, the plant's scene, for
    the knife's edge and the board; without it those columns stay NaN; ``stage(text)`` is told
    when it starts). ``read_state`` returns
    the same :class:`RobotState` each time, its arrays the plant's (valid until the next step,
    as the contract allows)."""

    realtime = False
    has_wrench = True
    has_tau_ext = False
    max_deadline_misses = None  # simulated time: a slow tick skips no cycle

    def __init__(self, plant: Plant, q0: np.ndarray | None = None, scene=None, stage=None):
        self.plant = plant
        self.scene = scene
        self.stage = stage  # stage(text): what the backend does after the run (a progress display), or None
        self.after_run_time = 0.0  # [s] wall time of after_run
        self.rate = 1.0 / plant.dt
        self.nq = plant.nq
        self._q0 = None if q0 is None else np.asarray(q0, dtype=float)
        self._connected = False
        self._dt = plant.dt
        self._state = _PlantState(0.0, 0, plant.q, plant.dq)
        self._state.plant = plant

    @property
    def connected(self) -> bool:
        return self._connected

    def connect(self, interrupted=None) -> None:
        self.plant.reset(self._q0)
        self._connected = True

    def read_state(self) -> RobotState:
        plant, state = self.plant, self._state
        state.seq = tick = plant._tick  # plant.tick without the property's call
        state.t = tick * self._dt  # plant.time, exact
        return state

    def log_groups(self) -> dict[str, int]:
        """The plant's columns beyond the loop's (:func:`plant_groups`)."""
        return plant_groups(self.plant)

    def log_plan(self, slices: dict[str, slice]) -> tuple[list, list[tuple[int, int, int, int]]]:
        """The plant's part of a row's copy plan (:func:`plant_plan`)."""
        return plant_plan(self.plant, slices)

    def after_run_chunk(self, chunk) -> None:
        """The columns computed from the logged joint states of a group of rows (a
        :class:`vmdsl.runlog.Chunk`, :func:`fill_chunk`), as each group is complete."""
        if self.scene is not None:
            start = time.perf_counter()
            fill_chunk(self.plant, chunk, self.scene)
            self.after_run_time += time.perf_counter() - start

    def start_torque_control(self) -> None:
        pass  # the plant holds zero torque after reset

    def write_torque(self, tau: np.ndarray) -> None:
        try:
            self.plant.step(tau)
        except PlantFault as fault:
            raise PlantStopped(fault) from None

    def stop(self) -> None:
        pass  # nothing moves between writes

    def close(self) -> None:
        self._connected = False

    def describe(self) -> dict:
        return {"backend": "mujoco", "scene": self.plant.spec.name, "rate": self.rate, "nq": self.nq,
                "seed": self.plant.seed}


def open_backend(profile, target, stack) -> MujocoBackend:
    """The registry's entry: the plant of ``target.scene`` (a scene, a scene name or path;
    None: ``rock_chop``) for ``profile``'s robot, noise ``target.seed``, started at
    ``target.q0`` (None: the scene's start pose)."""
    from vmdsl.sim.model import model_spec
    from vmdsl.sim.scene import Scene, load_scene

    scene = target.scene if isinstance(target.scene, Scene) else load_scene(
        target.scene or "rock_chop", {"robot": str(profile.source or profile.name)})
    return MujocoBackend(Plant(model_spec(scene), seed=target.seed), target.q0, scene)
