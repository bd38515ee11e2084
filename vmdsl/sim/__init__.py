"""The simulation plant, built as a pipeline: scene and knife files (a description) -> the
model specification -> the MuJoCo plant; the automatic start pose and the paper's cutting
metrics. See docs/simulation.md.

    from vmdsl.sim import Plant, load_scene, model_spec
    spec = model_spec(load_scene("rock_chop", {"board.height_offset": 0.02}))
    plant = Plant(spec, seed=0)
    plant.reset()
    plant.step(tau_user)
"""

import importlib

# where each public name lives: a submodule is imported when one of its names is first used, so
# `from vmdsl.sim.scene import SceneError` (or a run without a robot) does not load MuJoCo
_HOME = {
    "knife": ("Knife", "SceneError", "available_knives", "load_knife"),
    "metrics": ("CuttingMetrics", "MetricsError", "cutting_metrics", "format_summary", "poincare_crossings",
                "section_crossings"),
    "mjcf": ("build_spec",),
    "model": ("ModelSpec", "model_spec", "rest_surface", "start_target"),
    "pinmodel": ("pinocchio_model",),
    "plant": ("BladeContact", "Plant", "PlantFault", "PlantState"),
    "rolling": ("ContactTrack", "RollingPhase", "edge_contact", "edge_contact_track", "rolling_phases"),
    "scene": ("Scene", "available_scenes", "load_scene", "scene_keys"),
    "startpose": ("knife_frame_model", "solve_ik", "start_pose"),
}
_MODULE_OF = {name: module for module, names in _HOME.items() for name in names}


def __getattr__(name: str):
    if name not in _MODULE_OF:
        raise AttributeError(f"module 'vmdsl.sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"vmdsl.sim.{_MODULE_OF[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_MODULE_OF))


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
