"""Many independent runs of several configurations, with results on disk.

``run_experiment(configs, runs)`` runs every configuration ``runs`` times. Run ``i`` of every
configuration uses the seed ``config.seed + i``, so any single run can be repeated on its own with
``ose-marl train --seed <config.seed + i>`` (and the same other settings): it gives exactly that
run's rows of the episodes table, whichever engine, backend or number of workers produced them.

This module ties three parts together, each in its own module: the tasks and where they run
(:mod:`ose_marl.backends`), the output folder's life cycle (:mod:`ose_marl.folder`) and the
metrics (:mod:`ose_marl.metrics`). :func:`run_table1` adds the paper's protocol
(:mod:`ose_marl.paper`) and its report (:mod:`ose_marl.report`).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from tqdm import tqdm

from envs.maps import shortest_paths
from ose_marl.backends import ENGINES, Backend, LocalBackend, TaskResult, plan_tasks
from ose_marl.config import TrainConfig
from ose_marl.folder import ExperimentFolder, config_slug
from ose_marl.io import package_versions, write_atomic_text
from ose_marl.metrics import CONFIDENCE, WINDOW, summarize
from ose_marl.tables import EXPERIMENT_SCHEMA

#: What ``run_table1`` writes beside the experiment's own files.
TABLE1_FILES = ("table1.md", "figure6.png", "delta.png", "config.json")


class ExperimentInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_experiment`; the message says what was saved and how to resume."""


@dataclass
class ExperimentResult:
    """The long per-episode table, the per-configuration summary and the output folder (or None)."""

    table: pl.DataFrame
    """One row per (configuration, run, episode, robot): :data:`tables.EXPERIMENT_SCHEMA`."""
    summary: pl.DataFrame
    out: Path | None
    notes: list[str] = field(default_factory=list)
    """What the user should be told (e.g. a corrupt file that was re-run)."""
    eliminated_at: dict[str, np.ndarray] = field(default_factory=dict)
    """With ``keep_eliminations``: label -> ``(runs, robots, states)`` elimination episodes."""


