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
   (:func:`ose_marl.running.folders.folder_lock`) over the whole study, every phase and the report
   included; records the study in it (:data:`ose_marl.running.folders.STUDY_FILE`: its phases,
   report and recording); a study already there is refused unless ``resume`` (the same study) or
   ``force`` (removed whole first, nothing else: :func:`ose_marl.running.folders.remove_study`);
3. estimates the time and memory of the phases declared up front
   (:mod:`ose_marl.studies.estimates`): a study over the time limit is refused, before the
   folder, unless ``yes``; the estimate is printed (stderr) before the runs;
4. runs each phase's experiment, checked once (:func:`ose_marl.running.experiments.check_run`,
   then :func:`~ose_marl.running.experiments.run_checked`), on one backend
   (made here unless given, and kept up over the whole study:
   :func:`ose_marl.running.backends.hold`), with resume / force and the one
   :class:`~ose_marl.evaluation.intervals.Statistics`;
5. lets the study write its report, with the same statistics;
6. with ``record``, writes the experiment recording, whose intervals have the same statistics
   (a study of one experiment).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

from ose_marl.atomic import remove_stale_temporaries, write_atomic_bytes
from ose_marl.config import TrainConfig
from ose_marl.elimination_rules import reason_layers
from ose_marl.evaluation.intervals import Statistics
from ose_marl.running.backends import Backend, hold
from ose_marl.running.experiments import (
    CheckedExperiment,
    ExperimentResult,
    Plan,
    check_run,
    run_checked,
)
from ose_marl.running.folders import (
    STUDY_FILE,
    check_label_file_name,
    experiments_below,
    folder_lock,
    read_study,
    remove_study,
    write_study,
)
from ose_marl.running.tasks import Task
from ose_marl.studies.estimates import Estimate, check_estimate, estimate

#: Off a terminal, the estimate is printed for runs that may take this long (seconds) or more.
ANNOUNCED = 60.0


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
    """One experiment of a study: its :class:`~ose_marl.running.experiments.Plan`, run in ``folder``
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
    yes: bool = False,
) -> StudyResult:
    """Run ``study`` (module docstring) into ``out``; ``record``: the name of the experiment
    recording to write into ``out`` (``table1.rrd``), or None; ``yes``: run a study estimated to
    take longer than :data:`ose_marl.studies.estimates.TIME_LIMIT` (refused otherwise, before
    the folder; with ``progress`` the estimate is printed on stderr before the runs).

    Raises what :func:`ose_marl.running.experiments.run_experiment` raises, before any run for
    every mistake in the study's arguments and its phases declared up front.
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
    checks = {
        "workers": workers, "engine": engine, "resume": resume, "force": force,
        "progress": progress, "statistics": statistics, "keep_eliminations": record is not None,
    }  # fmt: skip
    # Checked once, each phase whole (values, memory), before the folder; the first check makes
    # the backend (unless given) that every phase then runs on.
    checked: dict[str, CheckedExperiment] = {}
    for phase in declared:
        checked[phase.folder] = _checked(phase, runs, backend, checks)
        backend = checked[phase.folder].backend
    # The cost of what is declared up front, an upper bound, refused over the limit unless yes.
    workers_hint = getattr(backend, "workers", None) or 1
    cost = estimate(
        [phase.plan.configs for phase in declared], runs, workers_hint, engine, record is not None
    )
    check_estimate(cost, yes=yes)
    out = Path(out)
    # What the backend runs once per worker before the first clock (imports, numba's kernel):
    # the first configuration's types, one run of one episode of one step, so that it costs
    # nothing whatever the study's worlds.
    first = declared[0].plan.configs[0]
    sample = Task(0, first.override({"episodes": 1, "max_cycles": 1}), 0, 1, engine)
    # The folder created, probed and held from before the first run to the last file.
    with folder_lock(out) as lock:
        notes, folder = _prepare_study_folder(
            out, study.files, [phase.folder for phase in declared], record,
            resume=resume, force=force, phased=phased,
        )  # fmt: skip
        # The folder's lock taken over (a phase in the folder itself notes it as well).
        if phased and lock.stale is not None:
            notes.append(
                f"took over the lock of process {lock.stale['pid']} "
                f"({lock.stale.get('command', '?')}), which has ended"
            )
        # Told once every check of the first phase's folder has passed, as its runs start.
        first_phase = declared[0].folder
        checked[first_phase] = replace(checked[first_phase], before_runs=_announcer(cost, progress))
        results: dict[str, ExperimentResult] = {}
        written = False  # whether a phase may have written into the folder
        try:
            # The backend up over every phase, started (its workers too) before any timed
            # configuration's clock.
            with hold(backend, start=True, sample=sample, on_status=_status_line(progress)):
                phases = declared  # checked above, before the folder
                while phases:
                    for phase in phases:
                        try:
                            results[phase.folder] = run_checked(
                                checked[phase.folder], out / phase.folder
                            )
                        except (ValueError, FileExistsError):
                            raise  # refused before it wrote anything
                        except BaseException:
                            written = True  # stopped: what it saved stays, and its record
                            raise
                        written = True
                    phases = _declared(study, results)
                    for phase in phases:  # declared once earlier phases ran: checked now
                        checked[phase.folder] = _checked(phase, runs, backend, checks)
                    folder.add([phase.folder for phase in phases])  # listed before they write
        except BaseException:
            if not written:  # the backend did not start, or the first phase refused the folder
                folder.undo()
            raise
        context = StudyContext(out, runs, statistics, engine, time.perf_counter() - began)
        last = results[next(reversed(results))]
        report = study.report(results if phased else last, context)
        recording = None
        if record is not None:
            recording = write_recording(last, declared[0].plan.configs, out / record, statistics)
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


