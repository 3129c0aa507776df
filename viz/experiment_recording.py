"""One recording of an experiment's runs (``ose-marl experiment --record``, ``table1 --record``).

It answers "where does OSE cut, and which cuts kill a run", which no single run's recording can:
per configuration and robot, how often each cell has been eliminated by episode k across the runs
(a heatmap that grows along the ``episode`` timeline), over all runs, the failed ones and the
successful ones; the mean learning curve with a percentile-bootstrap interval over runs (at the
experiment's confidence level, 90% by default); the fraction of successful runs by episode;
and the cells eliminated much more often in failed runs than in successful ones. A run is
*successful* when every robot reached the goal in its final episode. Entity paths:
:mod:`ose_marl.viz.paths` (``configs/<slug>/...``).
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import rerun as rr
from rerun.encodings import ChannelDatatype, ImageFormat

from ose_marl.atomic import atomic_target
from ose_marl.envs.palette import robot_colour
from ose_marl.evaluation.intervals import Statistics
from ose_marl.viz import paths, style
from ose_marl.viz.blueprint import (
    PANEL_GAP,
    ExperimentConfig,
    experiment_blueprint,
    heatmaps_shape,
    panel_origin,
)
from ose_marl.viz.config_runs import ConfigRuns, config_runs
from ose_marl.viz.config_summaries import REASON_TITLES, describe_config, describe_experiment
from ose_marl.viz.run_statistics import (
    bootstrap_generator,
    bound_names,
    elimination_frequency,
    mean_curve_interval,
)

#: Opacity of the interval's bounds next to the opaque mean curve.
INTERVAL_ALPHA = 110


def _colours(all_runs: list[ConfigRuns]) -> dict[str, tuple[int, int, int]]:
    """A colour per configuration, distinct within its algorithm (they share a plot)."""
    position: dict[str, int] = {}
    colours = {}
    for runs in all_runs:
        index = position.get(runs.algorithm, 0)
        position[runs.algorithm] = index + 1
        colours[runs.label] = robot_colour(index)
    return colours


def _send_frequency(
    stream: rr.RecordingStream, entity: str, frequency: np.ndarray, shape: tuple[int, int]
) -> None:
    """One robot's ``(K, S)`` frequencies as a DepthImage per episode."""
    episodes = frequency.shape[0]
    stream.log(
        entity,
        rr.DepthImage.from_fields(
            colormap=style.FREQUENCY_COLORMAP, depth_range=[0.0, 1.0], meter=1.0
        ),
        static=True,
    )
    image_format = ImageFormat(
        width=shape[1], height=shape[0], channel_datatype=ChannelDatatype.F32
    )
    stream.send_columns(
        entity,
        indexes=[rr.TimeColumn(paths.TIMELINE_EPISODE, sequence=np.arange(1, episodes + 1))],
        columns=rr.DepthImage.columns(
            buffer=np.ascontiguousarray(frequency, dtype=np.float32).view(np.uint8),
            format=[image_format] * episodes,
        ),
    )


