"""The paper's cutting metrics and the Poincare-section helper on synthetic run logs with
known answers (vmdsl.sim.metrics)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vmdsl.runlog import RunLog
from vmdsl.sim.metrics import (
    ON_BOARD_TOL,
    MetricsError,
    beyond_board_rows,
    cut_mode_indices,
    cut_switches,
    cutting_metrics,
    format_summary,
    last_cut_plane,
    poincare_crossings,
    section_crossings,
    section_level,
    switch_rate,
    true_runs,
)

DT = 0.001  # 1 kHz control
RAISE, CUT, APPROACH = 0, 1, 2
GROUPS = {"t": 1, "mode": 1, "wrench": 6, "wrench_fresh": 1, "wrist_pos": 3, "wrist_vel": 3}


def make_log(segments, *, speed=0.1, fresh_every=10, with_fresh=True):
    """A synthetic run at 1 kHz. segments: (mode, rows, force [N]) in order. In the cutting
    mode the wrist moves down at ``speed`` [m/s] and the knife presses on the wrist with
    (0, 0, force); otherwise it moves up at ``speed`` with no force."""
    groups = dict(GROUPS)
    if not with_fresh:
        del groups["wrench_fresh"]
    log = RunLog(groups, capacity=sum(n for _, n, _ in segments))
    k, z = 0, 0.5
    for mode, rows, force in segments:
        for _ in range(rows):
            down = mode == CUT
            z += (-speed if down else speed) * DT if k else 0.0
            values = dict(
                t=k * DT, mode=mode,
                wrench=[0.0, 0.0, force if down else 0.0, 0.0, 0.0, 0.0],
                wrist_pos=[0.4, 0.55, z],
                wrist_vel=[0.0, 0.0, -speed if down else speed],
            )
            if with_fresh:
                values["wrench_fresh"] = 1.0 if k % fresh_every == 0 else 0.0
            log.append(**values)
            k += 1
    return log


def cycles(n, raise_rows=500, cut_rows=500, force=10.0):
    """n x (raise, cut), then a final raise: n cut -> raise switches."""
    segs = []
    for _ in range(n):
        segs += [(RAISE, raise_rows, 0.0), (CUT, cut_rows, force)]
    return segs + [(RAISE, raise_rows, 0.0)]


def test_constant_force_known_answers():
    log = make_log(cycles(5))
    m = cutting_metrics(log, CUT)
    assert m.n_switch == 5
    assert m.n_cycles == 4
    assert m.duration == pytest.approx((len(log) - 1) * DT)
    assert m.f_cut == pytest.approx(4 / m.duration)  # (N_switch - 1) / T
    assert len(m.phases) == 5 and all(p.complete for p in m.phases)
    for p in m.phases:
        assert p.n_samples == 50
        assert p.f_avg == pytest.approx(10.0) and p.f_peak == pytest.approx(10.0)
        assert p.v_avg == pytest.approx(0.1) and p.v_peak == pytest.approx(0.1)
    for c in m.cycles:
        assert c.period == pytest.approx(1.0)
        # E_C = sum over the cycle's samples but the last of F.dx, F = -wrench (the force on
        # the board): 49 intervals of 10 ms at 0.1 m/s under 10 N in the cutting phase
        assert c.work == pytest.approx(49 * 10.0 * 0.1 * 0.010)
        assert c.f_peak == pytest.approx(10.0)
    assert m.period.n == 2 and m.period.std == pytest.approx(0.0, abs=1e-12)
    assert m.f_peak_mean == pytest.approx(10.0) and m.v_peak_mean == pytest.approx(0.1)


def test_force_sign_flips_work():
    log = make_log(cycles(3))
    pos = cutting_metrics(log, CUT)
    neg = cutting_metrics(log, CUT, force_sign=1.0)
    assert pos.cycles[0].work == pytest.approx(-neg.cycles[0].work) and pos.cycles[0].work > 0


@pytest.mark.parametrize("with_fresh, sample_every", [(True, None), (False, 10)])
def test_sensor_rows(with_fresh, sample_every):
    """wrench_fresh and sample_every select the same 100 Hz samples."""
    log = make_log(cycles(4), with_fresh=with_fresh)
    m = cutting_metrics(log, CUT, sample_every=sample_every)
    assert [p.n_samples for p in m.phases] == [50] * 4
    assert m.cycles[0].work == pytest.approx(0.49)


def test_only_fresh_samples_count():
    """A spike between sensor samples is not a sample: F_peak ignores it."""
    log = make_log(cycles(3))
    spike = int(np.flatnonzero(log["mode"] == CUT)[5])  # not a multiple of 10
    assert log["wrench_fresh"][spike] == 0
    log.data[spike, log.slices["wrench"]] = [0, 0, 500.0, 0, 0, 0]
    m = cutting_metrics(log, CUT)
    assert m.phases[0].f_peak == pytest.approx(10.0)
    assert cutting_metrics(log, CUT, sample_every=1).phases[0].f_peak == pytest.approx(500.0)


def test_periodicity_after_skip():
    raises = [500, 500, 600, 400, 500, 700, 500]
    forces = [10.0, 20.0, 30.0, 12.0, 14.0, 16.0, 18.0]
    segs = []
    for r, f in zip(raises, forces):
        segs += [(RAISE, r, 0.0), (CUT, 500, f)]
    segs.append((RAISE, 300, 0.0))
    m = cutting_metrics(make_log(segs), CUT, skip=2)
    periods = [(r + 500) * DT for r in raises[1:]]  # cycle j: raise j+1 then cut j+1
    assert [c.period for c in m.cycles] == pytest.approx(periods)
    used = np.array(periods[2:])
    assert m.period.n == len(used)
    assert m.period.mean == pytest.approx(used.mean())
    assert m.period.std == pytest.approx(used.std())  # population std
    assert m.period.rel_std == pytest.approx(used.std() / used.mean())
    peaks = np.array(forces[1:][2:])
    assert [c.f_peak for c in m.cycles] == pytest.approx(forces[1:])
    assert m.f_peak.mean == pytest.approx(peaks.mean())
    assert m.f_peak.std == pytest.approx(peaks.std())
    assert cutting_metrics(make_log(segs), CUT, skip=0).period.n == len(periods)


def test_no_cutting_phase():
    m = cutting_metrics(make_log([(RAISE, 2000, 0.0)]), CUT)
    assert m.n_switch == 0 and m.f_cut == 0.0 and m.n_cycles == 0
    assert m.phases == [] and m.cycles == []
    assert m.period is None and m.f_peak is None
    text = json.dumps(m.to_dict(), allow_nan=False)  # NaN becomes null
    assert '"f_avg_mean": null' in text
    assert "cycles                  0" in format_summary(m)


def test_one_cycle():
    m = cutting_metrics(make_log(cycles(2)), CUT)
    assert m.n_switch == 2 and m.n_cycles == 1
    assert m.f_cut == pytest.approx(1 / m.duration)
    assert m.period is None  # skipped (skip = 2)
    one = cutting_metrics(make_log(cycles(2)), CUT, skip=0)
    assert one.period.n == 1 and one.period.std == 0.0 and one.period.mean == pytest.approx(1.0)


def test_single_switch_has_zero_frequency():
    m = cutting_metrics(make_log(cycles(1)), CUT)
    assert m.n_switch == 1 and m.f_cut == 0.0 and m.n_cycles == 0


def test_run_ending_in_a_cut():
    segs = cycles(3) + [(CUT, 200, 50.0)]
    m = cutting_metrics(make_log(segs), CUT)
    assert m.n_switch == 3
    assert len(m.phases) == 4 and not m.phases[-1].complete
    assert m.phases[-1].f_peak == pytest.approx(50.0)
    assert m.f_peak_mean == pytest.approx(10.0)  # incomplete phases are left out


def test_raise_mode_filters_other_transitions():
    """cut -> approach is not a cut -> raise switch when the raising mode is named."""
    segs = [(APPROACH, 300, 0.0), (CUT, 300, 10.0), (APPROACH, 300, 0.0), (CUT, 300, 10.0),
            (RAISE, 300, 0.0), (CUT, 300, 10.0), (RAISE, 300, 0.0)]
    log = make_log(segs)
    assert cutting_metrics(log, CUT).n_switch == 3
    assert cutting_metrics(log, CUT, raise_mode=RAISE).n_switch == 2


def test_nan_mode_rows_are_not_cutting():
    log = make_log(cycles(3))
    rows = np.flatnonzero(log["mode"] == CUT)[:100]
    log.data[rows, log.slices["mode"]] = np.nan
    m = cutting_metrics(log, CUT)
    assert m.n_switch == 3 and m.phases[0].t_start == pytest.approx((rows[-1] + 1) * DT)


def test_missing_columns():
    log = RunLog({"t": 1, "mode": 1}, capacity=4)
    log.append(t=0.0, mode=0)
    with pytest.raises(MetricsError, match="wrench, wrist_pos, wrist_vel"):
        cutting_metrics(log, CUT)


def test_metrics_up_to_a_switch():
    """``switches=k``: the log up to its k-th cut -> raise switch (a slicing length), the same
    cycles as the whole log's first k - 1."""
    log = make_log(cycles(6))
    whole, part = cutting_metrics(log, CUT), cutting_metrics(log, CUT, switches=3)
    assert (part.n_switch, part.n_cycles) == (3, 2)
    assert part.cycles == whole.cycles[:2]
    assert cutting_metrics(log, CUT, switches=99).to_dict() == whole.to_dict()
    with pytest.raises(ValueError):
        cutting_metrics(log, CUT, switches=0)


