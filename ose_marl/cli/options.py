"""What the commands share: the parser class, the configuration flags generated from the
dataclasses of :mod:`ose_marl.config`, argument types, and the flags of every command that runs
an experiment (``--runs``, ``--workers``, ``--engine``, the statistics, ``--backend``).

Building the parsers imports no numpy, polars, numba or PettingZoo (``ose-marl --help`` starts at
once): what they show comes from light modules (the configuration's dataclasses, the statistics'
defaults, :mod:`ose_marl.running.choices`), and the heavy ones load when a command runs.
"""

from __future__ import annotations

import argparse
import re
import sys
import typing
from collections.abc import Sequence
from dataclasses import MISSING, fields
from typing import TYPE_CHECKING, Any

from ose_marl.config import NESTED_SECTIONS, EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.evaluation.intervals import (
    ABS_TOL,
    BOOTSTRAP_SEED,
    CONFIDENCE,
    MAX_RESAMPLES,
    REL_TOL,
    RESAMPLES,
    WINDOW,
    Statistics,
    minimum_resamples,
)
from ose_marl.running.choices import BACKENDS, ENGINES, MAX_RUNS
from ose_marl.settings import SettingError, UnreadSetting
from ose_marl.studies.command_line import (  # the argument types, one definition
    bounded_int,
    confidence_level,
)

if TYPE_CHECKING:
    from ose_marl.running.backends import Backend

PROG = "ose-marl"
#: Exit status of a user mistake (argparse's own), of Ctrl-C (128 + SIGINT) and of a closed
#: output pipe (128 + SIGPIPE, as if the pipe's signal had ended the command).
USAGE_ERROR, INTERRUPTED, BROKEN_PIPE = 2, 130, 141

#: The configuration sections: (name, dataclass); "training" is TrainConfig's own fields.
SECTIONS: tuple[tuple[str, type], ...] = (
    ("learner", LearnerConfig),
    ("elimination", EliminationConfig),
    ("training", TrainConfig),
)
#: Flag names that differ from ``--<field-name>``; the aliases after the first are the paper's
#: symbols, which users know.
FLAG_NAMES = {
    ("learner", "trace_decay"): ("--trace-decay", "--lambda", "--lam"),
    ("elimination", "enabled"): ("--elimination",),
    ("elimination", "start"): ("--elimination-start",),
    ("elimination", "insignificance_step"): ("--insignificance-step", "--mu"),
    ("elimination", "initial_threshold"): ("--initial-threshold", "--i0"),
    ("elimination", "threshold_warmup"): ("--threshold-warmup", "--h"),
}
#: Fields the experiment commands set per configuration instead of taking one value.
PER_CONFIG_FIELDS = {("learner", "algorithm"), ("elimination", "enabled"), ("elimination", "start")}
#: How a value is written on the command line, when that is not obvious from the help.
SYNTAX_NOTES = {
    (
        "training",
        "rewards",
    ): "; write them as --rewards -1,10,-2 or --rewards=-1,10,-2",
}
#: Flags whose value may start with '-' (a negative number): argparse would take ``--rewards
#: -1,10,-2``'s value for a flag of its own, and say "expected one argument".
DASHED_VALUE_FLAGS = ("--rewards", "--size")
#: A value that starts with '-' and a digit: a number, never a flag.
_DASHED_VALUE = re.compile(r"-\.?\d")
#: ``--connect`` without a URL: rerun's default viewer address (resolved when recording).
#: Largest sensible --workers: more processes than cores only add start-up and memory.
MAX_WORKERS = 256
#: The one help text of --workers, for every command that runs experiments.
WORKERS_HELP = (
    "worker processes (default: every core; 1 runs in this process); with --backend ray the "
    "CPUs of the private instance, or with --address the most tasks at once (default: every "
    "CPU of the cluster)"
)


