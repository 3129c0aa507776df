"""The rules study: which elimination rule, if any, wastes fewer steps, on which worlds, with how
many robots? Pre-registered.

Three rules decide which states enter a robot's eliminated set E (docs/rules.md): OSE as
published (docs/semantics.md#ose), dead-end filling (docs/semantics.md#dead-end-filling), which
cannot wall a lone robot off, and path-bound elimination (docs/semantics.md#path-bound), whose
guarantee holds for any number of robots once a robot has reached its goal. This study measures
each, their combination and OSE protected by the best walk against the baseline, for both
algorithms, on the paper's map (the headline), on mazes with 1, 3 and 8 robots, and on worlds
without many dead ends (random, rooms, open).

**This docstring is the pre-registration: it was written and committed before the study's first
run, and docs/rules.md repeats it.**

*Worlds* (:data:`LADDER`): ``paper`` (the paper's map, 3 robots); ``maze-21x21-r1-s0``,
``maze-21x21-r3-s0`` and ``maze-15x15-r8-s0`` (generated mazes at the generator's default
openings 0.1: 1, 3 and 8 robots; the 8-robot maze is 15 x 15 so that the study fits its time);
``random-21x21-r3-s0``, ``rooms-21x21-r3-s0`` and ``open-21x21-r3-s0`` (3 robots each). One
layout each (map seed 0). A world's family comes from what made it
(:mod:`ose_marl.studies.worlds`), never from its name: the paper map; generated mazes by
openings and robots; each other generated kind by its robots; a file map (kind unknown) is
reported and of no family.

*Configurations* (:data:`CONFIGURATIONS`, dotted overrides of :class:`~ose_marl.config
.TrainConfig` on the project's defaults), each for Q(lambda) and SARSA(lambda):

- ``baseline``: no elimination;
- ``ose``: OSE with the project's defaults (p = 5, I0 = 32, h = 0);
- ``ose+protect``: the same with ``protect_best_walk`` (docs/semantics.md#best-walk);
- ``dead_end``: dead-end filling, k = 3, visited guard on, after each episode;
- ``path_bound``: path-bound elimination, k = 3, visited guard on, slack 0, after each episode;
- ``dead_end+path_bound``: both, each with those settings.

*Protocol*: the dead-ends study's (:mod:`ose_marl.studies.deadends_protocol`): K = 100
episodes, ``max_cycles = max(500, 5 x H x W)``, two phases of R runs each, selection on seeds
``seed .. seed + R - 1`` and confirmation on the held-out seeds ``seed + R .. seed + 2R - 1``;
within a phase run i of every configuration uses the same seed, so each is paired with its
baseline. R = :data:`RUNS` = 50 by default, the run docs/rules.md reports; the rule below is
applied from :data:`~ose_marl.studies.deadends_protocol.MIN_RUNS` = 10 runs per phase, and below
them the study reports its figures and judges nothing.

*Measured* per world, phase, algorithm and configuration (:data:`RULES_SCHEMA`): the paired
excess difference against the baseline over episodes 1..50 and 1..100, absolute and relative to
the baseline's excess, with percentile-bootstrap intervals (docs/semantics.md#intervals); the
success rate Sp with its Wilson interval; walled-off runs (docs/semantics.md#walled-off) with
their Wilson interval; the share of the free cells in E at the end of a run; the final episode's
steps over the shortest path; **the reachable share** over 1..50 and 1..100
(docs/semantics.md#reachable-share): one minus the baseline's excess in the episodes in which
the paired runs are still identical, over the baseline's whole excess, with its interval; the
wall time of the configuration's runs.

**The rule, fixed before the first run** (:func:`recommend`).

1. *Per world* (the dead-ends study's :func:`~ose_marl.studies.deadends_protocol.verdict`): a
   configuration *helps* on a world for an algorithm when, on the selection seeds and on the
   confirmation seeds, the upper bound of its relative Δ excess over episodes 1..50 is below 0,
   its walled-off runs / R are at most the upper bound of the baseline's walled-off share, and
   its Sp is at least the lower bound of the baseline's Sp interval. It *hurts* when the lower
   bound of its relative Δ over 1..50 is above 0 on both phases; else *no effect shown*.
2. *Selection, per family and algorithm, on the selection seeds only*: among the non-baseline
   configurations whose selection rows, on every world of the family, have the upper bound of the
   relative Δ over 1..50 below 0 and pass the two safety conditions of 1, the one with the lowest
   relative Δ over 1..50 (the mean over the family's worlds); ties go to the earlier of
   :data:`CONFIGURATIONS`. If none qualifies, nothing is selected.
3. *Confirmation*: the selected configuration is *recommended* for the family and algorithm when
   its verdict (1) is *helps* on every world of the family; else it is "selected, not confirmed".
4. A configuration is recommended for a family when it is recommended for both algorithms.
5. ``ose-marl train``'s default (``rule = "ose"``, the paper's) changes only if a configuration
   other than ``ose`` is recommended (4) for the paper map; docs/rules.md then says so and the
   default follows it.

Nothing is "best" except by this rule.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import polars as pl

from ose_marl.atomic import write_atomic_text, write_parquet_atomic
from ose_marl.config import ALGORITHMS, TrainConfig
from ose_marl.envs.maps import GridMap
from ose_marl.evaluation.intervals import CONFIDENCE
from ose_marl.running.experiments import ExperimentResult
from ose_marl.studies.deadends import Deadends, DeadendsResult
from ose_marl.studies.deadends_protocol import BASELINE, EPISODES, too_few_runs
from ose_marl.studies.deadends_report import deadends_table
from ose_marl.studies.rules_command import FILES, LADDER, RUNS
from ose_marl.studies.rules_report import (
    RULES_SCHEMA,
    Decision,
    family,
    plot_rules,
    reachable_columns,
    rules_markdown,
)
from ose_marl.studies.runner import StudyContext

#: name -> dotted overrides of TrainConfig fields, on the project defaults; the order breaks ties.
CONFIGURATIONS: dict[str, dict[str, Any]] = {
    "baseline": {"elimination.enabled": False},
    "ose": {},
    "ose+protect": {"elimination.protect_best_walk": True},
    "dead_end": {"elimination.rule": "dead_end"},
    "path_bound": {"elimination.rule": "path_bound"},
    "dead_end+path_bound": {"elimination.rule": "dead_end+path_bound"},
}
#: The pre-registered rule as rules.md repeats it: the numbered paragraphs of the docstring.
RULE = (__doc__ or "").partition("(:func:`recommend`).")[2].partition("Nothing is")[0]


@dataclass(frozen=True)
class Rules(Deadends):
    """The study's declaration: the dead-ends study's cells and phase (one timed phase of every
    world, phase, algorithm and configuration, in the study's folder), with the rules' report."""

    files: tuple[str, ...] = FILES
    study_name: ClassVar[str] = "the rules study"
    default_configurations: ClassVar[Mapping[str, Mapping[str, Any]]] = CONFIGURATIONS

    def report(self, results: Mapping[str, ExperimentResult], context: StudyContext):
        """``rules.parquet``, ``rules.png`` and ``rules.md``; the study's result."""
        result, out = results[""], context.out
        confidence = context.statistics.confidence
        cells = self.cells()
        times = {label: measured["wall_seconds"] for label, measured in result.measures.items()}
        table = deadends_table(cells, result.table, result.summary, times, runs=self.runs,
                               confidence=confidence)  # fmt: skip
        reachable = reachable_columns(cells, result.table, confidence=confidence)
        table = table.join(reachable, on="label", how="left", maintain_order="left")
        table = table.select(list(RULES_SCHEMA)).cast(RULES_SCHEMA)  # type: ignore[arg-type]
        seconds = float(sum(times.values()))
        decisions = recommend(table)
        markdown = rules_markdown(table, decisions, runs=self.runs, seed=self.base.seed,
                                  confidence=confidence, seconds=seconds,
                                  configurations=self.configurations, episodes=self.episodes,
                                  rule=RULE, notes=self.notes,
                                  new_default=default_rule(decisions))  # fmt: skip
        write_parquet_atomic(table, out / "rules.parquet")
        plot_rules(table, out / "rules.png", confidence=confidence)
        write_atomic_text(out / "rules.md", markdown)
        return DeadendsResult(table, markdown, out, seconds, [*self.notes, *result.notes])


def recommend(table: pl.DataFrame) -> list[Decision]:
    """The pre-registered rule (the module's docstring, 2-3) on the study's table: one
    :class:`Decision` per family and algorithm, in the order of the table; none below
    :data:`~ose_marl.studies.deadends_protocol.MIN_RUNS` runs per phase or for a file map.

    >>> rows = []
    >>> for phase in ("selection", "confirmation"):
    ...     for name, high in (("baseline", None), ("ose", 0.1), ("path_bound", -0.05)):
    ...         rows.append({"map": "paper", "origin": "built-in", "kind": "paper",
    ...             "openings": None, "robots": 3, "phase": phase, "algorithm": "q_lambda",
    ...             "configuration": name, "runs": 10, "relative_50": high and high - 0.05,
    ...             "relative_50_high": high, "walled_runs": 0, "walled_high": 0.21,
    ...             "success_rate": 1.0, "success_low": 0.79,
    ...             "verdict": None if phase == "selection" or name == "baseline" else
    ...             ("helps" if high < 0 else "no effect shown")})
    >>> recommend(pl.DataFrame(rows))[0]
    Decision(family='paper map, 3 robots', algorithm='q_lambda', selected='path_bound', \
recommended=True, worlds=('paper',))
    """
    if table.is_empty() or too_few_runs(int(table["runs"].max())) is not None:
        return []
    rows = [row for row in table.iter_rows(named=True) if row["origin"] != "file"]
    order = list(dict.fromkeys(row["configuration"] for row in rows))
    keyed = {(r["map"], r["phase"], r["algorithm"], r["configuration"]): r for r in rows}
    families: dict[tuple[str, str], list[str]] = {}
    for row in rows:
        worlds = families.setdefault((family(row), row["algorithm"]), [])
        if row["map"] not in worlds:
            worlds.append(row["map"])
    decisions = []
    for (name, algorithm), worlds in families.items():
        scores = {}
        for configuration in order:
            if configuration == BASELINE:
                continue
            chosen = [keyed.get((w, "selection", algorithm, configuration)) for w in worlds]
            bases = [keyed.get((w, "selection", algorithm, BASELINE)) for w in worlds]
            if all(r is not None and b is not None and _selectable(r, b)
                   for r, b in zip(chosen, bases, strict=True)):  # fmt: skip
                scores[configuration] = sum(r["relative_50"] for r in chosen) / len(chosen)
        selected = min(scores, key=lambda c: (scores[c], order.index(c))) if scores else None
        confirmed = selected is not None and all(
            (row := keyed.get((w, "confirmation", algorithm, selected))) is not None
            and row["verdict"] == "helps"
            for w in worlds
        )
        decisions.append(Decision(name, algorithm, selected, confirmed, tuple(worlds)))
    return decisions


def _selectable(row: Mapping[str, Any], base: Mapping[str, Any]) -> bool:
    """Rule 2's conditions on one selection row: the upper bound of its relative Δ over 1..50
    below 0, no more walled-off runs than the baseline's interval allows, Sp at least the lower
    bound of the baseline's."""
    high = row["relative_50_high"]
    walled = row["walled_runs"] or 0
    return (
        high is not None
        and high < 0
        and walled / row["runs"] <= base["walled_high"]
        and row["success_rate"] >= base["success_low"]
    )


def default_rule(decisions: Sequence[Decision]) -> str | None:
    """Rule 5: the configuration recommended for the paper map for both algorithms, if it is not
    ``ose``; else None (the default stays ``rule = "ose"``).

    >>> default_rule([Decision("paper map, 3 robots", a, "path_bound", True, ("paper",))
    ...               for a in ("q_lambda", "sarsa_lambda")])
    'path_bound'
    """
    paper = [d for d in decisions if d.family.startswith("paper map")]
    names = {d.selected for d in paper if d.recommended}
    if len(paper) == len(ALGORITHMS) and len(names) == 1 and all(d.recommended for d in paper):
        name = names.pop()
        return None if name == "ose" else name
    return None


def run_rules(
    ladder: Sequence[str | GridMap] = LADDER,
    runs: int = RUNS,
    *,
    out: str | os.PathLike[str] = "results/rules",
    base: TrainConfig | None = None,
    confidence: float = CONFIDENCE,
    configurations: Mapping[str, Mapping[str, Any]] | None = None,
    episodes: int = EPISODES,
    **options: Any,
) -> DeadendsResult:
    """Run the study (:class:`Rules`) through the runner and write its files into ``out``: the
    same folder, lock, resume and force as :func:`ose_marl.studies.deadends.run_deadends`;
    ``options`` go to :func:`ose_marl.studies.runner.run_study` (``backend``, ``workers``,
    ``engine``, ``progress``, ``resume``, ``force``). ``episodes`` other than
    :data:`~ose_marl.studies.deadends_protocol.EPISODES` is for tests only."""
    return Rules.run(
        ladder, runs, out=out, base=base, confidence=confidence, configurations=configurations,
        episodes=episodes, **options,
    )  # fmt: skip
