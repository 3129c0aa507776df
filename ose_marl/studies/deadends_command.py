"""The ``deadends`` command's declaration (:mod:`ose_marl.studies.command_line`) and the study's
worlds, default runs and files, apart from the study (:mod:`ose_marl.studies.deadends`, which
imports them from here) so that ``ose-marl --help`` reads them without loading the runner."""

from __future__ import annotations

from ose_marl.studies.command_line import Option, StudyCommand, bounded_int, comma_list

#: Maze openings (0: perfect maze; 0.1: the generator's default), sides and robot counts.
OPENINGS = (0.0, 0.1, 0.3)
SIDES = (21, 41, 61)
ROBOTS = (1, 4, 8)


def maze_name(side: int, robots: int = 1, openings: float = 0.1, seed: int = 0) -> str:
    """The generator's name of a maze.

    >>> maze_name(21, openings=0)
    'maze-21x21-r1-s0-openings0'
    """
    suffix = "" if openings == 0.1 else f"-openings{openings:g}"
    return f"maze-{side}x{side}-r{robots}-s{seed}{suffix}"


#: Every world of the pre-registration: mazes, then the nulls (rooms, random, the paper's map).
FULL_LADDER: tuple[str, ...] = (
    *(maze_name(side, robots, openings) for openings in OPENINGS for robots in ROBOTS
      for side in SIDES),
    *(f"{kind}-{side}x{side}-r1-s0" for kind in ("rooms", "random") for side in SIDES),
    "paper",
)  # fmt: skip
#: The default subset (measured at about 8 s per one-robot 21 x 21 world and 5 runs, 210 s per
#: 61 x 61 maze, 480 s per 61 x 61 maze with 8 robots: the 61 x 61 worlds do not fit 20 minutes
#: on two shared cores): every 21 x 21 world of the pre-registration, the paper's map, and the
#: one-robot 41 x 41 mazes.
LADDER: tuple[str, ...] = (
    *(maze_name(21, robots, openings) for openings in OPENINGS for robots in ROBOTS),
    *(maze_name(41, 1, openings) for openings in OPENINGS),
    "rooms-21x21-r1-s0",
    "random-21x21-r1-s0",
    "paper",
)
#: Runs per configuration and phase by default, those the rule was written for
#: (:data:`~ose_marl.studies.deadends_protocol.MIN_RUNS`: no verdict below them).
RUNS = 10
#: What the study writes into its folder beside the experiment's own files.
FILES = ("deadends.parquet", "deadends.md", "deadends.png")


#: The ``deadends`` command (:mod:`ose_marl.studies.command_line`).
COMMAND = StudyCommand(
    name="deadends",
    help="the pre-registered dead-ends study: dead-end filling and a count bonus on mazes "
    "and null worlds, with held-out confirmation",
    description="On every map of --ladder, both algorithms as baseline, OSE, dead-end "
    "filling (k=3 after each episode; k=1 after each step), a count bonus and bonus + "
    "dead-end filling, --runs runs on selection seeds and --runs more on held-out "
    "confirmation seeds; judged by the rule in ose_marl/studies/deadends.py. A preset of "
    "ose-marl rules: rules --preset deadends runs the same.",
    files=FILES,
    parts=("own", "ladder", "backend"),
    options=(
        Option(
            ("--ladder",),
            {
                "type": comma_list(str),
                "default": list(LADDER),
                "metavar": "LIST",
                "help": f"comma-separated maps (default: {','.join(LADDER)}; the pre-registered "
                "full ladder is ose_marl.studies.deadends.FULL_LADDER)",
            },
        ),
        Option(
            ("--runs",),
            {
                "type": bounded_int(1, 1_000_000),
                "default": RUNS,
                "help": "runs per configuration and phase: selection seeds --seed..--seed+R-1, "
                f"confirmation --seed+R..--seed+2R-1 (default: {RUNS})",
            },
        ),
    ),
    out="results/deadends",
)
