"""The scaling study: does OSE help more as the world grows, as the paper's closing claim says?

The paper ends on "generally applicable ... with large scale state space", but measures one
10 x 10 world. This study runs the same comparison on a ladder of worlds, from the paper's map up
to 100 x 100 cells with 32 robots, and on each rung measures, for both algorithms, the baseline
and OSE in each of the given readings:

- success: the fraction of runs in which every robot reached the goal in the final episode, with
  its Wilson interval, and the share of the robots that did;
- the paired excess difference (docs/semantics.md#intervals): OSE's run excess minus the baseline's
on the same
  seeds, with its bootstrap interval, and the same relative to the baseline's excess (the
  figure's y), bootstrapped as a ratio of paired means;
- the fraction of the free cells that a robot eliminated by the end of its run;
- the configuration's wall time and robot-steps.

**The scaling rule** (:func:`rung_config`): every rung keeps the paper's K = 100 episodes and
the excess window W = 50, and truncates episodes after ``max_cycles = 5 x H x W`` steps, the
paper's 500 on its 10 x 10 grid. A robot in a bigger world needs more steps per episode (its
first episodes explore most of the world before they find the goal) but not more episodes:
with this rule the baseline of either algorithm reached the goal with every robot in the final
episode of every run we ran on every rung of the default ladder, its steps per episode falling
about 10- to 45-fold from the first episode to the last. A tighter ``max_cycles`` (50 x the
side) left half the robots of the 100 x 100 rung short of the goal after 100 episodes.

**The default ladder** (:data:`LADDER`) alternates two generated kinds, ``random`` (20% obstacle
cells) and ``rooms`` (7 x 7 rooms joined by doors), after the paper's map, with
``round(0.32 x side)`` robots (the paper's 3 on 10 x 10, 32 on 100 x 100). Mazes are left out:
one-cell corridors jam when robots meet head on, and the baseline itself does not learn there
(at 30 x 30 with 8 robots, a quarter of Q(lambda)'s runs ended with every robot at the goal).

Readings are :class:`ose_marl.config.EliminationConfig` overrides, by name (:data:`READINGS`):
by default the reading of docs/semantics.md#ose-readings and the ablation's best setting on the
paper map (:mod:`ose_marl.studies.ablation`, docs/ablation.md), which was harmless there but not
confirmed faster: the paper's claim would be that size is what it needs. A reading may also
set another elimination rule (``rule=dead_end``): the report then names the rule that ran
(``DeadEnd``, as the configuration's label does), not OSE.

**Runs for a verdict** (:data:`MIN_RUNS`): the study was designed with, and docs/scaling.md
reports, :data:`RUNS` = 10 paired runs per configuration and rung; below that the report shows
every figure with its interval and says "too few runs for a verdict" instead of where a reading
wasted fewer or more steps. A rung's kind (the figure's axis) comes from what made its map
(:mod:`ose_marl.studies.worlds`), not its name; the same cells under two names are one rung.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ose_marl.atomic import write_atomic_text, write_parquet_atomic
from ose_marl.config import ALGORITHMS, EliminationConfig, TrainConfig
from ose_marl.envs.maps import GridMap, load_map, reachable_from_goal
from ose_marl.evaluation.intervals import Statistics, bootstrap_interval
from ose_marl.evaluation.metrics import run_excess
from ose_marl.running.experiments import ExperimentResult, Plan
from ose_marl.running.folders import label_slug
from ose_marl.studies.runner import Phase, StudyContext, run_study
from ose_marl.studies.scaling_command import FILES, LADDER, RUNS, RUNS_DIR
from ose_marl.studies.scaling_report import plot_scaling, scaling_markdown
from ose_marl.studies.worlds import distinct_worlds, world_origin
from ose_marl.tables import SUMMARY_SCHEMA

#: The runs the study was designed with (:data:`RUNS`): fewer give figures and no verdict.
MIN_RUNS = 10
#: The name of each elimination rule as the configurations' labels have it
#: (:attr:`ose_marl.config.TrainConfig.label`): what the report calls a reading's rows.
RULE_NAMES = {"ose": "OSE", "dead_end": "DeadEnd", "ose+dead_end": "OSE+DeadEnd"}
#: The scaling rule (module docstring): episodes, excess window, steps per cell of max_cycles.
EPISODES = 100
WINDOW = 50
CYCLES_PER_CELL = 5
#: The readings compared by default: the project's decisions (no overrides), and the best setting of
#: the ablation on the paper map (docs/ablation.md: Q(lambda)'s selection winner; harmless there,
#: its speed-up not confirmed on held-out seeds), to see whether size is what it needs.
READINGS: dict[str, dict[str, Any]] = {
    "spec": {},
    "ablation-best": {"counters": "visited", "connectivity": 8, "initial_threshold": 8.0},
}
#: The summary's columns (:data:`ose_marl.tables.SUMMARY_SCHEMA`) that scaling.parquet keeps,
#: copied by name from each configuration's summary row.
SUMMARY_COLUMNS = (
    "config", "algorithm", "runs", "success_rate", "success_low", "success_high", "excess_steps",
    "excess_steps_low", "excess_steps_high", "delta_excess", "delta_excess_low",
    "delta_excess_high", "final_steps",
)  # fmt: skip
#: The study's own columns.
OWN_SCHEMA: dict[str, pl.DataType] = {
    "rung": pl.Int64(),  # 0 for the smallest world
    "map": pl.String(),
    "height": pl.Int64(),
    "width": pl.Int64(),
    "free_cells": pl.Int64(),  # cells from which the goal can be reached
    "robots": pl.Int64(),
    "episodes": pl.Int64(),
    "max_cycles": pl.Int64(),
    "reading": pl.String(),  # null for the baseline
    "robots_at_goal": pl.Float64(),  # share of the robots at the goal in the final episode
    "relative_delta": pl.Float64(),  # delta_excess / the baseline's excess_steps
    "relative_delta_low": pl.Float64(),
    "relative_delta_high": pl.Float64(),
    "eliminated_fraction": pl.Float64(),  # of free_cells, mean over runs and robots; null: baseline
    "robot_steps": pl.Int64(),
    "wall_seconds": pl.Float64(),
}
#: scaling.parquet: one row per (rung, configuration), in this column order; the summary's
#: columns have the summary's types.
SCALING_SCHEMA: dict[str, pl.DataType] = {
    name: SUMMARY_SCHEMA[name] if name in SUMMARY_COLUMNS else OWN_SCHEMA[name]
    for name in (
        "rung", "map", "height", "width", "free_cells", "robots", "episodes", "max_cycles",
        "config", "algorithm", "reading", "runs", "success_rate", "success_low", "success_high",
        "robots_at_goal", "excess_steps", "excess_steps_low", "excess_steps_high", "delta_excess",
        "delta_excess_low", "delta_excess_high", "relative_delta", "relative_delta_low",
        "relative_delta_high", "eliminated_fraction", "final_steps", "robot_steps",
        "wall_seconds",
    )
}  # fmt: skip


def rung_config(world: GridMap, base: TrainConfig) -> TrainConfig:
    """``base`` on ``world`` with the scaling rule's episodes and ``max_cycles``.

    Examples
    --------
    >>> config = rung_config(load_map("paper"), TrainConfig())
    >>> config.episodes, config.max_cycles
    (100, 500)
    """
    cycles = CYCLES_PER_CELL * world.height * world.width
    return base.override({"map": world, "episodes": EPISODES, "max_cycles": cycles})


def rung_configs(
    world: GridMap, base: TrainConfig, readings: Mapping[str, Mapping[str, Any]]
) -> list[tuple[TrainConfig, str | None]]:
    """Per algorithm its baseline, then OSE in each reading: ``(config, reading name)``."""
    config = rung_config(world, base)
    configs: list[tuple[TrainConfig, str | None]] = []
    for algorithm in ALGORITHMS:
        learner = {"learner.algorithm": algorithm}
        configs.append((config.override({**learner, "elimination.enabled": False}), None))
        for name, overrides in readings.items():
            reading = {**learner, **elimination_overrides(overrides), "elimination.enabled": True}
            configs.append((config.override(reading), name))
    return configs


def elimination_overrides(reading: Mapping[str, Any]) -> dict[str, Any]:
    """A reading's :class:`~ose_marl.config.EliminationConfig` fields as dotted names, for
    :meth:`TrainConfig.override`: ``{"counters": "visited"}`` ->
    ``{"elimination.counters": "visited"}``."""
    return {f"elimination.{name}": value for name, value in reading.items()}


def parse_reading(text: str) -> tuple[str, dict[str, Any]]:
    """A reading from the command line: a name of :data:`READINGS` or of
    :data:`ose_marl.studies.ablation.READINGS`, or ``field=value[,field=value...]`` of
    :class:`~ose_marl.config.EliminationConfig`.

    Examples
    --------
    >>> parse_reading("visited+protect-starts")
    ('visited+protect-starts', {'counters': 'visited', 'protect_starts': True})
    >>> parse_reading("initial_threshold=16,counters=visited")
    ('initial_threshold=16,counters=visited', {'initial_threshold': 16.0, 'counters': 'visited'})
    """
    from ose_marl.studies.ablation import READINGS as NAMED

    text = text.strip()
    named = {**NAMED, **READINGS}
    if text in named:
        return text, dict(named[text])
    if "=" not in text:
        raise ValueError(
            f"reading {text!r} is neither a named reading ({', '.join(named)}) nor "
            "field=value pairs (e.g. counters=visited,initial_threshold=16)"
        )
    kinds = {item.name: item.type for item in fields(EliminationConfig) if item.name != "enabled"}
    overrides: dict[str, Any] = {}
    for pair in text.split(","):
        name, _, value = (part.strip() for part in pair.partition("="))
        if name not in kinds:
            raise ValueError(
                f"reading {text!r}: unknown setting {name!r} (known: {', '.join(kinds)})"
            )
        overrides[name] = _setting_value(text, name, value, kinds[name])
    try:  # every value checked, with the config's own messages
        TrainConfig().override(elimination_overrides(overrides))
    except ValueError as error:
        raise ValueError(f"reading {text!r}: {error}") from None
    return text, overrides


def _setting_value(text: str, name: str, value: str, kind: str) -> Any:
    try:
        if kind == "bool":
            if value.lower() not in ("true", "false"):
                raise ValueError
            return value.lower() == "true"
        if kind == "int":
            return int(value)
        if kind == "float":
            return float(value)
    except ValueError:
        raise ValueError(f"reading {text!r}: {name}={value!r} is not a {kind}") from None
    return value


@dataclass
class ScalingResult:
    """The study's table (:data:`SCALING_SCHEMA`), its report and where both were written."""

    table: pl.DataFrame
    markdown: str
    out: Path
    seconds: float
    notes: list[str] = field(default_factory=list)
    """What the user should be told (a killed process's lock taken over, ...)."""


