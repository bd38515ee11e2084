"""The cutting model wired into `vmdsl simulate` (docs/food.md, "The scene's [food] table" and
"Coupling to the plant"): the scene's ``food.kind`` and ``[food.model]``, the plant stepping the
food before every physics step, the food's report in metrics.json, its separation events and
log columns, and the scene without food unchanged."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

import vmdsl
from conftest import MECHANISMS, run_cli
from vmdsl.sim import Plant, load_scene
from vmdsl.sim.model import model_spec
from vmdsl.sim.schema import SceneError
from vmdsl.simulate import simulate

ROCK_CHOP = MECHANISMS / "rock_chop.vm"
CARROT_SECONDS = 7.0  # [s]: with --params carrot and the stiff plane keepers, ~8 slices
# the blade held in its plane (docs/food.md, "Why the slices merged"): slices separate
KEEPERS = ["k_ori=4000 N/m", "c_ori=60 N*s/m"]


def _scene_file(tmp_path, food: str):
    """A copy of the carrot scene with its [food] tables replaced by the carrot's region and
    ``food``."""
    text = (load_scene("rock_chop_carrot").source).read_text()
    head, rest = text.split("[food]", 1)
    tail = rest[rest.index("[slice]"):]
    path = tmp_path / "scene.toml"
    path.write_text(head + "[food]\ncenter = [0.465, 0.21]\nsize = [0.10, 0.025, 0.025]\n" + food + "\n" + tail)
    return path


def test_the_carrot_scene_has_the_cutting_model_and_the_default_has_none():
    carrot = load_scene("rock_chop_carrot")
    placed = carrot.food.cutting
    assert placed.item.name == "carrot" and placed.item.toughness == 300.0
    # the region's size is the item's length, width and height; it lies on the board
    assert (placed.item.length, placed.item.width, placed.item.height) == carrot.food.size
    assert placed.center == carrot.food.center and placed.board_z == carrot.board.top
    assert model_spec(carrot).food.edge.shape == (80, 3)
    assert carrot.values["food.kind"] == "carrot"
    default = load_scene("rock_chop")
    assert default.food.cutting is None and model_spec(default).food is None


def test_overrides_name_the_kind_and_the_model_parameters():
    scene = load_scene("rock_chop_carrot", {"food.model.toughness": 150.0, "food.model.friction": 0.1})
    assert (scene.food.cutting.item.toughness, scene.food.cutting.item.friction) == (150.0, 0.1)
    onion = load_scene("rock_chop", {"food.kind": "spring_onion"})
    assert onion.food.cutting.item.shape == "tubes" and onion.food.cutting.item.height == 0.010


@pytest.mark.parametrize("food, expected", [
    ('kind = "carot"', "did you mean 'carrot'?"),
    ('kind = "carrot"\n[food.model]\ntoughness = -5.0', "-5"),
    ('kind = "carrot"\n[food.model]\ntoughnes = 250.0', "toughness"),
    ('[food.model]\ntoughness = 250.0', "needs food.kind"),
    ('knd = "carrot"', "did you mean 'food.kind'?"),
])
def test_a_bad_food_table_is_a_scene_error(tmp_path, food, expected):
    path = _scene_file(tmp_path, food)
    with pytest.raises(SceneError) as err:
        load_scene(path)
    assert expected in str(err.value) and str(path) in str(err.value)


def test_a_bad_food_value_exits_1_with_the_value_and_its_range(tmp_path):
    path = _scene_file(tmp_path, 'kind = "carrot"\n[food.model]\ntoughness = -5.0')
    r = run_cli("simulate", str(ROCK_CHOP), "--scene", str(path), "--duration", "0.1s",
                "--out", str(tmp_path / "run"), "--no-record")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "toughness" in r.stderr and "-5" in r.stderr and "10000" in r.stderr, r.stderr
    assert "Traceback" not in r.stdout + r.stderr


def test_the_plants_food_is_restored_with_its_state():
    """get_state/set_state (rollouts, the Poincare analysis) carry the food's cracks and books."""
    plant = Plant(load_scene("rock_chop_carrot"), seed=0)
    zero = np.zeros(plant.nq)
    for _ in range(150):  # no torque: the tool's weight drops the blade onto the carrot
        plant.step(zero)
    state = plant.get_state()
    runs = []
    for _ in range(2):
        plant.set_state(state)
        for _ in range(150):
            plant.step(zero)
        runs.append((plant.food.energy, plant.food.zc.copy(), plant.wrench.copy()))
    assert runs[0][0].total > 0.0  # the blade cut into the carrot
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    np.testing.assert_array_equal(runs[0][2], runs[1][2])


