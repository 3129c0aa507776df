"""The summary table of an experiment: one row per configuration (Table 1's columns with their
intervals), from one aggregation of each configuration's rows per (run, episode)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import polars as pl

from ose_marl.config import ALGORITHMS
from ose_marl.evaluation.intervals import (
    Statistics,
    bootstrap_interval,
    mean_interval,
    one_thread_product,
    paired_difference_interval,
    wilson_interval,
)
from ose_marl.evaluation.metrics import (
    CURVE_COLUMNS,
    acceleration_factor,
    check_tolerances,
    convergence_episodes,
    require_columns,
    run_excess,
    settled_from,
    sr_per_pi_x100,
    tail_mean,
    values_performance_index,
)
from ose_marl.tables import SUMMARY_SCHEMA


def convergence_episode_interval(
    step_sums: np.ndarray,
    rows_per_episode: int,
    *,
    rel_tol: float = 0.05,
    abs_tol: float = 1.0,
    last: int = 10,
    **options,
) -> tuple[float, float] | tuple[None, None]:
    """The bootstrap interval of the convergence episode: each resample of runs gives a mean
    curve and its convergence episode.

    ``step_sums (runs, K)``: each run's steps summed over its robots per episode;
    ``rows_per_episode``: robots per run (the curve is ``sum / (runs x robots)``). The sums are
    whole numbers, so each resample's curve is exact whatever the order of summation.
    """
    runs = step_sums.shape[0]
    sums = np.ascontiguousarray(step_sums, dtype=np.float64)

    def statistic(indices, axis=-1):
        indices = np.asarray(indices)
        flat = indices.reshape(-1, runs)
        offsets = flat + np.arange(flat.shape[0])[:, None] * runs
        counts = np.bincount(offsets.ravel(), minlength=flat.size).reshape(flat.shape)
        totals = one_thread_product(counts.astype(np.float64), sums)
        curves = totals / (runs * rows_per_episode)
        episodes = convergence_episodes(curves, rel_tol=rel_tol, abs_tol=abs_tol, last=last)
        return episodes.reshape(indices.shape[:-1]).astype(np.float64)

    return bootstrap_interval((np.arange(runs),), statistic, **options)


def summarize(
    episodes: pl.DataFrame,
    *,
    statistics: Statistics | None = None,
    last: int = 10,
    rel_tol: float | None = None,
    abs_tol: float | None = None,
    window: int | None = None,
    confidence: float | None = None,
    resamples: int | None = None,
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
    statistics
        The estimation settings (:class:`ose_marl.evaluation.intervals.Statistics`; default: the
        defaults): convergence tolerances, the excess metric's window W, the intervals'
        confidence level (for the whole table), the bootstrap's resamples and seed
        (docs/semantics.md#intervals).
    last
        Passed to :func:`convergence_episode` and :func:`convergence_value`.
    rel_tol, abs_tol, window, confidence, resamples
        Shorthands: each one given replaces that field of ``statistics``.

    Returns
    -------
    polars.DataFrame
        Sorted by algorithm (``q_lambda``, ``sarsa_lambda``, then others alphabetically), the
        baseline first, then by elimination start. Columns:

        - ``runs`` R, ``successful_runs`` Sr, ``success_rate`` Sp = Sr / R, and its Wilson
          interval ``success_low``, ``success_high``;
        - ``convergence_value`` y_c, ``convergence_episode`` (K + 1 if the curve has not settled,
          see :func:`convergence_episode`) and its bootstrap interval
          ``convergence_episode_low``, ``_high``;
        - ``acceleration``: the convergence episode of the configuration's baseline in this
          frame divided by this one's (1.0 for the baseline itself); null without a baseline;
        - ``performance_index`` PI and ``sr_per_pi_x100`` (null when PI <= 0);
        - ``eliminated_per_robot``: mean over runs and robots of ``eliminated`` in the final
          episode; ``final_steps``: mean steps in the final episode (``y_K``);
        - ``excess_steps`` with its interval (null without a ``shortest_path`` column), and
          ``delta_excess``, the paired difference to the baseline, with its interval (null for a
          baseline, without a baseline, or when the baseline's runs have other seeds);
        - ``walled_runs``, the runs in which some robot is walled off at the end
        (docs/semantics.md#walled-off),
          with the Wilson interval of their share ``walled_low``, ``walled_high``: null unless
          the final episode's rows fill a ``walled_off`` column. A walled-off run fails; a run
          can also fail with its way open.

        A configuration's baseline is the one its ``baseline`` column names (the label of the
        same settings without elimination); a table without that column pairs each
        configuration with the one of its algorithm whose ``elimination_start`` is null.

    Raises
    ------
    ValueError
        A required column is missing, a configuration has several algorithms or elimination
        starts, an algorithm has several baselines (without a ``baseline`` column), or the runs
        of a configuration end at different episodes.
    """
    statistics = _resolve_statistics(
        statistics,
        rel_tol=rel_tol,
        abs_tol=abs_tol,
        window=window,
        confidence=confidence,
        resamples=resamples,
    )
    needed = (
        "config",
        "algorithm",
        "elimination_start",
        *CURVE_COLUMNS,
        "reached_goal",
        "eliminated",
    )
    require_columns(episodes, needed, what="summarize")
    # Optional columns count only when filled (a hand-made table may leave them null).
    optional = [
        name
        for name in ("baseline", "seed", "shortest_path")
        if name in episodes.columns and episodes[name].null_count() == 0
    ]
    # Filled on the last episode only (docs/semantics.md#walled-off): whether it is, is judged per
    # configuration.
    if "walled_off" in episodes.columns:
        optional.append("walled_off")
    options = {
        "confidence": statistics.confidence,
        "resamples": statistics.resamples,
        "seed": statistics.seed,
    }
    columns = list(dict.fromkeys((*needed, *optional)))
    parts = split_by_config(episodes.select(columns))
    rows, excess = _summarize_configs(parts, statistics, last=last, options=options)
    by_config = {row["config"]: row for row in rows}
    baselines = _baselines(rows, parts if "baseline" in optional else None)
    for row in rows:
        baseline = baselines.get(row["config"])
        base = by_config.get(baseline) if baseline is not None else None
        row["acceleration"] = (
            None
            if base is None
            else acceleration_factor(base["convergence_episode"], row["convergence_episode"])
        )
        row.update(_paired_difference(excess[row["config"]], excess, base, row, options))
    rows.sort(key=_summary_order)
    return pl.DataFrame(rows, schema=SUMMARY_SCHEMA)


