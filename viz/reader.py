"""Read an ose-marl recording back into polars and numpy (for analysis, ``inspect`` and tests).

Everything goes through ``rerun.chunk.RrdReader``, which also reads a recording whose writer was
killed (no footer): only the episodes whose data all reached the disk count as *finished* and are
returned. A file that is missing, empty, cut inside a message, not rerun's, or not an ose-marl run
raises :class:`RecordingError` with one line saying what, which file and the fix.
"""

from __future__ import annotations

import json
import os
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from rerun.chunk import RrdReader
from rerun.error_utils import RerunWarning

from ose_marl.tables import RUN_SCHEMA
from viz.recorder import (
    ELIMINATED,
    ELIMINATED_OBSTACLE,
    MAP,
    OUTCOME_PROPERTY,
    ROBOT_METRICS,
    RUN_METRICS,
    RUN_PROPERTY,
    TIMELINE_EPISODE,
)

# Per-episode images of every robot: layer -> (archetype, numpy dtype of the pixels).
_IMAGE_LAYERS = {
    "value": ("DepthImage", np.float32),
    "insignificance": ("DepthImage", np.float32),
    "eliminated": ("SegmentationImage", np.uint8),
}


#: Every .rrd file starts with these bytes (then a version digit).
RRD_MAGIC = b"RRF"


class RecordingError(ValueError):
    """A file that cannot be read as an ose-marl recording; the message says why and what to do."""


