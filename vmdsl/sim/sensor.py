"""The plant's wrist force/torque sensor: MuJoCo's force and torque sensors at the ``wrist``
site (every physics step, site axes) turned into what a real F/T sensor outputs: a sample every
``1 / rate`` s, held in between, the mean over its window (``filter = "mean"``) or the last
physics step (``"sample"``), tared, with seeded noise, in world axes.
"""

from __future__ import annotations

import mujoco
import numpy as np

from vmdsl.sim.scene import SensorSpec

#: Sensor noise is drawn this many samples at a time (same seed, same sequence).
NOISE_BLOCK = 256


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (numpy's is ~50x slower on tiny arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


class WristSensor:
    """The wrench the knife (everything below the sensor's measuring face) exerts on the wrist,
    at the ``wrist`` site, world axes [N, N*m].

    model, data: the plant's MuJoCo model and data; spec: rate, noise, tare and filter;
    sample_every: control ticks per sample; knife_body: the body whose wrench is measured;
    seed: the noise generator's seed. The plant calls :meth:`reset`, adds every physics step's
    reading to :attr:`window_sum` (``window_steps`` counts them) and calls :meth:`sample`
    every ``sample_every`` ticks; :attr:`wrench` is the held output, :attr:`fresh` whether it
    was sampled at the current tick."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, spec: SensorSpec, sample_every: int,
                 knife_body: int, seed: int):
        self.data = data
        self.spec = spec
        self.sample_every = sample_every
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "wrist")
        adr = int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "wrist_force")])
        self.ft = data.sensordata[adr:adr + 6]  # view: force, torque (site axes)
        self.knife_body = knife_body
        self.tool_mass = float(model.body_mass[knife_body])
        self.gravity = np.array(model.opt.gravity)
        self.mean = spec.filter == "mean"
        self.window_sum = np.zeros(6)
        self.window_steps = 0
        self.bias = np.zeros(6)  # sensor frame
        self._bias_list = [0.0] * 6
        self.wrench = np.zeros(6)
        self.fresh = False
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.noise = np.zeros((0, 6))
        self.noise_next = 0

    def reset(self) -> None:
        """Re-seed the noise, tare (``tare = "reset"``: the tool's weight in sensor axes at
        this pose) and sample the instantaneous wrench (MuJoCo's forward pass evaluated it)."""
        self.rng = np.random.default_rng(self.seed)
        self._refill_noise()
        self.bias[:] = self._weight_in_sensor_axes() if self.spec.tare == "reset" else 0.0
        self._bias_list = self.bias.tolist()
        self.window_sum[:] = 0.0
        self.window_steps = 0
        self.sample()

    def sample(self) -> None:
        """Output a sample: the wrench the knife exerts on the wrist (= minus the wrench the
        wrist applies to the knife), at the wrist point, minus the tare, plus noise; world
        axes. The wrench is the mean over the physics steps since the last sample (``filter =
        "mean"``) or that of the last step (``"sample"``, and at reset), taken in sensor axes
        (as the sensor measures it) and rotated to the world with the current pose. (Isotropic
        noise has the same law in sensor and world axes; the tare is a constant in sensor axes,
        rotated here.) Plain floats: this runs at 100 Hz inside the 1 kHz loop."""
        if self.mean and self.window_steps:
            s = (self.window_sum / self.window_steps).tolist()
        else:
            s = self.ft.tolist()
        self.window_sum[:] = 0.0
        self.window_steps = 0
        # MuJoCo's force/torque sensors give the link -> knife wrench in site axes; the
        # output convention is knife -> wrist, world axes.
        tare = self.spec.tare
        if tare == "reset":
            s = [-a - c for a, c in zip(s, self._bias_list)]
        else:
            s = [-a for a in s]
        rot = self.data.site_xmat[self.site].tolist()  # row-major 3x3, site to world
        w = [0.0] * 6
        for i in range(3):
            r0, r1, r2 = rot[3 * i:3 * i + 3]
            w[i] = r0 * s[0] + r1 * s[1] + r2 * s[2]
            w[3 + i] = r0 * s[3] + r1 * s[4] + r2 * s[5]
        if tare == "gravity":
            g = self.weight_in_world().tolist()
            w = [a - c for a, c in zip(w, g)]
        k = self.noise_next
        if k == len(self.noise):
            self._refill_noise()
            k = 0
        n = self.noise[k].tolist()
        self.noise_next = k + 1
        self.wrench[:] = [a + e for a, e in zip(w, n)]
        self.fresh = True

    def _refill_noise(self) -> None:
        block = self.rng.standard_normal((NOISE_BLOCK, 6))
        block[:, :3] *= self.spec.force_noise
        block[:, 3:] *= self.spec.torque_noise
        self.noise = block
        self.noise_next = 0

    def weight_in_world(self) -> np.ndarray:
        """The wrench the tool side's weight exerts on the wrist, world axes."""
        d = self.data
        f = self.tool_mass * self.gravity
        tau = cross(d.xipos[self.knife_body] - d.site_xpos[self.site], f)
        return np.concatenate([f, tau])

    def _weight_in_sensor_axes(self) -> np.ndarray:
        """:meth:`weight_in_world` in sensor axes (the ``reset`` tare)."""
        rot = self.data.site_xmat[self.site].reshape(3, 3)
        w = self.weight_in_world()
        return np.concatenate([rot.T @ w[:3], rot.T @ w[3:]])

    def get_state(self) -> tuple:
        return (self.wrench.copy(), self.fresh, self.rng.bit_generator.state, self.noise.copy(), self.noise_next,
                self.window_sum.copy(), self.window_steps)

    def set_state(self, wrench, fresh, rng_state, noise, noise_next, window_sum, window_steps) -> None:
        self.wrench[:] = wrench
        self.fresh = fresh
        self.rng.bit_generator.state = rng_state
        self.noise = noise.copy()
        self.noise_next = noise_next
        if window_sum is None:
            self.window_sum[:] = 0.0
            self.window_steps = 0
        else:
            self.window_sum[:] = window_sum
            self.window_steps = window_steps