@dataclass(frozen=True)
class Scaling:
    """The study's declaration: one phase per rung (its configurations, by
    :func:`rung_configs`, each run on its own and timed, with the share of the free cells it
    eliminated), then the report."""

    ladder: tuple[GridMap, ...]
    runs: int
    readings: Mapping[str, Mapping[str, Any]]
    base: TrainConfig
    files: tuple[str, ...] = FILES
    notes: tuple[str, ...] = field(default=(), compare=False)
    """Each duplicate map of the ladder left out (the same cells as another rung:
    :func:`ose_marl.studies.worlds.distinct_worlds`); set by ``__post_init__``."""

    def __post_init__(self) -> None:
        _check_arguments(list(self.ladder), self.runs, dict(self.readings))
        ladder, notes = distinct_worlds(self.ladder)
        object.__setattr__(self, "ladder", tuple(ladder))
        object.__setattr__(self, "notes", tuple(notes))

    def rung_folder(self, rung: int) -> str:
        return f"{RUNS_DIR}/{rung}-{label_slug(self.ladder[rung].name)}"

    def phases(self, results: Mapping[str, ExperimentResult]) -> list[Phase]:
        """Every rung, up front."""
        phases = []
        for rung, world in enumerate(self.ladder):
            configs = [config for config, _ in rung_configs(world, self.base, self.readings)]
            free = reachable_from_goal(world.obstacle, world.goal).reshape(-1)
            measure = partial(_eliminated_share, free)
            phases.append(Phase(self.rung_folder(rung), Plan(configs, timed=True, measure=measure)))
        return phases

    def report(self, results: Mapping[str, ExperimentResult], context: StudyContext):
        """``scaling.parquet``, ``scaling.png`` and ``scaling.md``; the study's result."""
        rows = []
        for rung, world in enumerate(self.ladder):
            result = results[self.rung_folder(rung)]
            rows += _rung_rows(rung, world, self.base, self.readings, result, context.statistics)
        table = pl.DataFrame(rows, schema=SCALING_SCHEMA, orient="row")
        confidence, out = context.statistics.confidence, context.out
        rules = {name: self.reading_rule(name) for name in self.readings}
        kinds = {world.name: world_origin(world).description for world in self.ladder}
        markdown = scaling_markdown(
            table, runs=context.runs, seed=self.base.seed, readings=self.readings,
            confidence=confidence, seconds=context.seconds, rules=rules, notes=self.notes,
            kinds=kinds, episodes=EPISODES, window=WINDOW, cycles_per_cell=CYCLES_PER_CELL,
            min_runs=MIN_RUNS,
        )  # fmt: skip
        write_parquet_atomic(table, out / "scaling.parquet")
        plot_scaling(table, out / "scaling.png", confidence=confidence, rules=rules, kinds=kinds)
        write_atomic_text(out / "scaling.md", markdown)
        return ScalingResult(table, markdown, out, context.seconds, list(self.notes))

    def reading_rule(self, reading: str) -> str:
        """The name of the rule a reading runs (:data:`RULE_NAMES`): ``OSE``, ``DeadEnd``."""
        overrides = elimination_overrides(self.readings[reading])
        rule = self.base.override({**overrides, "elimination.enabled": True}).elimination.rule
        return RULE_NAMES[rule]


