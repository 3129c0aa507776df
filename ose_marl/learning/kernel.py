"""The engine's compiled kernel: many runs of one configuration, each with its own arrays and
generators, through the same episode protocol as PettingZoo training, on several threads.

Why the loop is written as it is (views without reference counts, the live-robot list, the
records kept only for the rules that read them, the prefetch) is explained beside its
measurements in docs/performance.md.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import numba
import numpy as np

from ose_marl.envs.core import NO_ROBOT, resolve_moves_into, step_reward
from ose_marl.learning.episode import DONE, TALLY_SIZE, begin_episode, end_episode, transition
from ose_marl.learning.intrinsics import flat, prefetch, prefetch_entry, unowned
from ose_marl.learning.rules.path_bound import BOUND_SIZE, LENGTH, NO_BOUND, Walks


class World(NamedTuple):
    """What the kernel knows of the world, as compiled code takes it (built by
    :func:`world_arrays`): the map, its geometry, the rewards and the episode's length."""

    obstacle: np.ndarray  # (height, width) bool
    goal: np.ndarray  # (height, width) bool
    starts: np.ndarray  # (n_robots,) int64, each robot's start cell
    action_targets: np.ndarray  # (n_states, n_actions) int64, the cell each action aims at
    neighbours: np.ndarray  # (n_states, k) int64, padded with -1
    rewards: np.ndarray  # (3,) float64: move, goal, bump (paper eq. 19)
    max_cycles: int


class Schedules(NamedTuple):
    """The per-episode schedules of a configuration, one entry per episode."""

    epsilon: np.ndarray  # (episodes,) float64
    active: np.ndarray  # (episodes,) bool, whether OSE's sweep runs after the episode
    threshold: np.ndarray  # (episodes,) float64, I(k); nan without OSE


class Keep(NamedTuple):
    """Which final arrays of each run the kernel keeps (two booleans that must not swap)."""

    q: bool
    eliminations: bool


class Outputs(NamedTuple):
    """The kernel's outputs, one row per run (see :class:`BatchResult`)."""

    tally: np.ndarray
    q: np.ndarray
    eliminated_at: np.ndarray
    eliminated_by: np.ndarray


#: Q tables of more bytes than this (all robots') outgrow the caches: the kernel then asks the
#: processor for the Q row of the cell each robot aims at, one step ahead (see run_one).
PREFETCH_ABOVE = 1 << 20


def work_arrays(
    n_robots, n_states, n_actions, trace_capacity, keep_eliminations, max_cycles, tracks_walk
):
    """One thread's working arrays, allocated here once for all its runs (numba would compile
    an allocation for every shape and type) and reset by the kernel at the start of each run
    (:func:`_reset`): the robots' tables, masks, traces, records, tally and generators, the live
    robots' cells and the collision rule's arrays, the walks and bounds
    (:class:`ose_marl.learning.rules.path_bound.Walks`, a row per robot, empty but for the
    bounds unless ``tracks_walk``) and the sweep's scratch (``eliminated_at`` has no rows unless
    it is kept)."""
    cells, states = (max_cycles + 1, n_states) if tracks_walk else (0, 0)
    return (
        np.zeros((n_robots, n_states, n_actions)),  # q
        np.zeros((n_robots, trace_capacity)),  # e
        np.zeros((n_robots, trace_capacity), dtype=np.uint64),  # trace
        np.zeros((n_robots, 1), dtype=np.int64),  # trace_len
        np.zeros((n_robots, n_states)),  # insignificance
        np.zeros((n_robots, n_states), dtype=np.bool_),  # eliminated
        np.zeros((n_robots, n_states), dtype=np.bool_),  # protected
        np.ones((n_robots, n_states, n_actions), dtype=np.bool_),  # allowed
        np.zeros((n_robots, n_states), dtype=np.int64),  # last_visit
        np.zeros((n_robots if keep_eliminations else 0, n_states), np.int64),  # eliminated_at
        np.zeros((n_robots, n_states), dtype=np.int8),  # eliminated_by
        np.zeros((n_robots, n_states, n_actions), dtype=np.int64),  # counts
        np.zeros((n_robots, n_states, n_actions), dtype=np.bool_),  # left
        np.zeros((n_robots, n_states), dtype=np.bool_),  # started
        np.zeros((n_robots, TALLY_SIZE)),  # tally
        np.zeros((n_robots, 4), dtype=np.uint64),  # states: the generators, copied per run
        # The live robots' cells, actions and the collision rule's arrays (``live`` stays all
        # true: the list holds live robots only).
        np.empty(n_robots, dtype=np.int64),  # cells
        np.empty(n_robots, dtype=np.int64),  # actions
        np.ones(n_robots, dtype=np.bool_),  # live
        np.empty(n_robots, dtype=np.int64),  # on_grid
        np.empty(n_robots, dtype=np.int64),  # new_cells
        np.empty(n_robots, dtype=np.bool_),  # bumped
        np.empty(n_robots, dtype=np.bool_),  # reached
        np.empty(n_robots, dtype=np.int64),  # target
        np.empty((2, n_robots), dtype=np.bool_),  # flags
        np.full(n_states, NO_ROBOT, dtype=np.int64),  # claim
        np.zeros((n_robots, cells), dtype=np.int64),  # walk
        np.zeros((n_robots, cells), dtype=np.int64),  # best_walk
        np.zeros((n_robots, states), dtype=np.bool_),  # on_best
        np.zeros((n_robots, states), dtype=np.bool_),  # goals
        np.full((n_robots, BOUND_SIZE), NO_BOUND, dtype=np.int64),  # bound (below)
        np.empty(n_states),  # the sweep's values
        np.empty(n_states, dtype=np.int64),  # the sweep's newly eliminated
    )


