"""The paper's adaptation experiment in the cutting model: a carrot that is harder from about
t = 20 s on (robots/scenes/rock_chop_carrot_hard.toml: toughness x ``--factor`` from 33 mm
into it), cut by rock_chop.vm's carrot set from a low k2 (``--k2``, 45 N/m: "k2 starts from a
low value, which is sufficient to cut through a carrot"), without and with the k2 adaptation
law (docs/food.md, "Adaptation"; docs/language.md, "Adaptation").

    PYTHONPATH=. python benchmarks/food_adapt.py [--factor 5] [--duration 45] [--k2 45]
                                                 [--alpha 15] [--error duration|height]

The law is a few lines added to rock_chop.vm's cut -> raise rule (:data:`LAWS`, the mechanism
file itself is not changed): every six cuts, k2 += alpha * e. ``--error duration`` (default):
e = the cut phase's length (``mode_time`` when the spine levels) minus ``t_cut``, its length
through the soft carrot at the starting k2 (positive: the knife took longer to come down, the
food held it). ``--error height``: e = the handle's height when the spine levels minus
``z_cut`` (the first reading of the paper's "mismatch between desired and achieved vertical
position"; it does not tell a cut-through from a film, docs/food.md). Each run reports its
separations before and after 20 s, when separation resumed, how the run ended and k2's
trajectory (the log's ``param/k2``). Not a timing benchmark: the numbers are counts and times
from the runs (seed 0).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
KEEPERS = ["k_ori=4000 N/m", "c_ori=60 N*s/m"]  # as benchmarks/food_success.py (the blade's sway)
RULE = "    count cuts\n}\nswitch raise -> cut"
#: The law's error term and its parameters, per ``--error``: the gain's unit makes k2 [N/m].
LAWS = {
    "duration": ("alpha * (mode_time - t_cut)",
                 "param alpha = {alpha} N/m/s in [0 N/m/s, 1e4 N/m/s]   # adaptation gain\n"
                 "param t_cut = 0.81 s                # the cut phase through the soft carrot at k2 = 45 N/m\n"),
    "height": ("alpha * (p2.z - z_cut)",
               "param alpha = {alpha} N/m^2 in [0 N/m^2, 1e7 N/m^2]   # adaptation gain\n"
               "param z_cut = 0.1116 m              # p2.z when the spine levels, soft carrot, k2 = 45 N/m\n"),
}
K2_BOUNDS = "in [20 N/m, 400 N/m]"


def adaptive_source(alpha: float, error: str = "duration") -> str:
    """rock_chop.vm with the adaptation law in its cut -> raise rule and k2 bounded."""
    text = (ROOT / "mechanisms" / "rock_chop.vm").read_text()
    if RULE not in text or "param k2 = 130 N/m" not in text:
        raise SystemExit("food_adapt: mechanisms/rock_chop.vm changed: its cut -> raise rule or k2 is not where "
                         "this script puts the law")
    term, params = LAWS[error]
    law = f"    count cuts\n    set k2 = k2 + {term} every 6 cuts\n}}\nswitch raise -> cut"
    text = text.replace(RULE, law).replace("param k2 = 130 N/m", f"param k2 = 130 N/m {K2_BOUNDS}")
    return text.replace("# ------------------------------------------------------------------ points",
                        params.format(alpha=alpha) + "\n# ------------------------------------------------------------------ points")


def run(adapt: bool, factor: float, duration: float, alpha: float, k2: float = 45.0,
        error: str = "duration") -> dict:
    """One run of the hardened carrot (toughness x ``factor``) from k2 [N/m], with or without
    the law; separations before and after 20 s, ``resumed``: the first separation after the
    longest pause after 20 s [s], and k2's changes (t [s], k2 [N/m])."""
    import vmdsl
    from vmdsl.sim import load_scene
    from vmdsl.simulate import simulate

    scene = load_scene("rock_chop_carrot_hard", {"food.model.harden_factor": factor})
    overrides = [f"x0={scene.slice_x0} m", *KEEPERS, f"k2={k2} N/m"]
    with tempfile.TemporaryDirectory() as folder:
        path = ROOT / "mechanisms" / "rock_chop.vm"
        if adapt:  # beside rock_chop.vm's copy, so its import of lib/plane.vm resolves
            path = Path(folder) / "rock_chop_adaptive.vm"
            (Path(folder) / "lib").symlink_to(ROOT / "mechanisms" / "lib")
            path.write_text(adaptive_source(alpha, error))
        mech = vmdsl.compile(path, params="carrot", overrides=overrides)
    result = simulate(mech, scene, duration, seed=0, record=False)
    sep = [e["t"] for e in result.log.events if e["kind"] == "separation"]
    changes = []
    if adapt:  # k2's trajectory: where the law changed it
        t, k2 = np.asarray(result.log["t"]).ravel(), np.asarray(result.log["param/k2"]).ravel()
        changes = [(float(t[i]), float(k2[i])) for i in np.flatnonzero(np.diff(k2)) + 1]
    late = [s for s in sep if s > 20.0]
    pause = np.diff([20.0, *late])  # the gaps between separations after 20 s [s]
    resumed = late[int(np.argmax(pause))] if late and pause.max() > 3.0 else None
    stopped = max((s for s in sep if s <= 20.0 + 3.0), default=None)
    return {"adapt": adapt, "message": result.message, "status": result.status, "before": sum(s <= 20.0 for s in sep),
            "after": len(late), "last": max(sep) if sep else None, "k2": changes, "resumed": resumed,
            "stopped": stopped}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--factor", type=float, default=5.0, help="toughness factor of the harder part (default 5, the scene's)")
    ap.add_argument("--duration", type=float, default=45.0, help="simulated time per run [s] (default 45)")
    ap.add_argument("--k2", type=float, default=45.0, help="k2 at the start [N/m] (default 45)")
    ap.add_argument("--alpha", type=float, default=None,
                    help="adaptation gain (default 15 N/m/s with --error duration, 4e4 N/m^2 with height)")
    ap.add_argument("--error", choices=sorted(LAWS), default="duration", help="the law's error term (default duration)")
    args = ap.parse_args(argv)
    if args.alpha is None:
        args.alpha = 15.0 if args.error == "duration" else 4e4
    top = 1e4 if args.error == "duration" else 1e7
    if not (1.0 <= args.factor <= 100.0 and 1.0 <= args.duration <= 120.0 and 0.0 <= args.alpha <= top
            and 20.0 <= args.k2 <= 400.0):
        print(f"food_adapt: --factor in [1, 100], --duration in [1, 120] s, --alpha in [0, {top:g}], "
              f"--k2 in [20, 400] N/m (got {args.factor:g}, {args.duration:g}, {args.alpha:g}, {args.k2:g})",
              file=sys.stderr)
        return 2
    unit = "N/m/s" if args.error == "duration" else "N/m^2"
    print(f"hardened carrot: toughness x {args.factor:g} from 33 mm in; k2 from {args.k2:g} N/m; "
          f"law: every 6 cuts k2 += alpha * e, e by {args.error}, alpha {args.alpha:g} {unit}; "
          f"{args.duration:g} s, seed 0\n")
    print("| run | separations up to 20 s | after 20 s | last before the pause [s] | resumed [s] | end | k2 changes (t [s], k2 [N/m]) |")
    print("|---|---|---|---|---|---|---|")
    for adapt in (False, True):
        r = run(adapt, args.factor, args.duration, args.alpha, args.k2, args.error)
        fmt = (lambda v: "-" if v is None else f"{v:.1f}")  # noqa: E731
        k2 = ", ".join(f"({t:.1f}, {v:.0f})" for t, v in r["k2"]) or "-"
        print(f"| {'with the law' if adapt else 'without'} | {r['before']} | {r['after']} | {fmt(r['stopped'])} "
              f"| {fmt(r['resumed'])} | {r['message']} | {k2} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
