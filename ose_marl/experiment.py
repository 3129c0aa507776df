"""Many independent runs of several configurations, in parallel over processes, with results on disk.

``run_experiment(configs, runs)`` runs every configuration ``runs`` times. Run ``i`` of every
configuration uses the seed ``config.seed + i``, so any single run can be repeated on its own with
``ose-marl train --seed <config.seed + i>`` (and the same other settings): it gives exactly that
run's rows of the episodes table, whichever engine or number of workers produced them.

The work is split into tasks (one configuration, a chunk of its runs) spread over a process pool;
the tables are assembled in a fixed order (configuration order, run, episode, robot), so they are
the same whatever ``workers`` is. With an output folder ``out``::

    out/experiment.json          what is being run: configurations, runs, engine, versions
    out/configs/<slug>.parquet   one configuration's rows, written as soon as it is complete
    out/episodes.parquet         every configuration's rows (tables.EXPERIMENT_SCHEMA)
    out/summary.parquet          one row per configuration (metrics.SUMMARY_COLUMNS)

Every file is written atomically. A folder that already holds files is refused unless ``resume``
(finished configurations are read back instead of run again; the folder must hold the same
experiment) or ``force`` (its results files are removed first). Ctrl-C stops the pool, keeps every
finished configuration on disk and raises :class:`ExperimentInterrupted`, which says how to resume.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import platform
import re
import signal
import sys
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import polars as pl
from tqdm import tqdm

from envs.maps import load_map
from ose_marl.config import ALGORITHMS, TrainConfig
from ose_marl.engine import run_batch
from ose_marl.io import write_atomic_text, write_parquet_atomic
from ose_marl.metrics import summarize
from ose_marl.tables import EXPERIMENT_SCHEMA
from ose_marl.training import train

ENGINES = ("fast", "pettingzoo")

#: Packages whose versions are stored with every result.
VERSIONED_PACKAGES = (
    "ose-marl",
    "numpy",
    "numba",
    "polars",
    "pettingzoo",
    "gymnasium",
    "rerun-sdk",
)

EXPERIMENT_FILE = "experiment.json"
EPISODES_FILE = "episodes.parquet"
SUMMARY_FILE = "summary.parquet"
CONFIGS_DIR = "configs"

#: Tasks per worker the runs are split into, so that no worker idles while another finishes.
TASKS_PER_WORKER = 4
#: Largest chunk of runs in one fast-engine task (keeps the progress bar moving).
MAX_FAST_CHUNK = 50


class ExperimentInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_experiment`; the message says what was saved and how to resume."""


@dataclass
class ExperimentResult:
    """The long per-episode table, the per-configuration summary and the output folder (or None)."""

    episodes: pl.DataFrame
    summary: pl.DataFrame
    out: Path | None


def package_versions() -> dict[str, str | None]:
    """Versions of Python and of the packages results depend on (None: not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for package in VERSIONED_PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return versions


#: The paper's elimination starts p (SPEC section 4); None is the baseline without elimination.
PAPER_STARTS: tuple[int | None, ...] = (None, 1, 3, 5, 7, 9, 11)


def variant(base: TrainConfig, algorithm: str, start: int | None) -> TrainConfig:
    """``base`` with one algorithm and one elimination start (None: the baseline, no OSE)."""
    elimination = (
        replace(base.elimination, enabled=False)
        if start is None
        else replace(base.elimination, enabled=True, start=start)
    )
    return replace(
        base, learner=replace(base.learner, algorithm=algorithm), elimination=elimination
    )


def paper_protocol(base: TrainConfig | None = None) -> list[TrainConfig]:
    """The paper's 14 configurations: Q(lambda), then SARSA(lambda), each baseline then p = 1..11."""
    base = TrainConfig() if base is None else base
    return [variant(base, algorithm, start) for algorithm in ALGORITHMS for start in PAPER_STARTS]


def config_slug(config: TrainConfig) -> str:
    """The file stem of a configuration, from its label: ``OSE-Q(lambda) p=5`` -> ``ose-q-lambda-p5``."""
    return re.sub(r"[^a-z0-9]+", "-", config.label.lower().replace("p=", "p")).strip("-")


def run_chunk(config: TrainConfig, first_run: int, n_runs: int, engine: str) -> pl.DataFrame:
    """Runs ``first_run .. first_run + n_runs - 1`` of ``config``: columns ``run, seed`` + train's."""
    seeds = [config.seed + run for run in range(first_run, first_run + n_runs)]
    if engine == "fast":
        # One thread per worker process: the processes are the parallelism here.
        frame = run_batch(config, seeds, threads=1).episodes_frame()
        return frame.with_columns(pl.col("run") + first_run)
    frames = [
        train(config.with_seed(seed)).episodes.select(
            pl.lit(first_run + i, pl.Int64).alias("run"),
            pl.lit(seed, pl.Int64).alias("seed"),
            pl.all(),
        )
        for i, seed in enumerate(seeds)
    ]
    return pl.concat(frames)


