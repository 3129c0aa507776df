"""The layouts embedded in ose-marl recordings, one small function per part.

A run (:func:`run_blueprint`), robots top to bottom on the left, shared panels on the right::

    +--------------------------------------------+--------------------------+
    | robot_0: V(s) | insignificance | eliminated | map & paths | run       |
    | robot_1: ...                               +--------------------------+
    | robot_2: ...                               | steps | return | ...     |
    +--------------------------------------------+--------------------------+

Without elimination a robot's row is its V(s) alone (the other two would stay empty). A run that
keeps the best walk (path-bound elimination, ``protect_best_walk``) has one more curve, L per robot,
in the tab after the steps.

A run with more than :data:`MANY_ROBOTS` robots (:func:`scale_blueprint`) has no room for a row per
robot: the left side becomes tabs, a tab bar that selects the robot::

    +--------------------------------------------+--------------------------+
    | [all robots] [robot_0] [robot_1] ...        | map & paths | run       |
    | mean V(s)             | eliminated by how   +--------------------------+
    | over robots           | many robots (0..N)  | steps: mean, min, max | |
    +--------------------------------------------+--------------------------+

where a robot's tab holds its row above its own curves. A comparison
(:func:`comparison_blueprint`) puts one column of V(s) and masks per run side by side above the
overlaid learning curves; an experiment (:func:`experiment_blueprint`) has one tab with every
configuration's curves, then one tab per configuration with elimination (its heatmaps, its curve
with the interval band, its success rate and its summary).

While a run streams in, the time panel follows the newest episode; a finished recording replays
its episodes in about a second and then pauses on the last one. The time panel blueprint has no
cursor position and, since rerun 0.46, no play state: the viewer plays what it opens, so looping
off and a frame rate of about the episode count make the replay end, paused, on the last episode.
Only the entity paths of :mod:`ose_marl.viz.paths` appear here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import rerun.blueprint as rrb

from ose_marl.viz import paths

#: The per-robot curves of a run's time-series panel: metric, title, where the legend sits (the
#: corner the curve leaves empty: steps fall, returns rise, eliminated states start at 0).
PLOTTED_METRICS = (
    ("steps", "steps per episode", "RightTop"),
    ("return", "return", "RightBottom"),
    ("eliminated", "eliminated states", "LeftTop"),
)
#: The title of the plot of L, the best walk's length, in runs that keep the best walk (its legend
#: top right: L only falls).
BEST_LENGTH_TITLE = "best walk length L"
#: The aggregate curves of a run at scale (``aggregate/metrics/<metric>``), as above.
SPREAD_PLOTS = (
    ("steps", "steps per episode: mean, min, max over robots", "RightTop"),
    ("return", "return: mean, min, max over robots", "RightBottom"),
    ("eliminated", "eliminated states: mean, min, max over robots", "LeftTop"),
)
#: The overlaid curves of a comparison: metric, title, legend corner.
COMPARED_PLOTS = (
    ("steps", "steps per episode (mean over robots)", "RightTop"),
    ("return", "return (mean over robots)", "RightBottom"),
    ("eliminated", "eliminated states (mean over robots)", "LeftTop"),
    ("reached_goal", "robots at the goal (fraction)", "RightBottom"),
)
#: Room right of a map (in cells) for its colour scale: a gap, the ramp, the tick labels.
SCALE_GAP, SCALE_WIDTH, SCALE_LABELS = 0.3, 0.5, 2.0
SCALE_ROOM = SCALE_GAP + SCALE_WIDTH + SCALE_LABELS
#: Space (in cells) between an experiment's heatmaps, room for their titles.
PANEL_GAP = 1.5
#: Replaying a finished recording takes about a second at this many episodes per second.
MIN_REPLAY_FPS = 10.0

#: A run with more robots than this gets the layout at scale (:func:`scale_blueprint`): at the
#: paper's 3 robots a row of maps per robot reads well; five rows of three maps in the left 60% of
#: a 1440 x 900 window leave each map about 130 pixels, too small for a 10 x 10 map's labels.
MANY_ROBOTS = 4
#: A map of more cells than this (20 x 20) is *large*: its paths and robots are drawn at a size on
#: the screen (a fraction of a cell is under a pixel there), and ``inspect`` summarises its runs.
LARGE_MAP_CELLS = 400

#: Headroom of a finished recording's plots around its data, as a fraction of the data's span.
PLOT_MARGIN = 0.05

Range = tuple[float, float]


def scale_unit(shape: tuple[int, int]) -> float:
    """How many cells one unit of a colour scale's sizes spans beside an ``(H, W)`` map: 1 up to
    10 rows, then H / 10, so that the scale keeps its share of the view on a large map."""
    return max(1.0, shape[0] / 10)


def at_scale(robots: int) -> bool:
    """Whether a run of ``robots`` robots gets the layout at scale (and its aggregates)."""
    return robots > MANY_ROBOTS


def padded(low: float, high: float) -> Range:
    """``[low, high]`` widened by :data:`PLOT_MARGIN` of its span on both sides (1 if flat)."""
    margin = (high - low) * PLOT_MARGIN or 1.0
    return low - margin, high + margin


def time_panel(episodes: int | None) -> rrb.TimePanel:
    """Follow the newest data (``episodes=None``, a live run), or replay and pause on the last."""
    if episodes is None:
        return rrb.TimePanel(timeline=paths.TIMELINE_EPISODE, state="collapsed")
    return rrb.TimePanel(
        timeline=paths.TIMELINE_EPISODE,
        state="collapsed",
        loop_mode="off",
        fps=max(float(episodes), MIN_REPLAY_FPS),
    )


def dashboard(layout: rrb.Container, episodes: int | None) -> rrb.Blueprint:
    """``layout`` as a recording's whole window: the side panels folded away, and the time panel
    of :func:`time_panel`."""
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        time_panel(episodes),
    )


def map_bounds(shape: tuple[int, int], *, scale: bool) -> rrb.VisualBounds2D:
    """The map's pixel grid, plus room on its right for a colour scale."""
    height, width = shape
    return rrb.VisualBounds2D(
        x_range=[0.0, width + (SCALE_ROOM * scale_unit(shape) if scale else 0.0)],
        y_range=[0.0, float(height)],
    )


