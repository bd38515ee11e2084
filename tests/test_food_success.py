"""The per-vegetable food scenes (robots/scenes/rock_chop_<vegetable>.toml) and a small version
of the success table (benchmarks/food_success.py, docs/food.md "Success table"): the carrot
with its tuned set separates its slices when the plane keepers hold the blade in its plane,
and does not with the paper's k_ori, where the blade sways along x by more than a slice."""

from __future__ import annotations

import numpy as np
import pytest

import vmdsl
from conftest import MECHANISMS
from vmdsl.food import vegetable
from vmdsl.sim import load_scene
from vmdsl.simulate import simulate

VEGETABLES = ("spring_onion", "cucumber", "courgette", "carrot", "potato")
STIFF_KEEPERS = ["k_ori=4000 N/m", "c_ori=60 N*s/m"]


@pytest.mark.parametrize("name", VEGETABLES)
def test_each_vegetable_has_a_scene_with_its_food_on_the_board(name):
    scene = load_scene(f"rock_chop_{name}")
    placed = scene.food.cutting
    item = vegetable(name)
    assert placed.item.name == name and placed.item.shape == item.shape
    assert (placed.item.length, placed.item.width, placed.item.height) == scene.food.size
    assert (item.length, item.width, item.height) == scene.food.size  # the vegetable's own size
    (cx, cy), (bx, by) = scene.food.center, scene.board.center
    assert abs(cx - bx) + item.length / 2 <= scene.board.size[0] / 2
    assert abs(cy - by) + item.width / 2 <= scene.board.size[1] / 2
    # the first slicing plane cuts the food, or (the spring onion) the food starts within the
    # first three cuts: placed on the onion, the second cut (the start's descent still settling)
    # left its +y tube's bottom wall, 0.52-0.82 mm, at every y from 0.10 to 0.20 m (docs/food.md
    # "Where the food lies"); and ten 2 mm slices fit after the start
    start = cx - item.length / 2
    lead = 0.006 if name == "spring_onion" else 0.0
    assert start - lead < scene.slice_x0 < scene.slice_x0 + lead + 0.02 < cx + item.length / 2


def test_the_hardened_carrot_is_five_times_tougher_from_33_mm_on():
    scene = load_scene("rock_chop_carrot_hard")
    state = scene.food.cutting.state()
    tough = state.R.reshape(state.grid.nx, state.grid.ny, -1).max(axis=(1, 2))  # [J/m^2] along x
    x = state.grid.x0 + (np.arange(state.grid.nx) + 0.5) * state.grid.dx
    start = scene.food.center[0] - scene.food.size[0] / 2
    assert set(tough[x - start < 0.033]) == {300.0} and set(tough[x - start >= 0.033]) == {1500.0}
    # reached after ~14 cuts: at k2 = 45 N/m (1.37 s a cycle) about t = 20 s
    assert scene.slice_x0 + 13 * 0.002 < start + 0.033 < scene.slice_x0 + 15 * 0.002


def _carrot(keepers: list[str], seconds: float) -> dict:
    scene = load_scene("rock_chop_carrot")
    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm", params="carrot", overrides=[f"x0={scene.slice_x0} m", *keepers])
    result = simulate(mech, scene, seconds, seed=0, record=False)
    assert result.ok, result.message
    return result.food


@pytest.mark.slow
def test_carrot_slices_separate_with_the_blade_held_in_its_plane():
    food = _carrot(STIFF_KEEPERS, 5.0)
    first = food["slices"][:4]
    assert len(first) == 4 and all(s["separated"] for s in first), food["slices"]
    thickness = np.array([s["thickness"] for s in first])
    assert np.abs(thickness.mean(axis=1) - 0.002).max() < 0.0006  # 2 mm slices
    assert food["accuracy"]["slices"] >= 4


@pytest.mark.slow
def test_with_the_papers_plane_keepers_no_plane_is_cut_through():
    """k_ori = 1200 N/m: the blade moves along x by ~6 mm in every cut, so each cut spreads
    over the carrot instead of going down one plane: no plane is severed, no slice measured."""
    food = _carrot([], 5.0)
    assert food["separated_slices"] == 0 and food["accuracy"]["slices"] == 0
    assert food["planes"] and not any(p["separated"] for p in food["planes"]), food["planes"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["potato", "spring_onion"])
