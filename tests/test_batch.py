"""vmdsl.batch: the closed loop in C against the Python loop it replaces (vmdsl.simulate and
vmdsl.rollout.Rollout): the same log, events, faults and metrics; rollouts across threads; what
it refuses."""

import math

import numpy as np
import pytest

import vmdsl
from vmdsl import batch
from vmdsl.rollout import Rollout
from vmdsl.sim.scene import load_scene
from vmdsl.simulate import simulate

ROCK = "mechanisms/rock_chop.vm"
#: What the C loop may differ by: MuJoCo's Jacobian against pinocchio's (~1e-15), grown by the run.
TRAJECTORY_TOL = 1e-9


def rock(params=None, **overrides):
    return vmdsl.compile(ROCK, robot="fr3", params=params, overrides=overrides or None)


#: The run loop's wall-clock columns: per tick in Python, NaN in C (a C tick is not timed alone).
TIMING = ("loop/period", "loop/compute", "loop/controller", "loop/wall")


def log_difference(a, b) -> dict[str, float]:
    """Largest |a - b| per column of two run logs (NaN in both counts as equal, in one only as
    infinite), but the
    wall-clock columns (:data:`TIMING`)."""
    assert len(a) == len(b) and a.names() == b.names()
    da, db = a.data[:len(a)], b.data[:len(b)]
    diff = np.abs(da - db)
    diff[np.isnan(da) & np.isnan(db)] = 0.0
    diff[np.isnan(da) != np.isnan(db)] = np.inf  # a value on one side only is a difference
    return {name: float(diff[:, sl].max()) for name, sl in a.slices.items() if diff[:, sl].size and name not in TIMING}


def relative(diffs: dict, log) -> dict[str, float]:
    """Each difference over the column's largest magnitude (at least 1)."""
    data = log.data[:len(log)]
    return {name: d / max(1.0, float(np.max(np.nan_to_num(np.abs(data[:, log.slices[name]]))))) for name, d in diffs.items()}


@pytest.mark.parametrize("scene, params, duration", [
    ("rock_chop", None, 0.3),
    ("rock_chop", "fast", 0.3),
    ("rock_chop_knife2", "sim", 0.3),
    ("rock_chop", "sim", 3.0),  # past the first 256 sensor samples: a new noise block
])
def test_the_c_loop_logs_what_the_python_loop_logs(scene, params, duration):
    mech, sc = rock(params), load_scene(scene)
    a = simulate(mech, sc, duration, seed=3, record=False, loop="python")
    b, loop = batch.simulate(mech, sc, duration, seed=3)
    assert loop == "c"
    assert (b.status, b.reason, b.duration, len(b.log)) == (a.status, a.reason, a.duration, len(a.log))
    diffs = relative(log_difference(a.log, b.log), a.log)
    worst = max(diffs, key=diffs.get)
    assert diffs[worst] < TRAJECTORY_TOL, (worst, diffs[worst])
    for name in ("q", "dq", "x_virtual", "loop/tau_request") if "x_virtual" in diffs else ("q", "dq", "loop/tau_request"):
        assert diffs[name] < 1e-11, (name, diffs[name])
    assert [(e["t"], e.get("rule")) for e in b.log.events] == [(e["t"], e.get("rule")) for e in a.log.events]
    assert np.array_equal(a.log["wrench_fresh"], b.log["wrench_fresh"])  # the same sensor samples


def metric_values(m) -> list[float]:
    return [m.n_switch, m.n_cycles, m.f_cut, m.f_avg_mean, m.f_peak_mean, m.period.mean if m.period else math.nan]


def test_the_metrics_are_the_python_loops():
    mech, sc = rock("sim"), load_scene("rock_chop")
    a = simulate(mech, sc, 4.0, record=False, loop="python")
    b, _ = batch.simulate(mech, sc, 4.0)
    assert a.metrics.n_cycles >= 2
    assert np.allclose(metric_values(b.metrics), metric_values(a.metrics), rtol=1e-9, atol=0.0)


@pytest.mark.parametrize("overrides, reason", [
    ({"sigma1": "300 N", "k1": "3000 N/m"}, "reflex"),  # presses the blade into the board
    ({"kb": "5e7 N/m"}, "unstable"),  # a follower too stiff for 1 kHz: refused at the first tick
])
def test_faults_stop_at_the_same_tick_with_the_same_message(overrides, reason):
    mech, sc = rock(**overrides), load_scene("rock_chop")
    a = simulate(mech, sc, 1.0, record=False, loop="python")
    b, loop = batch.simulate(mech, sc, 1.0)
    assert loop == "c" and a.reason == reason
    assert (b.status, b.reason, b.message, b.duration, len(b.log)) == (a.status, a.reason, a.message, a.duration,
                                                                      len(a.log))
    assert b.log.events[-1] == a.log.events[-1]
    assert max(relative(log_difference(a.log, b.log), a.log).values()) < TRAJECTORY_TOL