def test_json_and_summary(tmp_path):
    m = cutting_metrics(make_log(cycles(6)), CUT)
    path = m.save_json(tmp_path / "metrics.json")
    data = json.loads(path.read_text())
    assert data["n_switch"] == 6 and len(data["cycles"]) == 5
    assert data["cycles"][0]["work"] == pytest.approx(0.49)
    assert data["period"]["mean"] == pytest.approx(1.0)
    text = format_summary(m, per_cycle=True)
    assert "f_cut = (N_switch - 1) / T" in text
    assert "period [s]" in text and "F_peak [N]" in text and "work E_C [J]" in text
    assert len([ln for ln in text.splitlines() if ln.strip().startswith(("0 ", "4 "))]) == 2


def test_metrics_survive_a_saved_log(tmp_path):
    log = make_log(cycles(4))
    back = RunLog.load(log.save(tmp_path / "run.parquet"))
    assert cutting_metrics(back, CUT).to_dict() == cutting_metrics(log, CUT).to_dict()


def with_contact(log, first=200, unload=(300, 10), lift=(2600, 50)):
    """``log`` with contact columns (a new RunLog): off the board before row ``first``; then
    on it, but every 1000 rows from unload[0] on MuJoCo reports no contact for unload[1]
    rows while the edge stays within half of ON_BOARD_TOL (an unloading inside the contact's
    indentation), and the blade lifts 5 mm for lift[1] rows from row lift[0]. The contact
    point moves along the blade from 0.2 to 0.1 m over every 1000 rows."""
    n = len(log)
    groups = {**log.groups, "contact/found": 1, "contact/gap": 1, "contact/s": 1}
    out = RunLog(groups, capacity=n)
    rows = np.arange(n)
    found = rows >= first
    gap = np.where(found, -1e-4, 0.01)
    unloading = ((rows - unload[0]) % 1000 < unload[1]) & (rows >= unload[0])
    found &= ~unloading
    gap[unloading] = 0.5 * ON_BOARD_TOL
    lifted = (rows >= lift[0]) & (rows < lift[0] + lift[1])
    found &= ~lifted
    gap[lifted] = 0.005
    s = np.where(found, 0.2 - 0.1 * (rows % 1000) / 999, np.nan)
    for k in range(n):
        out.append(**{name: log[name][k] for name in log.groups},
                   **{"contact/found": float(found[k]), "contact/gap": gap[k], "contact/s": s[k]})
    return out