def attach_dashed_values(argv: Sequence[str]) -> list[str]:
    """``argv`` with the value of each of :data:`DASHED_VALUE_FLAGS` that starts with '-' and a
    digit attached to its flag: ``--rewards -1,10,-2`` becomes ``--rewards=-1,10,-2``, which
    argparse reads as the user meant (and a malformed value then gets its flag's own message,
    ``--size -5x5`` what a size is). Nothing after ``--`` is touched."""
    attached: list[str] = []
    arguments = iter(argv)
    for argument in arguments:
        if argument == "--":
            attached += [argument, *arguments]
            break
        if argument in DASHED_VALUE_FLAGS:
            value = next(arguments, None)
            if value is not None and _DASHED_VALUE.match(value):
                attached.append(f"{argument}={value}")
                continue
            attached += [argument] if value is None else [argument, value]
            continue
        attached.append(argument)
    return attached


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (and exit status 2, as argparse's)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(USAGE_ERROR, f"{PROG}: error: {message} (see {self.prog} --help)\n")


# -- configuration flags ----------------------------------------------------------------------


#: The types of the configuration's fields by their annotations' text (:mod:`ose_marl.config`
#: postpones annotations; resolving ``GridMap`` would load the world).
_FIELD_TYPES = {"bool": bool, "int": int, "float": float, "str": str}


def _config_fields(section: str, cls: type):
    """The plain (non-section) fields of ``cls`` with their types: bool, int, float, str, a
    nested section's dataclass, or the annotation's text (the map, the rewards)."""
    for item in fields(cls):
        if section == "training" and item.name in ("learner", "elimination"):
            continue
        nested = NESTED_SECTIONS.get((section, item.name))
        yield item, nested or _FIELD_TYPES.get(item.type, item.type)


def _default(item) -> Any:
    """A field's default, as declared (a map by its name: nothing is loaded)."""
    return item.default_factory() if item.default is MISSING else item.default


def _rewards(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(value) for value in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not three numbers MOVE,GOAL,BUMP (e.g. --rewards=-1,10,-2)"
        )
    return values


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(f"{item:g}" for item in value)
    if isinstance(value, bool):
        return "on" if value else "off"
    return str(getattr(value, "name", value))


def add_config_flags(
    parser: argparse.ArgumentParser,
    *,
    per_config: bool = True,
    study_sets: tuple[tuple[str, str], ...] = (),
) -> None:
    """One flag per configuration field, grouped by section; ``per_config=False`` leaves out
    the fields an experiment sets per configuration (algorithm, elimination on/off and start),
    ``study_sets`` the (section, field)s a study sets from flags of its own (so they are refused,
    never accepted and dropped)."""
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="load a whole configuration from a TOML file ([learner], [elimination] tables and "
        "the training settings at top level) or a run's .json; flags given explicitly override it",
    )
    for section, cls in SECTIONS:
        group = parser.add_argument_group(f"{section} settings")
        nested = []
        for item, kind in _config_fields(section, cls):
            if not per_config and (section, item.name) in PER_CONFIG_FIELDS:
                continue
            if (section, item.name) in study_sets:
                continue
            if (section, item.name) in NESTED_SECTIONS:  # a rule's own: a group of its own
                nested.append((item, kind))
                continue
            _add_flag(group, section, item, kind, _default(item))
        for item, kind in nested:
            # elimination.path_bound.slack: --path-bound-slack, in "elimination.path_bound
            # settings", the section's help as the group's description.
            where = f"{section}.{item.name}"
            subgroup = parser.add_argument_group(
                f"{where} settings", item.metadata["help"].replace("%", "%%")
            )
            for sub, sub_kind in _config_fields(where, kind):
                if (where, sub.name) in study_sets:
                    continue
                _add_flag(subgroup, where, sub, sub_kind, _default(sub), prefix=item.name)


def _add_flag(group, section: str, item, kind: type, default: Any, *, prefix: str = "") -> None:
    """The flag of one configuration field, ``dest`` its dotted name; in a nested section
    (``prefix``) ``--<prefix>-<field>``."""
    help_text = item.metadata["help"]
    if (section, item.name) in SYNTAX_NOTES:
        help_text += " " + SYNTAX_NOTES[section, item.name]
    options: dict[str, Any] = {
        "dest": f"{section}.{item.name}",
        "default": argparse.SUPPRESS,  # only explicitly given flags override a --config
        "help": f"{help_text} (default: {_show(default)})".replace("%", "%%"),
    }
    if kind is bool:
        options["action"] = argparse.BooleanOptionalAction
    elif kind in (int, float, str):
        options.update(type=kind, metavar=item.name.upper())
    elif item.name == "rewards":
        options.update(type=_rewards, metavar="MOVE,GOAL,BUMP")
    else:  # the map: a name, a path or map text, resolved by TrainConfig
        options.update(type=str, metavar=item.name.upper())
    flag = "--" + "-".join(part for part in (prefix, item.name) if part).replace("_", "-")
    names = FLAG_NAMES.get((section, item.name), (flag,))
    group.add_argument(*names, **options)


