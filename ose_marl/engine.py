"""The fast engine: many independent runs of one configuration in one compiled loop.

It is the same algorithm as :func:`ose_marl.training.train`, not an approximation: the loop below
calls the environment's collision rule (:func:`envs.core.resolve_moves_into`, which
:func:`envs.core.resolve_moves` wraps, and :func:`envs.core.step_reward`), the learners' kernels
(:mod:`ose_marl.td`) and OSE's kernel (:func:`ose_marl.elimination.eliminate_step`), and every robot draws from its own generator in
the same order as through PettingZoo. The schedules (epsilon, threshold) are computed by the same
config methods. ``tests/test_engine_equivalence.py`` checks that both paths give identical tables.

Like the environment, the engine simulates the world, so it reads the map; the learning kernels
inside it still see only the grid geometry.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
import polars as pl

import envs.core
import ose_marl.elimination
import ose_marl.rng
import ose_marl.td
from envs.core import action_targets as make_action_targets
from envs.core import neighbours as make_neighbours
from envs.core import resolve_moves_into, step_reward
from envs.maps import load_map
from ose_marl.config import TrainConfig
from ose_marl.elimination import eliminate_step
from ose_marl.learners import ALGORITHM_CODES
from ose_marl.rng import robot_states
from ose_marl.tables import RUN_SCHEMA
from ose_marl.td import clear_traces, select_action, td_step, td_update


def kernel_fingerprint() -> str:
    """A hash of the other source files whose compiled functions the engine's loop inlines."""
    digest = hashlib.sha256()
    for module in (envs.core, ose_marl.rng, ose_marl.td, ose_marl.elimination):
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()


@dataclass
class BatchResult:
    """Per-episode arrays of ``n_runs`` runs: ``(n_runs, episodes, n_robots)`` unless noted."""

    config: TrainConfig
    seeds: np.ndarray  # (n_runs,)
    agents: tuple[str, ...]
    steps: np.ndarray
    returns: np.ndarray
    reached: np.ndarray
    bumps: np.ndarray
    eliminated: np.ndarray
    insignificant: np.ndarray
    epsilon: np.ndarray  # (episodes,)
    threshold: np.ndarray  # (episodes,), nan without elimination
    q: np.ndarray  # (n_runs, n_robots, n_states, n_actions), final
    eliminated_mask: np.ndarray  # (n_runs, n_robots, n_states), final

    def episodes_frame(self) -> pl.DataFrame:
        """The long table, one row per (run, episode, robot), columns ``run, seed`` + train's."""
        n_runs, n_episodes, n_robots = self.steps.shape
        shape = (n_runs, n_episodes, n_robots)
        run = np.broadcast_to(np.arange(n_runs)[:, None, None], shape).ravel()
        episode = np.broadcast_to(np.arange(1, n_episodes + 1)[None, :, None], shape).ravel()
        robot = np.broadcast_to(np.arange(n_robots)[None, None, :], shape).ravel()
        threshold = np.broadcast_to(self.threshold[None, :, None], shape).ravel()
        frame = pl.DataFrame(
            {
                "run": run.astype(np.int64),
                "seed": self.seeds[run].astype(np.int64),
                "episode": episode.astype(np.int64),
                "robot": pl.Series(np.array(self.agents)[robot], dtype=pl.String),
                "steps": self.steps.ravel(),
                "return": self.returns.ravel(),
                "reached_goal": self.reached.ravel(),
                "bumps": self.bumps.ravel(),
                "epsilon": np.broadcast_to(self.epsilon[None, :, None], shape).ravel(),
                "threshold": pl.Series(threshold).fill_nan(None),
                "eliminated": self.eliminated.ravel(),
                "insignificant": self.insignificant.ravel(),
            }
        )
        return frame.cast({"run": pl.Int64, "seed": pl.Int64, **RUN_SCHEMA})