def test_contact_metrics_known_answers():
    """Per cycle (rows 1000-1999, 2000-2999, 3000-3999): MuJoCo contact, on the board (contact
    or within ON_BOARD_TOL), onsets of being on the board, airborne time, roll travel; the
    run's summary after the first touchdown."""
    m = cutting_metrics(with_contact(make_log(cycles(4))), CUT)
    assert [c.index for c in m.cycles] == [0, 1, 2]
    c0, c1, c2 = m.cycles
    assert c0.contact == pytest.approx(0.99) and c0.on_board == 1.0
    assert (c0.onsets, c0.airborne) == (0, 0.0)
    assert c1.contact == pytest.approx(0.94) and c1.on_board == pytest.approx(0.95)
    assert c1.onsets == 1 and c1.airborne == pytest.approx(0.05)
    assert c2.onsets == 0
    for c in m.cycles:
        assert c.roll_travel == pytest.approx(0.1, abs=1e-3)
    summary = m.contact
    assert summary.t_first == pytest.approx(0.2)
    assert summary.onsets == 1 and summary.onsets_per_cycle == pytest.approx(1 / 3)
    assert summary.contact_onsets == 5 + 1  # five unloadings, one landing
    assert summary.max_gap == pytest.approx(0.005)
    assert summary.on_board == pytest.approx(1 - 50 / 4300)
    assert summary.contact == pytest.approx(1 - (50 + 5 * 10) / 4300)
    text = format_summary(m)
    assert "1 onsets (0.33 a cycle)" in text and "largest gap 5.0 mm" in text
    assert m.f_ratio_median == pytest.approx(1.0)  # a constant force: F_peak = F_avg
    assert json.loads(json.dumps(m.to_dict()))["contact"]["onsets"] == 1


