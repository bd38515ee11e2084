"""The kernel's force laws (C) against the numpy reference laws, and their derivatives
against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from vmdsl import _kernel
from vmdsl.components import laws

LINEAR, TANH, DAMPER = 1, 2, 3
rng = np.random.default_rng(7)


def c_law(code, kdim, z, zd, params):
    F, K, D, V = _kernel.law(code, kdim, list(z), list(zd), list(params))
    n = len(z)
    return np.array(F), np.array(K).reshape(n, n), np.array(D).reshape(n, n), V


def cases(n=60):
    for _ in range(n):
        dim = rng.choice([1, 3])
        z = rng.normal(0, 0.3, dim) * rng.choice([1e-9, 1e-3, 1, 3])
        yield dim, z, rng.normal(0, 1, dim)


@pytest.mark.parametrize("dim,z,zd", list(cases()))
def test_tanh_matches_reference(dim, z, zd):
    k, sigma = rng.uniform(1, 1000), rng.uniform(0.5, 60)
    F, K, _, V = c_law(TANH, 1, z, zd, [k, sigma])
    Fr, Kr, Vr = laws.tanh_spring(z, k, sigma)
    np.testing.assert_allclose(F, Fr, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(K, Kr, rtol=1e-10, atol=1e-9)
    assert V == pytest.approx(Vr, rel=1e-10, abs=1e-14)


@pytest.mark.parametrize("dim,z,zd", list(cases()))
def test_linear_spring_matches_reference(dim, z, zd):
    k = rng.uniform(1, 1000)
    rest, band = (rng.uniform(0, 0.3), rng.uniform(0, 0.05)) if rng.random() < 0.6 else (0.0, 0.0)
    F, K, _, V = c_law(LINEAR, 1, z, zd, [k, rest, band])
    Fr, Kr, Vr = laws.linear_spring(z, k, rest, band)
    np.testing.assert_allclose(F, Fr, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(K, Kr, rtol=1e-10, atol=1e-9)
    assert V == pytest.approx(Vr, rel=1e-12, abs=1e-14)


def test_per_axis_spring_and_damper():
    z, zd = np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, -3.0])
    k, c = [10.0, 20.0, 30.0], [1.0, 2.0, 3.0]
    F, K, _, V = c_law(LINEAR, 3, z, zd, k + [0.0, 0.0])
    np.testing.assert_allclose(F, np.array(k) * z)
    assert V == pytest.approx(0.5 * np.sum(np.array(k) * z * z))
    F, _, D, V = c_law(DAMPER, 3, z, zd, c)
    np.testing.assert_allclose(F, np.array(c) * zd)
    np.testing.assert_allclose(D, np.diag(c))
    assert V == 0.0
    Fr, Dr, P = laws.linear_damper(zd, c)
    np.testing.assert_allclose(F, Fr)
    assert P == pytest.approx(float(F @ zd)) and P > 0


@pytest.mark.parametrize("code,params", [(TANH, [130.0, 25.0]), (LINEAR, [80.0, 0.05, 0.01]), (LINEAR, [80.0, 0, 0])])
def test_force_is_the_energy_gradient_and_stiffness_its_derivative(code, params):
    for _ in range(20):
        z = rng.normal(0, 0.2, 3)
        F, K, _, _ = c_law(code, 1, z, [0, 0, 0], params)
        eps = 1e-6
        for i in range(3):
            e = np.zeros(3)
            e[i] = eps
            Vp = c_law(code, 1, z + e, [0, 0, 0], params)[3]
            Vm = c_law(code, 1, z - e, [0, 0, 0], params)[3]
            assert F[i] == pytest.approx((Vp - Vm) / (2 * eps), rel=1e-6, abs=1e-7)
            Fp = c_law(code, 1, z + e, [0, 0, 0], params)[0]
            Fm = c_law(code, 1, z - e, [0, 0, 0], params)[0]
            np.testing.assert_allclose(K[:, i], (Fp - Fm) / (2 * eps), rtol=1e-5, atol=1e-5)


def test_tanh_is_safe_at_zero_and_saturates():
    F, K, _, V = c_law(TANH, 1, [0.0, 0.0, 0.0], [0, 0, 0], [25.0, 20.0])
    assert np.all(F == 0) and V == 0 and np.allclose(K, 25 * np.eye(3))
    F, _, _, _ = c_law(TANH, 1, [0.0, 0.0, 1e3], [0, 0, 0], [25.0, 20.0])
    assert F[2] == pytest.approx(20.0)
    F, _, _, V = c_law(TANH, 1, [0.0, 0.0, 1e-3], [0, 0, 0], [25.0, 20.0])
    assert F[2] == pytest.approx(25.0 * 1e-3, rel=1e-6)
