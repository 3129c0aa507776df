"""The dashboard and path-bound elimination (docs/semantics.md#path-bound): the cells the bound
eliminated have their class, colour and legend from the rules' registry, ``inspect`` counts them
apart, the best walk is drawn and L logged, and an experiment recording has their reason layer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from rerun.chunk import RrdReader
from test_viz_deadend import annotation_classes
from test_viz_recorder import blueprint_entities, tab_bars

from ose_marl.config import EliminationConfig, PathBoundConfig, TrainConfig
from ose_marl.elimination_rules import BY_NAME
from ose_marl.envs.core import Cell
from ose_marl.learning.rules.path_bound import BY_PATH_BOUND
from ose_marl.learning.training import train
from ose_marl.viz import RunRecorder, load_recording, paths, read_experiment, style
from ose_marl.viz.commands import elimination_summary, inspect_recording, robot_summary
from ose_marl.viz.config_runs import by_reason

#: Two ways from the start to the goal, above 6 moves and below 10 (test_path_bound's TWO_WAYS):
#: once the robot has reached the goal above, the bound cuts the lower way.
TWO_WAYS = ".....\n0###G\n.###.\n.###.\n....."


def test_the_bound_has_its_own_class_colour_and_legend():
    rule = BY_NAME["path_bound"]
    classes = style.mask_classes("dead_end+path_bound")
    assert [entry[0] for entry in classes] == [0, 1, 2, 3, 4, style.FILLED, rule.mask_class]
    assert classes[-1] == (6, "eliminated by the path bound", rule.colour)
    assert style.mask_classes("ose") == style.MASK_CLASSES
    assert style.mask_classes("dead_end") == style.mask_classes("ose+dead_end")
    assert style.mask_classes("dead_end") == style.FILL_MASK_CLASSES  # as before the registry
    colours = [entry[2] for entry in style.mask_classes("ose+dead_end+path_bound")]
    assert len(set(colours)) == len(colours)
    grid = np.array([[Cell.FREE, Cell.OBSTACLE, Cell.FREE]], dtype=np.int8)
    reasons = np.array([BY_PATH_BOUND, BY_PATH_BOUND, 1], dtype=np.int8)
    mask = style.mask_image(grid, reasons > 0, reasons)
    # An obstacle in E is an eliminated obstacle whatever the reason.
    assert mask.tolist() == [[6, style.ELIMINATED_OBSTACLE, style.ELIMINATED]]


@pytest.fixture(scope="module")
def bound_run(tmp_path_factory) -> tuple[Path, object]:
    config = TrainConfig(
        map=TWO_WAYS,
        episodes=15,
        max_cycles=100,
        elimination=EliminationConfig(rule="path_bound", path_bound=PathBoundConfig(slack=0)),
    )
    path = tmp_path_factory.mktemp("bound") / "bound.rrd"
    result = train(config, recorder=RunRecorder(path, record_steps=False))
    return path, result


def test_a_path_bound_run_records_the_bounds_cells_in_their_class(bound_run):
    path, result = bound_run
    learner = result.learners["robot_0"]
    reasons = learner.eliminated_by
    free = ~result.config.map.obstacle.reshape(-1)
    cut = int(((reasons == BY_PATH_BOUND) & free).sum())
    assert cut > 0  # not vacuous: the bound cut free cells
    recording = load_recording(path)
    final = recording.images[paths.MASK]["robot_0"][-1]
    assert int((final == BY_NAME["path_bound"].mask_class).sum()) == cut
    legend = annotation_classes(path, "/" + paths.ROBOTS)
    assert legend[6] == ("eliminated by the path bound", BY_NAME["path_bound"].colour)
    obstacles = int(((reasons == BY_PATH_BOUND) & ~free).sum())
    summary = robot_summary(recording)[0]
    assert summary.startswith(
        f"  robot_0: {cut + obstacles} eliminated (0 free by OSE, {obstacles} obstacle, "
        f"{cut} by the path bound); "
    ), summary
    lines = elimination_summary(recording)
    assert any("by the path bound" in line and "bounded (" in line for line in lines), lines
    assert f"{cut} by the path bound" in inspect_recording(path)


def test_a_path_bound_run_draws_the_best_walk_and_logs_l(bound_run):
    path, result = bound_run
    learner = result.learners["robot_0"]
    recording = load_recording(path)
    lengths = recording.metrics  # the training table's columns only: L is an entity of its own
    assert "best_length" not in lengths.columns
    logged = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/" + paths.metric_entity("robot_0", paths.BEST_LENGTH):
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name.endswith("Scalars:scalars"):
                    logged["L"] = [row[0] for row in batch.column(name).to_pylist() if row]
        if chunk.entity_path == "/" + paths.best_walk_entity("robot_0") and not chunk.is_static:
            logged["walks"] = logged.get("walks", 0) + chunk.num_rows
        elif chunk.entity_path == "/" + paths.best_walk_entity("robot_0"):
            batch = chunk.to_record_batch()
            logged["order"] = batch.column("LineStrips2D:draw_order").to_pylist()[-1]
    assert logged["L"][-1] == learner.best_length
    assert logged["L"] == sorted(logged["L"], reverse=True)  # logged when it drops
    assert logged["walks"] == len(logged["L"])
    # Over the mask and the map (rerun draws segmentation images at 0), under the path (20).
    assert logged["order"] == [10.0]
    steps = result.table.filter(pl.col("reached_goal"))["steps"].to_list()
    assert learner.best_length == min(steps)


def test_a_path_bound_runs_layout_plots_l_after_the_steps(bound_run, tmp_path):
    from ose_marl.viz.blueprint import BEST_LENGTH_TITLE

    path, _ = bound_run
    curves = ["return", "eliminated states", "threshold I(k)", "epsilon"]
    bars = tab_bars(path)
    assert (["steps per episode", BEST_LENGTH_TITLE, *curves], None) in bars
    entities = blueprint_entities(path)
    queries = [
        entities[f"{view}/ViewContents"]["ViewContents:query"]
        for view, columns in entities.items()
        if columns.get("ViewBlueprint:display_name") == [BEST_LENGTH_TITLE]
    ]
    assert queries == [["/metrics/robot_0/best_length"]]
    # A run that does not keep the best walk has no such tab.
    ose = tmp_path / "ose.rrd"
    train(replace_rule(bound_run[1].config, "ose"), recorder=RunRecorder(ose, record_steps=False))
    assert (["steps per episode", *curves], None) in tab_bars(ose)


def replace_rule(config: TrainConfig, rule: str) -> TrainConfig:
    from dataclasses import replace

    return replace(config, elimination=replace(config.elimination, rule=rule))


def test_an_experiment_shows_how_often_the_bound_cut_each_cell(tmp_path):
    from ose_marl.viz import record_experiment

    agents = ("robot_0",)
    grid = np.zeros((1, 3), dtype=np.int8)
    grid[0, 2] = Cell.GOAL
    at = np.array([[[0, 2, 0]], [[0, 0, 0]]], dtype=np.int64)  # run 0: cell 1 after episode 2
    codes = np.array([[[0, BY_PATH_BOUND, 0]], [[0, 0, 0]]], dtype=np.int8)
    label = "PathBound-Q(lambda)"
    table = pl.DataFrame(
        {
            "config": [label] * 6,
            "algorithm": ["Q(lambda)"] * 6,
            "elimination_start": [1] * 6,
            "run": [0, 0, 0, 1, 1, 1],
            "episode": [1, 2, 3, 1, 2, 3],
            "robot": ["robot_0"] * 6,
            "steps": [5, 4, 2] * 2,
            "reached_goal": [True] * 6,
        }
    )
    assert by_reason(at, codes, "path_bound").keys() == {"bounded"}
    path = record_experiment(
        path=tmp_path / "e.rrd", grid=grid, agents=agents, table=table,
        eliminated_at={label: at}, eliminated_by={label: codes}, rules={label: "path_bound"},
    )  # fmt: skip
    frequency = read_experiment(path).frequency["bounded"][label]["robot_0"]
    assert frequency[:, 0, 1].tolist() == [0.0, 0.5, 0.5]
    assert "0.5 cut by the path bound" in inspect_recording(path)


def test_a_real_path_bound_experiment_records_the_bounds_cuts_as_its_runs_made_them(tmp_path):
    from ose_marl.evaluation.intervals import Statistics
    from ose_marl.running.experiments import run_experiment
    from ose_marl.studies.runner import write_recording
    from ose_marl.viz import read_elimination_frequency
    from ose_marl.viz.run_statistics import elimination_frequency

    bound = EliminationConfig(rule="path_bound", path_bound=PathBoundConfig(slack=0))
    base = TrainConfig(map=TWO_WAYS, episodes=15, max_cycles=100)
    configs = [replace_config(base, EliminationConfig(enabled=False)), replace_config(base, bound)]
    result = run_experiment(
        configs, 3, engine="pettingzoo", keep_eliminations=True, progress=False, workers=1
    )
    path = tmp_path / "experiment.rrd"
    write_recording(result, configs, path, Statistics())  # what every study's --record calls
    label = configs[1].label
    bounded = read_elimination_frequency(path, "bounded")
    assert set(bounded) == {label}
    at, codes = result.eliminated_at[label], result.eliminated_by[label]
    cut = np.where(codes == BY_PATH_BOUND, at, 0)
    assert cut.any()  # not vacuous: the bound cut cells in these runs
    expected = elimination_frequency(cut, 15)[0].reshape(15, 5, 5)
    np.testing.assert_allclose(bounded[label]["robot_0"], expected, atol=1e-6)
    assert "cut by the path bound" in inspect_recording(path)


def replace_config(config: TrainConfig, elimination: EliminationConfig) -> TrainConfig:
    from dataclasses import replace

    return replace(config, elimination=elimination)
