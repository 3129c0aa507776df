"""TorchRL MAPPO through its PettingZoo wrapper: shared actor, centralised critic, paper map.

``finished="absorb"`` keeps the robots' tensors a fixed size and ends everyone's episode
together, so the wrapper's defaults (``done_on_any``, no mask) are right; ``one_hot`` gives the
MLPs a ``Box`` observation. The loop is TorchRL's multi-agent PPO recipe::

    pip install torch==2.13.0 && pip install -e '.[torchrl]'
    python examples/torchrl_mappo.py --frames 200000 --out results/examples/torchrl_mappo.csv
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from evaluate import LearningCurve
from tensordict.nn import TensorDictModule
from torch.distributions import Categorical
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.modules import MultiAgentMLP, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from ose_marl.envs import grid_navigation_v0

ENV_OPTIONS = {"map": "paper", "obs_type": "one_hot", "finished": "absorb"}
GROUP = "robot"  # the wrapper groups robot_0, robot_1, ... by their name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=200_000, help="env steps to train")
    parser.add_argument("--frames-per-batch", type=int, default=1_000)
    parser.add_argument("--epochs", type=int, default=8, help="PPO epochs per batch")
    parser.add_argument("--minibatch", type=int, default=200, help="frames per gradient step")
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--eval-every", type=int, default=10, help="batches between evaluations")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/examples/torchrl_mappo.csv"))
    parser.add_argument("--force", action="store_true", help="overwrite --out")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)

    env = PettingZooWrapper(env=grid_navigation_v0.parallel_env(**ENV_OPTIONS), seed=args.seed)
    n_robots = len(env.group_map[GROUP])
    n_inputs = env.observation_spec[GROUP, "observation"].shape[-1]
    n_actions = env.full_action_spec[GROUP, "action"].space.n

    def mlp(n_outputs: int, centralised: bool) -> MultiAgentMLP:
        return MultiAgentMLP(
            n_agent_inputs=n_inputs,
            n_agent_outputs=n_outputs,
            n_agents=n_robots,
            centralised=centralised,
            share_params=True,
            depth=2,
            num_cells=64,
            activation_class=torch.nn.Tanh,
        )

    actor_net = TensorDictModule(
        mlp(n_actions, centralised=False),
        in_keys=[(GROUP, "observation")],
        out_keys=[(GROUP, "logits")],
    )
    actor = ProbabilisticActor(
        actor_net,
        in_keys={"logits": (GROUP, "logits")},
        out_keys=[env.action_key],
        distribution_class=Categorical,
        return_log_prob=True,
        log_prob_key=(GROUP, "sample_log_prob"),
    )
    critic = TensorDictModule(
        mlp(1, centralised=True),
        in_keys=[(GROUP, "observation")],
        out_keys=[(GROUP, "state_value")],
    )
    collector = Collector(
        env,
        actor,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.frames,
        auto_register_policy_transforms=False,  # the MLP policy keeps no recurrent state
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(args.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=args.minibatch,
    )
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.01)
    loss.set_keys(
        reward=env.reward_key,
        action=env.action_key,
        sample_log_prob=(GROUP, "sample_log_prob"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optimiser = torch.optim.Adam(loss.parameters(), lr=args.lr)

    def policy(observations: dict) -> dict:
        # Greedy: the most likely action of every robot (absorbed robots' actions are ignored).
        with torch.no_grad():
            logits = actor_net.module(torch.as_tensor(np.stack(list(observations.values()))))
        return dict(zip(observations, logits.argmax(-1).tolist(), strict=True))

    curve = LearningCurve(args.out, force=args.force)
    curve.add(0, policy, **ENV_OPTIONS)
    for batches, batch in enumerate(collector, start=1):
        with torch.no_grad():
            loss.value_estimator(
                batch,
                params=loss.critic_network_params,
                target_params=loss.target_critic_network_params,
            )
        buffer.extend(batch.reshape(-1))
        for _ in range(args.epochs * args.frames_per_batch // args.minibatch):
            terms = loss(buffer.sample())
            total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
            total.backward()
            torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optimiser.step()
            optimiser.zero_grad()
        collector.update_policy_weights_()
        if batches % args.eval_every == 0:
            curve.add(batches * args.frames_per_batch * n_robots, policy, **ENV_OPTIONS)
    collector.shutdown()
    print(f"wrote {curve.save()}")


if __name__ == "__main__":
    main()
