"""The simulation plant: scene and knife files, the MuJoCo plant, the automatic start pose and
the paper's cutting metrics. See docs/simulation.md.

    from vmdsl.sim import Plant, load_scene
    plant = Plant(load_scene("rock_chop", {"board.height_offset": 0.02}), seed=0)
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
from vmdsl.sim.plant import (
    BladeContact,
    Plant,
    PlantFault,
    PlantState,
    build_spec,
    pinocchio_model,
)
from vmdsl.sim.rolling import ContactTrack, RollingPhase, edge_contact, edge_contact_track, rolling_phases
from vmdsl.sim.scene import Scene, available_scenes, load_scene, scene_keys
from vmdsl.sim.startpose import knife_frame_model, solve_ik, start_pose, start_target

__all__ = [
    "BladeContact",
    "ContactTrack",
    "CuttingMetrics",
    "Knife",
    "MetricsError",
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
    "poincare_crossings",
    "rolling_phases",
    "scene_keys",
    "section_crossings",
    "solve_ik",
    "start_pose",
    "start_target",
]