def run_experiment(
    configs: Sequence[TrainConfig],
    runs: int,
    *,
    out: str | os.PathLike[str] | None = None,
    backend: Backend | None = None,
    workers: int | None = None,
    engine: str = "fast",
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    rel_tol: float = 0.05,
    abs_tol: float = 1.0,
    window: int = WINDOW,
    confidence: float = CONFIDENCE,
    keep_eliminations: bool = False,
) -> ExperimentResult:
    """Run every configuration ``runs`` times (run i with seed ``config.seed + i``).

    Parameters
    ----------
    configs
        The configurations, with distinct labels (``TrainConfig.label``: algorithm and elimination
        start); the tables keep this order.
    runs
        Independent runs per configuration, >= 1.
    out
        Output folder (see :mod:`ose_marl.folder`), or None to keep the results in memory only.
    backend, workers
        Where tasks run: a :class:`ose_marl.backends.Backend`, by default a
        :class:`~ose_marl.backends.LocalBackend` of ``workers`` processes (default: every core;
        1 runs in this process).
    engine
        ``fast`` (:func:`ose_marl.engine.run_batch`) or ``pettingzoo``
        (:func:`ose_marl.training.train` per run); both give the same tables.
    resume, force
        What to do with an output folder that already holds files: continue the same experiment,
        or remove its results and start over. Without either such a folder is refused.
    progress
        Show a progress bar over runs on stderr (only when stderr is a terminal).
    rel_tol, abs_tol, window, confidence
        Convergence tolerances, the excess window W and the intervals' confidence level of the
        summary (:func:`ose_marl.metrics.summarize`).
    keep_eliminations
        Also return when each state was eliminated (for experiment recordings); needs every
        configuration to run in this call (no ``resume``).

    With worker processes the workers are fresh interpreters (``spawn``), so a script that calls
    this must guard its top level with ``if __name__ == "__main__":``.

    Raises
    ------
    ValueError
        Bad arguments, or ``resume`` into a folder that holds a different experiment.
    FileExistsError
        ``out`` holds files and neither ``resume`` nor ``force`` was given.
    ExperimentInterrupted
        Ctrl-C; finished configurations are on disk.
    """
    configs = list(configs)
    _check_arguments(configs, runs, workers, engine, resume, force)
    if keep_eliminations and resume:
        raise ValueError("keep_eliminations needs every configuration run now: not with resume")
    backend = backend if backend is not None else LocalBackend(workers)
    settings = {
        "configs": [config.to_dict() for config in configs],
        "labels": [config.label for config in configs],
        "runs": runs,
        "engine": engine,
        "rel_tol": rel_tol,
        "abs_tol": abs_tol,
        "window": window,
        "confidence": confidence,
        "seeds": "run i of a configuration uses seed config.seed + i",
        "versions": package_versions(),
    }
    folder = None if out is None else ExperimentFolder(out, configs)
    done: dict[int, pl.DataFrame] = {}
    if folder is not None:
        folder.prepare(settings, resume=resume, force=force)
        if resume:
            done = folder.finished(runs)
    pending = [index for index in range(len(configs)) if index not in done]
    workers_hint = getattr(backend, "workers", None) or 1
    tasks = plan_tasks(
        configs, pending, runs, engine, workers_hint, keep_eliminations=keep_eliminations
    )
    collect = _Collector(configs, tasks, folder, done)
    bar = tqdm(
        total=len(pending) * runs, unit="run", desc="runs", disable=None if progress else True,
        file=sys.stderr, dynamic_ncols=True,
    )  # fmt: skip

    def on_result(result: TaskResult) -> None:
        collect(result)
        bar.update(result.task.n_runs)

    try:
        with bar:
            backend.run(tasks, on_result, bar.set_description)
    except KeyboardInterrupt:
        finished = f"interrupted: {collect.saved} of {len(configs)} configurations saved"
        if folder is None:
            raise ExperimentInterrupted(f"{finished}; nothing is kept (no output folder)") from None
        raise ExperimentInterrupted(
            f"{finished} in {folder.path}; run the same command again with --resume to finish "
            "the rest"
        ) from None
    table = pl.concat([done[index] for index in range(len(configs))])
    summary = summarize(
        table, rel_tol=rel_tol, abs_tol=abs_tol, window=window, confidence=confidence
    )
    if folder is not None:
        folder.save_tables(table, summary)
    return ExperimentResult(
        table,
        summary,
        None if folder is None else folder.path,
        [] if folder is None else folder.notes,
        {configs[index].label: array for index, array in collect.eliminated_at.items()},
    )


class _Collector:
    """Gathers task results; a configuration is assembled (and saved) when its last chunk is in."""

    def __init__(self, configs, tasks, folder, done: dict[int, pl.DataFrame]) -> None:
        self.configs = configs
        self.folder = folder
        self.done = done
        self.saved = len(done)
        self.remaining: dict[int, int] = {}
        for task in tasks:
            self.remaining[task.index] = self.remaining.get(task.index, 0) + 1
        self.chunks: dict[int, dict[int, TaskResult]] = {index: {} for index in self.remaining}
        self.eliminated_at: dict[int, np.ndarray] = {}

    def __call__(self, result: TaskResult) -> None:
        index = result.task.index
        self.chunks[index][result.task.first_run] = result
        self.remaining[index] -= 1
        if self.remaining[index] > 0:
            return
        chunks = self.chunks.pop(index)
        parts = [chunks[first] for first in sorted(chunks)]
        config = self.configs[index]
        self.done[index] = _config_frame(config, [part.table for part in parts])
        if parts[0].eliminated_at is not None:
            self.eliminated_at[index] = np.concatenate([part.eliminated_at for part in parts])
        if self.folder is not None:
            self.folder.save_config(config, self.done[index])
            self.saved += 1  # only once the atomic write has finished


def _check_arguments(
    configs: list[TrainConfig],
    runs: int,
    workers: int | None,
    engine: str,
    resume: bool,
    force: bool,
) -> None:
    if not configs:
        raise ValueError("run_experiment: no configurations given")
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise ValueError(f"runs={runs!r} is out of range: must be an integer >= 1")
    if workers is not None and (
        not isinstance(workers, int) or isinstance(workers, bool) or workers < 1
    ):
        raise ValueError(f"workers={workers!r} is out of range: must be an integer >= 1")
    if engine not in ENGINES:
        raise ValueError(f"engine={engine!r} is unknown: must be one of {', '.join(ENGINES)}")
    if resume and force:
        raise ValueError("resume and force exclude each other: resume continues, force starts over")
    labels = [config.label for config in configs]
    repeated = sorted({label for label in labels if labels.count(label) > 1})
    if repeated:
        raise ValueError(
            f"configurations must have distinct labels (algorithm and elimination start); "
            f"repeated: {', '.join(repeated)}"
        )


