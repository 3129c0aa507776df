"""Read ose-marl recordings back into polars and numpy (for analysis, ``inspect`` and tests).

Every kind has its readers: a run (:func:`load_recording`, :func:`read_metrics`,
:func:`read_masks`, :func:`read_values`, :func:`read_aggregates`, :func:`read_run_config`), a
comparison (:func:`read_comparison`) and an experiment (:func:`read_experiment`,
:func:`read_elimination_frequency`, :func:`read_learning_curves`); :func:`recording_kind` tells
them apart. Everything goes through ``rerun.chunk.RrdReader``, which also reads a recording whose
writer was killed (no footer): only the episodes whose data all reached the disk count as
*finished* and are returned. A file that is missing, empty, cut inside a message, not rerun's, or
not an ose-marl recording of the asked kind raises :class:`RecordingError` with one line saying
what, which file and the fix.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ose_marl.tables import RUN_SCHEMA
from ose_marl.viz import paths
from ose_marl.viz.chunk_store import ChunkStore, collect_chunks, static_image
from ose_marl.viz.rrd_files import recording_error, whole_frames_end
from ose_marl.viz.style import ELIMINATED_CLASSES

#: Per-episode images of a robot: layer -> (archetype, numpy dtype of the pixels).
IMAGE_ARCHETYPES = {
    paths.VALUE: ("DepthImage", np.float32),
    paths.INSIGNIFICANCE: ("DepthImage", np.float32),
    paths.MASK: ("SegmentationImage", np.uint8),
}
#: Columns of an experiment's learning curves.
CURVE_SCHEMA = {
    "config": pl.String(),
    "episode": pl.Int64(),
    "mean": pl.Float64(),
    "low": pl.Float64(),
    "high": pl.Float64(),
}
ARTICLED = {
    paths.RUN_PROPERTY: "a run",
    paths.COMPARISON_PROPERTY: "a comparison",
    paths.EXPERIMENT_PROPERTY: "an experiment",
}
WRITTEN_BY = {
    paths.RUN_PROPERTY: "`ose-marl train`",
    paths.COMPARISON_PROPERTY: "`ose-marl compare`",
    paths.EXPERIMENT_PROPERTY: "`ose-marl experiment --record`",
}


@dataclass
class Recording:
    """An ose-marl run, loaded: the finished episodes of every robot."""

    path: Path
    run_name: str
    config: dict[str, Any]
    robots: tuple[str, ...]
    grid: np.ndarray
    """``(H, W)`` uint8 map classes (FREE, OBSTACLE, GOAL)."""
    episodes: list[int]
    """Finished episodes, ascending: every robot's metrics and images are on disk."""
    metrics: pl.DataFrame
    images: dict[str, dict[str, np.ndarray]] = field(repr=False)
    """layer -> robot -> ``(n_episodes, H, W)``: ``value``, ``insignificance``, ``eliminated``
    (mask classes), those that were read (``layers=``). Without elimination the last two are
    zeros and the map's own classes."""
    completed: bool | None
    """True/False as the run ended (``on_run_end``); None when the writer never got there."""
    has_footer: bool
    aggregates: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    """image -> ``(n_episodes, H, W)`` float32 of a run with many robots (``eliminated_by``,
    ``mean_value``; see :data:`~.paths.AGGREGATE_IMAGES`); empty for a run without them."""


@dataclass
class Comparison:
    """A comparison recording: each compared run under its label, and their overlaid curves."""

    path: Path
    labels: tuple[str, ...]
    sources: tuple[str, ...]
    """The compared files, as given to ``compare``."""
    runs: dict[str, Recording] = field(repr=False)
    curves: pl.DataFrame
    """One row per (label, episode): the mean over the run's robots of :data:`COMPARED_METRICS`."""


@dataclass
class ExperimentRecording:
    """An experiment recording: per configuration, what many runs did."""

    path: Path
    configs: tuple[str, ...]
    """Configuration labels, e.g. ``OSE-Q(lambda) p=5``, in the experiment's order."""
    robots: tuple[str, ...]
    grid: np.ndarray
    episodes: int
    runs: dict[str, int]
    failed: dict[str, int]
    """Runs in which some robot missed the goal in the final episode, per configuration."""
    frequency: dict[str, dict[str, dict[str, np.ndarray]]] = field(repr=False)
    """runs (``all``, ``failed``, ``successful``) -> configuration -> robot -> ``(K, H, W)``
    float32: the fraction of those runs in which the robot had eliminated the cell by episode k.
    Only configurations with elimination. Also ``filled`` (by dead-end filling) and ``ose`` (by
    OSE), over all runs, for the configurations whose rule has those layers."""
    learning_curves: pl.DataFrame
    """``config, episode, mean, low, high``: steps per episode (mean over robots), mean over runs
    and its 90% bootstrap interval."""
    success: pl.DataFrame
    """``config, episode, success``: fraction of runs in which every robot reached the goal."""


