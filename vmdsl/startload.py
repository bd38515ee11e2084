"""The load a mechanism puts on the robot in its first tick, against the robot's limits.

A mechanism whose springs are far from rest at the start pose commands its largest torques at
t = 0 (a stiff spring to a point 1 m away asks for 1019 N on the first tick, which faults a real
arm at once). :func:`start_warnings` runs the first tick on a copy of a fresh context and
reports, as W103 at the component that causes most of it, every joint whose torque exceeds the
profile's effort limit. Torques add up over components (``tau = -sum_c J_c^T F_c``, each
``F_c`` a function of its own coordinate), so each component's share is the tick with it
alone enabled.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .diagnostics import Diagnostic
from .units import NONE, J, format_dim

if TYPE_CHECKING:
    from .runtime import Mechanism


def first_torques(mech: "Mechanism", q0=None, t0: float = 0.0, only: int | None = None) -> np.ndarray:
    """The joint torques [N*m] of the first tick at the start pose ``q0`` [rad] (the profile's
    start pose by default), at rest, nothing measured at the wrist; with ``only`` a component
    index, of that component alone."""
    ctx = mech.new_context(q0, t0)
    if only is not None:
        lay = mech.lay
        enabled = ctx.buf[lay["enabled"]:lay["enabled"] + len(mech.component_names)]
        enabled[:] = 0.0
        enabled[only] = 1.0
    q = mech._q(q0)
    return np.array(mech.step(ctx, t0, q, np.zeros(mech.program.nq), np.zeros(6)), dtype=float)


def start_warnings(mech: "Mechanism", q0=None, t0: float = 0.0, where: str | None = None) -> list[Diagnostic]:
    """W103 for each component that causes most of a first-tick torque above the profile's
    effort limit (``tau_max``), naming the joints, the torques and the limits. None when the
    first tick cannot run (unstable, a value that cannot be computed): running says why.
    q0: the start pose [rad] (None: the profile's); where: what that pose is, for the message
    (default "the <profile>'s start pose"). Emits: W103."""
    profile = mech.profile
    if profile is None or mech.program.nq == 0:
        return []
    limits = np.asarray(profile.tau_max, dtype=float)
    try:
        tau = first_torques(mech, q0, t0)
    except (FloatingPointError, ValueError):  # an unstable or uncomputable first tick: the run reports it
        return []
    over = [j for j in range(len(tau)) if abs(tau[j]) > limits[j]]
    if not over:
        return []
    # each component's share: the tick with it alone enabled
    shares = np.array([first_torques(mech, q0, t0, only=c) for c in range(len(mech.component_names))])
    by_component: dict[int, list[int]] = {}
    for j in over:
        by_component.setdefault(int(np.argmax(np.abs(shares[:, j]))), []).append(j)
    out = []
    for c, joints in by_component.items():
        comp = mech.program.components[c]
        force = mech.element(_started(mech, q0, t0), comp.name)["force"]
        dim = comp.coord.type.dim
        unit = "N*m" if dim == NONE else format_dim(J / dim)  # a torque on an angle
        listed = ", ".join(f"{profile.joint_names[j]} {tau[j]:.4g} N*m (limit {limits[j]:g} N*m; "
                           f"{shares[c, j]:.4g} N*m from it)" for j in joints)
        pose = where or f"the {profile.name} profile's start pose"
        out.append(Diagnostic(
            "W103", f"at t = {t0:g} s from {pose} {comp.category} '{comp.name}' pushes the {profile.name} beyond its "
            f"torque limits: {listed}; its force is {abs(float(force)):.4g} {unit}", comp.span,
            hint="the robot stops (or saturates) at its first tick: start closer to the springs' rest, "
            "soften them (a tanh spring saturates), or let a follower bring the target in"))
    return out


def _started(mech: "Mechanism", q0, t0: float):
    """A context after its first tick (the element outputs of that tick)."""
    ctx = mech.new_context(q0, t0)
    mech.step(ctx, t0, mech._q(q0), np.zeros(mech.program.nq), np.zeros(6))
    return ctx