def test_a_contact_beyond_the_boards_edge_is_not_on_the_board():
    """A half-space board holds the blade up beyond its edge: the rows whose contact point lies
    outside the board's top face (the scene values in the log's meta) are not on the board, and
    the summary says from when, how far past and how much of the run."""
    base = with_contact(make_log(cycles(4)))
    log = RunLog({**base.groups, "contact/point": 3}, capacity=len(base),
                 meta={"scene_values": {"board.center": [0.5, 0.24], "board.size": [0.3, 0.5, 0.025]}})
    x = 0.55 + 0.15 * np.arange(len(base)) / (len(base) - 1)  # the contact walks to x = 0.70 m
    for k in range(len(base)):
        log.append(**{name: base[name][k] for name in base.groups}, **{"contact/point": [x[k], 0.2, 0.025]})
    found = np.asarray(base["contact/found"]).ravel() > 0
    log["contact/point"][3999] = np.nan  # a contact without force has no point: not beyond
    beyond, past = beyond_board_rows(log)
    expected = found & (x > 0.651)
    expected[3999] = False
    assert np.array_equal(beyond, expected)
    assert past.max() == pytest.approx(0.05, abs=1e-6)
    m, plain = cutting_metrics(log, CUT), cutting_metrics(base, CUT)
    c = m.contact
    first = int(np.argmax(beyond))
    assert c.t_beyond_edge == pytest.approx(first * DT)
    assert c.beyond_edge == pytest.approx(beyond[200:].mean())
    assert c.on_board == pytest.approx(plain.contact.on_board - c.beyond_edge)
    assert "beyond its edge (up to 50 mm past it" in format_summary(m)
    log.meta = {}  # no board known: nothing is judged beyond it
    assert beyond_board_rows(log) is None and cutting_metrics(log, CUT).contact.on_board == plain.contact.on_board


# ------------------------------------------------------------------------------------------
# Poincare section


