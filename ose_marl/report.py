"""The reproduction's outputs: Table 1 beside the paper's (table1.md) and Figure 6 (figure6.png).

The paper's numbers are kept here as data (:data:`PAPER_TABLE1`, from SPEC section 4). The figure
is drawn on a bare :class:`matplotlib.figure.Figure` (no pyplot, so no global state and no
interactive backend) and written atomically; the same input gives the same PNG bytes.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import polars as pl
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from ose_marl.io import write_atomic_bytes
from ose_marl.metrics import (
    SUMMARY_COLUMNS,
    convergence_episode,
    learning_curve,
    require_columns,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes

#: Runs per configuration in the paper's Table 1.
PAPER_RUNS = 400
#: Episodes per run in the paper.
PAPER_EPISODES = 100


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's Table 1."""

    config: str
    """The paper's name of the configuration."""
    successful_runs: int
    """Sr, out of :data:`PAPER_RUNS`."""
    convergence_episode: int
    """The episode from which the learning curve stays within its band."""
    acceleration: float
    """Baseline convergence episode / this one's."""
    performance_index: float
    """PI, eq. 20."""
    sr_per_pi_x100: float
    """Sr / PI x 100 as printed in the paper."""

    @property
    def success_rate(self) -> float:
        """Sp = Sr / 400."""
        return self.successful_runs / PAPER_RUNS


#: The paper's Table 1, keyed by (algorithm, elimination start or None for the baseline).
PAPER_TABLE1: dict[tuple[str, int | None], PaperRow] = {
    ("q_lambda", None): PaperRow("Q(λ)", 400, 60, 1.00, 2852.0, 14.03),
    ("q_lambda", 1): PaperRow("OSE-Q₁(λ)", 336, 55, 1.09, 2673.2, 12.57),
    ("q_lambda", 3): PaperRow("OSE-Q₃(λ)", 392, 55, 1.09, 2676.5, 14.65),
    ("q_lambda", 5): PaperRow("OSE-Q₅(λ)", 395, 41, 1.46, 2507.6, 15.75),
    ("q_lambda", 7): PaperRow("OSE-Q₇(λ)", 396, 43, 1.40, 2536.5, 15.61),
    ("q_lambda", 9): PaperRow("OSE-Q₉(λ)", 400, 43, 1.40, 2571.1, 15.56),
    ("q_lambda", 11): PaperRow("OSE-Q₁₁(λ)", 400, 43, 1.40, 2590.6, 15.44),
    ("sarsa_lambda", None): PaperRow("SARSA(λ)", 400, 60, 1.00, 2791.0, 14.33),
    ("sarsa_lambda", 1): PaperRow("OSE-SARSA₁(λ)", 325, 53, 1.13, 2635.8, 12.33),
    ("sarsa_lambda", 3): PaperRow("OSE-SARSA₃(λ)", 392, 53, 1.13, 2667.8, 14.69),
    ("sarsa_lambda", 5): PaperRow("OSE-SARSA₅(λ)", 391, 41, 1.46, 2543.1, 15.37),
    ("sarsa_lambda", 7): PaperRow("OSE-SARSA₇(λ)", 399, 42, 1.43, 2523.8, 15.81),
    ("sarsa_lambda", 9): PaperRow("OSE-SARSA₉(λ)", 400, 42, 1.43, 2570.1, 15.56),
    ("sarsa_lambda", 11): PaperRow("OSE-SARSA₁₁(λ)", 400, 42, 1.43, 2589.5, 15.45),
}

#: Figure 6's panels: (row, column) -> (algorithm, elimination starts drawn beside the baseline).
FIGURE6_PANELS: dict[tuple[int, int], tuple[str, tuple[int, ...]]] = {
    (0, 0): ("q_lambda", (1, 3, 5)),
    (0, 1): ("q_lambda", (7, 9, 11)),
    (1, 0): ("sarsa_lambda", (1, 3, 5)),
    (1, 1): ("sarsa_lambda", (7, 9, 11)),
}

ALGORITHM_LABELS = {"q_lambda": "Q(λ)", "sarsa_lambda": "SARSA(λ)"}

#: Curve colours: the baseline black, then one colour per position in a panel.
BASELINE_COLOUR = "black"
VARIANT_COLOURS = ("tab:blue", "tab:orange", "tab:green")

MISSING = "—"


