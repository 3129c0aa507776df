"""The episode protocol: what happens to one robot's learner at each point of an episode.

Three compiled functions hold every per-step and end-of-episode decision of the method, and both
engines call them: :class:`ose_marl.learning.learners.Learner` (one robot, driven through PettingZoo
by :func:`ose_marl.learning.training.train`) and the fast engine's loop
(:mod:`ose_marl.learning.engine`). A new reading of OSE or a new trace rule is written here, once::

    action = begin_episode(...)                      # reset the tally, first action
    while the robot is on the grid:
        action = transition(..., terminated, truncated)   # count, learn, protect; DONE at the end
    end_episode(..., active, threshold)              # best walk, OSE sweep (if active), dead-end
                                                     # fill, path bound, counts

Shapes of one robot's arrays: ``q: (n_states, n_actions)`` float64; ``e, trace, trace_len`` the
eligibility trace's list, as in :mod:`ose_marl.learning.td`; ``allowed: (n_states, n_actions)``
bool; ``insignificance: (n_states,)`` float64; ``eliminated, protected: (n_states,)`` bool;
``last_visit: (n_states,)`` int64, the last episode in which the robot was in each state (0:
never), kept only when a rule reads it (``rules.shared.records_visits``); ``tally: (TALLY_SIZE,)``
float64, the counters below; ``rng: (4,)`` uint64. Dead-end filling
(docs/semantics.md#dead-end-filling) and the count bonus (docs/semantics.md#exploration-bonus) add
the robot's own record of its moves, kept only when one of them is on: ``counts: (n_states,
n_actions)`` int64 n(s, a), ``left: (n_states, n_actions)`` bool, ``started: (n_states,)`` bool
(every start cell it has had) and ``eliminated_by: (n_states,)`` int8, why each state is in E
(:mod:`ose_marl.learning.rules.dead_end`). Path-bound elimination (docs/semantics.md#path-bound)
and ``protect_best_walk`` add ``walks``, the robot's walks and its bound
(:class:`ose_marl.learning.rules.path_bound.Walks`), kept only when one of them is on.

Each rule is called at its points in the registry's order (:mod:`ose_marl.elimination_rules`):
OSE, dead-end filling, path-bound elimination; compiled code specialises on the rules'
parameters (:class:`ose_marl.learning.rules.RuleParams`), so a rule that is off is a branch never
taken.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ose_marl.learning.kernel_cache import cached_with_fingerprint
from ose_marl.learning.rules.dead_end import (
    BY_OSE,
    NOT_ELIMINATED,
    OFF_GRID,
    fill_dead_ends,
    record_move,
)
from ose_marl.learning.rules.named import if_named
from ose_marl.learning.rules.ose import eliminate_step
from ose_marl.learning.rules.path_bound import (
    CUT,
    DIRTY,
    LENGTH,
    NO_BOUND,
    NO_SHIELD,
    SHIELDED,
    bound_states,
    closes_a_move,
    record_success,
)
from ose_marl.learning.td import clear_traces, select_action, td_update

#: Positions in a robot's tally. STEPS..REACHED count the current episode (reset at its start);
#: ELIMINATED is the size of the eliminated set and INSIGNIFICANT the number of states with a
#: non-zero insignificance counter, both after the episode's sweep.
STEPS, RETURN, BUMPS, REACHED, ELIMINATED, INSIGNIFICANT = range(6)
TALLY_SIZE = 6
#: What :func:`transition` returns when the robot's episode is over.
DONE = -1

# The three are compiled on their own, not inlined into the engine's loop by numba
# (``inline="always"``, which would compile a copy into each caller): the engine and the Learner
# pass the same argument types, so both use one compilation of each, which numba's cache keeps
# under a key that follows every file they inline (docs/performance.md#compiling-the-kernels).
# LLVM inlines them where compiled code calls them (``forceinline``): the episode's two as well
# as the step's, for an end_episode called would make the sweeps 15-20% slower.


@cached_with_fingerprint
@numba.njit(forceinline=True)
def begin_episode(
    q, trace_len, allowed, protected, started, last_visit, tally, cell, episode, epsilon, rng,
    walks, rules,
):  # fmt: skip
    """Start episode ``episode`` (1-based) in ``cell``: clear traces and counts, pick a
    (docs/semantics.md#learners).

    The start cell is recorded as one (dead-end filling never fills it, docs/semantics.md#dead-end);
    with ``rules.shared.protect_starts`` no rule eliminates it either. It is the first cell of the
    episode's walk when walks are kept.
    """
    clear_traces(trace_len)
    for k in range(REACHED + 1):
        tally[k] = 0.0
    if rules.shared.records_visits:
        last_visit[cell] = episode
    started[cell] = True
    if rules.shared.protect_starts:
        protected[cell] = True
    if rules.shared.tracks_walk:
        walks.walk[0] = cell
    return select_action(q[cell], allowed[cell], epsilon, rng)


@cached_with_fingerprint
@numba.njit(forceinline=True)
def transition(
    q, e, trace, trace_len, allowed, protected, last_visit, tally, cell, action,
    reward, next_cell, bumped, terminated, truncated, episode, epsilon, rng, td,
    counts, left, started, eliminated, eliminated_by, action_targets, neighbours, walks, rules,
):  # fmt: skip
    """One step of one robot, ``(cell, action) -> (reward, next_cell)``; returns a' or DONE.

    - Terminated (the robot entered the goal): the update does not bootstrap, and the cell it
      ended in is protected from elimination (docs/semantics.md#protected-states).
    - Truncated (``max_cycles`` reached): the update bootstraps like any step, its a' drawn as
      usual and then unused (docs/semantics.md#world, episode end), so the random streams stay
      aligned.
    - The move is recorded (n(s, a), left), and the cell it led to in the episode's walk; with
      ``timing = "step"`` dead ends are filled before a' is chosen, the cell the robot stands on
      protected (docs/semantics.md#dead-end and #filling), unless the best walk is protected
      (the episode's walk may become it: the fill waits for the episode's end); with path-bound
      elimination's ``timing = "step"`` the bound is applied when it changed, every cell of the
      episode's walk protected (docs/semantics.md#path-bound-elimination).
    - The update sees ``reward + beta / sqrt(n(s, a))`` (docs/semantics.md#dead-end-records); the
    tally keeps the true one.
    """
    tally[STEPS] += 1.0
    tally[RETURN] += reward
    if bumped:
        tally[BUMPS] += 1.0
    if rules.shared.records_visits:
        last_visit[next_cell] = episode
    if rules.shared.records_moves or td.exploration_bonus > 0.0:
        record_move(counts, left, cell, action, next_cell)
    if rules.shared.tracks_walk:
        walks.walk[int(tally[STEPS])] = next_cell
    bound = walks.bound
    if rules.path_bound.on and closes_a_move(
        cell, action, next_cell, action_targets, counts, left, last_visit, rules.path_bound
    ):
        bound[DIRTY] = 1
    if terminated:
        protected[next_cell] = True
    if rules.dead_end.on and rules.dead_end.fill_after_step and not rules.shared.protect_best_walk:
        filled = if_named(
            fill_dead_ends, rules.dead_end,
            (eliminated, eliminated_by, protected, started, allowed, counts, left, last_visit,
             action_targets, neighbours, next_cell, cell, next_cell, rules.dead_end),
        )  # fmt: skip
        tally[ELIMINATED] += filled
        if rules.path_bound.on and filled > 0:
            bound[DIRTY] = 1
    if (
        rules.path_bound.on
        and rules.path_bound.after_step
        and bound[LENGTH] != NO_BOUND
        and bound[DIRTY] != 0
    ):
        cut = if_named(
            bound_states, rules.path_bound,
            (eliminated, eliminated_by, protected, started, allowed, counts, left, last_visit,
             walks.goals, bound, action_targets, neighbours, walks.walk[0], episode,
             rules.path_bound),
        )  # fmt: skip
        tally[ELIMINATED] += cut
        bound[DIRTY] = 0
        bound[SHIELDED] = 1
        if cut > 0:
            bound[CUT] = 1
    if td.exploration_bonus > 0.0:
        reward = reward + td.exploration_bonus / math.sqrt(counts[cell, action])
    # td_step's choice and update, written out so that the update is compiled once: a' is
    # chosen unless the step terminated (no draw then), and the update does not bootstrap then.
    next_action = 0
    if not terminated:
        next_action = select_action(q[next_cell], allowed[next_cell], epsilon, rng, td.masked)
    td_update(
        q, e, trace, trace_len, cell, action, reward, next_cell, next_action, terminated,
        allowed, td,
    )  # fmt: skip
    if terminated:
        tally[REACHED] = 1.0
        return DONE
    return DONE if truncated else next_action


@cached_with_fingerprint
@numba.njit(forceinline=True)
def end_episode(
    q, insignificance, eliminated, protected, allowed, last_visit, neighbours, action_targets,
    episode, active, threshold, rules, tally, counts, left, started, eliminated_by, walks,
    scratch=None,
):  # fmt: skip
    """After the robot's episode: its success and best walk recorded (when walks are kept,
    docs/semantics.md#best-walk), the OSE sweep when ``active`` (k >= p,
    docs/semantics.md#ose-sweep), then dead-end filling when the rule has it (from episode 1 on,
    docs/semantics.md#filling), then path-bound elimination once L exists and when the bound
    changed (docs/semantics.md#path-bound-elimination), then counts.

    ``active`` and ``threshold`` are this episode's entries of the schedules that
    :class:`ose_marl.config.EliminationConfig` defines (``active(k)``, ``threshold(k)``).
    With ``timing = "step"`` the fill runs here too: the robot has left the grid, so the cell
    it last stood on is no longer protected. With both dead-end filling and path-bound
    elimination, each runs again after the other eliminated, until neither does: the fixpoint of
    both. Returns the number of states newly eliminated here.
    """
    bound = walks.bound
    unshielded = False  # the best walk changed, so its old cells are no longer protected
    if rules.shared.tracks_walk and tally[REACHED] > 0.0:
        changed = record_success(
            walks.walk, walks.best_walk, walks.on_best, walks.goals, protected, bound,
            int(tally[STEPS]), rules.shared.protect_best_walk,
        )  # fmt: skip
        unshielded = changed and rules.shared.protect_best_walk
    newly = 0
    if active:
        newly = eliminate_step(
            q, insignificance, eliminated, protected, allowed, neighbours, action_targets,
            threshold, last_visit, episode, rules.ose, scratch,
        )  # fmt: skip
        if newly > 0:
            for s in range(eliminated.shape[0]):
                if eliminated[s] and eliminated_by[s] == NOT_ELIMINATED:
                    eliminated_by[s] = BY_OSE
    if rules.dead_end.on:
        # The cells visited in this episode, or every visited cell after OSE (or the path bound,
        # after a step) eliminated some, or the best walk's old cells lost their protection
        # (fill_dead_ends: the same fixpoint, examined where something changed).
        # (int64, not literals: the signature of the call after a step, one compilation.)
        since = episode
        if newly > 0 or unshielded or (rules.path_bound.on and bound[CUT] != 0):
            since = 1
        newly += if_named(
            fill_dead_ends, rules.dead_end,
            (eliminated, eliminated_by, protected, started, allowed, counts, left, last_visit,
             action_targets, neighbours, np.int64(OFF_GRID), np.int64(-1), since, rules.dead_end),
        )  # fmt: skip
    if rules.path_bound.on:
        if newly > 0:
            bound[DIRTY] = 1
        if bound[LENGTH] != NO_BOUND and (bound[DIRTY] != 0 or bound[SHIELDED] != 0):
            newly += if_named(
                bound_and_fill, rules.path_bound,
                (eliminated, eliminated_by, protected, started, allowed, counts, left, last_visit,
                 action_targets, neighbours, walks, rules),
            )  # fmt: skip
        bound[SHIELDED] = 0
        bound[CUT] = 0
    tally[ELIMINATED] += newly
    if active:  # only a sweep changes the counters: otherwise the count stands
        counted = 0
        for s in range(insignificance.shape[0]):
            if insignificance[s] != 0.0:
                counted += 1
        tally[INSIGNIFICANT] = counted
    return newly


@numba.njit(cache=True, inline="always")
def bound_and_fill(
    eliminated, eliminated_by, protected, started, allowed, counts, left, last_visit,
    action_targets, neighbours, walks, rules,
):  # fmt: skip
    """After an episode: path-bound elimination, then (with dead-end filling) the fill over every
    visited state if the bound eliminated some, then the bound again if the fill did, until
    neither eliminates. Returns how many states went."""
    newly = 0
    while True:
        cut = bound_states(
            eliminated, eliminated_by, protected, started, allowed, counts, left, last_visit,
            walks.goals, walks.bound, action_targets, neighbours, walks.walk[0],
            np.int64(NO_SHIELD), rules.path_bound,
        )  # fmt: skip
        walks.bound[DIRTY] = 0
        newly += cut
        if cut == 0 or not rules.dead_end.on:
            return newly
        filled = if_named(
            fill_dead_ends, rules.dead_end,
            (eliminated, eliminated_by, protected, started, allowed, counts, left, last_visit,
             action_targets, neighbours, np.int64(OFF_GRID), np.int64(-1), np.int64(1),
             rules.dead_end),
        )  # fmt: skip
        newly += filled
        if filled == 0:
            return newly
