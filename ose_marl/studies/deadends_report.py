"""The dead-ends study's report (:mod:`ose_marl.studies.deadends` declares the study and the
pre-registered rule, :mod:`~ose_marl.studies.deadends_protocol` holds its protocol):
``deadends.parquet``'s rows, one per world, phase, algorithm and configuration
(:data:`~ose_marl.studies.deadends_protocol.DEADENDS_SCHEMA`), each with the rule's verdict
(none below :data:`~ose_marl.studies.deadends_protocol.MIN_RUNS` runs per phase);
``deadends.md``, which repeats the rule, tables every phase and algorithm and says whether the bar
for recommending ``rule = "dead_end"`` is met; and ``deadends.png``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ose_marl.config import ALGORITHMS
from ose_marl.envs.maps import reachable_from_goal
from ose_marl.evaluation.intervals import (
    CONFIDENCE,
    Statistics,
    mean_interval,
    paired_difference_interval,
)
from ose_marl.evaluation.metrics import run_excess
from ose_marl.studies import deadends_protocol
from ose_marl.studies.deadends_protocol import (
    BASELINE,
    CYCLES_PER_CELL,
    DEADENDS_SCHEMA,
    EPISODES,
    MIN_CYCLES,
    PHASES,
    WINDOWS,
    Cell,
    too_few_runs,
    verdict,
)
from ose_marl.studies.scaling import relative_delta
from ose_marl.studies.scaling_report import _columns, _interval
from ose_marl.studies.worlds import BUILT_IN, FILE, GENERATED, Origin, world_origin


def deadends_table(
    cells: Sequence[Cell],
    episodes: pl.DataFrame,
    summary: pl.DataFrame,
    times: Mapping[str, float],
    *,
    runs: int,
    confidence: float = CONFIDENCE,
) -> pl.DataFrame:
    """One row per cell (:data:`DEADENDS_SCHEMA`) from the experiment's episodes table and its
    summary (each cell summarized on its own: its paired columns are null, the study's own Δ
    columns pair every configuration with its world's baseline)."""
    parts = episodes.partition_by("config", as_dict=True, maintain_order=True)
    part = {key[0]: frame for key, frame in parts.items()}
    baselines = {(c.world.name, c.phase, c.algorithm): c for c in cells
                 if c.configuration == BASELINE}  # fmt: skip
    summary_rows = {row["config"]: row for row in summary.iter_rows(named=True)}
    origins = {cell.world.name: world_origin(cell.world) for cell in cells}
    rows = []
    for cell in cells:
        world, config = cell.world, cell.config
        mine = part[cell.label]
        base_cell = baselines[(world.name, cell.phase, cell.algorithm)]
        theirs = part[base_cell.label]
        final = mine.filter(pl.col("episode") == config.episodes)
        row = summary_rows[cell.label]
        free = int(reachable_from_goal(world.obstacle, world.goal).sum())
        values: dict[str, Any] = {}
        for window in WINDOWS:
            ours = run_excess(mine, window=window)["excess"].to_numpy()
            reference = run_excess(theirs, window=window)["excess"].to_numpy()
            low, high = mean_interval(ours, confidence=confidence)
            values.update({f"excess_{window}": float(ours.mean()), f"excess_{window}_low": low,
                           f"excess_{window}_high": high})  # fmt: skip
            if cell is base_cell:
                values.update({f"{name}_{window}{end}": None for name in ("delta", "relative")
                               for end in ("", "_low", "_high")})  # fmt: skip
                continue
            low, high = paired_difference_interval(ours, reference, confidence=confidence)
            relative = relative_delta(
                mine, theirs, statistics=Statistics(confidence=confidence), window=window
            )
            values.update({f"delta_{window}": float(np.mean(ours - reference)),
                           f"delta_{window}_low": low, f"delta_{window}_high": high,
                           f"relative_{window}": relative[0],
                           f"relative_{window}_low": relative[1],
                           f"relative_{window}_high": relative[2]})  # fmt: skip
        origin = origins[world.name]
        rows.append(
            {
                "map": world.name,
                "origin": origin.source,
                "kind": origin.kind,
                "openings": origin.parameters.get("openings") if _is_maze(origin) else None,
                "side": max(world.height, world.width),
                "robots": world.n_robots,
                "free_cells": free,
                "max_cycles": config.max_cycles,
                "phase": cell.phase,
                "first_seed": config.seed,
                "runs": runs,
                "algorithm": cell.algorithm,
                "configuration": cell.configuration,
                "label": cell.label,
                "success_rate": row["success_rate"],
                "success_low": row["success_low"],
                "success_high": row["success_high"],
                "robots_at_goal": final["reached_goal"].cast(pl.Float64).mean(),
                "walled_runs": row["walled_runs"],
                "walled_low": row["walled_low"],
                "walled_high": row["walled_high"],
                **values,
                "eliminated_fraction": final["eliminated"].cast(pl.Float64).mean() / free,
                "final_over_shortest": (final["steps"] / final["shortest_path"]).mean(),
                "wall_seconds": times[cell.label],
                "verdict": None,
            }
        )
    table = pl.DataFrame(rows, schema=DEADENDS_SCHEMA, orient="row")
    return _with_verdicts(table, runs)


def _is_maze(origin: Origin) -> bool:
    return origin.source == GENERATED and origin.kind == "maze"


def _with_verdicts(table: pl.DataFrame, runs: int) -> pl.DataFrame:
    """The rule's verdict on every non-baseline confirmation row (both phases needed); null on
    every row below :data:`MIN_RUNS` runs per phase."""
    verdicts: list[str | None] = []
    if too_few_runs(runs) is not None:
        return table.with_columns(verdict=pl.lit(None, dtype=pl.String))
    keyed = {(r["map"], r["phase"], r["algorithm"], r["configuration"]): r
             for r in table.iter_rows(named=True)}  # fmt: skip
    for row in table.iter_rows(named=True):
        key = (row["map"], row["algorithm"])
        rows = {phase: keyed.get((key[0], phase, key[1], row["configuration"])) for phase in PHASES}
        bases = {phase: keyed.get((key[0], phase, key[1], BASELINE)) for phase in PHASES}
        if (
            row["configuration"] == BASELINE
            or row["phase"] != "confirmation"
            or any(value is None for value in (*rows.values(), *bases.values()))
        ):
            verdicts.append(None)
            continue
        verdicts.append(verdict(rows["selection"], rows["confirmation"], bases))
    return table.with_columns(verdict=pl.Series(verdicts, dtype=pl.String))


def _family(row: Mapping[str, Any]) -> str:
    """The panel and verdict family of a world, from what made it (its ``origin`` and
    ``kind``, never its name): generated mazes by openings and robots, then the nulls; a file
    map is of no family."""
    robots = f"{row['robots']} robot{'s' * (row['robots'] > 1)}"
    if row["origin"] == FILE:
        return "file map, kind unknown"
    if row["origin"] == BUILT_IN:
        kind = "paper map" if row["kind"] == "paper" else f"built-in map {row['kind']}"
        return f"{kind}, {robots}"
    if row["kind"] == "maze":
        return f"maze, openings {row['openings']:g}, {robots}"
    return f"{row['kind']}, {robots}"


def _mazes(table: pl.DataFrame) -> pl.DataFrame:
    """The rows of generated mazes: the worlds with dead ends of the bar."""
    return table.filter((pl.col("origin") == GENERATED) & (pl.col("kind") == "maze"))


def _nulls(table: pl.DataFrame) -> pl.DataFrame:
    """The rows of the null worlds: every world of known origin that is not a generated maze
    (file maps, kind unknown, are neither)."""
    maze = (pl.col("origin") == GENERATED) & (pl.col("kind") == "maze")
    return table.filter((pl.col("origin") != FILE) & ~maze)


def deadends_markdown(
    table: pl.DataFrame,
    *,
    runs: int,
    seed: int,
    confidence: float,
    seconds: float,
    configurations: Mapping[str, Mapping[str, Any]],
    episodes: int = EPISODES,
    rule: str = "",
    notes: Sequence[str] = (),
) -> str:
    """The report: the pre-registered rule (``rule``, its text), the worlds actually run (each
    with its kind, from what made it, and ``notes``: the duplicates left out), one table per
    algorithm and phase, and the verdicts (none below :data:`MIN_RUNS` runs per phase)."""
    lines = [
        "# Dead-ends study: where elimination accelerates learning",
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
            explain_files=True,
        ),
        "",
        f"**The pre-registered rule** (ose_marl/studies/deadends.py). {' '.join(rule.split())}",
        "",
        "Δ50, Δ100: the paired excess difference against the baseline (same seeds) over episodes "
        "1..50 and 1..100, relative to the baseline's excess (negative: fewer wasted steps); "
        "abs: the same in steps per robot and episode. Sp: runs with every robot at the goal in "
        "the final episode. Walled: runs with a robot walled off (upper bound of the interval). "
        "E: share of the free cells in E at the end. Final/L: the final episode's steps over "
        "the shortest path.",
        "",
        "![Relative Δ excess over episodes 1..50 by world size](deadends.png)",
        "",
    ]
    headers = ["map", "configuration", "Sp", "walled", "excess50", "abs Δ50", "Δ50", "Δ100"]
    headers += ["E", "final/L", "wall s", "verdict"]
    lines += phase_tables(table, headers, lambda r: (
        _interval(*_columns(r, "excess_50"), ".1f"),
        _interval(*_columns(r, "delta_50"), "+.1f"),
        _interval(*_columns(r, "relative_50"), "+.1%"),
        _interval(*_columns(r, "relative_100"), "+.1%"),
    ), runs=runs)  # fmt: skip
    lines += ["## Verdicts by the rule", ""]
    refused = too_few_runs(runs)
    if refused is not None:
        lines += [
            f"{refused[0].upper()}{refused[1:]}: the rule was written for "
            f"{deadends_protocol.MIN_RUNS} runs per phase. The figures above are shown; no "
            "configuration is judged and nothing is recommended.",
            "",
            recommendation(table),
            "",
        ]
        return "\n".join(lines)
    lines += verdict_lines(table, kept_out="; of no family: kept out of the bar")
    lines += ["", recommendation(table), ""]
    return "\n".join(lines)


