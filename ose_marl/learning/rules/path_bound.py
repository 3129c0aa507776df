"""Path-bound elimination (docs/semantics.md#path-bound) as compiled kernels: ose-marl's own
elimination rule, and the best walk it keeps (docs/semantics.md#best-walk).

Called through :mod:`ose_marl.learning.episode` by both engines. It reads dead-end filling's
records (tries, left, visited: :mod:`ose_marl.learning.rules.dead_end`, whose known-closed test
it uses with a k and a guard of its own) and, per episode, whether the robot reached a goal and
in how many steps. L, the fewest steps of a successful episode, bounds where a better way can
run: over the optimistic graph (every move an edge unless known closed), a state through which
every walk from the start to a goal is longer than L + slack is of no use, and enters E. It
never sees the obstacle map: the goals it knows are the cells its own episodes ended in.

Shapes of one robot's arrays, beside dead-end filling's: ``walk, best_walk: (max_cycles + 1,)``
int64, the cells of the current episode's walk (its start, then the cell after each step) and
of the best walk; ``on_best, goals: (n_states,)`` bool, the best walk's cells and the cells
where the robot's episodes ended at a goal; ``bound: (BOUND_SIZE,)`` int64, its record below.
The walks are kept only when a rule reads them (this one, or ``protect_best_walk``); otherwise
the arrays are empty.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from ose_marl.elimination_rules import BY_NAME
from ose_marl.envs.core import ACTION_DELTAS, STAY
from ose_marl.learning.intrinsics import keep_alive, unowned
from ose_marl.learning.kernel_cache import cached_with_fingerprint
from ose_marl.learning.rules.dead_end import MOVES, closed_by_tries
from ose_marl.learning.rules.named import absent_of
from ose_marl.learning.rules.ose import forbid_entering

#: ``eliminated_by`` of a state path-bound elimination put in E.
BY_PATH_BOUND = BY_NAME["path_bound"].code
#: Positions in a robot's ``bound`` record: L (:data:`NO_BOUND` before the first success);
#: whether the bound must be applied again (L dropped, or a move became known closed, or E grew,
#: since it last was); whether it ran after a step of this episode, the episode's cells shielded,
#: so that it must run at the episode's end, when they no longer are; whether it eliminated after
#: a step of this episode, so that dead-end filling examines every visited state at its end.
LENGTH, DIRTY, SHIELDED, CUT = range(4)
BOUND_SIZE = 4
#: ``bound[LENGTH]`` before the robot's first success: no L, the rule does nothing.
NO_BOUND = -1
#: ``shielded_episode`` of :func:`bound_states` when no episode's cells are shielded (after an
#: episode: ``last_visit`` is never -1).
NO_SHIELD = -1

# The reversed edges of the optimistic graph pair each move with its opposite: N-S, W-E.
assert all((ACTION_DELTAS[move] == -ACTION_DELTAS[move ^ 1]).all() for move in range(MOVES))


class Walks(NamedTuple):
    """A robot's walks and its bound, as the episode protocol takes them (built by
    :func:`walk_arrays`, or by the engine's kernel as rows of its arrays)."""

    walk: np.ndarray
    """``(max_cycles + 1,)`` int64: the current (or last) episode's walk, its start first."""
    best_walk: np.ndarray
    """``(max_cycles + 1,)`` int64: the best walk, its first ``bound[LENGTH] + 1`` entries."""
    on_best: np.ndarray
    """``(n_states,)`` bool: the best walk's cells."""
    goals: np.ndarray
    """``(n_states,)`` bool: the cells in which the robot's episodes ended at a goal."""
    bound: np.ndarray
    """``(BOUND_SIZE,)`` int64: L and the bound's flags (:data:`LENGTH` ...)."""


def walk_arrays(n_states: int, capacity: int, kept: bool) -> Walks:
    """A robot's :class:`Walks` for walks of up to ``capacity`` cells (``max_cycles + 1``), no L
    yet; when walks are not ``kept``, every array but the bound is empty."""
    cells, states = (capacity, n_states) if kept else (0, 0)
    bound = np.zeros(BOUND_SIZE, dtype=np.int64)
    bound[LENGTH] = NO_BOUND
    return Walks(
        np.zeros(cells, dtype=np.int64),
        np.zeros(cells, dtype=np.int64),
        np.zeros(states, dtype=np.bool_),
        np.zeros(states, dtype=np.bool_),
        bound,
    )


