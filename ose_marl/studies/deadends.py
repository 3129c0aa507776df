"""The dead-ends study: where does elimination accelerate learning? Pre-registered.

OSE as published changes nothing measurable on the paper's map and at scale (docs/scaling.md).
Dead-end filling (docs/semantics.md#dead-end-filling) eliminates a cell once the robot's own failed
moves show that at most one way leads out of it; for a lone robot it cannot wall the robot off
(docs/semantics.md#dead-end-guarantee). This study measures, for both algorithms, whether it (or a
count bonus, docs/semantics.md#exploration-bonus) wastes fewer steps than the baseline, on worlds
with dead ends (mazes) and on worlds without many (the nulls).

**This docstring is the pre-registration: it was written and committed before the study's first
run, and ``deadends.md`` repeats it.**

*Worlds* (:data:`FULL_LADDER`): mazes with openings {0, 0.1, 0.3} (0: a perfect maze, a tree;
0.1 the generator's default) x sides {21, 41, 61} x robots {1, 4, 8}, map seed 0 (one layout
each); as nulls rooms and random worlds (generator defaults) of the same sides with one robot,
and the paper's map (3 robots). Names are the generator's: ``maze-21x21-r1-s0-openings0`` (the
default 0.1 carries no suffix: ``maze-21x21-r1-s0``).

*Configurations* (:data:`CONFIGURATIONS`, dotted overrides of :class:`~ose_marl.config
.TrainConfig` on the project's defaults), each for Q(lambda) and SARSA(lambda):

- ``baseline``: no elimination;
- ``ose``: OSE as in docs/semantics.md#ose with the project's defaults (p = 5, I0 = 32, h = 0);
- ``dead_end-k3``: dead-end filling, k = 3, after each episode, visited guard on;
- ``dead_end-k1-step``: dead-end filling, k = 1, after each step;
- ``bonus``: no elimination, count bonus beta = 1;
- ``bonus+dead_end-k3``: the bonus and ``dead_end-k3``.

*Protocol* (:func:`world_config`): K = 100 episodes, ``max_cycles = max(500, 5 x H x W)`` (the
scaling study's rule: 500 on the paper's 10 x 10, 2205 on 21 x 21). Two phases of R runs each
(:data:`PHASES`): selection on seeds ``seed .. seed + R - 1``, confirmation on the held-out seeds
``seed + R .. seed + 2R - 1``; within a phase run i of every configuration uses the same seed,
so each is paired with its baseline. R and the ladder are flags (``--runs``, ``--ladder``); the
default (:data:`LADDER`: every 21 x 21 world above, the paper's map and the one-robot 41 x 41
mazes; :data:`RUNS` = 10) is the subset that finishes within 20 minutes on two shared cores;
docs/rules.md says which runs it reports.

*Measured* per world, phase, algorithm and configuration (:data:`DEADENDS_SCHEMA`): the paired
excess difference against the baseline over episodes 1..50 and 1..100, absolute and relative to
the baseline's excess, with percentile-bootstrap intervals (docs/semantics.md#intervals); the
success rate Sp (runs with every robot at the goal in the final episode) with its Wilson interval
and the share of robots at the goal; walled-off runs (docs/semantics.md#walled-off) with the upper
bound of their Wilson interval; the share of the free cells in E at the end of a run; the final
episode's steps over the shortest path; the wall time of the configuration's runs.

**The rule, fixed before the first run** (:func:`verdict`). A configuration *helps* on a world
for an algorithm when, on the selection seeds **and** on the confirmation seeds,

1. the upper bound of its relative Δ excess over episodes 1..50 is below 0;
2. its walled-off runs are no more than the baseline's Wilson interval allows: walled runs / R
   <= the upper bound of the baseline's walled-off share (the baseline eliminates nothing, so
   this bound is that of 0 of R runs);
3. its success rate Sp is at least the lower bound of the baseline's Wilson interval.

It *hurts* when the lower bound of its relative Δ over 1..50 is above 0 on both phases; else the
verdict is *no effect shown* (the two phases disagree, or an interval holds 0). Nothing is
"best" except by this rule. ``ose-marl train``'s default (``rule = "ose"``, the paper's) stays;
docs/rules.md may *recommend* ``rule = "dead_end"`` on maps with dead ends only if
``dead_end-k3`` helps for both algorithms on every maze of the run with one robot, and hurts on
no null world.

*Added after the study ran, not part of the pre-registration: what the rule is applied to.*
The rule was written for R = 10 runs per phase (:data:`RUNS`, the default of the runs reported
in docs/rules.md); below :data:`~ose_marl.studies.deadends_protocol.MIN_RUNS` = 10 the study
reports its figures and says "too few runs for a verdict", with no verdict and no
recommendation. A world's family (maze by openings and robots, or null) comes from what made it
(:mod:`ose_marl.studies.worlds`), never from its name: a generated maze is a maze, every other
world of known origin (generated rooms, random and open worlds, the built-in maps) is a null,
and a file map (kind unknown) is reported but of no family and outside the bar. The same cells
under two names are one world, run once.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import polars as pl

from ose_marl.atomic import write_atomic_text, write_parquet_atomic
from ose_marl.config import ALGORITHMS, TrainConfig
from ose_marl.envs.maps import GridMap, load_map
from ose_marl.evaluation.intervals import CONFIDENCE, Statistics
from ose_marl.running.experiments import ExperimentResult, Plan
from ose_marl.studies.command_line import check_held_out_seed
from ose_marl.studies.deadends_command import FILES, LADDER, RUNS
from ose_marl.studies.deadends_command import FULL_LADDER as FULL_LADDER  # the study's worlds
from ose_marl.studies.deadends_command import maze_name as maze_name
from ose_marl.studies.deadends_protocol import (
    BASELINE,
    CYCLES_PER_CELL,
    EPISODES,
    MIN_CYCLES,
    PHASES,
    Cell,
)
from ose_marl.studies.deadends_report import deadends_markdown, deadends_table, plot_deadends
from ose_marl.studies.runner import Phase, StudyContext, run_study
from ose_marl.studies.worlds import distinct_worlds

# --------------------------------------------------------------------------------------------
# The declaration's data (worlds, configurations, phases, protocol); :class:`Deadends` runs it
# on the study runner.
# --------------------------------------------------------------------------------------------

#: name -> dotted overrides of TrainConfig fields (``section.field``), on the project defaults.
CONFIGURATIONS: dict[str, dict[str, Any]] = {
    "baseline": {"elimination.enabled": False},
    "ose": {},
    "dead_end-k3": {"elimination.rule": "dead_end", "elimination.closed_after": 3},
    "dead_end-k1-step": {
        "elimination.rule": "dead_end",
        "elimination.closed_after": 1,
        "elimination.timing": "step",
    },
    "bonus": {"elimination.enabled": False, "learner.exploration_bonus": 1.0},
    "bonus+dead_end-k3": {
        "elimination.rule": "dead_end",
        "elimination.closed_after": 3,
        "learner.exploration_bonus": 1.0,
    },
}
#: The pre-registered rule as deadends.md repeats it: the paragraph of this module's docstring.
RULE = (__doc__ or "").partition("(:func:`verdict`).")[2].partition("Nothing is")[0]

# --------------------------------------------------------------------------------------------


def world_config(world: GridMap, base: TrainConfig, episodes: int = EPISODES) -> TrainConfig:
    """``base`` on ``world`` with the protocol's episodes (fewer only for tests) and
    ``max_cycles``.

    >>> config = world_config(load_map("paper"), TrainConfig())
    >>> config.episodes, config.max_cycles
    (100, 500)
    """
    cycles = max(MIN_CYCLES, CYCLES_PER_CELL * world.height * world.width)
    return base.override({"map": world, "episodes": episodes, "max_cycles": cycles})


def apply_overrides(config: TrainConfig, overrides: Mapping[str, Any]) -> TrainConfig:
    """``config`` with dotted overrides (``learner.x``, ``elimination.y`` or a top-level field):
    :meth:`TrainConfig.override`, each value checked by its field.

    >>> apply_overrides(TrainConfig(), CONFIGURATIONS["dead_end-k3"]).label
    'DeadEnd-Q(lambda)'
    """
    return config.override(overrides)


def study_cells(
    worlds: Sequence[GridMap],
    runs: int,
    base: TrainConfig,
    configurations: Mapping[str, Mapping[str, Any]] = CONFIGURATIONS,
    episodes: int = EPISODES,
) -> list[Cell]:
    """Every configuration the study runs, in order: world, phase, algorithm, configuration;
    phase b's configurations start at seed ``base.seed + b * runs`` (:data:`PHASES`)."""
    cells = []
    for world in worlds:
        for phase, block in PHASES.items():
            seeded = world_config(world, base.with_seed(base.seed + block * runs), episodes)
            for algorithm in ALGORITHMS:
                for name, overrides in configurations.items():
                    config = seeded.override({"learner.algorithm": algorithm, **overrides})
                    cells.append(Cell(world, phase, algorithm, name, config))
    return cells


