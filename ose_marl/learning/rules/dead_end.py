"""Dead-end filling (docs/semantics.md#dead-end-filling) as compiled kernels: ose-marl's own
elimination rule.

Called through :mod:`ose_marl.learning.episode` by both engines. Everything it uses comes from the
robot's own transitions and the grid geometry (docs/semantics.md#learner-knowledge): which cell each
move aims at, how often the robot chose each move in each state, whether the move ever took it
elsewhere, and where it has stood. It never sees the obstacle map.

Shapes of one robot's arrays: ``counts: (n_states, n_actions)`` int64, n(s, a), how often the
robot chose a in s (tries(s, d) of docs/semantics.md#dead-end-records for the four moves); ``left:
(n_states, n_actions)`` bool, whether choosing a in s ever took it to another cell; ``last_visit:
(n_states,)`` int64 (0: never stood there, so visited(s) is ``last_visit[s] > 0``); ``started,
protected, eliminated: (n_states,)`` bool; ``eliminated_by: (n_states,)`` int8, the reason each
state is in E (:data:`NOT_ELIMINATED`, :data:`BY_OSE`, :data:`BY_DEAD_END`); ``action_targets:
(n_states, n_actions)`` int64; ``neighbours: (n_states, k)`` int64 padded with -1 (for
:func:`ose_marl.learning.rules.ose.forbid_entering`).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from ose_marl.elimination_rules import BY_NAME
from ose_marl.elimination_rules import NOT_ELIMINATED as NOT_ELIMINATED
from ose_marl.envs.core import STAY
from ose_marl.learning.intrinsics import keep_alive, unowned
from ose_marl.learning.kernel_cache import cached_with_fingerprint
from ose_marl.learning.rules.named import absent_of
from ose_marl.learning.rules.ose import forbid_entering

#: ``eliminated_by`` codes: why a state is in E (docs/semantics.md#elimination-rules: the recording
#: tells which), from the rules' registry (:mod:`ose_marl.elimination_rules`).
BY_OSE, BY_DEAD_END = BY_NAME["ose"].code, BY_NAME["dead_end"].code
#: The four moves are the actions before STAY (N, S, W, E); STAY is not a direction
#: (docs/semantics.md#dead-end-records).
MOVES = STAY
#: ``current`` of :func:`fill_dead_ends` when the robot stands on no cell (after its episode).
OFF_GRID = -1


class DeadEndParams(NamedTuple):
    """Dead-end filling's settings as compiled code takes them (built by :func:`params`)."""

    on: bool
    """``rule`` names ``dead_end`` (and elimination is enabled)."""
    fill_after_step: bool
    """``timing = "step"``: fill after every step as well as after the episode."""
    closed_after: int
    """k: failed tries after which a move is known closed (docs/semantics.md#known-closed)."""
    visited_guard: bool
    """A move into a cell the robot has stood on is never known closed by failed tries."""


@absent_of(DeadEndParams)
class DeadEndParamsAbsent(DeadEndParams):
    """The settings of a configuration whose ``rule`` does not name dead-end filling: its
    kernels are left out of what compiles for it (:mod:`ose_marl.learning.rules.named`)."""

    __slots__ = ()


def params(config) -> DeadEndParams:
    """The :class:`DeadEndParams` of a :class:`ose_marl.config.EliminationConfig`."""
    return DeadEndParams(
        config.fills_dead_ends,
        config.timing == "step",
        int(config.closed_after),
        bool(config.visited_guard),
    )


@numba.njit(cache=True, inline="always")
def record_move(counts, left, cell, action, next_cell):
    """Count the choice of ``action`` in ``cell`` (n(s, a), tries(s, d)) and whether it left the
    cell (left(s, d), docs/semantics.md#dead-end-records). ``last_visit`` is kept by the episode
    protocol."""
    counts[cell, action] += 1
    if next_cell != cell:
        left[cell, action] = True


@numba.njit(cache=True, inline="always")
def known_closed(cell, move, action_targets, eliminated, counts, left, last_visit, params):
    """Whether ``move`` is known closed at ``cell`` (docs/semantics.md#known-closed): its target is
    off the grid (the
    geometry clamps it to the cell itself) or in E, or the move was tried ``closed_after`` times
    without ever leaving and (with the visited guard) its target was never stood on."""
    target = action_targets[cell, move]
    if target == cell or eliminated[target]:
        return True
    return closed_by_tries(left[cell, move], counts[cell, move], last_visit[target] > 0, params)


