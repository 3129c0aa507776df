"""The ``table1`` command's declaration (:mod:`ose_marl.studies.command_line`) and the files the
study writes, apart from its study (:mod:`ose_marl.studies.table1`) so that ``ose-marl --help``
reads them without loading the runner."""

from __future__ import annotations

from ose_marl.evaluation.intervals import ABS_TOL, REL_TOL
from ose_marl.evaluation.published import PAPER_RUNS
from ose_marl.studies.command_line import Option, StudyCommand, non_negative_float

#: What the study writes beside the experiment's own files.
FILES = ("table1.md", "figure6.png", "delta.png", "config.json")

#: The ``table1`` command (:mod:`ose_marl.studies.command_line`).
COMMAND = StudyCommand(
    name="table1",
    help="the paper's protocol: Table 1 and Figure 6 beside the paper's numbers",
    description="Q(lambda) and SARSA(lambda), each as baseline and with OSE for p in "
    "1,3,5,7,9,11 (14 configurations), --runs runs each.",
    files=FILES,
    parts=("experiment", "backend", "own", "record", "config"),
    options=(
        Option(
            ("--rel-tol",),
            {
                "type": non_negative_float,
                "default": REL_TOL,
                "help": f"relative band of the convergence episode (default: {REL_TOL})",
            },
            group="convergence (docs/semantics.md#convergence)",
        ),
        Option(
            ("--abs-tol",),
            {
                "type": non_negative_float,
                "default": ABS_TOL,
                "help": f"absolute band of the convergence episode, in steps (default: {ABS_TOL})",
            },
            group="convergence (docs/semantics.md#convergence)",
        ),
    ),
    runs=PAPER_RUNS,
    out="results/table1",
    out_help="output folder (default: results/table1)",
    record="table1.rrd",
)