def run_scaling(
    ladder: Sequence[str | GridMap] = LADDER,
    runs: int = RUNS,
    *,
    out: str | os.PathLike[str] = "results/scaling",
    readings: Mapping[str, Mapping[str, Any]] | None = None,
    base: TrainConfig | None = None,
    statistics: Statistics | None = None,
    **options: Any,
) -> ScalingResult:
    """Run the study (:class:`Scaling`) through the runner and write :data:`FILES` into
    ``out``.

    Every rung is one experiment in its own folder under ``out/runs`` (:data:`RUNS_DIR`), its
    configurations timed one at a time; run i of every configuration on every rung uses the
    seed ``base.seed + i``, so OSE and its baseline are paired. ``options`` go to
    :func:`ose_marl.studies.runner.run_study` (``backend``, ``workers``, ``engine``,
    ``progress``, ``resume``, ``force``): ``out`` is created, probed and locked before any run;
    an existing study in ``out`` is refused unless ``force`` (start over) or ``resume``
    (finished configurations are read back, with the wall time and eliminated share they
    measured: the files are those of an uninterrupted run).
    """
    statistics = Statistics(window=WINDOW) if statistics is None else statistics
    if statistics.window != WINDOW:
        raise ValueError(
            f"statistics.window={statistics.window}: the scaling rule fixes the excess window "
            f"W = {WINDOW} on every rung"
        )
    study = Scaling(
        tuple(load_map(world) for world in ladder), runs,
        dict(READINGS if readings is None else readings),
        TrainConfig() if base is None else base,
    )  # fmt: skip
    result = run_study(study, runs, out=out, statistics=statistics, **options)
    result.report.notes = list(dict.fromkeys([*study.notes, *result.notes]))
    return result.report


