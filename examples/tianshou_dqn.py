"""Tianshou: an independent DQN per robot through its PettingZoo interface, paper map.

Tianshou takes PettingZoo's AEC form (``grid_navigation_v0.env``), where the robots act one
after the other and the world steps after the last. ``finished="absorb"`` keeps Tianshou's
collector from ending the episode when the first robot reaches the goal, and ``one_hot`` gives
its ``Net`` a vector to take::

    pip install torch==2.13.0 && pip install -e '.[tianshou]'
    python examples/tianshou_dqn.py --steps 90000 --out results/examples/tianshou_dqn.csv
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from evaluate import LearningCurve
from tianshou.algorithm.modelfree.dqn import DQN, DiscreteQLearningPolicy
from tianshou.algorithm.multiagent.marl import MultiAgentOffPolicyAlgorithm
from tianshou.algorithm.optim import AdamOptimizerFactory
from tianshou.data import Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv, PettingZooEnv
from tianshou.utils.net.common import Net
from tianshou.utils.torch_utils import policy_within_training_step

from ose_marl.envs import grid_navigation_v0

ENV_OPTIONS = {"map": "paper", "obs_type": "one_hot", "finished": "absorb"}


def make_env() -> PettingZooEnv:
    return PettingZooEnv(grid_navigation_v0.env(**ENV_OPTIONS))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=90_000, help="robot-steps to train")
    parser.add_argument(
        "--eval-every", type=int, default=10_000, help="robot-steps between evaluations"
    )
    parser.add_argument("--envs", type=int, default=4, help="env copies collected in parallel")
    parser.add_argument(
        "--explore", type=int, default=40_000, help="robot-steps over which epsilon falls 1 -> 0.05"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/examples/tianshou_dqn.csv"))
    parser.add_argument("--force", action="store_true", help="overwrite --out")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)  # Tianshou's epsilon-greedy draws from numpy's global generator

    env = make_env()
    n_inputs = env.observation_space.shape[0]

    def robot_dqn() -> DQN:
        net = Net(state_shape=n_inputs, action_shape=env.action_space.n, hidden_sizes=[64, 64])
        policy = DiscreteQLearningPolicy(
            model=net,
            action_space=env.action_space,
            observation_space=env.observation_space,
            # Tianshou 2.1 flags only the multi-agent policy as training, never the robots'
            # own: they explore with eps_inference, so that is the exploration rate here.
            eps_inference=1.0,
        )
        return DQN(
            policy=policy,
            optim=AdamOptimizerFactory(lr=1e-3),
            # In the AEC cycle a robot's reward and its next observation arrive n_robots
            # transitions after its own: an n_robots-step return spans exactly one cycle.
            n_step_return_horizon=len(env.agents),
            target_update_freq=100,  # gradient steps between target-network syncs
        )

    algorithm = MultiAgentOffPolicyAlgorithm(algorithms=[robot_dqn() for _ in env.agents], env=env)
    train_envs = DummyVectorEnv([make_env for _ in range(args.envs)])
    train_envs.seed(args.seed)
    buffer = VectorReplayBuffer(100_000, args.envs)
    collector = Collector(algorithm, train_envs, buffer, exploration_noise=True)
    collector.reset()

    def policy(observations: dict) -> dict:
        # Greedy: every robot's own Q network picks its action.
        actions = {}
        with torch.no_grad():
            for agent, observation in observations.items():
                q_values, _ = algorithm.get_algorithm(agent).policy.model(observation[None])
                actions[agent] = int(q_values.argmax())
        return actions

    curve = LearningCurve(args.out, force=args.force)
    curve.add(0, policy, **ENV_OPTIONS)
    steps = 0
    while steps < args.steps:
        # Collect with a falling epsilon, then one gradient step per 10 robot-steps.
        with policy_within_training_step(algorithm.policy):
            for _ in range(args.eval_every // 1_000):
                epsilon = max(0.05, 1.0 - 0.95 * steps / args.explore)
                for agent in env.agents:
                    algorithm.get_algorithm(agent).policy.set_eps_inference(epsilon)
                # One AEC step is one robot's move, so collected steps are robot-steps.
                stats = collector.collect(n_step=1_000)
                steps += stats.n_collected_steps
                for _ in range(stats.n_collected_steps // 10):
                    algorithm.update(buffer, sample_size=64)
        curve.add(steps, policy, **ENV_OPTIONS)
    print(f"wrote {curve.save()}")


if __name__ == "__main__":
    main()
