"""PettingZoo's own API checks on every built-in map, with warnings as errors."""

from __future__ import annotations

import functools
import types

import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

from envs import MAPS, grid_navigation_v0

MAP_NAMES = list(MAPS)


@pytest.fixture(params=MAP_NAMES)
def map_name(request: pytest.FixtureRequest) -> str:
    return request.param


def test_parallel_api(map_name: str) -> None:
    parallel_api_test(grid_navigation_v0.parallel_env(map=map_name), num_cycles=1000)


# PettingZoo's api_test assumes array observations; ours are numpy int64 scalars, the type
# Discrete(H * W).sample() returns and what a tabular learner indexes with.
@pytest.mark.filterwarnings("ignore:Observation is not a NumPy array:UserWarning")
def test_aec_api(map_name: str) -> None:
    api_test(grid_navigation_v0.env(map=map_name), num_cycles=1000)


def test_max_cycles(map_name: str) -> None:
    # max_cycles_test calls mod.parallel_env and mod.env; it needs episodes longer than its 4
    # steps, which holds on every built-in map (every start is >= 6 steps from the goal).
    module = types.SimpleNamespace(
        parallel_env=functools.partial(grid_navigation_v0.parallel_env, map=map_name),
        env=functools.partial(grid_navigation_v0.env, map=map_name),
    )
    max_cycles_test(module)


def test_render(map_name: str) -> None:
    def env_fn(render_mode: str) -> object:
        # render_test builds a "human" env only to read metadata["render_modes"]; this env has
        # no human mode (and refuses unknown modes), so that one probe gets the default.
        return grid_navigation_v0.env(
            map=map_name, render_mode=None if render_mode == "human" else render_mode
        )

    render_test(env_fn)


def test_seed(map_name: str) -> None:
    seed_test(functools.partial(grid_navigation_v0.env, map=map_name), num_cycles=500)


def test_parallel_seed(map_name: str) -> None:
    parallel_seed_test(functools.partial(grid_navigation_v0.parallel_env, map=map_name))


def test_state(map_name: str) -> None:
    state_test(grid_navigation_v0.env(map=map_name), grid_navigation_v0.parallel_env(map=map_name))
