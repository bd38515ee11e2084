"""vmdsl.summary: trends over cycles judged on synthetic series with known answers, and the
summaries of real run folders (`vmdsl summary`, `vmdsl simulate --cycles`)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import MECHANISMS, run_cli
from runs import one_dof_run, reach_run, rock_seed0  # noqa: F401 (fixtures)
from vmdsl import summary
from vmdsl.summary import DRIFT_LIMIT, MIN_CYCLES, Run, findings, sparkline, trend


def noisy(n, rel_noise, seed, *, mean=1.0, ramp=0.0):
    """n values around ``mean`` with a linear ramp of ``ramp`` (relative, over the series) and
    Gaussian scatter of ``rel_noise`` (relative std)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    return mean * (1 + ramp * (k / (n - 1) - 0.5)) + mean * rel_noise * rng.standard_normal(n)


@pytest.mark.parametrize("seed", range(20))
def test_scatter_alone_is_not_drift(seed):
    """The rock chop's F_peak scatters by ~14% per cycle: that alone never reads as drift."""
    tr = trend(noisy(33, 0.14, seed, mean=315.0))
    assert tr.verdict == "steady", (tr.change, tr.t)


@pytest.mark.parametrize("ramp", [0.3, -0.3, 1.0])
def test_a_ramp_is_drift_and_its_size_is_measured(ramp):
    tr = trend(noisy(33, 0.03, 1, ramp=ramp))
    assert tr.verdict == "drift"
    # the fitted change relative to the mean is the ramp (within the noise's standard error)
    assert tr.change == pytest.approx(ramp, abs=0.04)


def test_a_small_ramp_is_not_drift_however_clear():
    tr = trend(np.linspace(1.0, 1.0 + 0.5 * DRIFT_LIMIT, 40))
    assert tr.t > 100 and tr.verdict == "steady"