@functools.cache
def _carrot_run(food: bool):
    scene = load_scene("rock_chop_carrot")
    if not food:  # the same scene without the cutting model
        from dataclasses import replace

        scene = replace(scene, food=replace(scene.food, cutting=None))
    mech = vmdsl.compile(ROCK_CHOP, params="carrot", overrides=[f"x0={scene.slice_x0} m", *KEEPERS])
    return simulate(mech, scene, CARROT_SECONDS, seed=0, record=False)


def test_a_carrot_run_separates_a_plane_and_the_wrist_feels_it():
    cut, air = _carrot_run(True), _carrot_run(False)
    assert cut.ok and air.ok, (cut.message, air.message)
    food = cut.food
    separations = [e for e in cut.log.events if e["kind"] == "separation"]
    assert separations and separations == sorted(separations, key=lambda e: e["t"])
    # an event marks a plane the first time it is severed across the food; planes whose cracks
    # later merge (the blade moves along x inside the food) are one plane in the final report, so
    # there are at least as many events as separated planes, and each of those has its events
    separated = [p for p in food["planes"] if p["separated"]]
    assert len(separations) >= len(separated) >= 1
    assert [(e["time"], e["x"]) for e in food["events"]] == [(e["t"], e["x"]) for e in separations]
    for plane in separated:
        assert plane["time"] >= min(e["t"] for e in separations)
    # the food's force is in the log, and the wrist sensor feels it: each sample (the mean over
    # its 10 ms window) balances the board's and the food's forces on the knife (the rest:
    # the knife's inertia and weight less the tare) far better with the food's force than without
    log = cut.log
    force = log["food/force"]
    assert np.linalg.norm(force, axis=1).max() > 0.5 * 300.0 * 0.025  # half the push-cut force R * width
    contact = np.where(log["contact/found"][:, None] > 0, log["contact/force"], 0.0)
    fresh = np.flatnonzero(log["wrench_fresh"] > 0)[1:]
    window = lambda x: np.array([x[k - 9:k + 1].mean(axis=0) for k in fresh])  # noqa: E731
    wrist, board, food_f = log["wrench"][fresh, :3], window(contact), window(force)
    inside = np.linalg.norm(food_f, axis=1) > 3.0  # [N]: the blade in the carrot
    assert inside.sum() > 30

    def rms(r):
        return float(np.sqrt((np.linalg.norm(r[inside], axis=1) ** 2).mean()))

    with_food, without = rms(wrist - board - food_f), rms(wrist - board)
    assert with_food < 0.2 * without and with_food < 0.15 * np.linalg.norm(food_f[inside], axis=1).mean(), \
        (with_food, without)
    # the logged energies are the books' at the end
    fracture, friction = cut.log["food/energy"][-1]
    assert (fracture, friction) == (food["energy"]["fracture"], food["energy"]["friction"])


def _replay(scene, cmds, q0, coupling, switch_at=None, push_every=7, push=0.05):
    """The logged commands from q0 on a plant stepping the food with ``coupling`` (``"c"`` or
    ``"python"``; the other one from tick ``switch_at`` on); a hand-applied knife wrench every
    ``push_every`` ticks (``push`` [N] down: the user's wrench the food's is added to). Per tick:
    the food's ``out`` (wrench, books, time), the knife's xfrc_applied after the step (zero on
    a push's tick: cleared), the wrist sensor, the joint state; then the cracks and events."""
    plant = Plant(scene, seed=0)
    plant.reset(q0)
    plant.food_coupling = coupling
    other = {"c": "python", "python": "c"}[coupling]
    xfrc, rows = [], []
    for k, cmd in enumerate(cmds):
        if k == switch_at:
            plant.food_coupling = other
        if k % push_every == 0:
            plant.apply_knife_wrench([0.0, 0.0, -push], [0.1 * push, 0.0, 0.0])
        plant.step(cmd)
        xfrc.append(plant._knife_xfrc.copy() if k % push_every else np.zeros(6))  # cleared after a push
        rows.append(np.concatenate([plant.food.out, plant.wrench, plant.q, plant.dq]))
    food = plant.food
    return np.array(rows), np.array(xfrc), [a.copy() for a in (food.zc, food.S, food.xcut, food.tsev)], \
        food.events, plant.food_coupling


