"""The dashboard and dead-end filling (SPEC 5): the eliminated mask tells OSE's cells from the
fill's (class ``style.FILLED``, its own colour and legend), the readers and ``inspect`` count both,
and an experiment recording shows how often each cell is filled by each episode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from short_run import SHORT

from ose_marl.config import EliminationConfig, TrainConfig
from ose_marl.deadend import BY_DEAD_END, BY_OSE
from ose_marl.envs.core import Cell
from ose_marl.training import train
from ose_marl.viz import (
    RunRecorder,
    load_recording,
    paths,
    read_masks,
    style,
)
from ose_marl.viz.commands import elimination_summary, robot_summary

FREE, OBSTACLE, GOAL = Cell.FREE, Cell.OBSTACLE, Cell.GOAL
GRID = np.array(
    [[FREE, FREE, FREE, FREE], [FREE, OBSTACLE, OBSTACLE, FREE], [FREE, FREE, FREE, GOAL]],
    dtype=np.int8,
)
#: The small maze and settings under which, in 10 episodes, OSE eliminates 1 state and dead-end
#: filling 5 (rule ose+dead_end), and the fill alone 4 (rule dead_end).
MAZE = "maze-9x9-r1-s0"
FAST_OSE = {"start": 2, "initial_threshold": 3.0, "threshold_warmup": 1.0}


def annotation_classes(path: Path, entity: str) -> dict[int, tuple[str, tuple]]:
    """class id -> (label, colour) of the static ``AnnotationContext`` at ``entity`` (``/...``)."""
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or not chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith("AnnotationContext:context"):
                found = {}
                for item in batch.column(name)[-1].as_py()[0]:
                    info = item["class_description"]["info"]
                    colour = info["color"]
                    rgb = ((colour >> 24) & 255, (colour >> 16) & 255, (colour >> 8) & 255)
                    found[info["id"]] = (info["label"], rgb)
                return found
    raise AssertionError(f"no AnnotationContext at {entity}")


def test_the_mask_gives_dead_end_fills_their_own_class_and_keeps_oses():
    eliminated = np.zeros(12, dtype=bool)
    eliminated[[0, 3, 5, 11]] = True  # free cells, an obstacle and the goal
    reasons = np.zeros(12, dtype=np.int8)
    reasons[[0, 5, 11]] = BY_OSE
    reasons[3] = BY_DEAD_END
    classes = style.mask_image(GRID, eliminated, reasons)
    assert classes.tolist() == [
        [style.ELIMINATED, FREE, FREE, style.FILLED],
        [FREE, style.ELIMINATED_OBSTACLE, OBSTACLE, FREE],
        [FREE, FREE, FREE, style.ELIMINATED],
    ]
    # Without reasons (OSE's runs): exactly the classes of before, the fill's cell included.
    plain = style.mask_image(GRID, eliminated)
    assert plain[0, 3] == style.ELIMINATED and style.FILLED not in plain
    assert (plain == style.mask_image(GRID, eliminated, np.where(reasons > 0, BY_OSE, 0))).all()


def test_the_fill_class_is_new_and_distinct_and_the_old_ids_stay():
    ids = [entry[0] for entry in style.FILL_MASK_CLASSES]
    assert ids == [FREE, OBSTACLE, GOAL, 3, 4, 5] and style.FILLED == 5
    assert [entry[0] for entry in style.MASK_CLASSES] == [0, 1, 2, 3, 4]
    assert style.FILL_MASK_CLASSES[:5] == style.MASK_CLASSES
    colours = [entry[2] for entry in style.FILL_MASK_CLASSES]
    assert len(set(colours)) == len(colours)
    assert set(style.ELIMINATED_CLASSES) == {3, 4, 5}


class ReasonWatcher(RunRecorder):
    """A recorder that also keeps every robot's ``eliminated_by`` after each episode."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.reasons: dict[str, list[np.ndarray]] = {}

    def on_episode_end(self, episode, learners, rows):
        for robot, learner in learners.items():
            self.reasons.setdefault(robot, []).append(learner.eliminated_by.copy())
        super().on_episode_end(episode, learners, rows)


@pytest.fixture(scope="module")
def both_rules_run(tmp_path_factory) -> tuple[Path, ReasonWatcher, TrainConfig]:
    config = TrainConfig(
        map=MAZE, episodes=10, elimination=EliminationConfig(rule="ose+dead_end", **FAST_OSE)
    )
    path = tmp_path_factory.mktemp("deadend") / "both.rrd"
    watcher = ReasonWatcher(path, record_steps=False)
    train(config, recorder=watcher)
    return path, watcher, config


def expected_classes(config: TrainConfig, reasons: np.ndarray) -> np.ndarray:
    """The mask classes a robot's ``eliminated_by`` after an episode must give, cell by cell."""
    grid = config.map.cell_grid()
    classes = grid.astype(np.uint8).ravel().copy()
    obstacle = grid.ravel() == OBSTACLE
    classes[(reasons == BY_OSE) & ~obstacle] = style.ELIMINATED
    classes[(reasons == BY_OSE) & obstacle] = style.ELIMINATED_OBSTACLE
    classes[reasons == BY_DEAD_END] = style.FILLED
    return classes.reshape(grid.shape)


