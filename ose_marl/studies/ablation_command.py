"""The ``ablation`` command's declaration (:mod:`ose_marl.studies.command_line`) and the study's
defaults it shows (the readings, the grid of I0 and h, the start, the runs) and files, apart from
the study (:mod:`ose_marl.studies.ablation`, which imports them from here) so that
``ose-marl --help`` reads them without loading the runner."""

from __future__ import annotations

from typing import Any

from ose_marl.config import ALGORITHMS
from ose_marl.studies.command_line import (
    Option,
    StudyCommand,
    bounded_int,
    comma_list,
    show_list,
)

#: The readings compared: name -> EliminationConfig overrides. "spec" is docs/semantics.md#ose's
#: decisions.
READINGS: dict[str, dict[str, Any]] = {
    "spec": {},
    "visited": {"counters": "visited"},
    "non-strict": {"minimum": "non-strict"},
    "exclude": {"eliminated_neighbours": "exclude"},
    "figure3": {"threshold_schedule": "figure3"},
    "protect-starts": {"protect_starts": True},
    "8-neighbours": {"connectivity": 8},
    "visited+protect-starts": {"counters": "visited", "protect_starts": True},
    "8-neighbours+protect-starts": {"connectivity": 8, "protect_starts": True},
    "visited+8-neighbours": {"counters": "visited", "connectivity": 8},
}
#: The threshold grid: I0 and h of I(k) = I0 exp(h / k).
INITIAL_THRESHOLDS = (8.0, 16.0, 32.0, 64.0)
THRESHOLD_WARMUPS = (0.0, 5.0, 20.0)
#: The elimination start p of every setting: the paper's best (Table 1, p = 5).
ELIMINATION_START = 5
#: Runs per setting and phase.
RUNS = 100
#: What the study writes into its folder, beside the phases' folders.
FILES = ("ablation.parquet", "ablation.md", "ablation.png")


#: The ``ablation`` command (:mod:`ose_marl.studies.command_line`). I0 and h are the grid's
#: (--initial-thresholds, --threshold-warmups): no configuration flag of their own.
COMMAND = StudyCommand(
    name="ablation",
    help="the pre-registered ablation of OSE's readings x I0 x h, with held-out confirmation",
    description="Compare every reading of OSE (and combinations) over a grid of I0 and h "
    "on both algorithms by the paired excess metric; select the best on seeds "
    "seed..seed+R-1 by the rule in ose_marl/studies/ablation.py and confirm it on seeds "
    "seed+R..seed+2R-1.",
    files=FILES,
    experiments="in each of selection/ and confirmation/",
    parts=("experiment", "own", "config", "backend"),
    options=(
        Option(
            ("--readings",),
            {
                "type": comma_list(str),
                "default": list(READINGS),
                "metavar": "LIST",
                "help": f"readings to compare (default: all: {','.join(READINGS)})",
            },
            group="the grid",
        ),
        Option(
            ("--initial-thresholds",),
            {
                "type": comma_list(float),
                "default": list(INITIAL_THRESHOLDS),
                "metavar": "LIST",
                "help": f"I0 values (default: {show_list(INITIAL_THRESHOLDS)})",
            },
            group="the grid",
        ),
        Option(
            ("--threshold-warmups",),
            {
                "type": comma_list(float),
                "default": list(THRESHOLD_WARMUPS),
                "metavar": "LIST",
                "help": f"h values (default: {show_list(THRESHOLD_WARMUPS)})",
            },
            group="the grid",
        ),
        Option(
            ("--algorithms",),
            {
                "type": comma_list(str),
                "default": list(ALGORITHMS),
                "metavar": "LIST",
                "help": f"comma-separated (default: {','.join(ALGORITHMS)})",
            },
            group="the grid",
        ),
        Option(
            ("--start",),
            {
                "type": bounded_int(1, 1_000_000),
                "default": ELIMINATION_START,
                "help": f"elimination start p of every setting (default: {ELIMINATION_START})",
            },
            group="the grid",
        ),
    ),
    runs=RUNS,
    out="results/ablation",
    out_help="output folder (default: results/ablation)",
    study_sets=(("elimination", "initial_threshold"), ("elimination", "threshold_warmup")),
)
