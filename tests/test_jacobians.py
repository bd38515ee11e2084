"""Jacobians of every coordinate kind against central finite differences, at seeded random
configurations of the robot and the virtual masses, in every mode."""

from __future__ import annotations

import numpy as np
import pytest

import vmdsl
from conftest import FIXTURES
from vmdsl.table import OPS

FIXTURE = FIXTURES / "compile" / "coordinates.vm"
DIFFERENTIABLE = {op.name for op in OPS if op.state and op.jacobian}  # every kernel node with a Jacobian rule


@pytest.fixture(scope="module")
def mech():
    return vmdsl.compile(FIXTURE)


def evaluate(mech, ctx, q, x, v=None, dq=None):
    c = ctx.copy()
    c.x_virtual[:] = x
    if v is not None:
        c.v_virtual[:] = v
    mech._cjj(mech.model, mech.data, q)
    mech.kernel.evaluate(c.buf, np.zeros(mech.program.nq) if dq is None else dq, np.asarray(q, dtype=float))
    return c


def node_value(mech, ctx, i):
    nd = mech.program.nodes[i]
    off = mech.lay["val"] + nd.val
    return ctx.buf[off:off + nd.dim].copy()


def node_jacobian(mech, ctx, i):
    nd = mech.program.nodes[i]
    N = mech.program.nq + mech.program.nv
    off = mech.lay["jac"] + nd.jac
    return ctx.buf[off:off + nd.dim * N].reshape(nd.dim, N).copy()


def test_fixture_covers_every_differentiable_op(mech):
    used = {nd.op for nd in mech.program.nodes if nd.needs_jac}
    assert DIFFERENTIABLE <= used, DIFFERENTIABLE - used


def random_state(mech, rng):
    prof = mech.profile
    q = rng.uniform(prof.q_lower + 0.2, prof.q_upper - 0.2)
    x = mech.new_context(q).x_virtual + rng.normal(0, 0.05, mech.program.nv)
    return q, x


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("mode", ["a", "b"])
def test_jacobians_match_finite_differences(mech, seed, mode):
    rng = np.random.default_rng(seed)
    q, x = random_state(mech, rng)
    ctx = mech.new_context(q)
    ctx.buf[mech.lay["mode"]] = mech.mode_names.index(mode)
    nq, nv = mech.program.nq, mech.program.nv
    base = evaluate(mech, ctx, q, x)
    eps = 1e-6
    plus, minus = [], []
    for k in range(nq + nv):
        dqk, dxk = np.zeros(nq), np.zeros(nv)
        (dqk if k < nq else dxk)[k if k < nq else k - nq] = eps
        plus.append(evaluate(mech, ctx, q + dqk, x + dxk))
        minus.append(evaluate(mech, ctx, q - dqk, x - dxk))
    checked = 0
    for i, nd in enumerate(mech.program.nodes):
        if not nd.needs_jac:
            continue
        J = node_jacobian(mech, base, i)
        fd = np.stack([(node_value(mech, p, i) - node_value(mech, m, i)) / (2 * eps) for p, m in zip(plus, minus)],
                      axis=1)
        np.testing.assert_allclose(J, fd, rtol=1e-5, atol=2e-7, err_msg=f"node #{i} {nd.op} {nd.label!r}")
        checked += 1
    assert checked > 30


@pytest.mark.parametrize("seed", range(4))
def test_rates_are_time_derivatives(mech, seed):
    rng = np.random.default_rng(100 + seed)
    q, x = random_state(mech, rng)
    dq, v = rng.normal(0, 0.5, mech.program.nq), rng.normal(0, 0.3, mech.program.nv)
    ctx = mech.new_context(q)
    base = evaluate(mech, ctx, q, x, v, dq)
    eps = 1e-6
    plus = evaluate(mech, ctx, q + eps * dq, x + eps * v)
    minus = evaluate(mech, ctx, q - eps * dq, x - eps * v)
    rates = [i for i, nd in enumerate(mech.program.nodes) if nd.op == "rate"]
    assert len(rates) == 2
    for i in rates:
        arg = mech.program.nodes[i].a
        fd = (node_value(mech, plus, arg) - node_value(mech, minus, arg)) / (2 * eps)
        np.testing.assert_allclose(node_value(mech, base, i), fd, rtol=1e-6, atol=1e-8)


def test_norm_is_safe_at_zero_length(tmp_path):
    vm = tmp_path / "zero.vm"
    vm.write_text("robot arm = fr3\npoint p = arm.flange(0, 0, 0) m\npoint q = p + (0, 0, 0) m\n"
                  "spring s = linear(10 N/m, rest = 1 cm) on norm(p - q)\n"
                  "spring t = tanh(10 N/m, 5 N) from p to q\n")
    mech = vmdsl.compile(vm)
    ctx = mech.new_context()
    tau = mech.step(ctx, 0.0, mech.profile.q_start, np.ones(7))
    assert np.all(np.isfinite(tau)) and np.all(np.isfinite(ctx.buf))
