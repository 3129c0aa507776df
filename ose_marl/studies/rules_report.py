"""The rules study's report (:mod:`ose_marl.studies.rules` declares the study and the
pre-registered rule): ``rules.parquet``'s rows (:data:`RULES_SCHEMA`: the dead-ends study's
columns and the reachable share), ``rules.md`` (the rule, the tables, the verdicts per world and
the recommendation per family) and the figure (the dead-ends study's)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ose_marl.config import ALGORITHMS
from ose_marl.evaluation.intervals import CONFIDENCE, bootstrap_interval
from ose_marl.studies import deadends_protocol
from ose_marl.studies.deadends_protocol import (
    BASELINE,
    DEADENDS_SCHEMA,
    WINDOWS,
    Cell,
    too_few_runs,
)
from ose_marl.studies.deadends_report import _family, phase_tables, runs_paragraph, verdict_lines
from ose_marl.studies.scaling_report import _columns, _interval

#: rules.parquet: the dead-ends study's columns, then per window the reachable share with its
#: interval and the mean number of leading episodes in which the paired runs were identical.
RULES_SCHEMA: dict[str, pl.DataType] = {
    **{name: dtype for name, dtype in DEADENDS_SCHEMA.items() if name != "verdict"},
    **{
        f"reachable_{window}{end}": pl.Float64()
        for window in WINDOWS
        for end in ("", "_low", "_high")
    },
    "identical_episodes": pl.Float64(),
    "verdict": pl.String(),
}


@dataclass(frozen=True)
class Decision:
    """The pre-registered rule's outcome for one family and algorithm
    (:func:`ose_marl.studies.rules.recommend`)."""

    family: str
    algorithm: str
    selected: str | None
    """The configuration the selection seeds chose, or None."""
    recommended: bool
    """Whether the confirmation seeds confirmed it (its verdict helps on every world)."""
    worlds: tuple[str, ...]


#: The episode columns that must agree, robot by robot, for two paired episodes to be the same.
_SAME = ("steps", "reached_goal", "bumps", "return")


def family(row: Mapping[str, Any]) -> str:
    """A world's family, from what made it (:func:`ose_marl.studies.deadends_report._family`)."""
    return _family(row)


def identical_prefix(variant: pl.DataFrame, baseline: pl.DataFrame) -> dict[int, int]:
    """seed -> how many leading episodes the variant's run and its baseline's share: every robot
    with the same steps, goal, bumps and return, up to the first episode after which the variant
    eliminated a state (at most that episode: from the next on, its actions differ).

    >>> rows = {"seed": [0] * 4, "robot": ["robot_0"] * 4, "episode": [1, 2, 3, 4],
    ...         "reached_goal": [True] * 4, "bumps": [0] * 4, "return": [1.0] * 4}
    >>> base = pl.DataFrame({**rows, "steps": [9, 8, 7, 6], "eliminated": [0] * 4})
    >>> rule = pl.DataFrame({**rows, "steps": [9, 8, 5, 5], "eliminated": [0, 2, 2, 3]})
    >>> identical_prefix(rule, base)  # episode 3 differs, and E grew after episode 2
    {0: 2}
    """
    keys = ["seed", "episode", "robot"]
    joined = variant.select(*keys, *_SAME, "eliminated").join(
        baseline.select(*keys, *_SAME), on=keys, how="inner", suffix="_base"
    )
    same = pl.all_horizontal(*(pl.col(c) == pl.col(f"{c}_base") for c in _SAME))
    per_episode = (
        joined.group_by("seed", "episode")
        .agg(same=same.all(), eliminated=(pl.col("eliminated") > 0).any())
        .sort("seed", "episode")
    )
    prefix = {}
    by_seed = per_episode.partition_by("seed", as_dict=True, maintain_order=True)
    for (seed,), rows in by_seed.items():
        count = 0
        for equal, eliminated in zip(rows["same"], rows["eliminated"], strict=True):
            if not equal:
                break
            count += 1
            if eliminated:
                break
        prefix[int(seed)] = count
    return prefix


