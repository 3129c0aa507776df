"""Many independent runs of several configurations, with results on disk.

``run_experiment(configs, runs)`` runs every configuration ``runs`` times. Run ``i`` of every
configuration uses the seed ``config.seed + i``, so any single run can be repeated on its own with
``ose-marl train --seed <config.seed + i>`` (and the same other settings): it gives exactly that
run's rows of the episodes table, whichever engine, backend or number of workers produced them.

This module ties three parts together, each in its own module: the tasks and where they run
(:mod:`ose_marl.running.tasks`, :mod:`ose_marl.running.backends`), the output folder's life cycle
(:mod:`ose_marl.running.folders`) and the metrics (:mod:`ose_marl.evaluation.metrics`); the checks
of its arguments are in :mod:`ose_marl.running.experiment_checks`. The studies, Table 1 among
them (:mod:`ose_marl.studies`), run on top of it.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from tqdm import tqdm

from ose_marl.atomic import package_versions, write_atomic_text
from ose_marl.config import TrainConfig
from ose_marl.envs.maps import shortest_paths
from ose_marl.evaluation.intervals import Statistics
from ose_marl.evaluation.summary import summarize
from ose_marl.learning import memory
from ose_marl.pids import interrupt_behind
from ose_marl.running.backends import Backend, LocalBackend
from ose_marl.running.experiment_checks import check_arguments, check_configs, check_options
from ose_marl.running.folders import ExperimentFolder
from ose_marl.running.records import configs_record
from ose_marl.running.tasks import TaskResult, plan_tasks
from ose_marl.tables import EXPERIMENT_SCHEMA

#: A timed plan's file (in the output folder): label -> what its configuration measured.
MEASURES_FILE = "measures.json"


@dataclass(frozen=True)
class Plan:
    """What one experiment runs, as a study declares it: the configurations, their names and
    baseline groups, the files written beside the experiment's, and whether each configuration
    is timed on its own.

    A plain list of configurations is the plan ``Plan(configs)``.
    """

    configs: Sequence[TrainConfig]
    labels: Sequence[str] | None = None
    """The configurations' names, distinct (default: ``TrainConfig.label``, which names the
    algorithm, the elimination start and every non-default setting): the ``config`` column,
    the file names, what resume compares."""
    groups: Sequence[int] | None = None
    """A group number per configuration: each group is summarized on its own, and a variant's
    baseline is the baseline of its group (a sweep's grid points that share their other
    settings). Default: one group, whose summary is in Table 1's order; with groups, the
    summary keeps the configurations' order."""
    files: Sequence[str] = ()
    """Files (relative to the output folder) the caller writes there beside the experiment's,
    listed in ``experiment.json`` so that a later ``force`` removes them too."""
    timed: bool = False
    """Run the configurations one at a time, each timed on its own (its wall seconds): the
    backend runs one configuration's runs at once, so that a time measures that configuration
    only. With an output folder the times are kept in :data:`MEASURES_FILE`, so that a resumed
    experiment reports the times its configurations took when they ran."""
    measure: Callable[[TrainConfig, np.ndarray | None], Mapping[str, Any]] | None = None
    """With ``timed``: what else to keep of a configuration while its runs are in memory, from
    its elimination episodes (``(runs, robots, states)``, or None without elimination), as
    JSON values beside its time (a resumed experiment has no elimination episodes of the
    configurations it reads back)."""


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
    eliminated_by: dict[str, np.ndarray] = field(default_factory=dict)
    """With ``keep_eliminations``: label -> ``(runs, robots, states)`` int8, why each state is
    in the final eliminated set (0 not, 1 OSE, 2 dead-end filling;
    docs/semantics.md#elimination-rules)."""
    measures: dict[str, dict[str, Any]] = field(default_factory=dict)
    """With a timed plan: label -> ``{"wall_seconds": ..., **plan.measure(...)}``."""


