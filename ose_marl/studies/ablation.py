"""A pre-registered ablation of OSE's readings: which reading of the paper, if any, helps?

The paper leaves several points of OSE open (docs/semantics.md#ose);
:class:`ose_marl.config.EliminationConfig` has a switch for each. This study crosses the readings
(and the combinations below) with a grid of I0 and h, on both algorithms and the paper map, and
judges every setting by the paired excess metric of docs/semantics.md#intervals against the baseline
on the same seeds.

**The rule, fixed here before the study ran** (and repeated in ``ablation.md``):

1. *Selection*, on seeds ``seed .. seed + R - 1``: for each algorithm, among the settings whose
   success rate Sp is at least :data:`MIN_SUCCESS`, the setting with the smallest upper bound of
   its ``delta_excess`` interval wins (ties: the smaller ``delta_excess``, then the label).
2. *Confirmation*, on the held-out seeds ``seed + R .. seed + 2R - 1``: the winner and its
   baseline are run again. The winner is **confirmed** when there, too, Sp >= :data:`MIN_SUCCESS`
   and the whole ``delta_excess`` interval lies below 0 (fewer wasted steps than the baseline).
3. ``EliminationConfig``'s defaults change only for a setting confirmed for both algorithms;
   otherwise they stay, and the report says why.

*Added after the study ran, not part of the rule:* the rule was written for, and docs/ablation.md
reports, R = 100 runs per setting and phase (:data:`RUNS`); below :data:`MIN_RUNS` = 100 the
study still selects and runs the held-out seeds and reports every figure, but says "too few runs
for a verdict" instead of confirmed or not, and gives no verdict on the defaults.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import polars as pl

from ose_marl.atomic import write_atomic_text, write_parquet_atomic
from ose_marl.config import ALGORITHMS, EliminationConfig, TrainConfig
from ose_marl.elimination_rules import unread_remedy, unread_settings
from ose_marl.evaluation.published import variant
from ose_marl.running.experiments import ExperimentResult, Plan
from ose_marl.studies.ablation_command import (
    ELIMINATION_START,
    FILES,
    INITIAL_THRESHOLDS,
    READINGS,
    RUNS,
    THRESHOLD_WARMUPS,
)
from ose_marl.studies.command_line import check_held_out_seed
from ose_marl.studies.runner import Phase, StudyContext, run_study

#: The runs the rule was written for (:data:`RUNS`): fewer give figures and no verdict.
MIN_RUNS = 100
#: Settings that lose more runs than this are not eligible (the paper's own bar, Sp >= 98%).
MIN_SUCCESS = 0.98


@dataclass(frozen=True)
class Setting:
    """One point of the study: a reading with one I0 and one h."""

    reading: str
    initial_threshold: float
    threshold_warmup: float

    def overrides(self, start: int) -> dict[str, Any]:
        """The setting as dotted overrides of a base configuration (OSE on from ``start``): the
        base's other elimination settings (``--mu``, ``--minimum``, ...) stay."""
        reading = {f"elimination.{name}": value for name, value in READINGS[self.reading].items()}
        return {
            "elimination.enabled": True,
            "elimination.start": start,
            "elimination.initial_threshold": self.initial_threshold,
            "elimination.threshold_warmup": self.threshold_warmup,
            **reading,
        }

    def elimination(self, start: int, base: TrainConfig | None = None) -> EliminationConfig:
        """The setting's elimination settings over ``base``'s (default: the defaults)."""
        base = TrainConfig() if base is None else base
        return base.override(self.overrides(start)).elimination


def settings(
    readings: Sequence[str] = tuple(READINGS),
    initial_thresholds: Sequence[float] = INITIAL_THRESHOLDS,
    threshold_warmups: Sequence[float] = THRESHOLD_WARMUPS,
) -> list[Setting]:
    """The grid; ``figure3`` only with h > 0, where it differs from eq. 17."""
    unknown = [name for name in readings if name not in READINGS]
    if unknown:
        raise ValueError(f"unknown reading(s) {', '.join(unknown)} (known: {', '.join(READINGS)})")
    return [
        Setting(reading, float(i0), float(h))
        for reading in readings
        for i0 in initial_thresholds
        for h in threshold_warmups
        if not (READINGS[reading].get("threshold_schedule") == "figure3" and h == 0)
    ]