def reachable_share(
    variant: pl.DataFrame,
    baseline: pl.DataFrame,
    *,
    window: int,
    confidence: float = CONFIDENCE,
    prefix: Mapping[int, int] | None = None,
) -> tuple[float | None, float | None, float | None]:
    """The reachable share over episodes 1..``window`` (docs/semantics.md#reachable-share): one
    minus the baseline's excess in the episodes in which the paired runs are identical
    (:func:`identical_prefix`), over the baseline's whole excess, summed over the runs; with its
    percentile-bootstrap interval (runs resampled). None where the baseline wastes nothing.

    >>> rows = {"seed": [0, 0, 1, 1], "robot": ["robot_0"] * 4, "episode": [1, 2] * 2,
    ...         "reached_goal": [True] * 4, "bumps": [0] * 4, "return": [1.0] * 4,
    ...         "shortest_path": [2] * 4}
    >>> base = pl.DataFrame({**rows, "steps": [8, 4, 6, 4], "eliminated": [0] * 4})
    >>> rule = pl.DataFrame({**rows, "steps": [8, 2, 6, 2], "eliminated": [1, 1, 1, 1]})
    >>> reachable_share(rule, base, window=2)[0]  # 1 - (6 + 4) / (6 + 2 + 4 + 2)
    0.2857142857142857
    """
    prefix = identical_prefix(variant, baseline) if prefix is None else prefix
    excess = (
        baseline.filter(pl.col("episode") <= window)
        .sort("seed", "episode", "robot")
        .group_by("seed", "episode")
        .agg(excess=(pl.col("steps") - pl.col("shortest_path")).cast(pl.Float64).mean())
        .sort("seed", "episode")  # a fixed order of the sums below: the same bytes every time
    )
    seeds = sorted(prefix)
    shared = np.zeros(len(seeds))
    whole = np.zeros(len(seeds))
    for i, seed in enumerate(seeds):
        mine = excess.filter(pl.col("seed") == seed)
        whole[i] = mine["excess"].sum()
        shared[i] = mine.filter(pl.col("episode") <= prefix[seed])["excess"].sum()
    if not whole.sum() > 0:
        return None, None, None

    def share(shared, whole, axis=-1):
        return 1.0 - np.sum(shared, axis=axis) / np.sum(whole, axis=axis)

    low, high = bootstrap_interval((shared, whole), share, paired=True, confidence=confidence)
    return float(share(shared, whole)), low, high


def reachable_columns(
    cells: Sequence[Cell], episodes: pl.DataFrame, *, confidence: float = CONFIDENCE
) -> pl.DataFrame:
    """Per cell (by ``label``): the reachable share over each window with its interval, and the
    mean identical prefix; null for the baselines."""
    part = {key[0]: frame for key, frame in
            episodes.partition_by("config", as_dict=True, maintain_order=True).items()}  # fmt: skip
    baselines = {(c.world.name, c.phase, c.algorithm): c for c in cells
                 if c.configuration == BASELINE}  # fmt: skip
    rows = []
    for cell in cells:
        row: dict[str, Any] = {"label": cell.label}
        if cell.configuration == BASELINE:
            rows.append(row)
            continue
        mine = part[cell.label]
        theirs = part[baselines[(cell.world.name, cell.phase, cell.algorithm)].label]
        prefix = identical_prefix(mine, theirs)
        for window in WINDOWS:
            value, low, high = reachable_share(
                mine, theirs, window=window, confidence=confidence, prefix=prefix
            )
            row.update({f"reachable_{window}": value, f"reachable_{window}_low": low,
                        f"reachable_{window}_high": high})  # fmt: skip
        row["identical_episodes"] = float(np.mean(list(prefix.values())))
        rows.append(row)
    schema = {"label": pl.String(), **{k: v for k, v in RULES_SCHEMA.items()
                                       if k.startswith(("reachable_", "identical_"))}}  # fmt: skip
    return pl.DataFrame(rows, schema=schema)


