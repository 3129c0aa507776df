"""The paper's protocol and its published numbers (docs/semantics.md#metrics, the paper's Table 1).

``paper_protocol(base)`` builds the 14 configurations of Table 1 from a base configuration;
:data:`PAPER_TABLE1` holds what the paper reports for them, which the reports print beside ours.
"""

from __future__ import annotations

from dataclasses import dataclass

from ose_marl.config import ALGORITHMS, TrainConfig
from ose_marl.elimination_rules import unread_settings

#: The paper's elimination starts p (docs/semantics.md#metrics); None is the baseline without
#: elimination.
PAPER_STARTS: tuple[int | None, ...] = (None, 1, 3, 5, 7, 9, 11)


def variant(base: TrainConfig, algorithm: str, start: int | None) -> TrainConfig:
    """``base`` with one algorithm and one elimination start (None: the baseline, no OSE); a
    rule without OSE's start (``dead_end``) keeps its own: it has none to set."""
    overrides = {"learner.algorithm": algorithm, "elimination.enabled": start is not None}
    if start is not None and not unread_settings(base.elimination.rule, ("start",)):
        overrides["elimination.start"] = start
    return base.override(overrides)


def paper_protocol(base: TrainConfig | None = None) -> list[TrainConfig]:
    """The paper's 14 configurations: Q(lambda), then SARSA(lambda); baseline, then p = 1..11."""
    base = TrainConfig() if base is None else base
    return [variant(base, algorithm, start) for algorithm in ALGORITHMS for start in PAPER_STARTS]


#: Runs per configuration in the paper's Table 1.
PAPER_RUNS = 400
#: Episodes per run in the paper.
PAPER_EPISODES = 100


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's Table 1."""

    config: str
    """The paper's name of the configuration."""
    successful_runs: int
    """Sr, out of :data:`PAPER_RUNS`."""
    convergence_episode: int
    """The episode from which the learning curve stays within its band."""
    acceleration: float
    """Baseline convergence episode / this one's."""
    performance_index: float
    """PI, eq. 20."""
    sr_per_pi_x100: float
    """Sr / PI x 100 as printed in the paper."""

    @property
    def success_rate(self) -> float:
        """Sp = Sr / 400."""
        return self.successful_runs / PAPER_RUNS


#: The paper's Table 1, keyed by (algorithm, elimination start or None for the baseline).
PAPER_TABLE1: dict[tuple[str, int | None], PaperRow] = {
    ("q_lambda", None): PaperRow("Q(λ)", 400, 60, 1.00, 2852.0, 14.03),
    ("q_lambda", 1): PaperRow("OSE-Q₁(λ)", 336, 55, 1.09, 2673.2, 12.57),
    ("q_lambda", 3): PaperRow("OSE-Q₃(λ)", 392, 55, 1.09, 2676.5, 14.65),
    ("q_lambda", 5): PaperRow("OSE-Q₅(λ)", 395, 41, 1.46, 2507.6, 15.75),
    ("q_lambda", 7): PaperRow("OSE-Q₇(λ)", 396, 43, 1.40, 2536.5, 15.61),
    ("q_lambda", 9): PaperRow("OSE-Q₉(λ)", 400, 43, 1.40, 2571.1, 15.56),
    ("q_lambda", 11): PaperRow("OSE-Q₁₁(λ)", 400, 43, 1.40, 2590.6, 15.44),
    ("sarsa_lambda", None): PaperRow("SARSA(λ)", 400, 60, 1.00, 2791.0, 14.33),
    ("sarsa_lambda", 1): PaperRow("OSE-SARSA₁(λ)", 325, 53, 1.13, 2635.8, 12.33),
    ("sarsa_lambda", 3): PaperRow("OSE-SARSA₃(λ)", 392, 53, 1.13, 2667.8, 14.69),
    ("sarsa_lambda", 5): PaperRow("OSE-SARSA₅(λ)", 391, 41, 1.46, 2543.1, 15.37),
    ("sarsa_lambda", 7): PaperRow("OSE-SARSA₇(λ)", 399, 42, 1.43, 2523.8, 15.81),
    ("sarsa_lambda", 9): PaperRow("OSE-SARSA₉(λ)", 400, 42, 1.43, 2570.1, 15.56),
    ("sarsa_lambda", 11): PaperRow("OSE-SARSA₁₁(λ)", 400, 42, 1.43, 2589.5, 15.45),
}