#: The phases, each an experiment in the sub-folder of its name.
SELECTION, CONFIRMATION = "selection", "confirmation"


@dataclass
class AblationResult:
    """Both phases' summaries (with the setting's columns), the winners and the verdict."""

    table: pl.DataFrame
    """One row per (phase, configuration): the summary columns plus ``phase``, ``reading``,
    ``initial_threshold``, ``threshold_warmup``."""
    winners: dict[str, str | None]
    """algorithm -> the winning configuration's label (None: no eligible setting)."""
    confirmed: dict[str, bool | None]
    """algorithm -> whether the winner was confirmed; None below :data:`MIN_RUNS` runs (no
    verdict)."""
    markdown: str
    seconds: float
    notes: list[str] = field(default_factory=list)
    """What the user should be told (a killed process's lock taken over, ...)."""


@dataclass(frozen=True)
class Ablation:
    """The study's declaration: the selection phase of every setting and each algorithm's
    baseline on ``base``; then the confirmation phase of each winner and its baseline on the
    held-out seeds (``base.seed + runs`` on); the report.

    ``runs`` is the study's runs per setting and phase (the held-out seeds follow the
    selection's): :func:`run_ablation` passes the same to the runner.
    """

    base: TrainConfig
    runs: int = RUNS
    grid: tuple[Setting, ...] = ()
    algorithms: tuple[str, ...] = tuple(ALGORITHMS)
    start: int = ELIMINATION_START
    files: tuple[str, ...] = FILES

    def __post_init__(self) -> None:
        if not self.grid:
            raise ValueError("the ablation grid is empty")
        runs = self.runs
        if not isinstance(runs, int) or isinstance(runs, bool) or runs < 2:
            raise ValueError(
                f"runs={runs!r} is out of range: the ablation's rule compares intervals, which "
                "need an integer >= 2 runs per setting"
            )
        check_held_out_seed(self.base.seed, runs, flag="seed", study="the ablation")
        rule = self.base.elimination.rule
        if unread_settings(rule, ("start",)):
            raise ValueError(
                f"the ablation compares readings of OSE, and --rule {rule} does not run OSE: "
                f"its settings would change nothing; use --rule {unread_remedy('start', rule)[1]}"
            )
        if not self.labelled:  # every setting's configuration built, and so checked, now
            raise ValueError("the ablation has no algorithm to run: give at least one")

    @cached_property
    def labelled(self) -> dict[str, Setting]:
        """Every setting by its configuration's label (refusing two that are the same)."""
        labelled: dict[str, Setting] = {}
        for algorithm in self.algorithms:
            for setting in self.grid:
                config = self.setting_config(algorithm, setting)
                if config.label in labelled:
                    raise ValueError(
                        f"the ablation's settings {_name(labelled[config.label])} and "
                        f"{_name(setting)} are the same configuration over the base's settings "
                        f"({config.label}); leave one out of --readings or change the base"
                    )
                labelled[config.label] = setting
        return labelled

    def setting_config(self, algorithm: str, setting: Setting) -> TrainConfig:
        return self.base.override({"learner.algorithm": algorithm, **setting.overrides(self.start)})

    def selection(self) -> list[TrainConfig]:
        """Per algorithm its baseline, then every setting."""
        configs = []
        for algorithm in self.algorithms:
            configs.append(variant(self.base, algorithm, None))
            configs += [self.setting_config(algorithm, setting) for setting in self.grid]
        return configs

    def phases(self, results: Mapping[str, ExperimentResult]) -> list[Phase]:
        """Selection up front; confirmation once the selection has chosen (if it did)."""
        if SELECTION not in results:
            return [Phase(SELECTION, Plan(self.selection()))]
        chosen = _select(results[SELECTION].summary)
        held_out = []
        for algorithm in self.algorithms:
            winner = chosen.get(algorithm)
            if winner is not None:
                picked = next(c for c in self.selection() if c.label == winner)
                held_out += [variant(self.base, algorithm, None), picked]
        held_out = [config.with_seed(self.base.seed + self.runs) for config in held_out]
        return [Phase(CONFIRMATION, Plan(held_out))] if held_out else []

    def report(self, results: Mapping[str, ExperimentResult], context: StudyContext):
        """``ablation.parquet``, ``ablation.png`` and ``ablation.md``; the study's result."""
        out, labelled = context.out, self.labelled
        selection = results[SELECTION]
        confirmation = results.get(CONFIRMATION)
        chosen = _select(selection.summary)
        confirmed: dict[str, bool | None] = {
            algorithm: None
            if _too_few_runs(self.runs) is not None
            else confirmation is not None
            and chosen.get(algorithm) is not None
            and _holds(confirmation.summary, chosen[algorithm])
            for algorithm in self.algorithms
        }
        phases = [_with_settings(selection.summary, SELECTION, labelled)]
        if confirmation is not None:
            phases.append(_with_settings(confirmation.summary, CONFIRMATION, labelled))
        table = pl.concat(phases, how="vertical")
        write_parquet_atomic(table, out / "ablation.parquet")
        confidence = context.statistics.confidence
        plot_ablation(table, out / "ablation.png", confidence=confidence)
        same = len({labelled[label] for label in chosen.values() if label is not None}) == 1
        markdown = ablation_markdown(
            table, chosen, confirmed, runs=self.runs, seed=self.base.seed, start=self.start,
            grid=self.grid, confidence=confidence, seconds=context.seconds, same_winner=same,
            world=self.base.map.name,
        )  # fmt: skip
        write_atomic_text(out / "ablation.md", markdown)
        return AblationResult(table, chosen, confirmed, markdown, context.seconds)


