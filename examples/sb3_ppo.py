"""Stable-Baselines3 PPO through SuperSuit: one policy shared by every robot, paper map.

``finished="absorb"`` keeps every robot in ``env.agents`` until the episode ends, which is what
SuperSuit's ``pettingzoo_env_to_vec_env_v1`` needs (no ``black_death_v3``), and ``one_hot``
gives the ``Box`` observation an MLP takes. Each robot is one slot of the vector env::

    pip install torch==2.13.0 && pip install -e '.[sb3]'
    python examples/sb3_ppo.py --timesteps 600000 --out results/examples/sb3_ppo.csv
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import supersuit as ss
import torch
from evaluate import LearningCurve
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

from ose_marl.envs import grid_navigation_v0

ENV_OPTIONS = {"map": "paper", "obs_type": "one_hot", "finished": "absorb"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, default=600_000, help="robot-steps to train")
    parser.add_argument(
        "--eval-every", type=int, default=50_000, help="robot-steps between evaluations"
    )
    parser.add_argument("--copies", type=int, default=8, help="env copies in the vector env")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/examples/sb3_ppo.csv"))
    parser.add_argument("--force", action="store_true", help="overwrite --out")
    args = parser.parse_args()
    torch.set_num_threads(1)
    # PPO(seed=...) would call vec_env.seed(), which SuperSuit's vector env lacks.
    set_random_seed(args.seed)

    env = grid_navigation_v0.parallel_env(**ENV_OPTIONS)
    vec_env = ss.pettingzoo_env_to_vec_env_v1(env)
    vec_env = ss.concat_vec_envs_v1(vec_env, args.copies, base_class="stable_baselines3")
    model = PPO(
        "MlpPolicy",
        vec_env,
        n_steps=128,
        batch_size=512,
        n_epochs=4,
        ent_coef=0.01,
        device="cpu",
        verbose=0,
    )

    def policy(observations: dict) -> dict:
        actions, _ = model.predict(np.stack(list(observations.values())), deterministic=True)
        return dict(zip(observations, actions.tolist(), strict=True))

    curve = LearningCurve(args.out, force=args.force)
    curve.add(0, policy, **ENV_OPTIONS)
    while model.num_timesteps < args.timesteps:
        model.learn(args.eval_every, reset_num_timesteps=False)
        curve.add(model.num_timesteps, policy, **ENV_OPTIONS)
    print(f"wrote {curve.save()}")


if __name__ == "__main__":
    main()
