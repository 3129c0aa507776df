"""Tabular TD(lambda) kernels: epsilon-greedy selection, the SARSA(lambda) / Watkins Q(lambda) step.

These compiled functions are the learning rule. :class:`ose_marl.learners.Learner` calls them one
step at a time through the PettingZoo loop; the fast engine calls the very same functions inside
its compiled loop, so both paths compute bit-identical tables.

Shapes: ``q, e: (n_states, n_actions)``; ``allowed, in_trace: (n_states, n_actions)`` bool;
``trace: (n_states * n_actions, 2)`` int64 (state, action) pairs with a live trace, of which the
first ``trace_len[0]`` are in use and marked in ``in_trace``. Keeping that list makes the update
of every pair with a non-zero trace (paper eq. 11) exact and cheap.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from envs.core import STAY
from ose_marl.rng import next_double

#: Algorithm codes used inside compiled code.
SARSA, WATKINS = 0, 1
ALGORITHM_CODES = {"sarsa_lambda": SARSA, "q_lambda": WATKINS}


class TDParams(NamedTuple):
    """A learner's settings as compiled code takes them (built by :func:`td_params`)."""

    algorithm: int
    """:data:`SARSA` or :data:`WATKINS`."""
    alpha: float
    gamma: float
    trace_decay: float
    replacing: bool
    """Replacing (e = 1) rather than accumulating (e += 1) traces."""


def td_params(config) -> TDParams:
    """The :class:`TDParams` of a :class:`ose_marl.config.LearnerConfig`."""
    return TDParams(
        ALGORITHM_CODES[config.algorithm],
        float(config.alpha),
        float(config.gamma),
        float(config.trace_decay),
        config.traces == "replacing",
    )


@numba.njit(cache=True, inline="always")
def select_action(q_row, allowed_row, epsilon, state):
    """epsilon-greedy over the allowed actions (paper eq. 8, SPEC 2).

    Draws exactly two numbers from ``state``: the explore coin, then the pick (uniform among the
    allowed actions when exploring, uniform among the tied greedy ones otherwise).
    """
    coin = next_double(state)
    pick = next_double(state)
    n_actions = q_row.shape[0]
    if coin < epsilon:
        n_allowed = 0
        for a in range(n_actions):
            if allowed_row[a]:
                n_allowed += 1
        choice = int(pick * n_allowed)
        for a in range(n_actions):
            if allowed_row[a]:
                if choice == 0:
                    return a
                choice -= 1
    best = -np.inf
    n_best = 0
    for a in range(n_actions):
        if allowed_row[a]:
            if q_row[a] > best:
                best = q_row[a]
                n_best = 1
            elif q_row[a] == best:
                n_best += 1
    choice = int(pick * n_best)
    for a in range(n_actions):
        if allowed_row[a] and q_row[a] == best:
            if choice == 0:
                return a
            choice -= 1
    return STAY  # unreachable: STAY is always allowed (SPEC 3.4)


@numba.njit(cache=True, inline="always")
def greedy_value(q_row, allowed_row):
    """max over the allowed actions of ``q_row``."""
    best = -np.inf
    for a in range(q_row.shape[0]):
        if allowed_row[a] and q_row[a] > best:
            best = q_row[a]
    return best


@numba.njit(cache=True, inline="always")
def clear_traces(e, trace, trace_len, in_trace):
    """Set every trace to zero (episode start, Watkins' cut)."""
    for k in range(trace_len[0]):
        s, a = trace[k, 0], trace[k, 1]
        e[s, a] = 0.0
        in_trace[s, a] = False
    trace_len[0] = 0


@numba.njit(cache=True, inline="always")
def td_update(
    q, e, trace, trace_len, in_trace, cell, action, reward, next_cell, next_action, terminal,
    allowed, params,
):  # fmt: skip
    """One TD(lambda) update for the transition (s, a, r, s', a') and the trace decay after it.

    SARSA(lambda): delta = r + gamma Q(s', a') - Q(s, a) (paper eq. 9).
    Watkins Q(lambda): delta = r + gamma max_b Q(s', b) - Q(s, a) (eq. 10), max over the allowed
    actions; traces are cut when a' is exploratory, Q(s', a') < max (a tie is greedy, SPEC 2).
    Terminal transitions do not bootstrap (Q(s', .) = 0).
    """
    exploratory = False
    if terminal:
        target = reward
    elif params.algorithm == WATKINS:
        best_next = greedy_value(q[next_cell], allowed[next_cell])
        target = reward + params.gamma * best_next
        # Judged before the update, as a' was chosen (paper Fig. 2: a* before the sweep).
        exploratory = q[next_cell, next_action] < best_next
    else:
        target = reward + params.gamma * q[next_cell, next_action]
    delta = target - q[cell, action]

    if not in_trace[cell, action]:
        in_trace[cell, action] = True
        trace[trace_len[0], 0] = cell
        trace[trace_len[0], 1] = action
        trace_len[0] += 1
    if params.replacing:
        e[cell, action] = 1.0
    else:
        e[cell, action] += 1.0

    step = params.alpha * delta
    decay = params.gamma * params.trace_decay
    if terminal or exploratory or decay == 0.0:
        for k in range(trace_len[0]):
            s, a = trace[k, 0], trace[k, 1]
            q[s, a] += step * e[s, a]
        clear_traces(e, trace, trace_len, in_trace)
    else:
        for k in range(trace_len[0]):
            s, a = trace[k, 0], trace[k, 1]
            q[s, a] += step * e[s, a]
            e[s, a] *= decay


@numba.njit(cache=True, inline="always")
def td_step(
    q, e, trace, trace_len, in_trace, cell, action, reward, next_cell, allowed, epsilon, state,
    params,
):  # fmt: skip
    """A non-terminal step: choose a' in s' (epsilon-greedy), update, return a'."""
    next_action = select_action(q[next_cell], allowed[next_cell], epsilon, state)
    td_update(
        q, e, trace, trace_len, in_trace, cell, action, reward, next_cell, next_action, False,
        allowed, params,
    )  # fmt: skip
    return next_action
