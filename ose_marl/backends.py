"""Where an experiment's tasks run: this process, or a pool of worker processes.

An experiment is split into :class:`Task` s (one configuration, a chunk of its runs); a backend
runs them and hands each result to a callback as soon as it is in. Results do not depend on the
backend, its number of workers or the order tasks finish in: a task's rows depend only on its
configuration and run indices, and the experiment runner assembles them in a fixed order.

A backend is any object with ``run(tasks, on_result, on_status)`` as :class:`LocalBackend`:
the folder logic and the protocol (:mod:`ose_marl.experiment`, :mod:`ose_marl.paper`) never see
how tasks are scheduled, so another scheduler plugs in beside this one, as
:class:`ose_marl.ray_backend.RayBackend` does (:func:`make_backend` builds either by name).
"""

from __future__ import annotations

import importlib.util
import math
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
import polars as pl

from ose_marl.config import TrainConfig
from ose_marl.processes import DeferredInterrupt
from ose_marl.recording import NullRecorder

ENGINES = ("fast", "pettingzoo")
BACKENDS = ("local", "ray")

#: Tasks per worker the runs are split into, so that no worker idles while another finishes.
TASKS_PER_WORKER = 4
#: Largest chunk of runs in one fast-engine task (keeps the progress bar moving).
MAX_FAST_CHUNK = 200
#: How often a worker checks that its parent still runs.
ORPHAN_CHECK_SECONDS = 0.25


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
    columns, ``run, seed`` and ``walled_off`` (SPEC 4.2, on each run's last episode)."""
    # Imported here so that a worker loads (and compiles) only the engine it runs.
    config = task.config
    seeds = [config.seed + run for run in range(task.first_run, task.first_run + task.n_runs)]
    if task.engine == "fast":
        from ose_marl.engine import run_batch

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
    """``table`` with the ``walled_off`` column (SPEC 4.2): each robot's verdict from its final
    eliminated set ``eliminated (runs, robots, states)`` on the run's last episode, null on the
    others. The BFS runs on the true map, here on the evaluation side: no learner sees it."""
    from ose_marl.metrics import walled_off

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


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system tells it)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


class LocalBackend:
    """``workers`` cores of this machine: the fast engine's tasks run in this process on
    ``workers`` threads of its compiled kernel, PettingZoo tasks in a pool of ``workers`` fresh
    worker processes (1 runs them in this process).

    ``workers`` is capped at :func:`available_cores` (``requested`` keeps what was asked): the
    runs are CPU-bound, so more processes than cores only add start-up time and the memory of
    one more interpreter each (a few hundred MB), and results do not depend on the number.

    A worker ends as soon as its parent does, however the parent ended (``kill -9`` included).
    In this process, Ctrl-C is held while a task's compiled code runs and takes effect after it.
    """

    def __init__(self, workers: int | None = None) -> None:
        self.requested = workers
        self.workers = min(workers or available_cores(), available_cores())

    def run(
        self,
        tasks: Sequence[Task],
        on_result: Callable[[TaskResult], None],
        on_status: Callable[[str], None] = lambda message: None,
    ) -> None:
        in_process = self.workers == 1 or len(tasks) <= 1
        if all(task.engine == "fast" for task in tasks):
            # The compiled kernel is parallel itself: its threads here start no interpreter and
            # load the kernel once, where every worker process paid for both again.
            tasks = [replace(task, threads=self.workers) for task in tasks]
            in_process = True
        if in_process:
            with DeferredInterrupt() as interrupt:
                for task in tasks:
                    on_result(run_task(task))
                    interrupt.check()
            return
        # spawn: a fresh interpreter per worker (forking a process that runs polars' and numba's
        # threads can deadlock); workers ignore Ctrl-C so that only this process handles it.
        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(
            min(self.workers, len(tasks)),
            mp_context=context,
            initializer=_start_worker,
            initargs=(os.getpid(),),
        )
        try:
            futures = {pool.submit(run_task, task): task for task in tasks}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(finished, key=lambda f: futures[f].index):
                    on_result(future.result())
        except BaseException:  # Ctrl-C, or a result that could not be saved: stop now
            _terminate_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def make_backend(name: str, *, workers: int | None = None, address: str | None = None) -> Backend:
    """The backend called ``name``: ``local`` (:class:`LocalBackend`) or ``ray``
    (:class:`ose_marl.ray_backend.RayBackend`, imported only then).

    With ``ray``, ``address`` joins an existing cluster (``HOST:PORT`` or ``auto``) and is probed
    now, so that a wrong one fails before anything is written; without it a private Ray instance
    of ``workers`` CPUs is started when the tasks run.

    Raises
    ------
    ValueError
        An unknown name, ``address`` without ``ray``, a malformed address, or Ray not installed
        (the message says how to install it).
    ConnectionError
        Nothing that looks like a Ray cluster answers at ``address``.
    """
    if name not in BACKENDS:
        raise ValueError(f"backend {name!r} is unknown: must be one of {', '.join(BACKENDS)}")
    if name == "local":
        if address is not None:
            raise ValueError(
                "--address needs --backend ray: the local backend runs on this machine only"
            )
        return LocalBackend(workers)
    if importlib.util.find_spec("ray") is None:
        raise ValueError(
            "--backend ray needs Ray, which is not installed: pip install 'ose-marl[ray]'"
        )
    from ose_marl.ray_backend import RayBackend

    backend = RayBackend(workers, address)
    backend.check()
    return backend


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """Stop the workers now, mid-task (Python >= 3.14 has a method for it; else, its processes)."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()


def _start_worker(parent: int) -> None:
    """Every pool worker's initializer: Ctrl-C is the parent's to handle, and the worker exits
    when its parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watchdog = threading.Thread(
        target=_exit_when_orphaned, args=(parent,), name="exit-when-orphaned", daemon=True
    )
    watchdog.start()


def _exit_when_orphaned(parent: int) -> None:
    """Exit this process once ``parent`` has ended (the system then gives it another parent).

    Without this a worker whose parent was killed waits forever for tasks that never come. It
    polls because there is nothing portable to wait on; while a task's compiled code holds the
    interpreter, the check waits for the task to end.
    """
    while os.getppid() == parent:
        time.sleep(ORPHAN_CHECK_SECONDS)
    os._exit(1)
