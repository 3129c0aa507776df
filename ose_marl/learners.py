"""One robot's independent learner: tabular SARSA(lambda) or Watkins Q(lambda), with or without OSE.

The episode interface fits both algorithms, which need the next action before they update::

    action = learner.begin_episode(obs)
    while running:
        action = learner.step(reward, obs)
    learner.end_episode(reward, obs, terminated)   # terminated: no bootstrap; truncated: bootstrap

The arithmetic lives in the compiled kernels of :mod:`ose_marl.td` and :mod:`ose_marl.elimination`,
which the fast engine calls as well.
"""

from __future__ import annotations

import math

import numpy as np

from ose_marl.config import EliminationConfig, LearnerConfig
from ose_marl.elimination import StateElimination
from ose_marl.td import SARSA, WATKINS, clear_traces, select_action, td_step, td_update

ALGORITHM_CODES = {"sarsa_lambda": SARSA, "q_lambda": WATKINS}


class Learner:
    """Tabular TD(lambda) control over one robot's own cell (SPEC section 2).

    Parameters
    ----------
    config, elimination
        The learner's and OSE's settings.
    action_targets : (n_states, n_actions) int64
        The cell each action aims at (grid geometry from the environment).
    neighbours : (n_states, k) int64
        Grid neighbours padded with -1, in the connectivity OSE uses.
    rng_state : (4,) uint64
        This robot's generator state (:func:`ose_marl.rng.robot_states`), advanced in place.

    Attributes
    ----------
    q : (n_states, n_actions) float64
        Action values, 0 at the start.
    episode : int
        The current (or last finished) episode, 1-based; 0 before the first.
    epsilon : float
        The exploration rate of the current episode.
    """

    def __init__(
        self,
        config: LearnerConfig,
        elimination: EliminationConfig,
        action_targets: np.ndarray,
        neighbours: np.ndarray,
        rng_state: np.ndarray,
    ) -> None:
        n_states, n_actions = action_targets.shape
        self.config = config
        self.ose = StateElimination(elimination, action_targets, neighbours)
        self.q = np.zeros((n_states, n_actions))
        self.rng_state = rng_state
        self.episode = 0
        self.epsilon = config.epsilon0
        self._e = np.zeros((n_states, n_actions))
        self._trace = np.zeros((n_states * n_actions, 2), dtype=np.int64)
        self._trace_len = np.zeros(1, dtype=np.int64)
        self._in_trace = np.zeros((n_states, n_actions), dtype=np.bool_)
        self._params = (
            ALGORITHM_CODES[config.algorithm],
            float(config.alpha),
            float(config.gamma),
            float(config.lam),
            config.traces == "replacing",
        )
        self._cell = -1
        self._action = -1

    # Public state for inspection and recording.
    @property
    def insignificance(self) -> np.ndarray:
        return self.ose.insignificance

    @property
    def eliminated(self) -> np.ndarray:
        return self.ose.eliminated

    @property
    def protected(self) -> np.ndarray:
        return self.ose.protected

    @property
    def allowed(self) -> np.ndarray:
        """(n_states, n_actions) bool: the actions OSE leaves this robot."""
        return self.ose.allowed

    @property
    def threshold(self) -> float:
        """I(k) of the current episode; nan without elimination."""
        return self.ose.config.threshold(max(self.episode, 1))

    def values(self) -> np.ndarray:
        """V(s) = max_a Q(s, a), ``(n_states,)``."""
        return self.q.max(axis=1)

    # The episode interface.
    def begin_episode(self, obs: int) -> int:
        self.episode += 1
        self.epsilon = self.config.epsilon(self.episode)
        clear_traces(self._e, self._trace, self._trace_len, self._in_trace)
        self._cell = int(obs)
        self._action = int(
            select_action(
                self.q[self._cell], self.ose.allowed[self._cell], self.epsilon, self.rng_state
            )
        )
        return self._action

    def step(self, reward: float, obs: int) -> int:
        if self._cell < 0:
            raise RuntimeError(
                "Learner.step called outside an episode; call begin_episode(obs) first"
            )
        next_cell = int(obs)
        self._action = int(
            td_step(
                self.q,
                self._e,
                self._trace,
                self._trace_len,
                self._in_trace,
                self._cell,
                self._action,
                float(reward),
                next_cell,
                self.ose.allowed,
                self.epsilon,
                self.rng_state,
                *self._params,
            )
        )
        self._cell = next_cell
        return self._action

    def end_episode(self, reward: float, obs: int, terminated: bool) -> int:
        """Last update of the episode, then the OSE sweep; returns the newly eliminated count.

        Terminated: no bootstrap, and the final cell is protected (SPEC 3.6). Truncated: the
        update bootstraps like any step (SPEC 1, episode end), its a' drawn as usual and unused.
        """
        if self._cell < 0:
            raise RuntimeError("Learner.end_episode called outside an episode")
        final_cell = int(obs)
        if terminated:
            td_update(
                self.q,
                self._e,
                self._trace,
                self._trace_len,
                self._in_trace,
                self._cell,
                self._action,
                float(reward),
                final_cell,
                0,
                True,
                self.ose.allowed,
                *self._params,
            )
            self.ose.protect(final_cell)
        else:
            self.step(reward, final_cell)
        self._cell = -1
        return self.ose.end_episode(self.q, self.episode)

    def __repr__(self) -> str:
        eliminated = int(self.eliminated.sum())
        threshold = "" if math.isnan(self.threshold) else f", threshold={self.threshold:.3g}"
        return (
            f"Learner({self.config.algorithm}, episode={self.episode}, "
            f"epsilon={self.epsilon:.3g}{threshold}, eliminated={eliminated})"
        )
