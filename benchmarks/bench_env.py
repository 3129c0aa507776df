"""Throughput of the grid-navigation env: parallel steps per second with random actions.

Usage::

    python benchmarks/bench_env.py [--map paper] [--steps 200000] [--repeats 5] [--seed 0]

Random actions are drawn before the clock starts, so the figure measures the environment (the
collision rule, rewards and the PettingZoo dicts), not the random number generator. Episodes run
to their natural end (goal or ``max_cycles``) and the time of every ``reset`` is included. The
first call of the numba rule compiles it, so a warm-up runs before timing. The best of
``--repeats`` timings is reported, with the machine it ran on.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from machine import describe_machine

from ose_marl.envs import grid_navigation_v0


def run(env: grid_navigation_v0.raw_env, joint_actions: list[dict[str, int]]) -> float:
    """Seconds for ``len(joint_actions)`` steps, resetting whenever the episode ends."""
    env.reset()
    everyone = len(env.possible_agents)
    start = time.perf_counter()
    for actions in joint_actions:
        if not env.agents:
            env.reset()
        if len(env.agents) != everyone:
            actions = {agent: actions[agent] for agent in env.agents}
        env.step(actions)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--map", default="paper", help="built-in map name, path or map text")
    parser.add_argument("--steps", type=int, default=200_000, help="timed steps per repeat")
    parser.add_argument("--repeats", type=int, default=5, help="timings; the best is reported")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    args = parser.parse_args()

    env = grid_navigation_v0.parallel_env(map=args.map)
    rng = np.random.default_rng(args.seed)
    table = rng.integers(0, 5, size=(args.steps, len(env.possible_agents))).tolist()
    joint_actions = [dict(zip(env.possible_agents, row, strict=True)) for row in table]

    run(env, joint_actions[:2_000])
    seconds = min(run(env, joint_actions) for _ in range(args.repeats))
    print(
        f"map {env.grid_map.name!r} ({env.grid_map.height} x {env.grid_map.width}, "
        f"{env.grid_map.n_robots} robots), random actions, one process"
    )
    print(
        f"{args.steps / seconds:,.0f} parallel steps/s (best of {args.repeats} x "
        f"{args.steps:,} steps)"
    )
    print(f"machine: {describe_machine()}, numpy {np.__version__}")


if __name__ == "__main__":
    main()