def _checked(
    phase: Phase, runs: int, backend: Backend | None, checks: dict[str, Any]
) -> CheckedExperiment:
    """``phase`` checked whole (its folder's name, its experiment's arguments and memory on a
    backend of this machine), before anything of it runs."""
    if not isinstance(phase, Phase):
        raise TypeError(f"a study's phases must be Phase(folder, plan), got {phase!r}")
    if phase.folder:
        for part in Path(phase.folder).parts:
            check_label_file_name(part, what="phase folder")
    return check_run(phase.plan, runs, backend=backend, **checks)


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


def _announcer(cost: Estimate, progress: bool) -> Callable[[], None] | None:
    """What prints the estimate on stderr before the runs: on a terminal always, in a log (not
    a terminal) when the runs may take :data:`ANNOUNCED` seconds or more; never without
    ``progress``."""
    if not progress or (cost.seconds < ANNOUNCED and not sys.stderr.isatty()):
        return None
    return lambda: print(f"ose-marl: {cost.line()}", file=sys.stderr)


def _status_line(progress: bool) -> Callable[[str], None] | None:
    """What the backend says while it starts (``compiling on <node>``), one line each on a
    terminal's stderr, as the progress bar, which is not up yet; None without progress."""
    if not (progress and sys.stderr.isatty()):
        return None

    def status(message: str) -> None:
        if message != "runs":  # the progress bar's cue that the runs start
            print(f"ose-marl: {message}", file=sys.stderr)

    return status


class _StudyRecord:
    """The study's :data:`~ose_marl.running.folders.STUDY_FILE` as the runner keeps it up to date:
    every phase listed before it writes (so that ``force`` finds it); a record this run wrote is
    removed again if nothing was written after it (the backend did not start, or the first
    phase refused the folder)."""

    def __init__(self, out: Path, record: dict[str, Any], *, created: bool) -> None:
        self.out, self.record, self.created = out, record, created
        path = out / STUDY_FILE
        self.previous = None if created or not path.exists() else path.read_bytes()
        write_study(out, **record)

    def add(self, phases: Sequence[str]) -> None:
        new = [phase for phase in phases if phase not in self.record["phases"]]
        if new:
            self.record["phases"] = [*self.record["phases"], *new]
            write_study(self.out, **self.record)

    def undo(self) -> None:
        """The record as it was before this run: removed if this run created it, else its
        previous bytes written back."""
        if self.created:
            (self.out / STUDY_FILE).unlink(missing_ok=True)
        elif self.previous is not None:
            write_atomic_bytes(self.out / STUDY_FILE, self.previous)


