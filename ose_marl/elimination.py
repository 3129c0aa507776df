"""Online State Elimination (SPEC section 3) as compiled kernels.

The end-of-episode sweep over one robot's states, called through
:func:`ose_marl.episode.end_episode` by both engines. It knows the grid only by geometry: which
cell each action aims at and which cells are neighbours.

Shapes: ``values, insignificance: (n_states,)`` float64; ``eliminated, protected: (n_states,)``
bool; ``neighbours: (n_states, k)`` int64 padded with -1; ``action_targets, allowed:
(n_states, n_actions)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from envs.core import STAY


class OSEParams(NamedTuple):
    """OSE's settings as compiled code takes them (built by :func:`ose_params`)."""

    insignificance_step: float
    """mu, added to a counter per sweep while its state stays a local minimum (eq. 15)."""


def ose_params(config) -> OSEParams:
    """The :class:`OSEParams` of a :class:`ose_marl.config.EliminationConfig`."""
    return OSEParams(float(config.insignificance_step))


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
def forbid_entering(allowed, action_targets, neighbours, cell):
    """Remove every action that aims at ``cell``; STAY stays allowed (SPEC 3.4).

    Only ``cell`` itself (a move off the grid is clamped to it) and its grid neighbours can aim
    at it, since every action moves at most one step: O(neighbours x actions), not O(states).
    """
    for k in range(-1, neighbours.shape[1]):
        source = cell if k < 0 else neighbours[cell, k]
        if source < 0:
            break
        for a in range(action_targets.shape[1]):
            if a != STAY and action_targets[source, a] == cell:
                allowed[source, a] = False


@numba.njit(cache=True, inline="always")
def eliminate_step(
    q, insignificance, eliminated, protected, allowed, neighbours, action_targets, threshold,
    last_visit, episode, params,
):  # fmt: skip
    """One end-of-episode OSE sweep (SPEC 3.2, paper eq. 15-16). Returns the newly eliminated count.

    Every value is taken before any state of this sweep is eliminated. ``last_visit`` and
    ``episode`` say which states the robot visited in this episode.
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
            insignificance[s] += params.insignificance_step
        else:
            insignificance[s] = 0.0
        if insignificance[s] >= threshold:
            newly[n_new] = s
            n_new += 1
    for k in range(n_new):
        eliminated[newly[k]] = True
        forbid_entering(allowed, action_targets, neighbours, newly[k])
    return n_new