def runs_paragraph(
    table: pl.DataFrame,
    *,
    runs: int,
    seed: int,
    confidence: float,
    seconds: float,
    configurations: Mapping[str, Mapping[str, Any]],
    episodes: int,
    notes: Sequence[str] = (),
    explain_files: bool = False,
) -> str:
    """A ladder study's paragraph on what ran: the worlds (each with its family and size, the
    file maps explained with ``explain_files``, and ``notes``), the configurations, the seeds of
    both phases, the protocol, the intervals and the runs' wall time."""
    worlds = table.select(
        "map", "origin", "kind", "openings", "side", "robots", "free_cells", "max_cycles"
    ).unique(maintain_order=True)
    described = ", ".join(
        f"{r['map']} ({_family(r)}, {r['free_cells']} free cells, max_cycles {r['max_cycles']})"
        for r in worlds.iter_rows(named=True)
    )
    files = worlds.filter(pl.col("origin") == FILE)["map"].to_list()
    if files and explain_files:
        described += (
            f". {', '.join(files)}: neither generated (ose_marl/envs/generators.py) nor built "
            "in (the cells are not those the name would give), so the kind is unknown: "
            "reported, and kept out of every family and of the bar"
        )
    if notes:
        described += ". " + "; ".join(f"{note[0].upper()}{note[1:]}" for note in notes)
    shown = "; ".join(
        f"{name}: {', '.join(f'{k}={v}' for k, v in overrides.items()) or 'the project defaults'}"
        for name, overrides in configurations.items()
    )
    return (
        f"Worlds run: {described}. Configurations (dotted overrides of the project defaults, "
        f"each for both algorithms): {shown}. {runs} runs per configuration and phase: "
        f"selection on seeds {seed}..{seed + runs - 1}, confirmation on "
        f"{seed + runs}..{seed + 2 * runs - 1}; K = {episodes} episodes, max_cycles = "
        f"max({MIN_CYCLES}, {CYCLES_PER_CELL} x H x W); {confidence:.0%} intervals (Wilson for "
        f"Sp and walled-off runs, percentile bootstrap for the rest). {seconds:.0f} s of runs "
        "(the configurations' wall times, summed)."
    )