def build_config(args: argparse.Namespace) -> TrainConfig:
    """The ``--config`` file (or the defaults) with every explicitly given flag applied, through
    :meth:`TrainConfig.override` (a flag's ``dest`` is its field's dotted name). A value a
    field refuses is named by its flag: ``--seed 4611686018427387905 is out of range: ...``."""
    base = TrainConfig.from_file(args.config) if args.config else TrainConfig()
    sections = {section for section, _ in SECTIONS}
    given: dict[str, Any] = {}
    flags: dict[str, tuple[str, str]] = {}
    for dest, value in vars(args).items():
        section, dot, name = dest.partition(".")
        if dot and section in sections:
            setting = name if section == "training" else dest
            given[setting] = value
            flags[setting] = (section, name)
    if given.get("elimination.enabled") is False:
        others = [setting for setting in given if setting.startswith("elimination.")]
        others.remove("elimination.enabled")
        if others:
            flag = _flag(*flags[others[0]])
            raise ValueError(
                f"--no-elimination runs no elimination rule, so {flag} "
                f"{_show(given[others[0]])} would change nothing: drop {flag}, or drop "
                "--no-elimination"
            )
    try:
        return base.override(given)
    except SettingError as error:
        if error.setting not in flags:
            raise
        flag, shown = _flag(*flags[error.setting]), _show(given[error.setting])
        if isinstance(error, UnreadSetting):
            # A rule that runs may have a setting of that name of its own (path-bound
            # elimination's closed_after, visited_guard, timing): name its flag too.
            own = [
                f", or {_flag('elimination', f'{nested}.{error.name}')} for the {nested} rule's own"
                for (owner, nested), kind in NESTED_SECTIONS.items()
                if owner == error.owner and nested in error.rule.split("+")
                and error.name in {item.name for item in fields(kind)}
            ]  # fmt: skip
            also = own[0] if own else ""
            raise ValueError(
                f"{flag} {shown} is read only by the {error.owners} rule, which --rule "
                f"{error.rule} does not run, so it would change nothing: drop {flag}, or use "
                f"--rule {error.remedy}{also}"
            ) from None
        raise ValueError(error.named(flag, shown)) from None


def _flag(section: str, name: str) -> str:
    """The flag of a configuration field (``name`` dotted within its section, as a nested
    section's ``path_bound.slack``: ``--path-bound-slack``)."""
    return FLAG_NAMES.get((section, name), ("--" + name.replace("_", "-").replace(".", "-"),))[0]


def progress_bar(total: int, unit: str):
    from tqdm import tqdm

    # disable=None: no bar when stderr is not a terminal (logs, CI, tests).
    return tqdm(
        total=total, unit=unit, desc=unit + "s", disable=None, file=sys.stderr, dynamic_ncols=True
    )


def make_backend(name: str, *, workers: int | None = None, address: str | None = None) -> Backend:
    """:func:`ose_marl.running.backends.make_backend`, whose module loads when a command runs."""
    from ose_marl.running import backends

    return backends.make_backend(name, workers=workers, address=address)


def backend_from_args(args: argparse.Namespace) -> Backend:
    """The backend that :func:`add_backend_flags`' flags (and ``--workers``) choose."""
    return make_backend(args.backend, workers=args.workers, address=args.address)


