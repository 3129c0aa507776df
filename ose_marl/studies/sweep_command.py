"""The ``sweep`` command's declaration (:mod:`ose_marl.studies.command_line`) and its default
runs, apart from its study (:mod:`ose_marl.studies.sweep`, which imports them from here) so that
``ose-marl --help`` reads them without loading the runner."""

from __future__ import annotations

from ose_marl.studies.command_line import Option, StudyCommand

#: Runs per grid point when neither the sweep file nor the caller says.
DEFAULT_RUNS = 20


#: The ``sweep`` command (:mod:`ose_marl.studies.command_line`).
COMMAND = StudyCommand(
    name="sweep",
    help="a base configuration and a grid of overrides from a file, run as one experiment",
    description="Run every grid point of GRID.toml (a [base] configuration, a [grid] of "
    "field = [values] and/or a list of [[points]]) --runs times and print one summary row "
    "per grid point; each grid point's acceleration is relative to the baseline "
    "(elimination.enabled = false) that shares its other settings. See docs/distributed.md "
    "and ose_marl/studies/sweep.py for the file's format.",
    files=(),
    parts=("own", "experiment", "backend", "record"),
    options=(Option(("grid",), {"metavar": "GRID.toml", "help": "the sweep file"}),),
    runs_help=f"the sweep file's runs, else {DEFAULT_RUNS}",
    out_help="output folder (default: a new folder results/sweep-<timestamp>)",
    record="sweep.rrd",
)
