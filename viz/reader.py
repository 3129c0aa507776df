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
import struct
import warnings
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import rerun
from rerun.chunk import RrdReader
from rerun.error_utils import RerunWarning

from ose_marl.tables import RUN_SCHEMA
from ose_marl.viz import paths
from ose_marl.viz.style import ELIMINATED_CLASSES

#: Per-episode images of a robot: layer -> (archetype, numpy dtype of the pixels).
IMAGE_ARCHETYPES = {
    paths.VALUE: ("DepthImage", np.float32),
    paths.INSIGNIFICANCE: ("DepthImage", np.float32),
    paths.MASK: ("SegmentationImage", np.uint8),
}
#: The pixels' dtype of every image archetype the recordings log per episode.
IMAGE_DTYPES = {"DepthImage": np.float32, "SegmentationImage": np.uint8}
#: Columns of an experiment's learning curves.
CURVE_SCHEMA = {
    "config": pl.String(),
    "episode": pl.Int64(),
    "mean": pl.Float64(),
    "low": pl.Float64(),
    "high": pl.Float64(),
}
#: Every .rrd file starts with these bytes (then a version digit of the format).
RRD_MAGIC = b"RRF"
#: An .rrd file's header: the magic (4 bytes), the writing rerun-sdk's version as
#: ``[major, minor, patch, meta]`` (4 bytes), the encoding options (4 bytes); then frames, each
#: a ``(kind, length)`` pair of little-endian u64 and ``length`` bytes (kind 0 ends the stream,
#: its footer follows). Read here, not through rerun, for two facts rerun 0.46 does not say:
#: which version wrote a file, and whether the file stops inside a frame.
RRD_HEADER_BYTES = 12
FRAME_HEADER = struct.Struct("<QQ")
END_OF_STREAM = 0
#: The rerun-sdk series this ose-marl reads and writes (SDK, viewer and files go together).
RERUN_SERIES = tuple(int(part) for part in rerun.__version__.split(".")[:2])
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


class RecordingError(ValueError):
    """A file that cannot be read as an ose-marl recording; the message says why and what to do."""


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


@dataclass
class _Store:
    """What the readers use of a recording, gathered in one pass over its chunks."""

    properties: dict[str, dict[str, Any]] = field(default_factory=lambda: defaultdict(dict))
    """property -> field -> its last value (a list, as logged)."""
    static: dict[str, dict[str, Any]] = field(default_factory=lambda: defaultdict(dict))
    """entity -> column -> its last static value."""
    scalars: dict[str, dict[int, list[float]]] = field(default_factory=lambda: defaultdict(dict))
    """entity -> episode -> the row's scalars (a later row of an episode replaces an earlier)."""
    images: dict[str, dict[int, np.ndarray]] = field(default_factory=lambda: defaultdict(dict))
    skipped: frozenset[str] = frozenset()
    """The robots' image layers left undecoded (``robots/<robot>/<layer>``): not in ``images``."""


def _fail(path: Path, what: str, fix: str) -> RecordingError:
    return RecordingError(f"{path}: {what}; {fix}")


def open_reader(path: str | os.PathLike[str]) -> tuple[RrdReader, bool]:
    """An ``RrdReader`` of ``path`` and whether the file has rerun's footer (False: writer killed).

    Raises :class:`RecordingError` for a missing, empty, truncated or non-rerun file.
    """
    path = Path(path)
    if not path.exists():
        raise _fail(
            path, "no such recording", "check the path (training writes recordings/<run>.rrd)"
        )
    if not path.is_file():
        raise _fail(path, "not a file", "pass the path of an .rrd recording")
    if path.stat().st_size == 0:
        raise _fail(
            path, "the recording is empty (0 bytes)", "record the run again with `ose-marl train`"
        )
    with path.open("rb") as handle:
        header = handle.read(RRD_HEADER_BYTES)
        if not header.startswith(RRD_MAGIC):
            raise _fail(
                path, "not a rerun recording (.rrd)", "pass a file written by `ose-marl train`"
            )
        _check_version(path, header)
        if _ends_inside_a_frame(handle, path.stat().st_size):
            raise _fail(
                path,
                "the recording is truncated inside a message (cut short by a copy or a full disk?)",
                "copy it again or record the run again",
            )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RerunWarning)
        try:
            reader = RrdReader(path)
            recordings = reader.recordings()
        except (RuntimeError, ValueError) as error:
            raise _unreadable(path, str(error)) from None
    has_footer = not any("no footer" in str(w.message) for w in caught)
    if not recordings:
        raise _fail(
            path, "the file holds no recording", "pass a recording written by `ose-marl train`"
        )
    return reader, has_footer


def written_by(path: str | os.PathLike[str]) -> str | None:
    """The rerun-sdk version that wrote the .rrd file ``path`` (``"0.46.1"``), from its header;
    None when the file is too short to have one."""
    with Path(path).open("rb") as handle:
        header = handle.read(RRD_HEADER_BYTES)
    if len(header) < RRD_HEADER_BYTES or not header.startswith(RRD_MAGIC):
        return None
    major, minor, patch, _ = header[4:8]
    return f"{major}.{minor}.{patch}"