def plot(
    contents: Sequence[str], name: str, corner: str, value_range: Range | None = None
) -> rrb.TimeSeriesView:
    """A time series of ``contents`` (absolute entity paths) with its legend in ``corner``."""
    return rrb.TimeSeriesView(
        origin="/",
        contents=list(contents),
        name=name,
        axis_y=rrb.ScalarAxis(range=value_range) if value_range is not None else None,
        plot_legend=rrb.PlotLegend(corner=corner),
    )


def robot_image_view(
    robot: str,
    layer: str,
    title: str,
    shape: tuple[int, int],
    root: str = "",
    label: str = "",
    *,
    overlay: bool = False,
) -> rrb.Spatial2DView:
    """One of a robot's images, its labels and colour scale, with the robot's position on top;
    with ``overlay`` (a run at scale) the map's obstacles and goal over V(s) and iota(s)."""
    scaled = layer != paths.MASK
    contents = [
        paths.query(paths.image_entity(robot, layer, root), recursive=True),
        paths.query(paths.robot_entity(robot, root), recursive=True),
    ]
    if scaled:
        contents.append(paths.query(paths.scale_entity(layer, root), recursive=True))
        if overlay:
            contents.append(paths.query(paths.overlay_entity(paths.MEAN_VALUE, root)))
    return rrb.Spatial2DView(
        origin="/",
        contents=contents,
        name=f"{label + ': ' if label else ''}{robot}: {title}",
        visual_bounds=map_bounds(shape, scale=scaled),
    )


def robot_row(
    robot: str,
    shape: tuple[int, int],
    *,
    elimination: bool,
    root: str = "",
    label: str = "",
    overlay: bool = False,
) -> rrb.Horizontal:
    """V(s), and with elimination the insignificance counters and the eliminated mask."""
    layers = [(paths.VALUE, "V(s)")]
    if elimination:
        layers += [(paths.INSIGNIFICANCE, "insignificance"), (paths.MASK, "eliminated")]
    return rrb.Horizontal(
        *(
            robot_image_view(robot, layer, title, shape, root, label, overlay=overlay)
            for layer, title in layers
        )
    )


def best_length_plot(robots: Sequence[str]) -> rrb.TimeSeriesView:
    """L of each of ``robots``, logged when it drops (runs that keep the best walk)."""
    contents = [paths.query(paths.metric_entity(robot, paths.BEST_LENGTH)) for robot in robots]
    return plot(contents, BEST_LENGTH_TITLE, "RightTop")