def _first(values: Any) -> Any:
    return values[0] if isinstance(values, list) and values else values


def _kind(store: ChunkStore) -> str | None:
    for kind in paths.KINDS:
        if store.properties.get(kind):
            return kind
    return None


def _expect(path: Path, store: ChunkStore, kind: str) -> dict[str, Any]:
    """The recording's property of ``kind``; RecordingError naming the kind it is instead."""
    found = _kind(store)
    if found == kind:
        return store.properties[kind]
    if found is None:
        what = "a rerun recording, but not one of ose-marl (no run, comparison or experiment)"
    else:
        reader = {
            paths.RUN_PROPERTY: "ose_marl.viz.load_recording",
            paths.COMPARISON_PROPERTY: "ose_marl.viz.read_comparison",
            paths.EXPERIMENT_PROPERTY: "ose_marl.viz.read_experiment",
        }[found]
        what = f"a recording of {ARTICLED[found]}, not of {ARTICLED[kind]} (read it with {reader})"
    raise recording_error(path, what, f"pass a recording written by {WRITTEN_BY[kind]}")


def _metrics_frame(
    episodes: list[int], robots: tuple[str, ...], store: ChunkStore, root: str
) -> pl.DataFrame:
    rows = []
    for episode in episodes:
        for robot in robots:
            row: dict[str, Any] = {"episode": episode, "robot": robot}
            for name in paths.ROBOT_METRICS:
                row[name] = store.scalars[paths.metric_entity(robot, name, root)][episode][0]
            for name in paths.RUN_METRICS:
                value = store.scalars[paths.metric_entity(None, name, root)].get(episode)
                row[name] = None if value is None else value[0]
            rows.append(row)
    frame = pl.DataFrame(
        rows, schema={name: pl.Float64() for name in RUN_SCHEMA} | {"robot": pl.String()}
    )
    return frame.select(pl.col(name).cast(dtype) for name, dtype in RUN_SCHEMA.items())


def _run(
    path: Path,
    store: ChunkStore,
    *,
    root: str,
    run_name: str,
    config: dict[str, Any],
    robots: tuple[str, ...],
    completed: bool | None,
    has_footer: bool,
) -> Recording:
    """The run whose entities live under ``root`` of ``store``."""
    grid = static_image(store, paths.under(root, paths.MAP))
    if grid is None:
        raise recording_error(path, "the run's map is missing", "record the run again")
    elimination = bool(config["elimination"]["enabled"])
    loaded = [layer for layer in paths.IMAGE_LAYERS if layer not in store.skipped]
    layers = [
        layer
        for layer in loaded
        if elimination
        or layer not in paths.ELIMINATION_LAYERS
        # recordings made before the layers were left out without elimination
        or store.images.get(paths.image_entity(robots[0], layer, root))
    ]
    found = [
        set(store.scalars[paths.metric_entity(robot, name, root)])
        for robot in robots
        for name in paths.ROBOT_METRICS
    ]
    found += [
        set(store.images[paths.image_entity(robot, layer, root)])
        for robot in robots
        for layer in layers
    ]
    found.append(set(store.scalars[paths.metric_entity(None, "epsilon", root)]))
    aggregates = {
        image: store.images[paths.aggregate_entity(image, root)]
        for image in paths.AGGREGATE_IMAGES
        if paths.aggregate_entity(image, root) in store.images
    }
    found += [set(entity) for entity in aggregates.values()]
    finished = sorted(set.intersection(*found))
    images: dict[str, dict[str, np.ndarray]] = {}
    for layer in loaded:
        dtype = IMAGE_ARCHETYPES[layer][1]
        images[layer] = {}
        for robot in robots:
            if layer in layers and finished:
                entity = store.images[paths.image_entity(robot, layer, root)]
                images[layer][robot] = np.stack([entity[k] for k in finished])
            elif layer == paths.MASK:
                images[layer][robot] = np.repeat(grid[None], len(finished), axis=0)
            else:
                images[layer][robot] = np.zeros((len(finished), *grid.shape), dtype=dtype)
    return Recording(
        path=path,
        run_name=run_name,
        config=config,
        robots=robots,
        grid=grid,
        episodes=finished,
        metrics=_metrics_frame(finished, robots, store, root),
        images=images,
        completed=completed,
        has_footer=has_footer,
        aggregates={
            image: np.stack([entity[k] for k in finished])
            for image, entity in aggregates.items()
            if finished
        },
    )