def _check_version(path: Path, header: bytes) -> None:
    """Refuse a recording of another rerun series: its layout and blueprint may differ, and
    this rerun's viewer may show it wrongly or not at all."""
    if len(header) < RRD_HEADER_BYTES:
        return  # too short for a header: the frame check below calls it truncated
    major, minor, patch, _ = header[4:8]
    if (major, minor) == RERUN_SERIES:
        return
    series = ".".join(map(str, RERUN_SERIES))
    raise _fail(
        path,
        f"written by rerun-sdk {major}.{minor}.{patch}, but this ose-marl reads and views "
        f"rerun {series}.x (rerun-sdk {rerun.__version__} is installed)",
        f"convert it with `rerun rrd migrate {path}` (keeps a .backup.rrd), or open it with "
        f"rerun {major}.{minor}'s viewer (pip install 'rerun-sdk=={major}.{minor}.*')",
    )


def _ends_inside_a_frame(handle: Any, size: int) -> bool:
    """Whether the frames after the header run past the end of the file (``handle`` is just
    past the header). A file whose writer was killed between frames ends on a frame boundary."""
    offset = handle.tell()
    while offset + FRAME_HEADER.size <= size:
        handle.seek(offset)
        kind, length = FRAME_HEADER.unpack(handle.read(FRAME_HEADER.size))
        offset += FRAME_HEADER.size + length
        if kind == END_OF_STREAM:
            return offset > size
    return offset != size


def _unreadable(path: Path, message: str) -> RecordingError:
    if "Not an RRD file" in message:
        return _fail(
            path, "not a rerun recording (.rrd)", "pass a file written by `ose-marl train`"
        )
    if "too small" in message or "exceeds file size" in message:
        return _fail(
            path,
            "the recording is truncated inside a message (cut short by a copy or a full disk?)",
            "copy it again or record the run again",
        )
    return _fail(path, f"unreadable recording ({message.splitlines()[0]})", "record the run again")


def _first(values: Any) -> Any:
    return values[0] if isinstance(values, list) and values else values


def _decode_images(batch: Any, archetype: str, dtype: type) -> list[np.ndarray | None]:
    """The ``(H, W)`` image of every row of an image chunk (None where the row has none)."""
    buffers = batch.column(f"{archetype}:buffer")
    formats = batch.column(f"{archetype}:format").to_pylist()
    blobs = buffers.flatten()  # one blob per row that has one
    data = blobs.flatten().to_numpy(zero_copy_only=False)
    offsets = blobs.offsets.to_numpy()
    images: list[np.ndarray | None] = []
    blob = 0
    for row, image_format in enumerate(formats):
        if not buffers[row].is_valid or not len(buffers[row]):
            images.append(None)
            continue
        shape = (image_format[0]["height"], image_format[0]["width"])
        start, end = offsets[blob], offsets[blob + 1]
        images.append(np.frombuffer(data[start:end].tobytes(), dtype=dtype).reshape(shape))
        blob += 1
    return images


def _skipped_image(entity: str, skipped: frozenset[str]) -> bool:
    """Whether ``entity`` is a robot's image of a layer in ``skipped`` (under any root)."""
    parts = entity.rsplit("/", 3)
    return len(parts) >= 3 and parts[-1] in skipped and parts[-3] == paths.ROBOTS


def _collect(path: Path, layers: Sequence[str] = paths.IMAGE_LAYERS) -> tuple[_Store, bool]:
    """Properties, static columns, per-episode scalars and images of every entity of ``path``;
    of the robots' image layers only ``layers`` (decoding images is most of a read's time)."""
    unknown = set(layers) - set(paths.IMAGE_LAYERS)
    if unknown:
        raise ValueError(
            f"layers={list(layers)!r}: unknown {sorted(unknown)}; "
            f"choose from {', '.join(paths.IMAGE_LAYERS)}"
        )
    reader, has_footer = open_reader(path)
    store = _Store(skipped=frozenset(paths.IMAGE_LAYERS) - set(layers))
    try:
        for chunk in reader.stream():
            entity = chunk.entity_path.lstrip("/")
            batch = chunk.to_record_batch()
            columns = batch.schema.names
            if entity.startswith(paths.PROPERTIES + "/"):
                name = entity.split("/", 1)[1]
                for column in columns:
                    if column != "rerun.controls.RowId":
                        store.properties[name][column] = batch.column(column)[-1].as_py()
            elif chunk.is_static:
                for column in columns:
                    store.static[entity][column] = batch.column(column)[-1].as_py()
            elif paths.TIMELINE_EPISODE not in columns:
                continue
            elif "Scalars:scalars" in columns:
                episodes = batch.column(paths.TIMELINE_EPISODE).to_pylist()
                values = batch.column("Scalars:scalars").to_pylist()
                for episode, row in zip(episodes, values, strict=True):
                    if row:
                        store.scalars[entity][episode] = [float(v) for v in row]
            elif not _skipped_image(entity, store.skipped):
                for archetype, dtype in IMAGE_DTYPES.items():
                    if f"{archetype}:buffer" in columns:
                        episodes = batch.column(paths.TIMELINE_EPISODE).to_pylist()
                        images = _decode_images(batch, archetype, dtype)
                        for episode, image in zip(episodes, images, strict=True):
                            if image is not None:
                                store.images[entity][episode] = image
    except (RuntimeError, ValueError) as error:
        raise _unreadable(path, str(error)) from None
    return store, has_footer


