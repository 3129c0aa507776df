"""The paper's protocol as a study: Table 1 and Figure 6 beside the paper's numbers
(``ose-marl table1``; docs/semantics.md#metrics).

The declaration is :class:`Table1`: the 14 configurations of
:func:`ose_marl.evaluation.published.paper_protocol` and a report of ``table1.md``, ``figure6.png``,
``delta.png`` and ``config.json``; the runner (:func:`ose_marl.studies.runner.run_study`) does the
rest.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

from ose_marl.atomic import package_versions, write_atomic_text
from ose_marl.config import TrainConfig
from ose_marl.elimination_rules import unread_remedy, unread_settings
from ose_marl.evaluation.intervals import Statistics
from ose_marl.evaluation.published import paper_protocol
from ose_marl.running.experiments import ExperimentResult
from ose_marl.running.folders import config_slug
from ose_marl.running.records import configs_record
from ose_marl.studies.runner import StudyContext, run_study
from ose_marl.studies.table1_command import FILES

PROTOCOL = (
    "paper Table 1 (docs/semantics.md#metrics): q_lambda and sarsa_lambda, each as baseline and "
    "with OSE "
    "for elimination start p in 1, 3, 5, 7, 9, 11"
)


@dataclass(frozen=True)
class Table1:
    """The paper's protocol on ``base``."""

    base: TrainConfig
    files: tuple[str, ...] = FILES

    def __post_init__(self) -> None:
        rule = self.base.elimination.rule
        if unread_settings(rule, ("start",)):
            with_ose = unread_remedy("start", rule)[1]
            raise ValueError(
                f"table1 varies OSE's elimination start p over 1, 3, ..., 11, and --rule {rule} "
                "has no start (it eliminates from episode 1): its six variants would be one; "
                f"use --rule {with_ose}, or `ose-marl experiment --rule {rule}`"
            )

    def configurations(self) -> list[TrainConfig]:
        return paper_protocol(self.base)

    def labels(self) -> None:
        return None

    def groups(self) -> None:
        return None

    def report(self, result: ExperimentResult, context: StudyContext) -> str:
        """``table1.md``, ``figure6.png``, ``delta.png`` and ``config.json``; the markdown."""
        from ose_marl.evaluation.figures import plot_delta, plot_figure6
        from ose_marl.evaluation.reports import (
            LAST_EPISODES,
            configuration_baselines,
            table1_markdown,
        )

        statistics, out = context.statistics, context.out
        tolerances = statistics.tolerances
        shown = {"window": statistics.window, "confidence": statistics.confidence}
        episodes = self.base.episodes
        baselines = configuration_baselines(result.summary, result.table)
        markdown = table1_markdown(
            result.summary, runs=context.runs, episodes=episodes, baselines=baselines,
            **tolerances, **shown,
        )  # fmt: skip
        write_atomic_text(out / "table1.md", markdown)
        plot_figure6(result.table, out / "figure6.png", **tolerances)
        plot_delta(result.summary, out / "delta.png", confidence=statistics.confidence)
        configs = self.configurations()
        record = configs_record(configs)
        document: dict[str, Any] = {
            "protocol": PROTOCOL,
            "runs": context.runs,
            "episodes": episodes,
            "seed": self.base.seed,
            "seeds": "run i of every configuration uses seed + i",
            **tolerances,
            **shown,
            "last": LAST_EPISODES,
            "engine": context.engine,
            "configurations": [
                {
                    "label": config.label,
                    "file": f"configs/{config_slug(config)}.parquet",
                    "config": data,
                }
                for config, data in zip(configs, record["configs"], strict=True)
            ],
            # Each map's text once; a configuration names its map by name and digest.
            "maps": record["maps"],
            "versions": package_versions(),
        }
        for name in ("resamples", "seed"):
            if getattr(statistics, name) != getattr(Statistics(), name):
                document[f"bootstrap_{name}"] = getattr(statistics, name)
        write_atomic_text(out / "config.json", json.dumps(document, indent=2) + "\n")
        return markdown


@dataclass
class Table1Result:
    """The experiment behind Table 1 and the report written from it."""

    experiment: ExperimentResult
    markdown: str


def run_table1(
    base: TrainConfig,
    runs: int,
    *,
    out: str | os.PathLike[str],
    statistics: Statistics | None = None,
    **options: Any,
) -> Table1Result:
    """The paper's protocol on ``base`` (:class:`Table1`) through the runner; ``options`` go to
    :func:`ose_marl.studies.runner.run_study` (backend, workers, engine, resume, force,
    progress, record)."""
    result = run_study(Table1(base), runs, out=out, statistics=statistics, **options)
    return Table1Result(result.experiment, result.report)
