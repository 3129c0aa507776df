"""One runner for every study: :func:`run_study`.

A :class:`Study` declares its configurations (with labels and baseline groups, if it has its
own), the files its report writes beside the experiment's, and the report itself. The runner:

1. checks everything the study will run before anything touches the disk (configurations,
   labels and their file names, runs, workers, engine, the statistics);
2. creates and probes the output folder, and holds its lock
   (:func:`ose_marl.folder.folder_lock`) over the whole study, the report included;
3. runs the experiment on one backend (made here unless given, and kept up over the whole
   study: :func:`ose_marl.backends.hold`), with resume / force and
   the one :class:`~ose_marl.statistics.Statistics`;
4. lets the study write its report, with the same statistics;
5. with ``record``, writes the experiment recording, whose intervals have the same statistics.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from ose_marl.backends import Backend, LocalBackend, hold
from ose_marl.config import TrainConfig
from ose_marl.experiment import (
    ExperimentResult,
    check_experiment,
    check_memory_of,
    run_experiment,
)
from ose_marl.folder import folder_lock
from ose_marl.statistics import Statistics


@dataclass(frozen=True)
class StudyContext:
    """What a study's report may use beside the experiment's result."""

    out: Path
    runs: int
    statistics: Statistics
    engine: str


class Study(Protocol):
    """A study's declaration."""

    files: tuple[str, ...]
    """The files (relative to the output folder) the report writes beside the experiment's,
    removed with them by ``force``."""

    def configurations(self) -> list[TrainConfig]:
        """Every configuration the study runs, in its tables' order."""

    def labels(self) -> list[str] | None:
        """The configurations' labels (None: ``TrainConfig.label``)."""

    def groups(self) -> list[int] | None:
        """A baseline group per configuration (None: one group)."""

    def report(self, result: ExperimentResult, context: StudyContext) -> Any:
        """Write the study's files into ``context.out`` and return what the caller shows."""


@dataclass
class StudyResult:
    """The experiment behind a study, what its report returned, and the recording if any."""

    experiment: ExperimentResult
    report: Any
    recording: Path | None = None
    notes: list[str] = field(default_factory=list)


def run_study(
    study: Study,
    runs: int,
    *,
    out: str | os.PathLike[str],
    statistics: Statistics | None = None,
    backend: Backend | None = None,
    workers: int | None = None,
    engine: str = "fast",
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    record: str | None = None,
) -> StudyResult:
    """Run ``study`` (module docstring) into ``out``; ``record``: the name of the experiment
    recording to write into ``out`` (``table1.rrd``), or None.

    Raises what :func:`ose_marl.experiment.run_experiment` raises, before any run for every
    mistake in the study's arguments.
    """
    statistics = Statistics() if statistics is None else statistics
    if not isinstance(statistics, Statistics):
        raise ValueError(f"statistics must be a Statistics, got {type(statistics).__name__}")
    configs = list(study.configurations())
    labels, groups = study.labels(), study.groups()
    check_experiment(
        configs, runs, labels=labels, groups=groups, workers=workers, engine=engine,
        resume=resume, force=force, keep_eliminations=record is not None,
    )  # fmt: skip
    if record is not None and Path(record).name != record:
        raise ValueError(f"record={record!r}: the recording's file name, without a folder")
    if record is not None and len({config.map.to_text() for config in configs}) > 1:
        raise ValueError(
            "--record draws one map, and these configurations run on several: record a study "
            "of one map"
        )
    out = Path(out)
    backend = backend if backend is not None else LocalBackend(workers)
    if isinstance(backend, LocalBackend):  # before the folder: a refused study leaves none
        check_memory_of(configs, runs, backend.workers, record is not None)
    # The folder created, probed and held from before the first run to the last file; the
    # backend up over the whole study.
    with folder_lock(out), hold(backend):
        result = run_experiment(
            configs, runs, out=out, backend=backend, workers=workers, engine=engine,
            resume=resume, force=force, progress=progress, statistics=statistics,
            keep_eliminations=record is not None, extra_files=study.files, labels=labels,
            groups=groups,
        )  # fmt: skip
        report = study.report(result, StudyContext(out, runs, statistics, engine))
        recording = None
        if record is not None:
            recording = _record(result, configs, out / record, statistics)
    return StudyResult(result, report, recording, list(result.notes))


def _record(
    result: ExperimentResult, configs: Sequence[TrainConfig], path: Path, statistics: Statistics
) -> Path:
    """The experiment recording: elimination across runs per configuration, its intervals with
    the study's statistics."""
    from ose_marl import viz

    world = configs[0].map
    # Configurations that fill dead ends get heatmaps of the fill (and of OSE's cuts with both).
    rules = {c.label: c.elimination.rule for c in configs if c.elimination.fills_dead_ends}
    return viz.record_experiment(
        path=path,
        grid=world.cell_grid(),
        agents=tuple(f"robot_{i}" for i in range(world.n_robots)),
        table=result.table,
        eliminated_at=result.eliminated_at,
        statistics=statistics,
        eliminated_by={label: result.eliminated_by[label] for label in rules},
        rules=rules,
    )