def phase_tables(
    table: pl.DataFrame,
    headers: Sequence[str],
    figures: Callable[[Mapping[str, Any]], Sequence[str]],
    *,
    runs: int,
) -> list[str]:
    """One text table per algorithm and phase: each row the map, the configuration, Sp, the
    walled-off runs, the study's own ``figures`` of the row, E, final/L, the wall time and the
    verdict (``headers`` name them)."""
    from ose_marl.evaluation.reports import greek, text_table

    lines: list[str] = []
    for algorithm, name in ALGORITHMS.items():
        for phase in PHASES:
            part = table.filter((pl.col("algorithm") == algorithm) & (pl.col("phase") == phase))
            if part.is_empty():
                continue
            body = [
                [
                    r["map"],
                    r["configuration"],
                    _interval(r["success_rate"], r["success_low"], r["success_high"], ".0%"),
                    _walled(r),
                    *figures(r),
                    "—" if r["eliminated_fraction"] is None else f"{r['eliminated_fraction']:.1%}",
                    f"{r['final_over_shortest']:.2f}",
                    f"{r['wall_seconds']:.0f}",
                    r["verdict"] or "",
                ]
                for r in part.iter_rows(named=True)
            ]
            seeds = part["first_seed"][0]
            lines += [f"## {greek(name)}, {phase} (seeds {seeds}..{seeds + runs - 1})", "",
                      "```", text_table(list(headers), body), "```", ""]  # fmt: skip
    return lines