def _check_arguments(worlds: list[GridMap], runs: int, readings: dict) -> None:
    if not worlds:
        raise ValueError("the ladder is empty: give at least one map")
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 2:
        raise ValueError(f"runs={runs!r} is out of range: the intervals need an integer >= 2")
    if not readings:
        raise ValueError("no reading of OSE given: pass at least one (e.g. spec)")
    seen: dict[Any, str] = {}
    for name, overrides in readings.items():
        settings = TrainConfig().override(elimination_overrides(overrides)).elimination
        if settings in seen:
            raise ValueError(
                f"the readings {seen[settings]} and {name} give the same elimination settings: "
                "give each one once"
            )
        seen[settings] = name


def _eliminated_share(
    free: np.ndarray, config: TrainConfig, eliminated_at: np.ndarray | None
) -> dict[str, float | None]:
    """A configuration's measure: the share of the free cells (``free``: per state) a robot had
    eliminated by the end of its run, the mean over runs and robots (None without
    elimination)."""
    if not config.elimination.enabled or eliminated_at is None:
        return {"eliminated": None}
    # (runs, robots, states) -> each robot's share of the free cells, then the mean.
    mask = eliminated_at[..., free] > 0
    return {"eliminated": float(mask.sum(axis=-1).mean() / free.sum())}


