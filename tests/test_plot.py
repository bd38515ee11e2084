"""`vmdsl plot` and vmdsl.plot: every figure kind written from a run folder (a picture, not a
blank), its numbers read back (from the figure and its CSV) against independent sources: the
metrics in metrics.json, the switch events' energy jumps, the time series, and the 1-DoF
model's energy balance."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_cli
from runs import assert_picture, one_dof_run, read_csv, reach_run, rock_seed0  # noqa: F401 (fixtures)
from vmdsl import plot
from vmdsl.runlog import RunLog
from vmdsl.summary import Run


def plot_cli(run, what, tmp_path, suffix=".png"):
    out, table = tmp_path / f"{what}{suffix}", tmp_path / f"{what}.csv"
    r = run_cli("plot", str(run), "--what", what, "-o", str(out), "--csv", str(table))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(out), str(table)]
    return out, read_csv(table)


def switch_times(run):
    return [e for e in json.loads((run / "events.json").read_text()) if e.get("kind") == "switch" and e["t"] > 0]


@pytest.fixture(scope="module")
def one_dof(one_dof_run):
    return Run.load(one_dof_run)


@pytest.fixture(scope="module")
def rock(rock_seed0):
    return Run.load(rock_seed0)


def test_every_kind_of_a_cutting_run_is_a_picture(rock_seed0, tmp_path):
    r = run_cli("plot", str(rock_seed0), "--what", "all", "-o", str(tmp_path))
    assert r.returncode == 0, r.stderr
    for kind in plot.KINDS:
        assert_picture(tmp_path / f"run-{kind}.png")


def test_cycles_csv_of_a_cutting_run(rock_seed0, tmp_path):
    _, table = plot_cli(rock_seed0, "cycles", tmp_path)
    cycles = json.loads((rock_seed0 / "metrics.json").read_text())["metrics"]["cycles"]
    assert table["period [s]"] == pytest.approx([c["period"] for c in cycles])
    assert table["F_peak [N]"] == pytest.approx([c["f_peak"] for c in cycles])
    assert table["work E_C [J]"] == pytest.approx([c["work"] for c in cycles])


def test_the_numbers_of_each_kind_of_a_cutting_run(rock, rock_seed0):
    cycles = json.loads((rock_seed0 / "metrics.json").read_text())["metrics"]["cycles"]
    periods = [c["period"] for c in cycles]
    fig = plot.cycles_figure(rock)
    (f_peak,) = [ln for ln in fig.axes[1].lines if ln.get_label() == "F_peak"]
    assert f_peak.get_ydata() == pytest.approx([c["f_peak"] for c in cycles])
    m = plot.data(rock, "return-map").columns
    assert m["period k [s]"] == pytest.approx(periods[:-1]) and m["period k+1 [s]"] == pytest.approx(periods[1:])
    log = RunLog.load(rock_seed0 / "timeseries.parquet")
    ph = plot.data(rock, "phase").columns
    assert ph["wrist height z [m]"] == pytest.approx(log["wrist_pos"][:, 2])
    assert ph["wrist vertical speed dz/dt [m/s]"] == pytest.approx(log["wrist_vel"][:, 2])
    energy = plot.data(rock, "energy").columns
    assert len(energy["cycle"]) == len(cycles)
    # what the switches inject per cycle, from the run log's running total: a cycle owns the
    # switch at its first row and not the next cycle's, so read the total one row before each bound
    t, total = log["t"], log["energy/injected"]
    dt = t[1] - t[0]
    bounds = np.array([c["t_start"] for c in cycles] + [cycles[-1]["t_end"]]) - dt
    assert energy["injected by the switches [J]"] == pytest.approx(np.diff(np.interp(bounds, t, total)))


def test_cycles_figure_of_the_1dof_model(one_dof, one_dof_run, tmp_path):
    fig = plot.cycles_figure(one_dof)
    plot.save(fig, tmp_path / "cycles.png")
    assert_picture(tmp_path / "cycles.png")
    table = read_csv(plot.data(one_dof, "cycles").write_csv(tmp_path / "cycles.csv"))
    line = next(ln for ln in fig.axes[0].lines if ln.get_label() == "period")
    # the periods are the intervals between firings of one switch rule, from events.json
    events = switch_times(one_dof_run)
    rule = max({e["rule"] for e in events}, key=lambda r: sum(e["rule"] == r for e in events))
    times = [e["t"] for e in events if e["rule"] == rule]
    assert line.get_ydata() == pytest.approx(np.diff(times))
    assert table["period [s]"] == pytest.approx(np.diff(times))


def test_phase_portrait_and_its_switching_lines(one_dof, one_dof_run, tmp_path):
    plot.save(plot.phase_figure(one_dof), tmp_path / "phase.png")
    assert_picture(tmp_path / "phase.png")
    table = plot.data(one_dof, "phase").columns
    log = RunLog.load(one_dof_run / "timeseries.parquet")
    assert table["z [m]"] == pytest.approx(log["x_virtual"].tolist())
    assert table["dz/dt [m/s]"] == pytest.approx(log["v_virtual"].tolist())
    run = one_dof
    lines = {(sl.rule, sl.sign): sl.x for sl in plot.switch_lines(run, plot.phase_of(run))}
    # switching_1dof.vm: high -> low when rising through z2 = 0.8 m, low -> high when falling through z1 = -0.8 m
    assert lines.keys() == {("high -> low", 1), ("low -> high", -1)}
    assert lines["high -> low", 1] == pytest.approx(0.8, abs=0.005)
    assert lines["low -> high", -1] == pytest.approx(-0.8, abs=0.005)
    fig = plot.phase_figure(run)
    drawn = [ln for ln in fig.axes[0].lines if ln.get_label().startswith("switch ")]
    assert sorted(ln.get_xdata()[0] for ln in drawn) == pytest.approx(sorted(lines.values()))


def test_energy_per_cycle_balances_and_matches_the_events(one_dof, one_dof_run, tmp_path):
    plot.save(plot.energy_figure(one_dof), tmp_path / "energy.png")
    assert_picture(tmp_path / "energy.png")
    table = plot.data(one_dof, "energy").columns
    injected = np.array(table["injected by the switches [J]"])
    # the 1-DoF model: what the switches inject is dissipated or held, nothing else
    residual = np.array(table["balance residual [J]"])
    assert np.all(np.abs(residual) < 0.02 * injected), residual / injected
    # each cycle's injected energy is the sum of the switch events' energy jumps within it
    events = switch_times(one_dof_run)
    start = np.array(table["start [s]"])
    ends = np.r_[start[1:], start[-1] + (start[-1] - start[-2])]
    jumps = [sum(e["energy_jump"] for e in events if a < e["t"] <= b) for a, b in zip(start, ends)]
    assert injected[:-1] == pytest.approx(jumps[:-1], rel=1e-3)


def test_energy_ledger_when_metrics_json_has_one(one_dof_run):
    """A cutting run's metrics.json with the energy ledger (issue 10): its numbers, as they are."""
    run = Run.load(one_dof_run)  # its own copy: the info is replaced below
    ledger = [{"index": i, "t_start": 1.0 * i, "t_end": 1.0 * i + 1, "injected": 10.0 + i, "dissipated_robot": 6.0,
               "dissipated_follower": 3.0, "port_work": 0.5 + i, "residual": 0.5 - i, "board_work": -0.2}
              for i in range(4)]
    run.info = dict(run.info, metrics={"energy": ledger})
    data = plot.energy_data(run)
    assert data.columns["injected by the switches [J]"] == pytest.approx([10, 11, 12, 13])
    assert data.columns["balance residual [J]"] == pytest.approx([0.5, -0.5, -1.5, -2.5])
    assert "the energy ledger" in data.title
    fig = plot.energy_figure(run)
    heights = [p.get_height() for p in fig.axes[0].containers[0]]
    assert heights == pytest.approx([10, 11, 12, 13])


