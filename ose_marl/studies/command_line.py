"""How a study declares its command line: a :class:`StudyCommand` beside the study's declaration,
from which :mod:`ose_marl.cli.study_parsers` builds the study's parser, and the argument types
its options use.

A study module declares ``COMMAND = StudyCommand(...)``: the command's name, its one-line help
and description, the files its report writes (the same ``FILES`` its record ``study.json``
lists), its own options (:class:`Option`, argparse's arguments as data) and which of the shared
option groups it takes, in the order its ``--help`` shows them:

- ``"experiment"``: ``--runs``, ``--out``, ``--workers``, ``--engine``, the statistics,
  ``--resume`` / ``--force``;
- ``"ladder"``: a study that runs its own ladder of worlds: ``--seed``, ``--confidence``,
  ``--out``, ``--workers``, ``--engine``, ``--force`` / ``--resume``;
- ``"backend"``: ``--backend``, ``--address``;
- ``"record"``: ``--record`` (the experiment recording :attr:`StudyCommand.record`);
- ``"config"``: one flag per configuration field;
- ``"own"``: where the study's own options stand.

Each shared group is declared once, with one help text, in :mod:`ose_marl.cli.options`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ose_marl.config import MAX_EPISODES, MAX_SEED

#: The shared option groups a study may take (module docstring).
PARTS = ("experiment", "ladder", "backend", "record", "config", "own")


@dataclass(frozen=True)
class Option:
    """One option of a study's own: the flags (or a positional name) and argparse's keyword
    arguments, shown in argument group ``group`` (None: the parser's options)."""

    flags: tuple[str, ...]
    arguments: dict[str, Any] = field(default_factory=dict)
    group: str | None = None


@dataclass(frozen=True)
class StudyCommand:
    """The command line of a study (module docstring)."""

    name: str
    help: str
    description: str
    files: tuple[str, ...]
    """The report's files, as the study's record lists them."""
    parts: tuple[str, ...]
    options: tuple[Option, ...] = ()
    experiments: str = ""
    """Where the experiments' files go, for a study of several ("" : in --out itself)."""
    runs: int | None = None
    """``--runs``' default (the "experiment" group)."""
    runs_help: str = ""
    """What ``--runs``' help says of its default, where that is not ``runs``."""
    out: str | None = None
    """``--out``'s default; None: the command chooses (a new folder per run)."""
    out_help: str = ""
    record: str | None = None
    """The experiment recording ``--record`` writes into ``--out``."""
    study_sets: tuple[tuple[str, str], ...] = ()
    """Configuration fields the study sets from options of its own (no flag of their own)."""

    def __post_init__(self) -> None:
        unknown = [part for part in self.parts if part not in PARTS]
        if unknown:
            raise ValueError(f"{self.name}: unknown option group(s) {unknown}; known: {PARTS}")
        if ("record" in self.parts) != (self.record is not None):
            raise ValueError(f"{self.name}: a 'record' group needs the recording's name")


# -- argument types ---------------------------------------------------------------------------


def comma_list(kind: Callable[[str], Any]) -> Callable[[str], list[Any]]:
    """A comma-separated list of ``kind``."""

    def parse(text: str) -> list[Any]:
        items = [item.strip() for item in text.split(",") if item.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"{text!r} is an empty list")
        return [kind(item) for item in items]

    return parse


def start_or_none(text: str) -> int | None:
    """An elimination start p, or ``none`` for the baseline."""
    if text.lower() == "none":
        return None
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= MAX_EPISODES:
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither 'none' (the baseline) nor an episode number in "
            f"[1, {MAX_EPISODES}]"
        )
    return value


def bounded_int(low: int, high: int) -> Callable[[str], int]:
    """An integer in [low, high]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = low - 1
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer in [{low}, {high}]")
        return value

    return parse


def non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number >= 0")
    return value


def check_starts(
    starts: list[int | None],
    episodes: int,
    *,
    flag: str = "--elimination-start",
    remedy: str | None = None,
) -> None:
    """Elimination starts given after the last episode would never eliminate, although the
    label says ``p=...``: refused (``train``'s and ``experiment``'s starts, ``table1``'s
    protocol; ``flag`` names where the starts come from)."""
    late = [start for start in starts if start is not None and start > episodes]
    if late:
        baseline = "--no-elimination" if flag == "--elimination-start" else "none"
        if remedy is None:
            remedy = (
                f"use a start of at most {episodes}, more --episodes, or {baseline} for the "
                "baseline"
            )
        raise ValueError(
            f"{flag} {','.join(map(str, late))} {'is' if len(late) == 1 else 'are'} after the "
            f"last episode (--episodes "
            f"{episodes}): the run would never eliminate, yet be labelled p={late[0]}; {remedy}"
        )


def check_held_out_seed(seed: int, runs: int, *, flag: str = "--seed", study: str) -> None:
    """A study with held-out confirmation runs: its selection on seeds ``seed .. seed + R - 1``,
    its confirmation on ``seed + R .. seed + 2R - 1``, whose configurations' seed ``seed + R``
    must fit :data:`~ose_marl.config.MAX_SEED`: a larger ``seed`` is refused naming ``flag``
    and its largest value for these runs, not a seed derived from it."""
    if isinstance(seed, int) and isinstance(runs, int) and seed + runs > MAX_SEED >= seed:
        given = f"--runs {runs}" if flag.startswith("--") else f"runs={runs}"
        raise ValueError(
            f"{flag} {seed} is too large for {study} with {given}: its confirmation runs "
            f"use the seeds {flag} + {runs} .. {flag} + {2 * runs - 1}, and a configuration's "
            f"seed may be at most {MAX_SEED} (2**62); use {flag} {MAX_SEED - runs} or less"
        )


def show_list(values) -> str:
    return ",".join(f"{value:g}" for value in values)


def confidence_level(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a confidence level in (0, 1)")
    return value
