"""Stream one training run into one rerun ``.rrd`` recording, and optionally into a live viewer.

:class:`RunRecorder` implements the hooks of :mod:`ose_marl.learning.hooks`; ``train(config,
recorder=RunRecorder())`` writes ``recordings/<run_name>.rrd``. The entity paths are those of
:mod:`ose_marl.viz.paths` (the documented contract); everything logged at the end of episode k is at
``episode=k`` and at the episode's last ``step``.

While the run goes, the file is written as it goes (a killed run keeps its finished episodes) and,
with ``live``, a second stream of the same recording goes to a viewer, which can never block or
stop the run (see :class:`RunRecorder`). When the run ends the file is rewritten once,
atomically: compacted into few large chunks and given the finished run's layout (y ranges from
its data, the time panel pausing on the last episode).
"""

from __future__ import annotations

import json
import sys
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
from rerun.chunk import OptimizationProfile, RrdReader

from ose_marl.atomic import atomic_target
from ose_marl.envs.palette import robot_colour
from ose_marl.learning import memory
from ose_marl.learning.hooks import RunInfo
from ose_marl.viz import paths, style, viewer
from ose_marl.viz.blueprint import LARGE_MAP_CELLS, at_scale, padded, run_blueprint
from ose_marl.viz.run_streams import LIVE_SECONDS, RunStreams, new_stream

if TYPE_CHECKING:
    import subprocess

    from ose_marl.learning.learners import Learner

SPAWN = "spawn"
"""``live=SPAWN``: start a native viewer on a free port of 127.0.0.1 and stream into it."""
DEFAULT_VIEWER_URL = viewer.proxy_url(9876)
"""Where ``--connect`` without an address streams to (rerun's default viewer port)."""


def _print_note(message: str) -> None:
    print(f"note: {message}", file=sys.stderr)


def check_live(live: str | None) -> str | None:
    """``live`` if it is None, :data:`SPAWN` or a viewer URL ``rerun+http://HOST:PORT/proxy``."""
    if live is None or live == SPAWN:
        return live
    if not isinstance(live, str):
        raise ValueError(f"live={live!r}: pass None, {SPAWN!r} or a viewer URL")
    viewer.viewer_address(live)
    return live


def describe_run(info: RunInfo) -> str:
    """The markdown shown next to the map: run name, map and configuration.

    On a map of more than :data:`~.blueprint.LARGE_MAP_CELLS` cells the map text (one line per
    row) is left out here and in the configuration: the map view shows the map, and its name
    (``ose-marl maps generate`` for a generated one) gives the text back.
    """
    config = dict(info.config)
    if info.grid.size > LARGE_MAP_CELLS:
        name = config.get("map", {}).get("name", "")
        omitted = f"({info.height} lines, left out; the map view shows the map)"
        if isinstance(config.get("map"), dict):
            config["map"] = {**config["map"], "text": omitted}
        map_block = f"Map `{name}`: its text is {info.height} lines, left out here.\n\n"
    else:
        map_block = f"```\n{info.map_text.rstrip()}\n```\n\n"
    robots = (
        f"{len(info.agents)} robots: {info.agents[0]} ... {info.agents[-1]}"
        if at_scale(len(info.agents))
        else f"robots {', '.join(info.agents)}"
    )
    return (
        f"# {info.run_name}\n\n"
        f"{info.height} x {info.width} map, {robots}.\n\n"
        f"{map_block}"
        f"## Configuration\n\n```json\n{json.dumps(config, indent=2, sort_keys=True)}\n```\n"
    )