class PathBoundParams(NamedTuple):
    """Path-bound elimination's settings as compiled code takes them (built by :func:`params`);
    ``closed_after`` and ``visited_guard`` are read by the known-closed test of dead-end
    filling."""

    on: bool
    """``rule`` names ``path_bound`` (and elimination is enabled)."""
    closed_after: int
    """k: failed tries after which a move is known closed (docs/semantics.md#known-closed)."""
    visited_guard: bool
    """A move into a cell the robot has stood on is never known closed by failed tries."""
    slack: int
    """Steps beyond L a way may take."""
    after_step: bool
    """``timing = "step"``: the bound is applied after every step as well."""


@absent_of(PathBoundParams)
class PathBoundParamsAbsent(PathBoundParams):
    """The settings of a configuration whose ``rule`` does not name path-bound elimination: its
    kernels are left out of what compiles for it (:mod:`ose_marl.learning.rules.named`)."""

    __slots__ = ()


def params(config) -> PathBoundParams:
    """The :class:`PathBoundParams` of a :class:`ose_marl.config.EliminationConfig`."""
    bound = config.path_bound
    return PathBoundParams(
        config.bounds_paths,
        int(bound.closed_after),
        bool(bound.visited_guard),
        int(bound.slack),
        bound.timing == "step",
    )


@numba.njit(cache=True, inline="always")
def closes_a_move(cell, action, next_cell, action_targets, counts, left, last_visit, params):
    """Whether the step just recorded (``action`` in ``cell``, to ``next_cell``) made the move
    known closed: its k-th try without ever leaving, into a cell never stood on (with the
    guard). The only way a step takes an edge out of the optimistic graph: tries and visits
    only grow, so afterwards a move can only open (docs/semantics.md#known-closed)."""
    if next_cell != cell or action == STAY or left[cell, action]:
        return False
    if counts[cell, action] != params.closed_after:
        return False
    target = action_targets[cell, action]
    if target == cell:  # off the grid: known closed from the start
        return False
    return not (params.visited_guard and last_visit[target] > 0)


@numba.njit(cache=True, inline="always")
def record_success(walk, best_walk, on_best, goals, protected, bound, steps, protect_best_walk):
    """After an episode that reached a goal in ``steps`` steps: its last cell is a goal the robot
    knows, and if it is the first success or fewer steps than L, its walk becomes the best walk
    (docs/semantics.md#best-walk) and L its length, and the bound is to be applied again.

    With ``protect_best_walk`` the best walk's cells are ``protected``: those of the walk it
    replaces lose that protection unless they are goals (the start, protected with
    ``protect_starts``, is on every walk). Returns whether the best walk changed.
    """
    goals[walk[steps]] = True
    length = bound[LENGTH]
    if length != NO_BOUND and steps >= length:
        return False
    if length != NO_BOUND:
        for j in range(length + 1):
            cell = best_walk[j]
            on_best[cell] = False
            if protect_best_walk:
                protected[cell] = goals[cell]
    for j in range(steps + 1):
        cell = walk[j]
        best_walk[j] = cell
        on_best[cell] = True
        if protect_best_walk:
            protected[cell] = True
    bound[LENGTH] = steps
    bound[DIRTY] = 1
    return True


@numba.njit(cache=True, inline="always")
def distances_from(start, distance, queue, goals, eliminated, counts, left, last_visit,
                   action_targets, params):  # fmt: skip
    """``distance``: the fewest moves from ``start`` to each cell over the optimistic graph
    without E (-1: none); the moves out of a goal are never needed, so none is followed."""
    distance[:] = -1
    distance[start] = 0
    queue[0] = start
    head, tail = 0, 1
    while head < tail:
        cell = queue[head]
        head += 1
        if goals[cell]:
            continue
        for move in range(MOVES):
            # Reached already, or known closed (known_closed, on the values it reads).
            target = action_targets[cell, move]
            if target == cell or distance[target] >= 0 or eliminated[target]:
                continue
            if closed_by_tries(
                left[cell, move], counts[cell, move], last_visit[target] > 0, params
            ):
                continue
            distance[target] = distance[cell] + 1
            queue[tail] = target
            tail += 1


