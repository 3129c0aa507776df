"""The ``experiment`` command's declaration (:mod:`ose_marl.studies.command_line`), apart from its
study (:mod:`ose_marl.studies.single`) so that ``ose-marl --help`` reads it without loading the
runner."""

from __future__ import annotations

from ose_marl.config import ALGORITHMS
from ose_marl.evaluation.published import PAPER_STARTS
from ose_marl.studies.command_line import Option, StudyCommand, comma_list, start_or_none

#: The ``experiment`` command (:mod:`ose_marl.studies.command_line`).
COMMAND = StudyCommand(
    name="experiment",
    help="many runs of several configurations, in parallel; writes Parquet tables",
    description="Run every combination of --algorithms and --elimination-starts --runs "
    "times and print the Table-1-shaped summary. The other flags set what they share.",
    files=(),
    parts=("own", "experiment", "backend", "record", "config"),
    options=(
        Option(
            ("--algorithms",),
            {
                "type": comma_list(str),
                "default": list(ALGORITHMS),
                "metavar": "LIST",
                "help": f"comma-separated (default: {','.join(ALGORITHMS)})",
            },
        ),
        Option(
            ("--elimination-starts",),
            {
                "type": comma_list(start_or_none),
                "default": list(PAPER_STARTS),
                "metavar": "LIST",
                "help": "comma-separated elimination starts p, 'none' for the baseline (default: "
                f"{','.join('none' if start is None else str(start) for start in PAPER_STARTS)}; "
                "with a --rule that has no start, such as dead_end or path_bound: none,1, the "
                "baseline and the rule)",
            },
        ),
    ),
    runs=20,
    out_help="output folder (default: a new folder results/experiment-<timestamp>)",
    record="experiment.rrd",
)
