"""rock_chop.vm's torques against the hand-written reference of the paper's equations
(tests/reference_rock_chop.py), over random states in both modes, on the FR3 and the Panda."""

from __future__ import annotations

import numpy as np
import pytest

import vmdsl
from conftest import MECHANISMS
from reference_rock_chop import RockChopReference

ROCK_CHOP = MECHANISMS / "rock_chop.vm"


def make(robot=None):
    # switching disabled (delta = 0 never fires) so that the test sets the mode itself
    mech = vmdsl.compile(ROCK_CHOP, robot=robot, overrides={"delta1": 0.0, "delta2": 0.0})
    spec = mech.profile.frames["knife_mount"]
    ref = RockChopReference(mech.profile.pin_model(), spec.link, spec.xyz, spec.rpy,
                            mech.profile.frames["elbow"].link)
    return mech, ref


def masses_world(mech, ctx):
    """World positions and velocities of the virtual masses, read from vmdsl's state layout
    (task frame = world shifted by x0; pa slides along y, the others in the yz plane)."""
    x0 = ctx.params["x0"]
    x, v = ctx.x_virtual, ctx.v_virtual
    out, k = {}, 0
    for name in mech.program.mass_names:
        m = mech.mech.masses[name]
        pos, vel = np.array([x0, 0.0, 0.0]), np.zeros(3)
        for axis, fixed in enumerate(m.fixed):
            if fixed is not None:
                pos[axis] += fixed.value if hasattr(fixed, "value") else ctx.params["pa_z"]
        for axis in m.free:
            pos[axis] += x[k]
            vel[axis] = v[k]
            k += 1
        out[name.split(".")[0]] = (pos, vel)
    return out


@pytest.mark.parametrize("robot", ["fr3", "panda"])
@pytest.mark.parametrize("mode", ["cut", "raise"])
def test_torques_match_reference(robot, mode):
    if robot == "panda":
        pytest.importorskip("pinocchio")
        from vmdsl.robots import ProfileError, load_profile

        try:
            load_profile("panda")
        except ProfileError as exc:
            pytest.skip(f"Panda profile unavailable: {exc}")
    mech, ref = make(robot)
    rng = np.random.default_rng(42)
    prof = mech.profile
    for trial in range(25):
        q_home = prof.q_start + rng.normal(0, 0.05, prof.nq)
        ctx = mech.new_context(q_home)
        home = ref.points(q_home)["elbow"]
        ctx.buf[mech.lay["mode"]] = mech.mode_names.index(mode)
        q = np.clip(q_home + rng.normal(0, 0.3, prof.nq), prof.q_lower, prof.q_upper)
        dq = rng.normal(0, 0.8, prof.nq)
        ctx.x_virtual[:] += rng.normal(0, 0.1, mech.program.nv)
        ctx.v_virtual[:] = rng.normal(0, 0.5, mech.program.nv)
        masses = masses_world(mech, ctx)
        tau = mech.step(ctx, 0.001 * trial, q, dq).copy()
        expected = ref.torque(q, dq, masses, home)
        np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9)
        assert not ctx.events


def test_mode_changes_only_the_reference():
    """pb follows r21 or r22; the torques depend on the mode only through pb, so with pb held
    fixed both modes give the same torque."""
    mech, _ = make()
    ctx = mech.new_context()
    q, dq = mech.profile.q_start, np.full(7, 0.1)
    other = ctx.copy()
    other.buf[mech.lay["mode"]] = mech.mode_names.index("raise")
    np.testing.assert_allclose(mech.step(ctx, 0.0, q, dq), mech.step(other, 0.0, q, dq), atol=1e-12)
    assert not np.allclose(ctx.v_virtual, other.v_virtual)  # but pb is pulled differently