def run_experiment(
    configs: Sequence[TrainConfig] | Plan,
    runs: int,
    *,
    out: str | os.PathLike[str] | None = None,
    backend: Backend | None = None,
    workers: int | None = None,
    engine: str = "fast",
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    statistics: Statistics | None = None,
    keep_eliminations: bool = False,
) -> ExperimentResult:
    """Run every configuration ``runs`` times (run i with seed ``config.seed + i``).

    Parameters
    ----------
    configs
        The configurations, with distinct labels (the tables keep this order), or a
        :class:`Plan` of them that names them, groups them, times them or lists the caller's
        files beside the experiment's.
    runs
        Independent runs per configuration, >= 1.
    out
        Output folder (see :mod:`ose_marl.running.folders`), or None to keep the results in memory
        only.
    backend, workers
        Where tasks run: a :class:`ose_marl.running.backends.Backend`, by default a
        :class:`~ose_marl.running.backends.LocalBackend` of ``workers`` processes (default, and at
        most: every core this process may use; 1 runs in this process).
    engine
        ``fast`` (:func:`ose_marl.learning.engine.run_batch`) or ``pettingzoo``
        (:func:`ose_marl.learning.training.train` per run); both give the same tables.
    resume, force
        What to do with an output folder that already holds files: continue the same experiment,
        or remove its results and start over. Without either such a folder is refused.
    progress
        Show a progress bar over runs on stderr (only when stderr is a terminal).
    statistics
        How the summary estimates (:class:`ose_marl.evaluation.intervals.Statistics`: convergence
        tolerances, the excess window W, the intervals' confidence level, resamples and seed;
        default: the defaults), for :func:`ose_marl.evaluation.summary.summarize`.
    keep_eliminations
        Also return when each state was eliminated (for experiment recordings); needs every
        configuration to run in this call (no ``resume``).

    The output folder is used by one process at a time
    (:class:`ose_marl.running.folders.FolderLock`).

    With worker processes the workers are fresh interpreters (``spawn``), so a script that calls
    this must guard its top level with ``if __name__ == "__main__":``.

    Raises
    ------
    ValueError
        Bad arguments, or ``resume`` into a folder that holds a different experiment.
    FileExistsError
        ``out`` holds files and neither ``resume`` nor ``force`` was given.
    ose_marl.running.folders.FolderInUseError
        Another running process uses ``out``.
    OSError
        A file could not be written (it is named; finished configurations are on disk).
    ExperimentInterrupted
        Ctrl-C; finished configurations are on disk.
    """
    return run_checked(
        check_run(
            configs, runs, backend=backend, workers=workers, engine=engine, resume=resume,
            force=force, progress=progress, statistics=statistics,
            keep_eliminations=keep_eliminations,
        ),
        out,
    )  # fmt: skip


@dataclass(frozen=True)
class CheckedExperiment:
    """An experiment whose arguments :func:`check_run` has checked and completed (the
    statistics and backend filled in, memory checked against a backend on this machine):
    :func:`run_checked` runs it without checking again."""

    plan: Plan
    configs: list[TrainConfig]
    labels: list[str]
    runs: int
    statistics: Statistics
    backend: Backend
    engine: str
    resume: bool
    force: bool
    progress: bool
    keep_eliminations: bool
    before_runs: Callable[[], None] | None = None
    """Called once the output folder has passed every check, before the first run (a study's
    runner prints its estimate there, so that a refused folder stays one line)."""


def run_checked(checked: CheckedExperiment, out: str | os.PathLike[str] | None) -> ExperimentResult:
    """Run an experiment :func:`check_run` has checked into ``out`` (None: in memory only): what
    :func:`run_experiment` does after its checks."""
    plan, configs, labels, runs = checked.plan, checked.configs, checked.labels, checked.runs
    statistics, backend, engine = checked.statistics, checked.backend, checked.engine
    resume, force, progress = checked.resume, checked.force, checked.progress
    keep_eliminations = checked.keep_eliminations
    groups = plan.groups
    settings = _settings(configs, labels, runs, engine, statistics, groups)
    baselines = _baseline_labels(configs, labels, groups)
    files = (*plan.files, MEASURES_FILE) if plan.timed else tuple(plan.files)
    folder = None if out is None else ExperimentFolder(out, configs, files, labels)
    with contextlib.nullcontext() if folder is None else folder.locked():
        done, measures = _prepared(folder, plan, settings, runs, labels, resume, force)
        if checked.before_runs is not None:
            checked.before_runs()
        pending = [index for index in range(len(configs)) if index not in done]
        workers_hint = getattr(backend, "workers", None) or 1
        tasks = plan_tasks(
            configs, pending, runs, engine, workers_hint,
            keep_eliminations=keep_eliminations or plan.measure is not None,
        )  # fmt: skip
        collect = _Collector(configs, labels, baselines, tasks, folder, done)
        bar = tqdm(
            total=len(pending) * runs, unit="run", desc="runs", disable=None if progress else True,
            file=sys.stderr, dynamic_ncols=True,
        )  # fmt: skip

        def on_result(result: TaskResult) -> None:
            collect(result)
            bar.update(result.task.n_runs)

        with _failures_named(collect, folder):
            with bar:
                if plan.timed:
                    _run_timed(plan, tasks, backend, on_result, bar.set_description, collect,
                               labels, measures, folder, keep_eliminations)  # fmt: skip
                else:
                    backend.run(tasks, on_result, bar.set_description)
            table = pl.concat([done[index] for index in range(len(configs))])
            summary = _summary(table, labels, groups, statistics=statistics)
            if folder is not None:
                folder.save_tables(table, summary)
    kept = range(len(configs)) if keep_eliminations else ()
    return ExperimentResult(
        table,
        summary,
        None if folder is None else folder.path,
        [] if folder is None else folder.notes,
        {labels[i]: collect.eliminated_at[i] for i in kept if i in collect.eliminated_at},
        {labels[i]: collect.eliminated_by[i] for i in kept if i in collect.eliminated_by},
        {label: measures[label] for label in labels} if plan.timed else {},
    )