def run_experiment(
    configs: Sequence[TrainConfig],
    runs: int,
    *,
    out: str | os.PathLike[str] | None = None,
    workers: int | None = None,
    engine: str = "fast",
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    rel_tol: float = 0.05,
    abs_tol: float = 1.0,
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
        Output folder (see the module docstring), or None to keep the results in memory only.
    workers
        Processes to run on (default: every core); 1 runs in this process, without a pool.
    engine
        ``fast`` (:func:`ose_marl.engine.run_batch`) or ``pettingzoo`` (:func:`ose_marl.training.train`
        per run); both give the same tables.
    resume, force
        What to do with an output folder that already holds files: continue the same experiment,
        or remove its results and start over. Without either such a folder is refused.
    progress
        Show a progress bar over runs on stderr (only when stderr is a terminal).
    rel_tol, abs_tol
        Convergence tolerances of the summary (:func:`ose_marl.metrics.summarize`).

    With ``workers > 1`` the workers are fresh interpreters (``spawn``), so a script that calls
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
    for config in configs:
        load_map(config.map)  # a bad map fails now, with the parser's message, not in a worker
    workers = workers or os.cpu_count() or 1
    settings = {
        "configs": [config.to_dict() for config in configs],
        "labels": [config.label for config in configs],
        "runs": runs,
    }
    folder = (
        None if out is None else _prepare_folder(Path(out), settings, resume=resume, force=force)
    )
    if folder is not None:
        write_atomic_text(
            folder / EXPERIMENT_FILE,
            _json({**settings, "engine": engine, "rel_tol": rel_tol, "abs_tol": abs_tol,
                   "seeds": "run i of a configuration uses seed config.seed + i",
                   "versions": package_versions()}),
        )  # fmt: skip
    done: dict[int, pl.DataFrame] = {}
    if folder is not None and resume:
        done = _load_finished(folder, configs, runs)
    pending = [index for index in range(len(configs)) if index not in done]
    tasks = _plan_tasks(configs, pending, runs, engine, workers)

    def finish(index: int, chunks: list[pl.DataFrame]) -> None:
        done[index] = _config_frame(configs[index], chunks)
        if folder is not None:
            write_parquet_atomic(done[index], _config_path(folder, configs[index]))

    bar = tqdm(
        total=len(pending) * runs, unit="run", desc="runs", disable=None if progress else True,
        file=sys.stderr, dynamic_ncols=True,
    )  # fmt: skip
    try:
        with bar:
            _execute(configs, tasks, engine, workers, finish, bar)
    except KeyboardInterrupt:
        finished = f"interrupted: {len(done)} of {len(configs)} configurations finished"
        if folder is None:
            raise ExperimentInterrupted(
                f"{finished}; nothing was saved (no output folder)"
            ) from None
        raise ExperimentInterrupted(
            f"{finished} and saved in {folder}; run the same command again with --resume to "
            "finish the rest"
        ) from None
    episodes = pl.concat([done[index] for index in range(len(configs))])
    summary = summarize(episodes, rel_tol=rel_tol, abs_tol=abs_tol)
    if folder is not None:
        write_parquet_atomic(episodes, folder / EPISODES_FILE)
        write_parquet_atomic(summary, folder / SUMMARY_FILE)
    return ExperimentResult(episodes, summary, folder)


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
    if workers is not None and (not isinstance(workers, int) or workers < 1):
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


def _prepare_folder(folder: Path, settings: dict[str, Any], *, resume: bool, force: bool) -> Path:
    """Create ``folder/configs``; refuse a non-empty folder unless resuming the same experiment or forced."""
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"output folder {folder} is a file; choose another --out")
    if folder.is_dir() and any(folder.iterdir()):
        if force:
            _remove_results(folder)
        elif resume:
            _check_same_experiment(folder, settings)
        else:
            raise FileExistsError(
                f"output folder {folder} is not empty; pass --resume to continue the experiment "
                "in it, --force to start over, or choose another --out"
            )
    try:
        (folder / CONFIGS_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OSError(f"cannot create output folder {folder}: {error.strerror or error}") from None
    if not os.access(folder, os.W_OK):
        raise PermissionError(f"output folder {folder} is not writable; choose another --out")
    return folder


def _remove_results(folder: Path) -> None:
    """Remove what an experiment wrote into ``folder`` (only our files, never anything else)."""
    for name in (EXPERIMENT_FILE, EPISODES_FILE, SUMMARY_FILE):
        (folder / name).unlink(missing_ok=True)
    configs = folder / CONFIGS_DIR
    if configs.is_dir():
        for path in configs.glob("*.parquet"):
            path.unlink()


def _check_same_experiment(folder: Path, settings: dict[str, Any]) -> None:
    path = folder / EXPERIMENT_FILE
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(
            f"cannot resume in {folder}: it holds no {EXPERIMENT_FILE}; choose another --out, "
            "or pass --force to start over there"
        ) from None
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"cannot resume in {folder}: {path} is unreadable ({error})") from None
    if stored.get("runs") != settings["runs"]:
        difference = f"runs per configuration: {stored.get('runs')} there, {settings['runs']} now"
    elif stored.get("labels") != settings["labels"]:
        difference = f"configurations: {stored.get('labels')} there, {settings['labels']} now"
    elif stored.get("configs") != settings["configs"]:
        difference = "the configurations' settings differ"
    else:
        return
    raise ValueError(
        f"cannot resume in {folder}: it holds a different experiment ({difference}); "
        "repeat the original command with --resume, or pass --force to start over"
    )


