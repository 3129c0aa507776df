"""Stream one training run into one rerun ``.rrd`` recording.

:class:`RunRecorder` implements the hooks of :mod:`ose_marl.recording`; ``train(config,
recorder=RunRecorder())`` writes ``recordings/<run_name>.rrd``. The entity paths below are a stable
contract (``docs/dashboard.md``): readers in :mod:`viz.reader`, the default blueprint in
:mod:`viz.blueprint`, and users' own queries rely on them.

Timelines: ``episode`` (sequence, 1-based) and ``step`` (global step count, 0 before the first
step). Everything logged at the end of episode k is at ``episode=k`` and at the episode's last step.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr

from envs.core import Cell
from envs.palette import FREE_COLOUR, GOAL_COLOUR, OBSTACLE_COLOUR, robot_colour
from ose_marl.recording import RunInfo
from viz.blueprint import dashboard_blueprint

if TYPE_CHECKING:
    from ose_marl.learners import Learner

APPLICATION_ID = "ose_marl"
TIMELINE_EPISODE = "episode"
TIMELINE_STEP = "step"

# Entity paths (the documented contract).
MAP = "world/map"
RUN_PROPERTY = "run"
"""Recording property ``/__properties/run``: ``run_name``, ``robots``, the config (JSON)."""
OUTCOME_PROPERTY = "outcome"
"""Recording property ``/__properties/outcome``: ``completed``, written when the run ends."""


def robot_entity(robot: str) -> str:
    return f"world/robots/{robot}"


def path_entity(robot: str) -> str:
    return f"world/robots/{robot}/path"


def value_entity(robot: str) -> str:
    return f"robots/{robot}/value"


def insignificance_entity(robot: str) -> str:
    return f"robots/{robot}/insignificance"


def mask_entity(robot: str) -> str:
    return f"robots/{robot}/eliminated"


def metric_entity(robot: str | None, name: str) -> str:
    return f"metrics/{name}" if robot is None else f"metrics/{robot}/{name}"


#: Per-robot metrics, each ``metrics/<robot>/<name>``: the columns of the training table.
ROBOT_METRICS = ("steps", "return", "eliminated", "reached_goal", "bumps", "insignificant")
#: Metrics shared by every robot (the same schedule), each ``metrics/<name>``.
RUN_METRICS = ("threshold", "epsilon")

# Classes of the per-robot eliminated mask (SPEC 3.7: an "eliminated" obstacle changes nothing but
# must be told apart from an eliminated free cell). 0..2 are the map's own classes.
ELIMINATED = 3
ELIMINATED_OBSTACLE = 4

MAP_CLASSES = (
    (Cell.FREE, "free", FREE_COLOUR),
    (Cell.OBSTACLE, "obstacle", OBSTACLE_COLOUR),
    (Cell.GOAL, "goal", GOAL_COLOUR),
)
MASK_CLASSES = (
    *MAP_CLASSES,
    (ELIMINATED, "eliminated", (220, 40, 40)),
    (ELIMINATED_OBSTACLE, "eliminated-but-obstacle", (120, 30, 110)),
)

#: The batcher writes logged data to the file at least this often. Flushing at every episode instead
#: would cut one chunk per entity per episode (each with its own schema) and triple the file size.
FLUSH_SECONDS = 0.5

VALUE_COLORMAP = rr.components.Colormap.Viridis
INSIGNIFICANCE_COLORMAP = rr.components.Colormap.Magma


def value_range(config: dict[str, Any]) -> tuple[float, float]:
    """A fixed colour range for V(s) that holds for the whole run.

    Low end: the discounted value of moving for ``max_cycles`` steps without reaching the goal,
    ``r_move * (1 - gamma^T) / (1 - gamma)`` (-20 for the paper's parameters); only states a robot
    keeps bumping from go lower, and they are clamped. High end: ``r_goal`` (the best one step can
    give). Unvisited states stay at V = 0, inside the range.
    """
    r_move, r_goal, _ = config["rewards"]
    gamma = config["learner"]["gamma"]
    horizon = config["max_cycles"]
    discounted = horizon if gamma == 1 else (1 - gamma**horizon) / (1 - gamma)
    return min(0.0, r_move * discounted), max(0.0, r_goal)


def insignificance_range(threshold_max: float | None) -> tuple[float, float]:
    """``[0, max I(k)]``: iota(s) of a state not yet eliminated stays below the threshold."""
    if threshold_max is None:
        return 0.0, 1.0
    return 0.0, threshold_max


def mask_image(grid: np.ndarray, eliminated: np.ndarray) -> np.ndarray:
    """``(H, W)`` uint8 mask classes from the map ``grid`` and a flat ``(H*W,)`` eliminated mask."""
    classes = grid.astype(np.uint8)
    gone = eliminated.reshape(grid.shape)
    classes[gone & (grid == Cell.OBSTACLE)] = ELIMINATED_OBSTACLE
    classes[gone & (grid != Cell.OBSTACLE)] = ELIMINATED
    return classes


def cell_centres(cells: np.ndarray, width: int) -> np.ndarray:
    """``(n, 2)`` float32 pixel-space ``(x, y)`` centres of flat cell indices (image space)."""
    rows, cols = np.divmod(cells, width)
    return np.stack([cols + 0.5, rows + 0.5], axis=1).astype(np.float32)


def describe_run(info: RunInfo) -> str:
    """The markdown shown next to the map: run name, map and configuration."""
    config = json.dumps(info.config, indent=2, sort_keys=True)
    robots = ", ".join(info.agents)
    return (
        f"# {info.run_name}\n\n"
        f"{info.height} x {info.width} map, robots {robots}.\n\n"
        f"```\n{info.map_text.rstrip()}\n```\n\n"
        f"## Configuration\n\n```json\n{config}\n```\n"
    )


class RunRecorder:
    """Record one training run into one ``.rrd`` file (the hooks of ``ose_marl.recording``).

    Parameters
    ----------
    path
        The ``.rrd`` file to write; default ``<out_dir>/<run_name>.rrd``, resolved when the run
        starts. An existing file is never overwritten (``FileExistsError``).
    out_dir
        Folder of the default path.
    record_steps
        Also record every robot's position at every step (``world/robots/<robot>``), sent in bulk
        once per episode.
    """

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        out_dir: str | Path = "recordings",
        record_steps: bool = True,
    ) -> None:
        self._path = Path(path) if path is not None else None
        self._out_dir = Path(out_dir)
        self.record_steps = record_steps
        self._stream: rr.RecordingStream | None = None
        self._info: RunInfo | None = None
        self._last_step = 0
        self._steps: list[int] = []
        self._cells: list[tuple[int, ...]] = []

    @property
    def path(self) -> Path | None:
        """The recording's file (``None`` until the run starts when no path was given)."""
        return self._path

    def on_run_start(self, info: RunInfo) -> None:
        path = self._path if self._path is not None else self._out_dir / f"{info.run_name}.rrd"
        if path.exists():
            raise FileExistsError(
                f"recording {path} already exists; delete it, pass --force, or choose another --out"
            )
        path.parent.mkdir(parents=True, exist_ok=True)
        self._path = path
        self._info = info
        stream = rr.RecordingStream(
            APPLICATION_ID,
            recording_id=uuid.uuid4(),
            batcher_config=rr.ChunkBatcherConfig(flush_tick=FLUSH_SECONDS),
        )
        stream.set_log_tick_enabled(False)
        stream.set_log_time_enabled(False)
        stream.save(path)
        stream.send_blueprint(dashboard_blueprint(info.agents))
        stream.send_recording_name(info.run_name)
        stream.send_property(
            RUN_PROPERTY,
            rr.AnyValues(
                run_name=info.run_name,
                config=json.dumps(info.config, sort_keys=True),
                robots=list(info.agents),
            ),
        )
        self._stream = stream
        self._log_static(info)
        stream.flush()

    def _log_static(self, info: RunInfo) -> None:
        stream = self._stream
        assert stream is not None
        stream.log(MAP, rr.AnnotationContext(MAP_CLASSES), static=True)
        stream.log(MAP, rr.SegmentationImage(info.grid.astype(np.uint8), opacity=1.0), static=True)
        stream.log(
            MAP, rr.TextDocument(describe_run(info), media_type="text/markdown"), static=True
        )
        stream.log("robots", rr.AnnotationContext(MASK_CLASSES), static=True)
        low, high = value_range(info.config)
        iota_low, iota_high = insignificance_range(info.threshold_max)
        for index, robot in enumerate(info.agents):
            color = robot_colour(index)
            stream.log(
                robot_entity(robot),
                rr.Points2D.from_fields(colors=[color], radii=[0.3]),
                static=True,
            )
            stream.log(
                path_entity(robot),
                rr.LineStrips2D.from_fields(colors=[color], radii=[0.08]),
                static=True,
            )
            stream.log(
                value_entity(robot),
                rr.DepthImage.from_fields(
                    colormap=VALUE_COLORMAP, depth_range=[low, high], meter=1.0
                ),
                static=True,
            )
            stream.log(
                insignificance_entity(robot),
                rr.DepthImage.from_fields(
                    colormap=INSIGNIFICANCE_COLORMAP, depth_range=[iota_low, iota_high], meter=1.0
                ),
                static=True,
            )
            stream.log(
                mask_entity(robot), rr.SegmentationImage.from_fields(opacity=1.0), static=True
            )
            for name in ROBOT_METRICS:
                stream.log(
                    metric_entity(robot, name),
                    rr.SeriesLines(colors=[color], names=[robot]),
                    static=True,
                )
        for name in RUN_METRICS:
            stream.log(
                metric_entity(None, name),
                rr.SeriesLines(colors=[(90, 90, 90)], names=[name]),
                static=True,
            )

    def on_episode_start(self, episode: int, cells: dict[str, int]) -> None:
        if not self.record_steps:
            return
        assert self._info is not None
        self._steps = [self._last_step]
        self._cells = [tuple(cells.get(robot, -1) for robot in self._info.agents)]

    def on_step(self, step: int, cells: dict[str, int]) -> None:
        self._last_step = step
        if self.record_steps:
            self._steps.append(step)
            self._cells.append(tuple(cells.get(robot, -1) for robot in self._info.agents))  # type: ignore[union-attr]

    def on_episode_end(
        self, episode: int, learners: dict[str, Learner], rows: list[dict[str, Any]]
    ) -> None:
        stream, info = self._stream, self._info
        assert stream is not None and info is not None
        stream.set_time(TIMELINE_EPISODE, sequence=episode)
        stream.set_time(TIMELINE_STEP, sequence=self._last_step)
        if self.record_steps:
            self._send_positions(episode)
        shape = (info.height, info.width)
        for row in rows:
            robot = row["robot"]
            learner = learners[robot]
            stream.log(
                value_entity(robot),
                rr.DepthImage(learner.values().reshape(shape).astype(np.float32)),
            )
            stream.log(
                insignificance_entity(robot),
                rr.DepthImage(np.asarray(learner.insignificance, dtype=np.float32).reshape(shape)),
            )
            stream.log(
                mask_entity(robot), rr.SegmentationImage(mask_image(info.grid, learner.eliminated))
            )
            for name in ROBOT_METRICS:
                stream.log(metric_entity(robot, name), rr.Scalars(float(row[name])))
        first = rows[0]
        for name in RUN_METRICS:
            if first[name] is not None:
                stream.log(metric_entity(None, name), rr.Scalars(float(first[name])))

    def _send_positions(self, episode: int) -> None:
        """Send the episode's buffered positions: one row per step, empty once a robot has left."""
        stream, info = self._stream, self._info
        assert stream is not None and info is not None
        cells = np.array(self._cells, dtype=np.int64).reshape(len(self._steps), len(info.agents))
        indexes = [
            rr.TimeColumn(TIMELINE_STEP, sequence=np.array(self._steps, dtype=np.int64)),
            rr.TimeColumn(
                TIMELINE_EPISODE, sequence=np.full(len(self._steps), episode, dtype=np.int64)
            ),
        ]
        for index, robot in enumerate(info.agents):
            present = cells[:, index] >= 0
            centres = cell_centres(cells[present, index], info.width)
            stream.send_columns(
                robot_entity(robot),
                indexes=indexes,
                columns=rr.Points2D.columns(positions=centres).partition(present.astype(np.int64)),
            )
            stream.log(path_entity(robot), rr.LineStrips2D([centres]))
        self._steps, self._cells = [], []

    def on_run_end(self, completed: bool) -> None:
        stream = self._stream
        if stream is None:
            return
        stream.send_property(OUTCOME_PROPERTY, rr.AnyValues(completed=completed))
        stream.flush()
        stream.disconnect()
        self._stream = None