def verdict_lines(table: pl.DataFrame, *, kept_out: str) -> list[str]:
    """A line per judged world: its family (``kept_out`` after a file map's) and every
    configuration's verdict for each algorithm."""
    from ose_marl.evaluation.reports import greek

    lines = []
    verdicts = table.filter(pl.col("verdict").is_not_null())
    for row in (
        verdicts.select("map", "origin", "kind", "openings", "robots")
        .unique(maintain_order=True)
        .iter_rows(named=True)
    ):
        mine = verdicts.filter(pl.col("map") == row["map"])
        said = "; ".join(
            f"{r['configuration']} ({greek(ALGORITHMS[r['algorithm']])}): {r['verdict']}"
            for r in mine.iter_rows(named=True)
        )
        lines.append(
            f"- {row['map']} ({_family(row)}{kept_out if row['origin'] == FILE else ''}): {said}."
        )
    return lines


def _walled(row: Mapping[str, Any]) -> str:
    if row["walled_runs"] is None:
        return "—"
    return f"{row['walled_runs']}/{row['runs']} (≤{row['walled_high']:.0%})"


def recommendation(table: pl.DataFrame) -> str:
    """The pre-registered bar for recommending ``rule = "dead_end"`` on maps with dead ends:
    over the generated mazes and the null worlds (file maps, kind unknown, are neither); none
    below :data:`MIN_RUNS` runs per phase."""
    refused = too_few_runs(table["runs"].max() if table.height else 0)
    if refused is not None:
        return (
            f"Default: {refused}: no recommendation; the default of ose-marl train is "
            'unchanged (rule = "ose").'
        )
    verdicts = table.filter(pl.col("verdict").is_not_null())
    mazes = _mazes(verdicts).filter(
        (pl.col("robots") == 1) & (pl.col("configuration") == "dead_end-k3")
    )
    nulls = _nulls(verdicts).filter(
        (pl.col("verdict") == "hurts") & (pl.col("configuration") == "dead_end-k3")
    )
    if mazes.is_empty():
        return (
            "Default: no generated one-robot maze was run, so the rule cannot recommend "
            "rule = dead_end; "
            'the default stays rule = "ose".'
        )
    helped = mazes.filter(pl.col("verdict") == "helps").height == mazes.height
    crowded = _mazes(verdicts).filter(
        (pl.col("robots") > 1) & (pl.col("configuration") == "dead_end-k3")
        & (pl.col("verdict") == "hurts")
    )["map"].unique(maintain_order=True).to_list()  # fmt: skip
    if helped and nulls.is_empty():
        caveat = (
            f" With several robots it hurts on {', '.join(crowded)}: the recommendation is "
            "for one robot."
            if crowded
            else ""
        )
        return (
            "Default: dead_end-k3 helps for both algorithms on every one-robot maze run and "
            'hurts on no null world: the rule recommends rule = "dead_end" on maps with dead '
            'ends; the default of ose-marl train stays rule = "ose" (the paper\'s).' + caveat
        )
    return (
        "Default: the bar for recommending rule = dead_end is not met (it must help on every "
        "one-robot maze for both algorithms and hurt on no null world); the default stays "
        'rule = "ose".'
    )