def _rung_rows(rung, world, base, readings, result, statistics) -> list[dict[str, Any]]:
    """One rung's rows: its experiment's summary and the study's columns."""
    free = reachable_from_goal(world.obstacle, world.goal).reshape(-1)
    reading_of = {config.label: reading for config, reading in rung_configs(world, base, readings)}
    episodes = result.table
    rule = rung_config(world, base)
    rows = []
    for row in result.summary.iter_rows(named=True):
        label = row["config"]
        part = episodes.filter(pl.col("config") == label)
        baseline = part["baseline"][0]
        relative = (None, None, None)
        if label != baseline:
            reference = episodes.filter(pl.col("config") == baseline)
            relative = relative_delta(part, reference, statistics=statistics)
        final = part.filter(pl.col("episode") == rule.episodes)
        rows.append(
            {
                "rung": rung,
                "map": world.name,
                "height": world.height,
                "width": world.width,
                "free_cells": int(free.sum()),
                "robots": world.n_robots,
                "episodes": rule.episodes,
                "max_cycles": rule.max_cycles,
                **{name: row[name] for name in SUMMARY_COLUMNS},
                "reading": reading_of[label],
                "robots_at_goal": final["reached_goal"].cast(pl.Float64).mean(),
                "relative_delta": relative[0],
                "relative_delta_low": relative[1],
                "relative_delta_high": relative[2],
                "eliminated_fraction": result.measures[label]["eliminated"],
                "robot_steps": int(part["steps"].sum()),
                "wall_seconds": result.measures[label]["wall_seconds"],
            }
        )
    return rows


def relative_delta(
    variant: pl.DataFrame,
    baseline: pl.DataFrame,
    *,
    statistics: Statistics | None = None,
    window: int = WINDOW,
) -> tuple[float, float | None, float | None]:
    """The paired excess difference relative to the baseline's excess, mean(v - b) / mean(b)
    over runs, with its percentile-bootstrap interval (run indices resampled jointly); the excess
    over episodes 1..``window``.

    ``variant``, ``baseline``: one configuration's rows each (``run, seed, episode, steps,
    shortest_path``), with the same seeds.

    Examples
    --------
    >>> rows = {"run": [0, 1], "seed": [0, 1], "episode": [1, 1], "robot": ["robot_0"] * 2,
    ...         "shortest_path": [2, 2]}
    >>> base = pl.DataFrame({**rows, "steps": [6, 10]})    # excess 4 and 8: mean 6
    >>> ose = pl.DataFrame({**rows, "steps": [5, 8]})      # excess 3 and 6: 1.5 fewer
    >>> relative_delta(ose, base)[0]
    -0.25
    """
    ours, theirs = run_excess(variant, window=window), run_excess(baseline, window=window)
    if ours["seed"].to_list() != theirs["seed"].to_list():
        raise ValueError("relative_delta: the variant's runs and the baseline's have other seeds")
    x, y = ours["excess"].to_numpy(), theirs["excess"].to_numpy()

    def ratio(x, y, axis=-1):
        return np.mean(x - y, axis=axis) / np.mean(y, axis=axis)

    statistics = Statistics(window=WINDOW) if statistics is None else statistics
    low, high = bootstrap_interval(
        (x, y), ratio, paired=True, confidence=statistics.confidence,
        resamples=statistics.resamples, seed=statistics.seed,
    )  # fmt: skip
    return float(ratio(x, y)), low, high