def _sine(amplitude, freq, phase, offset, seconds=5.0):
    t = np.arange(0.0, seconds, DT)
    w = 2 * math.pi * freq
    q1 = offset + amplitude * np.sin(w * t + phase)
    dq1 = amplitude * w * np.cos(w * t + phase)
    q = np.column_stack([q1, 0.5 * q1, np.full_like(t, -1.0)])
    dq = np.column_stack([dq1, 0.5 * dq1, np.zeros_like(t)])
    return t, q, dq


def _expected_crossings(amplitude, freq, phase, offset, qbar, seconds):
    """Upward crossings of offset + A sin(w t + phase) = qbar."""
    w = 2 * math.pi * freq
    base = math.asin((qbar - offset) / amplitude)  # upward branch: cos > 0
    times = []
    for k in range(-2, int(seconds * freq) + 3):
        tk = (base - phase + 2 * math.pi * k) / w
        if DT <= tk < seconds - DT:
            times.append(tk)
    return np.array(times)


def test_section_crossings_known_times():
    t, q, dq = _sine(0.3, 0.8, 0.2, 0.1, seconds=6.0)
    qbar = 0.25
    c = section_crossings(t, q, qbar, dq=dq)
    expect = _expected_crossings(0.3, 0.8, 0.2, 0.1, qbar, 6.0)
    assert len(c) == len(expect)
    assert np.abs(c.times - expect).max() < 1e-6
    assert np.allclose(c.q[:, 0], qbar)
    assert np.allclose(c.q[:, 1], 0.5 * qbar)  # the whole state is interpolated
    assert (c.dq[:, 0] > 0).all()
    assert np.allclose(c.periods(), 1 / 0.8, atol=1e-6)


def test_section_crossings_edge_cases():
    t, q, dq = _sine(0.3, 1.0, 0.0, 0.0, seconds=3.0)
    assert len(section_crossings(t, q, 0.5)) == 0  # never reached
    assert len(section_crossings(t, q[:, 0], 0.1)) == 3  # a 1-d signal works too
    assert len(section_crossings(t, -q, 0.1, dq=-dq)) == 3  # only upward passes count
    with pytest.raises(ValueError, match="joint 5 out of range"):
        section_crossings(t, q, 0.1, joint=5)


@settings(max_examples=40, deadline=None)
@given(amplitude=st.floats(0.05, 1.0), freq=st.floats(0.3, 2.0),
       phase=st.floats(0.0, 2 * math.pi), level=st.floats(-0.9, 0.9))
def test_section_crossings_property(amplitude, freq, phase, level):
    t, q, dq = _sine(amplitude, freq, phase, 0.0, seconds=4.0)
    qbar = level * amplitude
    c = section_crossings(t, q, qbar, dq=dq)
    expect = _expected_crossings(amplitude, freq, phase, 0.0, qbar, 4.0)
    # crossings within one sample of the ends may be missed or found: compare the interior
    inner = expect[(expect > 2 * DT) & (expect < 4.0 - 2 * DT)]
    found = c.times[(c.times > 2 * DT) & (c.times < 4.0 - 2 * DT)]
    assert len(found) == len(inner)
    curvature = amplitude * (2 * math.pi * freq) ** 2
    slope = max(amplitude * 2 * math.pi * freq * math.sqrt(1 - level**2), 1e-9)
    assert np.abs(found - inner).max(initial=0.0) < curvature * DT**2 / slope + 1e-9


def test_poincare_crossings_from_a_log():
    t, q, dq = _sine(0.3, 1.0, 0.0, 0.2, seconds=3.0)
    log = RunLog({"t": 1, "q": 3, "dq": 3}, capacity=len(t))
    for row in zip(t, q, dq):
        log.append(t=row[0], q=row[1], dq=row[2])
    c = poincare_crossings(log, 0.3)
    assert len(c) == 3 and (c.dq[:, 0] > 0).all()
    with pytest.raises(MetricsError, match="q"):
        poincare_crossings(RunLog({"t": 1}), 0.1)


