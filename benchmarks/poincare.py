"""What makes the rock chop's return map non-smooth (docs/poincare.md): the certificate and the
free run's convergence with the plant as it is and with parts of it lifted, in a diagnostic
copy of the plant (never in vmdsl itself):

- ``limit``: the FR3's torque rate limit (1 N*m per tick) lifted;
- ``friction``: MuJoCo's joint friction (``dof_frictionloss``) set to zero;
- ``locate``: the switch instants left on the 1 ms tick (no locating inside the tick);
- ``soft<T>``: every joint's friction time constant (``dof_solref[:, 0]``) set to T [s];
- ``sigmoid`` / ``sigmoid<D>``: each joint's friction time constant set so that MuJoCo's
  friction transition is as wide as the identified Panda sigmoid's (benchmarks/friction_width.py:
  F_c / slope at zero = 2 / phi2), with the friction impedance kept (0.9) or set to D
  (``dof_solimp[:, 0:2]``; a small D removes the inertia the soft constraint adds while it sticks);
  ``sigmoid<D>x<S>``: the transition S times as wide;
- ``tanh``: MuJoCo's joint friction replaced by the identified sigmoid itself,
  ``-F_c tanh(v phi2 / 2)`` applied as a joint torque (``qfrc_applied``) each physics step.

For each: the free run's last steps max|x_{n+1} - x_n| (a smooth map settles geometrically),
max|lambda| at eps/3, eps and 3 eps, and the free-run decay factor.

    python benchmarks/poincare.py [--params sim] [--lift none,limit,friction,limit+friction,locate,sigmoid0.01]
                                  [--perturb contact|all] [--eps 0.01|1mm] [--central] [--settle 10]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def lifted_rollout(lift: set[str]):
    """A Rollout class whose plant has the ``lift`` parts removed after it is built."""
    from vmdsl.rollout import Rollout

    class Diagnostic(Rollout):
        def __init__(self, *args, **kwargs):
            if "locate" in lift:
                kwargs["locate_switches"] = False
            super().__init__(*args, **kwargs)
            if "limit" in lift:
                self.plant.guard.step_max[:] = 1e9  # diagnostic only: the limiter of the plant
            model = self.plant.model
            for tag in lift:
                if tag.startswith("soft"):
                    model.dof_solref[:, 0] = float(tag[4:])
                if tag.startswith("sigmoid"):
                    impedance, _, scale = tag[7:].partition("x")
                    if impedance:
                        model.dof_solimp[:, 0:2] = float(impedance)
                    model.dof_solref[:, 0] = sigmoid_timeconst(model) * float(scale or 1.0)
            if "tanh" in lift:  # the identified sigmoid itself as an applied torque
                self._tanh_friction()
            if "friction" in lift:
                model.dof_frictionloss[:] = 0.0

        def _tanh_friction(self):
            from friction_width import sigmoid_width

            plant, step = self.plant, self.plant.step
            assert plant._substeps == 1, "the applied friction is held for one physics step"
            level, width = plant.model.dof_frictionloss.copy(), sigmoid_width()
            plant.model.dof_frictionloss[:] = 0.0
            qfrc, qvel = plant.data.qfrc_applied, plant.data.qvel

            def friction_step(tau):
                qfrc[:] = -level * np.tanh(qvel / width)
                step(tau)

            plant.step = friction_step

    return Diagnostic


def sigmoid_timeconst(model) -> np.ndarray:
    """The friction time constants [s] that make each joint's transition width
    F_c / slope at zero equal the identified sigmoid's 2 / phi2 (MuJoCo's soft friction: slope
    d / (1 - d) / invweight0 * 2 / (dmax tc) [N*m*s/rad])."""
    from friction_width import sigmoid_width

    d, dmax = model.dof_solimp[:, 0], model.dof_solimp[:, 1]
    return 2 * d * sigmoid_width() / (model.dof_frictionloss * dmax * (1 - d) * model.dof_invweight0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", default="sim")
    ap.add_argument("--lift", default="none,limit,friction,limit+friction,locate")
    ap.add_argument("--perturb", default="contact", choices=("contact", "all"))
    ap.add_argument("--eps", default="0.01", help="as vmdsl poincare --eps: 0.01 (state units) or 1mm (tip motion)")
    ap.add_argument("--central", action="store_true")
    ap.add_argument("--settle", type=float, default=10.0,
                    help="free run before the crossings [s] (as vmdsl poincare --settle; 2 keeps a transient "
                         "to fit the decay on where the motion settles within 10 s)")
    args = ap.parse_args()
    import vmdsl
    from vmdsl import poincare
    from vmdsl.cli import parse_eps
    from vmdsl.sim.scene import load_scene

    eps, unit = parse_eps(args.eps)
    scene = load_scene("rock_chop")
    params = None if args.params == "default" else args.params
    mech = vmdsl.compile(ROOT / "mechanisms" / "rock_chop.vm", params=params, overrides={"x0": scene.slice_x0})
    print(f"--params {args.params} --perturb {args.perturb} --eps {args.eps} --settle {args.settle:g}")
    print(f"{'lifted':<16} {'wall':>5} {'last free-run steps':<30} {'eps/3':>7} {'eps':>7} {'3eps':>7} {'decay':>7} "
          f"{'dirs':>4}")
    for combo in args.lift.split(","):
        lift = set() if combo == "none" else set(combo.split("+"))
        t0 = time.perf_counter()
        try:
            cert = poincare.certify(mech, scene, central=args.central, perturb=args.perturb, eps=eps,
                                    eps_unit=unit, rollout=lifted_rollout(lift), settle=args.settle)
        except Exception as exc:  # a diagnostic: say what stopped this combination, go on
            print(f"{combo:<16} {time.perf_counter() - t0:>4.0f}s failed: {type(exc).__name__}: {exc}", flush=True)
            continue
        steps = " ".join(f"{f['step']:.0e}" for f in cert.free_run[-5:])
        decay = f"{cert.decay_rate:.3f}" if cert.decay_rate is not None else "-"
        c = cert.checks
        print(f"{combo:<16} {time.perf_counter() - t0:>4.0f}s {steps:<30} {c.get('eps/3', float('nan')):>7.3f} "
              f"{cert.max_abs:>7.3f} {c.get('3eps', float('nan')):>7.3f} {decay:>7} {cert.perturbations.size:>4}",
              flush=True)


if __name__ == "__main__":
    main()