def test_placed_where_the_blade_cuts_them_the_tuned_set_separates_nine_of_ten(name):
    """The issue's acceptance for the two vegetables whose place was measured (docs/food.md,
    "Where the food lies"): at least 9 of the first 10 slices separate with the tuned set (at
    the old places 3 and 0 of 10), each about 2 mm thick."""
    scene = load_scene(f"rock_chop_{name}")
    mech = vmdsl.compile(MECHANISMS / "rock_chop.vm", params=name,
                         overrides=[f"x0={scene.slice_x0} m", *STIFF_KEEPERS])
    result = simulate(mech, scene, 22.0, seed=0, record=False)
    assert result.ok, result.message
    first = result.food["slices"][:10]
    separated = [s for s in first if s["separated"]]
    assert len(first) == 10 and len(separated) >= 9, [s["separated"] for s in first]
    thickness = np.array([s["thickness"] for s in separated])
    assert np.abs(thickness.mean(axis=1) - 0.002).max() < 0.0006


@pytest.mark.slow
@pytest.mark.parametrize("params, target, seconds", [("slow", 5, 12.0), ("fast", 7, 6.0)])
def test_the_accuracy_courgette_under_each_sets_blade_gives_slices_of_the_target(params, target, seconds):
    """A small version of the accuracy experiment (benchmarks/food_success.py --accuracy,
    docs/food.md "Accuracy"): the courgette where the set rocks its edge onto the board, the
    first slices separated and each as thick as the plane's advance, within the crack's
    capture; at the courgette scene's own place the slow set severs nothing."""
    import sys

    sys.path.insert(0, str(MECHANISMS.parent / "benchmarks"))
    from food_success import ACCURACY_AT

    def run(at):
        scene = load_scene("rock_chop_courgette", {"food.center": list(at)})
        mech = vmdsl.compile(MECHANISMS / "rock_chop.vm", params=params,
                             overrides=[f"x0={scene.slice_x0} m", *STIFF_KEEPERS, f"thickness={target} mm"])
        result = simulate(mech, scene, seconds, seed=0, record=False)
        assert result.ok, result.message
        return result.food

    food = run(ACCURACY_AT[params])
    separated = [s for s in food["slices"] if s["separated"]]
    assert len(separated) >= 3, [s["separated"] for s in food["slices"]]
    thickness = np.array([s["thickness"] for s in separated])  # four measurements a slice [m]
    assert np.abs(thickness.mean(axis=1) - target * 1e-3).max() < 0.3e-3  # each slice's mean
    assert np.abs(thickness - target * 1e-3).max() < 1e-3  # each measurement
    assert abs(food["accuracy"]["delta"] - target * 1e-3) < 0.05e-3
    if params == "slow":
        assert run(load_scene("rock_chop_courgette").food.center)["separated_slices"] == 0


@pytest.mark.slow
def test_the_k2_law_restores_separation_in_the_hardened_carrot():
    """The paper's adaptation experiment (benchmarks/food_adapt.py, docs/food.md "Adaptation"):
    from k2 = 45 N/m the carrot stops separating once its harder part (x 5, from the 14th cut,
    about 20 s) is reached; with the law in the cut -> raise rule k2 rises at the next update,
    separation resumes within 10 s of it, and k2's trajectory is in the log."""
    import sys

    sys.path.insert(0, str(MECHANISMS.parent / "benchmarks"))
    import food_adapt

    without = food_adapt.run(False, 5.0, 34.0, 15.0)
    assert without["status"] == "completed" and without["before"] >= 12 and without["after"] <= 1
    adapted = food_adapt.run(True, 5.0, 34.0, 15.0)
    assert adapted["status"] == "completed" and adapted["before"] == without["before"]
    rise = [(t, k2) for t, k2 in adapted["k2"] if t > 20.0]
    assert rise and rise[0][1] > 60.0, adapted["k2"]  # the first update after the hardening
    assert adapted["resumed"] is not None and rise[0][0] < adapted["resumed"] < rise[0][0] + 10.0
    assert adapted["after"] >= 4, adapted
