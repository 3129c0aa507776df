"""How learning is measured (docs/semantics.md#metrics, the paper's section 6 and Table 1).

Everything here is a small pure function over polars frames. The input is the long per-episode
table ``episodes`` with one row per (config, run, episode, robot) and the columns of
:data:`ose_marl.tables.EXPERIMENT_SCHEMA`; the functions that take ``episodes`` for *one*
configuration refuse a frame that mixes several.

Symbols (docs/semantics.md#metrics), for one configuration run R times for K episodes:

- learning curve ``y_i``: mean of ``steps`` over runs and robots at episode ``i``;
- convergence value ``y_c``: mean of ``y`` over the last ``last`` (10) episodes;
- convergence episode: the first ``i`` with ``|y_j - y_c| <= max(rel_tol * y_c, abs_tol)`` for
  every ``j >= i``;
- acceleration factor: baseline convergence episode / variant convergence episode;
- successful run: every robot reached the goal in the run's final episode; ``Sr`` counts them and
  ``Sp = Sr / R``;
- performance index (eq. 20): ``PI = sum_i (y_i - y_c)``, and the paper's ``Sr / PI x 100``.

And docs/semantics.md#intervals, the interval estimates and the paired metric:

- excess of a robot in an episode: ``steps - L_r`` (``L_r``: its shortest path, the table's
  ``shortest_path``); run excess: the mean over robots and episodes ``1..W``; configuration
  excess: the mean over runs;
- paired difference: the mean over runs i of (variant's run excess i - baseline's run excess i),
  same seeds;
- intervals: percentile bootstrap over runs (``scipy.stats.bootstrap``, seeded: the same input
  gives the same interval) for the excess, the paired difference and the convergence episode
  (recomputed from each resample's mean curve); Wilson for Sp (``scipy.stats.binomtest``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import polars as pl

from ose_marl.evaluation.intervals import WINDOW

CURVE_COLUMNS = ("episode", "run", "robot", "steps")


def require_columns(frame: pl.DataFrame, columns: Iterable[str], *, what: str) -> None:
    """Raise ``ValueError`` naming every column of ``columns`` that ``frame`` lacks.

    Examples
    --------
    >>> require_columns(pl.DataFrame({"a": [1]}), ["a", "b", "c"], what="episodes")
    Traceback (most recent call last):
    ...
    ValueError: episodes: missing column(s) 'b', 'c' (has: 'a')
    """
    missing = [name for name in columns if name not in frame.columns]
    if missing:
        have = ", ".join(repr(name) for name in frame.columns) or "no columns"
        raise ValueError(
            f"{what}: missing column(s) {', '.join(repr(name) for name in missing)} (has: {have})"
        )


def learning_curve(episodes: pl.DataFrame) -> pl.DataFrame:
    """The learning curve of one configuration: mean steps per episode over runs and robots.

    Parameters
    ----------
    episodes
        Per-episode rows of one configuration; needs ``episode, run, robot, steps``.

    Returns
    -------
    polars.DataFrame
        One row per episode, sorted by episode, with

        - ``mean_steps``: ``y_i``, the mean of ``steps`` over every (run, robot) row of episode i;
        - ``std_steps``: sample standard deviation (ddof=1) over runs of the per-run means (each
          run's mean over its robots); null with a single run;
        - ``q25_steps``, ``q75_steps``: the interquartile range of the same per-run means (linear
          interpolation), which is what the figures shade: unlike mean +- std it never goes below
          0 and a few failed 500-step runs do not blow it up;
        - ``runs``: the number of runs with that episode.

    Examples
    --------
    >>> frame = pl.DataFrame({
    ...     "episode": [1, 1, 1, 1, 2, 2, 2, 2],
    ...     "run": [0, 0, 1, 1, 0, 0, 1, 1],
    ...     "robot": ["robot_0", "robot_1"] * 4,
    ...     "steps": [10, 20, 30, 40, 5, 5, 7, 7],
    ... })
    >>> learning_curve(frame)["mean_steps"].to_list()
    [25.0, 6.0]
    """
    _require_one_config(episodes, what="learning_curve")
    require_columns(episodes, CURVE_COLUMNS, what="learning_curve")
    per_run = episodes.group_by("episode", "run").agg(
        run_steps=pl.col("steps").mean(), robots=pl.len()
    )
    spread = per_run.group_by("episode").agg(
        std_steps=pl.col("run_steps").std(ddof=1),
        q25_steps=pl.col("run_steps").quantile(0.25, interpolation="linear"),
        q75_steps=pl.col("run_steps").quantile(0.75, interpolation="linear"),
        runs=pl.len().cast(pl.Int64),
    )
    # y_i over (run, robot) rows, not a mean of run means: equal when every run has all robots.
    mean = episodes.group_by("episode").agg(mean_steps=pl.col("steps").cast(pl.Float64).mean())
    return (
        mean.join(spread, on="episode", how="inner", validate="1:1")
        .select("episode", "mean_steps", "std_steps", "q25_steps", "q75_steps", "runs")
        .sort("episode")
    )


def convergence_value(curve: pl.DataFrame, *, last: int = 10) -> float:
    """``y_c``: the mean of ``mean_steps`` over the curve's last ``last`` episodes.

    A curve shorter than ``last`` episodes uses all of them (a smoke run of 5 episodes still gets
    a value).

    Examples
    --------
    >>> curve = pl.DataFrame({"episode": [1, 2, 3, 4], "mean_steps": [10.0, 8.0, 6.0, 4.0]})
    >>> convergence_value(curve, last=2)
    5.0
    """
    return tail_mean(_curve_episodes_values(curve)[1], last=last)


def convergence_episode(
    curve: pl.DataFrame, *, rel_tol: float = 0.05, abs_tol: float = 1.0, last: int = 10
) -> int:
    """The first episode ``i`` from which the curve stays within the band around ``y_c``.

    The band is ``|y_j - y_c| <= max(rel_tol * y_c, abs_tol)`` for every ``j >= i``; a value
    exactly on the boundary counts as inside.

    Returns
    -------
    int
        The episode number (the curve's ``episode`` values, normally 1..K). If even the final
        episode lies outside the band, no episode satisfies the condition and the result is
        ``K + 1``, the definition read literally (for ``i = K + 1`` the condition is vacuously
        true): "has not settled within K episodes". Callers that print it should say so.

    Examples
    --------
    >>> curve = pl.DataFrame({"episode": [1, 2, 3, 4, 5], "mean_steps": [9.0, 6.0, 5.5, 5.0, 5.0]})
    >>> convergence_episode(curve, rel_tol=0.05, abs_tol=0.5, last=3)  # y_c = 5.1667, band 0.5
    3
    """
    check_tolerances(rel_tol=rel_tol, abs_tol=abs_tol)
    episodes, values = _curve_episodes_values(curve)
    return settled_from(episodes, values, rel_tol=rel_tol, abs_tol=abs_tol, last=last)


def settled_from(
    episodes: list[int], values: list[float], *, rel_tol: float, abs_tol: float, last: int
) -> int:
    """:func:`convergence_episode` of a curve given as its episodes and values, in order."""
    target = tail_mean(values, last=last)
    band = max(rel_tol * target, abs_tol)
    settled_from = int(episodes[-1]) + 1
    for episode, value in zip(reversed(episodes), reversed(values), strict=True):
        if abs(value - target) > band:
            break
        settled_from = int(episode)
    return settled_from


def acceleration_factor(baseline_episode: int, variant_episode: int) -> float:
    """The baseline's convergence episode divided by the variant's (> 1: the variant is faster).

    Examples
    --------
    >>> round(acceleration_factor(60, 41), 2)  # the paper's OSE-Q_5(lambda)
    1.46
    """
    arguments = {"baseline_episode": baseline_episode, "variant_episode": variant_episode}
    for name, value in arguments.items():
        if value < 1:
            raise ValueError(f"{name} must be an episode number >= 1, got {value}")
    return baseline_episode / variant_episode


def successful_runs(episodes: pl.DataFrame) -> int:
    """``Sr``: the number of runs in which every robot reached the goal in the final episode.

    The final episode is the last one of the table; every run must end there (a run cut short
    would otherwise be judged on an earlier episode), else ``ValueError``.

    Examples
    --------
    >>> frame = pl.DataFrame({
    ...     "run": [0, 0, 1, 1], "episode": [1, 1, 1, 1], "robot": ["robot_0", "robot_1"] * 2,
    ...     "reached_goal": [True, True, True, False],
    ... })
    >>> successful_runs(frame)
    1
    """
    _require_one_config(episodes, what="successful_runs")
    require_columns(episodes, ("run", "episode", "robot", "reached_goal"), what="successful_runs")
    final = _final_episode_rows(episodes, what="successful_runs")
    per_run = final.group_by("run").agg(success=pl.col("reached_goal").fill_null(False).all())
    return int(per_run["success"].sum())


def success_rate(episodes: pl.DataFrame) -> float:
    """``Sp = Sr / R``, the fraction of successful runs (R = number of distinct runs)."""
    require_columns(episodes, ("run",), what="success_rate")
    runs = episodes["run"].n_unique()
    if runs == 0:
        raise ValueError("success_rate: the episodes table is empty")
    return successful_runs(episodes) / runs


def performance_index(curve: pl.DataFrame, *, last: int = 10) -> float:
    """Eq. 20: ``PI = sum_i (y_i - y_c)``, the area between the curve and its convergence value.

    Examples
    --------
    >>> curve = pl.DataFrame({"episode": [1, 2, 3, 4], "mean_steps": [10.0, 8.0, 6.0, 4.0]})
    >>> performance_index(curve, last=2)  # y_c = 5: 5 + 3 + 1 - 1
    8.0
    >>> performance_index(curve.head(3), last=4)  # y_c is the mean of every episode: PI = 0
    0.0
    """
    return values_performance_index(_curve_episodes_values(curve)[1], last=last)


def values_performance_index(values: list[float], *, last: int = 10) -> float:
    """:func:`performance_index` of a curve's values, episode by episode."""
    target = tail_mean(values, last=last)
    if len(values) <= last:
        # y_c is then the mean of the whole curve, and PI exactly 0, where the sum below leaves a
        # rounding error of either sign (which Sr / PI x 100 would turn into 10^14).
        return 0.0
    return math.fsum(value - target for value in values)


def sr_per_pi_x100(successful: int, performance: float) -> float | None:
    """The paper's last Table 1 column, ``Sr / PI x 100``; ``None`` when ``PI <= 0``.

    A curve that never lies above its convergence value (flat, or rising) has ``PI <= 0``, where
    the ratio has no meaning (infinite or negative), so it is left undefined rather than ``inf``.

    Examples
    --------
    >>> round(sr_per_pi_x100(400, 2852), 2)  # the paper's Q(lambda)
    14.03
    >>> sr_per_pi_x100(400, 0.0) is None
    True
    """
    if performance <= 0:
        return None
    return successful / performance * 100


def convergence_episodes(
    curves: np.ndarray, *, rel_tol: float = 0.05, abs_tol: float = 1.0, last: int = 10
) -> np.ndarray:
    """:func:`convergence_episode` of many curves at once: ``curves (n, K)`` over episodes 1..K
    -> ``(n,)`` int64 (``K + 1`` where a curve has not settled)."""
    n_episodes = curves.shape[1]
    target = curves[:, -last:].mean(axis=1)
    band = np.maximum(rel_tol * target, abs_tol)
    outside = np.abs(curves - target[:, None]) > band[:, None]
    last_outside = n_episodes - 1 - np.argmax(outside[:, ::-1], axis=1)
    return np.where(outside.any(axis=1), last_outside + 2, 1).astype(np.int64)


def run_excess(episodes: pl.DataFrame, *, window: int = WINDOW) -> pl.DataFrame:
    """Each run's excess steps (docs/semantics.md#intervals): the mean over robots and episodes
    1..``window`` of
    ``steps - shortest_path``. One configuration's rows; columns ``run`` (sorted), ``seed`` (if
    the table has it) and ``excess``.

    Examples
    --------
    >>> frame = pl.DataFrame({"run": [0, 0, 0, 0], "episode": [1, 1, 2, 2],
    ...     "robot": ["robot_0", "robot_1"] * 2, "steps": [10, 6, 4, 6],
    ...     "shortest_path": [4, 6] * 2})
    >>> run_excess(frame, window=1)["excess"].to_list()  # ((10 - 4) + (6 - 6)) / 2
    [3.0]
    >>> run_excess(frame, window=50)["excess"].to_list()  # (6 + 0 + 0 + 0) / 4
    [1.5]
    """
    _require_one_config(episodes, what="run_excess")
    require_columns(episodes, ("run", "episode", "steps", "shortest_path"), what="run_excess")
    keys = ["run", "seed"] if "seed" in episodes.columns else ["run"]
    return (
        episodes.filter(pl.col("episode") <= window)
        .group_by(keys)
        .agg(excess=(pl.col("steps") - pl.col("shortest_path")).cast(pl.Float64).mean())
        .sort("run")
    )


def _final_episode_rows(episodes: pl.DataFrame, *, what: str) -> pl.DataFrame:
    """The rows of the final episode, after checking that every run ends at the same episode."""
    if episodes.is_empty():
        raise ValueError(f"{what}: the episodes table is empty")
    ends = episodes.group_by("run").agg(final=pl.col("episode").max()).sort("run")
    final = int(ends["final"].max())
    short = ends.filter(pl.col("final") != final)
    if not short.is_empty():
        run, end = short.row(0)
        raise ValueError(
            f"{what}: {short.height} run(s) end before episode {final} (run {run} ends at episode "
            f"{end}); every run of a configuration must have the same number of episodes"
        )
    return episodes.filter(pl.col("episode") == final)


def _require_one_config(episodes: pl.DataFrame, *, what: str) -> None:
    if "config" in episodes.columns and episodes["config"].n_unique() > 1:
        names = ", ".join(repr(name) for name in episodes["config"].unique().sort().to_list())
        raise ValueError(
            f"{what}: expects the rows of one configuration, got several ({names}); "
            "filter on 'config' first or use summarize()"
        )


def check_tolerances(*, rel_tol: float, abs_tol: float) -> None:
    if rel_tol < 0 or abs_tol < 0:
        raise ValueError(f"tolerances must be >= 0, got rel_tol={rel_tol}, abs_tol={abs_tol}")


def _curve_episodes_values(curve: pl.DataFrame) -> tuple[list[int], list[float]]:
    """The curve's episodes and ``y`` values in episode order."""
    require_columns(curve, ("episode", "mean_steps"), what="curve")
    if curve.is_empty():
        raise ValueError("curve: no episodes")
    ordered = curve.sort("episode")
    return ordered["episode"].to_list(), ordered["mean_steps"].cast(pl.Float64).to_list()


def tail_mean(values: list[float], *, last: int) -> float:
    """``y_c``: the mean of the last ``last`` values (all of them if there are fewer)."""
    if last < 1:
        raise ValueError(f"last must be >= 1 episode, got {last}")
    tail = values[-last:]
    return math.fsum(tail) / len(tail)
