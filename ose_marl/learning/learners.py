"""One robot's independent learner: tabular SARSA(lambda) or Watkins Q(lambda), with or without OSE.

The episode interface fits both algorithms, which need the next action before they update::

    action = learner.begin_episode(obs)
    while action is not None:                    # None once the robot's episode is over
        action = learner.step(reward, obs, terminated=..., truncated=..., bumped=...)
    learner.end_episode()                        # the OSE sweep; returns newly eliminated states

Every decision inside lives in the compiled episode protocol (:mod:`ose_marl.learning.episode`),
which the fast engine calls as well; this class holds one robot's arrays and hands them over.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ose_marl.config import EliminationConfig, LearnerConfig
from ose_marl.learning import episode as protocol
from ose_marl.learning.rules import rule_params
from ose_marl.learning.rules.path_bound import LENGTH, NO_BOUND, Walks, walk_arrays
from ose_marl.learning.td import td_params, trace_arrays


class Learner:
    """Tabular TD(lambda) control over one robot's own cell (docs/semantics.md#learners), with OSE
    (section 3).

    Parameters
    ----------
    config, elimination
        The learner's and OSE's settings.
    action_targets : (n_states, n_actions) int64
        The cell each action aims at (grid geometry from the environment).
    neighbours : (n_states, k) int64
        Grid neighbours padded with -1, in the connectivity OSE uses.
    rng_state : (4,) uint64
        This robot's generator state (:func:`ose_marl.learning.rng.robot_states`), advanced in
        place.
    max_cycles : int, optional
        The longest episode, for the walks that path-bound elimination and ``protect_best_walk``
        keep (``max_cycles + 1`` cells each); without it they grow as episodes need.

    Attributes
    ----------
    q : (n_states, n_actions) float64
        Action values, 0 at the start.
    insignificance : (n_states,) float64
        OSE's counters iota(s).
    eliminated, protected : (n_states,) bool
        The eliminated set E, and the states never to eliminate (where the robot's episode
        terminated).
    allowed : (n_states, n_actions) bool
        The actions OSE leaves the robot (an action aiming into E is removed; STAY never is).
    eliminated_by : (n_states,) int8
        Why each state is in E: 0 not eliminated, 1 OSE, 2 dead-end filling
        (:data:`ose_marl.learning.rules.dead_end.BY_OSE`,
        :data:`~ose_marl.learning.rules.dead_end.BY_DEAD_END`).
    counts : (n_states, n_actions) int64
        n(s, a): how often the robot chose a in s (the count bonus's n, dead-end filling's tries).
        Kept only when a rule reads it (the count bonus, dead-end filling); otherwise it stays 0.
    left : (n_states, n_actions) bool
        Whether choosing a in s ever took the robot to another cell
        (docs/semantics.md#dead-end-records); kept like ``counts``.
    started : (n_states,) bool
        Every cell the robot has started an episode in.
    walks : Walks
        Its walks and bound (:class:`ose_marl.learning.rules.path_bound.Walks`), kept for
        path-bound elimination and ``protect_best_walk`` (empty arrays otherwise); see
        :attr:`best_length` and :attr:`best_walk`.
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
        *,
        max_cycles: int | None = None,
    ) -> None:
        n_states, n_actions = action_targets.shape
        self.config = config
        self.elimination = elimination
        self.action_targets = np.ascontiguousarray(action_targets, dtype=np.int64)
        self.neighbours = np.ascontiguousarray(neighbours, dtype=np.int64)
        self.rng_state = rng_state
        self.q = np.zeros((n_states, n_actions))
        self.insignificance = np.zeros(n_states)
        self.eliminated = np.zeros(n_states, dtype=np.bool_)
        self.protected = np.zeros(n_states, dtype=np.bool_)
        self.allowed = np.ones((n_states, n_actions), dtype=np.bool_)
        self.eliminated_by = np.zeros(n_states, dtype=np.int8)
        self.counts = np.zeros((n_states, n_actions), dtype=np.int64)
        self.left = np.zeros((n_states, n_actions), dtype=np.bool_)
        self.started = np.zeros(n_states, dtype=np.bool_)
        self.episode = 0
        self.epsilon = config.epsilon0
        self._td = td_params(config, elimination)
        self._rules = rule_params(elimination)
        self._e, self._trace, self._trace_len = trace_arrays(n_states, n_actions, self._td)
        self._last_visit = np.zeros(n_states, dtype=np.int64)
        self._tally = np.zeros(protocol.TALLY_SIZE)
        capacity = 1024 if max_cycles is None else int(max_cycles) + 1
        self.walks: Walks = walk_arrays(n_states, capacity, self._rules.shared.tracks_walk)
        self._start = -1
        # The sweep's working arrays, kept as the engine keeps them: the same argument types,
        # so that both call the one compiled end_episode.
        self._sweep_values = np.zeros(n_states)
        self._sweep_newly = np.zeros(n_states, dtype=np.int64)
        self._cell = -1
        self._action = -1

    @property
    def best_length(self) -> int | None:
        """L, the fewest steps of an episode in which the robot reached a goal from its start;
        None before its first success or when walks are not kept (docs/semantics.md#path-bound)."""
        length = int(self.walks.bound[LENGTH])
        return None if length == NO_BOUND else length

    @property
    def best_walk(self) -> np.ndarray:
        """The cells of the best walk, the first episode that reached L, its start first
        (docs/semantics.md#best-walk); empty before the first success."""
        length = self.best_length
        return self.walks.best_walk[: 0 if length is None else length + 1].copy()

    @property
    def threshold(self) -> float:
        """I(k) of the current episode; nan without elimination."""
        return self.elimination.threshold(max(self.episode, 1))

    def values(self) -> np.ndarray:
        """V(s) = max_a Q(s, a), ``(n_states,)``."""
        return self.q.max(axis=1)

    def episode_stats(self) -> dict[str, Any]:
        """The last episode's counts: steps, return, bumps, whether it reached the goal, and
        the eliminated and insignificant state counts after its sweep."""
        tally = self._tally
        return {
            "steps": int(tally[protocol.STEPS]),
            "return": float(tally[protocol.RETURN]),
            "reached_goal": bool(tally[protocol.REACHED]),
            "bumps": int(tally[protocol.BUMPS]),
            "eliminated": int(tally[protocol.ELIMINATED]),
            "insignificant": int(tally[protocol.INSIGNIFICANT]),
        }

    # The episode interface.
    def begin_episode(self, obs: int) -> int:
        """Start the next episode in cell ``obs``; returns the first action."""
        if self._rules.shared.tracks_walk and self._start >= 0 and int(obs) != self._start:
            raise ValueError(
                f"path-bound elimination and protect_best_walk need one fixed start per robot, "
                f"but this robot started in cell {self._start} and now in cell {int(obs)}: use "
                "random_starts=False"
            )
        self.episode += 1
        self.epsilon = self.config.epsilon(self.episode)
        self._cell = int(obs)
        self._start = self._cell
        self._action = int(
            protocol.begin_episode(
                self.q, self._trace_len, self.allowed, self.protected, self.started,
                self._last_visit, self._tally, self._cell, self.episode, self.epsilon,
                self.rng_state, self.walks, self._rules,
            )
        )  # fmt: skip
        return self._action

    def step(
        self,
        reward: float,
        obs: int,
        *,
        terminated: bool = False,
        truncated: bool = False,
        bumped: bool = False,
    ) -> int | None:
        """Learn from the last action's outcome; returns the next action, or None when the
        robot's episode is over (``terminated``: no bootstrap; ``truncated``: bootstrap)."""
        if self._cell < 0:
            raise RuntimeError(
                "Learner.step called outside an episode; call begin_episode(obs) first"
            )
        next_cell = int(obs)
        if self._rules.shared.tracks_walk and self._tally[protocol.STEPS] + 1 >= len(
            self.walks.walk
        ):
            self._grow_walks()
        action = protocol.transition(
            self.q, self._e, self._trace, self._trace_len, self.allowed, self.protected,
            self._last_visit, self._tally, self._cell, self._action, float(reward), next_cell,
            bool(bumped), bool(terminated), bool(truncated), self.episode, self.epsilon,
            self.rng_state, self._td, self.counts, self.left, self.started, self.eliminated,
            self.eliminated_by, self.action_targets, self.neighbours, self.walks, self._rules,
        )  # fmt: skip
        if action == protocol.DONE:
            self._cell = -1
            return None
        self._cell, self._action = next_cell, int(action)
        return self._action

    def end_episode(self) -> int:
        """After the robot's last step: the OSE sweep if k >= p, dead-end filling if the rule has
        it; returns how many states went (at this point: not those filled after steps)."""
        if self._cell >= 0:
            raise RuntimeError(
                "Learner.end_episode called while the robot's episode goes on; pass "
                "terminated=True or truncated=True to its last step() first"
            )
        k = self.episode
        return int(
            protocol.end_episode(
                self.q, self.insignificance, self.eliminated, self.protected, self.allowed,
                self._last_visit, self.neighbours, self.action_targets, k,
                self.elimination.active(k), self.elimination.threshold(k), self._rules,
                self._tally, self.counts, self.left, self.started, self.eliminated_by,
                self.walks, (self._sweep_values, self._sweep_newly),
            )
        )  # fmt: skip

    def _grow_walks(self) -> None:
        """Twice the walks' room, for a learner made without ``max_cycles``."""
        walks = self.walks
        size = 2 * len(walks.walk)
        grown = [np.zeros(size, dtype=np.int64) for _ in range(2)]
        grown[0][: len(walks.walk)] = walks.walk
        grown[1][: len(walks.best_walk)] = walks.best_walk
        self.walks = walks._replace(walk=grown[0], best_walk=grown[1])

    def __repr__(self) -> str:
        eliminated = int(self.eliminated.sum())
        threshold = "" if math.isnan(self.threshold) else f", threshold={self.threshold:.3g}"
        return (
            f"Learner({self.config.algorithm}, episode={self.episode}, "
            f"epsilon={self.epsilon:.3g}{threshold}, eliminated={eliminated})"
        )
