"""The scaling study (ose_marl/studies/scaling.py): the rule, the ladder, readings, the relative paired
difference, the files it writes, and ``ose-marl scaling``."""

from __future__ import annotations

import polars as pl
import pytest

from ose_marl.cli import main
from ose_marl.config import EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.envs.maps import load_map
from ose_marl.studies.scaling import (
    FILES,
    LADDER,
    READINGS,
    SCALING_SCHEMA,
    parse_reading,
    relative_delta,
    run_scaling,
    rung_config,
    rung_configs,
)

# Two small worlds: the paper's, and a 6 x 6 open one (max_cycles 180) with two robots.
SMALL_LADDER = ("paper", "open-6x6-r2-s0")
RUNS = 3
SPEC = {"spec": {}}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("scaling")
    return run_scaling(SMALL_LADDER, RUNS, out=out, readings=SPEC, workers=1, progress=False)


def test_the_rule_keeps_the_papers_episodes_and_scales_max_cycles_with_the_cells():
    base = TrainConfig(seed=7, learner=LearnerConfig(alpha=0.2))
    paper = rung_config(load_map("paper"), base)
    assert (paper.episodes, paper.max_cycles) == (100, 500)  # the paper's own values
    large = rung_config(load_map("random-100x100-r32-s1"), base)
    assert (large.episodes, large.max_cycles) == (100, 50_000)
    assert (large.seed, large.learner.alpha, large.map.n_robots) == (7, 0.2, 32)


def test_the_default_ladder_climbs_from_the_paper_map_to_100_x_100_with_32_robots():
    worlds = [load_map(name) for name in LADDER]
    assert len(worlds) >= 5
    assert worlds[0].name == "paper" and worlds[0].n_robots == 3
    assert (worlds[-1].height, worlds[-1].width, worlds[-1].n_robots) == (100, 100, 32)
    assert {name.split("-")[0] for name in LADDER[1:]} == {"random", "rooms"}
    cells = [world.height * world.width for world in worlds]
    assert cells == sorted(cells)


def test_each_rung_has_both_algorithms_as_baseline_and_in_every_reading():
    readings = {"spec": {}, "visited": {"counters": "visited"}}
    configs = rung_configs(load_map("paper"), TrainConfig(), readings)
    assert [(config.label, reading) for config, reading in configs] == [
        ("Q(lambda)", None),
        ("OSE-Q(lambda) p=5", "spec"),
        ("OSE-Q(lambda) p=5 [counters=visited]", "visited"),
        ("SARSA(lambda)", None),
        ("OSE-SARSA(lambda) p=5", "spec"),
        ("OSE-SARSA(lambda) p=5 [counters=visited]", "visited"),
    ]
    assert all(config.max_cycles == 500 for config, _ in configs)


def test_readings_are_named_or_written_as_settings():
    assert parse_reading("protect-starts") == ("protect-starts", {"protect_starts": True})
    name, overrides = parse_reading("connectivity=8, protect_starts=true, initial_threshold=16")
    assert overrides == {"connectivity": 8, "protect_starts": True, "initial_threshold": 16.0}
    assert name == "connectivity=8, protect_starts=true, initial_threshold=16"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("best", r"reading 'best' is neither a named reading \(spec, visited"),
        ("speed=3", r"reading 'speed=3': unknown setting 'speed' \(known: start,"),
        ("connectivity=four", r"reading 'connectivity=four': connectivity='four' is not a int"),
        ("connectivity=5", r"'connectivity=5': elimination.connectivity=5 is out of range: must"),
        ("protect_starts=yes", r"protect_starts='yes' is not a bool"),
    ],
)
def test_a_bad_reading_is_refused_with_its_reason(text, message):
    with pytest.raises(ValueError, match=message):
        parse_reading(text)


def excess_rows(steps: list[int], shortest: int = 2) -> pl.DataFrame:
    """One robot, one episode per run: run i's excess is steps[i] - shortest."""
    runs = list(range(len(steps)))
    return pl.DataFrame(
        {"run": runs, "seed": runs, "episode": [1] * len(steps), "robot": ["robot_0"] * len(steps),
         "steps": steps, "shortest_path": [shortest] * len(steps)}
    )  # fmt: skip


def test_relative_delta_is_the_paired_mean_difference_over_the_baselines_excess():
    baseline = excess_rows([6, 10, 14])  # excess 4, 8, 12: mean 8
    variant = excess_rows([4, 8, 12])  # 2 fewer in every run: -2 / 8
    value, low, high = relative_delta(variant, baseline)
    assert value == pytest.approx(-0.25)
    assert low <= value <= high < 0
    assert relative_delta(baseline, baseline) == (0.0, 0.0, 0.0)


def test_relative_delta_refuses_runs_of_other_seeds():
    other = excess_rows([6, 10, 14]).with_columns(pl.col("seed") + 100)
    with pytest.raises(ValueError, match="other seeds"):
        relative_delta(other, excess_rows([6, 10, 14]))


