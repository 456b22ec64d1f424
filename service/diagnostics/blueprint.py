"""The layout a recording opens with in the rerun viewer."""

from __future__ import annotations

from typing import TYPE_CHECKING

from service.diagnostics.schema import TIMELINE

if TYPE_CHECKING:
    import rerun.blueprint as rrb


def generate_blueprint() -> rrb.Blueprint:
    """The layout a recording opens with: the robot in 3-D above the event log, beside
    plots two by two (slider positions and speeds in tabs, following errors; forces; pose,
    conditioning and loop timing in tabs), the side panels collapsed.

    Each plot is tall enough for its legend's six sliders: five plots in a column beside
    the open side panels left room for four at 1920×1080; four rows, five at 1440×900
    (seen in the viewer).
    """
    import rerun.blueprint as rrb  # in the writer process only: the import takes a second

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="robot", origin="robot"),
                rrb.TextLogView(name="events", origin="/", contents=["events", "plans"]),
                row_shares=[3, 1],
            ),
            rrb.Grid(
                rrb.Tabs(
                    rrb.TimeSeriesView(
                        name="slider positions", origin="/", contents=["sliders/q_cmd", "sliders/q"]
                    ),
                    rrb.TimeSeriesView(
                        name="slider speeds", origin="/", contents=["sliders/qd_cmd", "sliders/qd"]
                    ),
                ),
                rrb.TimeSeriesView(name="following errors", origin="errors"),
                rrb.TimeSeriesView(name="feedforward forces", origin="forces"),
                rrb.Tabs(
                    rrb.TimeSeriesView(
                        name="platform pose",
                        origin="/",
                        contents=["platform/pose_cmd", "platform/pose_est"],
                    ),
                    rrb.TimeSeriesView(
                        name="conditioning", origin="/", contents=["platform/condition"]
                    ),
                    rrb.TimeSeriesView(name="loop timing", origin="timing"),
                ),
                grid_columns=2,
            ),
            column_shares=[2, 3],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        auto_views=False,
    )