def experiment_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of :func:`ose_marl.running.experiments.run_experiment` that the flags
    of :func:`add_experiment_flags` and :func:`add_backend_flags` set."""
    window = WINDOW if args.window is None else args.window
    if args.window is not None and hasattr(args, "config"):
        episodes = build_config(args).episodes
        if window > episodes:
            raise ValueError(
                f"--window {window} is more than --episodes {episodes}: the excess steps would "
                f"average all {episodes} episodes, not {window}; use --window {episodes} or less"
            )
    from ose_marl.running.backends import LocalBackend

    backend = backend_from_args(args)
    if isinstance(backend, LocalBackend) and args.workers and backend.workers < args.workers:
        print_notes(
            [
                f"--workers {args.workers} is more than the {backend.workers} cores this "
                f"process may use: running {backend.workers} (more processes than cores only "
                "add start-up time and a few hundred MB of memory each)"
            ]
        )
    return {
        "backend": backend,
        "workers": args.workers,
        "engine": args.engine,
        "resume": args.resume,
        "statistics": statistics_from_args(args),
        "yes": getattr(args, "yes", False),
    }


def statistics_from_args(args: argparse.Namespace) -> Statistics:
    """The one :class:`~ose_marl.evaluation.intervals.Statistics` of a command, from its statistics
    flags (a command without a flag, such as ``--rel-tol`` outside ``table1``, has its default)."""
    resamples, confidence = (
        getattr(args, "resamples", RESAMPLES),
        getattr(args, "confidence", CONFIDENCE),
    )
    if resamples < minimum_resamples(confidence):
        raise ValueError(
            f"--resamples {resamples} is too few for intervals at --confidence {confidence:g}: "
            f"use --resamples {minimum_resamples(confidence)} or more, so that every interval "
            "has a resample beyond each bound (1 gives a zero-width interval)"
        )
    return Statistics(
        # --window's default is None, so that a value given can be checked against --episodes.
        window=WINDOW if getattr(args, "window", None) is None else args.window,
        confidence=getattr(args, "confidence", CONFIDENCE),
        rel_tol=getattr(args, "rel_tol", REL_TOL),
        abs_tol=getattr(args, "abs_tol", ABS_TOL),
        resamples=getattr(args, "resamples", RESAMPLES),
        seed=getattr(args, "bootstrap_seed", BOOTSTRAP_SEED),
    )


def print_notes(notes: list[str]) -> None:
    for note in notes:
        print(f"{PROG}: note: {note}", file=sys.stderr)


def add_backend_flags(parser: argparse.ArgumentParser) -> None:
    """``--backend local|ray`` and ``--address``, for every command that runs an experiment
    (with ``--workers``, which :func:`_add_experiment_flags` adds); see
    :func:`backend_from_args`."""
    group = parser.add_argument_group("where the runs happen")
    group.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local: a pool of processes on this machine; ray: a Ray cluster, a private one on "
        "this machine unless --address is given (needs pip install 'ose-marl[ray]'); both give "
        "identical files (default: local)",
    )
    group.add_argument(
        "--address",
        metavar="HOST:PORT",
        default=None,
        help="with --backend ray: join the running cluster whose head node is there (port 6379 "
        "unless `ray start --port` said otherwise), or 'auto' for the one started on this "
        "machine; the cluster keeps running afterwards",
    )


def add_experiment_flags(
    parser: argparse.ArgumentParser, *, runs: int | None, out_help: str, runs_help: str = ""
) -> None:
    group = parser.add_argument_group("experiment")
    group.add_argument(
        "--runs",
        type=bounded_int(1, MAX_RUNS),
        default=runs,
        help="independent runs per configuration; run i uses seed --seed + i "
        f"(default: {runs_help or runs})",
    )
    group.add_argument("--out", metavar="DIR", default=None, help=out_help)
    group.add_argument(
        "--workers",
        type=bounded_int(1, MAX_WORKERS),
        default=None,
        help=WORKERS_HELP,
    )
    group.add_argument(
        "--engine",
        choices=ENGINES,
        default="fast",
        help="fast (compiled, many runs at once) or pettingzoo (the reference loop); "
        "both give identical tables (default: fast)",
    )
    statistics = parser.add_argument_group("statistics (docs/semantics.md#intervals)")
    statistics.add_argument(
        "--window",
        type=bounded_int(1, 1_000_000),
        default=None,  # WINDOW; None tells a value given (and checked against --episodes)
        help=f"episodes 1..W over which excess steps are averaged (default: {WINDOW})",
    )
    statistics.add_argument(
        "--confidence",
        type=confidence_level,
        default=CONFIDENCE,
        help="confidence level of every interval in the summary, the reports and the "
        f"recording (default: {CONFIDENCE})",
    )
    add_bootstrap_flags(statistics)
    exclusive = group.add_mutually_exclusive_group()
    exclusive.add_argument(
        "--resume",
        action="store_true",
        help="continue the experiment in --out: finished configurations are kept",
    )
    exclusive.add_argument(
        "--force",
        action="store_true",
        help="start over in a non-empty --out, removing the files the experiment wrote",
    )


def add_bootstrap_flags(group) -> None:
    """``--resamples`` and ``--bootstrap-seed``, of every interval's percentile bootstrap."""
    group.add_argument(
        "--resamples",
        type=bounded_int(1, MAX_RESAMPLES),
        default=RESAMPLES,
        help=f"resamples of every percentile bootstrap (default: {RESAMPLES})",
    )
    group.add_argument(
        "--bootstrap-seed",
        type=bounded_int(0, 2**63 - 1),
        default=BOOTSTRAP_SEED,
        help="seed of the bootstrap's generator; the same input gives the same interval "
        f"(default: {BOOTSTRAP_SEED})",
    )


def add_record_flag(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument(
        "--record",
        action="store_true",
        help=f"also write {name} into --out: per configuration and robot, how often each cell "
        "is eliminated by each episode across runs, the mean curve with its interval, success "
        "by episode, and the cells eliminated in failed against successful runs (rerun)",
    )