def test_return_map_of_the_1dof_model_sits_on_the_diagonal(one_dof, tmp_path):
    fig = plot.return_map_figure(one_dof)
    plot.save(fig, tmp_path / "map.png")
    assert_picture(tmp_path / "map.png")
    table = plot.data(one_dof, "return-map").columns
    a, b = np.array(table["period k [s]"]), np.array(table["period k+1 [s]"])
    assert abs(b[-1] - a[-1]) < 1e-3 * a[-1]  # the limit cycle: a fixed point of the map
    points = fig.axes[0].collections[0].get_offsets()
    assert np.asarray(points) == pytest.approx(np.c_[a, b])
    assert len(fig.axes) >= 2  # the Poincare section's map beside it


def test_svg(one_dof_run, tmp_path):
    r = run_cli("plot", str(one_dof_run), "--what", "phase", "-o", str(tmp_path / "phase.svg"))
    assert r.returncode == 0, r.stderr
    assert "<svg" in (tmp_path / "phase.svg").read_text()[:2000]


@pytest.mark.parametrize("args, code, message", [
    (["--what", "cycle"], 2, "did you mean 'cycles'?"),
    (["-o", "figure.txt"], 2, "end the name with one of .png, .svg, .pdf"),
    (["--what", "all", "-o", "x.png"], 2, "-o takes a folder"),
])
def test_plot_usage_errors(one_dof_run, tmp_path, args, code, message):
    r = run_cli("plot", str(one_dof_run), *args, cwd=tmp_path)
    assert r.returncode == code and message in r.stderr and "Traceback" not in r.stderr


def test_a_run_without_cycles_says_what_it_lacks(reach_run, tmp_path):
    r = run_cli("plot", str(reach_run), "--what", "return-map", cwd=tmp_path)
    assert r.returncode == 1
    assert "has 0 complete cycles; this figure needs at least 3" in r.stderr and "hint:" in r.stderr
    r = run_cli("plot", str(reach_run), "--what", "phase", "-o", str(tmp_path / "p.png"))
    assert r.returncode == 0, r.stderr  # a robot run: the wrist's vertical motion
    assert_picture(tmp_path / "p.png")


def test_the_cli_names_every_kind():
    from vmdsl.cli import PLOT_KINDS

    assert PLOT_KINDS.split("|") == list(plot.KINDS) + ["all"]