@numba.njit(cache=True, inline="always")
def closed_by_tries(has_left, tries, target_visited, params):
    """The rest of :func:`known_closed`, for a move whose target is on the grid and not in E, on
    the values it reads: ``tries`` of ``closed_after`` or more without ever leaving
    (``has_left``), and with the visited guard a target never stood on. It takes values, not the
    arrays: numba binds every array an inlined function takes at each call, and a search that
    tests every edge (path-bound elimination's) ran 2.5 times slower for that binding alone."""
    if has_left or tries < params.closed_after:
        return False
    # A cell the robot has stood on is free: a failed move into it met a robot, not a wall.
    return not (params.visited_guard and target_visited)


@numba.njit(cache=True, inline="always")
def is_dead_end(cell, action_targets, eliminated, counts, left, last_visit, params):
    """At most one of the cell's four moves is not known closed (docs/semantics.md#dead-end; the
    caller checks
    that the cell is visited, not in E and not protected)."""
    open_moves = 0
    for move in range(MOVES):
        if not known_closed(
            cell, move, action_targets, eliminated, counts, left, last_visit, params
        ):
            open_moves += 1
            if open_moves > 1:
                return False
    return True


@numba.njit(cache=True, inline="always")
def fillable(cell, current, eliminated, protected, started, last_visit):
    """Whether ``cell`` may be filled at all: visited, not in E, and not protected
    (docs/semantics.md#dead-end:
    a cell where the robot's episode terminated, every start it has had, the cell it stands on)."""
    return (
        last_visit[cell] > 0
        and not eliminated[cell]
        and not protected[cell]
        and not started[cell]
        and cell != current
    )


# Compiled on its own and called, not inlined by numba: the protocol calls it after a step and
# after an episode, and numba's inlining would compile it twice (LLVM's inlining cost compile
# time too, for a function that runs rarely and long). Its cache key follows the files it inlines
# (ose_marl.learning.kernel_cache).
@cached_with_fingerprint
@numba.njit
def fill_dead_ends(
    eliminated, eliminated_by, protected, started, allowed, counts, left, last_visit,
    action_targets, neighbours, current, first_seed, second_seed, params,
):  # fmt: skip
    """Add dead ends to E until none remains (docs/semantics.md#filling); returns how many states
    were added.

    With ``first_seed < 0`` every state visited in episode ``second_seed`` or later is examined
    (``second_seed <= 1``: every visited state); otherwise only ``first_seed`` and
    ``second_seed`` (-1: none) are, which is the same fixpoint when the rule ran after the
    previous step: a step changes only the counts of the cell it left and the visit of the cell
    it entered, and moves the protection of the current cell from the one to the other. Each
    filled state's visited move targets are examined again. Being a dead end only gets easier as
    E grows, so the fixpoint (the set of states filled) does not depend on the order.

    After an episode the same argument gives the cells visited in that episode: if the rule ran
    at the end of the one before (and, with ``timing = "step"``, after every step), only those
    cells' counts, visits and protection changed since; a first visit of a cell only opens the
    moves into it, and protection and start cells only grow. What else can close a move is a
    state entering E, which a fill follows itself, and OSE's sweep, after which
    :func:`ose_marl.learning.episode.end_episode` examines every visited state.
    """
    n_states = eliminated.shape[0]
    # Unowned (ose_marl.learning.intrinsics): the tests below bind ``queued`` once per cell
    # examined.
    owners = (np.empty(n_states, dtype=np.int64), np.zeros(n_states, dtype=np.bool_))
    pending, queued = unowned(owners)
    n_pending = 0
    if first_seed < 0:
        for s in range(n_states - 1, -1, -1):
            if last_visit[s] >= second_seed and fillable(
                s, current, eliminated, protected, started, last_visit
            ):
                pending[n_pending] = s
                queued[s] = True
                n_pending += 1
    else:
        for s in (first_seed, second_seed):
            if (
                s >= 0
                and not queued[s]
                and fillable(s, current, eliminated, protected, started, last_visit)
            ):
                pending[n_pending] = s
                queued[s] = True
                n_pending += 1
    n_new = 0
    while n_pending > 0:
        n_pending -= 1
        cell = pending[n_pending]
        queued[cell] = False
        if not is_dead_end(cell, action_targets, eliminated, counts, left, last_visit, params):
            continue
        eliminated[cell] = True
        eliminated_by[cell] = BY_DEAD_END
        forbid_entering(allowed, action_targets, neighbours, cell)
        n_new += 1
        for move in range(MOVES):
            other = action_targets[cell, move]
            if (
                other != cell
                and not queued[other]
                and fillable(other, current, eliminated, protected, started, last_visit)
            ):
                pending[n_pending] = other
                queued[other] = True
                n_pending += 1
    keep_alive(owners)
    return n_new