def robot_curves(
    robots: Sequence[str],
    *,
    elimination: bool,
    walks: bool = False,
    ranges: dict[str, Range] | None = None,
) -> list[rrb.TimeSeriesView]:
    """The per-robot curves of :data:`PLOTTED_METRICS` (eliminated states only with elimination),
    with ``walks`` L after the steps."""
    ranges = ranges or {}
    views = [
        plot(
            [paths.query(paths.metric_entity(robot, metric)) for robot in robots],
            title,
            corner,
            ranges.get(metric),
        )
        for metric, title, corner in PLOTTED_METRICS
        if elimination or metric != "eliminated"
    ]
    if walks:
        views.insert(1, best_length_plot(robots))
    return views


def metrics_panel(
    robots: Sequence[str],
    *,
    elimination: bool,
    walks: bool = False,
    ranges: dict[str, Range] | None = None,
) -> rrb.Tabs:
    """Per-robot curves (with ``walks`` L), then the threshold I(k) and epsilon, each on its own
    axis."""
    views = robot_curves(robots, elimination=elimination, walks=walks, ranges=ranges)
    return rrb.Tabs(*views, *shared_plots(elimination=elimination))


def map_panel() -> rrb.Tabs:
    """The map with every robot's position and episode path, next to the run's description."""
    return rrb.Tabs(
        rrb.Spatial2DView(
            origin="/world", contents=[paths.query("world", recursive=True)], name="map & paths"
        ),
        rrb.TextDocumentView(
            origin=paths.query(paths.MAP), contents=[paths.query(paths.MAP)], name="run"
        ),
    )


def shared_plots(*, elimination: bool) -> list[rrb.TimeSeriesView]:
    """The threshold I(k) (with elimination) and epsilon, each on its own axis."""
    views = []
    if elimination:
        threshold = paths.query(paths.metric_entity(None, "threshold"))
        views.append(plot([threshold], "threshold I(k)", "RightTop"))
    views.append(plot([paths.query(paths.metric_entity(None, "epsilon"))], "epsilon", "RightTop"))
    return views


def aggregate_view(image: str, title: str, shape: tuple[int, int]) -> rrb.Spatial2DView:
    """An aggregate over the robots with the map's obstacles and goal on top, and its scale."""
    scale = paths.VALUE if image == paths.MEAN_VALUE else image
    return rrb.Spatial2DView(
        origin="/",
        contents=[
            paths.query(paths.aggregate_entity(image), recursive=True),
            paths.query(paths.scale_entity(scale), recursive=True),
        ],
        name=f"all robots: {title}",
        visual_bounds=map_bounds(shape, scale=True),
    )


def all_robots_tab(shape: tuple[int, int], *, elimination: bool) -> rrb.Horizontal:
    """Mean V(s) over the robots and, with elimination, how many robots eliminated each cell."""
    views = [aggregate_view(paths.MEAN_VALUE, "mean V(s)", shape)]
    if elimination:
        views.append(aggregate_view(paths.ELIMINATED_BY, "eliminated by how many robots", shape))
    return rrb.Horizontal(*views, name="all robots")


def robot_tab(
    robot: str,
    shape: tuple[int, int],
    *,
    elimination: bool,
    walks: bool = False,
    ranges: dict[str, Range] | None = None,
) -> rrb.Vertical:
    """One robot's row of maps (the map's obstacles drawn over V(s) and iota(s): a large map's
    walls are unreadable from the values alone) above its own curves (with ``walks`` L)."""
    curves = robot_curves([robot], elimination=elimination, walks=walks, ranges=ranges)
    return rrb.Vertical(
        robot_row(robot, shape, elimination=elimination, overlay=True),
        rrb.Horizontal(*curves),
        row_shares=[3, 2],
        name=robot,
    )


def spread_panel(*, elimination: bool, ranges: dict[str, Range] | None = None) -> rrb.Tabs:
    """The mean, min and max over robots of each curve, robots at the goal, I(k) and epsilon."""
    ranges = ranges or {}
    views = [
        plot(
            [paths.query(paths.aggregate_metric_entity(metric))],
            title,
            corner,
            ranges.get(metric),
        )
        for metric, title, corner in SPREAD_PLOTS
        if elimination or metric != "eliminated"
    ]
    goal = paths.query(paths.aggregate_metric_entity(paths.GOAL_FRACTION))
    views.append(plot([goal], "robots at the goal (fraction)", "RightBottom", (-0.05, 1.05)))
    return rrb.Tabs(*views, *shared_plots(elimination=elimination))


