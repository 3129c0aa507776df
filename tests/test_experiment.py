"""run_experiment: seeds, tables, determinism across workers and engines, output folder, resume."""

from __future__ import annotations

import json
from dataclasses import replace

import polars as pl
import pytest

from ose_marl.config import EliminationConfig, TrainConfig
from ose_marl.learning.training import train
from ose_marl.running import backends
from ose_marl.running.experiments import ExperimentInterrupted, run_experiment
from ose_marl.running.folders import LOCK_FILE, config_slug
from ose_marl.running.records import configs_from
from ose_marl.tables import EXPERIMENT_SCHEMA, SUMMARY_SCHEMA

BASE = TrainConfig(episodes=5, seed=10)
OSE_3 = replace(BASE, elimination=EliminationConfig(start=3))
BASELINE = replace(BASE, elimination=EliminationConfig(enabled=False))
CONFIGS = [BASELINE, OSE_3]
RUNS = 3
ROBOTS = 3  # the paper map


def quiet(configs=CONFIGS, runs=RUNS, **options):
    return run_experiment(
        configs, runs, workers=options.pop("workers", 1), progress=False, **options
    )


@pytest.fixture(scope="module")
def reference():
    """The uninterrupted in-memory experiment every other variant must reproduce."""
    return quiet()


def test_run_i_uses_seed_plus_i_and_equals_train(reference):
    frame = reference.table.filter(config=OSE_3.label)
    assert frame["seed"].unique().sort().to_list() == [10, 11, 12]
    extra = ("config", "algorithm", "elimination_start", "baseline", "run", "seed", "shortest_path",
             "walled_off")  # fmt: skip
    run_2 = frame.filter(run=2).drop(extra)
    assert run_2.equals(train(OSE_3.with_seed(12)).table)


def test_tables_have_the_documented_columns_and_sizes(reference):
    episodes, summary = reference.table, reference.summary
    assert dict(episodes.schema) == EXPERIMENT_SCHEMA
    assert dict(summary.schema) == SUMMARY_SCHEMA
    assert episodes.group_by("config").len().sort("config").rows() == [
        (OSE_3.label, RUNS * 5 * ROBOTS),
        (BASELINE.label, RUNS * 5 * ROBOTS),
    ]
    assert summary["config"].to_list() == ["Q(lambda)", "OSE-Q(lambda) p=3"]
    assert summary["runs"].to_list() == [RUNS, RUNS]
    assert summary["elimination_start"].to_list() == [None, 3]
    # Rows in configuration order, then run, episode, robot.
    assert episodes["config"].unique(maintain_order=True).to_list() == [BASELINE.label, OSE_3.label]
    assert episodes.filter(config=BASELINE.label).select("run", "episode", "robot").rows()[:4] == [
        (0, 1, "robot_0"), (0, 1, "robot_1"), (0, 1, "robot_2"), (0, 2, "robot_0"),
    ]  # fmt: skip
    assert reference.out is None


def test_two_workers_give_the_same_tables_as_one(reference):
    parallel = quiet(workers=2)
    assert parallel.table.equals(reference.table)
    assert parallel.summary.equals(reference.summary)


def test_pettingzoo_engine_gives_the_same_tables_as_the_fast_one(reference):
    slow = quiet(runs=2, engine="pettingzoo")
    fast = reference.table.filter(pl.col("run") < 2)
    assert slow.table.equals(fast)


def test_output_folder_holds_every_table(tmp_path, reference):
    out = tmp_path / "exp"
    result = quiet(out=out)
    assert result.out == out
    assert pl.read_parquet(out / "episodes.parquet").equals(reference.table)
    assert pl.read_parquet(out / "summary.parquet").equals(reference.summary)
    for config in CONFIGS:
        stored = pl.read_parquet(out / "configs" / f"{config_slug(config)}.parquet")
        assert stored.equals(reference.table.filter(config=config.label))
    settings = json.loads((out / "experiment.json").read_text())
    assert settings["runs"] == RUNS and settings["engine"] == "fast"
    assert configs_from(settings) == CONFIGS  # each map named by its digest, its text once
    assert set(settings["versions"]) >= {"python", "numpy", "numba", "polars", "rerun-sdk"}
    assert not list(out.rglob("*.tmp"))


def test_slugs_name_the_algorithm_and_start():
    assert [config_slug(c) for c in CONFIGS] == ["q-lambda", "ose-q-lambda-p3"]


def test_non_empty_folder_is_refused_without_resume_or_force(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match=r"is not empty; pass --resume .* --force"):
        quiet(out=tmp_path)
    with pytest.raises(ValueError, match=r"holds no experiment.json"):
        quiet(out=tmp_path, resume=True)


def test_force_starts_over_and_keeps_foreign_files(tmp_path, reference):
    quiet(configs=[replace(OSE_3, elimination=EliminationConfig(start=7))], out=tmp_path)
    (tmp_path / "notes.txt").write_text("mine")
    quiet(out=tmp_path, force=True)
    assert sorted(p.name for p in (tmp_path / "configs").iterdir()) == [
        "ose-q-lambda-p3.parquet", "q-lambda.parquet",
    ]  # fmt: skip
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert pl.read_parquet(tmp_path / "episodes.parquet").equals(reference.table)


