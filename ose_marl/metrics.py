"""How learning is measured (SPEC section 4, the paper's section 6 and Table 1).

Everything here is a small pure function over polars frames. The input is the long per-episode
table ``episodes`` with one row per (config, run, episode, robot) and the columns of
:data:`ose_marl.tables.EXPERIMENT_SCHEMA`; the functions that take ``episodes`` for *one*
configuration refuse a frame that mixes several.

Symbols (SPEC section 4), for one configuration run R times for K episodes:

- learning curve ``y_i``: mean of ``steps`` over runs and robots at episode ``i``;
- convergence value ``y_c``: mean of ``y`` over the last ``last`` (10) episodes;
- convergence episode: the first ``i`` with ``|y_j - y_c| <= max(rel_tol * y_c, abs_tol)`` for
  every ``j >= i``;
- acceleration factor: baseline convergence episode / variant convergence episode;
- successful run: every robot reached the goal in the run's final episode; ``Sr`` counts them and
  ``Sp = Sr / R``;
- performance index (eq. 20): ``PI = sum_i (y_i - y_c)``, and the paper's ``Sr / PI x 100``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import polars as pl

from ose_marl.config import ALGORITHMS
from ose_marl.tables import SUMMARY_SCHEMA

_CURVE_COLUMNS = ("episode", "run", "robot", "steps")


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
    require_columns(episodes, _CURVE_COLUMNS, what="learning_curve")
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
    return _tail_mean(_curve_episodes_values(curve)[1], last=last)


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
    _check_tolerances(rel_tol=rel_tol, abs_tol=abs_tol)
    episodes, values = _curve_episodes_values(curve)
    target = _tail_mean(values, last=last)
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
    """
    values = _curve_episodes_values(curve)[1]
    target = _tail_mean(values, last=last)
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


def summarize(
    episodes: pl.DataFrame, *, rel_tol: float = 0.05, abs_tol: float = 1.0, last: int = 10
) -> pl.DataFrame:
    """Table 1: one row per configuration (columns :data:`ose_marl.tables.SUMMARY_SCHEMA`).

    Parameters
    ----------
    episodes
        The long per-episode table of any number of configurations (columns
        :data:`ose_marl.tables.EXPERIMENT_SCHEMA` except ``seed, return, bumps, epsilon,
        threshold, insignificant``,
        which are not needed). Each configuration has one ``algorithm`` and one
        ``elimination_start`` (null: the baseline without elimination).
    rel_tol, abs_tol, last
        Passed to :func:`convergence_episode` and :func:`convergence_value`.

    Returns
    -------
    polars.DataFrame
        Sorted by algorithm (``q_lambda``, ``sarsa_lambda``, then others alphabetically), the
        baseline first, then by elimination start. Columns:

        - ``runs`` R, ``successful_runs`` Sr, ``success_rate`` Sp = Sr / R;
        - ``convergence_value`` y_c, ``convergence_episode`` (K + 1 if the curve has not settled,
          see :func:`convergence_episode`);
        - ``acceleration``: the convergence episode of the same algorithm's baseline in this
          frame divided by this one's (1.0 for the baseline itself); null when the frame holds no
          baseline for that algorithm;
        - ``performance_index`` PI and ``sr_per_pi_x100`` (null when PI <= 0);
        - ``eliminated_per_robot``: mean over runs and robots of ``eliminated`` in the final
          episode; ``final_steps``: mean steps in the final episode (``y_K``).

    Raises
    ------
    ValueError
        A required column is missing, a configuration has several algorithms or elimination
        starts, an algorithm has several baselines, or the runs of a configuration end at
        different episodes.
    """
    _check_tolerances(rel_tol=rel_tol, abs_tol=abs_tol)
    needed = (
        "config",
        "algorithm",
        "elimination_start",
        *_CURVE_COLUMNS,
        "reached_goal",
        "eliminated",
    )
    require_columns(episodes, needed, what="summarize")
    rows = []
    # One configuration's needed columns at a time: Table 1's full table is ~200 MB.
    columns = list(dict.fromkeys(needed))
    for config in sorted(episodes["config"].unique().to_list()):
        frame = episodes.filter(pl.col("config") == config).select(columns)
        algorithms = frame["algorithm"].unique().to_list()
        starts = frame["elimination_start"].unique().to_list()
        if len(algorithms) != 1 or len(starts) != 1:
            raise ValueError(
                f"summarize: configuration {config!r} mixes algorithms {sorted(algorithms)} or "
                f"elimination starts {starts}; each configuration needs exactly one of each"
            )
        rows.append(
            _summarize_config(
                frame,
                config=config,
                algorithm=algorithms[0],
                elimination_start=starts[0],
                rel_tol=rel_tol,
                abs_tol=abs_tol,
                last=last,
            )
        )
    baselines: dict[str, int] = {}
    for row in rows:
        if row["elimination_start"] is None:
            if row["algorithm"] in baselines:
                raise ValueError(
                    f"summarize: algorithm {row['algorithm']!r} has several baselines "
                    "(configurations with a null elimination_start)"
                )
            baselines[row["algorithm"]] = row["convergence_episode"]
    for row in rows:
        baseline = baselines.get(row["algorithm"])
        row["acceleration"] = (
            None if baseline is None else acceleration_factor(baseline, row["convergence_episode"])
        )
    rows.sort(key=_summary_order)
    return pl.DataFrame(rows, schema=SUMMARY_SCHEMA)


