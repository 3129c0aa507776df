"""Hand-made per-episode tables with the exact schema of ``ose_marl.tables.EXPERIMENT_SCHEMA``."""

from __future__ import annotations

from collections.abc import Sequence

import polars as pl

from ose_marl.tables import EXPERIMENT_SCHEMA


def config_frame(
    config: str,
    algorithm: str,
    elimination_start: int | None,
    steps: Sequence[Sequence[Sequence[int]]],
    *,
    reached_goal: Sequence[Sequence[Sequence[bool]]] | None = None,
    eliminated: Sequence[Sequence[Sequence[int]]] | None = None,
    shortest_path: Sequence[int] | None = None,
    baseline: str | None = None,
) -> pl.DataFrame:
    """The rows of one configuration from ``steps[run][episode - 1][robot]``.

    ``reached_goal`` defaults to ``steps < 500`` and ``eliminated`` to 0 (same nesting);
    ``shortest_path`` (one per robot) and ``baseline`` (a label) to null.
    """
    rows = []
    for run, run_steps in enumerate(steps):
        for episode_index, episode_steps in enumerate(run_steps):
            for robot, robot_steps in enumerate(episode_steps):
                reached = (
                    robot_steps < 500
                    if reached_goal is None
                    else reached_goal[run][episode_index][robot]
                )
                rows.append(
                    {
                        "config": config,
                        "algorithm": algorithm,
                        "elimination_start": elimination_start,
                        "run": run,
                        "seed": 1000 + run,
                        "episode": episode_index + 1,
                        "robot": f"robot_{robot}",
                        "steps": robot_steps,
                        "return": 10.0 - (robot_steps - 1) if reached else -float(robot_steps),
                        "reached_goal": reached,
                        "bumps": 0,
                        "epsilon": 0.5 / (episode_index + 1),
                        "threshold": None if elimination_start is None else 1.0,
                        "eliminated": (
                            0 if eliminated is None else eliminated[run][episode_index][robot]
                        ),
                        "insignificant": 0,
                        "baseline": baseline,
                        "shortest_path": None if shortest_path is None else shortest_path[robot],
                    }
                )
    return pl.DataFrame(rows, schema=EXPERIMENT_SCHEMA)


def curve_frame(
    config: str,
    algorithm: str,
    elimination_start: int | None,
    curve: Sequence[int],
    *,
    runs: int = 2,
    robots: int = 3,
) -> pl.DataFrame:
    """A configuration whose every run and robot takes ``curve[i]`` steps in episode ``i + 1``,
    so its learning curve is exactly ``curve``."""
    steps = [[[value] * robots for value in curve] for _ in range(runs)]
    return config_frame(config, algorithm, elimination_start, steps)
