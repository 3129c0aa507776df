"""The dashboard and dead-end filling (docs/semantics.md#dead-end-filling): the eliminated mask tells OSE's cells from the
fill's (class ``style.FILLED``, its own colour and legend), the readers and ``inspect`` count both,
and an experiment recording shows how often each cell is filled by each episode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from rerun.chunk import RrdReader
from short_run import SHORT

from ose_marl.config import EliminationConfig, TrainConfig
from ose_marl.envs.core import Cell
from ose_marl.learning.rules.dead_end import BY_DEAD_END, BY_OSE
from ose_marl.learning.training import train
from ose_marl.viz import (
    RunRecorder,
    load_recording,
    paths,
    read_elimination_frequency,
    read_experiment,
    read_masks,
    record_experiment,
    style,
)
from ose_marl.viz.commands import elimination_summary, inspect_recording, robot_summary
from ose_marl.viz.config_runs import by_reason
from ose_marl.viz.run_statistics import elimination_frequency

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
    assert set(style.ELIMINATED_CLASSES) == {3, 4, 5, 6}  # 6: the path bound's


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


# --- experiment recordings: how often each cell is filled by episode k ---------------------------

OSE_LABEL = "OSE-Q(lambda) p=2"
BOTH = "OSE+DeadEnd-Q(lambda) p=2"


@pytest.fixture(scope="module")
def reason_inputs(experiment_inputs):
    """conftest's hand-checked experiment with its OSE configuration run with both rules: robot_0
    fills cell 0 (after episode 2, 3, 2 in runs 0, 1, 2) and OSE eliminates its cell 1 (run 1,
    episode 4); robot_1's cell 4 (the obstacle) is OSE's, its cell 2 filled (run 2, episode 3)."""
    grid, agents, table, eliminated_at = experiment_inputs
    table = table.with_columns(pl.col("config").replace(OSE_LABEL, BOTH))
    at = {"Q(lambda)": eliminated_at["Q(lambda)"], BOTH: eliminated_at[OSE_LABEL]}
    codes = np.zeros((3, 2, 6), dtype=np.int8)
    codes[:, 0, 0] = BY_DEAD_END
    codes[1, 0, 1] = BY_OSE
    codes[2, 1, 4], codes[2, 1, 2] = BY_OSE, BY_DEAD_END
    assert ((codes > 0) == (at[BOTH] > 0)).all()
    return grid, agents, table, at, {BOTH: codes}


def test_an_experiment_with_both_rules_shows_each_reasons_frequency(reason_inputs, tmp_path):
    grid, agents, table, at, codes = reason_inputs
    path = record_experiment(
        path=tmp_path / "x.rrd", grid=grid, agents=agents, table=table, eliminated_at=at,
        eliminated_by=codes, rules={BOTH: "ose+dead_end"},
    )  # fmt: skip
    filled = read_elimination_frequency(path, "filled")
    ose = read_elimination_frequency(path, "ose")
    assert set(filled) == set(ose) == {BOTH}
    np.testing.assert_allclose(filled[BOTH]["robot_0"][:, 0, 0], [0, 2 / 3, 1, 1])
    np.testing.assert_allclose(filled[BOTH]["robot_0"][:, 0, 1], [0, 0, 0, 0])
    np.testing.assert_allclose(ose[BOTH]["robot_0"][:, 0, 1], [0, 0, 0, 1 / 3])
    np.testing.assert_allclose(ose[BOTH]["robot_0"][:, 0, 0], [0, 0, 0, 0])
    np.testing.assert_allclose(filled[BOTH]["robot_1"][:, 0, 2], [0, 0, 1 / 3, 1 / 3])
    np.testing.assert_allclose(ose[BOTH]["robot_1"][:, 1, 1], [0, 1 / 3, 1 / 3, 1 / 3])
    # The reasons add up to "all runs", which stays as it was.
    every = read_elimination_frequency(path, "all")[BOTH]
    for robot in agents:
        np.testing.assert_allclose(filled[BOTH][robot] + ose[BOTH][robot], every[robot])
    experiment = read_experiment(path)
    assert "reasons" in property_columns(path)
    summary = describe_summary(path, BOTH)
    assert "| robot | filled by dead-end filling | by OSE |" in summary
    # robot_0 fills cell 0 in all 3 runs, OSE cuts its cell 1 in one; robot_1: 1 fill, 1 cut.
    assert "| robot_0 | 1.0 | 0.3 |" in summary and "| robot_1 | 0.3 | 0.3 |" in summary
    text = inspect_recording(path)
    assert "why cells were eliminated, by the last episode (mean per run and robot):" in text
    assert f"  {BOTH}: 0.7 filled by dead-end filling, 0.3 by OSE" in text
    assert experiment.frequency["filled"].keys() == {BOTH}


def describe_summary(path: Path, label: str) -> str:
    """The configuration's summary markdown, as recorded."""
    slug = paths.config_slug(label)
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/" + paths.summary_entity(slug):
            batch = chunk.to_record_batch()
            return batch.column("TextDocument:text")[-1].as_py()[0]
    raise AssertionError("no summary")