def _send_config(
    stream: rr.RecordingStream,
    runs: ConfigRuns,
    slug: str,
    colour: tuple[int, int, int],
    agents: tuple[str, ...],
    grid: np.ndarray,
    rng: np.random.Generator,
    statistics: Statistics,
) -> None:
    """A configuration's curves and summary, and with elimination its grid of heatmaps (each
    panel moved into place, the map's obstacles and goal drawn over it, a title above)."""
    shape = grid.shape
    n_episodes = runs.steps.shape[1]
    episodes = [rr.TimeColumn(paths.TIMELINE_EPISODE, sequence=np.arange(1, n_episodes + 1))]
    robots = runs.steps.shape[2]
    mean, low, high = mean_curve_interval(runs.steps.sum(axis=2), rng, statistics, robots=robots)
    curve, interval = paths.learning_curve_entity(slug), paths.interval_entity(slug)
    stream.log(
        curve, rr.SeriesLines(colors=[colour], widths=[2.0], names=[runs.label]), static=True
    )
    stream.send_columns(curve, indexes=episodes, columns=rr.Scalars.columns(scalars=mean))
    faint = (*colour, INTERVAL_ALPHA)
    stream.log(
        interval,
        rr.SeriesLines(
            colors=[faint, faint], widths=[1.0, 1.0], names=bound_names(statistics.confidence)
        ),
        static=True,
    )
    bounds = np.stack([low, high], axis=1).ravel()
    stream.send_columns(
        interval,
        indexes=episodes,
        columns=rr.Scalars.columns(scalars=bounds).partition(np.full(n_episodes, 2)),
    )
    success = paths.success_entity(slug)
    stream.log(success, rr.SeriesLines(colors=[colour], names=[runs.label]), static=True)
    rate = runs.reached.all(axis=2).mean(axis=0)
    stream.send_columns(success, indexes=episodes, columns=rr.Scalars.columns(scalars=rate))
    stream.log(
        paths.summary_entity(slug),
        rr.TextDocument(describe_config(runs, agents, shape), media_type="text/markdown"),
        static=True,
    )
    if not runs.elimination:
        return  # every frequency would be 0
    subsets = {"all": np.ones_like(runs.successful), "failed": ~runs.successful}
    subsets["successful"] = runs.successful
    layers = [(layer, runs.eliminated_at[selected]) for layer, selected in subsets.items()]
    layers += list(runs.by_reason.items())  # over all runs
    positions, titles = [], []
    for column, (layer, at) in enumerate(layers):
        frequency = elimination_frequency(at, n_episodes)
        for row, robot in enumerate(agents):
            entity = paths.frequency_entity(slug, robot, layer)
            x, y = panel_origin(row, column, shape)
            stream.log(entity, rr.Transform3D(translation=[x, y, 0.0]), static=True)
            stream.log(f"{entity}/map", rr.SegmentationImage(grid, draw_order=1.0), static=True)
            _send_frequency(stream, entity, frequency[row], shape)
            positions.append([x + shape[1] / 2, y - PANEL_GAP + 0.1])
            if layer in REASON_TITLES:
                titles.append(f"{robot}, {REASON_TITLES[layer]} ({len(at)} runs)")
            else:
                titles.append(f"{robot}, {layer} runs ({len(at)})")
    if runs.by_reason:
        _log_scale(stream, paths.config_scale_entity(slug), len(agents), shape, len(layers))
    stream.log(
        paths.titles_entity(slug),
        rr.Points2D(positions, radii=0.01, labels=titles, show_labels=True),
        static=True,
    )


def _log_scale(
    stream: rr.RecordingStream,
    entity: str,
    robots: int,
    shape: tuple[int, int],
    columns: int = len(paths.FREQUENCY_LAYERS),
) -> None:
    """The frequencies' colour scale right of a grid of heatmaps ``columns`` wide."""
    _, grid_width = heatmaps_shape(robots, shape, columns)
    scale = style.colour_scale(
        0.0,
        1.0,
        style.FREQUENCY_COLORMAP,
        (shape[0], grid_width),
        top=panel_origin(0, 0, shape)[1],
    )
    for part, archetypes in scale.items():
        for archetype in archetypes:
            stream.log(f"{entity}/{part}", archetype, static=True)


