"""An experiment's unit of work: a :class:`Task` (one configuration, a chunk of its runs), how it
runs in one process (:func:`run_task`) and how an experiment is split into tasks
(:func:`plan_tasks`).

Every backend (:mod:`ose_marl.running.backends`' local pool, :mod:`ose_marl.running.ray_backend`)
imports this module and this module imports no backend, so the backends import no one in a circle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import polars as pl

from ose_marl.config import TrainConfig
from ose_marl.learning.hooks import NullRecorder

#: Tasks per worker the runs are split into, so that no worker idles while another finishes.
TASKS_PER_WORKER = 4
#: Largest chunk of runs in one fast-engine task (keeps the progress bar moving).
MAX_FAST_CHUNK = 200


@dataclass(frozen=True)
class Task:
    """Runs ``first_run .. first_run + n_runs - 1`` of configuration number ``index``."""

    index: int
    config: TrainConfig
    first_run: int
    n_runs: int
    engine: str
    keep_eliminations: bool = False
    """Also return, per run and robot, the episode each state was eliminated after."""
    threads: int = 1
    """Threads of the fast engine's kernel for these runs: 1 where a worker process or a
    cluster task is one core, every core where the runs are this process's only work."""


@dataclass
class TaskResult:
    """A task's rows (columns ``run, seed`` + the run table's) and, if asked, its eliminations."""

    task: Task
    table: pl.DataFrame
    eliminated_at: object | None = None
    """``(n_runs, n_robots, n_states)`` int64 numpy array, or None."""
    eliminated_by: object | None = None
    """With ``keep_eliminations``: ``(n_runs, n_robots, n_states)`` int8, why each state is in
    the final eliminated set (0 not, 1 OSE, 2 dead-end filling); else None."""


def run_task(task: Task) -> TaskResult:
    """Run one task in this process. Run ``i`` uses the seed ``config.seed + i``; the fast
    engine spreads the task's runs over ``task.threads`` threads. The table has the run table's
    columns, ``run, seed`` and ``walled_off`` (docs/semantics.md#walled-off, on each run's last
    episode)."""
    # Imported here so that a worker loads (and compiles) only the engine it runs.
    config = task.config
    seeds = [config.seed + run for run in range(task.first_run, task.first_run + task.n_runs)]
    if task.engine == "fast":
        from ose_marl.learning.engine import run_batch

        batch = run_batch(
            config,
            seeds,
            threads=task.threads,
            keep_tables=False,
            keep_eliminations=task.keep_eliminations,
        )
        table = batch.table().with_columns(pl.col("run") + task.first_run)
        table = _with_walled_off(table, config, batch.final_eliminated, task.first_run)
        reasons = batch.eliminated_by if task.keep_eliminations else None
        return TaskResult(task, table, batch.eliminated_at, reasons)
    from ose_marl.learning.training import train

    watchers = [_EliminationTimes() for _ in seeds]
    results = [
        train(config.with_seed(seed), recorder=w) for seed, w in zip(seeds, watchers, strict=True)
    ]
    table = pl.concat(
        [
            result.table.select(
                pl.lit(task.first_run + i, pl.Int64).alias("run"),
                pl.lit(seed, pl.Int64).alias("seed"),
                pl.all(),
            )
            for i, (seed, result) in enumerate(zip(seeds, results, strict=True))
        ]
    )
    final = np.stack(
        [np.stack([learner.eliminated for learner in r.learners.values()]) for r in results]
    )
    table = _with_walled_off(table, config, final, task.first_run)
    eliminated_at = reasons = None
    if task.keep_eliminations:
        eliminated_at = np.stack([watcher.eliminated_at for watcher in watchers])
        reasons = np.stack(
            [np.stack([learner.eliminated_by for learner in r.learners.values()]) for r in results]
        )
    return TaskResult(task, table, eliminated_at, reasons)


def _with_walled_off(
    table: pl.DataFrame, config: TrainConfig, eliminated: np.ndarray, first_run: int
) -> pl.DataFrame:
    """``table`` with the ``walled_off`` column (docs/semantics.md#walled-off): each robot's verdict
    from its final
    eliminated set ``eliminated (runs, robots, states)`` on the run's last episode, null on the
    others. The BFS runs on the true map, here on the evaluation side: no learner sees it."""
    from ose_marl.evaluation.walled_off import walled_off

    walled = walled_off(config.map, eliminated)
    n_runs, n_robots = walled.shape
    verdicts = pl.DataFrame(
        {
            "run": np.repeat(np.arange(first_run, first_run + n_runs, dtype=np.int64), n_robots),
            "episode": np.full(n_runs * n_robots, config.episodes, dtype=np.int64),
            "robot": [f"robot_{i}" for i in range(n_robots)] * n_runs,
            "walled_off": walled.reshape(-1),
        }
    )
    return table.join(verdicts, on=["run", "episode", "robot"], how="left", maintain_order="left")


class _EliminationTimes(NullRecorder):
    """The episode after which each robot's states were eliminated, as the engine records it."""

    def on_episode_end(self, episode, learners, rows) -> None:
        masks = np.stack([learner.eliminated for learner in learners.values()])
        if not hasattr(self, "eliminated_at"):
            self.eliminated_at = np.zeros(masks.shape, dtype=np.int64)
        self.eliminated_at[masks & (self.eliminated_at == 0)] = episode


def plan_tasks(
    configs: Sequence[TrainConfig],
    pending: Sequence[int],
    runs: int,
    engine: str,
    workers: int,
    *,
    keep_eliminations: bool = False,
) -> list[Task]:
    """Tasks for configurations ``pending`` (indices into ``configs``), enough to keep every
    worker busy: one run each through PettingZoo (its Python loop makes a single run a task's
    worth of work), chunks of up to :data:`MAX_FAST_CHUNK` runs through the fast engine."""
    if not pending:
        return []
    if engine == "pettingzoo":
        chunk = 1
    else:
        chunks_per_config = math.ceil(TASKS_PER_WORKER * workers / len(pending))
        chunk = min(MAX_FAST_CHUNK, math.ceil(runs / chunks_per_config))
    return [
        Task(index, configs[index], first, min(chunk, runs - first), engine, keep_eliminations)
        for index in pending
        for first in range(0, runs, chunk)
    ]
