"""A profile's ``[dynamics] friction_width`` (docs/robots.md): the simulated FR3's dry joint
friction rises to its level over the identified Panda sigmoid's width (Gaz et al., IEEE RA-L
2019: ``2 / phi2``), measured as the friction torque against the joint velocity under a slow
torque ramp, and without it MuJoCo's default, 30-250 times narrower, is kept."""

from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np
import pytest

from conftest import ROOT
from vmdsl.robots import ProfileError, load_profile
from vmdsl.sim.mjcf import FRICTION_IMPEDANCE
from vmdsl.sim.plant import Plant
from vmdsl.sim.scene import load_scene

#: the identified Panda's sigmoid steepness per joint [s/rad] (Gaz et al. 2019, phi2)
PHI2 = np.array([5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336])


def plant_with(width) -> Plant:
    """The rock chop's plant with the FR3 profile's friction_width set to ``width`` [rad/s]
    (None: the profile as bundled), gravity off (the ramp drives one joint alone)."""
    scene = load_scene("rock_chop")
    profile = scene.profile if width is None else dataclasses.replace(
        scene.profile, friction_width=np.broadcast_to(np.asarray(width, dtype=float), (7,)).copy())
    plant = Plant(dataclasses.replace(scene, profile=profile), check_faults=False)
    plant.model.opt.gravity[:] = 0.0
    return plant


def ramp_width(plant: Plant, joint: int, duration: float = 6.0) -> float:
    """Coulomb level / slope at zero velocity [rad/s] of ``joint``'s friction torque (MuJoCo's
    friction row of the constraint solver) against its velocity, under a torque ramp from 0 to
    1.2 times the level over ``duration`` [s]; the slope is fitted below half the level."""
    model, data = plant.model, plant.data
    mujoco.mj_resetData(model, data)
    dof = int(model.joint(plant.profile.joint_names[joint]).dofadr[0])
    level = float(model.dof_frictionloss[dof])
    steps = int(round(duration / model.opt.timestep))
    v, f = np.empty(steps), np.empty(steps)
    for k in range(steps):
        data.ctrl[:] = 0.0
        data.ctrl[joint] = 1.2 * level * k / steps
        mujoco.mj_step(model, data)
        row = np.flatnonzero((data.efc_type == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF) & (data.efc_id == dof))
        v[k], f[k] = data.qvel[dof], data.efc_force[row[0]]
    assert np.abs(f).max() == pytest.approx(level, rel=1e-6)  # it does saturate at the level
    below = np.abs(f) < 0.5 * level
    return level / -np.polyfit(v[below], f[below], 1)[0]


def test_the_model_gets_the_friction_width():
    """Every friction-bearing dof gets the small impedance and a time constant of its own;
    without a width MuJoCo's defaults (0.02 s, 0.9) stay."""
    plain, wide = plant_with(None).model, plant_with(2.0 / PHI2).model
    assert np.allclose(plain.dof_solref[:, 0], 0.02) and np.allclose(plain.dof_solimp[:, 0], 0.9)
    assert np.allclose(wide.dof_solimp[:, 0:2], FRICTION_IMPEDANCE)
    assert np.all(wide.dof_solref[:, 0] > 0.02)
    assert np.allclose(wide.dof_frictionloss, plain.dof_frictionloss)  # the level is the profile's


@pytest.mark.parametrize("joint", [0, 1, 5])
def test_the_transition_is_as_wide_as_the_identified_sigmoid(joint):
    """Driven by a slow torque ramp, the friction torque rises with the velocity at the slope
    of ``F_c tanh(v phi2 / 2)`` at zero, to 2%; MuJoCo's default is 30-250 times narrower."""
    target = 2.0 / PHI2[joint]
    assert ramp_width(plant_with(2.0 / PHI2), joint) == pytest.approx(target, rel=0.02)
    assert ramp_width(plant_with(None), joint) < target / 25


def test_a_friction_width_is_checked(tmp_path):
    text = (ROOT / "robots" / "fr3.toml").read_text()
    for i, bad in enumerate(("-0.1", "[0.1, 0.2]", '"wide"')):
        path = tmp_path / f"bad{i}.toml"  # (profiles are cached by path)
        path.write_text(text.replace("[dynamics]", f"[dynamics]\nfriction_width = {bad}", 1))
        with pytest.raises(ProfileError, match=re.escape("friction_width") + ".*must be one positive number or 7"):
            load_profile(str(path))
    path = tmp_path / "good.toml"
    path.write_text(text.replace("[dynamics]", "[dynamics]\nfriction_width = 0.25", 1))
    assert np.allclose(load_profile(str(path)).friction_width, 0.25)


def test_the_fr3_profile_documents_the_identified_widths():
    """robots/fr3.toml's (commented) friction_width is the identified 2 / phi2 to its 4 digits."""
    text = (ROOT / "robots" / "fr3.toml").read_text()
    line = re.search(r"^# (friction_width = \[.*?\])", text, re.M).group(1)
    values = np.array([float(v) for v in re.findall(r"[\d.]+", line.split("=", 1)[1])])
    assert np.allclose(values, 2.0 / PHI2, atol=5e-5)