@numba.njit(cache=True, inline="always")
def distances_to_goals(distance, queue, goals, eliminated, counts, left, last_visit,
                       action_targets, params):  # fmt: skip
    """``distance``: the fewest moves from each cell to the nearest goal the robot knows, over
    the optimistic graph without E (the reversed edges from the goals; -1: none)."""
    distance[:] = -1
    tail = 0
    for cell in range(distance.shape[0]):
        if goals[cell] and not eliminated[cell]:
            distance[cell] = 0
            queue[tail] = cell
            tail += 1
    head = 0
    while head < tail:
        cell = queue[head]
        head += 1
        # Every move into a cell in E is known closed (a way never runs through E).
        if eliminated[cell]:
            continue
        visited = last_visit[cell] > 0
        for move in range(MOVES):
            source = action_targets[cell, move]  # the neighbour beyond ``move``
            if source == cell or distance[source] >= 0:
                continue
            # Its move back into ``cell`` is the opposite one: an edge unless known closed
            # (known_closed, on the values it reads).
            back = move ^ 1
            if closed_by_tries(left[source, back], counts[source, back], visited, params):
                continue
            distance[source] = distance[cell] + 1
            queue[tail] = source
            tail += 1


# Compiled on its own and called, not inlined by numba: the protocol calls it after a step and
# after an episode, and numba's inlining would compile it twice (LLVM's inlining cost compile
# time too, for a function that runs rarely and long). Its cache key follows the files it inlines
# (ose_marl.learning.kernel_cache).
@cached_with_fingerprint
@numba.njit
def bound_states(
    eliminated, eliminated_by, protected, started, allowed, counts, left, last_visit, goals,
    bound, action_targets, neighbours, start, shielded_episode, params,
):  # fmt: skip
    """Put in E every state that is not protected and through which no walk from ``start`` to a
    goal the robot knows, over the optimistic graph without E, takes at most L + slack moves
    (docs/semantics.md#path-bound-elimination); returns how many.

    Protected: a cell where the robot's episode terminated (``protected``, which also holds the
    start with ``protect_starts`` and the best walk with ``protect_best_walk``), every start it
    has had (``started``), and the cells it stood on in episode ``shielded_episode``
    (:data:`NO_SHIELD`: none), which covers the cell it stands on after a step.

    One pass is the fixpoint: every cell of a shortest walk from the start through a state s to
    a goal has d_s + d_g at most s's, so a state that stays keeps its shortest walks, and its
    distances do not change when the others go; a state that cannot be reached from the start,
    or cannot reach a goal, lies on no walk from the start to a goal. ``tests/test_path_bound.py``
    checks that a second pass finds nothing.
    """
    n_states = eliminated.shape[0]
    # Unowned (ose_marl.learning.intrinsics): the BFS binds its arrays once per cell.
    owners = (
        np.empty(n_states, dtype=np.int64),
        np.empty(n_states, dtype=np.int64),
        np.empty(n_states, dtype=np.int64),
    )
    from_start, to_goal, queue = unowned(owners)
    distances_from(
        start, from_start, queue, goals, eliminated, counts, left, last_visit, action_targets,
        params,
    )  # fmt: skip
    distances_to_goals(
        to_goal, queue, goals, eliminated, counts, left, last_visit, action_targets, params
    )
    limit = bound[LENGTH] + params.slack
    # The states to eliminate, found before any enters E (``queue`` is free again).
    n_new = 0
    for s in range(n_states):
        if eliminated[s] or protected[s] or started[s] or last_visit[s] == shielded_episode:
            continue
        if from_start[s] < 0 or to_goal[s] < 0 or from_start[s] + to_goal[s] > limit:
            queue[n_new] = s
            n_new += 1
    for k in range(n_new):
        cell = queue[k]
        eliminated[cell] = True
        eliminated_by[cell] = BY_PATH_BOUND
        forbid_entering(allowed, action_targets, neighbours, cell)
    keep_alive(owners)
    return n_new