def test_a_dead_end_configuration_has_the_fill_layer_only(reason_inputs, tmp_path):
    grid, agents, table, at, codes = reason_inputs
    only_fill = {BOTH: np.where(codes[BOTH] > 0, BY_DEAD_END, 0).astype(np.int8)}
    path = record_experiment(
        path=tmp_path / "d.rrd", grid=grid, agents=agents, table=table, eliminated_at=at,
        eliminated_by=only_fill, rules={BOTH: "dead_end"},
    )  # fmt: skip
    assert read_elimination_frequency(path, "ose") == {}
    filled = read_elimination_frequency(path, "filled")[BOTH]
    every = read_elimination_frequency(path, "all")[BOTH]
    for robot in agents:
        np.testing.assert_array_equal(filled[robot], every[robot])


def test_an_ose_experiment_records_no_reason_layers(experiment):
    assert read_elimination_frequency(experiment, "filled") == {}
    assert read_elimination_frequency(experiment, "ose") == {}
    assert "reasons" not in property_columns(experiment)


def property_columns(path: Path) -> str:
    """The column names of the experiment's recording property, joined."""
    return " ".join(
        " ".join(chunk.to_record_batch().schema.names)
        for chunk in RrdReader(path).stream()
        if chunk.entity_path == "/__properties/experiment"
    )


def test_reasons_are_refused_when_missing_or_unknown(reason_inputs, tmp_path):
    grid, agents, table, at, codes = reason_inputs
    common = {"grid": grid, "agents": agents, "table": table, "eliminated_at": at}
    with pytest.raises(ValueError, match="eliminated_by lacks"):
        record_experiment(path=tmp_path / "a.rrd", rules={BOTH: "dead_end"}, **common)
    with pytest.raises(ValueError, match="unknown configuration"):
        record_experiment(path=tmp_path / "b.rrd", rules={"nope": "dead_end"}, **common)
    with pytest.raises(ValueError, match="must be one of"):
        record_experiment(path=tmp_path / "c.rrd", rules={BOTH: "both"}, **common)
    wrong = {BOTH: codes[BOTH][:2]}
    with pytest.raises(ValueError, match="has shape"):
        record_experiment(
            path=tmp_path / "d.rrd", rules={BOTH: "dead_end"}, eliminated_by=wrong, **common
        )


def fill_frequency_by_hand(at: np.ndarray, codes: np.ndarray, episodes: int) -> np.ndarray:
    """``(N, K, S)``: for each robot, episode k and cell, the share of runs whose cell was filled
    by dead-end filling after an episode <= k, counted run by run."""
    n_runs, n_robots, n_cells = at.shape
    out = np.zeros((n_robots, episodes, n_cells))
    for run in range(n_runs):
        for robot in range(n_robots):
            for cell in range(n_cells):
                if codes[run, robot, cell] == BY_DEAD_END:
                    out[robot, at[run, robot, cell] - 1 :, cell] += 1 / n_runs
    return out