def _resolve_statistics(statistics: Statistics | None, **given: float | int | None) -> Statistics:
    """``statistics`` (None: the defaults) with each shorthand of :func:`summarize` that is given
    (not None) in its field; given tolerances are checked first."""
    rel_tol, abs_tol = given["rel_tol"], given["abs_tol"]
    if rel_tol is not None or abs_tol is not None:
        check_tolerances(rel_tol=rel_tol or 0.0, abs_tol=abs_tol or 0.0)
    return replace(
        Statistics() if statistics is None else statistics,
        **{name: value for name, value in given.items() if value is not None},
    )


def _summarize_configs(
    parts: dict[str, pl.DataFrame], statistics: Statistics, *, last: int, options: dict
) -> tuple[list[dict[str, object]], dict[str, dict[str, np.ndarray] | None]]:
    """Each configuration's row without the baseline's columns, in the order of the configs'
    names, and config -> its per-run excess (:func:`_summarize_config`); ``parts``: config -> its
    rows, ``options``: the intervals' confidence, resamples and seed."""
    rows, excess = [], {}
    for config in sorted(parts):
        frame = parts[config]
        algorithms = frame["algorithm"].unique().to_list()
        starts = frame["elimination_start"].unique().to_list()
        if len(algorithms) != 1 or len(starts) != 1:
            raise ValueError(
                f"summarize: configuration {config!r} mixes algorithms {sorted(algorithms)} or "
                f"elimination starts {starts}; each configuration needs exactly one of each"
            )
        row, excess[config] = _summarize_config(
            frame,
            config=config,
            algorithm=algorithms[0],
            elimination_start=starts[0],
            rel_tol=statistics.rel_tol,
            abs_tol=statistics.abs_tol,
            last=last,
            window=statistics.window,
            **options,
        )
        rows.append(row)
    return rows, excess


def split_by_config(episodes: pl.DataFrame) -> dict[str, pl.DataFrame]:
    """config -> its rows, split once (filtering per configuration would scan the whole table for
    each). Where every configuration's rows are contiguous, as in an experiment's table, the parts
    are slices, which share the table's memory; a partition would copy the whole table
    (docs/performance.md)."""
    spans = (
        episodes.select("config")
        .with_row_index("row")
        .group_by("config", maintain_order=True)
        .agg(first=pl.col("row").min(), last=pl.col("row").max(), rows=pl.len())
    )
    if (spans["last"] - spans["first"] + 1 == spans["rows"]).all():
        return {config: episodes.slice(first, rows) for config, first, _, rows in spans.iter_rows()}
    parts = episodes.partition_by("config", as_dict=True, maintain_order=True)
    return {key[0]: part for key, part in parts.items()}


