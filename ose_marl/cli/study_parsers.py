"""The parsers of the commands that run studies, each built from the study's own declaration of
its command line (``COMMAND``, a :class:`ose_marl.studies.command_line.StudyCommand`) over the
shared flags of :mod:`ose_marl.cli.options`. A study's ``--help`` lists the files it writes from
that declaration (its ``FILES``, which its record ``study.json`` lists too) and the
experiment's (:data:`ose_marl.running.folders.EXPERIMENT_FILES`).

A study declares its command in a module of its own, ``ose_marl/studies/<study>_command.py``,
beside the study: ``COMMAND`` and the defaults and files it shows, which the study imports from
there. That module imports only light modules (the configuration, the statistics' defaults,
:mod:`ose_marl.running.choices`), so that ``ose-marl --help`` and every command's ``--help``
load no numpy, polars, numba or PettingZoo (``tests/test_cli_startup.py``); the study itself is
imported by its handler, when the command runs. A new study command is that declaration, a
handler in :mod:`ose_marl.cli.study_commands` and one line of :data:`STUDIES`.
"""

from __future__ import annotations

import argparse
import importlib

from ose_marl.cli import study_commands as handlers
from ose_marl.cli.options import (
    MAX_WORKERS,
    WORKERS_HELP,
    add_backend_flags,
    add_config_flags,
    add_experiment_flags,
    add_record_flag,
    bounded_int,
    confidence_level,
)
from ose_marl.evaluation.intervals import CONFIDENCE
from ose_marl.running.choices import ENGINES
from ose_marl.running.folders import EXPERIMENT_FILES, STUDY_FILE
from ose_marl.studies.command_line import StudyCommand
from ose_marl.studies.estimates import TIME_LIMIT

#: The study commands in the order of ``ose-marl --help``: (the module that declares the
#: command, its handler).
STUDIES = (
    ("ose_marl.studies.single_command", handlers.command_experiment),
    ("ose_marl.studies.table1_command", handlers.command_table1),
    ("ose_marl.studies.ablation_command", handlers.command_ablation),
    ("ose_marl.studies.sweep_command", handlers.command_sweep),
    ("ose_marl.studies.scaling_command", handlers.command_scaling),
    ("ose_marl.studies.deadends_command", handlers.command_deadends),
    ("ose_marl.studies.rules_command", handlers.command_rules),
)


def add_parsers(commands) -> None:
    """Every study's command, from its module's ``COMMAND``."""
    for module, handler in STUDIES:
        add_study_parser(commands, importlib.import_module(module).COMMAND, handler)


def add_study_parser(commands, command: StudyCommand, handler) -> argparse.ArgumentParser:
    """The parser of ``command``: its groups of flags in the order it declares them."""
    parser = commands.add_parser(
        command.name,
        help=command.help,
        description=f"{command.description} {writes(command)}",
    )
    for part in command.parts:
        if part == "own":
            groups: dict[str, argparse._ArgumentGroup] = {}
            for option in command.options:
                where = parser
                if option.group is not None:
                    where = groups.setdefault(option.group, parser.add_argument_group(option.group))
                where.add_argument(*option.flags, **option.arguments)
        elif part == "experiment":
            add_experiment_flags(
                parser, runs=command.runs, out_help=command.out_help, runs_help=command.runs_help
            )
        elif part == "ladder":
            add_ladder_flags(parser, command)
        elif part == "backend":
            add_backend_flags(parser)
        elif part == "record":
            add_record_flag(parser, command.record)
        elif part == "config":
            add_config_flags(parser, per_config=False, study_sets=command.study_sets)
    parser.add_argument(
        "--yes",
        action="store_true",
        help="run the study even if its estimate (printed before the runs, an upper bound) "
        f"is more than {TIME_LIMIT / 3600:g} h; without it such a study is refused",
    )
    defaults = {"handler": handler}
    if command.out is not None and "experiment" in command.parts:
        defaults["out"] = command.out  # --out's own default is None: the command names a folder
    parser.set_defaults(**defaults)
    return parser


def writes(command: StudyCommand) -> str:
    """The sentence of a study's ``--help`` that lists what it writes into ``--out``: the
    report's files, then the experiments' files (and where, for a study of several) and the
    study's record."""
    report = f"{', '.join(command.files)}, " if command.files else ""
    where = f" {command.experiments}" if command.experiments else ""
    return (
        f"Writes into --out: {report}the experiment's {', '.join(EXPERIMENT_FILES)}{where}, "
        f"and {STUDY_FILE} (the study's record)."
    )


def add_ladder_flags(parser, command: StudyCommand) -> None:
    """The flags of a study that runs its own ladder of experiments: seed of run 0, confidence,
    --out, workers, engine, --force or --resume."""
    parser.add_argument(
        "--seed", type=bounded_int(0, 2**62), default=0, help="seed of run 0 (default: 0)"
    )
    parser.add_argument(
        "--confidence",
        type=confidence_level,
        default=CONFIDENCE,
        help=f"confidence level of every interval (default: {CONFIDENCE})",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=command.out,
        help=command.out_help or f"default: {command.out}",
    )
    parser.add_argument(
        "--workers", type=bounded_int(1, MAX_WORKERS), default=None, help=WORKERS_HELP
    )
    parser.add_argument(
        "--engine", choices=ENGINES, default="fast", help="fast or pettingzoo (default: fast)"
    )
    exclusive = parser.add_mutually_exclusive_group()
    exclusive.add_argument(
        "--force", action="store_true", help=f"replace the {command.name} study already in --out"
    )
    exclusive.add_argument(
        "--resume",
        action="store_true",
        help=f"continue the {command.name} study in --out: finished configurations are kept",
    )
