"""Online State Elimination (docs/semantics.md#ose) as compiled kernels.

The end-of-episode sweep over one robot's states, called through
:func:`ose_marl.learning.episode.end_episode` by both engines. It knows the grid only by geometry:
which cell each action aims at and which cells are neighbours.

Shapes: ``values, insignificance: (n_states,)`` float64; ``eliminated, protected: (n_states,)``
bool; ``neighbours: (n_states, k)`` int64 padded with -1; ``action_targets, allowed:
(n_states, n_actions)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from ose_marl.envs.core import STAY
from ose_marl.learning.intrinsics import keep_alive, unowned
from ose_marl.learning.rules.named import absent_of


class OSEParams(NamedTuple):
    """OSE's own settings as compiled code takes them (built by :func:`params`); the readings
    are documented on :class:`ose_marl.config.EliminationConfig`."""

    insignificance_step: float
    """mu, added to a counter per sweep while its state stays a local minimum (eq. 15)."""
    visited_only: bool
    """``counters = "visited"``: only states visited in the episode advance."""
    strict: bool
    """``minimum = "strict"``: V(s) < V(n); else V(s) <= V(n)."""
    exclude_eliminated: bool
    """``eliminated_neighbours = "exclude"``: eliminated neighbours are left out of the test."""
    on: bool = True
    """The rule runs (``rule`` names ``ose`` and elimination is enabled); when it sweeps is the
    schedule's ``active`` (k >= p)."""


@absent_of(OSEParams)
class OSEParamsAbsent(OSEParams):
    """The settings of a configuration whose ``rule`` does not name OSE: its
    kernels are left out of what compiles for it (:mod:`ose_marl.learning.rules.named`)."""

    __slots__ = ()


def params(config) -> OSEParams:
    """The :class:`OSEParams` of a :class:`ose_marl.config.EliminationConfig`."""
    return OSEParams(
        float(config.insignificance_step),
        config.counters == "visited",
        config.minimum == "strict",
        config.eliminated_neighbours == "exclude",
        config.uses_ose,
    )


#: The name callers of OSE's sweep alone use (the floor benchmark, the walled-off tests).
ose_params = params


@numba.njit(cache=True, inline="always")
def is_local_minimum(values, neighbours, cell, eliminated, strict, exclude_eliminated):
    """V(s) < V(n) (``strict``, docs/semantics.md#ose-sweep) or V(s) <= V(n) for every grid
    neighbour n; eliminated
    neighbours are compared with their frozen value (docs/semantics.md#eliminated-neighbours)
    unless ``exclude_eliminated``."""
    for k in range(neighbours.shape[1]):
        other = neighbours[cell, k]
        if other < 0:
            break
        if exclude_eliminated and eliminated[other]:
            continue
        if strict:
            if not values[cell] < values[other]:
                return False
        elif not values[cell] <= values[other]:
            return False
    return True


@numba.njit(cache=True, inline="always")
def forbid_entering(allowed, action_targets, neighbours, cell):
    """Remove every action that aims at ``cell``; STAY stays allowed
    (docs/semantics.md#elimination-effect).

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
    last_visit, episode, params, scratch=None,
):  # fmt: skip
    """One end-of-episode OSE sweep (docs/semantics.md#ose-sweep, paper eq. 15-16). Returns the
    newly eliminated count.

    Every value is taken before any state of this sweep is eliminated. ``last_visit`` and
    ``episode`` say which states the robot visited in this episode. ``scratch``: a caller that
    sweeps often passes ``(values, newly)``, ``(n_states,)`` float64 and int64 arrays it keeps,
    so the sweep allocates nothing; without it the sweep allocates both.
    """
    n_states, n_actions = q.shape
    # Unowned (ose_marl.learning.intrinsics): the test below binds ``values`` once per state.
    if scratch is None:
        owners = (np.empty(n_states), np.empty(n_states, dtype=np.int64))
    else:
        owners = scratch
    values, newly = unowned(owners)
    for s in range(n_states):
        value = q[s, 0]
        for a in range(1, n_actions):
            if q[s, a] > value:
                value = q[s, a]
        values[s] = value
    n_new = 0
    for s in range(n_states):
        if eliminated[s] or protected[s]:
            continue
        counted = not params.visited_only or last_visit[s] == episode
        if counted and is_local_minimum(
            values, neighbours, s, eliminated, params.strict, params.exclude_eliminated
        ):
            insignificance[s] += params.insignificance_step
        else:
            insignificance[s] = 0.0
        if insignificance[s] >= threshold:
            newly[n_new] = s
            n_new += 1
    for k in range(n_new):
        eliminated[newly[k]] = True
        forbid_entering(allowed, action_targets, neighbours, newly[k])
    keep_alive(owners)
    return n_new
