"""Automatic start pose: inverse kinematics (pinocchio, damped least squares) putting the knife
frame K at the model's start target (:func:`vmdsl.sim.model.start_target`: above the first
slice, the blade over the food region, clear of food and board). It reads the model
specification only (scene -> model spec -> start pose).
"""

from __future__ import annotations

import math

import numpy as np

from vmdsl.robots import RobotProfile
from vmdsl.sim.model import as_model
from vmdsl.sim.schema import SceneError

#: Stay this far inside the joint ranges [rad].
LIMIT_MARGIN = 0.02


_MODELS: dict[tuple, tuple] = {}


def _knife_model(profile: RobotProfile, spec=None):
    """(model, frame id) with ``spec`` (default: the knife_mount frame) added, cached."""
    spec = spec or profile.frames["knife_mount"]
    key = (str(profile.urdf_path), profile.joint_names, spec)
    if key not in _MODELS:
        _MODELS[key] = _build_knife_model(profile, spec)
    return _MODELS[key]


def _build_knife_model(profile: RobotProfile, spec):
    import pinocchio as pin

    model = profile.pin_model().copy()
    parent = model.getFrameId(spec.link)
    if parent >= len(model.frames):
        raise SceneError(f"link {spec.link!r} is not in the pinocchio model of {profile.name}")
    frame = model.frames[parent]
    placement = frame.placement * pin.SE3(spec.rotation(), np.array(spec.xyz, dtype=float))
    fid = model.addFrame(
        pin.Frame("vmdsl_knife_frame", int(frame.parentJoint), int(parent), placement,
                  pin.FrameType.OP_FRAME)
    )
    return model, int(fid)


def knife_frame_model(profile: RobotProfile):
    """(pinocchio model, frame id) of the reduced model with the knife frame K added as
    ``vmdsl_knife_frame``. Cached per profile; do not modify the model."""
    return _knife_model(profile)


#: (profile, start target, (tol, max_iter), pose) of the last :func:`start_pose` (both immutable)
_LAST_POSE: list[tuple] = []


def start_pose(model, *, tol: float = 1e-10, max_iter: int = 300) -> np.ndarray:
    """Joint positions [rad] reaching the start target of ``model`` (a
    :class:`~vmdsl.sim.model.ModelSpec`, or a scene made into one), found by damped least
    squares from its seed if the scene gives one, else from ``profile.q_start`` (base and last
    joint turned towards the target), with a null-space pull towards that seed and joint
    ranges enforced (``LIMIT_MARGIN`` inside).

    tol: twist error norm to reach [m, rad]. Raises :class:`SceneError` if it cannot. The last
    pose found is kept for the same profile and target (a run asks three times: before taking
    its folder, for the plant and for the backend).
    """
    spec = as_model(model)
    profile, target = spec.profile, spec.start
    last = _LAST_POSE[0] if _LAST_POSE else None
    if last is not None and last[0] is profile and last[1] is target and last[2] == (tol, max_iter):
        return last[3].copy()
    q = _start_pose(profile, target, tol, max_iter)
    _LAST_POSE[:] = [(profile, target, (tol, max_iter), q.copy())]
    return q


def _start_pose(profile: RobotProfile, target, tol: float, max_iter: int) -> np.ndarray:
    if target.q:  # given as joint angles (the scene checked them against the ranges)
        return np.array(target.q, dtype=float)
    seed = target.seed
    if target.frame is not None:  # a named frame at a pose, from the seed or the profile's start
        q_seed = np.array(seed if seed else profile.q_start, dtype=float)
        return solve_ik(profile, target.rot, target.pos, q_seed=q_seed, tol=tol, max_iter=max_iter,
                        frame=target.frame)
    if seed and len(seed) != profile.nq:
        raise SceneError(f"start.seed has {len(seed)} angles; robot {profile.name!r} has "
                         f"{profile.nq} joints")
    return solve_ik(profile, target.rot, target.pos, q_seed=np.array(seed) if seed else None, tol=tol,
                    max_iter=max_iter)


def solve_ik(profile: RobotProfile, rot: np.ndarray, pos: np.ndarray, *, q_seed=None,
             tol: float = 1e-10, max_iter: int = 300, frame=None) -> np.ndarray:
    """Joint positions [rad] putting the knife frame K (or ``frame``, a
    :class:`~vmdsl.robots.FrameSpec`) at (rot, pos) in the world."""
    import pinocchio as pin

    model, fid = _knife_model(profile, frame)
    data = model.createData()
    target = pin.SE3(np.asarray(rot, dtype=float), np.asarray(pos, dtype=float))
    lo = profile.q_lower + LIMIT_MARGIN
    hi = profile.q_upper - LIMIT_MARGIN
    if q_seed is None:
        q_seed = np.array(profile.q_start, dtype=float)
        pin.framesForwardKinematics(model, data, q_seed)
        p0 = data.oMf[fid].translation
        turn = math.atan2(pos[1], pos[0]) - math.atan2(p0[1], p0[0])
        q_seed[0] += turn
        q_seed[-1] += turn  # keep the knife's yaw: the last axis points down at q_start
    q_seed = np.clip(np.asarray(q_seed, dtype=float), lo, hi)
    q = q_seed.copy()
    eye6 = np.eye(6)
    err_norm = math.inf
    for _ in range(max_iter):
        pin.framesForwardKinematics(model, data, q)
        err = pin.log6(data.oMf[fid].actInv(target)).vector
        err_norm = float(np.linalg.norm(err))
        if err_norm < tol:
            return q
        jac = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)
        damping = 1e-8 + 1e-3 * min(err_norm, 1.0) ** 2
        jjt = jac @ jac.T + damping * eye6
        step = jac.T @ np.linalg.solve(jjt, err)
        if err_norm > 1e-4:  # null space: drift towards the seed posture while far away
            null = (q_seed - q) - jac.T @ np.linalg.solve(jjt, jac @ (q_seed - q))
            step += 0.1 * null
        biggest = np.abs(step).max()
        if biggest > 0.2:
            step *= 0.2 / biggest
        q = np.clip(q + step, lo, hi)
    if frame is not None:
        raise SceneError(
            f"no start pose: frame {frame.name!r} cannot reach {np.round(pos, 3).tolist()} m with "
            f"start.rpy (residual {err_norm:.2e}); move start.position closer to the robot or "
            f"change start.rpy")
    raise SceneError(
        f"no start pose: the knife frame cannot reach {np.round(pos, 3).tolist()} m with the "
        f"requested orientation (residual {err_norm:.2e}); move slice.x0 or the food region "
        f"closer to the robot, or lower board.height_offset"
    )