def _compile_run_batch(fingerprint: str):
    """The engine's kernel: runs in parallel (``prange``), each with its own arrays and generators.

    numba's on-disk cache tracks only this file, but the loop inlines kernels from four others; ``fingerprint`` (a hash of all of them, a closure variable, which
    numba puts in the cache key) makes an edit anywhere recompile instead of reusing stale code.
    """

    @numba.njit(cache=True, error_model="numpy", parallel=True)
    def run_batch_kernel(
        obstacle,
        goal,
        starts,
        action_targets,
        neighbours,
        rewards,
        max_cycles,
        epsilons,
        thresholds,
        elimination_from,
        mu,
        algorithm,
        alpha,
        gamma,
        lam,
        replacing,
        rng_states,
    ):
        fingerprint  # in numba's cache key: a changed kernel source recompiles this
        n_runs, n_robots = rng_states.shape[0], rng_states.shape[1]
        n_episodes = epsilons.shape[0]
        n_states, n_actions = action_targets.shape
        move_reward, goal_reward, bump_reward = rewards[0], rewards[1], rewards[2]

        out_steps = np.zeros((n_runs, n_episodes, n_robots), dtype=np.int64)
        out_returns = np.zeros((n_runs, n_episodes, n_robots))
        out_reached = np.zeros((n_runs, n_episodes, n_robots), dtype=np.bool_)
        out_bumps = np.zeros((n_runs, n_episodes, n_robots), dtype=np.int64)
        out_eliminated = np.zeros((n_runs, n_episodes, n_robots), dtype=np.int64)
        out_insignificant = np.zeros((n_runs, n_episodes, n_robots), dtype=np.int64)
        out_q = np.zeros((n_runs, n_robots, n_states, n_actions))
        out_mask = np.zeros((n_runs, n_robots, n_states), dtype=np.bool_)

        for run in numba.prange(n_runs):
            q = out_q[run]
            e = np.zeros((n_robots, n_states, n_actions))
            trace = np.zeros((n_robots, n_states * n_actions, 2), dtype=np.int64)
            trace_len = np.zeros((n_robots, 1), dtype=np.int64)
            in_trace = np.zeros((n_robots, n_states, n_actions), dtype=np.bool_)
            insignificance = np.zeros((n_robots, n_states))
            eliminated = out_mask[run]
            protected = np.zeros((n_robots, n_states), dtype=np.bool_)
            allowed = np.ones((n_robots, n_states, n_actions), dtype=np.bool_)
            states = rng_states[run]
            cells = np.empty(n_robots, dtype=np.int64)
            actions = np.empty(n_robots, dtype=np.int64)
            live = np.empty(n_robots, dtype=np.bool_)
            new_cells = np.empty(n_robots, dtype=np.int64)
            bumped = np.empty(n_robots, dtype=np.bool_)
            reached = np.empty(n_robots, dtype=np.bool_)
            target = np.empty(n_robots, dtype=np.int64)
            flags = np.empty((2, n_robots), dtype=np.bool_)

            for k in range(n_episodes):
                epsilon = epsilons[k]
                for i in range(n_robots):
                    cells[i] = starts[i]
                    live[i] = True
                    clear_traces(e[i], trace[i], trace_len[i], in_trace[i])
                    actions[i] = select_action(
                        q[i, cells[i]], allowed[i, cells[i]], epsilon, states[i]
                    )
                t = 0
                n_live = n_robots
                while n_live > 0:
                    resolve_moves_into(
                        cells,
                        actions,
                        live,
                        obstacle,
                        goal,
                        new_cells,
                        bumped,
                        reached,
                        target,
                        flags,
                    )
                    t += 1
                    for i in range(n_robots):
                        if not live[i]:
                            continue
                        reward = step_reward(
                            bumped[i], reached[i], move_reward, goal_reward, bump_reward
                        )
                        out_steps[run, k, i] += 1
                        out_returns[run, k, i] += reward
                        if bumped[i]:
                            out_bumps[run, k, i] += 1
                        if reached[i]:
                            td_update(
                                q[i],
                                e[i],
                                trace[i],
                                trace_len[i],
                                in_trace[i],
                                cells[i],
                                actions[i],
                                reward,
                                new_cells[i],
                                0,
                                True,
                                allowed[i],
                                algorithm,
                                alpha,
                                gamma,
                                lam,
                                replacing,
                            )
                            protected[i, new_cells[i]] = True
                            out_reached[run, k, i] = True
                            live[i] = False
                            n_live -= 1
                        else:
                            actions[i] = td_step(
                                q[i],
                                e[i],
                                trace[i],
                                trace_len[i],
                                in_trace[i],
                                cells[i],
                                actions[i],
                                reward,
                                new_cells[i],
                                allowed[i],
                                epsilon,
                                states[i],
                                algorithm,
                                alpha,
                                gamma,
                                lam,
                                replacing,
                            )
                            if t >= max_cycles:
                                live[i] = False
                                n_live -= 1
                        cells[i] = new_cells[i]
                for i in range(n_robots):
                    if k + 1 >= elimination_from:
                        eliminate_step(
                            q[i],
                            insignificance[i],
                            eliminated[i],
                            protected[i],
                            allowed[i],
                            neighbours,
                            action_targets,
                            thresholds[k],
                            mu,
                        )
                    out_eliminated[run, k, i] = eliminated[i].sum()
                    out_insignificant[run, k, i] = np.count_nonzero(insignificance[i])
        return (
            out_steps,
            out_returns,
            out_reached,
            out_bumps,
            out_eliminated,
            out_insignificant,
            out_q,
            out_mask,
        )

    return run_batch_kernel