def eliminated_by(eliminated: list[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """``(H, W)`` float32: how many of the robots' flat ``(H*W,)`` masks hold each cell."""
    return np.sum(eliminated, axis=0, dtype=np.float32).reshape(shape)


def spread(values: list[float]) -> list[float]:
    """The mean, min and max of one metric over the robots (``paths.SPREAD_SERIES``)."""
    return [float(np.mean(values)), float(min(values)), float(max(values))]


def finished_ranges(rows: list[dict[str, Any]]) -> dict[str, tuple[float, float]]:
    """Y ranges of a finished run's plots that hold every value (steps from 0)."""
    if not rows:
        return {}
    steps = max(row["steps"] for row in rows)
    returns = [row["return"] for row in rows]
    return {"steps": (0.0, padded(0.0, steps)[1]), "return": padded(min(returns), max(returns))}


def rewrite_compacted(path: Path, blueprint: rr.blueprint.Blueprint) -> None:
    """Rewrite a closed recording in few large chunks with ``blueprint``, atomically.

    The recording keeps its application and recording ids (a viewer that watched it live sees
    the same recording).
    """
    reader = RrdReader(path)
    recording_id = reader.recordings()[0].recording_id
    store = reader.stream().collect(optimize=OptimizationProfile.OBJECT_STORE)
    with atomic_target(path) as partial:
        stream = rr.RecordingStream(paths.APPLICATION_ID, recording_id=recording_id)
        stream.save(partial)
        stream.send_blueprint(blueprint)
        stream.send_chunks(store)
        stream.flush()
        stream.disconnect()


class RunRecorder:
    """Record one training run into one ``.rrd`` file (the hooks of ``ose_marl.learning.hooks``).

    Parameters
    ----------
    path
        The ``.rrd`` file to write; default ``<out_dir>/<run_name>.rrd``, resolved when the run
        starts. An existing file is never overwritten (``FileExistsError``).
    out_dir
        Folder of the default path.
    record_steps
        Also record every robot's position at every step (``world/robots/<robot>``), sent in bulk
        once per episode, and its path.
    live
        Also stream the run to a viewer while it trains: ``None`` (file only), :data:`SPAWN`
        (``ose-marl train --spawn``: start a native viewer on a free port of 127.0.0.1; needs a
        display) or a viewer's URL ``rerun+http://HOST:PORT/proxy`` (``--connect [URL]``, default
        :data:`DEFAULT_VIEWER_URL`; ``ose-marl view`` prints the URL of the viewer it opens). A
        malformed URL, ``--spawn`` without a display, or no viewer answering at the URL when
        the run starts (within :data:`LIVE_SECONDS`) is a ValueError. A viewer that stops taking
        the run later never blocks or stops it: it is told to ``notify`` in one line, gets
        nothing more, and the file is written whole.
    notify
        Called with that line (default: printed on stderr as ``note: ...``).
    """

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        out_dir: str | Path = "recordings",
        record_steps: bool = True,
        live: str | None = None,
        notify: Callable[[str], None] = _print_note,
    ) -> None:
        self._path = Path(path) if path is not None else None
        self.notify = notify
        """Called with one line when the live viewer stops taking the run (default: stderr)."""
        self._out_dir = Path(out_dir)
        self.record_steps = record_steps
        self.live = check_live(live)
        if self.live == SPAWN:
            viewer.require_spawn_display()  # before training starts, not after
        self.viewer_url: str | None = None
        """The live viewer's URL once the run started (None without ``live``)."""
        self.viewer_process: subprocess.Popen | None = None
        """The viewer ``live=SPAWN`` started; it outlives the run (its window closes it)."""
        self._stream: RunStreams | None = None
        self._info: RunInfo | None = None
        self._elimination = False
        self._rule = "ose"
        self._fills = False
        self._walks = False
        self._best_lengths: dict[str, int] = {}
        self._at_scale = False
        self._labels = True
        self._eliminated_by_top = 0.0
        self._insignificance_top = 0.0
        self._last_step = 0
        self._steps: list[int] = []
        self._cells: list[tuple[int, ...]] = []
        self._rows: list[dict[str, Any]] = []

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
        episodes, robots, cells = int(info.config["episodes"]), len(info.agents), info.grid.size
        frames = memory.recording_bytes(
            episodes, robots, cells, elimination=bool(info.config["elimination"]["enabled"])
        )
        memory.check_memory(
            {memory.describe_recording(episodes, robots, cells): frames},
            "record fewer episodes, or train without a recording (--no-record)",
        )
        url = self._open_viewer() if self.live is not None else None
        path.parent.mkdir(parents=True, exist_ok=True)
        self._path = path
        self._info = info
        self._elimination = bool(info.config["elimination"]["enabled"])
        # The cells of every rule but OSE get their rule's own mask class (style.FILLED for
        # dead-end filling); an OSE run's masks and legend hold OSE's classes only.
        self._rule = info.config["elimination"].get("rule", "ose")
        self._fills = self._elimination and self._rule != "ose"
        # Runs that keep each robot's best walk draw it, and log L when it drops.
        self._walks = self._elimination and (
            "path_bound" in self._rule.split("+")
            or bool(info.config["elimination"].get("protect_best_walk", False))
        )
        self._best_lengths = {}
        self._at_scale = at_scale(len(info.agents))
        # On a large map a cell is a few pixels: its label would cover its neighbours' cells.
        self._labels = info.grid.size <= LARGE_MAP_CELLS
        recording_id = uuid.uuid4()
        file_stream = new_stream(recording_id, rr.FileSink(str(path)))
        live_stream = None if url is None else new_stream(recording_id, rr.GrpcSink(url))
        stream = RunStreams(file_stream, live_stream, url, self.notify)
        stream.send_blueprint(
            run_blueprint(
                info.agents, info.grid.shape, elimination=self._elimination, walks=self._walks
            )
        )
        stream.send_recording_name(info.run_name)
        stream.send_property(
            paths.RUN_PROPERTY,
            rr.AnyValues(
                run_name=info.run_name,
                config=json.dumps(info.config, sort_keys=True),
                robots=list(info.agents),
            ),
        )
        self._stream = stream
        self._log_static(info)
        stream.flush()

    def _open_viewer(self) -> str:
        """The URL to stream to: a spawned viewer's, or the given one if a viewer answers there."""
        if self.live == SPAWN:
            self.viewer_url, self.viewer_process = viewer.spawn_viewer()
            return self.viewer_url
        assert self.live is not None
        host, port = viewer.viewer_address(self.live)
        fix = "open one first (`ose-marl view --web` or `ose-marl view` print their address) or "
        if not viewer.is_listening(host, port):
            raise ValueError(
                f"--connect {self.live}: no rerun viewer listens at {host}:{port}; {fix}use --spawn"
            )
        # rerun would wait forever on a server that accepts and never answers: asked here first,
        # for LIVE_SECONDS at most (over TLS, rerun+https, only the connection can be checked).
        problem = (
            None
            if self.live.startswith("rerun+https")
            else viewer.viewer_problem(host, port, LIVE_SECONDS)
        )
        if problem is not None:
            raise ValueError(
                f"--connect {self.live}: no rerun viewer answers there: {problem}; {fix}use --spawn"
            )
        self.viewer_url = self.live
        return self.live

    def _log_static(self, info: RunInfo) -> None:
        stream = self._stream
        assert stream is not None
        stream.log(paths.MAP, rr.AnnotationContext(style.MAP_CLASSES), static=True)
        stream.log(
            paths.MAP, rr.SegmentationImage(info.grid.astype(np.uint8), opacity=1.0), static=True
        )
        stream.log(
            paths.MAP, rr.TextDocument(describe_run(info), media_type="text/markdown"), static=True
        )
        classes = style.mask_classes(self._rule) if self._fills else style.MASK_CLASSES
        stream.log(paths.ROBOTS, rr.AnnotationContext(classes), static=True)
        low, high = style.value_range(info.config)
        self._log_scale(paths.VALUE, low, high, style.VALUE_COLORMAP)
        threshold_max = getattr(info, "threshold_max", None)
        if threshold_max is not None:
            self._set_insignificance_top(float(threshold_max))
        robot_radius, path_radius = style.radii(info.grid.shape)
        for index, robot in enumerate(info.agents):
            color = robot_colour(index)
            stream.log(
                paths.robot_entity(robot),
                rr.Points2D.from_fields(colors=[color], radii=[robot_radius]),
                static=True,
            )
            stream.log(
                paths.path_entity(robot),
                rr.LineStrips2D.from_fields(colors=[color], radii=[path_radius]),
                static=True,
            )
            stream.log(
                paths.image_entity(robot, paths.VALUE),
                rr.DepthImage.from_fields(
                    colormap=style.VALUE_COLORMAP, depth_range=[low, high], meter=1.0
                ),
                static=True,
            )
            if self._elimination:
                stream.log(
                    paths.image_entity(robot, paths.MASK),
                    rr.SegmentationImage.from_fields(opacity=1.0),
                    static=True,
                )
            for name in paths.ROBOT_METRICS:
                stream.log(
                    paths.metric_entity(robot, name),
                    rr.SeriesLines(colors=[color], names=[robot]),
                    static=True,
                )
            if self._walks:
                # Wider than the episode's path and drawn under it, over the maps: the way the
                # bound keeps.
                stream.log(
                    paths.best_walk_entity(robot),
                    rr.LineStrips2D.from_fields(
                        colors=[(*color, 110)],
                        radii=[2.5 * path_radius],
                        draw_order=style.BEST_WALK_DRAW_ORDER,
                    ),
                    static=True,
                )
                stream.log(
                    paths.metric_entity(robot, paths.BEST_LENGTH),
                    rr.SeriesLines(colors=[color], names=[f"{robot} L"]),
                    static=True,
                )
        names = {"threshold": "I(k)", "epsilon": "epsilon"}
        for name in paths.RUN_METRICS:
            stream.log(
                paths.metric_entity(None, name),
                rr.SeriesLines(colors=[style.SHARED_SERIES_COLOUR], names=[names[name]]),
                static=True,
            )
        if self._at_scale:
            self._log_aggregate_styles(info, low, high)

    def _log_aggregate_styles(self, info: RunInfo, low: float, high: float) -> None:
        """The aggregates' colormaps, scales, map overlays and series (runs with many robots)."""
        stream = self._stream
        assert stream is not None
        stream.log(
            paths.aggregate_entity(paths.MEAN_VALUE),
            rr.DepthImage.from_fields(
                colormap=style.VALUE_COLORMAP, depth_range=[low, high], meter=1.0
            ),
            static=True,
        )
        overlays = [(paths.MEAN_VALUE, style.OVERLAY_CLASSES)]
        if self._elimination:
            overlays.append((paths.ELIMINATED_BY, style.ELIMINATED_BY_OVERLAY_CLASSES))
            self._set_eliminated_by_top(1.0)
        for image, classes in overlays:
            overlay = paths.overlay_entity(image)
            stream.log(overlay, rr.AnnotationContext(classes), static=True)
            stream.log(
                overlay,
                rr.SegmentationImage(info.grid.astype(np.uint8), opacity=1.0, draw_order=1.0),
                static=True,
            )
        for name in paths.SPREAD_METRICS:
            stream.log(
                paths.aggregate_metric_entity(name),
                rr.SeriesLines(colors=style.SPREAD_COLOURS, names=paths.SPREAD_SERIES),
                static=True,
            )
        stream.log(
            paths.aggregate_metric_entity(paths.GOAL_FRACTION),
            rr.SeriesLines(colors=[style.SPREAD_COLOURS[0]], names=["robots at the goal"]),
            static=True,
        )

    def _set_eliminated_by_top(self, top: float) -> None:
        """Colour the count of robots that eliminated a cell over ``[0, top]``, ``top`` the largest
        count so far: over [0, N] the few robots that share a cell would all look black."""
        assert self._stream is not None
        if top <= self._eliminated_by_top:
            return
        self._eliminated_by_top = top
        self._stream.log(
            paths.aggregate_entity(paths.ELIMINATED_BY),
            rr.DepthImage.from_fields(
                colormap=style.ELIMINATED_BY_COLORMAP, depth_range=[0.0, top], meter=1.0
            ),
            static=True,
        )
        self._log_scale(paths.ELIMINATED_BY, 0.0, top, style.ELIMINATED_BY_COLORMAP)

    def _log_scale(self, layer: str, low: float, high: float, colormap) -> None:
        assert self._stream is not None and self._info is not None
        parts = style.colour_scale(low, high, colormap, self._info.grid.shape)
        for part, archetypes in parts.items():
            for archetype in archetypes:
                self._stream.log(f"{paths.scale_entity(layer)}/{part}", archetype, static=True)

    def _set_insignificance_top(self, top: float) -> None:
        """Colour iota(s) over ``[0, top]``: ``top`` is the largest threshold I(k) of the run (a
        state not yet eliminated stays below it, eq. 17), or the largest seen so far."""
        assert self._stream is not None and self._info is not None
        if top <= self._insignificance_top:
            return
        self._insignificance_top = top
        for robot in self._info.agents:
            self._stream.log(
                paths.image_entity(robot, paths.INSIGNIFICANCE),
                rr.DepthImage.from_fields(
                    colormap=style.INSIGNIFICANCE_COLORMAP, depth_range=[0.0, top], meter=1.0
                ),
                static=True,
            )
        self._log_scale(paths.INSIGNIFICANCE, 0.0, top, style.INSIGNIFICANCE_COLORMAP)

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
        stream.set_time(paths.TIMELINE_EPISODE, sequence=episode)
        stream.set_time(paths.TIMELINE_STEP, sequence=self._last_step)
        if self.record_steps:
            self._send_positions(episode)
        first = rows[0]
        if self._elimination and first["threshold"] is not None:
            self._set_insignificance_top(float(first["threshold"]))
        shape = info.grid.shape
        for row in rows:
            robot = row["robot"]
            learner = learners[robot]
            stream.log(
                paths.image_entity(robot, paths.VALUE),
                rr.DepthImage(learner.values().reshape(shape).astype(np.float32)),
            )
            if self._elimination:
                iota = np.asarray(learner.insignificance, dtype=np.float32).reshape(shape)
                stream.log(paths.image_entity(robot, paths.INSIGNIFICANCE), rr.DepthImage(iota))
                if self._labels:
                    stream.log(
                        paths.labels_entity(robot, paths.INSIGNIFICANCE),
                        style.cell_labels(iota, self._insignificance_top),
                    )
                reasons = learner.eliminated_by if self._fills else None
                stream.log(
                    paths.image_entity(robot, paths.MASK),
                    rr.SegmentationImage(style.mask_image(info.grid, learner.eliminated, reasons)),
                )
            for name in paths.ROBOT_METRICS:
                stream.log(paths.metric_entity(robot, name), rr.Scalars(float(row[name])))
            if self._walks:
                self._log_best_walk(robot, learner, info)
        for name in paths.RUN_METRICS:
            if first[name] is not None:
                stream.log(paths.metric_entity(None, name), rr.Scalars(float(first[name])))
        if self._at_scale:
            self._log_aggregates(learners, rows)
        self._rows.extend(rows)

    def _log_best_walk(self, robot: str, learner: Learner, info: RunInfo) -> None:
        """The robot's best walk and L, when L is new (its first success, or fewer steps)."""
        stream = self._stream
        assert stream is not None
        length = learner.best_length
        if length is None or self._best_lengths.get(robot) == length:
            return
        self._best_lengths[robot] = length
        centres = style.cell_centres(learner.best_walk, info.width)
        stream.log(paths.best_walk_entity(robot), rr.LineStrips2D([centres]))
        stream.log(paths.metric_entity(robot, paths.BEST_LENGTH), rr.Scalars(float(length)))

    def _log_aggregates(self, learners: dict[str, Learner], rows: list[dict[str, Any]]) -> None:
        """This episode's aggregates over the robots (runs with many robots)."""
        stream, info = self._stream, self._info
        assert stream is not None and info is not None
        shape = info.grid.shape
        robots = [row["robot"] for row in rows]
        values = np.mean([learners[robot].values() for robot in robots], axis=0)
        stream.log(
            paths.aggregate_entity(paths.MEAN_VALUE),
            rr.DepthImage(values.reshape(shape).astype(np.float32)),
        )
        if self._elimination:
            masks = [np.asarray(learners[robot].eliminated, dtype=bool) for robot in robots]
            counts = eliminated_by(masks, shape)
            self._set_eliminated_by_top(float(counts.max()))
            stream.log(paths.aggregate_entity(paths.ELIMINATED_BY), rr.DepthImage(counts))
        for name in paths.SPREAD_METRICS:
            stream.log(
                paths.aggregate_metric_entity(name),
                rr.Scalars(spread([float(row[name]) for row in rows])),
            )
        reached = float(np.mean([bool(row["reached_goal"]) for row in rows]))
        stream.log(paths.aggregate_metric_entity(paths.GOAL_FRACTION), rr.Scalars(reached))

    def _send_positions(self, episode: int) -> None:
        """Send the episode's buffered positions: one row per step, empty once a robot has left."""
        stream, info = self._stream, self._info
        assert stream is not None and info is not None
        cells = np.array(self._cells, dtype=np.int64).reshape(len(self._steps), len(info.agents))
        indexes = [
            rr.TimeColumn(paths.TIMELINE_STEP, sequence=np.array(self._steps, dtype=np.int64)),
            rr.TimeColumn(
                paths.TIMELINE_EPISODE, sequence=np.full(len(self._steps), episode, dtype=np.int64)
            ),
        ]
        for index, robot in enumerate(info.agents):
            present = cells[:, index] >= 0
            centres = style.cell_centres(cells[present, index], info.width)
            stream.send_columns(
                paths.robot_entity(robot),
                indexes=indexes,
                columns=rr.Points2D.columns(positions=centres).partition(present.astype(np.int64)),
            )
            offset = style.path_offset(index, len(info.agents))
            stream.log(paths.path_entity(robot), rr.LineStrips2D([centres + offset]))
        self._steps, self._cells = [], []

    def on_run_end(self, completed: bool) -> None:
        stream, info = self._stream, self._info
        if stream is None or info is None:
            return
        self._stream = None
        stream.send_property(paths.OUTCOME_PROPERTY, rr.AnyValues(completed=completed))
        stream.flush()  # the live viewer's for LIVE_SECONDS at most
        stream.disconnect()
        assert self._path is not None
        episodes = max((row["episode"] for row in self._rows), default=0)
        rewrite_compacted(
            self._path,
            run_blueprint(
                info.agents,
                info.grid.shape,
                elimination=self._elimination,
                walks=self._walks,
                episodes=episodes,
                ranges=finished_ranges(self._rows),
            ),
        )
