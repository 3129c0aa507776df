"""Online State Elimination (SPEC section 3), as compiled kernels and a small component around them.

:class:`StateElimination` holds one robot's insignificance counters, eliminated set, protected
states and the action mask they imply. Its kernels are what the fast engine calls too. It knows
the grid only by geometry: which cell each action aims at and which cells are neighbours.

Shapes: ``values, insignificance: (n_states,)`` float64; ``eliminated, protected: (n_states,)``
bool; ``neighbours: (n_states, k)`` int64 padded with -1; ``action_targets, allowed:
(n_states, n_actions)``.
"""

from __future__ import annotations

import numba
import numpy as np

from ose_marl.config import EliminationConfig

STAY = 4


@numba.njit(cache=True, inline="always")
def is_local_minimum(values, neighbours, cell):
    """V(s) < V(n) for every grid neighbour n: strict (SPEC 3.2), eliminated ones included (3.5)."""
    for k in range(neighbours.shape[1]):
        other = neighbours[cell, k]
        if other < 0:
            break
        if not values[cell] < values[other]:
            return False
    return True


@numba.njit(cache=True, inline="always")
def forbid_entering(allowed, action_targets, cell):
    """Remove every action that aims at ``cell``; STAY stays allowed (SPEC 3.4)."""
    for s in range(action_targets.shape[0]):
        for a in range(action_targets.shape[1]):
            if a != STAY and action_targets[s, a] == cell:
                allowed[s, a] = False


@numba.njit(cache=True, inline="always")
def eliminate_step(
    q, insignificance, eliminated, protected, allowed, neighbours, action_targets, threshold, mu
):
    """One end-of-episode OSE sweep (SPEC 3.2, paper eq. 15-16). Returns the newly eliminated count.

    Every value is taken before any state of this sweep is eliminated.
    """
    n_states, n_actions = q.shape
    values = np.empty(n_states)
    for s in range(n_states):
        value = q[s, 0]
        for a in range(1, n_actions):
            if q[s, a] > value:
                value = q[s, a]
        values[s] = value
    newly = np.empty(n_states, dtype=np.int64)
    n_new = 0
    for s in range(n_states):
        if eliminated[s] or protected[s]:
            continue
        if is_local_minimum(values, neighbours, s):
            insignificance[s] += mu
        else:
            insignificance[s] = 0.0
        if insignificance[s] >= threshold:
            newly[n_new] = s
            n_new += 1
    for k in range(n_new):
        eliminated[newly[k]] = True
        forbid_entering(allowed, action_targets, newly[k])
    return n_new


class StateElimination:
    """One robot's OSE state: counters, eliminated set, protected states and the action mask.

    With ``config.enabled`` False it keeps the full mask and does nothing, so a learner uses it
    the same way with and without elimination.
    """

    def __init__(
        self, config: EliminationConfig, action_targets: np.ndarray, neighbours: np.ndarray
    ) -> None:
        n_states, n_actions = action_targets.shape
        self.config = config
        self.action_targets = np.ascontiguousarray(action_targets, dtype=np.int64)
        self.neighbours = np.ascontiguousarray(neighbours, dtype=np.int64)
        self.insignificance = np.zeros(n_states)
        self.eliminated = np.zeros(n_states, dtype=np.bool_)
        self.protected = np.zeros(n_states, dtype=np.bool_)
        self.allowed = np.ones((n_states, n_actions), dtype=np.bool_)

    def protect(self, cell: int) -> None:
        """Never eliminate ``cell``: the robot's episode terminated there (SPEC 3.6)."""
        self.protected[cell] = True

    def end_episode(self, q: np.ndarray, episode: int) -> int:
        """Run the sweep after episode ``episode`` if it is >= p; return the newly eliminated count."""
        if not self.config.active(episode):
            return 0
        return int(
            eliminate_step(
                q,
                self.insignificance,
                self.eliminated,
                self.protected,
                self.allowed,
                self.neighbours,
                self.action_targets,
                self.config.threshold(episode),
                float(self.config.mu),
            )
        )
