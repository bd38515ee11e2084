"""The simulated arm's collision reflex: what its own estimator would see as external load
(the board's push on the blade and, when the arm does not compensate the tool, the tool's
weight), compared with the robot profile's ``[reflex]`` thresholds, as the real FR3 does with
``tau_ext_hat_filtered`` and ``O_F_ext_hat_K`` (libfranka's ``set_collision_behavior``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from vmdsl.robots import RobotProfile

AXES = ("force x", "force y", "force z", "torque x", "torque y", "torque z")


class Reflex:
    """model, data: the plant's; profile: its thresholds (``reflex_torque`` [N*m],
    ``reflex_force`` [N]; None: not checked); enabled: the scene's ``reflex.enabled``;
    knife_body, knife_frame: the body the loads act on and the site of the knife frame K;
    contact: the view of the blade-board contact sensor; load_bodies: the bodies whose weight
    the arm does not compensate (an external load to its estimator)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, profile: RobotProfile, enabled: bool,
                 knife_body: int, knife_frame: int, contact: np.ndarray, load_bodies: tuple[int, ...]):
        self.model, self.data, self.profile = model, data, profile
        self.torque = profile.reflex_torque if enabled else None
        self.force = profile.reflex_force if enabled else None
        self.on = self.torque is not None or self.force is not None
        self.knife_body, self.knife_frame, self.contact = knife_body, knife_frame, contact
        self.load_bodies = load_bodies
        self._zero3 = np.zeros(3)
        self.load_weight = None  # (weight [N], its centre of mass in the knife body's frame [m])
        if load_bodies:
            mujoco.mj_forward(model, data)
            mass = sum(float(model.body_mass[b]) for b in load_bodies)
            com = sum(model.body_mass[b] * data.xipos[b] for b in load_bodies) / mass
            rot = data.xmat[knife_body].reshape(3, 3)
            self.load_weight = (mass * np.array(model.opt.gravity),
                                (rot.T @ (com - data.xpos[knife_body])).tolist())

    def external(self) -> tuple[np.ndarray, list[float]]:
        """(tau_ext [N*m] per joint, [f_ext [N], m_ext [N*m]] as floats, world axes, the moment
        about K's origin) of the last physics step: J^T f (MuJoCo's mj_applyFT) and
        (p - o_K) x f of each load f at its point p; plain floats for the rest (per tick)."""
        m, d = self.model, self.data
        c = self.contact
        tau = np.zeros(m.nv)
        ox, oy, oz = d.site_xpos[self.knife_frame].tolist()
        w = [0.0] * 6
        loads = []
        if self.load_weight is not None:  # the tool bodies are rigid on the knife body
            weight, (cx, cy, cz) = self.load_weight
            body = self.knife_body
            r = d.xmat[body].tolist()
            px, py, pz = d.xpos[body].tolist()
            loads.append((np.array([px + r[0] * cx + r[1] * cy + r[2] * cz,
                                    py + r[3] * cx + r[4] * cy + r[5] * cz,
                                    pz + r[6] * cx + r[7] * cy + r[8] * cz]), weight))
        if c[0] > 0:
            loads.append((np.array(c[4:7]), -np.array(c[1:4])))  # board on blade
        for point, force in loads:
            mujoco.mj_applyFT(m, d, force, self._zero3, point, self.knife_body, tau)
            x, y, z = point.tolist()
            x, y, z = x - ox, y - oy, z - oz
            fx, fy, fz = force.tolist()
            w[0] += fx
            w[1] += fy
            w[2] += fz
            w[3] += y * fz - z * fy
            w[4] += z * fx - x * fz
            w[5] += x * fy - y * fx
        return tau, w

    def tripped(self) -> tuple[str, str, float, float] | None:
        """(what, where, value, threshold) of the first threshold the external load exceeds
        (joint torques first, then the end-effector wrench), or None."""
        tau, wrench = self.external()
        torques = tau.tolist()
        if self.torque is not None and max(map(abs, torques)) > self.torque:
            i = max(range(len(torques)), key=lambda j: abs(torques[j]))
            name = self.profile.joint_names[i]
            return (f"torque on {name} {torques[i]:+.1f} N*m beyond the threshold {self.torque:g} N*m", name,
                    torques[i], self.torque)
        if self.force is not None and max(map(abs, wrench)) > self.force:
            i = max(range(6), key=lambda j: abs(wrench[j]))
            return (f"{AXES[i]} at the end effector {wrench[i]:+.1f} {'N' if i < 3 else 'N*m'} beyond the "
                    f"threshold {self.force:g}", AXES[i], wrench[i], self.force)
        return None