def test_a_run_with_both_rules_records_each_cells_reason(both_rules_run):
    path, watcher, config = both_rules_run
    recording = load_recording(path)
    classes = recording.images[paths.MASK]["robot_0"]
    history = watcher.reasons["robot_0"]
    assert len(classes) == len(history) == 10
    for episode, reasons in enumerate(history):
        assert (classes[episode] == expected_classes(config, reasons)).all(), episode
    final = history[-1]
    # This run has both: 1 state by OSE, 5 filled (none an obstacle: the fill only fills cells
    # the robot stood on).
    assert (final == BY_OSE).sum() == 1 and (final == BY_DEAD_END).sum() == 5
    assert (classes[-1] == style.FILLED).sum() == 5
    assert (classes[-1] == style.ELIMINATED).sum() + (classes[-1] == 4).sum() == 1
    # The readers count both reasons as eliminated, and agree with the training table.
    masks = read_masks(path)["robot_0"]
    assert masks[-1].sum() == 6
    assert masks.reshape(10, -1).sum(axis=1).tolist() == recording.metrics["eliminated"].to_list()
    # The legend: the fill's class with its own label and colour.
    legend = annotation_classes(path, "/" + paths.ROBOTS)
    assert legend[style.FILLED] == ("eliminated by dead-end filling", style.FILLED_COLOUR)
    assert legend[style.ELIMINATED] == ("eliminated", style.ELIMINATED_COLOUR)


def test_inspect_tells_how_many_cells_each_reason_eliminated(both_rules_run):
    path, watcher, _ = both_rules_run
    recording = load_recording(path)
    final = watcher.reasons["robot_0"][-1]
    summary = robot_summary(recording)
    assert summary[0].startswith(
        "  robot_0: 6 eliminated (1 free by OSE, 0 obstacle, 5 by dead-end filling); "
    )
    lines = elimination_summary(recording)
    # Every episode that eliminated something, with the count of filled cells so far.
    counts = recording.metrics["eliminated"].to_list()
    grew = [k for k in range(10) if counts[k] > (counts[k - 1] if k else 0)]
    assert len(lines) == 1 + len(grew)
    for line, k in zip(lines[1:], grew, strict=True):
        filled = int((watcher.reasons["robot_0"][k] == BY_DEAD_END).sum())
        added = counts[k] - (counts[k - 1] if k else 0)
        assert line.startswith(
            f"  episode {k + 1}: {counts[k]} eliminated (+{added}; {filled} by dead-end filling)"
        ), line
    # Each filled cell is listed once, as "filled (row, col)" of the episode that filled it.
    rows, cols = np.divmod(np.flatnonzero(final == BY_DEAD_END), recording.grid.shape[1])
    filled = " ".join(part for line in lines for part in line.split("; ") if "filled" in part)
    for row, col in zip(rows, cols, strict=True):
        assert filled.count(f"({row}, {col})") == 1


def test_a_dead_end_run_on_a_t_junction_fills_the_stem_with_the_fill_class(tmp_path):
    # "0...G" over a stem (1, 2), (2, 2): the robot goes down the stem and back, and its end
    # (2, 2) is filled (test_deadend pins the rule on this map by hand).
    config = TrainConfig(
        map="0...G\n##.##\n##.##", episodes=30, elimination=EliminationConfig(rule="dead_end")
    )
    path = tmp_path / "t.rrd"
    result = train(config, recorder=RunRecorder(path, record_steps=False))
    reasons = result.learners["robot_0"].eliminated_by
    assert np.flatnonzero(reasons).tolist() == [12] and reasons[12] == BY_DEAD_END
    classes = load_recording(path).images[paths.MASK]["robot_0"]
    assert (classes[:, 2, 2] == style.FILLED).all()  # filled after episode 1 and stays
    assert (classes[:, :2] != style.FILLED).all()
    assert "1 eliminated (0 free by OSE, 0 obstacle, 1 by dead-end filling)" in "".join(
        robot_summary(load_recording(path))
    )


def test_an_ose_run_keeps_its_classes_and_legend(tmp_path):
    path = tmp_path / "ose.rrd"
    train(SHORT, recorder=RunRecorder(path, record_steps=False))
    classes = load_recording(path).images[paths.MASK]
    assert all(style.FILLED not in masks for masks in classes.values())
    assert any((masks == style.ELIMINATED).any() for masks in classes.values())
    legend = annotation_classes(path, "/" + paths.ROBOTS)
    assert sorted(legend) == [0, 1, 2, 3, 4]
    summary = robot_summary(load_recording(path))
    assert all(" free, " in line and "by OSE" not in line for line in summary)
    assert "by dead-end filling" not in "\n".join(elimination_summary(load_recording(path)))