@numba.njit(cache=True, inline="always")
def _fill(array, value):
    """Every entry of the C-contiguous ``array`` set to ``value``."""
    entries = flat(array)
    for k in range(entries.shape[0]):
        entries[k] = value


@numba.njit(cache=True, inline="always")
def _reset(work, rng_states):
    """``work`` (:func:`work_arrays`) as work_arrays allocates it, the generators set to
    ``rng_states: (n_robots, 4)``: the start of a run."""
    (
        q, e, trace, trace_len, insignificance, eliminated, protected, allowed, last_visit,
        eliminated_at, eliminated_by, counts, left, started, tally, states, _, _, live, _, _, _,
        _, _, _, claim, walk, best_walk, on_best, goals, bound, _, _,
    ) = work  # fmt: skip
    _fill(q, 0.0)
    _fill(e, 0.0)
    _fill(trace, 0)
    _fill(trace_len, 0)
    _fill(insignificance, 0.0)
    _fill(eliminated, False)
    _fill(protected, False)
    _fill(allowed, True)
    _fill(last_visit, 0)
    _fill(eliminated_at, 0)
    _fill(eliminated_by, 0)
    _fill(counts, 0)
    _fill(left, False)
    _fill(started, False)
    _fill(tally, 0.0)
    _fill(live, True)
    _fill(claim, NO_ROBOT)
    _fill(walk, 0)
    _fill(best_walk, 0)
    _fill(on_best, False)
    _fill(goals, False)
    _fill(bound, 0)  # no L yet, and no flag set
    for i in range(rng_states.shape[0]):
        bound[i, LENGTH] = NO_BOUND
        for j in range(4):
            states[i, j] = rng_states[i, j]


@numba.njit(cache=True, inline="always")
def _copy_out(run, q, eliminated_at, eliminated_by, keep, out):
    """The run's final arrays into its rows of ``out`` (those ``keep`` keeps), element by
    element: an array assignment would compile numba's broadcasting checks and their messages,
    seconds of compile time for copies of known shapes."""
    _, out_q, out_eliminated_at, out_eliminated_by = out
    n_robots, n_states, n_actions = q.shape
    for i in range(n_robots):
        for s in range(n_states):
            if keep.q:
                for a in range(n_actions):
                    out_q[run, i, s, a] = q[i, s, a]
            if keep.eliminations:
                out_eliminated_at[run, i, s] = eliminated_at[i, s]
            out_eliminated_by[run, i, s] = eliminated_by[i, s]