def test_resume_refuses_a_different_experiment(tmp_path):
    quiet(out=tmp_path)
    with pytest.raises(ValueError, match=r"different experiment \(runs: 3 there, 4 now\)"):
        quiet(runs=4, out=tmp_path, resume=True)
    with pytest.raises(ValueError, match=r"different experiment .labels"):
        quiet(configs=[OSE_3], out=tmp_path, resume=True)


def test_interrupted_experiment_keeps_finished_configs_and_resumes(
    tmp_path, monkeypatch, reference
):
    calls = []
    real = backends.run_task

    def interrupted_on_second(task):
        if task.config.label == OSE_3.label:
            raise KeyboardInterrupt
        calls.append(task.config.label)
        return real(task)

    monkeypatch.setattr(backends, "run_task", interrupted_on_second)
    with pytest.raises(ExperimentInterrupted) as caught:
        quiet(out=tmp_path)
    message = str(caught.value)
    assert message.startswith(f"interrupted: 1 of 2 configurations saved in {tmp_path}")
    assert "--resume" in message
    assert [p.name for p in (tmp_path / "configs").iterdir()] == ["q-lambda.parquet"]
    assert not (tmp_path / "episodes.parquet").exists()
    assert not list(tmp_path.rglob("*.tmp"))

    calls.clear()
    monkeypatch.setattr(
        backends, "run_task", lambda task: calls.append(task.config.label) or real(task)
    )
    resumed = quiet(out=tmp_path, resume=True)
    assert set(calls) == {OSE_3.label}  # the saved configuration is read back, not run again
    assert resumed.table.equals(reference.table)
    assert resumed.summary.equals(reference.summary)
    assert pl.read_parquet(tmp_path / "episodes.parquet").equals(reference.table)


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"configs": []}, "no configurations"),
        ({"runs": 0}, r"runs=0 is out of range: must be an integer >= 1"),
        ({"workers": 0}, r"workers=0 is out of range"),
        ({"engine": "gpu"}, r"engine='gpu' is unknown: must be one of fast, pettingzoo"),
        ({"resume": True, "force": True}, "exclude each other"),
        ({"configs": [OSE_3, OSE_3]}, r"distinct labels .*repeated: OSE-Q\(lambda\) p=3"),
    ],
)
def test_bad_arguments_are_refused_before_running(arguments, message):
    with pytest.raises(ValueError, match=message):
        quiet(**arguments)


def test_a_bad_map_is_refused_when_the_config_is_built():
    with pytest.raises(ValueError, match=r"unknown map '0x.G'"):
        replace(OSE_3, map="0x.G")


def test_paired_excess_tells_harm_from_no_effect():
    # Paper map, 40 runs: OSE that never eliminates (I0 = 1e9) equals the baseline run for run;
    # I0 = 4, h = 0 from p = 1 walls robots in (docs/reproduction.md) and wastes steps.
    base = TrainConfig(episodes=60, seed=0)
    configs = [
        replace(base, elimination=EliminationConfig(enabled=False)),
        replace(base, elimination=EliminationConfig(start=1, initial_threshold=1e9)),
        replace(base, elimination=EliminationConfig(start=1, initial_threshold=4.0)),
    ]
    summary = quiet(configs=configs, runs=40, workers=2).summary
    rows = {row["config"]: row for row in summary.iter_rows(named=True)}
    baseline, never, harmful = (rows[config.label] for config in configs)
    assert never["eliminated_per_robot"] == 0
    assert (never["delta_excess"], never["delta_excess_low"], never["delta_excess_high"]) == (
        0.0, 0.0, 0.0,
    )  # fmt: skip
    assert harmful["eliminated_per_robot"] > 0
    assert harmful["delta_excess_low"] > 0
    assert harmful["success_high"] < 1.0  # runs fail, and the Wilson interval says so
    assert baseline["delta_excess"] is None and baseline["excess_steps"] > 0
    low, high = baseline["convergence_episode_low"], baseline["convergence_episode_high"]
    assert low <= baseline["convergence_episode"] <= high
    assert baseline["success_low"] < 1.0 == baseline["success_high"] == baseline["success_rate"]


class WatchingBackend:
    """Runs tasks in this process and notes, at every result, whether the folder is locked."""

    workers = 1

    def __init__(self, out) -> None:
        self.out = out
        self.locked: list[bool] = []

    def run(self, tasks, on_result, on_status):
        for task in tasks:
            self.locked.append((self.out / LOCK_FILE).is_file())
            on_result(backends.run_task(task))


def test_the_folder_is_locked_while_the_experiment_runs_and_only_then(tmp_path, reference):
    backend = WatchingBackend(tmp_path)
    result = quiet(out=tmp_path, backend=backend)
    assert backend.locked and all(backend.locked)
    assert not (tmp_path / LOCK_FILE).exists()
    assert result.table.equals(reference.table)