def rules_markdown(
    table: pl.DataFrame,
    decisions: Sequence[Decision],
    *,
    runs: int,
    seed: int,
    confidence: float,
    seconds: float,
    configurations: Mapping[str, Mapping[str, Any]],
    episodes: int,
    rule: str = "",
    notes: Sequence[str] = (),
    new_default: str | None = None,
) -> str:
    """The report: the rule, the worlds, one table per algorithm and phase, the verdicts per
    world, the recommendation per family (``decisions``) and what it means for ``ose-marl
    train``'s default (``new_default``: the rule the pre-registration names for the paper map, or
    None)."""
    from ose_marl.evaluation.reports import greek

    lines = [
        "# Rules study: which elimination rule wastes fewer steps",
        "",
        runs_paragraph(
            table,
            runs=runs,
            seed=seed,
            confidence=confidence,
            seconds=seconds,
            configurations=configurations,
            episodes=episodes,
            notes=notes,
        ),
        "",
        f"**The pre-registered rule** (ose_marl/studies/rules.py). {' '.join(rule.split())}",
        "",
        "Δ50, Δ100: the paired excess difference against the baseline (same seeds) over episodes "
        "1..50 and 1..100, relative to the baseline's excess (negative: fewer wasted steps); abs "
        "Δ50: the same in steps per robot and episode. Sp: runs with every robot at the goal in "
        "the final episode. Walled: runs with a robot walled off (upper bound of the interval). "
        "E: states in E at the end over the free cells (path-bound elimination also puts cells it"
        " never saw into E, walls among them, so its E can exceed 100%). Final/L: the final "
        "episode's steps over the shortest path. Reach50: the reachable share over 1..50, the "
        "part of the baseline's excess outside the episodes in which the paired runs are still "
        "identical (docs/semantics.md#reachable-share): no rule can remove more than that.",
        "",
        "![Relative Δ excess over episodes 1..50 by world](rules.png)",
        "",
    ]
    headers = ["map", "configuration", "Sp", "walled", "abs Δ50", "Δ50", "Δ100", "Reach50"]
    headers += ["E", "final/L", "wall s", "verdict"]
    lines += phase_tables(table, headers, lambda r: (
        _interval(*_columns(r, "delta_50"), "+.1f"),
        _interval(*_columns(r, "relative_50"), "+.1%"),
        _interval(*_columns(r, "relative_100"), "+.1%"),
        _interval(*_columns(r, "reachable_50"), ".0%"),
    ), runs=runs)  # fmt: skip
    lines += ["## Verdicts by the rule", ""]
    refused = too_few_runs(runs)
    if refused is not None:
        lines += [
            f"{refused[0].upper()}{refused[1:]}: the rule judges from "
            f"{deadends_protocol.MIN_RUNS} runs per phase. The figures above are shown; no "
            "configuration is judged, nothing is recommended, and the default of ose-marl train "
            'stays rule = "ose".',
            "",
        ]
        return "\n".join(lines)
    lines += verdict_lines(table, kept_out="; of no family")
    lines += ["", "## Recommendation per family", ""]
    for decision in decisions:
        said = greek(ALGORITHMS[decision.algorithm])
        if decision.selected is None:
            outcome = "nothing selected (no configuration passed the selection seeds)"
        elif decision.recommended:
            outcome = f"**{decision.selected}** selected and confirmed on the held-out seeds"
        else:
            outcome = f"{decision.selected} selected, not confirmed on the held-out seeds"
        lines.append(f"- {decision.family}, {said} ({', '.join(decision.worlds)}): {outcome}.")
    both = _recommended_for_both(decisions)
    lines.append("")
    lines.append(
        "Recommended for both algorithms: "
        + ("; ".join(f"{name}: **{rule}**" for name, rule in both.items()) or "none")
        + "."
    )
    lines += [
        "",
        (
            f'Default: the rule recommends rule = "{new_default}" for the paper map, for both '
            "algorithms."
            if new_default is not None
            else "Default: no configuration other than ose is recommended for the paper map; "
            'the default of ose-marl train stays rule = "ose" (the paper\'s).'
        ),
        "",
    ]
    return "\n".join(lines)