def _prepare_study_folder(
    out: Path,
    files: Sequence[str],
    declared: list[str],
    record: str | None,
    *,
    resume: bool,
    force: bool,
    phased: bool,
) -> tuple[list[str], _StudyRecord]:
    """Make ``out`` ready for the study, and record it
    (:func:`ose_marl.running.folders.read_study`).

    A study already there (its record) is refused unless ``resume`` (the same study: the same
    phases declared up front and the same report files; each phase then compares its own
    experiment) or ``force`` (removed whole first: :func:`ose_marl.running.folders.remove_study`). A
    folder written before studies were recorded holds no record: ``force`` then refuses the
    experiments in it that this study does not run (whose study wrote them cannot be told),
    and a study of several experiments has its report's files at the top of its folder, refused
    unless ``resume`` (written again at the end) or ``force`` (removed now, so that a study
    stopped before its report leaves none of another's). What a killed process left
    half-written at the top is removed (and noted)."""
    # A study of one experiment in the folder: that experiment removes (and notes) them.
    removed = [path.name for path in remove_stale_temporaries(out)] if phased else []
    notes = [f"removed what killed processes left half-written: {', '.join(removed)}"]
    notes = notes if removed else []
    stored = read_study(out)
    phases = declared
    if stored is not None:
        if force:
            remove_study(out, stored)
        elif resume:
            if stored["declared"] != declared or stored["files"] != list(files):
                raise ValueError(
                    f"cannot resume in {out}: it holds a different study "
                    f"({_study_difference(stored, declared, files)}); repeat the original "
                    "command with --resume, or pass --force to replace it"
                )
            phases = list(dict.fromkeys([*stored["phases"], *declared]))
            record = stored["recording"] if record is None else record
        else:  # refused before anything is written, whatever study it is
            held = [name for name in stored["files"] if (out / name).exists()]
            held = held or [name for name in stored["phases"] if name and (out / name).exists()]
            raise FileExistsError(
                f"output folder {out} already holds a study ({', '.join(held or [STUDY_FILE])}); "
                "pass --resume to continue it, --force to replace it, or choose another --out"
            )
    elif force:
        foreign = [name for name in experiments_below(out) if name not in declared]
        if foreign:
            raise FileExistsError(
                f"output folder {out} holds experiments this study does not run "
                f"({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}) and no "
                f"{STUDY_FILE} that says which study wrote them: remove them yourself, or "
                "choose another --out"
            )
    if phased:
        existing = [name for name in files if (out / name).exists()]
        if existing and not (resume or force):
            raise FileExistsError(
                f"output folder {out} already holds a study ({', '.join(existing)}); pass "
                "--resume to continue it, --force to replace it, or choose another --out"
            )
        if force:
            for name in existing:
                (out / name).unlink()
    study = {"phases": phases, "declared": declared, "files": list(files), "recording": record}
    return notes, _StudyRecord(out, study, created=stored is None or force)


def _study_difference(stored: dict[str, Any], declared: list[str], files: Sequence[str]) -> str:
    """The first difference between the recorded study and this one, for a refused resume."""
    if stored["files"] != list(files):
        there, here = ", ".join(stored["files"]) or "none", ", ".join(files) or "none"
        return f"report files {there} there, {here} now"
    there = [name or "." for name in stored["declared"]]
    here = [name or "." for name in declared]
    only_there = [name for name in there if name not in here]
    only_here = [name for name in here if name not in there]
    if only_there or only_here:
        return (
            f"phases {', '.join(only_there) or 'none'} only there and "
            f"{', '.join(only_here) or 'none'} only now"
        )
    return f"phases in the order {', '.join(there)} there, {', '.join(here)} now"


def write_recording(
    result: ExperimentResult, configs: Sequence[TrainConfig], path: Path, statistics: Statistics
) -> Path:
    """The experiment recording: elimination across runs per configuration, its intervals with
    the study's statistics."""
    from ose_marl import viz

    world = configs[0].map
    # Configurations whose rule is not OSE alone get a heatmap per reason (the fill's, the
    # bound's, and OSE's cuts beside another rule).
    rules = {
        c.label: c.elimination.rule
        for c in configs
        if c.elimination.enabled and reason_layers(c.elimination.rule)
    }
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