def compile_kernel(fingerprint: str):
    """The engine's kernel, ``run_range(world, schedules, td, rules, all_states, trace_capacity,
    keep, first, last, out, work)``: runs ``first .. last - 1`` (generator states ``all_states:
    (n_runs, n_robots, 4)``, the rules' parameters a :class:`ose_marl.learning.rules.RuleParams`),
    each written into its rows of ``out`` (:class:`Outputs`, allocated by the caller). It
    releases the GIL, so that threads of the caller run chunks of runs at once
    (:func:`run_runs`).

    numba's on-disk cache tracks only this file, but the loop inlines kernels from other files;
    ``fingerprint`` (a hash of all of them,
    :func:`ose_marl.learning.kernel_cache.kernel_fingerprint`, a closure variable, which numba puts
    in the cache key) makes an edit anywhere recompile instead of reusing stale code.

    One compiled function with one signature, whatever the command and the rules: no ``prange``
    wrapper (which compiled the run's loop twice, for a signed and an unsigned run index, and
    its parallel wrapper besides), and the episode protocol's functions compiled once, shared
    with :class:`ose_marl.learning.learners.Learner` (docs/performance.md#compiling-the-kernels).
    """

    @numba.njit(cache=True, error_model="numpy", nogil=True)
    def run_range(
        world, schedules, td, rules, all_states, trace_capacity, keep, first, last, out, work
    ):
        """Runs ``first .. last - 1`` of ``all_states: (n_runs, n_robots, 4)``, each written
        into its rows of ``out`` (:class:`Outputs`), on the arrays ``work``
        (:func:`work_arrays`, which the caller keeps alive over the call)."""
        assert len(fingerprint) > 0  # in numba's cache key: a changed kernel source recompiles
        obstacle, goal, starts, action_targets, neighbours, rewards, max_cycles = world
        epsilons, active, thresholds = schedules
        n_robots, n_episodes = all_states.shape[1], epsilons.shape[0]
        n_states = action_targets.shape[0]
        move_reward, goal_reward, bump_reward = rewards[0], rewards[1], rewards[2]
        out_tally = out.tally
        prefetching = work[0].nbytes > PREFETCH_ABOVE
        # A rule that keeps n(s, a) and left(s, a) keeps the visits and reads the mask too.
        records = rules.shared.records_moves
        # From here on every name is a view of its array without a reference count: numba's
        # atomic counts would otherwise take most of a step's time (docs/performance.md).
        (
            q, e, trace, trace_len, insignificance, eliminated, protected, allowed, last_visit,
            eliminated_at, eliminated_by, counts, left, started, tally, states, cells, actions,
            live, on_grid, new_cells, bumped, reached, target, flags, claim, walk, best_walk,
            on_best, goals, bound, sweep_values, sweep_newly,
        ) = unowned(work)  # fmt: skip
        obstacle, goal, action_targets, neighbours = unowned(
            (obstacle, goal, action_targets, neighbours)
        )
        sweep_scratch = (sweep_values, sweep_newly)
        for run in range(first, last):
            _reset(work, all_states[run])
            for k in range(n_episodes):
                episode = k + 1
                epsilon = epsilons[k]
                for i in range(n_robots):
                    cells[i] = starts[i]
                    on_grid[i] = i
                    actions[i] = begin_episode(
                        q[i], trace_len[i], allowed[i], protected[i], started[i], last_visit[i],
                        tally[i], cells[i], episode, epsilon, states[i],
                        Walks(walk[i], best_walk[i], on_best[i], goals[i], bound[i]), rules,
                    )  # fmt: skip
                t = 0
                n_live = n_robots
                while n_live > 0:
                    # The robots still on the grid, compacted: entry j is robot on_grid[j], and
                    # the rule's arrays hold the first n_live entries only (finished robots hold
                    # no tile, so leaving them out changes nothing but the loops' length).
                    resolve_moves_into(
                        cells[:n_live], actions[:n_live], live[:n_live], obstacle, goal,
                        new_cells[:n_live], bumped[:n_live], reached[:n_live], target[:n_live],
                        flags[:, :n_live], claim,
                    )  # fmt: skip
                    t += 1
                    kept = 0
                    for j in range(n_live):
                        i = on_grid[j]
                        reward = step_reward(
                            bumped[j], reached[j], move_reward, goal_reward, bump_reward
                        )
                        # The env's episode end: the goal terminates, max_cycles truncates.
                        action = transition(
                            q[i], e[i], trace[i], trace_len[i], allowed[i], protected[i],
                            last_visit[i], tally[i], cells[j], actions[j], reward, new_cells[j],
                            bumped[j], reached[j], t >= max_cycles, episode, epsilon, states[i],
                            td, counts[i], left[i], started[i], eliminated[i], eliminated_by[i],
                            action_targets, neighbours,
                            Walks(walk[i], best_walk[i], on_best[i], goals[i], bound[i]), rules,
                        )  # fmt: skip
                        if action != DONE:
                            if prefetching:  # the row of the cell it aims at (PREFETCH_ABOVE)
                                prefetch(q[i], action_targets[new_cells[j], action])
                            on_grid[kept] = i
                            cells[kept] = new_cells[j]
                            actions[kept] = action
                            kept += 1
                    n_live = kept
                    if prefetching and records:
                        # The records the robots' next steps write and the masks they read, in
                        # a loop of its own: written in the step's loop, the hints' code slowed
                        # the small worlds, where none is issued (docs/performance.md).
                        for j in range(n_live):
                            i = on_grid[j]
                            aim = action_targets[cells[j], actions[j]]
                            prefetch(counts[i], cells[j])
                            prefetch(left[i], cells[j])
                            prefetch(allowed[i], aim)
                            prefetch_entry(last_visit[i], aim)
                for i in range(n_robots):
                    end_episode(
                        q[i], insignificance[i], eliminated[i], protected[i], allowed[i],
                        last_visit[i], neighbours, action_targets, episode, active[k],
                        thresholds[k], rules, tally[i], counts[i], left[i], started[i],
                        eliminated_by[i],
                        Walks(walk[i], best_walk[i], on_best[i], goals[i], bound[i]),
                        sweep_scratch,
                    )  # fmt: skip
                    # Not only when the sweep eliminated: with timing "step" states also go
                    # during the episode.
                    if keep.eliminations:
                        for s in range(n_states):
                            if eliminated[i, s] and eliminated_at[i, s] == 0:
                                eliminated_at[i, s] = episode
                    for c in range(TALLY_SIZE):
                        out_tally[run, k, i, c] = tally[i, c]
            _copy_out(run, q, eliminated_at, eliminated_by, keep, out)

    return run_range