def check_run(
    configs: Sequence[TrainConfig] | Plan,
    runs: int,
    *,
    backend: Backend | None = None,
    workers: int | None = None,
    engine: str = "fast",
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    statistics: Statistics | None = None,
    keep_eliminations: bool = False,
) -> CheckedExperiment:
    """Every argument of :func:`run_experiment` checked once, before anything touches the disk,
    and the defaults filled in (the statistics; the backend, on this machine with the
    experiment's memory checked against it). Raises ``ValueError`` or ``TypeError``; a study's
    runner calls it for every phase before it creates its folder."""
    plan = as_plan(configs)
    configs, groups = check_configs(plan.configs), plan.groups
    check_options(
        statistics=statistics, keep_eliminations=keep_eliminations, resume=resume, force=force,
        progress=progress, labels=plan.labels, groups=groups,
    )  # fmt: skip
    labels = [config.label for config in configs] if plan.labels is None else list(plan.labels)
    check_arguments(configs, labels, groups, runs, workers, engine, resume, force)
    if keep_eliminations and resume:
        raise ValueError("keep_eliminations needs every configuration run now: not with resume")
    if plan.measure is not None and not plan.timed:
        raise ValueError("a plan's measure is taken of timed configurations: set timed=True")
    if backend is not None and not callable(getattr(backend, "run", None)):
        raise TypeError(
            f"backend={backend!r} is not a backend: pass None (worker processes on this "
            "machine), ose_marl.running.backends.LocalBackend(workers) or "
            "ose_marl.running.ray_backend.RayBackend(...) "
            "(make_backend('local' or 'ray') builds one)"
        )
    statistics = Statistics() if statistics is None else statistics
    backend = backend if backend is not None else LocalBackend(workers)
    if isinstance(backend, LocalBackend):  # a cluster's memory is on its nodes
        check_memory_of(configs, runs, backend.workers, keep_eliminations)
    return CheckedExperiment(
        plan, configs, labels, runs, statistics, backend, engine, resume, force, progress,
        keep_eliminations,
    )  # fmt: skip


def _settings(configs, labels, runs, engine, statistics, groups) -> dict[str, Any]:
    """What the output folder records of the experiment (``experiment.json``; what resume
    compares)."""
    record = configs_record(configs)  # each map by name and digest, its text once
    settings = {
        "configs": record["configs"],
        "labels": labels,
        "runs": runs,
        "engine": engine,
        **statistics.tolerances,
        "window": statistics.window,
        "confidence": statistics.confidence,
        "seeds": "run i of a configuration uses seed config.seed + i",
        "versions": package_versions(),
    }
    # The bootstrap's resamples and seed, recorded where they are not the defaults (an
    # experiment.json of the default statistics stays as it was).
    for name in ("resamples", "seed"):
        if getattr(statistics, name) != getattr(Statistics(), name):
            settings[f"bootstrap_{name}"] = getattr(statistics, name)
    if groups is not None:
        settings["groups"] = list(groups)
    settings["maps"] = record["maps"]
    return settings


def _prepared(folder, plan, settings, runs, labels, resume, force):
    """The output folder (if any) prepared for the experiment; with ``resume``, what it holds
    already: the finished configurations' tables by index and, for a timed plan, their
    measures by label (a configuration saved without its measures runs again)."""
    done: dict[int, pl.DataFrame] = {}
    measures: dict[str, dict[str, Any]] = {}
    if folder is not None:
        folder.prepare(settings, resume=resume, force=force)
        if resume:
            done = folder.finished(runs)
            if plan.timed:
                measures = _read_measures(folder.path / MEASURES_FILE, labels)
                done = {i: frame for i, frame in done.items() if labels[i] in measures}
    return done, measures


