"""How wide is MuJoCo's joint-friction transition on the simulated FR3, against the sigmoid of
the identified Panda model (Gaz et al., IEEE RA-L 2019, phi2 [s/rad])?

Each joint in turn is driven by a slow torque ramp (0 to 1.2x its Coulomb level over --ramp
seconds, gravity off, the other joints unpowered) on the rock chop's plant; the friction row of
MuJoCo's constraint solver (``efc_force`` of mjCNSTR_FRICTION_DOF) gives the friction torque
against the joint's velocity. The width is the Coulomb level over the slope at zero velocity
(``F_c / (dF/dv)``; MuJoCo's Huber-shaped friction reaches F_c there, the sigmoid
``F_c tanh(v / v_w)`` of the identified model has ``v_w = 2 / phi2``).

    python benchmarks/friction_width.py [--timeconst 0.02,0.1,...] [--solimp 0.9] [--ramp 20] [--sigmoid]
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

#: the identified Panda's sigmoid steepness per joint [s/rad] (Gaz et al. 2019, Table)
PHI2 = np.array([5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336])


def sigmoid_width() -> np.ndarray:
    """The identified friction's transition width v_w = 2 / phi2 [rad/s] per joint."""
    return 2.0 / PHI2


def measure(model: mujoco.MjModel, joint: int, ramp: float) -> dict:
    """Drive ``joint`` with a torque ramp to 1.2 x its frictionloss; the friction torque [N*m]
    against its velocity [rad/s] and the width F_c / slope at zero [rad/s]."""
    data = mujoco.MjData(model)
    fc = float(model.dof_frictionloss[joint])
    steps = int(round(ramp / model.opt.timestep))
    v, f = np.empty(steps), np.empty(steps)
    for k in range(steps):
        data.ctrl[:] = 0.0
        data.ctrl[joint] = 1.2 * fc * k / steps
        mujoco.mj_step(model, data)
        rows = np.flatnonzero((data.efc_type == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF)
                              & (data.efc_id == joint))
        v[k] = data.qvel[joint]
        f[k] = data.efc_force[rows[0]] if rows.size else 0.0
    lin = np.abs(f) < 0.5 * fc  # the linear part (the sigmoid's too, to 10% of the slope)
    slope = -np.polyfit(v[lin], f[lin], 1)[0] if lin.sum() > 3 else np.nan
    sat = np.flatnonzero(np.abs(f) >= 0.99 * fc)
    return dict(width=fc / slope, slope=slope, v99=float(v[sat[0]]) if sat.size else np.nan,
                fmax=float(np.abs(f).max()))


def plant_model(timeconst: float | np.ndarray, solimp: float | None, sigmoid: bool = False) -> mujoco.MjModel:
    """The rock chop scene's MuJoCo model with the joints' friction time constant [s] and
    impedance, or (``sigmoid``) with the profile's ``friction_width`` set to 2 / phi2."""
    import dataclasses

    from vmdsl.sim.mjcf import build_spec, set_friction_width
    from vmdsl.sim.scene import load_scene

    scene = load_scene("rock_chop")
    spec = build_spec(scene)
    spec.option.gravity = [0.0, 0.0, 0.0]
    model = spec.compile()
    if sigmoid:
        set_friction_width(model, dataclasses.replace(scene.profile, friction_width=sigmoid_width()))
        return model
    model.dof_solref[:, 0] = timeconst
    if solimp is not None:
        model.dof_solimp[:, 0:2] = solimp
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--timeconst", default="0.02", help="comma-separated friction time constants [s]")
    ap.add_argument("--solimp", type=float, default=None, help="friction impedance d (dmin = dmax)")
    ap.add_argument("--ramp", type=float, default=20.0, help="ramp duration [s]")
    ap.add_argument("--sigmoid", action="store_true", help="also the profile's friction_width = 2 / phi2")
    args = ap.parse_args()
    target = sigmoid_width()
    print("joint                   " + " ".join(f"{j + 1:>7}" for j in range(7)))
    print("sigmoid 2/phi2 [rad/s]  " + " ".join(f"{w:7.4f}" for w in target))
    for tc in [float(t) for t in args.timeconst.split(",")] + (["width"] if args.sigmoid else []):
        model = plant_model(tc, args.solimp, sigmoid=tc == "width")
        res = [measure(model, j, args.ramp) for j in range(7)]
        tcs, d, dmax = model.dof_solref[:, 0], model.dof_solimp[:, 0], model.dof_solimp[:, 1]
        formula = model.dof_frictionloss / ((d / (1 - d)) / model.dof_invweight0 * 2 / (dmax * tcs))
        print(f"-- {'friction_width = 2/phi2' if tc == 'width' else f'time constant {tc:g} s'}")
        for label, row in (("time constant [s]", tcs), ("impedance d", d),
                           ("added inertia d/(1-d)", d / (1 - d)),
                           ("width [rad/s]", [r["width"] for r in res]), ("formula [rad/s]", formula),
                           ("99% of F_c at [rad/s]", [r["v99"] for r in res])):
            print(f"{label:<24}" + " ".join(f"{v:7.4f}" for v in row))


if __name__ == "__main__":
    main()
