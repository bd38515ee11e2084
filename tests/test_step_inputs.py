"""`Mechanism.step` converts array-likes and validates what it is given: integer, float32 and
non-contiguous inputs give the same torques as float64 arrays of the same values; a wrong
length, a non-number or a non-finite value raises StateError (a ValueError naming the
argument, what it must be and what it was) and leaves the context exactly as it was."""

from __future__ import annotations

import numpy as np
import pytest

import vmdsl
from conftest import MECHANISMS
from vmdsl.runtime import StateError


@pytest.fixture(scope="module")
def rock_chop():
    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm")
    q = np.array(mech.profile.q_start, dtype=float) + 0.05
    dq = np.linspace(-0.3, 0.3, mech.profile.nq)
    return mech, q, dq


def same_context(a, b) -> bool:
    return np.array_equal(a.buf, b.buf, equal_nan=True) and a.events == b.events  # the buffer holds everything


def torques(mech, ctx, t, q, dq):
    return mech.step(ctx.copy(), t, q, dq).copy()


def test_converted_inputs_give_the_float64_torques(rock_chop):
    mech, q, dq = rock_chop
    ctx = mech.new_context(q)
    reference = torques(mech, ctx, 0.001, q, dq)
    ones = np.ones(mech.profile.nq)
    wide = np.zeros((mech.profile.nq, 2))
    wide[:, 0] = dq
    cases = {
        "lists": (q.tolist(), dq.tolist(), reference),
        "tuples": (tuple(q), tuple(dq), reference),
        "non-contiguous dq": (q, wide[:, 0], reference),
        "float32": (q.astype(np.float32), dq.astype(np.float32),
                    torques(mech, ctx, 0.001, q.astype(np.float32).astype(float), dq.astype(np.float32).astype(float))),
        # the bug this guards: an int64 dq was read as raw bytes, ones becoming 5e-324
        "int64 dq": (q, np.ones(mech.profile.nq, dtype=np.int64), torques(mech, ctx, 0.001, q, ones)),
        "int32 q": (np.round(q).astype(np.int32), dq, torques(mech, ctx, 0.001, np.round(q), dq)),
    }
    for name, (qq, dd, expected) in cases.items():
        got = torques(mech, ctx, 0.001, qq, dd)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12, err_msg=name)
    assert not np.allclose(cases["int64 dq"][2], reference)  # the int dq is really ones


BAD = {
    "long dq": ("dq", lambda q, dq: (q, np.r_[dq, 0.0, 0.0]), "shape (9,)"),
    "short dq": ("dq", lambda q, dq: (q, dq[:5]), "shape (5,)"),
    "long q": ("q", lambda q, dq: (np.r_[q, 0.0], dq), "shape (8,)"),
    "short q list": ("q", lambda q, dq: (q.tolist()[:6], dq), "a list of 6 values"),
    "2-D dq": ("dq", lambda q, dq: (q, dq.reshape(1, -1)), "shape (1, 7)"),
    "nan in q": ("q", lambda q, dq: (np.where(np.arange(7) == 3, np.nan, q), dq), "q[3] = nan"),
    "inf in dq": ("dq", lambda q, dq: (q, np.where(np.arange(7) == 5, np.inf, dq)), "dq[5] = inf"),
    "nan in a dq list": ("dq", lambda q, dq: (q, [0.0] * 6 + [float("nan")]), "dq[6] = nan"),
    "strings": ("dq", lambda q, dq: (q, ["a"] * 7), "(numbers are needed)"),
    "complex": ("q", lambda q, dq: (q.astype(complex), dq), "complex128"),
    "None dq": ("dq", lambda q, dq: (q, None), "NoneType None"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_rejected_inputs_leave_the_context_unchanged(rock_chop, name):
    mech, q, dq = rock_chop
    argument, make, said = BAD[name]
    ctx = mech.new_context(q)
    mech.step(ctx, 0.0, q, dq)
    before = ctx.copy()
    with pytest.raises(StateError) as info:
        mech.step(ctx, 0.001, *make(q, dq))
    err = info.value
    assert isinstance(err, ValueError) and err.argument == argument
    assert str(err).startswith(f"{argument} must be 7 finite joint ") and "shape (7,)" in err.expected
    assert said in err.got, str(err)
    assert same_context(ctx, before)
    # and the next valid tick is what it would have been without the rejected one
    np.testing.assert_array_equal(mech.step(ctx, 0.001, q, dq), mech.step(before, 0.001, q, dq))
    assert np.all(np.isfinite(ctx.buf))


def test_time_must_be_finite(rock_chop):
    mech, q, dq = rock_chop
    ctx = mech.new_context(q)
    before = ctx.copy()
    for t in (float("nan"), float("inf"), "soon"):
        with pytest.raises(StateError, match="t must be a finite time"):
            mech.step(ctx, t, q, dq)
        assert same_context(ctx, before)


def test_a_nan_no_longer_poisons_later_ticks(rock_chop):
    """Before: one NaN in dq made every later valid tick return NaN torques."""
    mech, q, dq = rock_chop
    ctx = mech.new_context(q)
    for k in range(5):
        with pytest.raises(StateError):
            mech.step(ctx, k * 1e-3, q, np.full(7, np.nan))
        assert np.all(np.isfinite(mech.step(ctx, k * 1e-3, q, dq)))


def test_without_a_robot_q_and_dq_are_ignored():
    mech = vmdsl.compile(MECHANISMS / "switching_1dof.vm")
    ctx = mech.new_context()
    a = mech.step(ctx.copy(), 0.0, None, None)
    b = mech.step(ctx.copy(), 0.0, [1.0, 2.0], np.full(3, np.nan))
    assert a.shape == (0,) and np.array_equal(a, b)
    before = ctx.copy()
    with pytest.raises(StateError, match="t must be a finite time"):
        mech.step(ctx, float("nan"), None, None)
    assert same_context(ctx, before)


def test_new_context_validates_q0(rock_chop):
    mech, q, _ = rock_chop
    np.testing.assert_array_equal(mech.new_context(q.tolist()).buf, mech.new_context(q).buf)
    with pytest.raises(StateError, match=r"q0 must be 7 finite joint positions \[rad\].*q0\[2\] = nan"):
        mech.new_context(np.where(np.arange(7) == 2, np.nan, q))