@contextlib.contextmanager
def _failures_named(collect: _Collector, folder: ExperimentFolder | None) -> Iterator[None]:
    """Ctrl-C as :class:`ExperimentInterrupted` (also when a library turned it into another
    error, :func:`ose_marl.pids.interrupt_behind`), and a file the folder could not take as an
    ``OSError``, each saying what is saved and how to finish the rest."""
    try:
        yield
    except KeyboardInterrupt:
        raise ExperimentInterrupted(_interrupted(collect, folder)) from None
    except Exception as error:
        if interrupt_behind(error) is not None:  # Ctrl-C that a library turned into an error
            raise ExperimentInterrupted(_interrupted(collect, folder)) from None
        if not isinstance(error, OSError) or folder is None or error.errno is None:
            raise
        # A file the folder could not take (a full disk, say): what is saved stays usable.
        raise OSError(
            error.errno,
            f"{error.strerror}; {_saved(collect, folder)}: fix that, then run the same "
            "command again with --resume to finish the rest",
            error.filename,
        ) from None


def as_plan(configs: Sequence[TrainConfig] | Plan) -> Plan:
    """``configs`` as a :class:`Plan` (a list of configurations is the plan of them)."""
    return configs if isinstance(configs, Plan) else Plan(check_configs(configs))


def _run_timed(
    plan, tasks, backend, on_result, on_status, collect, labels, measures, folder, keep
) -> None:
    """A timed plan's tasks, one configuration at a time: its wall seconds and measures
    recorded once it is saved (and, with a folder, written beside it). The elimination
    episodes a measure needed are dropped after it unless ``keep``."""
    by_index: dict[int, list] = {}
    for task in tasks:
        by_index.setdefault(task.index, []).append(task)
    for index, mine in by_index.items():
        started = time.perf_counter()
        backend.run(mine, on_result, on_status)
        measured: dict[str, Any] = {"wall_seconds": time.perf_counter() - started}
        if plan.measure is not None:
            measured.update(plan.measure(plan.configs[index], collect.eliminated_at.get(index)))
            if not keep:
                collect.eliminated_at.pop(index, None)
                collect.eliminated_by.pop(index, None)
        measures[labels[index]] = measured
        if folder is not None:
            text = json.dumps(measures, indent=2) + "\n"
            write_atomic_text(folder.path / MEASURES_FILE, text)


def _read_measures(path: Path, labels: list[str]) -> dict[str, dict[str, Any]]:
    """What the configurations of a timed plan measured, by label; a missing or unreadable
    file, or a configuration without its time, counts as not measured (it runs again)."""
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(stored, dict):
        return {}
    return {
        label: value
        for label, value in stored.items()
        if label in labels and isinstance(value, dict)
        and isinstance(value.get("wall_seconds"), (int, float))
    }  # fmt: skip


def _baseline_labels(
    configs: list[TrainConfig], labels: list[str], groups: Sequence[int] | None
) -> list[str]:
    """Each configuration's baseline, by its label in this experiment: the configuration (of
    the same group) without elimination whose settings are otherwise the same. Where the
    experiment holds none, ``TrainConfig.baseline_label`` (which then pairs with nothing)."""
    found = []
    for index, config in enumerate(configs):
        candidates = [
            other_index
            for other_index, other in enumerate(configs)
            if not other.elimination.enabled
            and other.label == config.baseline_label
            and (groups is None or groups[other_index] == groups[index])
        ]
        found.append(labels[candidates[0]] if candidates else config.baseline_label)
    return found


def _summary(
    table: pl.DataFrame, labels: list[str], groups: Sequence[int] | None, **options: Any
) -> pl.DataFrame:
    """:func:`summarize` of the whole table, or of each group, rows in configuration order."""
    if groups is None:
        return summarize(table, **options)
    parts = []
    for group in dict.fromkeys(groups):
        members = [label for label, g in zip(labels, groups, strict=True) if g == group]
        parts.append(summarize(table.filter(pl.col("config").is_in(members)), **options))
    order = pl.DataFrame({"config": labels, "_order": range(len(labels))})
    return pl.concat(parts).join(order, on="config").sort("_order").drop("_order")


def _saved(collect: _Collector, folder: ExperimentFolder | None) -> str:
    where = "" if folder is None else f" in {folder.path}"
    return f"{collect.saved} of {len(collect.configs)} configurations saved{where}"


def _interrupted(collect: _Collector, folder: ExperimentFolder | None) -> str:
    if folder is None:
        return f"interrupted: {_saved(collect, folder)}; nothing is kept (no output folder)"
    return (
        f"interrupted: {_saved(collect, folder)}; run the same command again with --resume to "
        "finish the rest"
    )


