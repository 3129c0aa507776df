"""Training through the PettingZoo parallel API: one independent learner per robot.

``train(config)`` is the reference path: it talks to the environment only through the PettingZoo
API plus the grid geometry the environment exposes for learners. The fast engine
(:mod:`ose_marl.engine`) must give the same table for the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl

from envs.grid_navigation_v0 import parallel_env
from ose_marl.config import TrainConfig
from ose_marl.learners import Learner
from ose_marl.recording import Recorder, RunInfo
from ose_marl.rng import robot_states
from ose_marl.tables import RUN_SCHEMA


@dataclass
class TrainResult:
    """A finished run: its configuration, the learners as they ended, and the per-episode table."""

    config: TrainConfig
    learners: dict[str, Learner]
    episodes: pl.DataFrame


def make_learners(
    config: TrainConfig, agents: tuple[str, ...], action_targets, neighbours
) -> dict[str, Learner]:
    """One learner per robot, robot i's generator the i-th child of the run's SeedSequence."""
    states = robot_states(config.seed, len(agents))
    return {
        agent: Learner(config.learner, config.elimination, action_targets, neighbours, states[i])
        for i, agent in enumerate(agents)
    }


def episode_row(
    episode: int, robot: str, learner: Learner, steps: int, total: float, reached: bool, bumps: int
) -> dict[str, Any]:
    """One row of the per-episode table, read after the learner's end-of-episode update."""
    threshold = learner.threshold
    return {
        "episode": episode,
        "robot": robot,
        "steps": steps,
        "return": total,
        "reached_goal": reached,
        "bumps": bumps,
        "epsilon": learner.epsilon,
        "threshold": None if np.isnan(threshold) else threshold,
        "eliminated": int(learner.eliminated.sum()),
        "insignificant": int(np.count_nonzero(learner.insignificance)),
    }


def run_info(config: TrainConfig, env) -> RunInfo:
    """What a recorder is told about the run (the map is for drawing, never for learning)."""
    world = env.unwrapped.grid_map
    return RunInfo(
        run_name=config.run_name,
        config=config.to_dict(),
        agents=tuple(env.possible_agents),
        grid=world.cell_grid(),
        start_cells={agent: int(world.starts[i]) for i, agent in enumerate(env.possible_agents)},
        map_text=world.to_text(),
    )


def train(config: TrainConfig, recorder: Recorder | None = None) -> TrainResult:
    """Train one learner per robot for ``config.episodes`` episodes through the parallel API."""
    env = parallel_env(map=config.map, max_cycles=config.max_cycles, rewards=config.rewards)
    agents = tuple(env.possible_agents)
    geometry = env.unwrapped
    learners = make_learners(
        config,
        agents,
        geometry.action_targets,
        geometry.neighbours(config.elimination.connectivity),
    )
    rows: list[dict[str, Any]] = []
    global_step = 0
    completed = False
    if recorder is not None:
        recorder.on_run_start(run_info(config, env))
    try:
        for episode in range(1, config.episodes + 1):
            observations, _ = env.reset(seed=config.seed if episode == 1 else None)
            if recorder is not None:
                recorder.on_episode_start(episode, {a: int(observations[a]) for a in env.agents})
            actions = {a: learners[a].begin_episode(observations[a]) for a in env.agents}
            steps = dict.fromkeys(agents, 0)
            returns = dict.fromkeys(agents, 0.0)
            bumps = dict.fromkeys(agents, 0)
            reached = dict.fromkeys(agents, False)
            while env.agents:
                observations, rewards, terminations, truncations, infos = env.step(actions)
                global_step += 1
                if recorder is not None:
                    recorder.on_step(global_step, {a: int(observations[a]) for a in actions})
                next_actions = {}
                for agent in actions:
                    reward = rewards[agent]
                    steps[agent] += 1
                    returns[agent] += reward
                    bumps[agent] += infos[agent]["bumped"]
                    if terminations[agent]:
                        reached[agent] = True
                        learners[agent].end_episode(reward, observations[agent], terminated=True)
                    elif truncations[agent]:
                        learners[agent].end_episode(reward, observations[agent], terminated=False)
                    else:
                        next_actions[agent] = learners[agent].step(reward, observations[agent])
                actions = next_actions
            episode_rows = [
                episode_row(episode, a, learners[a], steps[a], returns[a], reached[a], bumps[a])
                for a in agents
            ]
            rows.extend(episode_rows)
            if recorder is not None:
                recorder.on_episode_end(episode, learners, episode_rows)
        completed = True
    finally:
        env.close()
        if recorder is not None:
            recorder.on_run_end(completed)
    return TrainResult(config, learners, pl.DataFrame(rows, schema=RUN_SCHEMA))
