"""A hand-written implementation of the paper's rock-chop controller, independent of vmdsl's
compiler: numpy for the forces, pinocchio frame Jacobians for the mapping to torques.

It follows the paper's equations directly ("Virtual cutting mechanisms design"):

    f(k, sigma, z) = sigma tanh(k |z| / sigma) z / |z|,        f(k, sigma, 0) = 0
    f_1 = f(k1, s1, p_a - p_1) + c1 (dp_a - dp_1)                tip -> sliding mass p_a
    f_2 = f(k2, s2, p_b - p_2) + c2 (dp_b - dp_2)                handle -> sliding mass p_b
    f_i = f(k_ori, s_ori, p_si - p_i) + c_ori (dp_si - dp_i)     i = 3..6, plane keepers
    f_e = k_e (p_home - p_e) - c_e dp_e                          weak elbow spring (simulations;
                                                                 p_home moves with the slicing plane)
    tau = sum_i J_i(q)^T f_i

The virtual masses' world positions and velocities are inputs (the controller's state).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

# The default (robustness) parameters of mechanisms/rock_chop.vm, from the paper's Table 5c,
# plus the choices of that file (elbow spring) [SI units].
PARAMS = dict(k1=30.0, sigma1=10.0, c1=1.0, k2=130.0, sigma2=25.0, c2=2.0, k_ori=800.0, sigma_ori=50.0,
              c_ori=10.0, k_elbow=200.0, c_elbow=20.0)
# rock_chop.vm's knife frame (the paper's "end effector" p1..p6 are given in): the profile's
# knife_mount moved along its own axes by KNIFE_FRAME_XYZ [m] and turned about its x axis by
# KNIFE_FRAME_ROT_X [rad] (`arm.knife_mount * move(0, 0, -25 mm) * rot_x(-0.06)`).
KNIFE_FRAME_XYZ = (0.0, 0.0, -0.025)
KNIFE_FRAME_ROT_X = -0.06
KNIFE_POINTS = {  # in the knife frame [m] (Table 5 caption)
    "p1": (0.0, 0.2, 0.05), "p2": (0.0, -0.2, 0.05),
    "p3": (0.0, 0.5, 0.0), "p4": (0.0, -0.5, 0.0), "p5": (0.0, 0.0, 0.5), "p6": (0.0, 0.0, -0.5),
}


def saturating(k: float, sigma: float, z: np.ndarray) -> np.ndarray:
    r = np.linalg.norm(z)
    if r == 0.0:
        return np.zeros(3)
    return sigma * np.tanh(k * r / sigma) * z / r


class RockChopReference:
    def __init__(self, model: pin.Model, knife_link: str, knife_xyz, knife_rpy, elbow_link: str, params=None):
        self.model = model.copy()
        self.p = dict(PARAMS, **(params or {}))
        link = self.model.getFrameId(knife_link)
        parent = self.model.frames[link]
        mount = parent.placement * pin.SE3(pin.rpy.rpyToMatrix(*knife_rpy), np.array(knife_xyz, dtype=float))
        mount = mount * pin.SE3(pin.rpy.rpyToMatrix(KNIFE_FRAME_ROT_X, 0.0, 0.0), np.array(KNIFE_FRAME_XYZ))
        self.frames = {}
        for name, local in KNIFE_POINTS.items():
            M = mount * pin.SE3(np.eye(3), np.array(local))
            self.frames[name] = self.model.addFrame(
                pin.Frame(name, parent.parentJoint, link, M, pin.FrameType.OP_FRAME))
        e = self.model.getFrameId(elbow_link)
        self.frames["elbow"] = self.model.addFrame(
            pin.Frame("elbow_point", self.model.frames[e].parentJoint, e, self.model.frames[e].placement,
                      pin.FrameType.OP_FRAME))
        self.data = self.model.createData()

    def points(self, q):
        pin.framesForwardKinematics(self.model, self.data, q)
        return {n: self.data.oMf[f].translation.copy() for n, f in self.frames.items()}

    def torque(self, q, dq, masses: dict[str, tuple[np.ndarray, np.ndarray]], home: np.ndarray) -> np.ndarray:
        """tau [N*m] for joint state (q, dq) and the virtual masses' world (position, velocity):
        masses["pa"], ["pb"], ["p3".."p6"] (the plane keepers)."""
        p = self.p
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        tau = np.zeros(self.model.nv)

        def point(name):
            fid = self.frames[name]
            J = pin.getFrameJacobian(self.model, self.data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            return self.data.oMf[fid].translation.copy(), J @ dq, J

        for name, mass, k, s, c in [("p1", "pa", p["k1"], p["sigma1"], p["c1"]),
                                    ("p2", "pb", p["k2"], p["sigma2"], p["c2"])] + \
                                   [(f"p{i}", f"p{i}", p["k_ori"], p["sigma_ori"], p["c_ori"]) for i in range(3, 7)]:
            x, v, J = point(name)
            xm, vm = masses[mass]
            f = saturating(k, s, xm - x) + c * (vm - v)
            tau += J.T @ f
        x, v, J = point("elbow")
        tau += J.T @ (p["k_elbow"] * (home - x) - p["c_elbow"] * v)
        return tau


class RockChopController(RockChopReference):
    """The whole controller written by hand (for benchmarks): virtual masses integrated with
    semi-implicit Euler, the two switch rules, the slice advance."""

    def __init__(self, *args, x0=0.45, thickness=0.003, r21=(0.43, -0.1), r22=(0.63, 0.4), pa_z=-0.1,
                 delta1=0.01, delta2=0.2, tau=0.1, kb=5000.0, m=0.1, dt=0.001, **kw):
        super().__init__(*args, **kw)
        self.x0, self.thickness, self.r21, self.r22 = x0, thickness, np.array(r21), np.array(r22)
        self.pa_z, self.delta1, self.delta2, self.dt, self.m = pa_z, delta1, delta2, dt, m
        self.kb, self.cb = kb, kb * tau + m / tau
        self.mode = "cut"

    def reset(self, q0):
        pts = self.points(q0)
        self.home = pts["elbow"]
        self.shift = 0.0
        self.mode = "cut"
        # free coordinates: pa (y), pb (y, z), keepers (y, z) in the slicing plane
        self.pos = {"pa": np.array([self.x0, pts["p1"][1], self.pa_z]),
                    "pb": np.array([self.x0, *self.r21])}
        for i in range(3, 7):
            self.pos[f"p{i}"] = np.array([self.x0, pts[f"p{i}"][1], pts[f"p{i}"][2]])
        self.vel = {k: np.zeros(3) for k in self.pos}

    def step(self, t, q, dq):
        pts = self.points(q)
        if self.mode == "cut" and abs(pts["p1"][2] - pts["p2"][2]) < self.delta1:
            self.mode = "raise"
            self.shift += self.thickness
            for k in self.pos:
                self.pos[k][0] += self.thickness
        elif self.mode == "raise" and abs(pts["p2"][2] - self.r22[1]) < self.delta2:
            self.mode = "cut"
        masses = {k: (self.pos[k], self.vel[k]) for k in self.pos}
        tau = self.torque(q, dq, masses, self.home + np.array([self.shift, 0.0, 0.0]))
        # forces on the masses (equal and opposite), only the in-plane components move them
        p = self.p
        ref = np.array([self.x0 + self.shift, *(self.r21 if self.mode == "cut" else self.r22)])
        dt = self.dt
        for name, mass, k, s, c in [("p1", "pa", p["k1"], p["sigma1"], p["c1"]),
                                    ("p2", "pb", p["k2"], p["sigma2"], p["c2"])] + \
                                   [(f"p{i}", f"p{i}", p["k_ori"], p["sigma_ori"], p["c_ori"]) for i in range(3, 7)]:
            J = pin.getFrameJacobian(self.model, self.data, self.frames[name], pin.LOCAL_WORLD_ALIGNED)[:3]
            x, v = pts[name], J @ dq
            f = -(saturating(k, s, self.pos[mass] - x) + c * (self.vel[mass] - v))
            k_eff, c_eff = k, c
            if mass == "pb":
                f += self.kb * (ref - self.pos[mass]) - self.cb * self.vel[mass]
                k_eff, c_eff = k + self.kb, c + self.cb
            # linearly implicit Euler per mass (stable for the stiff follower)
            dv = dt * (f - dt * k_eff * self.vel[mass]) / (self.m + dt * c_eff + dt * dt * k_eff)
            dv[0] = 0.0
            if mass == "pa":
                dv[2] = 0.0
            self.vel[mass] += dv
            self.pos[mass] += dt * self.vel[mass]
        return tau