def _config_path(folder: Path, config: TrainConfig) -> Path:
    return folder / CONFIGS_DIR / f"{config_slug(config)}.parquet"


def _load_finished(folder: Path, configs: list[TrainConfig], runs: int) -> dict[int, pl.DataFrame]:
    """The configurations already on disk (each file complete, as atomic writes guarantee)."""
    done = {}
    for index, config in enumerate(configs):
        path = _config_path(folder, config)
        if not path.is_file():
            continue
        frame = pl.read_parquet(path)
        n_robots = load_map(config.map).n_robots
        expected = runs * config.episodes * n_robots
        if frame.height != expected or frame["config"].unique().to_list() != [config.label]:
            raise ValueError(
                f"cannot resume in {folder}: {path} does not hold {runs} runs of {config.label!r} "
                f"({frame.height} rows, expected {expected}); pass --force to start over"
            )
        done[index] = frame
    return done


def _plan_tasks(
    configs: list[TrainConfig], pending: list[int], runs: int, engine: str, workers: int
) -> list[tuple[int, int, int]]:
    """``(config index, first run, n_runs)`` tasks, enough of them to keep every worker busy."""
    if not pending:
        return []
    if engine == "pettingzoo":
        chunk = 1  # a run takes about a second in Python: one task each
    else:
        chunks_per_config = math.ceil(TASKS_PER_WORKER * workers / len(pending))
        chunk = min(MAX_FAST_CHUNK, math.ceil(runs / chunks_per_config))
    return [
        (index, first, min(chunk, runs - first))
        for index in pending
        for first in range(0, runs, chunk)
    ]


def _execute(configs, tasks, engine, workers, finish, bar) -> None:
    """Run ``tasks``; call ``finish(index, chunks)`` as soon as every chunk of a configuration is in."""
    remaining: dict[int, int] = {}
    for index, _, _ in tasks:
        remaining[index] = remaining.get(index, 0) + 1
    chunks: dict[int, dict[int, pl.DataFrame]] = {index: {} for index in remaining}

    def collect(task: tuple[int, int, int], frame: pl.DataFrame) -> None:
        index, first, n_runs = task
        chunks[index][first] = frame
        bar.update(n_runs)
        remaining[index] -= 1
        if remaining[index] == 0:
            finish(index, [chunks[index][key] for key in sorted(chunks[index])])
            del chunks[index]

    if workers == 1 or len(tasks) <= 1:
        for task in tasks:
            index, first, n_runs = task
            collect(task, run_chunk(configs[index], first, n_runs, engine))
        return
    # spawn: a fresh interpreter per worker (forking a process that runs polars' and numba's
    # threads can deadlock); workers ignore Ctrl-C so that only this process handles it.
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        min(workers, len(tasks)), mp_context=context, initializer=_ignore_sigint
    )
    try:
        futures = {
            pool.submit(run_chunk, configs[task[0]], task[1], task[2], engine): task
            for task in tasks
        }
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(finished, key=lambda f: futures[f]):
                collect(futures[future], future.result())
    except KeyboardInterrupt:
        _terminate_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """Stop the workers now, mid-task (Python >= 3.14 has a method for it; before, its processes)."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _config_frame(config: TrainConfig, chunks: list[pl.DataFrame]) -> pl.DataFrame:
    """One configuration's rows in the experiment's columns, sorted by run, episode, robot."""
    start = config.elimination.start if config.elimination.enabled else None
    frame = pl.concat(chunks).select(
        pl.lit(config.label, pl.String).alias("config"),
        pl.lit(config.learner.algorithm, pl.String).alias("algorithm"),
        pl.lit(start, pl.Int64).alias("elimination_start"),
        pl.all(),
    )
    return (
        frame.sort("run", "episode", "robot")
        .cast(EXPERIMENT_SCHEMA)
        .select(list(EXPERIMENT_SCHEMA))
    )


def _json(data: dict[str, Any]) -> str:
    return json.dumps(data, indent=2) + "\n"