def _recommended_for_both(decisions: Sequence[Decision]) -> dict[str, str]:
    """family -> the configuration recommended for it for both algorithms (rule 4)."""
    chosen: dict[str, set[str | None]] = {}
    counts: dict[str, int] = {}
    for decision in decisions:
        counts[decision.family] = counts.get(decision.family, 0) + 1
        chosen.setdefault(decision.family, set()).add(
            decision.selected if decision.recommended else None
        )
    return {
        name: next(iter(values))  # type: ignore[misc]
        for name, values in chosen.items()
        if counts[name] == len(ALGORITHMS) and len(values) == 1 and None not in values
    }


def plot_rules(
    table: pl.DataFrame, path: str | os.PathLike[str], *, confidence: float, dpi: int = 120
) -> Path:
    """A forest plot of the held-out seeds: per world (a row, the headline first), each
    configuration's relative Δ excess over episodes 1..50 with its interval; one panel per
    algorithm, 0 (the baseline) marked; hollow where the configuration fails the rule's safety
    conditions (:func:`_safe`)."""
    from matplotlib.figure import Figure

    from ose_marl.evaluation.figures import save_png
    from ose_marl.evaluation.reports import greek

    rows = table.filter((pl.col("phase") == "confirmation") & (pl.col("configuration") != BASELINE))
    bases = {(r["map"], r["algorithm"]): r for r in table.filter(
        (pl.col("phase") == "confirmation") & (pl.col("configuration") == BASELINE)
    ).iter_rows(named=True)}  # fmt: skip
    worlds = rows["map"].unique(maintain_order=True).to_list() or ["(nothing run)"]
    names = rows["configuration"].unique(maintain_order=True).to_list()
    labels = {r["map"]: f"{r['map']}\n({family(r)})" for r in rows.iter_rows(named=True)}
    figure = Figure(figsize=(12, 0.9 * len(worlds) + 1.6), dpi=dpi, layout="constrained")
    panels = figure.subplots(1, len(ALGORITHMS), squeeze=False, sharey=True)[0]
    offsets = np.linspace(-0.3, 0.3, max(1, len(names)))
    for axes, (algorithm, name) in zip(panels, ALGORITHMS.items(), strict=True):
        mine = rows.filter(pl.col("algorithm") == algorithm)
        for k, configuration in enumerate(names):
            part = mine.filter(pl.col("configuration") == configuration)
            y = [worlds.index(world) + offsets[k] for world in part["map"]]
            x = 100 * part["relative_50"].fill_null(np.nan).to_numpy()
            low = 100 * part["relative_50_low"].fill_null(np.nan).to_numpy()
            high = 100 * part["relative_50_high"].fill_null(np.nan).to_numpy()
            axes.errorbar(x, y, xerr=[x - low, high - x], fmt="o", color=f"C{k}", capsize=2,
                          markersize=4, label=configuration)  # fmt: skip
            unsafe = [
                not _safe(r, bases[(r["map"], algorithm)]) for r in part.iter_rows(named=True)
            ]
            axes.plot(x[unsafe], np.asarray(y)[unsafe], "o", markersize=6, color=f"C{k}",
                      markerfacecolor="white", zorder=3)  # fmt: skip
        axes.axvline(0.0, color="black", linewidth=1)
        axes.set_title(greek(name), loc="left")
        axes.set_xlabel(f"Δ excess 1..50 / baseline's excess, % ({confidence:.0%} interval)")
        axes.grid(True, axis="x", alpha=0.3)
    panels[0].set_yticks(range(len(worlds)), [labels.get(w, w) for w in worlds], fontsize="small")
    panels[0].invert_yaxis()
    panels[-1].legend(fontsize="small", loc="lower left")
    figure.suptitle(
        "Elimination rules against the baseline (paired runs, held-out seeds)\nhollow: more "
        "walled-off runs or a lower Sp than the baseline's interval allows"
    )
    return save_png(figure, path, dpi=dpi)


def _safe(row: Mapping[str, Any], base: Mapping[str, Any]) -> bool:
    """The rule's safety conditions on one row: walled-off runs / R at most the upper bound of
    the baseline's walled-off share, Sp at least the lower bound of the baseline's Sp."""
    walled = row["walled_runs"] or 0
    return (
        walled / row["runs"] <= base["walled_high"] and row["success_rate"] >= base["success_low"]
    )