def test_a_rollout_in_c_repeats_the_python_rollout_tick_by_tick():
    mech, sc = rock("sim"), load_scene("rock_chop")
    py, c_ro = Rollout(mech, sc, seed=1), Rollout(mech, sc, seed=1)
    c = batch.CRollout(c_ro)
    scale = np.maximum(1.0, np.abs(py.state()))
    worst = 0.0
    for _ in range(150):
        py.tick()
        c.advance(1)
        worst = max(worst, float(np.max(np.abs(py.state() - c_ro.state()) / scale)))
    py.run(0.6)
    c.run(0.6)
    assert c_ro.tick_count == py.tick_count == 750
    worst = max(worst, float(np.max(np.abs(py.state() - c_ro.state()) / scale)))
    assert worst < TRAJECTORY_TOL
    assert [(e.t, e.rule) for e in c_ro.ctx.events] == [(e.t, e.rule) for e in py.ctx.events]
    # its snapshots are the rollout's: restored, the C loop repeats itself bit for bit
    snap = c_ro.save()
    c.advance(120)
    after = c_ro.state()
    c_ro.restore(snap)
    c.advance(120)
    assert np.array_equal(c_ro.state(), after)


def poincare_rollouts():
    """Two rollouts as vmdsl poincare makes them (switches located inside the tick, the
    slicing plane fixed): (Python's, the one ticked in C, its CRollout)."""
    mech, sc = rock("sim"), load_scene("rock_chop")
    py = Rollout(mech, sc, locate_switches=True, fixed_shifts=True)
    c_ro = Rollout(mech, sc, locate_switches=True, fixed_shifts=True)
    return py, c_ro, batch.CRollout(c_ro)


def test_a_rollout_locating_its_switches_in_c_repeats_the_python_one():
    """vmdsl poincare's rollout: switches located inside the tick, the slicing plane fixed."""
    py, c_ro, c = poincare_rollouts()
    py.run(1.0)
    for chunk in (400, 1, 1, 598):  # split anywhere: the history crosses the calls
        c.advance(chunk)
    py.run(1.0)
    c.run(1.0)
    assert py.tick_count == c_ro.tick_count
    assert len(py.located) == len(c_ro.located) >= 3
    assert np.allclose(c_ro.located, py.located, rtol=0.0, atol=1e-9)
    assert [(e.t, e.rule) for e in c_ro.ctx.events] == [(e.t, e.rule) for e in py.ctx.events]
    assert np.max(np.abs(c_ro.state() - py.state()) / np.maximum(1.0, np.abs(py.state()))) < TRAJECTORY_TOL


def test_the_crossing_of_a_section_is_poincares():
    from vmdsl.poincare import Section, next_crossing

    py, c_ro, c = poincare_rollouts()
    py.run(3.0)
    c.run(3.0)
    seen = []
    for _ in range(1000):  # the section in the middle of q1's range, as vmdsl poincare puts it
        py.tick()
        seen.append(py.state()[0])
    c.advance(1000)
    section = Section(0, 0.5 * (min(seen) + max(seen)), "q1")
    for _ in range(3):
        want = next_crossing(py, section, 100, 5000)
        before, after = c.next_crossing(section.index, section.qbar, 100, 5000)
        assert before[0] < section.qbar <= after[0]
        s = (section.qbar - before[0]) / (after[0] - before[0])
        assert math.isclose((c_ro.tick_count - 1 + s) * c_ro.dt, want.t, rel_tol=0.0, abs_tol=1e-9)
        assert np.max(np.abs(before + s * (after - before) - want.x)[1:]) < TRAJECTORY_TOL
    assert c.next_crossing(section.index, 10.0, 1, 50) is None and c_ro.tick_count == py.tick_count + 50


