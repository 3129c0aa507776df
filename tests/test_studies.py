"""The study layer's runner (ose_marl.studies.runner) and table1 on it (issue 18)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np
import polars as pl
import pytest

from ose_marl.cli import main
from ose_marl.config import TrainConfig
from ose_marl.evaluation.intervals import Statistics
from ose_marl.running.experiments import Plan, run_checked
from ose_marl.running.folders import LOCK_FILE
from ose_marl.running.tasks import Task
from ose_marl.studies import Phase, StudyContext, run_study
from ose_marl.studies.table1 import FILES, Table1

TINY = TrainConfig(episodes=3, map="corridor")


@dataclass
class Probe:
    """A study of two configurations whose report looks at the folder while it is written."""

    configs: list
    files: tuple[str, ...] = ("probe.txt",)
    seen: dict | None = None

    def configurations(self):
        return self.configs

    def labels(self):
        return None

    def groups(self):
        return None

    def report(self, result, context: StudyContext):
        lock = json.loads((context.out / LOCK_FILE).read_text())
        self.seen = {"pid": lock["pid"], "statistics": context.statistics, "runs": context.runs}
        (context.out / "probe.txt").write_text("ok\n")
        return result.summary.height


def two_configs():
    return [TINY.override({"elimination.enabled": False}), TINY]


def test_the_runner_holds_the_lock_over_the_report_and_hands_it_the_statistics(tmp_path):
    study = Probe(two_configs())
    statistics = Statistics(confidence=0.8, resamples=100)
    result = run_study(study, 3, out=tmp_path, workers=1, progress=False, statistics=statistics)
    assert result.report == 2
    assert study.seen == {"pid": os.getpid(), "statistics": statistics, "runs": 3}
    assert not (tmp_path / LOCK_FILE).exists()
    settings = json.loads((tmp_path / "experiment.json").read_text())
    assert settings["confidence"] == 0.8 and settings["bootstrap_resamples"] == 100
    assert "probe.txt" in settings["files"]


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"runs": 0}, "runs=0 is out of range"),
        ({"engine": "warp"}, "engine='warp' is unknown"),
        ({"record": "x/y.rrd"}, "the recording's file name, without a folder"),
        ({"resume": True, "record": "a.rrd"}, "not with resume"),
    ],
)
def test_mistakes_are_refused_before_the_folder_is_made(tmp_path, options, message):
    runs = options.pop("runs", 2)
    with pytest.raises(ValueError, match=message):
        run_study(Probe(two_configs()), runs, out=tmp_path / "out", progress=False, **options)
    assert not (tmp_path / "out").exists()


def test_an_unwritable_folder_is_refused_before_any_run(monkeypatch):
    def no_runs(*args, **kwargs):
        raise AssertionError("a run started")

    monkeypatch.setattr("ose_marl.studies.runner.run_checked", no_runs)
    with pytest.raises(OSError, match="/proc/x"):
        run_study(Probe(two_configs()), 2, out="/proc/x", progress=False)


@dataclass
class TwoPhases:
    """A study of two phases: ``first`` up front; ``second``, timed, once ``first`` has run, on
    the seeds after the first's (as ablation's confirmation), with a label it may get wrong."""

    second_label: str = "second"
    files: tuple[str, ...] = ("report.txt",)
    declared: list | None = None

    def phases(self, results):
        self.declared = [*(self.declared or []), sorted(results)]
        if "first" not in results:
            return [Phase("first", Plan(two_configs()))]
        later = Plan([TINY.with_seed(2)], [self.second_label], timed=True)
        return [Phase("first", Plan(two_configs())), Phase("runs/second", later)]

    def report(self, results, context: StudyContext):
        (context.out / "report.txt").write_text(" ".join(results) + "\n")
        return {folder: result.table["seed"].unique().sort().to_list()
                for folder, result in results.items()}  # fmt: skip


def test_a_study_of_phases_runs_each_in_its_folder_under_one_lock(tmp_path):
    study = TwoPhases()
    result = run_study(study, 2, out=tmp_path, workers=1, progress=False)
    # Asked again after each round until nothing new is declared.
    assert study.declared == [[], ["first"], ["first", "runs/second"]]
    assert result.report == {"first": [0, 1], "runs/second": [2, 3]}
    assert (tmp_path / "report.txt").read_text() == "first runs/second\n"
    for folder in ("first", "runs/second"):
        assert json.loads((tmp_path / folder / "experiment.json").read_text())["runs"] == 2
    measured = json.loads((tmp_path / "runs" / "second" / "measures.json").read_text())
    assert list(measured) == ["second"] and measured["second"]["wall_seconds"] > 0
    assert result.phases["runs/second"].measures == measured
    assert not (tmp_path / LOCK_FILE).exists()
    # The report's files are the study's: refused without --resume or --force; resumed, the
    # timed configuration is read back with the time it took.
    with pytest.raises(FileExistsError, match=r"already holds a study \(report.txt\)"):
        run_study(TwoPhases(), 2, out=tmp_path, workers=1, progress=False)
    again = run_study(TwoPhases(), 2, out=tmp_path, workers=1, progress=False, resume=True)
    assert again.phases["runs/second"].measures == measured


def test_a_phase_declared_later_is_checked_before_it_runs(tmp_path, monkeypatch):
    runs = []
    real = run_checked

    def counted(checked, out):
        runs.append(checked.plan)
        return real(checked, out)

    monkeypatch.setattr("ose_marl.studies.runner.run_checked", counted)
    with pytest.raises(ValueError, match="too long for a file name"):
        run_study(TwoPhases("x" * 300), 2, out=tmp_path, workers=1, progress=False)
    assert len(runs) == 1  # the first phase ran; the second was refused before its run
    assert not (tmp_path / "runs").exists()


def test_a_study_declared_for_other_runs_is_refused_before_the_folder(tmp_path):
    """Ablation's held-out seeds start after its declared R: run with another R, the
    confirmation would reuse the selection's seeds."""
    from ose_marl.studies.ablation import Ablation, settings

    study = Ablation(TINY, 4, tuple(settings(["spec"], [8.0], [0.0])))
    with pytest.raises(ValueError, match="declared for runs=4"):
        run_study(study, 6, out=tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def test_table1_is_a_declaration_of_fourteen_configurations_and_four_files():
    study = Table1(TINY)
    assert len(study.configurations()) == 14 and study.files == FILES


def test_table1_records_with_the_commands_statistics(tmp_path, capsys):
    from ose_marl.viz import read_experiment
    from ose_marl.viz.run_statistics import bootstrap_generator, mean_curve_interval

    out = tmp_path / "t1"
    argv = ["table1", "--runs", "4", "--episodes", "11", "--map", "corridor", "--workers", "1",
            "--out", out, "--record", "--confidence", "0.95"]  # fmt: skip
    assert main([str(arg) for arg in argv]) == 0
    assert f"wrote the experiment recording {out / 'table1.rrd'}" in capsys.readouterr().out
    table = pl.read_parquet(out / "episodes.parquet")
    label = "Q(lambda)"
    rows = table.filter(pl.col("config") == label)
    per_run = (
        (rows.group_by("run", "episode").agg(pl.col("steps").mean()).sort("run", "episode"))[
            "steps"
        ]
        .to_numpy()
        .reshape(4, 11)
    )
    _, low, _ = mean_curve_interval(
        per_run, bootstrap_generator(label), Statistics(confidence=0.95)
    )
    curves = read_experiment(out / "table1.rrd").learning_curves
    recorded = curves.filter(pl.col("config") == label).sort("episode")["low"].to_numpy()
    np.testing.assert_allclose(recorded, low, rtol=1e-6)


def test_a_held_ray_backend_is_started_and_left_once_per_study(monkeypatch):
    """Regression: ``scaling --backend ray`` started a private Ray instance per configuration
    (here Ray itself is a stand-in: what is counted is the starts and stops)."""
    from ose_marl.running.backends import hold
    from ose_marl.running.ray_backend import RayBackend

    backend = RayBackend(1)
    events = []

    class FakeRay:
        class Runtime:
            gcs_address = "x"

        @classmethod
        def get_runtime_context(cls):
            return cls.Runtime()

    def connect():
        if backend._ray is None:
            events.append("start")
            backend._ray = FakeRay()

    def close():
        if backend._ray is not None:
            events.append("stop")
            backend._ray = None

    monkeypatch.setattr(backend, "_connect", connect)
    monkeypatch.setattr(backend, "close", close)
    monkeypatch.setattr(backend, "_usable_nodes", lambda: [{"Resources": {"CPU": 1}}])
    monkeypatch.setattr(backend, "_prepare_nodes", lambda *args: None)
    monkeypatch.setattr(backend, "_run_tasks", lambda *args: events.append("run"))
    task = Task(0, TINY, 0, 1, "fast")
    backend.run([task], lambda result: None)
    backend.run([task], lambda result: None)
    assert events == ["start", "run", "stop", "start", "run", "stop"]
    events.clear()
    with hold(backend, start=True):
        assert events == ["start"]
        backend.run([task], lambda result: None)
        backend.run([task], lambda result: None)
    assert events == ["start", "run", "run", "stop"]


def test_scaling_holds_its_backend_over_the_study(tmp_path, monkeypatch):
    held = []

    class Backend:
        workers = 1

        def held(self, *, start=False, sample=None, on_status=None):
            import contextlib

            held.append((start, sample.config.map.name, sample.engine))
            return contextlib.nullcontext(self)

        def run(self, tasks, on_result, on_status=lambda message: None):
            from ose_marl.running.tasks import run_task

            for task in tasks:
                on_result(run_task(task))

    from ose_marl.studies.scaling import run_scaling

    run_scaling(["corridor"], 2, out=tmp_path, readings={"spec": {}}, backend=Backend(),
                progress=False)  # fmt: skip
    assert held == [(True, "corridor", "fast")]


def test_the_source_fingerprint_needs_no_top_level_envs(tmp_path):
    """Regression: ray_backend hashed a top-level package ``envs``, importable only from the
    repository's root since envs/ installs as ose_marl.envs: ``--backend ray`` run anywhere else
    ended in ModuleNotFoundError."""
    import subprocess
    import sys

    code = "from ose_marl.running.ray_backend import source_fingerprint; print(len(source_fingerprint()))"
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == "64\n"


def test_sweep_records_like_every_study(tmp_path, capsys):
    grid = tmp_path / "grid.toml"
    grid.write_text(
        'runs = 3\nbaselines = true\n[base]\nepisodes = 3\nmap = "corridor"\n'
        "[grid]\nelimination.initial_threshold = [8, 16]\n"
    )
    out = tmp_path / "out"
    argv = ["sweep", grid, "--workers", "1", "--out", out, "--record", "--confidence", "0.95"]
    assert main([str(arg) for arg in argv]) == 0
    assert f"wrote the experiment recording {out / 'sweep.rrd'}" in capsys.readouterr().out
    from ose_marl.viz import read_experiment

    recorded = read_experiment(out / "sweep.rrd")
    assert len(recorded.configs) == 3


def test_a_recording_of_several_maps_is_refused_before_any_run(tmp_path):
    configs = [TINY, TINY.override({"map": "paper"})]

    class TwoMaps(Probe):
        def labels(self):
            return ["on corridor", "on paper"]

    with pytest.raises(ValueError, match="--record draws one map"):
        run_study(TwoMaps(configs), 2, out=tmp_path / "out", record="x.rrd")
    assert not (tmp_path / "out").exists()


def test_each_phase_is_checked_once_then_run_without_checking_again(tmp_path, monkeypatch):
    """One pass down: the runner checks a phase's configurations and memory once, before the
    folder, and runs the checked experiment as it is (no second check inside the run)."""
    from ose_marl.running import experiments

    calls = {"configs": [], "memory": []}
    check_configs, check_memory_of = experiments.check_configs, experiments.check_memory_of

    def counted_configs(configs):
        calls["configs"].append(len(configs))
        return check_configs(configs)

    def counted_memory(configs, *args):
        calls["memory"].append(len(configs))
        return check_memory_of(configs, *args)

    monkeypatch.setattr(experiments, "check_configs", counted_configs)
    monkeypatch.setattr(experiments, "check_memory_of", counted_memory)
    result = run_study(TwoPhases(), 2, out=tmp_path, workers=1, progress=False)
    # first (2 configurations), declared up front and again with the second: checked once;
    # the second (1 configuration), checked once it was declared.
    assert calls == {"configs": [2, 1], "memory": [2, 1]}
    assert sorted(result.phases) == ["first", "runs/second"]
