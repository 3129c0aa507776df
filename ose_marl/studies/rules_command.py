"""The ``rules`` command's declaration (:mod:`ose_marl.studies.command_line`) and the study's
worlds, default runs, files and presets, apart from the study (:mod:`ose_marl.studies.rules`,
which imports them from here) so that ``ose-marl --help`` reads them without loading the runner.

A preset is a study over the same ladder machinery with its own defaults: ``rules`` (this
study) and ``deadends`` (:mod:`ose_marl.studies.deadends`: its ladder, configurations, runs,
pre-registered rule and files, exactly as ``ose-marl deadends`` runs it)."""

from __future__ import annotations

from ose_marl.studies import deadends_command
from ose_marl.studies.command_line import Option, StudyCommand, bounded_int, comma_list

#: The worlds of the pre-registration, the headline first.
LADDER: tuple[str, ...] = (
    "paper",
    "maze-21x21-r1-s0",
    "maze-21x21-r3-s0",
    "maze-15x15-r8-s0",
    "random-21x21-r3-s0",
    "rooms-21x21-r3-s0",
    "open-21x21-r3-s0",
)
#: Runs per configuration and phase by default, those docs/rules.md reports (the rule judges
#: from :data:`~ose_marl.studies.deadends_protocol.MIN_RUNS` on).
RUNS = 50
#: What the study writes into its folder beside the experiment's own files.
FILES = ("rules.parquet", "rules.md", "rules.png")
#: preset -> (its default ladder, its default runs, its files, its default folder).
PRESETS: dict[str, tuple[tuple[str, ...], int, tuple[str, ...], str]] = {
    "rules": (LADDER, RUNS, FILES, "results/rules"),
    "deadends": (
        deadends_command.LADDER,
        deadends_command.RUNS,
        deadends_command.FILES,
        deadends_command.COMMAND.out,
    ),
}

#: The ``rules`` command (:mod:`ose_marl.studies.command_line`).
COMMAND = StudyCommand(
    name="rules",
    help="the pre-registered rules study: OSE, dead-end filling and path-bound elimination "
    "against the baseline on the paper map, mazes with 1, 3 and 8 robots and null worlds, with "
    "held-out confirmation",
    description="On every map of --ladder, both algorithms as baseline, OSE, OSE with the best "
    "walk protected, dead-end filling, path-bound elimination and dead-end + path-bound, --runs "
    "runs on selection seeds and --runs more on held-out confirmation seeds; a rule per world "
    "family chosen and confirmed by the rule in ose_marl/studies/rules.py (docs/rules.md). "
    "--preset deadends runs the dead-ends study instead, as ose-marl deadends does.",
    files=FILES,
    parts=("own", "ladder", "backend"),
    options=(
        Option(
            ("--preset",),
            {
                "choices": tuple(PRESETS),
                "default": "rules",
                "help": "rules: this study (default); deadends: the dead-ends study, its own "
                "ladder, configurations, runs, rule and files (deadends.parquet, deadends.md, "
                "deadends.png; default --out results/deadends), the same as ose-marl deadends",
            },
        ),
        Option(
            ("--ladder",),
            {
                "type": comma_list(str),
                "default": None,
                "metavar": "LIST",
                "help": f"comma-separated maps (default: {','.join(LADDER)}; with --preset "
                "deadends, that study's)",
            },
        ),
        Option(
            ("--runs",),
            {
                "type": bounded_int(1, 1_000_000),
                "default": None,
                "help": "runs per configuration and phase: selection seeds --seed..--seed+R-1, "
                f"confirmation --seed+R..--seed+2R-1 (default: {RUNS}; with --preset deadends "
                f"{deadends_command.RUNS})",
            },
        ),
    ),
    out=None,
    out_help="default: results/rules, or with --preset deadends results/deadends",
)
