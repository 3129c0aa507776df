"""Online State Elimination for multi-robot reinforcement learning: learners, training, experiments.

>>> from ose_marl import TrainConfig, train, run_experiment    # doctest: +SKIP
>>> train(TrainConfig(episodes=10)).episodes                    # doctest: +SKIP
>>> run_experiment([TrainConfig()], runs=20, out="results/x")  # doctest: +SKIP
"""

from ose_marl.config import EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.experiment import ExperimentInterrupted, ExperimentResult, run_experiment
from ose_marl.training import TrainResult, train

__all__ = [
    "EliminationConfig",
    "ExperimentInterrupted",
    "ExperimentResult",
    "LearnerConfig",
    "TrainConfig",
    "TrainResult",
    "run_experiment",
    "train",
]