@pytest.mark.parametrize("mode, raise_mode, rows", [
    ([CUT, CUT, RAISE, RAISE, CUT, RAISE], None, [2, 5]),
    ([CUT, APPROACH, RAISE, CUT, RAISE], RAISE, [4]),  # cut -> approach is no cut -> raise switch
    ([CUT, APPROACH, RAISE, CUT, RAISE], None, [1, 4]),  # any other mode raises
    ([CUT, math.nan, CUT, RAISE], None, [1, 3]),  # a row without a mode is not cutting
    ([RAISE, RAISE], None, []),
])
def test_cut_switches_are_the_rows_after_each_cut_to_raise(mode, raise_mode, rows):
    assert list(cut_switches(np.array(mode, dtype=float), CUT, raise_mode)) == rows


@pytest.mark.parametrize("n_switch, duration, rate", [(5, 4.0, 1.0), (1, 4.0, 0.0), (0, 4.0, 0.0), (3, 0.0, 0.0)])
def test_switch_rate_is_the_papers_f_cut(n_switch, duration, rate):
    assert switch_rate(n_switch, duration) == rate


@pytest.mark.parametrize("names, cut, expect", [
    (("cut", "raise"), None, (0, 1)),
    (("raise", "cut"), None, (1, 0)),
    (("approach", "chop", "lift"), "chop", (1, 0)),
    (("cut",), None, (0, None)),
    (("high", "low"), None, None),
])
def test_cut_mode_indices(names, cut, expect):
    assert cut_mode_indices(names, cut) == expect


def test_section_level_is_the_mean_of_the_second_half():
    t = np.arange(4000) * DT
    x = 0.3 + 0.2 * np.sin(2 * np.pi * t)  # 4 whole periods: 2 in the second half
    x[:100] = 50.0  # what the first half does does not count
    assert section_level(x) == pytest.approx(0.3, abs=1e-9)
    x[2500:2600] = np.nan  # nor do rows without a value
    assert section_level(x) == pytest.approx(np.nanmean(x[2000:]))
    assert section_level(np.full(10, np.nan)) is None


def test_crossings_name_their_section():
    t, q, dq = _sine(0.3, 1.0, 0.0, 0.2, seconds=3.0)
    c = section_crossings(t, q, 0.25, joint=1, dq=dq)
    assert (c.joint, c.qbar) == (1, 0.25) and np.allclose(c.q[:, 1], 0.25)


@pytest.mark.parametrize("mask, runs", [
    ([], []), ([0, 0], []), ([1, 1, 1], [(0, 3)]), ([0, 1, 1, 0, 1], [(1, 3), (4, 5)]),
])
def test_true_runs(mask, runs):
    assert true_runs(np.array(mask, dtype=bool)) == runs


# Three cuts, the plane shifted by 7 mm at each cut -> raise switch (rock_chop.vm's r21 lies
# in the plane): the last cut's plane, and the last one up to a time.
PLANE_MODES = [CUT] * 3 + [RAISE] * 2 + [CUT] * 3 + [RAISE] * 2 + [CUT] * 2 + [RAISE]
PLANE_SHIFTS = np.cumsum([0.0] + [0.007 if (a, b) == (CUT, RAISE) else 0.0
                                  for a, b in zip(PLANE_MODES, PLANE_MODES[1:])])


@pytest.mark.parametrize("until, expect", [(None, 0.42 + 0.014), (0.009, 0.42 + 0.007), (0.002, 0.42)])
def test_last_cut_plane(until, expect):
    n = len(PLANE_MODES)
    r21 = np.column_stack([0.42 + PLANE_SHIFTS, np.full(n, 0.43), np.full(n, -0.1)])
    log = {"t": np.arange(n) * DT, "mode": np.array(PLANE_MODES, dtype=float), "point/r21": r21}
    assert last_cut_plane(log, CUT, until) == pytest.approx(expect)
