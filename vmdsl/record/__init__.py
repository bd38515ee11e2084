"""Recording and replay of vmdsl runs in rerun.

- :func:`write_recording`: a RunLog (+ mechanism layout, robot profile, scene shapes,
  per-cycle metrics, Poincaré crossings) -> one ``.rrd`` file with a default blueprint;
- :func:`replay`: open a recording in the native or web viewer; :func:`screenshot`: render
  it headless to a PNG;
- :class:`LiveStream`: stream a running simulation to a viewer, cheaply, tick by tick.

``docs/recording.md`` describes entity paths, timelines and plots.
"""

from vmdsl.record.columns import RecordError, decimation_indices
from vmdsl.record.layout import (
    ELEMENT_QUANTITIES,
    ENERGY_PANELS,
    POINT_KINDS,
    ElementSpec,
    LayoutError,
    MechanismLayout,
    PointSpec,
    energy_panels,
    energy_terms,
    energy_term_unit,
    entity_path,
)
from vmdsl.record.live import LiveStream, LiveStreamError
from vmdsl.record.meshes import load_mesh, mesh_cache_dir
from vmdsl.record.recorder import write_recording
from vmdsl.record.series import event_text
from vmdsl.record.writer import RecordOptions

_REPLAY_NAMES = ("Replay", "ReplayError", "ViewerProcess", "replay", "rerun_binary", "screenshot")


def __getattr__(name: str):
    # The replay names are imported on first use, so that `python -m vmdsl.record.replay`
    # does not find its module already imported by this package. As with an eager
    # `from .replay import replay`, the name `replay` then means the function, not the module.
    if name in _REPLAY_NAMES:
        import importlib

        module = importlib.import_module("vmdsl.record.replay")
        for n in _REPLAY_NAMES:
            globals()[n] = getattr(module, n)
        return globals()[name]
    raise AttributeError(f"module 'vmdsl.record' has no attribute {name!r}")


__all__ = [
    "ELEMENT_QUANTITIES",
    "ENERGY_PANELS",
    "POINT_KINDS",
    "ElementSpec",
    "LayoutError",
    "LiveStream",
    "LiveStreamError",
    "MechanismLayout",
    "PointSpec",
    "RecordError",
    "RecordOptions",
    "Replay",
    "ReplayError",
    "ViewerProcess",
    "decimation_indices",
    "energy_panels",
    "energy_terms",
    "energy_term_unit",
    "entity_path",
    "event_text",
    "load_mesh",
    "mesh_cache_dir",
    "replay",
    "rerun_binary",
    "screenshot",
    "write_recording",
]