def record_experiment(
    *,
    path: str | os.PathLike[str],
    grid: np.ndarray,
    agents: tuple[str, ...] | list[str],
    table: pl.DataFrame,
    eliminated_at: dict[str, np.ndarray],
    statistics: Statistics | None = None,
    eliminated_by: dict[str, np.ndarray] | None = None,
    rules: dict[str, str] | None = None,
) -> Path:
    """Write the experiment recording ``path`` (never overwritten; whole or not at all).

    Parameters
    ----------
    path
        The ``.rrd`` to write; written beside under a temporary name, then renamed.
    grid
        ``(H, W)`` int8 ``ose_marl.envs.core.Cell`` codes of the experiment's map.
    agents
        The robots' names, ``robot_0`` ..
    table
        The experiment's episodes table (columns of ``ose_marl.tables.EXPERIMENT_SCHEMA``), every
        (run, episode, robot) of every configuration.
    eliminated_at
        configuration label -> ``(n_runs, n_robots, H*W)`` int64: the episode after which robot r
        eliminated the state in that run, 0 = never.
    statistics
        The experiment's statistics (default: the defaults): the learning curves' intervals have
        its confidence level, resamples and seed, as the summary's.
    eliminated_by
        configuration label -> ``(n_runs, n_robots, H*W)`` int8: why the state is in E
        (0 not, else the rule's ``eliminated_by`` code in ``ose_marl.elimination_rules``: 1 OSE,
        2 dead-end filling, 3 the path bound), needed for the configurations whose rule is not
        OSE alone (``ExperimentResult.eliminated_by``).
    rules
        configuration label -> ``EliminationConfig.rule`` (``ose`` for the labels left out). A
        configuration whose rule is not OSE alone gets per reason the heatmaps of the cells
        eliminated for it by episode k: with ``dead_end`` those filled by dead-end filling, with
        ``path_bound`` those cut by the bound, and beside another rule those eliminated by OSE.
    """
    statistics = Statistics() if statistics is None else statistics
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path} already exists; delete it or choose another output folder")
    grid = np.asarray(grid)
    agents = tuple(agents)
    shape = (int(grid.shape[0]), int(grid.shape[1]))
    all_runs = config_runs(
        table, agents, eliminated_at, grid.size, eliminated_by=eliminated_by, rules=rules
    )
    if not all_runs:
        raise ValueError("record_experiment: the table has no rows; run the experiment first")
    slugs = [paths.config_slug(runs.label) for runs in all_runs]
    if len(set(slugs)) < len(slugs):
        raise ValueError(
            f"record_experiment: configuration labels collide as entity paths: {slugs}"
        )
    episodes = int(all_runs[0].steps.shape[1])
    layout = [
        ExperimentConfig(
            label=runs.label,
            slug=slug,
            algorithm=runs.algorithm,
            elimination=runs.elimination,
            runs=len(runs.successful),
            failed=int((~runs.successful).sum()),
            reasons=tuple(runs.by_reason),
        )
        for runs, slug in zip(all_runs, slugs, strict=True)
    ]
    generators = [bootstrap_generator(runs.label, statistics.seed) for runs in all_runs]
    colours = _colours(all_runs)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_target(path) as partial:
        stream = rr.RecordingStream(paths.APPLICATION_ID, recording_id=uuid.uuid4())
        stream.save(partial)
        stream.send_blueprint(experiment_blueprint(layout, agents, shape, episodes))
        stream.send_recording_name(f"experiment {path.stem}")
        stream.send_property(paths.EXPERIMENT_PROPERTY, _property(layout, agents, episodes))
        overlay = grid.astype(np.uint8)
        stream.log(paths.EXPERIMENT_MAP, rr.AnnotationContext(style.OVERLAY_CLASSES), static=True)
        stream.log(paths.CONFIGS, rr.AnnotationContext(style.OVERLAY_CLASSES), static=True)
        stream.log(paths.EXPERIMENT_MAP, rr.SegmentationImage(overlay), static=True)
        stream.log(
            paths.EXPERIMENT_MAP,
            rr.TextDocument(describe_experiment(all_runs, agents), media_type="text/markdown"),
            static=True,
        )
        _log_scale(stream, paths.scale_entity("frequency"), len(agents), shape)
        for runs, slug, rng in zip(all_runs, slugs, generators, strict=True):
            _send_config(stream, runs, slug, colours[runs.label], agents, overlay, rng, statistics)
        stream.flush()
        stream.disconnect()
    return path


def _property(
    layout: list[ExperimentConfig], agents: tuple[str, ...], episodes: int
) -> rr.AnyValues:
    values: dict[str, Any] = {
        "configs": [config.label for config in layout],
        "slugs": [config.slug for config in layout],
        "algorithms": [config.algorithm for config in layout],
        "elimination": [config.elimination for config in layout],
        "runs": [config.runs for config in layout],
        "failed": [config.failed for config in layout],
        "robots": list(agents),
        "episodes": episodes,
    }
    if any(config.reasons for config in layout):
        # Each configuration's reason layers, comma-separated ("" for OSE's): only when some
        # configuration fills dead ends, so an OSE experiment's property has no such field.
        values["reasons"] = [",".join(config.reasons) for config in layout]
    return rr.AnyValues(**values)