def test_rollouts_across_threads_give_what_they_give_one_by_one():
    sc = load_scene("rock_chop")
    mechs = [rock("sim", k1=f"{k} N/m") for k in (45, 60, 75, 90)]
    serial = [Rollout(m, sc, seed=s) for s, m in enumerate(mechs)]
    threaded = [Rollout(m, sc, seed=s) for s, m in enumerate(mechs)]
    one = batch.run_many(serial, 0.4, threads=1)
    two = batch.run_many(threaded, 0.4, threads=2)
    assert [r.loop for r in one] == [r.loop for r in two] == ["c"] * 4
    assert all(r.error is None for r in one + two)
    for a, b in zip(serial, threaded):
        assert np.array_equal(a.state(), b.state()) and a.tick_count == b.tick_count == 400
        assert np.array_equal(a.plant.wrench, b.plant.wrench)  # the same noise, per seed
    assert not np.array_equal(serial[0].state(), serial[1].state())  # the gains differ


def test_what_the_c_loop_does_not_cover_runs_in_python_and_says_so():
    food = simulate(rock(), load_scene("rock_chop_carrot"), 0.05, record=False)
    result, loop = batch.simulate(rock(), load_scene("rock_chop_carrot"), 0.05)
    assert loop == "python: the scene has food (the cutting model steps in Python)"
    assert result.status == food.status
    _, loop = batch.simulate(vmdsl.compile("mechanisms/switching_1dof.vm"), None, 0.05)
    assert loop.startswith("python: a mechanism without a robot")
    tared = load_scene("rock_chop", overrides={"sensor.tare": "gravity"})
    _, loop = batch.simulate(rock(), tared, 0.05)
    assert loop == "python: the sensor's tare 'gravity' (C covers 'reset' and 'none')"
    alone = Rollout(vmdsl.compile("mechanisms/switching_1dof.vm"))
    with pytest.raises(batch.Refused, match="a mechanism without a robot"):
        batch.CRollout(alone)
    (result,) = batch.run_many([alone], 0.01)
    assert result.loop.startswith("python: a mechanism without a robot") and result.error is None
    assert alone.tick_count == 10


def test_frames_that_are_not_pinocchios_are_refused(monkeypatch):
    monkeypatch.setattr(batch, "FRAME_TOL", -1.0)  # any difference, even 0, is too much
    with pytest.raises(batch.Refused, match="MuJoCo frames differ from the robot's pinocchio model"):
        batch.CRollout(Rollout(rock(), load_scene("rock_chop")))


def test_a_sweep_row_has_the_python_rows_numbers(monkeypatch):
    from vmdsl.sweep import COLUMNS, Settings, Variation, run_row

    settings = Settings(ROCK, "sim", duration=4.0)
    row = run_row(settings, Variation("k1", "+20%", set=[["k1", 72.0]]))
    monkeypatch.setattr(batch, "refusal", lambda mech, plant=None: "forced for the test")
    python = run_row(settings, Variation("k1", "+20%", set=[["k1", 72.0]]))
    assert row["loop"] == "c" and python["loop"] == "python: forced for the test"
    assert row["reason"] == python["reason"] == "" and row["cycles"] >= 2
    for name, _, _ in COLUMNS:
        if name != "max_abs_lambda":
            assert math.isclose(row[name], python[name], rel_tol=1e-9), name


@pytest.mark.slow
def test_a_certificate_with_its_crossings_in_c_is_the_python_one(monkeypatch):
    """vmdsl.batch.next_crossing as a drop-in for vmdsl.poincare.next_crossing: the same
    certificate (finite differences at eps = 0.01 divide the ~1e-12 differences by eps)."""
    from vmdsl import poincare

    mech, sc = rock("sim"), load_scene("rock_chop")
    python = poincare.certify(mech, sc, check=False, max_cycles=20)
    monkeypatch.setattr(poincare, "next_crossing", batch.next_crossing)
    c = poincare.certify(mech, sc, check=False, max_cycles=20)
    assert c.runs == python.runs and c.located_switches == python.located_switches
    assert np.max(np.abs(c.fixed_point - python.fixed_point)) < TRAJECTORY_TOL
    assert np.allclose(np.sort_complex(c.eigenvalues), np.sort_complex(python.eigenvalues), rtol=0.0, atol=1e-8)


# ------------------------------------------------------------ vmdsl simulate on the C loop