def test_the_study_writes_one_row_per_rung_and_configuration(study):
    table = study.table
    assert dict(table.schema) == SCALING_SCHEMA
    # runs/: every configuration's experiment, so that a killed study resumes (issue 18).
    assert sorted(path.name for path in study.out.iterdir()) == sorted(
        [*FILES, "runs", "study.json"]
    )
    assert pl.read_parquet(study.out / "scaling.parquet").equals(table)
    assert table.select("map", "config", "reading").rows() == [
        ("paper", "Q(lambda)", None),
        ("paper", "OSE-Q(lambda) p=5", "spec"),
        ("paper", "SARSA(lambda)", None),
        ("paper", "OSE-SARSA(lambda) p=5", "spec"),
        ("open-6x6-r2-s0", "Q(lambda)", None),
        ("open-6x6-r2-s0", "OSE-Q(lambda) p=5", "spec"),
        ("open-6x6-r2-s0", "SARSA(lambda)", None),
        ("open-6x6-r2-s0", "OSE-SARSA(lambda) p=5", "spec"),
    ]
    assert table["free_cells"].unique(maintain_order=True).to_list() == [91, 36]
    assert table["max_cycles"].unique(maintain_order=True).to_list() == [500, 180]
    assert set(table["runs"].to_list()) == {RUNS}
    # 3 runs x 100 episodes x robots: every step of every robot is counted.
    assert (table["robot_steps"] >= RUNS * 100 * table["robots"]).all()
    assert (table["wall_seconds"] > 0).all()


def test_baselines_have_no_difference_and_ose_rows_have_intervals(study):
    baselines = study.table.filter(pl.col("reading").is_null())
    assert baselines["delta_excess"].null_count() == baselines.height
    assert baselines["eliminated_fraction"].null_count() == baselines.height
    ose = study.table.filter(pl.col("reading").is_not_null())
    for row in ose.iter_rows(named=True):
        assert row["delta_excess_low"] <= row["delta_excess"] <= row["delta_excess_high"]
        assert row["relative_delta_low"] <= row["relative_delta"] <= row["relative_delta_high"]
        assert 0 < row["eliminated_fraction"] < 1  # p = 5 eliminates within 100 episodes
        assert row["success_low"] <= row["success_rate"] <= row["success_high"]
        # Every robot of a successful run is at the goal: the share is at least the success.
        assert row["success_rate"] <= row["robots_at_goal"] <= 1


def test_the_report_shows_every_configuration_and_the_figure(study):
    text = (study.out / "scaling.md").read_text()
    assert text == study.markdown
    assert "![Relative paired excess difference" in text and "(scaling.png)" in text
    assert "max_cycles = 5 x H x W" in text
    for label in study.table["config"].unique().to_list():
        assert label in text
    assert text.count("- OSE (spec): ") == 2  # one verdict line per algorithm
    assert (study.out / "scaling.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_same_seeds_give_the_same_figures(study, tmp_path):
    again = run_scaling(SMALL_LADDER, RUNS, out=tmp_path, readings=SPEC, workers=2, progress=False)
    again = again.table
    timing = ["wall_seconds"]
    assert again.drop(timing).equals(study.table.drop(timing))


def test_an_existing_study_is_not_overwritten_without_force(study):
    before = (study.out / "scaling.parquet").read_bytes()
    with pytest.raises(FileExistsError, match="already holds a study .*--force"):
        run_scaling(SMALL_LADDER, RUNS, out=study.out, readings=SPEC, workers=1, progress=False)
    assert (study.out / "scaling.parquet").read_bytes() == before


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"ladder": []}, "the ladder is empty"),
        ({"runs": 1}, r"runs=1 is out of range: the intervals need an integer >= 2"),
        ({"readings": {}}, "no reading of OSE given"),
        ({"readings": {"a": {}, "b": {"start": 5}}}, "the readings a and b give the same"),
    ],
)
def test_bad_arguments_are_refused_before_anything_runs(tmp_path, arguments, message):
    options = {"ladder": SMALL_LADDER, "runs": RUNS, **arguments}
    with pytest.raises(ValueError, match=message):
        run_scaling(options.pop("ladder"), options.pop("runs"), out=tmp_path, **options)
    assert not list(tmp_path.iterdir())


def test_the_command_runs_the_study_and_refuses_a_bad_reading(tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["scaling", "--ladder", ",".join(SMALL_LADDER), "--runs", "2", "--out", str(out)]
    assert main([*argv, "--workers", "1", "--reading", "protect-starts"]) == 0
    printed = capsys.readouterr().out
    assert "OSE-Q(lambda) p=5 [protect_starts=True]" in printed
    assert f"wrote {out}/: scaling.parquet, scaling.md, scaling.png" in printed
    assert main([*argv, "--reading", "connectivity=5"]) == 2
    assert capsys.readouterr().err == (
        "ose-marl: error: reading 'connectivity=5': elimination.connectivity=5 is out of "
        "range: must be 4 or 8\n"
    )
    assert main(argv) == 2
    assert "already holds a study" in capsys.readouterr().err


def test_the_default_readings_are_the_specs_and_the_ablations_best():
    assert list(READINGS) == ["spec", "ablation-best"]
    assert parse_reading("spec") == ("spec", {})
    assert EliminationConfig(**parse_reading("spec")[1]) == EliminationConfig()
    best = EliminationConfig(**parse_reading("ablation-best")[1])
    assert (best.counters, best.connectivity, best.initial_threshold) == ("visited", 8, 8.0)