def _baselines(rows: list[dict], parts: dict[str, pl.DataFrame] | None) -> dict[str, str]:
    """config -> the config of its baseline (a baseline is its own): from each configuration's
    ``baseline`` column when ``parts`` (config -> its rows) has one, else by algorithm."""
    present = {row["config"] for row in rows}
    if parts is not None:
        pairs = [
            (config, baseline)
            for config, part in parts.items()
            for baseline in part.get_column("baseline").unique(maintain_order=True).to_list()
        ]
        return {config: baseline for config, baseline in pairs if baseline in present}
    per_algorithm: dict[str, str] = {}
    for row in rows:
        if row["elimination_start"] is None:
            if row["algorithm"] in per_algorithm:
                raise ValueError(
                    f"summarize: algorithm {row['algorithm']!r} has several baselines "
                    "(configurations with a null elimination_start)"
                )
            per_algorithm[row["algorithm"]] = row["config"]
    return {
        row["config"]: per_algorithm[row["algorithm"]]
        for row in rows
        if row["algorithm"] in per_algorithm
    }


def _paired_difference(runs: dict | None, excess: dict, base: dict | None, row: dict, options):
    """The ``delta_excess`` columns of ``row`` against its baseline row ``base``."""
    empty = {"delta_excess": None, "delta_excess_low": None, "delta_excess_high": None}
    if runs is None or base is None or base["config"] == row["config"]:
        return empty
    reference = excess[base["config"]]
    if reference is None or not np.array_equal(runs["seed"], reference["seed"]):
        return empty
    low, high = paired_difference_interval(runs["excess"], reference["excess"], **options)
    delta = float(np.mean(runs["excess"] - reference["excess"]))
    return {"delta_excess": delta, "delta_excess_low": low, "delta_excess_high": high}


def _summarize_config(
    episodes: pl.DataFrame,
    *,
    config: str,
    algorithm: str,
    elimination_start: int | None,
    rel_tol: float,
    abs_tol: float,
    last: int,
    window: int,
    confidence: float,
    resamples: int,
    seed: int,
) -> tuple[dict[str, object], dict[str, np.ndarray] | None]:
    """One summary row (without the columns that need the baseline's row), and the per-run
    excess (``run``, ``seed``, ``excess`` arrays) when the table has ``shortest_path``.

    Every column comes from one aggregation of the configuration's rows per (run, episode)
    (:func:`_run_episode_sums`), not from a pass of its own over them: one pass over the rows
    instead of one per column (docs/performance.md). The sums are of whole numbers, so each
    mean (sum / rows) is the same float as the mean over the rows that :func:`learning_curve`,
    :func:`successful_runs` and :func:`run_excess` compute."""
    options = {"confidence": confidence, "resamples": resamples, "seed": seed}
    sums = _run_episode_sums(episodes)
    runs, robots = sums.steps.shape[0], sums.robots
    episode_numbers, curve = sums.episodes.tolist(), sums.curve().tolist()
    successful = int(sums.success[:, -1].sum())
    performance = values_performance_index(curve, last=last)
    success_low, success_high = wilson_interval(successful, runs, confidence=confidence)
    convergence_low, convergence_high = convergence_episode_interval(
        sums.steps, robots, rel_tol=rel_tol, abs_tol=abs_tol, last=last, **options
    )
    final_rows = runs * robots
    walled = {"walled_runs": None, "walled_low": None, "walled_high": None}
    if sums.walled is not None:
        walled_count = int(sums.walled.sum())
        low, high = wilson_interval(walled_count, runs, confidence=confidence)
        walled = {"walled_runs": walled_count, "walled_low": low, "walled_high": high}
    row = {
        "config": config,
        "algorithm": algorithm,
        "elimination_start": elimination_start,
        "runs": runs,
        "successful_runs": successful,
        "success_rate": successful / runs,
        "convergence_value": tail_mean(curve, last=last),
        "convergence_episode": settled_from(
            episode_numbers, curve, rel_tol=rel_tol, abs_tol=abs_tol, last=last
        ),
        "acceleration": None,
        "performance_index": performance,
        "sr_per_pi_x100": sr_per_pi_x100(successful, performance),
        "eliminated_per_robot": float(sums.final_eliminated) / final_rows,
        "final_steps": float(sums.steps[:, -1].sum()) / final_rows,
        "success_low": success_low,
        "success_high": success_high,
        "convergence_episode_low": convergence_low,
        "convergence_episode_high": convergence_high,
        "excess_steps": None,
        "excess_steps_low": None,
        "excess_steps_high": None,
        **walled,
    }
    if sums.excess is None:
        return row, None
    if sums.seeds is None and "seed" in episodes.columns:  # a run of several seeds: by rows
        excess = run_excess(episodes, window=window)
        values, seeds = excess["excess"].to_numpy(), excess["seed"].to_numpy()
    else:
        inside = sums.episodes <= window
        values = sums.excess[:, inside].sum(axis=1) / (robots * int(inside.sum()))
        seeds = sums.seeds if sums.seeds is not None else sums.runs
    low, high = mean_interval(values, **options)
    row.update(excess_steps=float(values.mean()), excess_steps_low=low, excess_steps_high=high)
    return row, {"excess": values, "seed": seeds}