def test_simulate_streams_the_c_loop_and_logs_what_the_python_loop_logs(tmp_path):
    """`vmdsl simulate`'s default (loop auto) ticks in C a row group at a time: 10.5 s is a
    complete group (10 000 rows, written by another thread while C ticks on) and a last, shorter
    one; the saved file holds what the Python loop's holds."""
    from vmdsl.runlog import RunLog

    mech, sc = rock(), load_scene("rock_chop")
    a = simulate(mech, sc, 10.5, out_dir=tmp_path / "py", record=False, loop="python", log_level="full")
    b = simulate(mech, sc, 10.5, out_dir=tmp_path / "c", record=False, log_level="full")
    assert (a.loop, b.loop) == ("python", "c")
    assert (b.status, b.duration, len(b.log)) == (a.status, a.duration, len(a.log)) == ("completed", 10.5, 10501)
    la, lb = (RunLog.load(tmp_path / name / "timeseries.parquet") for name in ("py", "c"))
    diffs = relative(log_difference(la, lb), la)
    worst = max(diffs, key=diffs.get)
    assert diffs[worst] < TRAJECTORY_TOL, (worst, diffs[worst])
    assert np.all(np.isfinite(lb["energy/acting_dissipated"])) and np.all(np.isfinite(lb["wrist_vel"]))
    assert np.all(np.isnan(lb["loop/compute"])) and np.all(np.isfinite(la["loop/compute"][:-1]))
    assert b.metrics.period.mean == pytest.approx(a.metrics.period.mean, rel=1e-9)
    import json

    assert json.loads((tmp_path / "c" / "metrics.json").read_text())["loop"] == "c"


def test_a_stop_request_ends_the_c_loop_at_the_next_check_and_keeps_the_rows():
    from vmdsl.hardware.loop import CHECK_TICKS

    class Stop:  # a StopRequests whose signal came at t = 0.5 s
        reason = None

    stop, seen = Stop(), []

    def on_check(t, ctx):
        seen.append(t)
        if t >= 0.5:
            stop.reason = "Ctrl-C (SIGINT)"

    from vmdsl.sim.plant import Plant

    mech, sc = rock(), load_scene("rock_chop")
    plant = Plant(sc, seed=0, control_period=mech.control_period)
    r = batch.run_c(mech, sc, plant, 2.0, stop=stop, on_check=on_check)
    k = round(0.6 / plant.dt)  # the first check at or after 0.5 s
    assert seen[:3] == pytest.approx([i * CHECK_TICKS * plant.dt for i in (1, 2, 3)])
    assert (r.status, r.reason) == ("interrupted", "interrupted") and "Ctrl-C (SIGINT) at t = 0.600 s" in r.message
    assert len(r.log) == k + 1 and np.all(np.isfinite(r.log["energy/stored"]))  # the last row complete
    assert r.log.events[-1]["kind"] == "stop"


def test_loop_c_says_why_it_does_not_cover_a_run(tmp_path):
    from conftest import run_cli

    r = run_cli("simulate", ROCK, "--scene", "rock_chop_carrot", "--duration", "0.01s", "--loop", "c",
                "--no-record", "--out", str(tmp_path / "run"))
    assert r.returncode == 2 and "--loop c: the C loop does not run this: the scene has food" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    r = run_cli("simulate", "mechanisms/switching_1dof.vm", "--duration", "0.01s", "--loop", "c", "--no-record",
                "--out", str(tmp_path / "alone"))
    assert r.returncode == 2 and "a mechanism without a robot" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "alone").exists() and not (tmp_path / "run").exists()  # refused before the folder
    r = run_cli("simulate", ROCK, "--duration", "0.05s", "--loop", "python", "--no-record", "--out", str(tmp_path / "p"))
    assert r.returncode == 33  # no complete cycle in 0.05 s
    assert "x real time, Python loop)" in r.stdout, r.stdout + r.stderr


def test_the_kinematics_kernel_is_the_python_reference():
    """vmdsl.sim.backend.fill_kinematics' one C call for every row against its MuJoCo call per
    row from Python: the same floats (the same MuJoCo functions on the same inputs)."""
    from vmdsl.sim.backend import fill_kinematics
    from vmdsl.sim.plant import Plant

    mech, sc = rock(), load_scene("rock_chop")
    plant = Plant(sc, seed=0, control_period=mech.control_period)
    log = batch.run_c(mech, sc, plant, 1.5).log
    raw, sl = log.data[:log.n].copy(), log.slices
    raw[:, sl["contact/force"]] *= -1  # as logged (the fill turns it into the force on the blade)
    filled = {}
    for kernel in ("python", "c"):
        table = raw.copy()
        fill_kinematics(plant, table, sl, sc, 0, kernel=kernel)
        filled[kernel] = table
    assert np.array_equal(filled["c"], filled["python"], equal_nan=True)
    assert np.array_equal(filled["c"], log.data[:log.n], equal_nan=True)  # what the run's filler wrote
    assert np.all(np.isfinite(filled["c"][:, sl["wrist_vel"]])) and np.any(filled["c"][:, sl["contact/found"].start] > 0)
