"""What a plant says about its tool and the contact: sites, their Jacobians and velocities,
the knife frame and the blade-board contact, from the MuJoCo model and data of a
:class:`~vmdsl.sim.plant.Plant` (mixed into it).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class BladeContact:
    """The blade-board contact of the last physics step (all zeros/None if none).

    point: world position [m]; point_knife: the same point in the knife frame K [m];
    normal_force [N] (board on blade, >= 0); tangential_force: world vector [N];
    penetration [m] (>= 0 when touching).
    """

    in_contact: bool
    point: np.ndarray
    point_knife: np.ndarray
    normal_force: float
    tangential_force: np.ndarray
    penetration: float


class SiteQueries:
    """Site and contact queries of a plant. Needs ``model``, ``data``, ``_site`` (name ->
    site id), ``_site_wrist``, ``_k_site``, ``_edge_geom``, ``_board_geom``, ``_contact`` (the
    contact sensor's view), ``_vel6`` (scratch) and ``_tick`` / ``_kin_tick``."""

    def _update_kinematics(self) -> None:
        if self._kin_tick != self._tick:
            m, d = self.model, self.data
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            self._kin_tick = self._tick

    def site_position(self, name: str) -> np.ndarray:
        """World position [m] of a site (``flange``, ``wrist``, ``knife_frame``,
        ``knife_tip``, ``knife_heel``) at the current state; a copy."""
        if name not in self._site:
            raise KeyError(f"no site {name!r}; sites: {', '.join(self._site)}")
        self._update_kinematics()
        return self.data.site_xpos[self._site[name]].copy()

    def site_rotation(self, name: str) -> np.ndarray:
        """World rotation (3x3) of a site; a copy."""
        if name not in self._site:
            raise KeyError(f"no site {name!r}; sites: {', '.join(self._site)}")
        self._update_kinematics()
        return self.data.site_xmat[self._site[name]].reshape(3, 3).copy()

    def site_velocity(self, name: str) -> np.ndarray:
        """World linear velocity [m/s] of a site at the current state."""
        self._update_kinematics()
        res = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE,
                                 self._site[name], res, 0)
        return res[3:].copy()

    def site_jacobian(self, name: str) -> np.ndarray:
        """(6, nq) world-aligned Jacobian of a site: rows linear [m/rad] then angular."""
        self._update_kinematics()
        jp = np.zeros((3, self.model.nv))
        jr = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jp, jr, self._site[name])
        return np.vstack([jp, jr])

    def wrist_position(self) -> np.ndarray:
        """World position of the wrist (the sensor's measuring point) [m]."""
        return self.site_position("wrist")

    def wrist_velocity(self) -> np.ndarray:
        """World linear velocity of the wrist point [m/s]."""
        return self.site_velocity("wrist")

    def wrist_state(self) -> np.ndarray:
        """Wrist position [m] and linear velocity [m/s] in one (6,) array, world axes; the
        cheapest way to log both every tick."""
        self._update_kinematics()
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE,
                                 self._site_wrist, self._vel6, 0)
        out = np.empty(6)
        out[:3] = self.data.site_xpos[self._site_wrist]
        out[3:] = self._vel6[3:]
        return out

    def knife_tip_position(self) -> np.ndarray:
        return self.site_position("knife_tip")

    def knife_heel_position(self) -> np.ndarray:
        """World position of the heel's edge point [m]."""
        return self.site_position("knife_heel")

    def knife_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """(rot, pos) of the knife frame K in the world."""
        return self.site_rotation("knife_frame"), self.site_position("knife_frame")

    def gravity_torque(self) -> np.ndarray:
        """The gravity compensation applied in the last step [N*m] (not part of
        :attr:`applied_torque`): the robot's links, and the tool's weight only with
        ``tool.gravity_compensated``."""
        return self.data.qfrc_gravcomp.copy()

    def blade_contact(self) -> BladeContact:
        """The blade-board contact of the last physics step: MuJoCo's contact sensor (the net
        force of all the pair's contacts, a cylinder on a plane makes one to three, and its
        point), with the normal along the board's up axis; ``point_knife`` uses the current
        knife pose (off by at most one step of motion, ~0.1 mm at 0.1 m/s); ``penetration``
        is the deepest contact's."""
        c = self._contact
        if c[0] <= 0:
            z = np.zeros(3)
            return BladeContact(False, z, z.copy(), 0.0, z.copy(), 0.0)
        d = self.data
        f_world = -np.array(c[1:4])  # the sensor gives the force on the board
        fn = float(f_world[2])
        ft = f_world - np.array([0.0, 0.0, fn])
        point = np.array(c[4:7])
        depth = 0.0
        pair = {self._edge_geom, self._board_geom}
        for i in range(d.ncon):
            con = d.contact[i]
            if {int(con.geom[0]), int(con.geom[1])} == pair:
                depth = max(depth, -float(con.dist))
        self._update_kinematics()  # knife pose now; the contact is from the last step
        rot = d.site_xmat[self._k_site].reshape(3, 3)
        origin = d.site_xpos[self._k_site]
        return BladeContact(True, point, rot.T @ (point - origin), abs(fn), ft, depth)