def load_recording(
    path: str | os.PathLike[str], *, layers: Sequence[str] = paths.IMAGE_LAYERS
) -> Recording:
    """Load a run's config, map, and the finished episodes' metrics and images.

    ``layers``: the robots' image layers to read (:data:`~ose_marl.viz.paths.IMAGE_LAYERS`, all by
    default); ``Recording.images`` holds only those.
    """
    path = Path(path)
    store, has_footer = collect_chunks(path, layers)
    return _load_run(path, store, has_footer)


def salvage_recording(path: str | os.PathLike[str]) -> int:
    """Make the run recording of a killed writer readable, and return how many episodes it
    holds whole: a message its writer was killed inside of, at the end, is cut off (no reader
    can use its bytes). Raises :class:`RecordingError` if what is left is not a readable run.
    """
    path = Path(path)
    end = whole_frames_end(path)
    if end < path.stat().st_size:
        os.truncate(path, end)
    return len(load_recording(path, layers=()).episodes)


def _load_run(path: Path, store: ChunkStore, has_footer: bool) -> Recording:
    run = _expect(path, store, paths.RUN_PROPERTY)
    if not all(run.get(name) for name in ("run_name", "config", "robots")):
        raise recording_error(path, "the run property is incomplete", "record the run again")
    outcome = store.properties.get(paths.OUTCOME_PROPERTY, {}).get("completed")
    return _run(
        path,
        store,
        root="",
        run_name=_first(run["run_name"]),
        config=json.loads(_first(run["config"])),
        robots=tuple(run["robots"]),
        completed=None if outcome is None else bool(_first(outcome)),
        has_footer=has_footer,
    )


def read_metrics(path: str | os.PathLike[str]) -> pl.DataFrame:
    """One row per finished (episode, robot) of a run: the training table's columns."""
    return load_recording(path).metrics