def scale_blueprint(
    robots: Sequence[str],
    shape: tuple[int, int],
    *,
    elimination: bool,
    walks: bool = False,
    episodes: int | None = None,
    ranges: dict[str, Range] | None = None,
) -> rrb.Blueprint:
    """The dashboard of a run with many robots: the aggregates, then a tab per robot, on the
    left; the map and the aggregate curves on the right. Arguments as :func:`run_blueprint`."""
    tabs = [all_robots_tab(shape, elimination=elimination)]
    tabs += [
        robot_tab(robot, shape, elimination=elimination, walks=walks, ranges=ranges)
        for robot in robots
    ]
    return dashboard(
        rrb.Horizontal(
            rrb.Tabs(*tabs, active_tab=0),
            rrb.Vertical(map_panel(), spread_panel(elimination=elimination, ranges=ranges)),
            column_shares=[3, 2],
        ),
        episodes,
    )


def run_blueprint(
    robots: Sequence[str],
    shape: tuple[int, int],
    *,
    elimination: bool,
    walks: bool = False,
    episodes: int | None = None,
    ranges: dict[str, Range] | None = None,
) -> rrb.Blueprint:
    """The dashboard of one run: live (``episodes=None``) or finished after ``episodes``; with
    more than :data:`MANY_ROBOTS` robots, :func:`scale_blueprint`'s. ``walks``: the run keeps
    each robot's best walk, and a plot shows L.

    ``ranges`` fixes a plot's y range (metric -> (low, high)), e.g. from the finished run's data.
    """
    if at_scale(len(robots)):
        return scale_blueprint(
            robots, shape, elimination=elimination, walks=walks, episodes=episodes, ranges=ranges
        )
    rows = [robot_row(robot, shape, elimination=elimination) for robot in robots]
    metrics = metrics_panel(robots, elimination=elimination, walks=walks, ranges=ranges)
    return dashboard(
        rrb.Horizontal(
            rrb.Vertical(*rows),
            rrb.Vertical(map_panel(), metrics),
            column_shares=[3, 2] if elimination else [1, 2],
        ),
        episodes,
    )


@dataclass(frozen=True)
class ComparedRun:
    """What the comparison layout needs to know of one compared run."""

    label: str
    robots: tuple[str, ...]
    shape: tuple[int, int]
    elimination: bool


def run_column(run: ComparedRun) -> rrb.Vertical:
    """One compared run: per robot its V(s) and (with elimination) its eliminated mask."""
    root = paths.run_root(run.label)
    rows = []
    for robot in run.robots:
        views = [robot_image_view(robot, paths.VALUE, "V(s)", run.shape, root, run.label)]
        if run.elimination:
            views.append(
                robot_image_view(robot, paths.MASK, "eliminated", run.shape, root, run.label)
            )
        rows.append(rrb.Horizontal(*views))
    return rrb.Vertical(*rows, name=run.label)


def comparison_blueprint(
    runs: Sequence[ComparedRun], episodes: int, ranges: dict[str, Range] | None = None
) -> rrb.Blueprint:
    """Compared runs side by side above their overlaid curves (run names in the legends)."""
    ranges = ranges or {}
    labels = [run.label for run in runs]
    curves = [
        plot(
            [paths.query(paths.comparison_entity(metric, label)) for label in labels],
            title,
            corner,
            ranges.get(metric),
        )
        for metric, title, corner in COMPARED_PLOTS
    ]
    # A run without elimination shows one image per robot, a run with it two.
    shares = [2.0 if run.elimination else 1.0 for run in runs]
    return dashboard(
        rrb.Vertical(
            rrb.Horizontal(*(run_column(run) for run in runs), column_shares=shares),
            rrb.Horizontal(*curves),
            row_shares=[5, 2],
        ),
        episodes,
    )


@dataclass(frozen=True)
class ExperimentConfig:
    """What the experiment layout needs to know of one configuration."""

    label: str
    slug: str
    algorithm: str
    elimination: bool
    runs: int
    failed: int
    reasons: tuple[str, ...] = ()
    """Its reason layers (``paths.RULE_REASON_LAYERS``): heatmap columns after the three."""

    @property
    def columns(self) -> int:
        """Heatmap columns: all, failed, successful runs, then one per reason layer."""
        return len(paths.FREQUENCY_LAYERS) + len(self.reasons)