def _config_frame(config: TrainConfig, chunks: list[pl.DataFrame]) -> pl.DataFrame:
    """One configuration's rows in the experiment's columns, sorted by run and episode, robots in
    their order (robot_0, robot_1, ..., robot_10: as the engines give them, numbered)."""
    start = config.elimination.start if config.elimination.enabled else None
    lengths = shortest_paths(config.map)
    robots = [f"robot_{i}" for i in range(config.map.n_robots)]
    frame = pl.concat(chunks).select(
        pl.lit(config.label, pl.String).alias("config"),
        pl.lit(config.learner.algorithm, pl.String).alias("algorithm"),
        pl.lit(start, pl.Int64).alias("elimination_start"),
        pl.lit(config.baseline_label, pl.String).alias("baseline"),
        pl.all(),
        pl.col("robot")
        .replace_strict(robots, lengths.tolist(), return_dtype=pl.Int64)
        .alias("shortest_path"),
    )
    return (
        # A stable sort on the two integer keys: robots keep their order, and the string key
        # would have cost four times as much.
        frame.sort("run", "episode", maintain_order=True)
        .cast(EXPERIMENT_SCHEMA)
        .select(list(EXPERIMENT_SCHEMA))
    )


@dataclass
class Table1Result:
    """The experiment behind Table 1 and the report written from it."""

    experiment: ExperimentResult
    markdown: str


def run_table1(
    base: TrainConfig,
    runs: int,
    *,
    out: str | os.PathLike[str],
    rel_tol: float = 0.05,
    abs_tol: float = 1.0,
    window: int = WINDOW,
    confidence: float = CONFIDENCE,
    force: bool = False,
    **options: Any,
) -> Table1Result:
    """The paper's protocol on ``base``: :func:`run_experiment` of
    :func:`ose_marl.paper.paper_protocol`, then ``table1.md``, ``figure6.png``, ``delta.png``
    and ``config.json`` written into ``out`` beside the experiment's files. ``options`` go to
    :func:`run_experiment`."""
    from ose_marl.paper import paper_protocol
    from ose_marl.report import LAST_EPISODES, plot_delta, plot_figure6, table1_markdown

    configs = paper_protocol(base)
    out = Path(out)
    if force and out.is_dir():  # our own files only; run_experiment removes its own
        for name in TABLE1_FILES:
            (out / name).unlink(missing_ok=True)
    tolerances = {"rel_tol": rel_tol, "abs_tol": abs_tol}
    statistics = {"window": window, "confidence": confidence}
    result = run_experiment(
        configs, runs, out=out, force=force, **tolerances, **statistics, **options
    )
    episodes = base.episodes
    markdown = table1_markdown(
        result.summary, runs=runs, episodes=episodes, **tolerances, **statistics
    )
    write_atomic_text(out / "table1.md", markdown)
    plot_figure6(result.table, out / "figure6.png", **tolerances)
    plot_delta(result.summary, out / "delta.png", confidence=confidence)
    document = {
        "protocol": "paper Table 1 (SPEC section 4): q_lambda and sarsa_lambda, each as baseline "
        "and with OSE for elimination start p in 1, 3, 5, 7, 9, 11",
        "runs": runs,
        "episodes": episodes,
        "seed": base.seed,
        "seeds": "run i of every configuration uses seed + i",
        **tolerances,
        **statistics,
        "last": LAST_EPISODES,
        "engine": options.get("engine", "fast"),
        "configurations": [
            {
                "label": config.label,
                "file": f"configs/{config_slug(config)}.parquet",
                "config": config.to_dict(),
            }
            for config in configs
        ],
        "versions": package_versions(),
    }
    write_atomic_text(out / "config.json", json.dumps(document, indent=2) + "\n")
    return Table1Result(result, markdown)
