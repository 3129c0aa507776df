"""The study layer: every study a short declaration over one runner.

A study declares what it runs and what it reports; :func:`~ose_marl.studies.runner.run_study`
owns everything else: the output folder (created and probed before any run), one lock over the
whole study, resume and force, the backend (one for the whole study, Ray started once), the
statistics and the recording. The studies, a module each:

- :mod:`~ose_marl.studies.table1`: ``table1``, the paper's protocol;
- :mod:`~ose_marl.studies.single`: ``experiment`` (and ``sweep``'s grid points) as they are;
- :mod:`~ose_marl.studies.sweep`: a sweep file's base and grid;
- :mod:`~ose_marl.studies.ablation`: OSE's readings, selection then confirmation phases;
- :mod:`~ose_marl.studies.scaling`: a ladder of worlds, one timed phase per rung;
- :mod:`~ose_marl.studies.deadends`: the dead-ends study, its configurations timed; its report
  (the table, the verdicts' text, the figure) in :mod:`~ose_marl.studies.deadends_report`;
- :mod:`~ose_marl.studies.rules`: the rules study, the dead-ends study's cells with every
  elimination rule, the reachable share and a rule selected and confirmed per world family
  (:mod:`~ose_marl.studies.rules_report`); ``deadends`` is its preset ``--preset deadends``.

**Writing a new study** is one module here with one frozen dataclass and, if it is a command,
its ``COMMAND`` (:class:`~ose_marl.studies.command_line.StudyCommand`: the command's name, help,
the files it writes, its own options and the shared groups of flags it takes) in a module of its
own beside it, ``<study>_command.py``, with the defaults and files the help shows (the study
imports them from there; that module imports nothing heavier than :mod:`ose_marl.config`, so
that ``ose-marl --help`` starts at once), and a handler in :mod:`ose_marl.cli.study_commands`
that imports the study, listed in :data:`ose_marl.cli.study_parsers.STUDIES`. The
dataclass holds the study's settings and checks them in ``__post_init__`` (a bad one is a
``ValueError`` before anything runs), and has

- ``files``: the report's files, relative to the study's folder;
- ``runs``, if its protocol depends on them (held-out seeds after the first R, as ablation's
  and deadends' confirmation): the runner then refuses any other ``runs``;
- either, for one experiment run in the study's folder, ``configurations()``, ``labels()``
  and ``groups()`` (None: the configurations' own labels, one baseline group), as
  :class:`~ose_marl.studies.table1.Table1`; its ``report(result, context)`` gets that
  experiment's :class:`~ose_marl.running.experiments.ExperimentResult`;
- or, for several experiments, ``phases(results)``: a list of
  :class:`~ose_marl.studies.runner.Phase` (a sub-folder and a
  :class:`~ose_marl.running.experiments.Plan` of configurations, labels, groups, and whether each
  configuration is timed on its own), all declared up front where they do not depend on results
  (then all are checked before the disk), and its ``report(results, context)`` gets every phase's
  result by folder;
- ``report``: writes the files (atomically: :func:`ose_marl.atomic.write_atomic_text`) from the
  results and ``context`` (:class:`~ose_marl.studies.runner.StudyContext`: the folder, runs,
  statistics, engine, wall seconds) and returns what the command prints.

Then ``run_study(MyStudy(...), runs, out=..., **options)`` runs it, resumable (``resume``),
on any backend, and the same seeds give the same files. Derive configurations with
:meth:`ose_marl.config.TrainConfig.override`, never by building sections by hand, so that every
setting of the base configuration reaches every configuration the study runs.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ose_marl.running.experiments import Plan
    from ose_marl.studies.runner import (
        Phase,
        PhasedStudy,
        Study,
        StudyContext,
        StudyResult,
        run_study,
    )

#: The names below are imported on first use, so that the command line reads the studies'
#: declarations (:mod:`ose_marl.studies.command_line`) without loading the runner.
_LAZY = {
    "Plan": "ose_marl.running.experiments",
    "Phase": "ose_marl.studies.runner",
    "PhasedStudy": "ose_marl.studies.runner",
    "Study": "ose_marl.studies.runner",
    "StudyContext": "ose_marl.studies.runner",
    "StudyResult": "ose_marl.studies.runner",
    "run_study": "ose_marl.studies.runner",
}

__all__ = ["Phase", "PhasedStudy", "Plan", "Study", "StudyContext", "StudyResult", "run_study"]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'ose_marl.studies' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
