"""The short real run the dashboard tests record: elimination from episode 2 with a low threshold,
so that states are eliminated within its 12 episodes."""

from __future__ import annotations

from ose_marl.config import EliminationConfig, TrainConfig

SHORT = TrainConfig(
    episodes=12, elimination=EliminationConfig(start=2, initial_threshold=3.0, threshold_warmup=1.0)
)
