"""What the virtual step can integrate (docs/semantics.md, "Stability"): below the limit it is
exactly backward Euler (checked against the closed form); beyond omega h = 2 a step is refused
with UnstableError (which mass, the ratio, the limit, the time) and the masses keep their
state; `vmdsl simulate` stops with the fault `unstable`; `vmdsl check` warns (W102) at the same
limit; the bundled mechanisms are far below it in every parameter set."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

import vmdsl
from conftest import MECHANISMS, run_cli
from vmdsl.checker import check, control_rate, stiffness_warnings
from vmdsl.overrides import resolve_params
from vmdsl.runtime import UnstableError
from vmdsl.simulate import simulate

ONE_DOF = MECHANISMS / "switching_1dof.vm"
FREE_SPRING = """
param k = 1000 N/m
param c = 0 N*s/m
point home = world(0, 0, 0) m
point start = world(0, 0, 0.1) m
mass z = 1 kg slides along world.z near start
spring s = linear(k) from z to home
damper d = linear(c) on z.z
"""


def write(tmp_path, text: str, name: str = "m.vm"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("k,c", [(1e3, 0.0), (1e5, 0.0), (3.9e6, 0.0), (1e5, 300.0), (4e4, 5000.0)])
def test_the_step_is_backward_euler(tmp_path, k, c):
    """One mass on a linear spring and damper: each tick equals the backward Euler map
    M (v' - v) = -h (k x' + c v'), x' = x + h v', solved by hand (independent of the kernel)."""
    mech = vmdsl.compile(write(tmp_path, FREE_SPRING), overrides={"k": k, "c": c})
    h = mech.control_period
    ctx = mech.new_context()
    x, v = 0.1, 0.0
    for i in range(200):
        mech.step(ctx, i * h, None, None)
        v = (v - h * k * x) / (1.0 + h * c + h * h * k)
        x = x + h * v
        assert ctx.x_virtual[0] == pytest.approx(x, rel=1e-12, abs=1e-15)
        assert ctx.v_virtual[0] == pytest.approx(v, rel=1e-12, abs=1e-12)


def test_free_oscillation_decays_by_the_spectral_radius(tmp_path):
    """Undamped: the map's eigenvalues have modulus 1/sqrt(1 + h^2 w^2), and in the coordinates
    (x, v/w) it is a rotation times that factor, so after n ticks the norm has shrunk by its
    n-th power (the numerical dissipation documented in docs/semantics.md)."""
    k = 1e6
    mech = vmdsl.compile(write(tmp_path, FREE_SPRING), overrides={"k": k})
    w, h = math.sqrt(k), mech.control_period
    ctx = mech.new_context()
    n = 50
    for i in range(n):
        mech.step(ctx, i * h, None, None)
    norm = math.hypot(ctx.x_virtual[0], ctx.v_virtual[0] / w)
    assert norm == pytest.approx(0.1 * (1 + h * h * w * w) ** (-n / 2), rel=1e-9)


def test_beyond_the_limit_the_step_is_refused():
    """The issue's case: k = 1e9 N/m on 1 kg (omega h = 31.6) used to finish 'completed' with
    the mass jumping +-1 m on every tick."""
    mech = vmdsl.compile(ONE_DOF, overrides={"k": "1e9 N/m"})
    ctx = mech.new_context()
    x0, v0 = ctx.x_virtual.copy(), ctx.v_virtual.copy()
    with pytest.raises(UnstableError) as info:
        mech.step(ctx, 0.0, None, None)
    err = info.value
    assert isinstance(err, FloatingPointError)
    assert (err.mass, err.kind, err.t) == ("z", "stiffness", 0.0)
    assert err.ratio == pytest.approx(1e9, rel=1e-12) and err.limit == pytest.approx(4e6, rel=1e-12)
    assert "virtual mass 'z'" in str(err) and "omega h = 31.6" in str(err) and "1000 Hz" in str(err)
    np.testing.assert_array_equal(ctx.x_virtual, x0)
    np.testing.assert_array_equal(ctx.v_virtual, v0)


@pytest.mark.parametrize("k,stops", [(3.9e6, False), (4.1e6, True)])
def test_limit_is_omega_h_2_at_run_and_check_time(tmp_path, k, stops):
    mech = vmdsl.compile(ONE_DOF, overrides={"k": k})
    ctx = mech.new_context()
    try:
        for i in range(2000):
            mech.step(ctx, i * mech.control_period, None, None)
        stopped = False
    except UnstableError:
        stopped = True
    assert stopped == stops
    text = ONE_DOF.read_text().replace("param k = 1 N/m", f"param k = {k!r} N/m")
    codes = [d.code for d in check(write(tmp_path, text)).diagnostics]
    assert codes == (["W102"] if stops else [])


def test_a_faster_control_rate_integrates_it():
    mech = vmdsl.compile(ONE_DOF, overrides={"k": "1e9 N/m"}, control_rate=100_000.0)  # omega h = 0.32
    ctx = mech.new_context()
    for i in range(1000):
        mech.step(ctx, i * mech.control_period, None, None)
    assert np.all(np.isfinite(ctx.x_virtual)) and abs(ctx.x_virtual[0]) < 10


def test_simulate_stops_with_the_unstable_fault(tmp_path):
    mech = vmdsl.compile(ONE_DOF, overrides={"k": "1e9 N/m"})
    result = simulate(mech, duration=2.0, out_dir=tmp_path)
    assert (result.status, result.reason) == ("fault", "unstable")
    assert "virtual mass 'z'" in result.message and "4e+06" in result.message
    assert len(result.log) == 1 and result.log.events[-1]["reason"] == "unstable"


def test_simulate_with_a_robot_stops_with_the_unstable_fault():
    """The follower of rock_chop.vm made 200 times stiffer: pb (0.1 kg) at 1e6 N/m."""
    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm", overrides={"kb": "1e6 N/m"})
    result = simulate(mech, duration=0.05, record=False)
    assert (result.status, result.reason) == ("fault", "unstable")
    assert "virtual mass 'pb'" in result.message
    diags = stiffness_warnings(mech.mech, dict(mech.defaults), control_rate(mech.mech))
    assert [d.code for d in diags] == ["W102"] and "follower 'drive'" in diags[0].message


def test_explicit_fallback_needs_the_damping_limit(tmp_path):
    """A rest-length spring compressed to 1 mm from its anchor: transverse stiffness
    k (|z| - rest)/|z| = -3.5e6 N/m makes M + h D + h^2 K indefinite, so the step is explicit;
    with h c/m = 2.1 that would be unstable, and it is refused."""
    text = """
param c = 2100 N*s/m
point anchor = world(-0.001, 0, 0) m
point start = world(0, 1e-6, 0) m
mass q = 1 kg slides along world.y near start
spring s = linear(7014 N/m, rest = 0.5 m) from q to anchor
damper d = linear(c) on q.y
"""
    path = write(tmp_path, text)
    with pytest.raises(UnstableError) as info:
        mech = vmdsl.compile(path)
        mech.step(mech.new_context(), 0.0, None, None)
    assert info.value.kind == "damping" and info.value.limit == pytest.approx(2000.0)
    mech = vmdsl.compile(path, overrides={"c": "1500 N*s/m"})  # h c/m = 1.5: runs
    ctx = mech.new_context()
    for i in range(500):
        mech.step(ctx, i * 1e-3, None, None)
    assert np.all(np.isfinite(ctx.x_virtual))


def test_a_state_that_would_not_be_finite_is_refused(tmp_path):
    """Finite parameters whose force overflows (1e300 N/m over 1e10 m)."""
    path = write(tmp_path, """
point start = world(0, 0, 1e10) m
mass q = 1e300 kg slides along world.z near start
spring s = linear(1e300 N/m) from q to world(0, 0, 0) m
""")
    mech = vmdsl.compile(path)
    ctx = mech.new_context()
    with pytest.raises(UnstableError) as info:
        mech.step(ctx, 0.0, None, None)
    assert info.value.kind == "non_finite" and np.all(np.isfinite(ctx.x_virtual))


def _paramsets(path):
    mech = check(path).mechanism
    return [(path, name) for name in [None] + sorted(mech.paramsets)]


BUNDLED = [case for path in sorted(MECHANISMS.glob("*.vm")) for case in _paramsets(path)]


@pytest.mark.parametrize("path,paramset", BUNDLED, ids=[f"{p.stem}-{s or 'default'}" for p, s in BUNDLED])
def test_bundled_mechanisms_are_within_the_limit(path, paramset):
    """No W102 in any parameter set, and 1.5 s of ticks along a rocking joint motion (robotless:
    the mechanism alone, switching) without an unstable step."""
    mech = vmdsl.compile(path, params=paramset)
    values, _ = resolve_params(mech.mech, paramset, None)
    assert stiffness_warnings(mech.mech, values, control_rate(mech.mech)) == []
    ctx = mech.new_context()
    h = mech.control_period
    if mech.profile is None:
        for i in range(1500):
            mech.step(ctx, i * h, None, None)
        return
    q0 = np.array(mech.profile.q_start)
    for i in range(1500):
        t = i * h
        phase = 2 * math.pi * t / 1.0
        q = q0 + 0.15 * math.sin(phase) * np.array([0, 1, 0, -1, 0, 1, 0.5])
        dq = 0.15 * 2 * math.pi * math.cos(phase) * np.array([0, 1, 0, -1, 0, 1, 0.5])
        mech.step(ctx, t, q, dq)


@pytest.mark.hardware
@pytest.mark.skipif(not (importlib.util.find_spec("franky") and importlib.util.find_spec("franky_sim")),
                    reason="needs franky-control and franky-sim (pip install -e '.[hardware]')")
def test_the_hardware_loop_stops_on_an_unstable_mechanism(tmp_path):
    """Through the real protocol (a franky-sim server): the loop's first step raises
    UnstableError, so the robot is never driven and the run says why."""
    r = run_cli("run", str(MECHANISMS / "rock_chop.vm"), "--sim", "--scene", "rock_chop", "--set", "kb=1e6N/m",
                "--duration", "1s", "--out", str(tmp_path), "--no-record")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "unstable: virtual mass 'pb'" in r.stderr, r.stderr
