"""One runner for every study: :func:`run_study`.

A study declares what it runs and what it reports; the runner does the rest. A study of one
experiment (``table1``, ``experiment``, ``sweep``) declares its configurations (with labels and
baseline groups, if it has its own), the files its report writes beside the experiment's, and
the report itself (:class:`Study`). A study of several experiments (``ablation``'s selection and
confirmation, ``scaling``'s rungs, ``deadends``' configurations each timed) declares them as
:class:`Phase` s instead (:class:`PhasedStudy`), each an experiment in a sub-folder of the
study's folder (or the folder itself), declared up front or once earlier phases have run. The
runner:

1. checks everything the study will run before anything touches the disk (configurations,
   labels and their file names, runs, workers, engine, memory, the statistics) for every phase
   declared up front;
2. creates and probes the output folder, and holds its lock
   (:func:`ose_marl.folder.folder_lock`) over the whole study, every phase and the report
   included; a study's report files already there are refused unless ``resume`` or ``force``;
3. runs each phase's experiment (:func:`ose_marl.experiment.run_experiment`) on one backend
   (made here unless given, and kept up over the whole study: :func:`ose_marl.backends.hold`),
   with resume / force and the one :class:`~ose_marl.statistics.Statistics`;
4. lets the study write its report, with the same statistics;
5. with ``record``, writes the experiment recording, whose intervals have the same statistics
   (a study of one experiment).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from ose_marl.backends import Backend, LocalBackend, hold
from ose_marl.config import TrainConfig
from ose_marl.experiment import (
    ExperimentResult,
    Plan,
    check_experiment,
    check_memory_of,
    run_experiment,
)
from ose_marl.folder import check_label_file_name, folder_lock
from ose_marl.io import remove_stale_temporaries
from ose_marl.statistics import Statistics


@dataclass(frozen=True)
class StudyContext:
    """What a study's report may use beside the experiments' results."""

    out: Path
    runs: int
    statistics: Statistics
    engine: str
    seconds: float = 0.0
    """Wall seconds of this invocation up to the report (a resumed study reads finished
    configurations back)."""


class Study(Protocol):
    """The declaration of a study of one experiment, run in the study's folder itself."""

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


@dataclass(frozen=True)
class Phase:
    """One experiment of a study: its :class:`~ose_marl.experiment.Plan`, run in ``folder``
    (relative to the study's folder, one sub-folder per phase; ``""``: the folder itself)."""

    folder: str
    plan: Plan


class PhasedStudy(Protocol):
    """The declaration of a study of several experiments (module docstring)."""

    files: tuple[str, ...]
    """The report's files, relative to the study's folder."""

    def phases(self, results: Mapping[str, ExperimentResult]) -> Sequence[Phase]:
        """The phases declared once the phases in ``results`` (by folder) have run: called
        first with none, then again after each round until it declares nothing new. Declare
        up front whatever does not depend on results: only those are checked before the
        disk."""

    def report(self, results: Mapping[str, ExperimentResult], context: StudyContext) -> Any:
        """Write the study's files into ``context.out`` and return what the caller shows."""


@dataclass
class StudyResult:
    """The experiment behind a study (its last phase's), what its report returned, the
    recording if any, and every phase's experiment by folder."""

    experiment: ExperimentResult
    report: Any
    recording: Path | None = None
    notes: list[str] = field(default_factory=list)
    phases: dict[str, ExperimentResult] = field(default_factory=dict)