@dataclass
class DeadendsResult:
    """The study's table (:data:`DEADENDS_SCHEMA`), its report and where both were written."""

    table: pl.DataFrame
    markdown: str
    out: Path
    seconds: float
    notes: list[str]


@dataclass(frozen=True)
class Deadends:
    """The study's declaration: one phase, in the study's folder itself, of every cell
    (:func:`study_cells`), each run on its own and timed, and each summarized on its own (its
    own group: the study's Δ columns pair it with its world's baseline); then the report.

    ``runs`` is the study's runs per configuration and phase (the confirmation seeds follow the
    selection's): :func:`run_deadends` passes the same to the runner.
    """

    ladder: tuple[GridMap, ...]
    runs: int
    base: TrainConfig
    configurations: Mapping[str, Mapping[str, Any]]
    episodes: int = EPISODES
    files: tuple[str, ...] = FILES
    notes: tuple[str, ...] = field(default=(), compare=False)
    """What the user is told of the ladder: each duplicate map (the same cells as another)
    left out (:func:`ose_marl.studies.worlds.distinct_worlds`); set by ``__post_init__``."""

    #: How messages name the study.
    study_name: ClassVar[str] = "deadends"
    #: The configurations :meth:`run` runs unless told others.
    default_configurations: ClassVar[Mapping[str, Mapping[str, Any]]] = CONFIGURATIONS

    def __post_init__(self) -> None:
        _check_arguments(list(self.ladder), self.runs, self.configurations)
        check_held_out_seed(self.base.seed, self.runs, flag="seed", study=self.study_name)
        ladder, notes = distinct_worlds(self.ladder)
        object.__setattr__(self, "ladder", tuple(ladder))
        object.__setattr__(self, "notes", tuple(notes))

    @classmethod
    def run(
        cls,
        ladder: Sequence[str | GridMap],
        runs: int,
        *,
        out: str | os.PathLike[str],
        base: TrainConfig | None = None,
        confidence: float = CONFIDENCE,
        configurations: Mapping[str, Mapping[str, Any]] | None = None,
        episodes: int = EPISODES,
        **options: Any,
    ) -> DeadendsResult:
        """The study on ``ladder`` (names or maps) through the runner, its notes (duplicate maps
        left out, the runner's) on its result (:func:`run_deadends` says the rest)."""
        chosen = cls.default_configurations if configurations is None else configurations
        study = cls(
            tuple(load_map(world) for world in ladder), runs,
            TrainConfig() if base is None else base, dict(chosen), episodes,
        )  # fmt: skip
        result = run_study(
            study, runs, out=out, statistics=Statistics(confidence=confidence), **options
        )
        result.report.notes = list(dict.fromkeys([*study.notes, *result.notes]))
        return result.report

    def cells(self) -> list[Cell]:
        return study_cells(self.ladder, self.runs, self.base, self.configurations, self.episodes)

    def phases(self, results: Mapping[str, ExperimentResult]) -> list[Phase]:
        cells = self.cells()
        plan = Plan(
            [cell.config for cell in cells], [cell.label for cell in cells],
            list(range(len(cells))), files=self.files, timed=True,
        )  # fmt: skip
        return [Phase("", plan)]

    def report(self, results: Mapping[str, ExperimentResult], context: StudyContext):
        """``deadends.parquet``, ``deadends.png`` and ``deadends.md``
        (:mod:`ose_marl.studies.deadends_report`); the study's result."""
        result, out = results[""], context.out
        confidence = context.statistics.confidence
        cells = self.cells()
        times = {label: measured["wall_seconds"] for label, measured in result.measures.items()}
        table = deadends_table(cells, result.table, result.summary, times, runs=self.runs,
                               confidence=confidence)  # fmt: skip
        seconds = float(sum(times.values()))
        markdown = deadends_markdown(table, runs=self.runs, seed=self.base.seed,
                                     confidence=confidence, seconds=seconds,
                                     configurations=self.configurations,
                                     episodes=self.episodes, rule=RULE,
                                     notes=self.notes)  # fmt: skip
        write_parquet_atomic(table, out / "deadends.parquet")
        plot_deadends(table, out / "deadends.png", confidence=confidence)
        write_atomic_text(out / "deadends.md", markdown)
        return DeadendsResult(table, markdown, out, seconds, [*self.notes, *result.notes])


