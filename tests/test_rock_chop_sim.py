"""The simulated rock chop: mechanisms/rock_chop.vm on the MuJoCo FR3 scenes rocks the knife
from the belly to the heel, lifts it, advances one slice and repeats, and settles into a
periodic motion, on boards raised by 0, 20 and 40 mm and with both knives, with one mechanism
and one parameter set (the paper's robustness experiments, Table 5c).

The criteria and why their bounds are what they are: docs/simulation.md, "Acceptance
criteria". Runs are deterministic (the sensor noise is the only random input and the
controller does not read the sensor), so every number here is reproducible.

The plant now has the arm's collision reflex (robots/fr3.toml [reflex]); the rock chop as it
is lands the blade on the board after the start and after every raise (200-500 N) and trips
it at the first landing (test_default_run_trips_the_reflex_at_the_first_landing). The tests
of the motion itself run with the reflex off (``reflex.enabled = false``); issue 10's
acceptance (the blade stays on the board, no reflex) is the strict-xfail matrix at the end.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import numpy as np
import pytest

import vmdsl
from conftest import MECHANISMS
from vmdsl.sim import Plant, load_scene, start_pose
from vmdsl.sim.metrics import cutting_metrics
from vmdsl.sim.rolling import CONTACT_TOL, edge_contact, rolling_phases
from vmdsl.simulate import simulate

ROCK_CHOP = MECHANISMS / "rock_chop.vm"
CUT, RAISE = 0, 1  # mode indices of rock_chop.vm

# --- criteria (docs/simulation.md) -------------------------------------------------------
DURATION = 20.0          # [s] of every acceptance run
SKIP = 6                 # cycles of start transient left out of the periodicity spreads
F_CUT = (0.3, 1.0)       # [cut/s] the paper's range
PERIOD_REL_STD = 0.05    # cycle period, after SKIP (measured <= 0.8 %)
F_PEAK_REL_STD = 0.30    # F_peak per cycle: landing transients sampled at 100 Hz (<= 13 %)
WORK_REL_STD = 0.20      # work per cycle E_C, the paper's energy measure (<= 8 %)
MIN_PHASE = 0.1          # [s] no cut or raise phase after the first cycle is shorter
MIN_CYCLES = 10          # in DURATION
ROLL_START = 0.030       # [m] each cut's contact starts this far in front of the spine-level
ROLL_END = 0.035         # [m] contact point (the edge's lowest point) and ends within this
ROLL_TRAVEL = 0.025      # [m] of it, having rolled at least this far towards the heel,
HEELWARD = 0.9           # ... this fraction of its path heelwards

SCENES = [(knife, height) for knife in ("knife1", "knife2") for height in (0.0, 0.02, 0.04)]
IDS = [f"{knife}+{round(height * 1000)}mm" for knife, height in SCENES]


def _compile(scene, params=None, overrides=()):
    return vmdsl.compile(ROCK_CHOP, params=params,
                         overrides=[f"x0={scene.slice_x0} m", *overrides])


def _run(knife="knife1", height=0.0, duration=DURATION, seed=0, params=None, overrides=(),
         scene=None, reflex=False):
    scene = scene or load_scene("rock_chop", {"knife": knife, "board.height_offset": height,
                                              "reflex.enabled": reflex})
    result = simulate(_compile(scene, params, overrides), scene, duration, seed=seed,
                      record=False)
    return result, scene


@functools.lru_cache(maxsize=None)
def accepted_run(knife, height, params=None):
    """One acceptance run per scene, shared by the tests that inspect it."""
    return _run(knife, height, params=params)


def phases(log):
    """[(mode, duration [s])] of the log's maximal runs of one mode (the last one cut off by
    the end of the run)."""
    mode = np.rint(np.asarray(log["mode"], dtype=float).ravel())
    t = np.asarray(log["t"], dtype=float).ravel()
    edges = np.flatnonzero(np.diff(mode)) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [len(mode)]])
    return [(int(mode[a]), float(t[b - 1] - t[a] + (t[1] - t[0]))) for a, b in zip(starts, stops)]


def chattering(log) -> list[tuple[int, float]]:
    """The phases after the first cycle (the first cut and raise) shorter than MIN_PHASE,
    except the one the end of the run cuts off."""
    return [(m, d) for m, d in phases(log)[2:-1] if d < MIN_PHASE]


def periodicity(log):
    """CuttingMetrics with the first SKIP cycles left out of the spreads."""
    return cutting_metrics(log, CUT, raise_mode=RAISE, skip=SKIP)


def assert_periodic_rock_chop(result, label):
    assert result.status == "completed", f"{label}: {result.message}"
    m = periodicity(result.log)
    assert m.n_cycles >= MIN_CYCLES, f"{label}: {m.n_cycles} cycles in {DURATION} s"
    assert F_CUT[0] <= m.f_cut <= F_CUT[1], f"{label}: f_cut {m.f_cut:.3f} cut/s"
    assert m.period.rel_std <= PERIOD_REL_STD, f"{label}: period spread {m.period.rel_std:.1%}"
    assert m.f_peak.rel_std <= F_PEAK_REL_STD, f"{label}: F_peak spread {m.f_peak.rel_std:.1%}"
    assert m.work.rel_std <= WORK_REL_STD, f"{label}: E_C spread {m.work.rel_std:.1%}"
    assert not chattering(result.log), f"{label}: chattering phases {chattering(result.log)}"
    return m


# ------------------------------------------------------------------------------------------
# Quick checks (seconds)


def test_short_default_run_cycles():
    t0 = time.perf_counter()
    result, _ = _run(duration=8.0)
    wall = time.perf_counter() - t0
    assert result.status == "completed", result.message
    assert result.metrics.n_cycles >= 3
    assert not chattering(result.log)
    assert wall < 15.0


def test_same_seed_same_metrics_other_seed_only_noise():
    a, _ = _run(duration=8.0, seed=0)
    b, _ = _run(duration=8.0, seed=0)
    c, _ = _run(duration=8.0, seed=1)
    assert a.metrics.to_dict() == b.metrics.to_dict()  # bitwise: floats compared exactly
    assert np.array_equal(a.log["wrench"], b.log["wrench"])
    # The controller does not read the sensor: another seed changes the noise only.
    for column in ("q", "dq", "tau", "mode", "wrist_pos", "knife_tip"):
        assert np.array_equal(a.log[column], c.log[column]), column
    assert not np.array_equal(a.log["wrench"], c.log["wrench"])
    fresh = a.log["wrench_fresh"].ravel() > 0.5
    noise = (a.log["wrench"] - c.log["wrench"])[fresh, :3]
    assert 0.08 < noise.std() / np.sqrt(2) < 0.12  # 0.1 N per axis; a difference of two
    ma, mc = a.metrics, c.metrics
    assert [x.period for x in ma.cycles] == [x.period for x in mc.cycles]
    assert abs(ma.f_avg_mean - mc.f_avg_mean) < 0.2
    assert abs(ma.f_peak_mean - mc.f_peak_mean) < 2.0


def test_edge_contact_from_the_log_matches_the_plant():
    """The rocking analysis (the edge's lowest point from the logged tip and heel) agrees with
    MuJoCo's contact, wherever MuJoCo reports one, to 1 mm along the blade, and counts it as
    touching (the soft contact penetrates up to ~1.5 mm at a landing)."""
    scene = load_scene("rock_chop", {"reflex.enabled": False})
    mech = _compile(scene)
    plant = Plant(scene, seed=0)
    q0 = start_pose(plant.profile, scene)
    plant.reset(q0)
    ctx = mech.new_context(q0)
    found = []
    for k in range(3000):
        tau = mech.step(ctx, k * plant.dt, plant.q, plant.dq)
        plant.step(tau)
        c = plant.blade_contact()
        if c.in_contact and c.normal_force > 1.0:
            track = edge_contact(plant.knife_tip_position(), plant.knife_heel_position(),
                                 scene.knife, scene.board.top)
            found.append((track.s[0] - c.point_knife[1], track.gap[0]))
    found = np.array(found)
    assert len(found) > 300
    assert np.abs(found[:, 0]).max() < 1e-3
    assert found[:, 1].max() <= CONTACT_TOL and found[:, 1].min() > -0.003


def test_chattering_is_detected_when_the_guards_overlap():
    """The paper's failure mode: with r22 too low the raise -> cut guard holds when the spine
    gets level, so the mode switches every tick; the criterion must see it (and not in the
    default)."""
    bad, _ = _run(height=0.04, duration=6.0, overrides=("r22z=0.25 m",))
    assert chattering(bad.log)
    good, _ = _run(height=0.04, duration=6.0)
    assert not chattering(good.log)


# ------------------------------------------------------------------------------------------
# Acceptance: every scene, 20 s each (about 1.5 s of wall time per run)


@pytest.mark.slow
@pytest.mark.parametrize("knife, height", SCENES, ids=IDS)
def test_periodic_rock_chop(knife, height):
    result, _ = accepted_run(knife, height)
    m = assert_periodic_rock_chop(result, f"{knife} +{height * 1000:.0f} mm")
    print(f"{knife} +{height * 1000:.0f} mm: {m.n_cycles} cycles, f_cut {m.f_cut:.2f}/s, "
          f"period {m.period.mean:.3f} s +- {m.period.rel_std:.1%} ({1 / m.period.mean:.2f} Hz), "
          f"F_avg {m.f_avg_mean:.1f} N, "
          f"F_peak {m.f_peak_mean:.1f} N +- {m.f_peak.rel_std:.0%}, v_avg {m.v_avg_mean:.2f}, "
          f"v_peak {m.v_peak_mean:.2f} m/s")


@pytest.mark.slow
@pytest.mark.parametrize("knife, height", SCENES, ids=IDS)
def test_contact_rolls_tip_to_heel(knife, height):
    """In every cutting phase after the first the blade touches the board in front of the
    point it rests on with the spine level (towards the tip) and rolls back onto it."""
    result, scene = accepted_run(knife, height)
    low = scene.knife.low_point[0]
    rolls = rolling_phases(result.log, scene, CUT)[1:]
    assert len(rolls) >= MIN_CYCLES
    for p in rolls:
        where = f"{knife} +{height * 1000:.0f} mm, cut at t = {p.t_start:.2f} s"
        assert p.n_touching > 0, f"{where}: the blade never touched the board"
        assert p.s_tip - low >= ROLL_START, f"{where}: starts {1e3 * (p.s_tip - low):.0f} mm ahead"
        assert abs(p.s_last - low) <= ROLL_END, f"{where}: ends {1e3 * (p.s_last - low):.0f} mm off"
        assert p.travel >= ROLL_TRAVEL, f"{where}: rolls {1e3 * p.travel:.0f} mm"
        assert p.heelward >= HEELWARD, f"{where}: {p.heelward:.0%} of the path heelwards"


@pytest.mark.slow
def test_simulation_paramset_on_a_friction_free_arm():
    """The paper's simulation set (Table 5a) was tuned for a simulated FR3; on MuJoCo
    Menagerie's first FR3 model (armature 0.1, damping 1, no dry friction) it rocks
    periodically on the nominal scene. (On our plant, with the identified dry friction, it
    stops on the board after the first cycles: docs/simulation.md.)"""
    scene = load_scene("rock_chop", {"reflex.enabled": False})
    p = scene.profile
    paper_era = dataclasses.replace(p, frictionloss=np.zeros(p.nq), damping=np.ones(p.nq),
                                    armature=np.full(p.nq, 0.1))
    result, _ = _run(params="sim", scene=dataclasses.replace(scene, profile=paper_era))
    m = assert_periodic_rock_chop(result, "sim, paper-era arm, knife1 +0 mm")
    print(f"sim: f_cut {m.f_cut:.2f}/s (paper 0.48), F_avg {m.f_avg_mean:.1f} N (40.2), "
          f"F_peak {m.f_peak_mean:.1f} N (48.7)")


@pytest.mark.slow
@pytest.mark.parametrize("knife", ["knife1", "knife2"])
@pytest.mark.parametrize("scale, periodic", [(1.2, True), (1.4, False)])
def test_rock_chop_survives_more_joint_friction(knife, scale, periodic):
    """The roll back onto the heel is what the arm's dry friction could stop. On the nominal
    board the rock chop stays periodic with 1.2 times the identified joint frictionloss and
    keeps cutting (at least MIN_CYCLES cycles, no chattering) with 1.4 times."""
    scene = load_scene("rock_chop", {"knife": knife, "reflex.enabled": False})
    profile = dataclasses.replace(scene.profile, frictionloss=scale * scene.profile.frictionloss)
    result, _ = _run(scene=dataclasses.replace(scene, profile=profile))
    label = f"{knife}, friction x{scale}"
    if periodic:
        assert_periodic_rock_chop(result, label)
    else:
        assert result.status == "completed", f"{label}: {result.message}"
        assert result.metrics.n_cycles >= MIN_CYCLES, f"{label}: {result.metrics.n_cycles} cycles"
        assert not chattering(result.log)


# ------------------------------------------------------------------------------------------
# Contact as data, the reflex, the energy ledger (issue 10)


def test_default_run_trips_the_reflex_at_the_first_landing():
    """With the reflex on (the default), the first cut lands the blade from the start pose
    and the external force exceeds the profile's threshold: a `reflex` fault naming the
    value and the threshold, the log kept up to the tick that tripped it."""
    result, scene = _run(duration=2.0, reflex=True)
    threshold = scene.profile.reflex_force
    assert result.status == "fault" and result.reason == "reflex", result.message
    assert f"threshold {threshold:g}" in result.message
    assert result.duration < 0.3
    last = result.log["reflex/f_ext"][-1]
    assert last > threshold
    assert result.log["contact/found"][-1] > 0


def test_reflex_values_are_the_contact_force_and_its_joint_torques():
    """The reflex columns are what the arm's estimator would see: the largest |component|
    of the contact force (and its moment about K) and of J^T f (checked against MuJoCo's
    own Jacobian at the contact point on a few rows)."""
    import mujoco

    result, scene = _run(duration=1.5)
    log = result.log
    found = np.flatnonzero(log["contact/found"] > 0)
    assert len(found) > 50
    plant = Plant(scene)
    m, d = plant.model, plant.data
    jac = np.zeros((3, m.nv))
    for i in found[:: max(1, len(found) // 10)]:
        d.qpos[:] = log["q"][i]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        f = log["contact/force"][i]
        mujoco.mj_jac(m, d, jac, None, log["contact/point"][i], plant.knife_body)
        assert log["reflex/tau_ext"][i] == pytest.approx(np.abs(jac.T @ f).max(), rel=1e-9, abs=1e-9)
        assert log["reflex/f_ext"][i] >= np.abs(f).max()
        assert log["contact/normal_force"][i] == pytest.approx(f[2])


def test_contact_columns_match_the_plant_and_the_geometry():
    """Per tick: MuJoCo's contact (found, force, point) as the plant reports it; its position
    along the blade agrees with the geometric lowest edge point (vmdsl.sim.rolling) to 1 mm
    and the gap there is within the soft contact's penetration."""
    result, scene = _run(duration=3.0)
    log = result.log
    found = log["contact/found"] > 0
    s = log["contact/s"]
    assert np.isnan(s[~found]).all() and np.isfinite(s[found]).all()
    from vmdsl.sim.rolling import edge_contact_track

    track = edge_contact_track(log, scene)
    diff = np.abs(track.s[found] - s[found])
    # the rows of a landing's first step (the contact from the step before the pose) aside
    assert np.percentile(diff, 99) < 1e-3, np.percentile(diff, [50, 99, 100])
    assert np.percentile(np.abs(log["contact/gap"][found]), 99) < 0.003
    assert (log["contact/normal_force"][found] > -1e-6).all()  # found also at zero force
    m = result.metrics
    assert m.contact is not None and 0 < m.contact.on_board <= 1
    for c in m.cycles:
        assert 0 <= c.contact <= c.on_board <= 1
        assert c.airborne == pytest.approx((1 - c.on_board) * c.period, abs=2e-3)


def test_energy_ledger_balances_and_separates_the_follower():
    """Per cycle: injected = dissipated + port work + change of stored and kinetic energy
    to 0.5 % of the injected energy (the rest: the virtual masses' implicit integration, see
    docs/simulation.md); the follower books > 98 % of the switch energy and dissipates it
    again; what the arm gets (port work) is a few joules a cycle."""
    from vmdsl.sim.energy import energy_ledger, paper_switch_energy

    result, scene = _run(duration=6.0)
    mech = _compile(scene)
    ledger = energy_ledger(result.log, mech)
    assert len(ledger) >= 3
    for c in ledger:
        assert abs(c.residual) <= 0.005 * c.injected, c
        assert c.follower_injected >= 0.98 * c.injected
        assert c.dissipated_follower >= 0.97 * c.follower_injected
        assert 0 < c.port_work < 20
        assert c.dissipated_robot > 0
    paper = paper_switch_energy(result.log, 130.0, 25.0)
    assert len(paper) >= 6 and (paper > 0).all() and (paper < 10).all()
    assert result.metrics.energy and result.metrics.energy[0]["injected"] == ledger[0].injected


def test_robot_energy_leaves_out_the_follower():
    """Right after a switch the follower holds ~0.7 kJ; the energy that can do work on the
    robot (what the hardware energy bound limits) does not include it."""
    scene = load_scene("rock_chop", {"reflex.enabled": False})
    mech = _compile(scene)
    plant = Plant(scene, seed=0)
    q0 = start_pose(plant.profile, scene)
    plant.reset(q0)
    ctx = mech.new_context(q0)
    assert mech.robot_energy(ctx) == pytest.approx(mech.stored_energy(ctx))
    k = 0
    while not ctx.events:
        plant.step(mech.step(ctx, k * plant.dt, plant.q, plant.dq))
        k += 1
    follower = mech.element(ctx, "drive")["energy"]
    assert follower > 500
    assert mech.robot_energy(ctx) == pytest.approx(mech.stored_energy(ctx) - follower)
    assert mech.robot_energy(ctx) < 10


# Issue 10's acceptance (benchmarks/rocking.py prints the same table). Not met yet: the blade
# lands after the start and after every raise (docs/simulation.md, "Rocking on the board").
ACCEPT = [(p, k, h) for p in (None, "sim") for k in ("knife1", "knife2") for h in (0.0, 0.02, 0.04)]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 10: the blade lands after the start and every raise")
@pytest.mark.parametrize("params, knife, height", ACCEPT,
                         ids=[f"{p or 'default'}-{k}+{round(h * 1000)}mm" for p, k, h in ACCEPT])
def test_rocks_on_the_board(params, knife, height):
    result, _ = _run(knife, height, params=params, reflex=True)
    assert result.status == "completed", result.message
    m = result.metrics
    assert m.n_cycles >= MIN_CYCLES
    periods = np.array([c.period for c in m.cycles])[2:]
    assert periods.std() / periods.mean() <= 0.03
    assert m.contact.on_board >= 0.95
    assert max(c.onsets for c in m.cycles[1:]) <= 1
    assert np.median([c.f_peak / c.f_avg for c in m.cycles]) <= 1.5