class _Collector:
    """Gathers task results; a configuration is assembled (and saved) when its last chunk is in."""

    def __init__(
        self, configs, labels, baselines, tasks, folder, done: dict[int, pl.DataFrame]
    ) -> None:
        self.configs = configs
        self.labels = labels
        self.baselines = baselines
        self.folder = folder
        self.done = done
        self.saved = len(done)
        self.remaining: dict[int, int] = {}
        for task in tasks:
            self.remaining[task.index] = self.remaining.get(task.index, 0) + 1
        self.chunks: dict[int, dict[int, TaskResult]] = {index: {} for index in self.remaining}
        self.eliminated_at: dict[int, np.ndarray] = {}
        self.eliminated_by: dict[int, np.ndarray] = {}

    def __call__(self, result: TaskResult) -> None:
        index = result.task.index
        self.chunks[index][result.task.first_run] = result
        self.remaining[index] -= 1
        if self.remaining[index] > 0:
            return
        chunks = self.chunks.pop(index)
        parts = [chunks[first] for first in sorted(chunks)]
        self.done[index] = _config_frame(
            self.configs[index], self.labels[index], self.baselines[index],
            [part.table for part in parts],
        )  # fmt: skip
        if parts[0].eliminated_at is not None:
            self.eliminated_at[index] = np.concatenate([part.eliminated_at for part in parts])
        if parts[0].eliminated_by is not None:
            self.eliminated_by[index] = np.concatenate([part.eliminated_by for part in parts])
        if self.folder is not None:
            self.folder.save_config(index, self.done[index])
            self.saved += 1  # only once the atomic write has finished


def check_memory_of(
    configs: list[TrainConfig], runs: int, workers: int, keep_eliminations: bool
) -> None:
    """Refuse an experiment whose runs or tables do not fit, before any run starts: ``workers``
    runs are in memory at once (threads or processes), and the whole table at the end. Only for
    a backend on this machine (a cluster's memory is on its nodes)."""
    memory.check_memory(
        memory_parts(configs, runs, workers, keep_eliminations),
        "use fewer --workers (each holds one run) or fewer --runs or --episodes; or "
        + memory.RUN_HINT.removeprefix("use "),
    )


def memory_parts(
    configs: list[TrainConfig], runs: int, workers: int, keep_eliminations: bool
) -> dict[str, float]:
    """The estimates :func:`check_memory_of` checks: what is allocated -> bytes."""
    largest = max(configs, key=memory.run_bytes)
    at_once = min(workers, runs * len(configs))
    rows = sum(runs * config.episodes * config.map.n_robots for config in configs)
    states = sum(runs * c.map.n_robots * c.map.height * c.map.width for c in configs)
    return {
        f"{memory.describe_run(largest)}, for {at_once} run(s) at once": at_once
        * memory.run_bytes(largest),
        f"the experiment's table of {rows} rows": rows * memory.ROW_BYTES,
        "the elimination episodes (--record)": keep_eliminations * states * 8,
        "the experiment recording's heatmaps (--record)": keep_eliminations
        * max(
            memory.experiment_recording_bytes(
                c.episodes, c.map.n_robots, c.map.height * c.map.width
            )
            for c in configs
        ),
    }


def _config_frame(
    config: TrainConfig, label: str, baseline: str, chunks: list[pl.DataFrame]
) -> pl.DataFrame:
    """One configuration's rows in the experiment's columns, sorted by run and episode, robots in
    their order (robot_0, robot_1, ..., robot_10: as the engines give them, numbered)."""
    start = config.elimination.start if config.elimination.enabled else None
    lengths = shortest_paths(config.map)
    robots = [f"robot_{i}" for i in range(config.map.n_robots)]
    frame = pl.concat(chunks).select(
        pl.lit(label, pl.String).alias("config"),
        pl.lit(config.learner.algorithm, pl.String).alias("algorithm"),
        pl.lit(start, pl.Int64).alias("elimination_start"),
        pl.lit(baseline, pl.String).alias("baseline"),
        pl.all(),
        pl.col("robot")
        .replace_strict(robots, lengths.tolist(), return_dtype=pl.Int64)
        .alias("shortest_path"),
    )
    frame = (
        # A stable sort on the two integer keys: robots keep their order, and the string key
        # would have cost four times as much.
        frame.sort("run", "episode", maintain_order=True)
        .cast(EXPERIMENT_SCHEMA)
        .select(list(EXPERIMENT_SCHEMA))
    )
    # Every column written out, the literal ones too (polars keeps those as one value, and
    # concatenating them merges configurations' chunks): the experiment's table then has the same
    # chunks in every column, and the summary's slices of it copy nothing (at Table 1, unevenly
    # chunked columns cost 500 MB more).
    return pl.DataFrame(frame.get_columns())
