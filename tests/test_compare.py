"""`vmdsl compare`: two seeds and two parameter sets of the rock chop side by side; the table's
values read back (its CSV) against each run's metrics.json, the differences against them, the
set-up differences named, and the overlaid figure drawn from the runs' own numbers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_cli
from runs import assert_picture, one_dof_run, read_csv, rock_seed0, rock_seed1, rock_stiffer  # noqa: F401
from vmdsl.compare import compare, compare_figure

PERIOD = "period, mean after the transient [s]"
F_PEAK = "F_peak, mean per cycle [N]"


def metrics(run) -> dict:
    return json.loads((run / "metrics.json").read_text())["metrics"]


def cli_compare(tmp_path, *runs):
    fig, table = tmp_path / "compare.png", tmp_path / "compare.csv"
    r = run_cli("compare", *map(str, runs), "-o", str(fig), "--csv", str(table))
    assert r.returncode == 0, r.stderr
    assert_picture(fig)
    rows = read_csv_rows(table)
    return r.stdout, rows


def read_csv_rows(path):
    import csv

    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return {r[0]: [float(v) if v else None for v in r[1:]] for r in rows[1:]}


@pytest.mark.parametrize("other, differs", [("rock_seed1", "seed: 0 | 1"), ("rock_stiffer", "--set k2: ")])
def test_two_runs_side_by_side(request, tmp_path, rock_seed0, other, differs):
    b = request.getfixturevalue(other)
    out, rows = cli_compare(tmp_path, rock_seed0, b)
    assert "set-ups differ in:" in out and differs in out
    ma, mb = metrics(rock_seed0), metrics(b)
    # the values are each run's own metrics, the differences B - A and (B - A) / |A|
    for label, key in ((PERIOD, ("period", "mean")), (F_PEAK, ("f_peak", "mean")),
                       ("work E_C, mean per cycle [J]", ("work", "mean"))):
        a, bb = ma[key[0]][key[1]], mb[key[0]][key[1]]
        value_a, value_b, diff, rel = rows[label]
        assert (value_a, value_b) == pytest.approx((a, bb))
        assert diff == pytest.approx(bb - a) and rel == pytest.approx(100 * (bb - a) / abs(a))
    assert rows["f_cut [Hz]"][:2] == pytest.approx([ma["f_cut"], mb["f_cut"]])


def test_the_stiffer_set_is_named_with_its_value(rock_seed0, rock_stiffer):
    table = compare([rock_seed0, rock_stiffer])
    assert ("--set k2", ["(default)", "160 N/m"]) in table.setup
    assert not any(key == "seed" for key, _ in table.setup)


def test_the_figure_overlays_each_runs_cycles(rock_seed0, rock_stiffer):
    table = compare([rock_seed0, rock_stiffer])
    fig = compare_figure(table.runs)
    period_axis = fig.axes[0]
    assert period_axis.get_ylabel() == "period [s]"
    for line, run in zip(period_axis.lines, (rock_seed0, rock_stiffer)):
        assert line.get_ydata() == pytest.approx([c["period"] for c in metrics(run)["cycles"]])
    assert fig.axes[-1].get_xlabel() == "t [s]" and len(fig.axes[-1].lines) == 2


def test_three_runs_show_each_difference_to_the_first(rock_seed0, rock_seed1, rock_stiffer):
    table = compare([rock_seed0, rock_seed1, rock_stiffer])
    text = table.text()
    assert text.splitlines()[0].startswith("A: ") and "C: " in text
    row = next(line for line in text.splitlines() if line.startswith(PERIOD))
    a, c = metrics(rock_seed0)["period"]["mean"], metrics(rock_stiffer)["period"]["mean"]
    assert f"({100 * (c - a) / a:+.1f}%)" in row
    (_, rel_c) = table.differences(2)[[label for label, _ in table.rows].index(PERIOD)]
    assert rel_c == pytest.approx(100 * (c - a) / a)


def test_a_run_against_itself_differs_in_nothing(one_dof_run):
    table = compare([one_dof_run, one_dof_run])
    assert table.setup == [] and "set-ups: the same" in table.text()
    assert all(d in (0.0, None) for d, _ in table.differences(1))
    assert len({r.name for r in table.runs}) == 1  # the same folder


def test_compare_needs_two_runs(one_dof_run):
    r = run_cli("compare", str(one_dof_run))
    assert r.returncode == 2 and "at least two run folders" in r.stderr
    r = run_cli("compare", str(one_dof_run), "/no/such/run")
    assert r.returncode == 1 and "/no/such/run is not a run folder" in r.stderr


def test_compare_of_the_1dof_model_overlays_its_motion(one_dof_run, tmp_path):
    out, rows = cli_compare(tmp_path, one_dof_run, one_dof_run)
    assert rows["energy injected, total [J]"][2] == 0.0
    fig = compare_figure([one_dof_run, one_dof_run])
    t, z = fig.axes[-1].lines[0].get_data()
    from vmdsl.runlog import RunLog

    log = RunLog.load(one_dof_run / "timeseries.parquet")
    assert np.asarray(z) == pytest.approx(log["x_virtual"])


def test_a_robot_runs_energy_rows_are_the_split_not_the_followers_bookkeeping(rock_seed0, rock_stiffer):
    from vmdsl.runlog import RunLog

    rows = dict(compare([rock_seed0, rock_stiffer]).rows)
    assert "energy injected, total [J]" not in rows and "energy dissipated, total [J]" not in rows
    for run, column in ((0, rock_seed0), (1, rock_stiffer)):
        log = RunLog.load(column / "timeseries.parquet")
        for label, term in (("work of the virtual torques on the arm [J]", "port_work"),
                            ("dissipated by the dampers acting on the robot [J]", "acting_dissipated"),
                            ("followers' reference transition, dissipated [J]", "follower_dissipated")):
            assert rows[label][run] == pytest.approx(log[f"energy/{term}"][-1])
    # the followers book far more than what reaches the arm (docs/simulation.md, the energy ledger)
    assert rows["followers' reference transition, dissipated [J]"][0] > 20 * rows["work of the virtual torques on the arm [J]"][0]