def run_deadends(
    ladder: Sequence[str | GridMap] = LADDER,
    runs: int = RUNS,
    *,
    out: str | os.PathLike[str] = "results/deadends",
    base: TrainConfig | None = None,
    confidence: float = CONFIDENCE,
    configurations: Mapping[str, Mapping[str, Any]] | None = None,
    episodes: int = EPISODES,
    **options: Any,
) -> DeadendsResult:
    """Run the study (:class:`Deadends`) through the runner and write its files into ``out``.

    The folder is the study's one experiment's: created, probed and locked before any run; a
    folder with files is refused unless ``resume`` (finished configurations are read back,
    ``configs/*.parquet``, with their wall times) or ``force``. ``options`` go to
    :func:`ose_marl.studies.runner.run_study` (``backend``, ``workers``, ``engine``,
    ``progress``, ``resume``, ``force``). The report's files are written atomically at the
    end; a resumed study writes the same bytes (wall times apart). ``episodes`` other than
    :data:`EPISODES` is for tests only (the report then says so).
    """
    return Deadends.run(
        ladder, runs, out=out, base=base, confidence=confidence, configurations=configurations,
        episodes=episodes, **options,
    )  # fmt: skip


def _check_arguments(worlds, runs, configurations) -> None:
    if not worlds:
        raise ValueError("the ladder is empty: give at least one map")
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise ValueError(f"runs={runs!r} is out of range: must be an integer >= 1")
    if BASELINE not in configurations:
        raise ValueError(f"the configurations need a {BASELINE!r} to pair every other with")
