"""The default dashboard layout embedded in every recording, one small function per part.

Layout (robots top to bottom on the left, shared panels on the right)::

    +--------------------------------------------+--------------------------+
    | robot_0: V(s) | insignificance | eliminated | map & paths | run       |
    | robot_1: ...                               +--------------------------+
    | robot_2: ...                               | steps | return | elim.  |
    +--------------------------------------------+--------------------------+

Each robot view draws its image over the map's pixel grid and overlays that robot's position.
The blueprint only refers to the entity paths documented in ``docs/dashboard.md``.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

#: The per-robot curves of the time-series panel, in tab order.
PLOTTED_METRICS = (
    ("steps", "steps per episode"),
    ("return", "return"),
    ("eliminated", "eliminated states"),
)


def robot_image_view(robot: str, layer: str, title: str) -> rrb.Spatial2DView:
    """One of a robot's images (``robots/<robot>/<layer>``) with its position on top."""
    return rrb.Spatial2DView(
        origin="/",
        contents=[f"/robots/{robot}/{layer}", f"/world/robots/{robot}/**"],
        name=f"{robot}: {title}",
    )


def robot_row(robot: str) -> rrb.Horizontal:
    """Value map, insignificance counters and eliminated mask of one robot, side by side."""
    return rrb.Horizontal(
        robot_image_view(robot, "value", "V(s)"),
        robot_image_view(robot, "insignificance", "insignificance"),
        robot_image_view(robot, "eliminated", "eliminated"),
    )


def metric_view(metric: str, title: str, robots: Sequence[str]) -> rrb.TimeSeriesView:
    """One metric of every robot over the episodes."""
    return rrb.TimeSeriesView(
        origin="/metrics",
        contents=[f"/metrics/{robot}/{metric}" for robot in robots],
        name=title,
    )


def metrics_panel(robots: Sequence[str]) -> rrb.Tabs:
    """Steps, return and eliminated-state count per robot, plus the shared schedules."""
    schedules = rrb.TimeSeriesView(
        origin="/metrics",
        contents=["/metrics/threshold", "/metrics/epsilon"],
        name="threshold & epsilon",
    )
    return rrb.Tabs(*(metric_view(m, t, robots) for m, t in PLOTTED_METRICS), schedules)


def map_panel() -> rrb.Tabs:
    """The map with every robot's position and episode path, next to the run's description."""
    return rrb.Tabs(
        rrb.Spatial2DView(origin="/world", contents=["/world/**"], name="map & paths"),
        rrb.TextDocumentView(origin="/world/map", contents=["/world/map"], name="run"),
    )


def dashboard_blueprint(robots: Sequence[str]) -> rrb.Blueprint:
    """The whole dashboard; the time panel follows the ``episode`` timeline."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*(robot_row(robot) for robot in robots)),
            rrb.Vertical(map_panel(), metrics_panel(robots)),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="episode", state="collapsed", play_state="following"),
    )