def plot_deadends(
    table: pl.DataFrame,
    path: str | os.PathLike[str],
    *,
    confidence: float,
    dpi: int = 120,
    title: str = "Dead-end filling and the count bonus against the baseline, held-out seeds",
) -> Path:
    """Relative Δ excess over episodes 1..50 on the confirmation seeds, with intervals, by
    world side: one panel per family (maze openings and robots, each null kind), one colour per
    configuration, Q(lambda) solid and SARSA(lambda) dashed."""
    from matplotlib.figure import Figure

    from ose_marl.evaluation.figures import save_png
    from ose_marl.evaluation.reports import greek

    rows = table.filter((pl.col("phase") == "confirmation") & (pl.col("configuration") != BASELINE))
    rows = rows.with_columns(
        family=pl.Series([_family(r) for r in rows.iter_rows(named=True)], dtype=pl.String)
    )
    families = rows["family"].unique(maintain_order=True).to_list() or ["(nothing run)"]
    columns = min(3, len(families))
    lines = math.ceil(len(families) / columns)
    figure = Figure(figsize=(5 * columns, 3.8 * lines), dpi=dpi, layout="constrained")
    grid = figure.subplots(lines, columns, squeeze=False)
    names = rows["configuration"].unique(maintain_order=True).to_list()
    colours = {name: f"C{i}" for i, name in enumerate(names)}
    styles = dict(zip(ALGORITHMS, ("-", "--"), strict=False))
    offsets = np.linspace(-0.15, 0.15, max(1, 2 * len(names)))
    for axes, family in zip(grid.flat, families, strict=False):
        part = rows.filter(pl.col("family") == family)
        groups = part.sort("side").group_by("configuration", "algorithm", maintain_order=True)
        for k, ((name, algorithm), line) in enumerate(groups):
            x = line["side"].to_numpy() * (1 + 0.03 * offsets[k])
            y = 100 * line["relative_50"].fill_null(math.nan).to_numpy()
            low = 100 * line["relative_50_low"].fill_null(math.nan).to_numpy()
            high = 100 * line["relative_50_high"].fill_null(math.nan).to_numpy()
            axes.errorbar(
                x, y, yerr=[y - low, high - y], color=colours[name], linestyle=styles[algorithm],
                marker="o", capsize=3, label=f"{name}, {greek(ALGORITHMS[algorithm])}",
            )  # fmt: skip
        axes.axhline(0.0, color="black", linewidth=1)
        axes.set_title(family, loc="left", fontsize="medium")
        sides = sorted(part["side"].unique().to_list())
        axes.set_xticks(sides, [f"{side}x{side}" for side in sides])
        axes.set_xlabel("world side")
        axes.set_ylabel(f"Δ excess 1..50 / baseline, % ({confidence:.0%})")
        axes.grid(True, alpha=0.3)
    for axes in list(grid.flat)[len(families) :]:
        axes.set_visible(False)
    grid.flat[0].legend(fontsize="x-small")
    figure.suptitle(title)
    return save_png(figure, path, dpi=dpi)
