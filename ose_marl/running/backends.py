"""Where an experiment's tasks run: this process, or a pool of worker processes.

An experiment is split into :class:`~ose_marl.running.tasks.Task` s (one configuration, a chunk of
its runs; :mod:`ose_marl.running.tasks`, which imports no backend); a backend
runs them and hands each result to a callback as soon as it is in. Results do not depend on the
backend, its number of workers or the order tasks finish in: a task's rows depend only on its
configuration and run indices, and the experiment runner assembles them in a fixed order.

A backend is any object with ``run(tasks, on_result, on_status)`` as :class:`LocalBackend`:
the folder logic and the protocol (:mod:`ose_marl.running.experiments`,
:mod:`ose_marl.evaluation.published`) never see how tasks are scheduled, so another scheduler plugs
in beside this one, as :class:`ose_marl.running.ray_backend.RayBackend` does (:func:`make_backend`
builds either by name).
"""

from __future__ import annotations

import contextlib
import importlib.util
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import replace
from typing import Any, Protocol

from ose_marl.pids import DeferredInterrupt
from ose_marl.running.choices import BACKENDS, ENGINES

# The tasks live in ose_marl.running.tasks (which imports no backend); their names are offered here
# too.
from ose_marl.running.tasks import (
    MAX_FAST_CHUNK,
    TASKS_PER_WORKER,
    Task,
    TaskResult,
    plan_tasks,
    run_task,
)

__all__ = [
    "BACKENDS",
    "ENGINES",
    "MAX_FAST_CHUNK",
    "TASKS_PER_WORKER",
    "Backend",
    "LocalBackend",
    "Task",
    "TaskResult",
    "available_cores",
    "hold",
    "make_backend",
    "plan_tasks",
    "run_task",
]

#: How often a worker checks that its parent still runs.
ORPHAN_CHECK_SECONDS = 0.25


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
            # load the kernel once, where each worker process would pay for both again.
            tasks = [replace(task, threads=self.workers) for task in tasks]
            in_process = True
        on_result, compiling = _compiling_first(tasks, on_result, on_status)
        if compiling and not in_process:
            # The first task here, compiling once into numba's cache: the workers then load
            # the kernels from it, where each would compile them at the same time.
            with DeferredInterrupt() as interrupt:
                on_result(run_task(tasks[0]))
                interrupt.check()
            tasks = tasks[1:]
            in_process = len(tasks) <= 1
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


def _compiling_first(
    tasks: Sequence[Task],
    on_result: Callable[[TaskResult], None],
    on_status: Callable[[str], None],
) -> tuple[Callable[[TaskResult], None], bool]:
    """When the kernels that ``tasks`` run are not compiled yet (a cold numba cache), say so in
    one line on stderr, and ``compiling`` to ``on_status`` (the progress bar's description)
    until the first result is in: returns ``on_result`` wrapped to say ``runs`` then, and
    whether anything compiles."""
    from tqdm import tqdm

    from ose_marl.learning.compiling import announce_compiling, kernel_sets_of

    sets = kernel_sets_of(task.engine for task in tasks)
    eliminations = [task.config.elimination for task in tasks]

    def write(line: str) -> None:
        tqdm.write(line, sys.stderr)  # the line above a progress bar, not through it

    if not tasks or not announce_compiling(sets, write, eliminations):
        return on_result, False
    on_status("compiling")
    waiting = True

    def first_result_ends_compiling(result: TaskResult) -> None:
        nonlocal waiting
        if waiting:
            waiting = False
            on_status("runs")
        on_result(result)

    return first_result_ends_compiling, True


def hold(
    backend: Backend | None,
    *,
    start: bool = False,
    sample: Task | None = None,
    on_status: Callable[[str], None] | None = None,
) -> contextlib.AbstractContextManager[Any]:
    """Keep ``backend`` up over a block of several experiments (a study): its ``held()`` if it
    has one (:meth:`ose_marl.running.ray_backend.RayBackend.held` starts Ray once, not per
    experiment; with ``start`` before the block, so that no experiment's time includes it, and
    with ``sample``, a task like the block's, its workers started and their kernels loaded
    too, saying so to ``on_status``), else nothing to do."""
    held = getattr(backend, "held", None)
    if held is None:
        return contextlib.nullcontext(backend)
    return held(start=start, sample=sample, on_status=on_status)


def make_backend(name: str, *, workers: int | None = None, address: str | None = None) -> Backend:
    """The backend called ``name``: ``local`` (:class:`LocalBackend`) or ``ray``
    (:class:`ose_marl.running.ray_backend.RayBackend`, imported only then).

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
    from ose_marl.running.ray_backend import RayBackend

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