def test_a_step_is_drift_and_the_halves_show_it():
    n, h = 20, 0.6
    tr = trend(np.r_[np.full(n // 2, 1.2), np.full(n // 2, 1.2 + h)])
    assert tr.verdict == "drift" and tr.halves == pytest.approx((1.2, 1.8))
    # least squares through a step of h at the middle of n points: slope 3 h n / (2 (n^2 - 1))
    slope = 3 * h * n / (2 * (n**2 - 1))
    assert tr.change == pytest.approx(slope * (n - 1) / 1.5)


def test_constant_series_is_steady_and_short_ones_too_few():
    assert trend(np.full(10, 2.0)).verdict == "steady"
    assert trend(np.linspace(1, 3, MIN_CYCLES - 1)).verdict == "too few"
    assert trend([np.nan, 1.0, 2.0]).n == 2


def synthetic_run(periods, *, t_end=None, f_peak=None, skip=2):
    """A run in memory with cutting cycles of these periods [s] (F_peak 300 N unless given)."""
    t, cycles = 0.5, []
    for i, p in enumerate(periods):
        f = 300.0 if f_peak is None else f_peak[i]
        cycles.append({"index": i, "t_start": t, "t_end": t + p, "period": p, "work": 1.0, "n_samples": 10,
                       "f_avg": 20.0, "f_peak": f, "v_avg": 0.3, "v_peak": 0.9})
        t += p
    info = {"status": "completed", "message": "simulated", "t_end": t if t_end is None else t_end,
            "metrics": {"cycles": cycles, "skip": skip}}
    return Run("synthetic", info, [])


def test_findings_warn_of_a_drifting_period_and_name_its_halves():
    f = findings(synthetic_run(np.linspace(1.0, 2.0, 20)))
    (warning,) = [w for w in f.warnings if "period" in w]
    assert "the period drifts: +" in warning and "first half" in warning
    assert f.trends[0].drifting and not f.trends[1].drifting  # F_peak stays at 300 N


def test_findings_warn_of_drifting_forces():
    f = findings(synthetic_run(np.full(20, 1.2), f_peak=np.linspace(250, 400, 20)))
    assert [w.split(":")[0] for w in f.warnings] == ["F_peak drifts"]


def test_findings_steady_run_has_no_warning():
    f = findings(synthetic_run(noisy(20, 0.01, 3, mean=1.2), f_peak=noisy(20, 0.14, 4, mean=300)))
    assert f.ok, f.warnings


def test_findings_aperiodic_and_stopped():
    f = findings(synthetic_run(np.tile([1.0, 1.6], 10)))
    assert any(w.startswith("the motion is not periodic: the period scatters by 23%") for w in f.warnings)
    f = findings(synthetic_run(np.full(10, 1.0), t_end=30.0))  # cycles end at 10.5 s
    assert any(w.startswith("the motion stopped: no cycle ended in the last 19.5 s") for w in f.warnings)


def test_findings_too_few_cycles_say_so():
    f = findings(synthetic_run([1.0, 1.1, 1.2, 1.3]))
    assert f.warnings == [f"2 cycles after the first 2: too few to judge drift (at least {MIN_CYCLES}; "
                          f"simulate longer, e.g. --duration 60s)"]


def test_sparkline_levels_bins_and_flat_span():
    assert sparkline([0, 1, 2, 3, 4, 5, 6, 7]) == summary.SPARK
    assert sparkline(np.arange(64), width=8) == summary.SPARK  # 8 bins of 8, averaged
    assert sparkline([1.0, 1.001, 0.999], min_span=0.1) == "▅▅▄"  # a 0.2% wiggle in a 10% span
    assert sparkline([1.0, math.nan, 2.0], chars=summary.SPARK_ASCII) == "_ @"


def test_metrics_json_rebuilds_the_metrics(rock_seed0):
    """format_summary of the rebuilt metrics is what simulate printed from the originals."""
    from vmdsl.runlog import RunLog
    from vmdsl.sim.metrics import cutting_metrics, format_summary

    run = Run.load(rock_seed0)
    again = cutting_metrics(RunLog.load(rock_seed0 / "timeseries.parquet"), 0, raise_mode=1)
    assert format_summary(summary.cutting_metrics_of(run), per_cycle=True) == format_summary(again, per_cycle=True)


def trend_row(out: str, label: str) -> str:
    """The line of ``label`` in the trend block of a printed summary."""
    block = out[out.index("trends over cycles"):]
    return next(line for line in block.splitlines() if line.startswith(f"  {label}  ")).rstrip()


def test_summary_of_a_cutting_run(rock_seed0):
    r = run_cli("summary", str(rock_seed0))
    assert r.returncode == 0, r.stderr
    assert "cutting metrics" in r.stdout and "trends over cycles 2.." in r.stdout
    period = trend_row(r.stdout, "period [s]")
    assert period.endswith(("steady", "drift", "too few"))
    n = json.loads((rock_seed0 / "metrics.json").read_text())["metrics"]["n_cycles"]
    r = run_cli("summary", str(rock_seed0), "--cycles")
    rows = [line for line in r.stdout.splitlines() if line[:7].strip().isdigit()]
    assert len(rows) == n  # every cycle, one line each


def test_summary_of_the_1dof_model(one_dof_run):
    r = run_cli("summary", str(one_dof_run), "--cycles")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "cycles; drift:" in out and "switch '" in out
    assert trend_row(out, "period [s]").endswith("steady")  # the limit cycle
    cycles = [line for line in out.splitlines() if line[:7].strip().isdigit()]
    times = [e["t"] for e in json.loads((one_dof_run / "events.json").read_text())
             if e.get("kind") == "switch" and e["t"] > 0]
    assert len(cycles) >= 6 and len(cycles) in (len(times) // 2 - 1, len(times) // 2, (len(times) + 1) // 2 - 1)
    assert "result at t = 40.00 s: " in out and "no faults" in out


def test_result_line_of_a_reaching_run(reach_run):
    """Final distances of each spring's two named points, read back from the time series."""
    from vmdsl.runlog import RunLog

    line = summary.result_line(Run.load(reach_run))
    log = RunLog.load(reach_run / "timeseries.parquet")
    d = np.linalg.norm(log["point/tool"][-1] - log["point/target"][-1])
    assert f"tool -> target {1000 * d:.2f} mm (pull)" in line
    assert "above -> above_target" in line and "energy: stored" in line and line.endswith("no faults")


def test_simulate_prints_every_cycle_with_the_flag(tmp_path):
    r = run_cli("simulate", str(MECHANISMS / "switching_1dof.vm"), "--duration", "30s", "--no-record",
                "--out", str(tmp_path / "run"), "--cycles")
    assert r.returncode == 0, r.stderr
    assert "trends over cycles" in r.stdout and "(transient)" in r.stdout and "result at t = 30.00 s" in r.stdout


@pytest.mark.parametrize("make, message", [
    (lambda p: p / "missing", "is not a run folder (no such folder)"),
    (lambda p: p, "holds no metrics.json"),
    (lambda p: (p / "INCOMPLETE").write_text("{}") and p, "did not finish"),
    (lambda p: (p / "metrics.json").write_text("{not json") and p, "cannot read"),
])
def test_summary_of_a_folder_that_is_no_run(tmp_path, make, message):
    r = run_cli("summary", str(make(tmp_path)))
    assert r.returncode == 1 and message in r.stderr and "hint:" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_a_60s_run_shows_its_drift_or_its_absence_by_default(tmp_path):
    """Issue 17's acceptance: no flag needed; the verdict of each trend is on its line, and a
    drifting one is also a warning."""
    r = run_cli("simulate", str(MECHANISMS / "rock_chop.vm"), "--duration", "60s", "--no-record",
                "--out", str(tmp_path / "run"), timeout=600)
    assert r.returncode in (0, 33), r.stderr
    for label in ("period [s]", "F_peak [N]", "work E_C [J]"):
        row = trend_row(r.stdout, label)
        verdict = row.split()[-1]
        assert verdict in ("steady", "drift"), row
        name = label.split(" [")[0]
        assert (verdict == "drift") == any(line.startswith("warning: ") and f"{name} drifts" in line
                                           for line in r.stdout.splitlines()), r.stdout
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())["metrics"]
    periods = [c["period"] for c in metrics["cycles"]][metrics["skip"]:]
    assert trend_row(r.stdout, "period [s]").split()[-1] == trend(periods).verdict
