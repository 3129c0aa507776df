"""Where an experiment's tasks run: this process, or a pool of worker processes.

An experiment is split into :class:`Task` s (one configuration, a chunk of its runs); a backend
runs them and hands each result to a callback as soon as it is in. Results do not depend on the
backend, its number of workers or the order tasks finish in: a task's rows depend only on its
configuration and run indices, and the experiment runner assembles them in a fixed order.

A backend is any object with ``run(tasks, on_result, on_status)`` as :class:`LocalBackend`:
the folder logic and the protocol (:mod:`ose_marl.experiment`, :mod:`ose_marl.paper`) never see
how tasks are scheduled, so another scheduler plugs in beside this one.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import polars as pl

from ose_marl.config import TrainConfig
from ose_marl.recording import NullRecorder

ENGINES = ("fast", "pettingzoo")

#: Tasks per worker the runs are split into, so that no worker idles while another finishes.
TASKS_PER_WORKER = 4
#: Largest chunk of runs in one fast-engine task (keeps the progress bar moving).
MAX_FAST_CHUNK = 50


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


@dataclass
class TaskResult:
    """A task's rows (columns ``run, seed`` + the run table's) and, if asked, its eliminations."""

    task: Task
    table: pl.DataFrame
    eliminated_at: object | None = None
    """``(n_runs, n_robots, n_states)`` int64 numpy array, or None."""


def run_task(task: Task) -> TaskResult:
    """Run one task in this process. Run ``i`` uses the seed ``config.seed + i``; the fast
    engine spreads the task's runs over numba's threads (``numba.set_num_threads``)."""
    # Imported here so that a worker loads (and compiles) only the engine it runs.
    config = task.config
    seeds = [config.seed + run for run in range(task.first_run, task.first_run + task.n_runs)]
    if task.engine == "fast":
        from ose_marl.engine import run_batch

        batch = run_batch(
            config, seeds, keep_tables=False, keep_eliminations=task.keep_eliminations
        )
        table = batch.table().with_columns(pl.col("run") + task.first_run)
        return TaskResult(task, table, batch.eliminated_at)
    from ose_marl.training import train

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
    eliminated_at = None
    if task.keep_eliminations:
        eliminated_at = np.stack([watcher.eliminated_at for watcher in watchers])
    return TaskResult(task, table, eliminated_at)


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
    worker busy: one run each through PettingZoo (a second per run), chunks of up to
    :data:`MAX_FAST_CHUNK` runs through the fast engine."""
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


class Backend(Protocol):
    """What the experiment runner needs of a scheduler."""

    def run(
        self,
        tasks: Sequence[Task],
        on_result: Callable[[TaskResult], None],
        on_status: Callable[[str], None],
    ) -> None:
        """Run every task; call ``on_result`` in this process as each finishes and
        ``on_status`` with short messages ("compiling on <node>") for the progress bar. On
        Ctrl-C, stop the outstanding tasks and re-raise KeyboardInterrupt."""


class LocalBackend:
    """``workers`` cores of this machine: the fast engine's tasks run in this process on
    ``workers`` threads, PettingZoo tasks in a pool of ``workers`` fresh worker processes (1
    runs them in this process)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1

    def run(
        self,
        tasks: Sequence[Task],
        on_result: Callable[[TaskResult], None],
        on_status: Callable[[str], None] = lambda message: None,
    ) -> None:
        if all(task.engine == "fast" for task in tasks):
            # The compiled kernel is parallel itself: its threads here start no interpreter and
            # load the kernel once, where every worker process paid for both again.
            import numba

            previous = numba.get_num_threads()
            numba.set_num_threads(min(self.workers, numba.config.NUMBA_NUM_THREADS))
            try:
                for task in tasks:
                    on_result(run_task(task))
            finally:
                numba.set_num_threads(previous)
            return
        if self.workers == 1 or len(tasks) <= 1:
            for task in tasks:
                on_result(run_task(task))
            return
        # spawn: a fresh interpreter per worker (forking a process that runs polars' and numba's
        # threads can deadlock); workers ignore Ctrl-C so that only this process handles it.
        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(
            min(self.workers, len(tasks)), mp_context=context, initializer=_ignore_sigint
        )
        try:
            futures = {pool.submit(run_task, task): task for task in tasks}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(finished, key=lambda f: futures[f].index):
                    on_result(future.result())
        except KeyboardInterrupt:
            _terminate_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """Stop the workers now, mid-task (Python >= 3.14 has a method; before, stop its processes)."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