@pytest.mark.parametrize("timestep", [0.001, 0.0005])
def test_the_c_coupling_steps_as_the_python_path_to_the_bit(timestep):
    """Plant.food_coupling "c" (mj_step1, the food, xfrc_applied, mj_step2 and the sensor's
    window sum in one C call) against "python" (the same through MuJoCo's Python bindings and
    FoodState.step_rigid), on the closed-loop carrot run's commands (one and two physics steps a
    tick), and switched from one to the other half-way: every tick's food wrench, books and
    time, the knife's xfrc_applied, the wrist sensor and the joint state identical, and so the
    cracks and the separation events."""
    run = _carrot_run(True)
    log = run.log
    cmds, q0 = log["loop/tau_request"][:-1].copy(), log["q"][0].copy()
    scene = load_scene("rock_chop_carrot", {"physics.timestep": timestep})
    c = _replay(scene, cmds, q0, "c")
    py = _replay(scene, cmds, q0, "python")
    half = _replay(scene, cmds, q0, "python", switch_at=len(cmds) // 2)
    assert (c[4], py[4], half[4]) == ("c", "python", "c")
    for other in (py, half):
        np.testing.assert_array_equal(c[0], other[0])
        np.testing.assert_array_equal(c[1], other[1])
        for a, b in zip(c[2], other[2]):
            np.testing.assert_array_equal(a, b)
        assert c[3] == other[3]
    # not a trivial agreement: the knife cut and separated planes, the food's force acted on a
    # tenth of the ticks; xfrc_applied is the food's wrench alone on the ticks without a push
    force = np.linalg.norm(c[0][:, :3], axis=1)
    assert (force > 1.0).mean() > 0.05 and c[0][-1, 6] > 0.3  # [N], fracture [J]: 9%, 0.63-0.75 J
    assert len(c[3]) >= 2  # 3-4 (the pushes move the open-loop run off the closed loop's 9)
    unpushed = np.arange(len(cmds)) % 7 != 0
    np.testing.assert_array_equal(c[1][unpushed], c[0][unpushed, :6])
    if timestep == 0.001:  # without the pushes, the closed loop's run (C) again, to the bit
        alone = _replay(scene, cmds, q0, "c", push=0.0)
        np.testing.assert_array_equal(log["food/force"][1:], alone[0][:, :3])
        assert [(e.time, e.x) for e in alone[3]] == [(e["time"], e["x"]) for e in run.food["events"]]


def test_the_food_books_balance_in_a_run():
    """taken = toughness x crack area (from the height map) + friction + the store of
    initiations not completed, to rounding; the realised work (each wrench against the velocity
    the physics step integrated) is reported, not asserted tight (docs/food.md, "Passivity")."""
    e = _carrot_run(True).food["energy"]
    assert e["fracture"] == pytest.approx(e["fracture_from_map"], rel=1e-9)
    assert e["taken"] == pytest.approx(e["fracture"] + e["friction"] + e["stored"], rel=1e-12)
    assert 0.0 <= e["stored"] < 0.1 * e["taken"]
    assert 0.0 < e["realized"] < e["taken"] * 1.2


def test_metrics_json_the_summary_and_the_recording_have_the_food(tmp_path):
    out = tmp_path / "run"
    r = run_cli("simulate", str(ROCK_CHOP), "--scene", "rock_chop_carrot", "--duration", "1s",
                "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    food = metrics["food"]
    assert food["food"] == "carrot" and food["energy"]["taken"] > 0.0
    assert set(food["accuracy"]) == {"slices", "delta", "sigma2_delta", "mean_within_variance"}
    assert "food (carrot):" in r.stdout and "cut planes severed" in r.stdout
    from test_record import read_store, store_rows

    assert "/series/wrench/food_force" in store_rows(read_store(out / "recording.rrd"))


def test_the_default_scene_has_no_food_columns_or_report():
    scene = load_scene("rock_chop")
    mech = vmdsl.compile(ROCK_CHOP, overrides=[f"x0={scene.slice_x0} m"])
    result = simulate(mech, scene, 0.2, seed=0, record=False)
    assert result.food is None and "food/force" not in result.log
    assert not [e for e in result.log.events if e["kind"] == "separation"]