def table1_markdown(
    summary: pl.DataFrame,
    *,
    rel_tol: float,
    abs_tol: float,
    runs: int,
    episodes: int,
    last: int = 10,
) -> str:
    """Our Table 1 (a :func:`ose_marl.metrics.summarize` frame) with the paper's numbers beside it.

    One row per row of ``summary``, in its order. For each quantity the paper's value follows ours
    in a "paper" column; a configuration the paper does not have gets "—" there. Formats: Sp as a
    percentage, PI with 1 decimal, acceleration and Sr/PI x 100 with 2. A convergence episode of
    ``episodes + 1`` (the curve never settled) is shown as ``> K``; an undefined acceleration (no
    baseline) or Sr/PI (PI <= 0) as "—".

    Parameters
    ----------
    summary
        The summary table (columns of :data:`ose_marl.metrics.SUMMARY_COLUMNS`).
    rel_tol, abs_tol, last
        The convergence tolerances and window the summary was computed with, stated above the
        table.
    runs, episodes
        Runs per configuration and episodes per run, stated above the table.
    """
    require_columns(summary, SUMMARY_COLUMNS, what="table1_markdown")
    header = (
        f"Convergence: the first episode i with |y_j - y_c| <= max({rel_tol:g} y_c, {abs_tol:g}) "
        f"for every j >= i, y_c = mean of the last {last} episodes. "
        f"Ours: {runs} runs x {episodes} episodes per configuration; "
        f"paper: {PAPER_RUNS} runs x {PAPER_EPISODES} episodes."
    )
    columns = [
        "Configuration",
        "Sr",
        "Sr paper",
        "Sp",
        "Sp paper",
        "Conv. episode",
        "Conv. episode paper",
        "Acceleration",
        "Acceleration paper",
        "PI",
        "PI paper",
        "Sr/PI x 100",
        "Sr/PI x 100 paper",
        "Eliminated per robot",
    ]
    lines = [
        header,
        "",
        _markdown_row(columns),
        _markdown_row(["---"] + ["---:"] * (len(columns) - 1)),
    ]
    for row in summary.iter_rows(named=True):
        paper = PAPER_TABLE1.get((row["algorithm"], row["elimination_start"]))
        converged = row["convergence_episode"]
        lines.append(
            _markdown_row(
                [
                    row["config"].replace("|", "\\|"),
                    str(row["successful_runs"]),
                    MISSING if paper is None else str(paper.successful_runs),
                    _percent(row["success_rate"]),
                    MISSING if paper is None else _percent(paper.success_rate),
                    f"> {episodes}" if converged > episodes else str(converged),
                    MISSING if paper is None else str(paper.convergence_episode),
                    _number(row["acceleration"], 2),
                    MISSING if paper is None else _number(paper.acceleration, 2),
                    _number(row["performance_index"], 1),
                    MISSING if paper is None else _number(paper.performance_index, 1),
                    _number(row["sr_per_pi_x100"], 2),
                    MISSING if paper is None else _number(paper.sr_per_pi_x100, 2),
                    _number(row["eliminated_per_robot"], 1),
                ]
            )
        )
    lines += [
        "",
        f"Sr counts successful runs out of each side's own runs ({runs} ours, {PAPER_RUNS} the "
        f'paper\'s); Sp compares across run counts. "> {episodes}": the curve had not settled by '
        f'the last episode. "{MISSING}": not in the paper, no baseline of the same algorithm, or '
        "PI <= 0.",
        "",
    ]
    return "\n".join(lines)


#: Labelled ticks of the log-scale steps axis.
STEP_TICKS = (10, 20, 50, 100, 200, 500)


