"""SuperSuit's vectorising wrappers take ``finished="absorb"`` + ``one_hot`` as it is (no torch)."""

from __future__ import annotations

import numpy as np
import supersuit as ss

from ose_marl.envs import grid_navigation_v0
from ose_marl.envs.core import Action

E, W, STAY = int(Action.E), int(Action.W), int(Action.STAY)


def test_markov_vector_env_steps_robots_as_slots_and_resets_when_all_are_done() -> None:
    vec_env = ss.pettingzoo_env_to_vec_env_v1(
        grid_navigation_v0.parallel_env(map="0G1", obs_type="one_hot", finished="absorb")
    )
    assert vec_env.num_envs == 2
    observations, _ = vec_env.reset(seed=0)
    assert observations.tolist() == [[1, 0, 0], [0, 0, 1]]

    # robot_0 enters the goal and rests there; robot_1 waits.
    observations, rewards, terminations, truncations, infos = vec_env.step(np.array([E, STAY]))
    assert observations.tolist() == [[0, 1, 0], [0, 0, 1]]
    assert rewards.tolist() == [10.0, -1.0]
    assert terminations.tolist() == truncations.tolist() == [0, 0]
    assert [info["active"] for info in infos] == [False, True]

    # robot_1 follows; the episode ends for both at once and the vector env resets itself.
    observations, rewards, terminations, truncations, infos = vec_env.step(np.array([W, W]))
    assert rewards.tolist() == [0.0, 10.0]
    assert terminations.tolist() == [1, 1] and truncations.tolist() == [0, 0]
    assert [info["terminal_observation"].tolist() for info in infos] == [[0, 1, 0], [0, 1, 0]]
    assert observations.tolist() == [[1, 0, 0], [0, 0, 1]]


def test_concatenated_copies_run_whole_episodes_on_the_paper_map() -> None:
    copies, robots, max_cycles = 2, 3, 40
    vec_env = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(
            grid_navigation_v0.parallel_env(
                obs_type="one_hot", finished="absorb", max_cycles=max_cycles
            )
        ),
        copies,
        base_class="gymnasium",
    )
    assert vec_env.num_envs == copies * robots
    observations, _ = vec_env.reset(seed=0)
    assert observations.shape == (copies * robots, 100) and observations.dtype == np.float32
    rng = np.random.default_rng(0)
    lengths = np.zeros(copies, dtype=int)  # steps into the current episode, per copy
    episodes_ended = 0
    for _ in range(3 * max_cycles):
        actions = rng.integers(0, 5, size=copies * robots)
        observations, rewards, terminations, truncations, _ = vec_env.step(actions)
        lengths += 1
        assert observations.sum(axis=1).tolist() == [1.0] * (copies * robots)
        assert set(rewards.tolist()) <= {-2.0, -1.0, 0.0, 10.0}
        terminated = terminations.reshape(copies, robots).astype(bool)
        truncated = truncations.reshape(copies, robots).astype(bool)
        done = terminated | truncated
        # A copy's robots end their episode together (absorb): at max_cycles, or earlier only
        # when every one of them reached the goal.
        assert (done.all(axis=1) == done.any(axis=1)).all()
        for copy in np.flatnonzero(done.all(axis=1)):
            assert lengths[copy] == max_cycles or terminated[copy].all()
            lengths[copy] = 0
            episodes_ended += 1
    assert (lengths < max_cycles).all()
    assert episodes_ended >= 3 * copies
