"""Energy: passivity without switching, and the elastic energy each switch injects."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import vmdsl
from conftest import MECHANISMS, FIXTURES


def free_motion(mech, seconds=2.0, seed=0):
    """Robot (no gravity: the arm compensates it) and mechanism integrated together with
    pinocchio's forward dynamics; returns the total energy at every tick [J]."""
    model = mech.profile.pin_model().copy()
    model.gravity.linear[:] = 0.0
    model.armature[:] = mech.profile.armature
    data = model.createData()
    rng = np.random.default_rng(seed)
    q = mech.profile.q_start + rng.normal(0, 0.1, 7)
    dq = rng.normal(0, 0.3, 7)
    ctx = mech.new_context(mech.profile.q_start)
    dt = mech.control_period
    energy = []
    for k in range(int(seconds / dt)):
        tau = mech.step(ctx, k * dt, q, dq).copy()
        e = mech.energy(ctx)
        energy.append(0.5 * dq @ pin.crba(model, data, q) @ dq + e["virtual_kinetic"] + e["stored"])
        dq = dq + dt * pin.aba(model, data, q, dq, tau)
        q = pin.integrate(model, q, dq * dt)
    return np.array(energy), mech.energy(ctx)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_total_energy_never_increases_without_switching(seed):
    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm", overrides={"delta1": 0.0, "delta2": 0.0})
    energy, totals = free_motion(mech, seed=seed)
    steps = np.diff(energy)
    assert steps.max() <= 1e-9 * energy[0], f"energy rose by {steps.max():.3g} J"
    # what the virtual dampers dissipated is part of the decrease; the rest is numerical
    # dissipation of the implicit integration of the virtual masses (passive, never added)
    assert energy[0] - energy[-1] >= 0.98 * totals["dissipated"]
    assert totals["injected"] == 0.0


def test_reach_is_passive_too():
    mech = vmdsl.compile(MECHANISMS / "reach.vm")
    energy, _ = free_motion(mech, seconds=1.0)
    assert np.diff(energy).max() <= 1e-9 * energy[0]


def run_1dof(path, z0=0.0, seconds=60.0, overrides=None):
    mech = vmdsl.compile(path, overrides={"z0": z0, **(overrides or {})})
    ctx = mech.new_context()
    ctx.E0 = mech.energy(ctx)["stored"]
    dt = mech.control_period
    zs, vs = [], []
    x_before = []
    for k in range(int(seconds / dt)):
        x_before.append((ctx.x_virtual[0], ctx.mode))
        mech.step(ctx, k * dt, None, None)
        zs.append(ctx.x_virtual[0])
        vs.append(ctx.v_virtual[0])
    return mech, ctx, np.array(zs), np.array(vs), x_before


def test_switch_energy_jump_matches_the_paper_formula():
    """E(t+) - E(t-) = k (z - r(t+))^2 / 2 - k (z - r(t-))^2 / 2 at every switch."""
    mech, ctx, zs, _, before = run_1dof(MECHANISMS / "switching_1dof.vm", seconds=20.0)
    k, r = ctx.params["k"], {"high": ctx.params["r2z"], "low": ctx.params["r1z"]}
    assert len(ctx.events) >= 8
    dt = mech.control_period
    for ev in ctx.events:
        z = before[int(round(ev.t / dt))][0]
        expected = 0.5 * k * (z - r[ev.target]) ** 2 - 0.5 * k * (z - r[ev.source]) ** 2
        assert ev.energy_jump == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert mech.energy(ctx)["injected"] == pytest.approx(sum(e.energy_jump for e in ctx.events))


def test_switch_energy_jump_for_a_saturating_spring():
    """The tanh analogue: (sigma^2/k) (ln cosh(k|z - r+|/sigma) - ln cosh(k|z - r-|/sigma))."""
    path = FIXTURES / "compile" / "switching_tanh.vm"
    mech, ctx, _, _, before = run_1dof(path, seconds=20.0)
    k, sigma = ctx.params["k"], ctx.params["sigma"]
    r = {"high": ctx.params["r2z"], "low": ctx.params["r1z"]}

    def V(e):
        return sigma**2 / k * np.log(np.cosh(k * abs(e) / sigma))

    assert len(ctx.events) > 5
    for ev in ctx.events:
        z = before[int(round(ev.t / mech.control_period))][0]
        assert ev.energy_jump == pytest.approx(V(z - r[ev.target]) - V(z - r[ev.source]), rel=1e-9, abs=1e-12)


def test_energy_balance_of_the_switched_oscillator():
    """E(t) = E(0) + injected - dissipated - (numerical dissipation >= 0)."""
    mech, ctx, zs, vs, _ = run_1dof(MECHANISMS / "switching_1dof.vm", seconds=30.0)
    e = mech.energy(ctx)
    E_end = e["stored"] + e["virtual_kinetic"]
    assert ctx.E0 == pytest.approx(0.5)  # k (z0 - r2)^2 / 2
    assert E_end <= ctx.E0 + e["injected"] - e["dissipated"] + 1e-9
    assert E_end >= ctx.E0 + e["injected"] - 1.05 * e["dissipated"]


def test_one_limit_cycle_from_different_starts():
    """The paper's Fig. 7: trajectories from different initial conditions converge to the
    same closed curve (same period and amplitude after the transient)."""
    cycles = []
    for z0 in (-0.5, 0.0, 0.7):
        mech, ctx, zs, vs, _ = run_1dof(MECHANISMS / "switching_1dof.vm", z0=z0, seconds=60.0)
        times = np.array([ev.t for ev in ctx.events if ev.rule == "high -> low"])
        late = times[times > 30.0]
        assert len(late) >= 3
        period = np.diff(late).mean()
        tail = zs[int(30.0 / mech.control_period):]
        cycles.append((period, tail.max(), tail.min()))
    cycles = np.array(cycles)
    np.testing.assert_allclose(cycles, np.broadcast_to(cycles[0], cycles.shape), rtol=0.01, atol=0.01)
