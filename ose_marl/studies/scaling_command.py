"""The ``scaling`` command's declaration (:mod:`ose_marl.studies.command_line`) and the study's
defaults it shows (the ladder of worlds, the runs) and files, apart from the study
(:mod:`ose_marl.studies.scaling`, which imports them from here) so that ``ose-marl --help`` reads
them without loading the runner."""

from __future__ import annotations

from ose_marl.running.choices import MAX_RUNS
from ose_marl.studies.command_line import Option, StudyCommand, bounded_int, comma_list

#: The worlds, smallest first: the paper's map, then random and rooms maps growing to 100 x 100.
LADDER = (
    "paper",
    "random-20x20-r6-s1",
    "rooms-30x30-r10-s1",
    "random-50x50-r16-s1",
    "rooms-70x70-r22-s1",
    "random-100x100-r32-s1",
)
#: Runs per configuration and rung.
RUNS = 10
#: What the study writes into its folder.
FILES = ("scaling.parquet", "scaling.md", "scaling.png")
#: Each rung is a phase: an experiment in ``runs/<rung>-<map>/`` whose configurations run one
#: at a time, timed, with the share of free cells each eliminated kept beside its time
#: (:data:`ose_marl.running.experiments.MEASURES_FILE`), so that ``resume`` continues a killed study
#: with the files of an uninterrupted one.
RUNS_DIR = "runs"


#: The ``scaling`` command (:mod:`ose_marl.studies.command_line`).
COMMAND = StudyCommand(
    name="scaling",
    help="the scaling study: baseline and OSE on worlds from 10 x 10 up to 100 x 100",
    description="On every map of --ladder, both algorithms as baseline and with OSE in each "
    "--reading, --runs runs each, episodes and max_cycles by the rule in "
    "ose_marl/studies/scaling.py.",
    files=FILES,
    experiments=f"in {RUNS_DIR}/<rung>/ for each map",
    parts=("own", "ladder", "backend"),
    options=(
        Option(
            ("--ladder",),
            {
                "type": comma_list(str),
                "default": list(LADDER),
                "metavar": "LIST",
                "help": f"comma-separated maps, smallest first (default: {','.join(LADDER)})",
            },
        ),
        Option(
            ("--runs",),
            {
                "type": bounded_int(2, MAX_RUNS),
                "default": RUNS,
                "help": "runs per configuration and map; run i uses seed --seed + i (default: "
                f"{RUNS})",
            },
        ),
        Option(
            ("--reading",),
            {
                "action": "append",
                "metavar": "READING",
                "help": "a reading of OSE: spec, ablation-best, a name of the ablation's readings "
                "(e.g. visited+protect-starts) or FIELD=VALUE,... of the elimination settings; "
                "repeat for several (default: spec and ablation-best, see "
                "ose_marl/studies/scaling.py)",
            },
        ),
    ),
    out="results/scaling",
)
