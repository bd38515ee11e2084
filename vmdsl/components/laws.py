"""Reference implementations of the primitive force laws, in numpy.

The runtime evaluates the same laws in C (``vmdsl/_kernel.c``); these are the specification
and the independent check the tests compare the kernel against. Each returns the generalised
force F conjugate to the coordinate z (the force *resisting* extension: the element pushes
the coordinate back with -F), its derivatives, and the stored energy V.

Units for a coordinate in [m]: z [m], F [N], V [J]; k [N/m], sigma [N], c [N*s/m].
"""

from __future__ import annotations

import numpy as np

EPS = 1e-12  # [m] below this |z| counts as zero length


def linear_spring(z, k, rest=0.0, deadband=0.0):
    """(F, dF/dz, V) of a linear spring; k scalar or per axis (vector z, no rest/deadband)."""
    z = np.atleast_1d(np.asarray(z, dtype=float))
    k = np.asarray(k, dtype=float)
    if z.size == 1:
        e = _band(z[0] - rest, deadband)
        slope = float(k) if (abs(z[0] - rest) > deadband) else 0.0
        return np.array([float(k) * e]), np.array([[slope]]), 0.5 * float(k) * e * e
    if rest == 0.0 and deadband == 0.0:
        K = np.diag(np.broadcast_to(k, 3).astype(float))
        return K @ z, K, 0.5 * float(z @ K @ z)
    r = float(np.linalg.norm(z))
    e = _band(r - rest, deadband)
    kk = float(k)
    if r < EPS:
        return np.zeros(3), kk * np.eye(3) if rest == 0 and deadband == 0 else np.zeros((3, 3)), 0.5 * kk * e * e
    u = z / r
    active = abs(r - rest) > deadband
    dF = kk * (np.outer(u, u) if active else 0.0) + kk * e / r * (np.eye(3) - np.outer(u, u))
    return kk * e * u, dF, 0.5 * kk * e * e


def _band(e, d):
    if d <= 0.0:
        return e
    return np.sign(e) * max(abs(e) - d, 0.0)


def tanh_spring(z, k, sigma):
    """(F, dF/dz, V) of f(k, sigma, z) = sigma tanh(k|z|/sigma) z/|z|."""
    z = np.atleast_1d(np.asarray(z, dtype=float))
    k, sigma = float(k), float(sigma)
    if z.size == 1:
        x = k * z[0] / sigma
        return np.array([sigma * np.tanh(x)]), np.array([[k / np.cosh(x) ** 2]]), sigma**2 / k * _logcosh(x)
    r = float(np.linalg.norm(z))
    x = k * r / sigma
    if r < EPS:
        return np.zeros(3), k * np.eye(3), 0.0
    u = z / r
    mag = sigma * np.tanh(x)
    dF = k / np.cosh(x) ** 2 * np.outer(u, u) + mag / r * (np.eye(3) - np.outer(u, u))
    return mag * u, dF, sigma**2 / k * _logcosh(x)


def _logcosh(x):
    x = abs(x)
    return x + np.log1p(np.exp(-2.0 * x)) - np.log(2.0)


def linear_damper(zdot, c):
    """(F, dF/dzdot, dissipated power) of a linear damper; c scalar or per axis."""
    zdot = np.atleast_1d(np.asarray(zdot, dtype=float))
    C = np.diag(np.broadcast_to(np.asarray(c, dtype=float), zdot.shape).astype(float))
    F = C @ zdot
    return F, C, float(F @ zdot)