def run_ablation(
    base: TrainConfig | None = None,
    *,
    out: str | os.PathLike[str] = "results/ablation",
    runs: int = RUNS,
    grid: Sequence[Setting] | None = None,
    algorithms: Sequence[str] = tuple(ALGORITHMS),
    start: int = ELIMINATION_START,
    **options: Any,
) -> AblationResult:
    """Run the study (:class:`Ablation`) through the runner and write ``ablation.parquet``,
    ``ablation.md`` and ``ablation.png`` into ``out``; each phase's experiment is kept in
    ``out/selection`` and ``out/confirmation`` (so ``resume`` continues an interrupted study).
    ``options`` go to :func:`ose_marl.studies.runner.run_study` (workers, engine, resume,
    force, statistics, backend, progress)."""
    study = Ablation(
        TrainConfig() if base is None else base, runs,
        tuple(settings() if grid is None else grid), tuple(algorithms), start,
    )  # fmt: skip
    result = run_study(study, runs, out=out, **options)
    result.report.notes = result.notes
    return result.report


def _too_few_runs(runs: int) -> str | None:
    """``"too few runs for a verdict (R < MIN_RUNS)"`` below :data:`MIN_RUNS`, else None."""
    return f"too few runs for a verdict ({runs} < {MIN_RUNS})" if runs < MIN_RUNS else None


def _name(setting: Setting) -> str:
    return f"{setting.reading} (I0={setting.initial_threshold:g}, h={setting.threshold_warmup:g})"


def _select(summary: pl.DataFrame) -> dict[str, str | None]:
    """The rule's step 1: per algorithm, the eligible setting with the lowest interval top."""
    eligible = summary.filter(
        pl.col("delta_excess_high").is_not_null() & (pl.col("success_rate") >= MIN_SUCCESS)
    ).sort("delta_excess_high", "delta_excess", "config")
    winners: dict[str, str | None] = {}
    for algorithm in summary["algorithm"].unique(maintain_order=True).to_list():
        rows = eligible.filter(pl.col("algorithm") == algorithm)
        winners[algorithm] = rows["config"][0] if rows.height else None
    return winners