def read_masks(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """robot -> ``(n_episodes, H, W)`` bool: the states eliminated after each finished episode."""
    masks = load_recording(path).images[paths.MASK]
    return {robot: np.isin(classes, ELIMINATED_CLASSES) for robot, classes in masks.items()}


def read_values(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """robot -> ``(n_episodes, H, W)`` float32: V(s) after each finished episode."""
    return load_recording(path).images[paths.VALUE]


def read_aggregates(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """image -> ``(n_episodes, H, W)`` float32: a many-robot run's aggregates after each finished
    episode (``eliminated_by``: how many robots eliminated the cell; ``mean_value``)."""
    return load_recording(path).aggregates


def read_run_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The run's configuration as recorded (``TrainConfig.to_dict()``)."""
    return load_recording(path).config


def read_comparison(
    path: str | os.PathLike[str], *, layers: Sequence[str] = paths.IMAGE_LAYERS
) -> Comparison:
    """Every compared run (as :func:`load_recording` gives it) and the overlaid curves."""
    path = Path(path)
    store, has_footer = collect_chunks(path, layers)
    return _comparison(path, store, has_footer)


def _comparison(path: Path, store: ChunkStore, has_footer: bool) -> Comparison:
    comparison = _expect(path, store, paths.COMPARISON_PROPERTY)
    labels = tuple(comparison["labels"])
    runs = {}
    for label, text in zip(labels, comparison["recordings"], strict=True):
        run = json.loads(text)
        runs[label] = _run(
            path,
            store,
            root=paths.run_root(label),
            run_name=run["run_name"],
            config=run["config"],
            robots=tuple(run["robots"]),
            completed=run["completed"],
            has_footer=has_footer,
        )
    rows = []
    for label in labels:
        episodes = sorted(store.scalars[paths.comparison_entity("steps", label)])
        for episode in episodes:
            row: dict[str, Any] = {"label": label, "episode": episode}
            for metric in paths.COMPARED_METRICS:
                row[metric] = store.scalars[paths.comparison_entity(metric, label)][episode][0]
            rows.append(row)
    schema = {"label": pl.String(), "episode": pl.Int64()}
    schema |= {metric: pl.Float64() for metric in paths.COMPARED_METRICS}
    return Comparison(
        path=path,
        labels=labels,
        sources=tuple(comparison["sources"]),
        runs=runs,
        curves=pl.DataFrame(rows, schema=schema),
    )


def read_experiment(path: str | os.PathLike[str]) -> ExperimentRecording:
    """Everything an experiment recording holds, per configuration."""
    path = Path(path)
    store, _ = collect_chunks(path)
    return _experiment(path, store)


def _experiment(path: Path, store: ChunkStore) -> ExperimentRecording:
    experiment = _expect(path, store, paths.EXPERIMENT_PROPERTY)
    configs = tuple(experiment["configs"])
    slugs = dict(zip(configs, experiment["slugs"], strict=True))
    robots = tuple(experiment["robots"])
    episodes = int(_first(experiment["episodes"]))
    grid = static_image(store, paths.EXPERIMENT_MAP)
    if grid is None:
        raise recording_error(
            path, "the experiment's map is missing", "record the experiment again"
        )
    eliminating = [
        label for label, flag in zip(configs, experiment["elimination"], strict=True) if flag
    ]
    # A configuration's reason layers (filled by dead-end filling, by OSE); none in recordings
    # of OSE's experiments and in those made before the layers.
    listed = experiment.get("reasons", [""] * len(configs))
    reasons = {
        label: tuple(filter(None, str(value).split(",")))
        for label, value in zip(configs, listed, strict=True)
    }
    frequency: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    for runs in (*paths.FREQUENCY_LAYERS, *paths.REASON_LAYERS):
        frequency[runs] = {}
        for label in eliminating:
            if runs in paths.REASON_LAYERS and runs not in reasons[label]:
                continue
            frequency[runs][label] = {}
            for robot in robots:
                entity = store.images[paths.frequency_entity(slugs[label], robot, runs)]
                frequency[runs][label][robot] = np.stack(
                    [entity[k] for k in range(1, episodes + 1)]
                )
    curves, success = [], []
    for label in configs:
        means = store.scalars[paths.learning_curve_entity(slugs[label])]
        bounds = store.scalars[paths.interval_entity(slugs[label])]
        rates = store.scalars[paths.success_entity(slugs[label])]
        for k in range(1, episodes + 1):
            curves.append((label, k, means[k][0], bounds[k][0], bounds[k][1]))
            success.append((label, k, rates[k][0]))
    return ExperimentRecording(
        path=path,
        configs=configs,
        robots=robots,
        grid=grid,
        episodes=episodes,
        runs=dict(zip(configs, experiment["runs"], strict=True)),
        failed=dict(zip(configs, experiment["failed"], strict=True)),
        frequency=frequency,
        learning_curves=pl.DataFrame(curves, schema=CURVE_SCHEMA, orient="row"),
        success=pl.DataFrame(
            success,
            schema={"config": pl.String(), "episode": pl.Int64(), "success": pl.Float64()},
            orient="row",
        ),
    )


def read_elimination_frequency(
    path: str | os.PathLike[str], runs: str = "all"
) -> dict[str, dict[str, np.ndarray]]:
    """configuration -> robot -> ``(K, H, W)``: how often the cell was eliminated by episode k.

    ``runs``: over ``all`` runs, the ``failed`` ones, or the ``successful`` ones; or over all
    runs, the cells ``filled`` by dead-end filling, ``bounded`` by the path bound or eliminated
    by ``ose``, for the configurations that have those layers (``paths.RULE_REASON_LAYERS``).
    """
    layers = (*paths.FREQUENCY_LAYERS, *paths.REASON_LAYERS)
    if runs not in layers:
        raise ValueError(f"runs={runs!r}: must be one of {', '.join(layers)}")
    return read_experiment(path).frequency[runs]


def read_learning_curves(path: str | os.PathLike[str]) -> pl.DataFrame:
    """``config, episode, mean, low, high`` of an experiment recording."""
    return read_experiment(path).learning_curves


def _known_kind(path: Path, store: ChunkStore) -> str:
    kind = _kind(store)
    if kind is None:
        raise recording_error(
            path,
            "a rerun recording, but not one of ose-marl (no run, comparison or experiment)",
            "pass a recording written by `ose-marl train`, `compare` or `experiment --record`",
        )
    return kind


def recording_kind(path: str | os.PathLike[str]) -> str:
    """``run``, ``comparison`` or ``experiment``; RecordingError for anything else."""
    path = Path(path)
    return _known_kind(path, collect_chunks(path)[0])


def read_recording(
    path: str | os.PathLike[str], *, layers: Sequence[str] = paths.IMAGE_LAYERS
) -> Recording | Comparison | ExperimentRecording:
    """Any ose-marl recording, in one pass over the file: what :func:`load_recording`,
    :func:`read_comparison` or :func:`read_experiment` gives for its kind (``layers`` as there).
    """
    path = Path(path)
    store, has_footer = collect_chunks(path, layers)
    kind = _known_kind(path, store)
    if kind == paths.RUN_PROPERTY:
        return _load_run(path, store, has_footer)
    if kind == paths.COMPARISON_PROPERTY:
        return _comparison(path, store, has_footer)
    return _experiment(path, store)