_run_batch = _compile_run_batch(kernel_fingerprint())


def run_batch(config: TrainConfig, seeds, *, threads: int | None = None) -> BatchResult:
    """Run ``config`` once per seed (run i is exactly ``train(config.with_seed(seeds[i]))``).

    Runs are spread over ``threads`` threads (default: numba's, all cores); they are independent,
    so the result does not depend on the thread count.
    """
    if threads is not None and (not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads={threads!r} is out of range: must be an integer >= 1")
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    world = load_map(config.map)
    height, width = world.obstacle.shape
    targets = make_action_targets(height, width)
    neighbours = make_neighbours(height, width, config.elimination.connectivity)
    n_robots = world.n_robots
    rng_states = (
        np.stack([robot_states(int(seed), n_robots) for seed in seeds])
        if len(seeds)
        else (np.zeros((0, n_robots, 4), dtype=np.uint64))
    )
    episodes = np.arange(1, config.episodes + 1)
    epsilons = np.array([config.learner.epsilon(int(k)) for k in episodes], dtype=np.float64)
    thresholds = np.array(
        [config.elimination.threshold(int(k)) for k in episodes], dtype=np.float64
    )
    elimination = config.elimination
    # Sweeps run after episodes k >= p (SPEC 3.2); never when elimination is off.
    elimination_from = elimination.start if elimination.enabled else config.episodes + 1
    learner = config.learner
    previous_threads = numba.get_num_threads()
    if threads is not None:
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        arrays = _run_batch(
            np.ascontiguousarray(world.obstacle),
            np.ascontiguousarray(world.goal),
            np.ascontiguousarray(world.starts, dtype=np.int64),
            targets,
            neighbours,
            np.array(config.rewards, dtype=np.float64),
            config.max_cycles,
            epsilons,
            thresholds,
            elimination_from,
            float(elimination.mu),
            ALGORITHM_CODES[learner.algorithm],
            float(learner.alpha),
            float(learner.gamma),
            float(learner.lam),
            learner.traces == "replacing",
            rng_states,
        )
    finally:
        numba.set_num_threads(previous_threads)
    agents = tuple(f"robot_{i}" for i in range(n_robots))
    return BatchResult(config, seeds, agents, *arrays[:6], epsilons, thresholds, *arrays[6:])