def _kind(store: _Store) -> str | None:
    for kind in paths.KINDS:
        if store.properties.get(kind):
            return kind
    return None


def _expect(path: Path, store: _Store, kind: str) -> dict[str, Any]:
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
    raise _fail(path, what, f"pass a recording written by {WRITTEN_BY[kind]}")


def _static_image(store: _Store, entity: str) -> np.ndarray | None:
    columns = store.static.get(entity, {})
    buffer = columns.get("SegmentationImage:buffer")
    image_format = columns.get("SegmentationImage:format")
    if not buffer or not image_format:
        return None
    shape = (image_format[0]["height"], image_format[0]["width"])
    return np.asarray(buffer[0], dtype=np.uint8).reshape(shape)


def _metrics_frame(
    episodes: list[int], robots: tuple[str, ...], store: _Store, root: str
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
    store: _Store,
    *,
    root: str,
    run_name: str,
    config: dict[str, Any],
    robots: tuple[str, ...],
    completed: bool | None,
    has_footer: bool,
) -> Recording:
    """The run whose entities live under ``root`` of ``store``."""
    grid = _static_image(store, paths.under(root, paths.MAP))
    if grid is None:
        raise _fail(path, "the run's map is missing", "record the run again")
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
    store, has_footer = _collect(path, layers)
    return _load_run(path, store, has_footer)


def _load_run(path: Path, store: _Store, has_footer: bool) -> Recording:
    run = _expect(path, store, paths.RUN_PROPERTY)
    if not all(run.get(name) for name in ("run_name", "config", "robots")):
        raise _fail(path, "the run property is incomplete", "record the run again")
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
    store, has_footer = _collect(path, layers)
    return _comparison(path, store, has_footer)


def _comparison(path: Path, store: _Store, has_footer: bool) -> Comparison:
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
    store, _ = _collect(path)
    return _experiment(path, store)


def _experiment(path: Path, store: _Store) -> ExperimentRecording:
    experiment = _expect(path, store, paths.EXPERIMENT_PROPERTY)
    configs = tuple(experiment["configs"])
    slugs = dict(zip(configs, experiment["slugs"], strict=True))
    robots = tuple(experiment["robots"])
    episodes = int(_first(experiment["episodes"]))
    grid = _static_image(store, paths.EXPERIMENT_MAP)
    if grid is None:
        raise _fail(path, "the experiment's map is missing", "record the experiment again")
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
    runs, the cells ``filled`` by dead-end filling or eliminated by ``ose``, for the
    configurations that have those layers (rules ``dead_end``, ``ose+dead_end``).
    """
    layers = (*paths.FREQUENCY_LAYERS, *paths.REASON_LAYERS)
    if runs not in layers:
        raise ValueError(f"runs={runs!r}: must be one of {', '.join(layers)}")
    return read_experiment(path).frequency[runs]


def read_learning_curves(path: str | os.PathLike[str]) -> pl.DataFrame:
    """``config, episode, mean, low, high`` of an experiment recording."""
    return read_experiment(path).learning_curves


def _known_kind(path: Path, store: _Store) -> str:
    kind = _kind(store)
    if kind is None:
        raise _fail(
            path,
            "a rerun recording, but not one of ose-marl (no run, comparison or experiment)",
            "pass a recording written by `ose-marl train`, `compare` or `experiment --record`",
        )
    return kind


def recording_kind(path: str | os.PathLike[str]) -> str:
    """``run``, ``comparison`` or ``experiment``; RecordingError for anything else."""
    path = Path(path)
    return _known_kind(path, _collect(path)[0])


def read_recording(
    path: str | os.PathLike[str], *, layers: Sequence[str] = paths.IMAGE_LAYERS
) -> Recording | Comparison | ExperimentRecording:
    """Any ose-marl recording, in one pass over the file: what :func:`load_recording`,
    :func:`read_comparison` or :func:`read_experiment` gives for its kind (``layers`` as there).
    """
    path = Path(path)
    store, has_footer = _collect(path, layers)
    kind = _known_kind(path, store)
    if kind == paths.RUN_PROPERTY:
        return _load_run(path, store, has_footer)
    if kind == paths.COMPARISON_PROPERTY:
        return _comparison(path, store, has_footer)
    return _experiment(path, store)