def test_a_real_dead_end_experiment_records_the_fill_as_its_runs_did(tmp_path):
    from ose_marl.evaluation.intervals import Statistics
    from ose_marl.running.experiments import run_experiment
    from ose_marl.studies.runner import write_recording

    configs = [
        TrainConfig(map=MAZE, episodes=8, elimination=EliminationConfig(rule=rule, **ose))
        # OSE's settings where OSE runs (dead_end alone reads none of them: refused).
        for rule, ose in (("dead_end", {}), ("ose+dead_end", FAST_OSE), ("ose", FAST_OSE))
    ]
    result = run_experiment(
        configs, 4, engine="pettingzoo", keep_eliminations=True, progress=False, workers=1
    )
    path = tmp_path / "experiment.rrd"
    write_recording(result, configs, path, Statistics())  # what every study's --record calls
    filled = read_elimination_frequency(path, "filled")
    ose = read_elimination_frequency(path, "ose")
    dead_end, both, plain = (config.label for config in configs)
    assert set(filled) == {dead_end, both} and set(ose) == {both}
    assert plain in read_elimination_frequency(path, "all")  # OSE's: the three layers only
    grid_shape = configs[0].map.cell_grid().shape
    total = 0.0
    for label in (dead_end, both):
        at, codes = result.eliminated_at[label], result.eliminated_by[label]
        expected = fill_frequency_by_hand(at, codes, 8)
        recorded = filled[label]["robot_0"].reshape(8, -1)
        np.testing.assert_allclose(recorded, expected[0], atol=1e-6)
        total += recorded[-1].sum()
    assert total > 0  # the fill did fill cells in these runs
    by_ose = np.where(result.eliminated_by[both] == BY_OSE, result.eliminated_at[both], 0)
    np.testing.assert_allclose(
        ose[both]["robot_0"], elimination_frequency(by_ose, 8)[0].reshape(8, *grid_shape)
    )
    assert by_reason(result.eliminated_at[both], result.eliminated_by[both], "ose") == {}


def test_a_configuration_with_reasons_gets_wider_heatmaps_and_its_own_scale():
    from ose_marl.viz.blueprint import PANEL_GAP, ExperimentConfig, heatmap_view

    shape = (2, 3)
    plain = heatmap_view(ExperimentConfig("A", "a", "q_lambda", True, 3, 1), 2, shape)
    both = ExperimentConfig("B", "b", "q_lambda", True, 3, 1, ("filled", "ose"))
    wide = heatmap_view(both, 2, shape)
    assert plain.contents[-1] == "/scales/frequency/**"  # as before
    assert wide.contents == ["/configs/b/robots/**", "/configs/b/titles", "/configs/b/scale/**"]
    x_plain = plain.properties["VisualBounds2D"].range.as_arrow_array().to_pylist()[0]["x_range"]
    x_wide = wide.properties["VisualBounds2D"].range.as_arrow_array().to_pylist()[0]["x_range"]
    assert x_wide[1] - x_plain[1] == pytest.approx(2 * (shape[1] + PANEL_GAP))


@pytest.mark.parametrize(
    ("failed", "active"),
    [((0, 0, 0), "DeadEnd"), ((0, 2, 0), "OSE p=5"), ((0, 0, 1), "OSE+DeadEnd p=5")],
)
def test_the_experiment_opens_on_the_most_failed_runs_else_on_the_fill(failed, active):
    from ose_marl.viz.blueprint import ExperimentConfig, experiment_blueprint

    configs = [
        ExperimentConfig("DeadEnd", "deadend", "q_lambda", True, 3, failed[0], ("filled",)),
        ExperimentConfig("OSE p=5", "ose-p5", "q_lambda", True, 3, failed[1]),
        ExperimentConfig("OSE+DeadEnd p=5", "both", "q_lambda", True, 3, failed[2], REASONS),
    ]
    tabs = experiment_blueprint(configs, ("robot_0",), (2, 3), 4).root_container
    assert tabs.contents[tabs.active_tab].name == active
    # Without a configuration that fills, and without failed runs: the overview, as before.
    plain = experiment_blueprint(configs[1:2], ("robot_0",), (2, 3), 4).root_container
    assert plain.active_tab == 0 or configs[1].failed > 0


REASONS = ("filled", "ose")


def test_experiment_record_with_the_dead_end_rule_records_the_fill(tmp_path, capsys):
    from ose_marl.cli import main

    out = tmp_path / "exp"
    argv = [
        "experiment", "--runs", "2", "--episodes", "4", "--map", MAZE, "--rule", "dead_end",
        "--elimination-starts", "none,1", "--algorithms", "q_lambda", "--workers", "1",
        "--out", str(out), "--record",
    ]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    path = out / "experiment.rrd"
    filled = read_elimination_frequency(path, "filled")
    assert set(filled) == {"DeadEnd-Q(lambda)"} and read_elimination_frequency(path, "ose") == {}
    every = read_elimination_frequency(path, "all")["DeadEnd-Q(lambda)"]["robot_0"]
    np.testing.assert_array_equal(filled["DeadEnd-Q(lambda)"]["robot_0"], every)
    assert every[-1].sum() > 0  # the fill filled cells within 4 episodes
    assert "DeadEnd-Q(lambda): " in inspect_recording(path).split("why cells")[1]