def _holds(summary: pl.DataFrame, label: str) -> bool:
    """The rule's step 2 on the held-out seeds."""
    row = summary.filter(pl.col("config") == label).row(0, named=True)
    high = row["delta_excess_high"]
    return row["success_rate"] >= MIN_SUCCESS and high is not None and high < 0


def _with_settings(summary: pl.DataFrame, phase: str, labelled: dict[str, Setting]):
    settings_of = [labelled.get(label) for label in summary["config"].to_list()]
    return summary.select(
        pl.lit(phase).alias("phase"),
        pl.Series("reading", [s.reading if s else None for s in settings_of], dtype=pl.String),
        pl.Series(
            "initial_threshold",
            [s.initial_threshold if s else None for s in settings_of],
            dtype=pl.Float64,
        ),
        pl.Series(
            "threshold_warmup",
            [s.threshold_warmup if s else None for s in settings_of],
            dtype=pl.Float64,
        ),
        pl.all(),
    )


def ablation_markdown(
    table: pl.DataFrame,
    winners: dict[str, str | None],
    confirmed: dict[str, bool | None],
    *,
    runs: int,
    seed: int,
    start: int,
    grid: Sequence[Setting],
    confidence: float,
    seconds: float,
    same_winner: bool,
    world: str = "paper",
) -> str:
    """The report: the rule, the best settings per algorithm, the confirmation, the verdict;
    ``world``: the name of the map the study ran on."""
    from ose_marl.evaluation.reports import greek, text_table

    refused = _too_few_runs(runs)
    lines = [
        "# Ablation of OSE's readings",
        "",
        f"{len(grid)} settings per algorithm (readings x I0 x h, p = {start}) on the {world} "
        f"map, {runs} runs each; {confidence:.0%} intervals; {seconds:.0f} s wall for this "
        "invocation (a resumed one reads finished configurations back).",
        "",
        "**Rule, fixed before the run** (`ose_marl/studies/ablation.py`): on the selection seeds "
        f"{seed}..{seed + runs - 1}, per algorithm, among the settings with Sp >= "
        f"{MIN_SUCCESS:.0%} the one with the lowest upper bound of Δ excess wins; it is "
        f"confirmed when on the held-out seeds {seed + runs}..{seed + 2 * runs - 1} it again has "
        f"Sp >= {MIN_SUCCESS:.0%} and a Δ excess interval entirely below 0. Defaults change "
        "only for a setting confirmed for both algorithms.",
        "",
    ]
    selection = table.filter(pl.col("phase") == "selection")
    for algorithm, winner in winners.items():
        name = ALGORITHMS.get(algorithm, algorithm)
        rows = selection.filter(
            (pl.col("algorithm") == algorithm) & pl.col("delta_excess").is_not_null()
        ).sort("delta_excess_high", "delta_excess", "config")
        lines += [f"## {greek(name)}", "", "Best ten settings by the upper bound of Δ excess:", ""]
        body = [
            [
                row["config"],
                "yes" if row["success_rate"] >= MIN_SUCCESS else "no",
                f"{100 * row['success_rate']:.1f}%",
                f"{row['delta_excess']:+.2f} [{row['delta_excess_low']:+.2f}, "
                f"{row['delta_excess_high']:+.2f}]",
                f"{row['eliminated_per_robot']:.1f}",
            ]
            for row in rows.head(10).iter_rows(named=True)
        ]
        headers = ["setting", "eligible", "Sp", "Δ excess", "eliminated"]
        lines += ["```", text_table(headers, body), "```", ""]
        harmful = rows.filter(pl.col("delta_excess_low") > 0).height
        helpful = rows.filter(pl.col("delta_excess_high") < 0).height
        lines.append(
            f"Of {rows.height} settings, {helpful} waste significantly fewer steps than the "
            f"baseline and {harmful} significantly more."
        )
        lines.append("")
        if winner is None:
            lines += ["No setting reaches the success bar: nothing to confirm.", ""]
            continue
        held = table.filter((pl.col("phase") == "confirmation") & (pl.col("config") == winner))
        verdict = "**confirmed**" if confirmed.get(algorithm) else "**not confirmed**"
        verdict = refused or verdict
        if held.height:
            row = held.row(0, named=True)
            lines.append(
                f"Winner: `{winner}`. Held-out seeds: Sp {100 * row['success_rate']:.1f}%, "
                f"Δ excess {row['delta_excess']:+.2f} [{row['delta_excess_low']:+.2f}, "
                f"{row['delta_excess_high']:+.2f}]: {verdict}."
            )
        lines.append("")
    both = all(confirmed.values()) and same_winner
    if refused is not None:
        lines.append(
            f"Verdict: {refused}: the rule was written for {MIN_RUNS} runs per setting and "
            "phase. The figures above are shown; no setting is judged, and EliminationConfig's "
            "defaults stay as they are."
        )
    else:
        lines.append(
            "Verdict: "
            + (
                "one setting is confirmed for both algorithms; it may become the default."
                if both
                else "no setting is confirmed for both algorithms, so EliminationConfig's "
                "defaults stay as they are."
            )
        )
    lines.append("")
    return "\n".join(lines)