def allocate_outputs(n_runs, n_robots, n_states, n_actions, n_episodes, keep: Keep) -> Outputs:
    """The zeroed :class:`Outputs` of ``n_runs`` runs (the kept arrays only)."""
    return Outputs(
        np.zeros((n_runs, n_episodes, n_robots, TALLY_SIZE)),
        np.zeros((n_runs if keep.q else 0, n_robots, n_states, n_actions)),
        np.zeros((n_runs if keep.eliminations else 0, n_robots, n_states), dtype=np.int64),
        np.zeros((n_runs, n_robots, n_states), dtype=np.int8),
    )


#: Chunks of runs per thread that :func:`run_runs` hands out, so that no thread idles long.
CHUNKS_PER_THREAD = 4


def run_runs(kernel, world, schedules, td, rules, rng_states, trace_capacity, keep, threads):
    """Every run of ``rng_states: (n_runs, n_robots, 4)`` through ``kernel``
    (:func:`compile_kernel`) on ``threads`` threads, each taking the next chunk of runs as it
    finishes one; returns the :class:`Outputs` arrays. Runs are independent and write only
    their own rows, so the result does not depend on the threads."""
    n_runs, n_robots = rng_states.shape[0], rng_states.shape[1]
    n_states, n_actions = world.action_targets.shape
    out = allocate_outputs(n_runs, n_robots, n_states, n_actions, len(schedules.epsilon), keep)
    head = (world, schedules, td, rules, rng_states, trace_capacity, keep)
    sizes = (n_robots, n_states, n_actions, trace_capacity, keep.eliminations)
    sizes += (world.max_cycles, rules.shared.tracks_walk)
    threads = max(1, min(threads, n_runs))
    if threads == 1:
        kernel(*head, 0, n_runs, out, work_arrays(*sizes))
        return out
    chunk = -(-n_runs // (CHUNKS_PER_THREAD * threads))
    starts = iter(range(0, n_runs, chunk))
    lock = threading.Lock()
    failures: list[BaseException] = []

    def work() -> None:
        arrays = work_arrays(*sizes)
        while not failures:
            with lock:
                first = next(starts, None)
            if first is None:
                return
            try:
                kernel(*head, first, min(first + chunk, n_runs), out, arrays)
            except BaseException as error:  # re-raised in the calling thread
                failures.append(error)

    workers = [
        threading.Thread(target=work, name=f"ose-marl-runs-{k}", daemon=True)
        for k in range(threads - 1)
    ]
    for worker in workers:
        worker.start()
    try:
        work()  # this thread is one of them
    finally:
        for worker in workers:
            worker.join()
    if failures:
        raise failures[0]
    return out