@dataclass
class Recording:
    """An ose-marl recording, loaded: the finished episodes of every robot."""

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
    """layer -> robot -> ``(n_episodes, H, W)``; layers ``value``, ``insignificance``,
    ``eliminated``
    (the last as mask classes)."""
    completed: bool | None
    """True/False as the run ended (``on_run_end``); None when the writer never got there."""
    has_footer: bool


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
        if not handle.read(len(RRD_MAGIC)).startswith(RRD_MAGIC):
            raise _fail(
                path, "not a rerun recording (.rrd)", "pass a file written by `ose-marl train`"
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


def _first(values: list[Any] | None) -> Any:
    return None if not values else values[0]


def load_recording(path: str | os.PathLike[str]) -> Recording:
    """Load the run's config, map, and the finished episodes' metrics and images."""
    path = Path(path)
    reader, has_footer = open_reader(path)
    run: dict[str, Any] | None = None
    completed: bool | None = None
    grid: np.ndarray | None = None
    # entity -> episode -> value (a later row of the same episode replaces an earlier one)
    scalars: dict[str, dict[int, float]] = defaultdict(dict)
    images: dict[str, dict[int, np.ndarray]] = defaultdict(dict)
    try:
        for chunk in reader.stream():
            entity = chunk.entity_path.lstrip("/")
            kind = entity.split("/", 1)[0]
            if kind not in ("metrics", "robots", "world", "__properties"):
                continue
            batch = chunk.to_record_batch()
            columns = batch.schema.names
            if entity == f"__properties/{RUN_PROPERTY}":
                row = batch.to_pylist()[-1]
                if all(row.get(name) for name in ("run_name", "config", "robots")):
                    run = row
            elif entity == f"__properties/{OUTCOME_PROPERTY}":
                completed = bool(_first(batch.to_pylist()[-1]["completed"]))
            elif entity == MAP and "SegmentationImage:buffer" in columns:
                grid = _decode_images(batch, "SegmentationImage", np.uint8)[0]
            elif chunk.is_static or TIMELINE_EPISODE not in columns:
                continue
            elif kind == "metrics" and "Scalars:scalars" in columns:
                episodes = batch.column(TIMELINE_EPISODE).to_pylist()
                values_column = batch.column("Scalars:scalars").to_pylist()
                for episode, values in zip(episodes, values_column, strict=True):
                    if values:
                        scalars[entity][episode] = float(values[0])
            elif kind == "robots":
                layer = entity.rsplit("/", 1)[-1]
                if layer in _IMAGE_LAYERS and f"{_IMAGE_LAYERS[layer][0]}:buffer" in columns:
                    archetype, dtype = _IMAGE_LAYERS[layer]
                    episodes = batch.column(TIMELINE_EPISODE).to_pylist()
                    decoded = _decode_images(batch, archetype, dtype)
                    for episode, image in zip(episodes, decoded, strict=True):
                        images[entity][episode] = image
    except (RuntimeError, ValueError) as error:
        raise _unreadable(path, str(error)) from None
    if run is None or grid is None:
        raise _fail(
            path,
            "a rerun recording, but not of an ose-marl run (no run property or map)",
            "pass a recording written by `ose-marl train`",
        )
    robots = tuple(run["robots"])
    config = json.loads(_first(run["config"]))
    per_episode = [f"metrics/{robot}/{name}" for robot in robots for name in ROBOT_METRICS]
    per_episode += [f"robots/{robot}/{layer}" for robot in robots for layer in _IMAGE_LAYERS]
    found = [set(scalars[e]) if e.startswith("metrics") else set(images[e]) for e in per_episode]
    finished = sorted(set.intersection(*found) & set(scalars["metrics/epsilon"]))
    metrics = _metrics_frame(finished, robots, scalars)
    stacked = {
        layer: {
            robot: np.stack([images[f"robots/{robot}/{layer}"][k] for k in finished])
            if finished
            else np.zeros((0, *grid.shape), dtype=_IMAGE_LAYERS[layer][1])
            for robot in robots
        }
        for layer in _IMAGE_LAYERS
    }
    return Recording(
        path=path,
        run_name=_first(run["run_name"]),
        config=config,
        robots=robots,
        grid=grid,
        episodes=finished,
        metrics=metrics,
        images=stacked,
        completed=completed,
        has_footer=has_footer,
    )


def _decode_images(batch: Any, archetype: str, dtype: type) -> list[np.ndarray]:
    """The ``(H, W)`` images of every row of an image chunk."""
    buffers = batch.column(f"{archetype}:buffer").to_pylist()
    formats = batch.column(f"{archetype}:format").to_pylist()
    images = []
    for buffer, image_format in zip(buffers, formats, strict=False):
        shape = (image_format[0]["height"], image_format[0]["width"])
        images.append(np.frombuffer(bytes(buffer[0]), dtype=dtype).reshape(shape))
    return images


def _metrics_frame(
    episodes: list[int], robots: tuple[str, ...], scalars: dict[str, dict[int, float]]
) -> pl.DataFrame:
    rows = []
    for episode in episodes:
        for robot in robots:
            row: dict[str, Any] = {"episode": episode, "robot": robot}
            for name in ROBOT_METRICS:
                row[name] = scalars[f"metrics/{robot}/{name}"][episode]
            for name in RUN_METRICS:
                row[name] = scalars[f"metrics/{name}"].get(episode)
            rows.append(row)
    frame = pl.DataFrame(
        rows, schema={name: pl.Float64() for name in RUN_SCHEMA} | {"robot": pl.String()}
    )
    return frame.select(pl.col(name).cast(dtype) for name, dtype in RUN_SCHEMA.items())


def read_metrics(path: str | os.PathLike[str]) -> pl.DataFrame:
    """One row per finished (episode, robot), the training table's columns (:data:`RUN_SCHEMA`)."""
    return load_recording(path).metrics


def read_masks(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """robot -> ``(n_episodes, H, W)`` bool: the states eliminated after each finished episode."""
    masks = load_recording(path).images["eliminated"]
    return {
        robot: np.isin(classes, (ELIMINATED, ELIMINATED_OBSTACLE))
        for robot, classes in masks.items()
    }


def read_values(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """robot -> ``(n_episodes, H, W)`` float32: V(s) after each finished episode."""
    return load_recording(path).images["value"]


def read_run_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The run's configuration as recorded (``TrainConfig.to_dict()``)."""
    return load_recording(path).config