def plot_ablation(
    table: pl.DataFrame, path: str | os.PathLike[str], *, confidence: float, dpi: int = 120
) -> Path:
    """Every setting's Δ excess with its interval on the selection seeds, sorted, one panel per
    algorithm, coloured by reading; the winners' held-out results as black diamonds."""
    from matplotlib.figure import Figure

    from ose_marl.evaluation.figures import save_png
    from ose_marl.evaluation.reports import greek

    selection = table.filter((pl.col("phase") == "selection") & pl.col("reading").is_not_null())
    algorithms = selection["algorithm"].unique(maintain_order=True).to_list()
    figure = Figure(figsize=(12, 3.5 * len(algorithms)), dpi=dpi, layout="constrained")
    panels = figure.subplots(len(algorithms), 1, squeeze=False)[:, 0]
    colours = {name: f"C{i}" for i, name in enumerate(READINGS)}
    for axes, algorithm in zip(panels, algorithms, strict=True):
        rows = selection.filter(pl.col("algorithm") == algorithm).sort("delta_excess")
        for x, row in enumerate(rows.iter_rows(named=True)):
            colour = colours[row["reading"]]
            axes.plot([x, x], [row["delta_excess_low"], row["delta_excess_high"]], color=colour)
            marker = "o" if row["success_rate"] >= MIN_SUCCESS else "x"
            axes.plot([x], [row["delta_excess"]], marker, color=colour, markersize=4)
        held = table.filter(
            (pl.col("phase") == "confirmation")
            & (pl.col("algorithm") == algorithm)
            & pl.col("reading").is_not_null()
        )
        labels = rows["config"].to_list()
        for row in held.iter_rows(named=True):
            x = labels.index(row["config"])
            axes.errorbar(
                [x + 0.4], [row["delta_excess"]],
                yerr=[[row["delta_excess"] - row["delta_excess_low"]],
                      [row["delta_excess_high"] - row["delta_excess"]]],
                fmt="D", color="black", label="winner, held-out seeds",
            )  # fmt: skip
        for name, colour in colours.items():
            if name in rows["reading"].to_list():
                axes.plot([], [], "o", color=colour, label=name)
        axes.axhline(0.0, color="black", linewidth=1)
        axes.set_yscale("symlog", linthresh=1.0)
        axes.set_xlabel("settings, sorted by Δ excess (x: Sp below the bar)")
        axes.set_ylabel(f"Δ excess steps ({confidence:.0%} interval)")
        axes.set_title(greek(ALGORITHMS.get(algorithm, algorithm)), loc="left")
        axes.legend(fontsize="x-small", ncol=2, loc="upper left")
        axes.grid(True, alpha=0.3)
    return save_png(figure, path, dpi=dpi)