def _summarize_config(
    episodes: pl.DataFrame,
    *,
    config: str,
    algorithm: str,
    elimination_start: int | None,
    rel_tol: float,
    abs_tol: float,
    last: int,
) -> dict[str, object]:
    """One summary row (without ``acceleration``, which needs the baseline's row)."""
    curve = learning_curve(episodes)
    runs = episodes["run"].n_unique()
    successful = successful_runs(episodes)
    performance = performance_index(curve, last=last)
    final = _final_episode_rows(episodes, what=f"summarize: configuration {config!r}")
    return {
        "config": config,
        "algorithm": algorithm,
        "elimination_start": elimination_start,
        "runs": runs,
        "successful_runs": successful,
        "success_rate": successful / runs,
        "convergence_value": convergence_value(curve, last=last),
        "convergence_episode": convergence_episode(
            curve, rel_tol=rel_tol, abs_tol=abs_tol, last=last
        ),
        "acceleration": None,
        "performance_index": performance,
        "sr_per_pi_x100": sr_per_pi_x100(successful, performance),
        "eliminated_per_robot": final["eliminated"].cast(pl.Float64).mean(),
        "final_steps": final["steps"].cast(pl.Float64).mean(),
    }


def _summary_order(row: dict[str, object]) -> tuple[object, ...]:
    algorithm = row["algorithm"]
    order = list(ALGORITHMS)
    rank = order.index(algorithm) if algorithm in order else len(order)
    start = row["elimination_start"]
    return (rank, algorithm, start is not None, start or 0, row["config"])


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


def _check_tolerances(*, rel_tol: float, abs_tol: float) -> None:
    if rel_tol < 0 or abs_tol < 0:
        raise ValueError(f"tolerances must be >= 0, got rel_tol={rel_tol}, abs_tol={abs_tol}")


def _curve_episodes_values(curve: pl.DataFrame) -> tuple[list[int], list[float]]:
    """The curve's episodes and ``y`` values in episode order."""
    require_columns(curve, ("episode", "mean_steps"), what="curve")
    if curve.is_empty():
        raise ValueError("curve: no episodes")
    ordered = curve.sort("episode")
    return ordered["episode"].to_list(), ordered["mean_steps"].cast(pl.Float64).to_list()


def _tail_mean(values: list[float], *, last: int) -> float:
    """``y_c``: the mean of the last ``last`` values (all of them if there are fewer)."""
    if last < 1:
        raise ValueError(f"last must be >= 1 episode, got {last}")
    tail = values[-last:]
    return math.fsum(tail) / len(tail)
