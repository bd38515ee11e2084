"""Recording and replay of vmdsl runs in rerun.

- :func:`write_recording`: a RunLog (+ mechanism layout, robot profile, scene shapes,
  per-cycle metrics, Poincaré crossings) -> one ``.rrd`` file with a default blueprint;
- :func:`replay`: open a recording in the native or web viewer; :func:`screenshot`: render
  it headless to a PNG;
- :class:`LiveStream`: stream a running simulation to a viewer, cheaply, tick by tick.

``docs/recording.md`` describes entity paths, timelines and plots.
"""

from vmdsl.record.layout import (
    ELEMENT_QUANTITIES,
    POINT_KINDS,
    Crossings,
    ElementSpec,
    LayoutError,
    MechanismLayout,
    PointSpec,
    entity_path,
)
from vmdsl.record.live import LiveStream
from vmdsl.record.recorder import (
    RecordError,
    RecordOptions,
    cut_frequency,
    decimation_indices,
    event_text,
    load_mesh,
    mesh_cache_dir,
    poincare_crossings,
    write_recording,
)
from vmdsl.record.replay import Replay, ReplayError, ViewerProcess, replay, rerun_binary, screenshot

__all__ = [
    "ELEMENT_QUANTITIES",
    "POINT_KINDS",
    "Crossings",
    "ElementSpec",
    "LayoutError",
    "LiveStream",
    "MechanismLayout",
    "PointSpec",
    "RecordError",
    "RecordOptions",
    "Replay",
    "ReplayError",
    "ViewerProcess",
    "cut_frequency",
    "decimation_indices",
    "entity_path",
    "event_text",
    "load_mesh",
    "mesh_cache_dir",
    "poincare_crossings",
    "replay",
    "rerun_binary",
    "screenshot",
    "write_recording",
]