def plot_figure6(
    episodes: pl.DataFrame,
    path: str | os.PathLike[str],
    *,
    rel_tol: float = 0.05,
    abs_tol: float = 1.0,
    last: int = 10,
    dpi: int = 150,
) -> Path:
    """Draw the paper's Figure 6 from the per-episode table and write it as a PNG at ``path``.

    Four panels (rows: Q(lambda), SARSA(lambda); columns: OSE with p in {1, 3, 5}, p in
    {7, 9, 11}), each with the baseline and its OSE variants: the learning curve (mean steps over
    runs and robots), the interquartile range of the per-run means shaded, and the convergence
    episode (with ``rel_tol, abs_tol, last``) as a dotted vertical line in the curve's colour, on a
    logarithmic steps axis. A
    curve that never settled gets no line and says so in the legend. Configurations missing from
    ``episodes`` are left out; a panel with none says "no data". The size is 12 x 8 inches at
    ``dpi`` (1800 x 1200 pixels at 150). Returns the path written.
    """
    require_columns(
        episodes,
        ("config", "algorithm", "elimination_start", "episode", "run", "robot", "steps"),
        what="plot_figure6",
    )
    figure = Figure(figsize=(12, 8), dpi=dpi, layout="constrained")
    axes = figure.subplots(2, 2, sharex=True, sharey=True, squeeze=False)
    for (row, column), (algorithm, starts) in FIGURE6_PANELS.items():
        _draw_panel(
            axes[row][column],
            episodes.filter(pl.col("algorithm") == algorithm),
            algorithm=algorithm,
            starts=starts,
            rel_tol=rel_tol,
            abs_tol=abs_tol,
            last=last,
        )
    for panel in axes.flat:
        panel.label_outer()
    figure.suptitle(
        "Figure 6: learning curves with and without online state elimination\n"
        "mean over runs and robots; shaded: interquartile range of the per-run means; "
        "dotted: convergence episode"
    )
    buffer = io.BytesIO()
    # No "Software" entry: the PNG then depends on the data only, not on the matplotlib version.
    figure.savefig(buffer, format="png", dpi=dpi, metadata={"Software": None})
    return write_atomic_bytes(path, buffer.getvalue())


def _draw_panel(
    axes: Axes,
    episodes: pl.DataFrame,
    *,
    algorithm: str,
    starts: tuple[int, ...],
    rel_tol: float,
    abs_tol: float,
    last: int,
) -> None:
    """One panel: the algorithm's baseline and its OSE variants for ``starts``."""
    name = ALGORITHM_LABELS.get(algorithm, algorithm)
    axes.set_title(f"{name} vs OSE-{name}, p ∈ {{{', '.join(map(str, starts))}}}")
    axes.set_xlabel("episode")
    # Log scale: the curves fall from ~450 to ~14 steps, and the differences that matter (a few
    # failing robots, late eliminations) live on the plateau a linear axis flattens.
    axes.set_yscale("log")
    axes.set_yticks(STEP_TICKS, [str(tick) for tick in STEP_TICKS])
    axes.yaxis.set_minor_formatter(NullFormatter())
    axes.set_ylabel("steps per episode (log scale)")
    curves = [(None, BASELINE_COLOUR)] + list(zip(starts, VARIANT_COLOURS, strict=False))
    drawn = 0
    for start, colour in curves:
        selected = episodes.filter(
            pl.col("elimination_start").is_null()
            if start is None
            else pl.col("elimination_start") == start
        )
        if selected.is_empty():
            continue
        for config in sorted(selected["config"].unique().to_list()):
            _draw_curve(
                axes,
                selected.filter(pl.col("config") == config),
                label=config,
                colour=colour,
                rel_tol=rel_tol,
                abs_tol=abs_tol,
                last=last,
            )
            drawn += 1
    if drawn:
        axes.legend(loc="upper right", fontsize="small")
    else:
        axes.text(0.5, 0.5, "no data", transform=axes.transAxes, ha="center", va="center")
    axes.grid(True, alpha=0.3)


def _draw_curve(
    axes: Axes,
    episodes: pl.DataFrame,
    *,
    label: str,
    colour: str,
    rel_tol: float,
    abs_tol: float,
    last: int,
) -> None:
    curve = learning_curve(episodes)
    x = curve["episode"].to_numpy()
    settled = convergence_episode(curve, rel_tol=rel_tol, abs_tol=abs_tol, last=last)
    final = int(x[-1])
    note = f"converges at {settled}" if settled <= final else f"not settled by {final}"
    axes.plot(
        x, curve["mean_steps"].to_numpy(), color=colour, linewidth=1.5, label=f"{label} ({note})"
    )
    axes.fill_between(
        x,
        curve["q25_steps"].to_numpy(),
        curve["q75_steps"].to_numpy(),
        color=colour,
        alpha=0.15,
        linewidth=0,
    )
    if settled <= final:
        axes.axvline(settled, color=colour, linestyle=":", linewidth=1.2)


def _markdown_row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _percent(value: float) -> str:
    return f"{100 * value:.1f}%"


def _number(value: float | None, decimals: int) -> str:
    return MISSING if value is None else f"{value:.{decimals}f}"