@dataclass(frozen=True)
class _RunEpisodeSums:
    """One configuration's rows summed per (run, episode): ``(runs, K)`` arrays, runs and
    episodes in increasing order."""

    runs: np.ndarray
    episodes: np.ndarray
    robots: int
    steps: np.ndarray
    """Steps summed over each run's robots."""
    success: np.ndarray
    """Whether every robot reached the goal (a null counts as not)."""
    final_eliminated: int
    """``eliminated`` summed over the final episode's rows."""
    excess: np.ndarray | None
    """``steps - shortest_path`` summed over the robots; None without ``shortest_path``."""
    seeds: np.ndarray | None
    """Each run's seed; None without a ``seed`` column or where a run has several."""
    walled: np.ndarray | None
    """Per run, whether some robot is walled off in the final episode; None unless the final
    episode's rows fill ``walled_off``."""

    def curve(self) -> np.ndarray:
        """``y_i``, the mean of ``steps`` over every (run, robot) row of each episode."""
        return self.steps.sum(axis=0) / (self.steps.shape[0] * self.robots)


def _run_episode_sums(episodes: pl.DataFrame) -> _RunEpisodeSums:
    """:class:`_RunEpisodeSums` of one configuration's rows, after the checks the row-wise
    functions make: every run ends at the same episode, and has the same robots in each."""
    columns = episodes.columns
    if episodes.is_empty():
        raise ValueError("successful_runs: the episodes table is empty")
    sums = run_episode_sums(episodes)
    run, episode = sums["run"].to_numpy(), sums["episode"].to_numpy()
    # Runs that end early (the message of successful_runs, which judges the final episode).
    starts = np.flatnonzero(np.r_[True, run[1:] != run[:-1]])
    ends = episode[np.r_[starts[1:], len(run)] - 1]
    final = int(ends.max())
    short = np.flatnonzero(ends != final)
    if len(short):
        raise ValueError(
            f"successful_runs: {len(short)} run(s) end before episode {final} (run "
            f"{run[starts[short[0]]]} ends at episode {ends[short[0]]}); every run of a "
            "configuration must have the same number of episodes"
        )
    n_runs = len(starts)
    robots = sums["rows"].unique().to_list()
    if len(robots) != 1 or sums.height % n_runs:
        raise ValueError(
            "summarize: every run must have the same robots in every episode (a rectangular "
            "table of runs x episodes x robots)"
        )

    def grid(name: str) -> np.ndarray:
        return sums[name].to_numpy().reshape(n_runs, -1)

    seeds = None
    if "seed" in columns and int(sums["seeds"].max()) == 1:
        seed_grid = grid("seed")
        if (seed_grid == seed_grid[:, :1]).all():
            seeds = seed_grid[:, 0]
    walled = None
    if "walled_off" in columns and int(grid("walled_nulls")[:, -1].sum()) == 0:
        walled = grid("walled")[:, -1]
    return _RunEpisodeSums(
        runs=run[starts],
        episodes=episode[: sums.height // n_runs],
        robots=int(robots[0]),
        steps=grid("steps"),
        success=grid("success"),
        final_eliminated=int(grid("eliminated")[:, -1].sum()),
        excess=grid("excess") if "shortest_path" in columns else None,
        seeds=seeds,
        walled=walled,
    )


def run_episode_sums(episodes: pl.DataFrame) -> pl.DataFrame:
    """One configuration's rows summed per (run, episode), sorted by run and episode: ``rows``
    (robots), ``steps`` and, where the table has their columns, ``success`` (every robot
    reached the goal; a null counts as not), ``eliminated``, ``excess`` (``steps -
    shortest_path``), ``seed`` (the first) with ``seeds`` (how many differ), ``walled`` (some
    robot walled off) with ``walled_nulls``.

    The summary and Figure 6 start from these sums instead of passes of their own over the
    rows. Where the rows come as an experiment writes them, the sums are a reshape
    (:func:`_sums_of_ordered_rows`), else a group-by; the values are the same.
    """
    sums = _sums_of_ordered_rows(episodes)
    if sums is not None:
        return sums
    columns = episodes.columns
    aggregations = [pl.len().alias("rows"), pl.col("steps").sum().alias("steps")]
    if "reached_goal" in columns:
        aggregations.append(pl.col("reached_goal").fill_null(False).all().alias("success"))
    if "eliminated" in columns:
        aggregations.append(pl.col("eliminated").sum().alias("eliminated"))
    if "shortest_path" in columns:
        aggregations.append((pl.col("steps") - pl.col("shortest_path")).sum().alias("excess"))
    if "seed" in columns:
        aggregations += [pl.col("seed").first(), pl.col("seed").n_unique().alias("seeds")]
    if "walled_off" in columns:
        aggregations += [
            pl.col("walled_off").any().alias("walled"),
            pl.col("walled_off").null_count().alias("walled_nulls"),
        ]
    return episodes.group_by("run", "episode").agg(aggregations).sort("run", "episode")


def _sums_of_ordered_rows(episodes: pl.DataFrame) -> pl.DataFrame | None:
    """:func:`run_episode_sums` by reshaping, where the rows come in blocks of one (run,
    episode) each, the same number of robots in every block, the blocks in increasing (run,
    episode) order: as an experiment's table has them (sorted by run and episode, robots in
    their order). None for any other order."""
    if episodes.is_empty():
        return None
    run, episode = episodes["run"].to_numpy(), episodes["episode"].to_numpy()
    boundaries = np.flatnonzero((run[1:] != run[:-1]) | (episode[1:] != episode[:-1])) + 1
    robots = int(boundaries[0]) if len(boundaries) else len(run)
    if len(run) % robots or not np.array_equal(boundaries, np.arange(robots, len(run), robots)):
        return None
    first_run, first_episode = run[::robots], episode[::robots]
    ordered = (first_run[1:] > first_run[:-1]) | (
        (first_run[1:] == first_run[:-1]) & (first_episode[1:] > first_episode[:-1])
    )
    if not ordered.all():
        return None

    def blocks(values: pl.Series | pl.Expr) -> np.ndarray:
        return episodes.select(values).to_series().to_numpy().reshape(-1, robots)

    steps = blocks(pl.col("steps"))
    columns = {
        "run": first_run,
        "episode": first_episode,
        "rows": np.full(len(first_run), robots, dtype=np.uint32),
        "steps": steps.sum(axis=1),
    }
    names = episodes.columns
    if "reached_goal" in names:
        columns["success"] = blocks(pl.col("reached_goal").fill_null(False)).all(axis=1)
    if "eliminated" in names:
        columns["eliminated"] = blocks(pl.col("eliminated")).sum(axis=1)
    if "shortest_path" in names:
        columns["excess"] = (steps - blocks(pl.col("shortest_path"))).sum(axis=1)
    if "seed" in names:
        seeds = blocks(pl.col("seed"))
        columns["seed"] = seeds[:, 0]
        columns["seeds"] = np.where((seeds == seeds[:, :1]).all(axis=1), 1, 2)
    if "walled_off" in names:
        columns["walled"] = blocks(pl.col("walled_off").fill_null(False)).any(axis=1)
        columns["walled_nulls"] = blocks(pl.col("walled_off").is_null()).sum(axis=1)
    return pl.DataFrame(columns)


def _summary_order(row: dict[str, object]) -> tuple[object, ...]:
    algorithm = row["algorithm"]
    order = list(ALGORITHMS)
    rank = order.index(algorithm) if algorithm in order else len(order)
    start = row["elimination_start"]
    return (rank, algorithm, start is not None, start or 0, row["config"])