def panel_origin(row: int, column: int, shape: tuple[int, int]) -> tuple[float, float]:
    """Where the heatmap of robot ``row`` over the runs of layer ``column`` starts."""
    height, width = shape
    return column * (width + PANEL_GAP), row * (height + PANEL_GAP) + PANEL_GAP


def heatmaps_shape(
    robots: int, shape: tuple[int, int], columns: int = len(paths.FREQUENCY_LAYERS)
) -> tuple[float, float]:
    """Height and width of a configuration's grid of heatmaps, titles included."""
    height, width = shape
    return robots * (height + PANEL_GAP), columns * width + (columns - 1) * PANEL_GAP


def heatmap_view(
    config: ExperimentConfig, robots: int, shape: tuple[int, int]
) -> rrb.Spatial2DView:
    """One view with a configuration's heatmaps: a row per robot, a column per runs layer (all,
    failed, successful, then its reason layers: filled by dead-end filling, eliminated by OSE),
    the map's obstacles and goal on top, and the colour scale.

    One view, not one per heatmap: a blueprint of a hundred views stalls the web viewer.
    """
    height, width = heatmaps_shape(robots, shape, config.columns)
    scale = paths.config_scale_entity(config.slug) if config.reasons else None
    return rrb.Spatial2DView(
        origin="/",
        contents=[
            paths.query(paths.heatmaps_entity(config.slug), recursive=True),
            paths.query(paths.titles_entity(config.slug)),
            paths.query(scale or paths.scale_entity("frequency"), recursive=True),
        ],
        name=f"{config.label}: where it eliminated by episode k",
        visual_bounds=rrb.VisualBounds2D(
            x_range=[0.0, width + SCALE_ROOM * scale_unit(shape)], y_range=[0.0, height]
        ),
    )


def config_tab(
    config: ExperimentConfig, robots: Sequence[str], shape: tuple[int, int]
) -> rrb.Horizontal:
    """Where one configuration eliminates, in all, failed and successful runs, and how it learns."""
    curves = rrb.Vertical(
        plot(
            [
                paths.query(paths.learning_curve_entity(config.slug)),
                paths.query(paths.interval_entity(config.slug)),
            ],
            "steps per episode: mean over runs, 90% interval",
            "RightTop",
        ),
        rrb.TextDocumentView(
            origin="/",
            contents=[paths.query(paths.summary_entity(config.slug))],
            name="failed vs successful runs",
        ),
    )
    return rrb.Horizontal(
        heatmap_view(config, len(robots), shape), curves, column_shares=[3, 2], name=config.label
    )


def overview_tab(configs: Sequence[ExperimentConfig]) -> rrb.Vertical:
    """Every configuration's mean learning curve and success rate, one plot per algorithm."""
    algorithms = list(dict.fromkeys(config.algorithm for config in configs))
    curves, success = [], []
    for algorithm in algorithms:
        group = [config for config in configs if config.algorithm == algorithm]
        curves.append(
            plot(
                [paths.query(paths.learning_curve_entity(c.slug)) for c in group],
                f"{algorithm}: steps per episode (mean over runs)",
                "RightTop",
            )
        )
        success.append(
            plot(
                [paths.query(paths.success_entity(c.slug)) for c in group],
                f"{algorithm}: successful runs",
                "RightBottom",
            )
        )
    description = rrb.TextDocumentView(
        origin="/", contents=[paths.query(paths.EXPERIMENT_MAP)], name="configurations"
    )
    return rrb.Vertical(
        rrb.Horizontal(*curves),
        rrb.Horizontal(*success, description),
        name="all configurations",
    )


def experiment_blueprint(
    configs: Sequence[ExperimentConfig],
    robots: Sequence[str],
    shape: tuple[int, int],
    episodes: int,
) -> rrb.Blueprint:
    """The overview tab, then one tab per configuration with elimination.

    The tab shown first is the configuration with the most failed runs (where the question "which
    cuts kill a run" has answers); without failed runs the first configuration that fills dead
    ends (where the fill spreads along the episodes), else the overview.
    """
    eliminating = [config for config in configs if config.elimination]
    tabs = [overview_tab(configs), *(config_tab(c, robots, shape) for c in eliminating)]
    worst = max(eliminating, key=lambda config: config.failed, default=None)
    filling = [config for config in eliminating if config.reasons]
    if worst is not None and worst.failed > 0:
        active = 1 + eliminating.index(worst)
    else:
        active = 1 + eliminating.index(filling[0]) if filling else 0
    return dashboard(
        rrb.Tabs(*tabs, active_tab=active),
        episodes,
    )