def run_study(
    study: Study | PhasedStudy,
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
    mistake in the study's arguments and its phases declared up front.
    """
    began = time.perf_counter()
    statistics = Statistics() if statistics is None else statistics
    if not isinstance(statistics, Statistics):
        raise ValueError(f"statistics must be a Statistics, got {type(statistics).__name__}")
    declared_runs = getattr(study, "runs", runs)
    if declared_runs != runs:
        raise ValueError(
            f"runs={runs!r}, and the study was declared for runs={declared_runs!r} (its seeds "
            "depend on them): pass the same to both"
        )
    phased = callable(getattr(study, "phases", None))
    declared = _declared(study, {})
    if not declared:
        raise ValueError("the study declares nothing to run")
    if record is not None:
        _check_record(record, phased, declared)
    for phase in declared:
        _check_phase(phase, runs, workers, engine, resume, force, record)
    backend = backend if backend is not None else LocalBackend(workers)
    for phase in declared:
        _check_memory(phase, runs, record, backend)
    out = Path(out)
    # The folder created, probed and held from before the first run to the last file; the
    # backend up over the whole study, started before any timed configuration's clock.
    with folder_lock(out) as lock, hold(backend, start=True):
        notes = []
        if phased:
            notes = _prepare_report_files(out, study.files, resume=resume, force=force)
            # The folder's lock taken over (a phase in the folder itself notes it as well).
            if lock.stale is not None:
                notes.append(
                    f"took over the lock of process {lock.stale['pid']} "
                    f"({lock.stale.get('command', '?')}), which has ended"
                )
        options = {
            "backend": backend, "workers": workers, "engine": engine, "resume": resume,
            "force": force, "progress": progress, "statistics": statistics,
        }  # fmt: skip
        results: dict[str, ExperimentResult] = {}
        phases = declared  # checked above, before the folder
        while phases:
            for phase in phases:
                results[phase.folder] = run_experiment(
                    phase.plan, runs, out=out / phase.folder, keep_eliminations=record is not None,
                    **options,
                )  # fmt: skip
            phases = _declared(study, results)
            for phase in phases:  # declared once earlier phases ran: checked now
                _check_phase(phase, runs, workers, engine, resume, force, record)
                _check_memory(phase, runs, record, backend)
        context = StudyContext(out, runs, statistics, engine, time.perf_counter() - began)
        last = results[next(reversed(results))]
        report = study.report(results if phased else last, context)
        recording = None
        if record is not None:
            recording = _record(last, declared[0].plan.configs, out / record, statistics)
    # Each once: the study's folder and a phase's may both have been locked by the same killed
    # process.
    notes = list(dict.fromkeys([*notes, *(note for r in results.values() for note in r.notes)]))
    return StudyResult(last, report, recording, notes, results)


def _declared(study: Study | PhasedStudy, results: Mapping[str, ExperimentResult]) -> list[Phase]:
    """The study's phases given ``results``: a study of one experiment is one phase, in the
    study's folder, that lists the report's files."""
    if callable(getattr(study, "phases", None)):
        phases = list(study.phases(results))
        folders = [getattr(phase, "folder", None) for phase in phases]
        repeated = sorted({str(name) for name in folders if folders.count(name) > 1})
        if repeated:
            raise ValueError(f"the study declares two phases in folder {repeated[0]!r}")
        return [phase for phase in phases if phase.folder not in results] if results else phases
    if results:
        return []
    plan = Plan(study.configurations(), study.labels(), study.groups(), files=study.files)
    return [Phase("", plan)]


def _check_phase(phase, runs, workers, engine, resume, force, record) -> None:
    """What :func:`run_experiment` would refuse of ``phase``, before anything runs."""
    if not isinstance(phase, Phase):
        raise TypeError(f"a study's phases must be Phase(folder, plan), got {phase!r}")
    if phase.folder:
        for part in Path(phase.folder).parts:
            check_label_file_name(part, what="phase folder")
    check_experiment(
        phase.plan, runs, workers=workers, engine=engine, resume=resume, force=force,
        keep_eliminations=record is not None,
    )  # fmt: skip


def _check_memory(phase: Phase, runs: int, record: str | None, backend: Backend) -> None:
    """The memory ``phase`` needs on this machine, before the folder (a refused study leaves
    none); a cluster's memory is on its nodes."""
    if isinstance(backend, LocalBackend):
        check_memory_of(list(phase.plan.configs), runs, backend.workers, record is not None)


def _check_record(record: str, phased: bool, declared: list[Phase]) -> None:
    if Path(record).name != record:
        raise ValueError(f"record={record!r}: the recording's file name, without a folder")
    if phased:
        raise ValueError("--record draws one experiment, and this study runs several")
    if len({config.map.to_text() for config in declared[0].plan.configs}) > 1:
        raise ValueError(
            "--record draws one map, and these configurations run on several: record a study "
            "of one map"
        )


def _prepare_report_files(
    out: Path, files: Sequence[str], *, resume: bool, force: bool
) -> list[str]:
    """A study of several experiments has its report's files at the top of its folder: refuse
    them there unless ``resume`` (they are written again at the end) or ``force`` (removed now,
    so that a study stopped before its report leaves none of another's). What a killed process
    left half-written there is removed (and noted)."""
    removed = [path.name for path in remove_stale_temporaries(out)]
    existing = [name for name in files if (out / name).exists()]
    if existing and not (resume or force):
        raise FileExistsError(
            f"output folder {out} already holds a study ({', '.join(existing)}); pass --resume "
            "to continue it, --force to replace it, or choose another --out"
        )
    if force:
        for name in existing:
            (out / name).unlink()
    return (
        [f"removed what killed processes left half-written: {', '.join(removed)}"]
        if removed
        else []
    )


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
