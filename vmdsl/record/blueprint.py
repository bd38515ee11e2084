"""The default rerun layout of a vmdsl recording.

Left: the 3D view (robot, scene, mechanism) over the switch/fault log. Middle: tabs of
time-series plots (element forces by category, energy, wrist force, mode, extensions,
powers, joints). Right: per-cycle metrics and the Poincaré section. The time panel starts
on ``sim_time``; switch it to ``cycle`` to plot the per-cycle metrics against the cycle
number instead of the cycle end time.
"""

from __future__ import annotations

from vmdsl.record.layout import MechanismLayout, entity_path


CAMERA_OFFSET = (0.45, -0.45, 0.22)
"""Default eye position relative to the look target [m] (world axes, z up)."""


def default_blueprint(layout: MechanismLayout, *, has_cycles: bool = True,
                      has_crossings: bool = True,
                      look_at: tuple[float, float, float] | None = None):
    """A ``rerun.blueprint.Blueprint`` for a recording written by ``write_recording``.

    look_at: point the 3D camera looks at [m] (e.g. the mechanism's centroid); the eye sits
    at ``look_at + CAMERA_OFFSET``. None leaves the viewer's automatic camera.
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
        rrb.TimeSeriesView(name="stored energy [J]", origin="/series/elements/energy"),
        rrb.TimeSeriesView(name="power [W]", origin="/series/elements/power"),
        rrb.TimeSeriesView(name="joints q [rad]", origin="/series/joints/q"),
        name="elements",
    )
    middle = rrb.Vertical(
        series,
        rrb.TimeSeriesView(name="energy [J]", origin="/series/energy"),
        rrb.TimeSeriesView(name="wrist force [N]", origin="/series/wrench",
                           contents=["+ /series/wrench/force", "+ /series/wrench/force_norm"]),
        rrb.Vertical(
            rrb.StateTimelineView(name="mode", origin="/mode"),
            rrb.TimeSeriesView(name="mode index", origin="/series/mode"),
            row_shares=[1, 1],
        ),
        row_shares=[3, 2, 2, 2],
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
            rrb.Spatial2DView(name="Poincaré section (q, dq)", origin="/poincare/section"),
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
        rrb.TimePanel(timeline="sim_time", play_state="paused", state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )
