"""The fast engine: many independent runs of one configuration in one compiled loop.

It is the same algorithm as :func:`ose_marl.learning.training.train`, not an approximation: its
kernel (:mod:`ose_marl.learning.kernel`) calls the environment's collision rule
(:func:`ose_marl.envs.core.resolve_moves_into`, which :func:`ose_marl.envs.core.resolve_moves`
wraps, and :func:`ose_marl.envs.core.step_reward`) and, for every robot, the episode protocol of
:mod:`ose_marl.learning.episode` that :class:`ose_marl.learning.learners.Learner` calls too (every
per-step and end-of-episode decision). Every robot draws from its own generator in the same order as
through PettingZoo, and the schedules (epsilon, elimination on/off, threshold) come from the same
config methods. ``tests/test_engine_equivalence.py`` checks that both paths give identical tables.

Like the environment, the engine simulates the world, so it reads the map; the learning kernels
inside it still see only the grid geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import polars as pl

from ose_marl.config import TrainConfig
from ose_marl.envs.core import action_targets as make_action_targets
from ose_marl.envs.core import neighbours as make_neighbours
from ose_marl.learning.episode import (
    BUMPS,
    ELIMINATED,
    INSIGNIFICANT,
    REACHED,
    RETURN,
    STEPS,
    TALLY_SIZE,
)
from ose_marl.learning.kernel import Keep, Schedules, World, compile_kernel, run_runs
from ose_marl.learning.kernel_cache import kernel_fingerprint, tolerate_stale_index
from ose_marl.learning.memory import check_batch_memory
from ose_marl.learning.rng import robot_states
from ose_marl.learning.rules import rule_params
from ose_marl.learning.td import td_params, trace_capacity
from ose_marl.tables import RUN_SCHEMA


@dataclass
class BatchResult:
    """Per-episode arrays of ``n_runs`` runs: ``(n_runs, episodes, n_robots)`` unless noted."""

    config: TrainConfig
    seeds: np.ndarray  # (n_runs,)
    agents: tuple[str, ...]
    tally: np.ndarray  # (n_runs, episodes, n_robots, TALLY_SIZE), see ose_marl.learning.episode
    epsilon: np.ndarray  # (episodes,)
    threshold: np.ndarray  # (episodes,), nan without elimination
    q: np.ndarray | None  # (n_runs, n_robots, n_states, n_actions), final; None unless kept
    eliminated_at: np.ndarray | None
    """(n_runs, n_robots, n_states) int64: the episode after which each state was eliminated, 0
    if never; None unless kept (``keep_tables`` or ``keep_eliminations``)."""
    eliminated_by: np.ndarray
    """(n_runs, n_robots, n_states) int8, always kept: why each state is in the final eliminated
    set: 0 not, else the code of the rule that put it there (:mod:`ose_marl.elimination_rules`:
    1 OSE, 2 dead-end filling, 3 path-bound elimination)."""

    @property
    def steps(self) -> np.ndarray:
        return self.tally[..., STEPS].astype(np.int64)

    @property
    def reached(self) -> np.ndarray:
        return self.tally[..., REACHED] > 0

    @property
    def eliminated(self) -> np.ndarray:
        """States in each robot's eliminated set after each episode."""
        return self.tally[..., ELIMINATED].astype(np.int64)

    @property
    def eliminated_mask(self) -> np.ndarray | None:
        """(n_runs, n_robots, n_states) bool: the final eliminated sets; None unless kept."""
        return None if self.eliminated_at is None else self.eliminated_at > 0

    @property
    def final_eliminated(self) -> np.ndarray:
        """(n_runs, n_robots, n_states) bool: the final eliminated sets, always kept."""
        return self.eliminated_by > 0

    def table(self) -> pl.DataFrame:
        """The long table, one row per (run, episode, robot), columns ``run, seed`` + train's."""
        n_runs, n_episodes, n_robots = self.tally.shape[:3]
        shape = (n_runs, n_episodes, n_robots)
        run = np.broadcast_to(np.arange(n_runs)[:, None, None], shape).ravel()
        episode = np.broadcast_to(np.arange(1, n_episodes + 1)[None, :, None], shape).ravel()
        robot = np.broadcast_to(np.arange(n_robots)[None, None, :], shape).ravel()
        threshold = np.broadcast_to(self.threshold[None, :, None], shape).ravel()
        tally = self.tally.reshape(-1, TALLY_SIZE)
        frame = pl.DataFrame(
            {
                "run": run.astype(np.int64),
                "seed": self.seeds[run].astype(np.int64),
                "episode": episode.astype(np.int64),
                # Gathered from the robots' names: far cheaper than converting a numpy str array.
                "robot": pl.Series(self.agents, dtype=pl.String).gather(robot),
                "steps": tally[:, STEPS].astype(np.int64),
                "return": tally[:, RETURN],
                "reached_goal": tally[:, REACHED] > 0,
                "bumps": tally[:, BUMPS].astype(np.int64),
                "epsilon": np.broadcast_to(self.epsilon[None, :, None], shape).ravel(),
                "threshold": pl.Series(threshold).fill_nan(None),
                "eliminated": tally[:, ELIMINATED].astype(np.int64),
                "insignificant": tally[:, INSIGNIFICANT].astype(np.int64),
            }
        )
        return frame.cast({"run": pl.Int64, "seed": pl.Int64, **RUN_SCHEMA})


#: The engine's compiled kernel (:func:`ose_marl.learning.kernel.compile_kernel`).
_run_range = tolerate_stale_index(compile_kernel(kernel_fingerprint()))


#: Largest seed of a run: its generators' seed is a signed 64-bit integer.
MAX_RUN_SEED = 2**63 - 1


def world_arrays(config: TrainConfig) -> World:
    """The :class:`World` of ``config``: its map's arrays, the geometry of its connectivity."""
    world = config.map
    height, width = world.height, world.width
    return World(
        np.ascontiguousarray(world.obstacle),
        np.ascontiguousarray(world.goal),
        np.ascontiguousarray(world.starts, dtype=np.int64),
        make_action_targets(height, width),
        make_neighbours(height, width, config.elimination.connectivity),
        np.array(config.rewards, dtype=np.float64),
        int(config.max_cycles),
    )


def check_seeds(seeds) -> np.ndarray:
    """``seeds`` as an int64 array, after checking that each is an integer in [0, 2^63 - 1]:
    a float (``1.5``, ``2.0``), a bool or a string is refused, not rounded."""
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise TypeError(f"seeds must be a sequence of integers, got {seeds!r}")
    values = seeds.reshape(-1).tolist() if isinstance(seeds, np.ndarray) else list(seeds)
    for index, seed in enumerate(values):
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
            raise TypeError(
                f"seeds[{index}]={seed!r} is not an integer (seeds must be integers in "
                f"[0, 2^63 - 1])"
            )
        if not 0 <= seed <= MAX_RUN_SEED:
            raise ValueError(
                f"seeds[{index}]={seed!r} is out of range: must be an integer in [0, 2^63 - 1]"
            )
    return np.array([int(seed) for seed in values], dtype=np.int64)


def run_batch(
    config: TrainConfig,
    seeds,
    *,
    threads: int | None = None,
    keep_tables: bool = True,
    keep_eliminations: bool = False,
) -> BatchResult:
    """Run ``config`` once per seed (run i is exactly ``train(config.with_seed(seeds[i]))``).

    Runs are spread over ``threads`` threads (default: numba's, all cores); they are independent,
    so the result does not depend on the thread count. ``keep_tables=False`` leaves out the final
    Q tables and elimination episodes, whose size grows with runs x robots x states;
    ``keep_eliminations=True`` keeps the elimination episodes all the same (a fifth of the Q
    tables' size), for callers that need the eliminated sets but not the values.

    Memory besides the outputs: every run being computed (one per thread) holds its robots' Q
    tables and masks, and an eligibility trace of :func:`ose_marl.learning.td.trace_capacity`
    entries per robot, which pruning keeps independent of the world's size.
    """
    if threads is not None and (
        not isinstance(threads, int) or isinstance(threads, bool) or threads < 1
    ):
        raise ValueError(f"threads={threads!r} is out of range: must be an integer >= 1")
    if not isinstance(config, TrainConfig):
        raise TypeError(
            f"config must be a TrainConfig, got {type(config).__name__} (build one with "
            "TrainConfig(...) or TrainConfig.from_dict(...))"
        )
    seeds = check_seeds(seeds)
    world = world_arrays(config)
    n_robots = len(world.starts)
    rng_states = (
        np.stack([robot_states(int(seed), n_robots) for seed in seeds])
        if len(seeds)
        else np.zeros((0, n_robots, 4), dtype=np.uint64)
    )
    episodes = range(1, config.episodes + 1)
    elimination = config.elimination
    epsilons = np.array([config.learner.epsilon(k) for k in episodes], dtype=np.float64)
    active = np.array([elimination.active(k) for k in episodes], dtype=np.bool_)
    thresholds = np.array([elimination.threshold(k) for k in episodes], dtype=np.float64)
    td = td_params(config.learner, config.elimination)
    keep_eliminations = keep_eliminations or keep_tables
    check_batch_memory(config, len(seeds), threads, keep_tables, keep_eliminations)
    # numba's thread count (all cores unless set_num_threads said otherwise) by default.
    n_threads = numba.get_num_threads() if threads is None else threads
    tally, q, eliminated_at, eliminated_by = run_runs(
        _run_range,
        world,
        Schedules(epsilons, active, thresholds),
        td,
        rule_params(elimination),
        rng_states,
        trace_capacity(*world.action_targets.shape, td),
        Keep(keep_tables, keep_eliminations),
        min(n_threads, numba.config.NUMBA_NUM_THREADS),
    )
    agents = tuple(f"robot_{i}" for i in range(n_robots))
    return BatchResult(
        config,
        seeds,
        agents,
        tally,
        epsilons,
        thresholds,
        q if keep_tables else None,
        eliminated_at if keep_eliminations else None,
        eliminated_by,
    )
