"""The simulation plant, built as a pipeline: scene and knife files (a description) -> the
model specification -> the MuJoCo plant; the automatic start pose and the paper's cutting
metrics. See docs/simulation.md.

    from vmdsl.sim import Plant, load_scene, model_spec
    spec = model_spec(load_scene("rock_chop", {"board.height_offset": 0.02}))
    plant = Plant(spec, seed=0)
    plant.reset()
    plant.step(tau_user)
"""

from vmdsl.sim.knife import Knife, SceneError, available_knives, load_knife
from vmdsl.sim.metrics import (
    CuttingMetrics,
    MetricsError,
    cutting_metrics,
    format_summary,
    poincare_crossings,
    section_crossings,
)
from vmdsl.sim.mjcf import build_spec
from vmdsl.sim.model import ModelSpec, model_spec, rest_surface, start_target
from vmdsl.sim.pinmodel import pinocchio_model
from vmdsl.sim.plant import BladeContact, Plant, PlantFault, PlantState
from vmdsl.sim.rolling import ContactTrack, RollingPhase, edge_contact, edge_contact_track, rolling_phases
from vmdsl.sim.scene import Scene, available_scenes, load_scene, scene_keys
from vmdsl.sim.startpose import knife_frame_model, solve_ik, start_pose

__all__ = [
    "BladeContact",
    "ContactTrack",
    "CuttingMetrics",
    "Knife",
    "MetricsError",
    "ModelSpec",
    "Plant",
    "PlantFault",
    "PlantState",
    "RollingPhase",
    "Scene",
    "SceneError",
    "available_knives",
    "available_scenes",
    "build_spec",
    "cutting_metrics",
    "edge_contact",
    "edge_contact_track",
    "format_summary",
    "knife_frame_model",
    "pinocchio_model",
    "load_knife",
    "load_scene",
    "model_spec",
    "poincare_crossings",
    "rest_surface",
    "rolling_phases",
    "scene_keys",
    "section_crossings",
    "solve_ik",
    "start_pose",
    "start_target",
]
