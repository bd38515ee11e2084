"""Switch semantics on a mechanism without a robot: priority, dwell times, one switch per
tick, and the actions (set with bounds, shift, enable/disable, count)."""

from __future__ import annotations

import pytest

import vmdsl
from conftest import FIXTURES


@pytest.fixture
def run():
    mech = vmdsl.compile(FIXTURES / "compile" / "actions.vm")
    ctx = mech.new_context()
    dt = mech.control_period

    def advance(ticks, start=0):
        for i in range(start, start + ticks):
            mech.step(ctx, i * dt, None, None)
        return start + ticks

    return mech, ctx, advance


def test_priority_and_dwell(run):
    mech, ctx, advance = run
    advance(10)  # ticks at t = 0 .. 9 ms: the dwell of 10 ms is not over
    assert ctx.mode == "a" and not ctx.events
    advance(1, 10)  # t = 10 ms: the priority-5 rule fires, not the one listed first
    assert ctx.mode == "b" and [e.rule for e in ctx.events] == ["a -> b"]


def test_actions(run):
    mech, ctx, advance = run
    before = mech.point(ctx, "anchor")
    n = advance(11)
    assert ctx.params["k"] == 25.0  # set, clamped to the bound [0, 25] N/m
    assert mech.point(ctx, "anchor")[2] == pytest.approx(before[2] + 0.5)  # shift
    assert ctx.counters == {"hops": 1}
    assert mech.element(ctx, "extra")["enabled"]  # enabled on entering b
    advance(60, n)  # b -> a after 50 ms: disable s, count again; 'a' disables extra
    assert [e.rule for e in ctx.events] == ["a -> b", "b -> a"]
    assert ctx.counters == {"hops": 2}
    assert not mech.element(ctx, "s")["enabled"] and not mech.element(ctx, "extra")["enabled"]
    assert mech.element(ctx, "s")["force"] == 0.0


def test_one_switch_per_tick(run):
    mech, ctx, advance = run
    advance(200)
    times = [e.t for e in ctx.events]
    assert len(times) == len(set(times))


def test_event_records_guards_and_energy(run):
    mech, ctx, advance = run
    advance(11)
    ev = ctx.events[0]
    assert ev.guards == {"time": pytest.approx(0.010), "0 s": 0.0}
    # k: 10 -> 25 N/m and the anchor moves 0.5 m away from the mass: the elastic energy jumps
    assert ev.energy_jump == pytest.approx(0.5 * 25 * 0.5**2 + 0.5 * 1 * 0.5**2, rel=1e-9)


def test_context_copy_is_independent(run):
    mech, ctx, advance = run
    copy = ctx.copy()
    advance(20)
    assert copy.mode == "a" and not copy.events and copy.params["k"] == 10.0
