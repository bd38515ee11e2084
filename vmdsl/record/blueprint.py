"""The default rerun layout of a vmdsl recording.

Left: the 3D view (robot, scene, mechanism) over the switch/fault log. Middle: tabs of
time-series plots (element forces by category, extensions, powers, joints), the energy
terms [J] and powers [W] in one panel per unit, wrist force, mode. Right: per-cycle metrics
and the Poincaré section, which shows every crossing whatever the time cursor. The time
panel starts on ``sim_time``; switch it to ``cycle`` to plot the per-cycle metrics against
the cycle number instead of the cycle end time.

rerun-sdk 0.39-0.46 are supported; where their blueprint classes differ,
:func:`blueprint_part` passes a keyword only to the versions that take it.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Sequence

from vmdsl.record.layout import MechanismLayout, energy_panels, entity_path

VERSION_KEYWORDS = {"TimePanel": ("play_state",)}
"""Blueprint keywords some supported rerun versions lack; :func:`blueprint_part` leaves
them out there. ``TimePanel(play_state=...)``: 0.39-0.44 only (0.45 removed it)."""

ALL_TIME = ("sim_time", "cycle")
"""Timelines on which the Poincaré section shows all of its rows, whatever the cursor."""


CAMERA_OFFSET = (0.45, -0.45, 0.22)
"""Default eye position relative to the look target [m] (world axes, z up)."""


@functools.cache
def _parameters(cls) -> frozenset[str]:
    return frozenset(inspect.signature(cls.__init__).parameters)


def blueprint_part(cls, **kwargs):
    """``cls(**kwargs)`` without the keywords of :data:`VERSION_KEYWORDS` that this rerun's
    ``cls`` does not take (read once from its signature); any other keyword goes through."""
    optional = VERSION_KEYWORDS.get(cls.__name__, ())
    taken = _parameters(cls)
    return cls(**{k: v for k, v in kwargs.items() if k in taken or k not in optional})


def all_time_ranges():
    """Visible time ranges from -infinity to +infinity on each of :data:`ALL_TIME`."""
    import rerun.blueprint as rrb

    every = rrb.TimeRangeBoundary.infinite()
    return [rrb.VisibleTimeRange(timeline, start=every, end=every) for timeline in ALL_TIME]


def default_blueprint(layout: MechanismLayout, *, energy_terms: Sequence[str] = (),
                      has_cycles: bool = True, has_crossings: bool = True, has_params: bool = False,
                      look_at: tuple[float, float, float] | None = None):
    """A ``rerun.blueprint.Blueprint`` for a recording written by ``write_recording``.

    energy_terms: the run's ``energy/<term>`` names, plotted one panel per unit
    (:func:`~vmdsl.record.layout.energy_panels`); look_at: point the 3D camera looks at [m]
    (e.g. the mechanism's centroid); the eye sits at ``look_at + CAMERA_OFFSET``. None
    leaves the viewer's automatic camera. has_params: a "parameters" tab for the params that
    switch actions set (``param/<name>`` in the log, e.g. an adapted k2).
    """
    import rerun.blueprint as rrb

    eye = None
    if look_at is not None:
        target = [float(v) for v in look_at]
        eye = rrb.EyeControls3D(
            position=[t + o for t, o in zip(target, CAMERA_OFFSET)],
            look_target=target,
            eye_up=[0.0, 0.0, 1.0],
        )
    view3d = rrb.Spatial3DView(
        name="Robot and mechanism",
        origin="/",
        contents=["+ /robot/**", "+ /scene/**", "+ /mechanism/**"],
        eye_controls=eye,
    )
    events = rrb.TextLogView(name="Switches and faults", origin="/events")

    force_tabs = []
    categories: list[str] = []
    for e in layout.elements:
        if e.category not in categories:
            categories.append(e.category)
    for category in categories:
        force_tabs.append(
            rrb.TimeSeriesView(
                name=f"{category} forces [N]",
                origin=entity_path("/series/elements/force", category),
            )
        )
    if not force_tabs:
        force_tabs.append(rrb.TimeSeriesView(name="element forces [N]",
                                             origin="/series/elements/force"))
    series = rrb.Tabs(
        *force_tabs,
        rrb.TimeSeriesView(name="extension [m]", origin="/series/elements/extension"),
        rrb.TimeSeriesView(name="element energy [J]", origin="/series/elements/energy"),
        rrb.TimeSeriesView(name="element power [W]", origin="/series/elements/power"),
        rrb.TimeSeriesView(name="joints q [rad]", origin="/series/joints/q"),
        *([rrb.TimeSeriesView(name="parameters set by switches", origin="/series/params")] if has_params else []),
        name="elements",
    )
    energy = [rrb.TimeSeriesView(name=title, origin=entity)
              for entity, title, _ in energy_panels(energy_terms)]
    middle = rrb.Vertical(
        series,
        *energy,
        rrb.TimeSeriesView(name="wrist force [N]", origin="/series/wrench",
                           contents=["+ /series/wrench/force", "+ /series/wrench/force_norm",
                                     "+ /series/wrench/contact_normal", "+ /series/wrench/food_force"]),
        rrb.Vertical(
            rrb.StateTimelineView(name="mode", origin="/mode"),
            rrb.TimeSeriesView(name="mode index", origin="/series/mode"),
            row_shares=[1, 1],
        ),
        row_shares=[3] + [2] * len(energy) + [2, 2],
        name="time series",
    )
    right_parts = []
    if has_cycles:
        right_parts += [
            rrb.TimeSeriesView(name="cut force per cycle [N]", origin="/cycles",
                               contents=["+ /cycles/F_avg", "+ /cycles/F_peak"]),
            rrb.TimeSeriesView(name="work per cycle E_C [J]", origin="/cycles/work"),
            rrb.TimeSeriesView(name="period [s]", origin="/cycles/period"),
        ]
    if has_crossings:
        right_parts += [
            rrb.Spatial2DView(name="Poincaré section (q, dq)", origin="/poincare/section",
                              time_ranges=all_time_ranges()),
            rrb.TimeSeriesView(name="return step |x_k - x_k-1|", origin="/poincare/return_step"),
        ]
    right_parts.append(rrb.TextDocumentView(name="summary", origin="/summary"))
    columns = [
        rrb.Vertical(view3d, events, row_shares=[3, 1]),
        middle,
        rrb.Vertical(*right_parts, name="cycles"),
    ]
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=[6, 4, 3]),
        blueprint_part(rrb.TimePanel, timeline="sim_time", play_state="paused",
                       state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )
