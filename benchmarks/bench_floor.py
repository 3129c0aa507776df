"""The floor: a minimal compiled loop of the engine's kind of work, timed beside the real kernel.

The floor is what a robot-step costs when nothing but the method's core is done: 3 robots on the
paper map, epsilon-greedy over 5 actions with a random tie-break, moves blocked by edges and
obstacles (a precomputed move table), collisions by a per-cell claim count (a robot whose cell
is claimed by several robots, or held by another robot, stays), Watkins Q(lambda) with the
pruning of :mod:`ose_marl.learning.td` (on a trace list of its own, of (state, action) pairs
where the engine keeps flat unsigned indices), and no OSE. It is written for this benchmark,
not imported from the engine, so the gap between the two is the engine's cost, measured in one
process on any machine.

The floor then takes the engine's parts one at a time, each a compile-time switch (a closure
constant, so a part switched off leaves no code behind):

- ``rule``: the environment's full collision rule (:func:`ose_marl.envs.core.resolve_moves_into`:
  swaps, chains, rings) instead of the claim count;
- ``streams``: every robot draws from its own xoshiro256** stream (:mod:`ose_marl.learning.rng`)
  instead of numba's one global generator;
- ``tally``: the per-step float tally of steps, return and bumps (:mod:`ose_marl.learning.episode`);
- ``ose``: OSE's bookkeeping: the allowed-action mask in every choice and max, the visit and
  move records, and the end-of-episode sweep (:func:`ose_marl.learning.rules.ose.eliminate_step`)
  from episode 5.

The engine's rows follow: each algorithm, OSE, dead-end filling and path-bound elimination
(docs/semantics.md#path-bound) on the paper map, and both algorithms and path-bound elimination
on the large world, with the rate of path-bound elimination's Q(lambda) over Q(lambda)'s.

Rates are robot-steps per CPU second of this process (``time.process_time``), one thread, best
of ``--repeats``; every row of one run is measured alternately in the same process, so the rows
compare with each other even on a busy machine, and the ratio to the floor is the figure to quote.

    python benchmarks/bench_floor.py             # 100 runs x 100 episodes per row
    python benchmarks/bench_floor.py --smoke     # 2 runs x 5 episodes, a 20 x 20 world: keeps
                                                 # the script working
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np
from machine import describe_machine

from ose_marl.config import TrainConfig
from ose_marl.envs.core import N_ACTIONS, NO_ROBOT, STAY, resolve_moves_into
from ose_marl.envs.core import action_targets as make_action_targets
from ose_marl.envs.core import neighbours as make_neighbours
from ose_marl.envs.maps import load_map
from ose_marl.learning.engine import run_batch
from ose_marl.learning.intrinsics import keep_alive, unowned
from ose_marl.learning.rng import next_double, robot_states
from ose_marl.learning.rules.ose import eliminate_step, ose_params
from ose_marl.learning.td import td_params, trace_capacity
from ose_marl.studies.scaling import rung_config

#: The parts the floor can take from the engine, in the order of the breakdown.
PARTS = ("rule", "streams", "tally", "ose")


def blocked_moves(obstacle: np.ndarray) -> np.ndarray:
    """The floor's move table: the cell each action leads to, or the cell itself when an edge or
    an obstacle blocks it: ``(height * width, 5)`` int64."""
    height, width = obstacle.shape
    targets = make_action_targets(height, width)
    flat = obstacle.reshape(-1)
    cells = np.arange(height * width)[:, None]
    # action_targets clamps a move off the grid to the cell itself; an obstacle blocks too.
    return np.where(flat[targets], cells, targets)


def make_floor(rule: bool = False, streams: bool = False, tally: bool = False, ose: bool = False):
    """The floor loop with the given parts of the engine switched on (see the module docstring)."""

    @numba.njit(error_model="numpy")
    def floor(
        obstacle, goal, starts, moves, targets, neighbours, epsilons, thresholds, rewards,
        max_cycles,
        alpha, gamma, trace_decay, cutoff, capacity, rng_states, seed, ose_settings,
    ):  # fmt: skip
        """Every run's episodes; returns the robot-steps taken."""
        np.random.seed(seed)
        n_runs, n_robots = rng_states.shape[0], rng_states.shape[1]
        n_states = moves.shape[0]
        width = obstacle.shape[1]
        decay = gamma * trace_decay
        robot_steps = 0
        obstacle, goal = unowned((obstacle, goal))
        for run in range(n_runs):
            q = np.zeros((n_robots, n_states, N_ACTIONS))
            e = np.zeros((n_robots, capacity))
            trace = np.zeros((n_robots, capacity, 2), dtype=np.int64)
            trace_len = np.zeros(n_robots, dtype=np.int64)
            states = rng_states[run].copy()
            allowed = np.ones((n_robots, n_states, N_ACTIONS), dtype=np.bool_)
            last_visit = np.zeros((n_robots, n_states), dtype=np.int64)
            counts = np.zeros((n_robots, n_states, N_ACTIONS), dtype=np.int64)
            left = np.zeros((n_robots, n_states, N_ACTIONS), dtype=np.bool_)
            insignificance = np.zeros((n_robots, n_states))
            eliminated = np.zeros((n_robots, n_states), dtype=np.bool_)
            protected = np.zeros((n_robots, n_states), dtype=np.bool_)
            tallies = np.zeros((n_robots, 4))
            cells = np.empty(n_robots, dtype=np.int64)
            actions = np.empty(n_robots, dtype=np.int64)
            live = np.empty(n_robots, dtype=np.bool_)
            new_cells = np.empty(n_robots, dtype=np.int64)
            bumped = np.empty(n_robots, dtype=np.bool_)
            reached = np.empty(n_robots, dtype=np.bool_)
            target = np.empty(n_robots, dtype=np.int64)
            flags = np.empty((2, n_robots), dtype=np.bool_)
            claim = np.full(n_states, NO_ROBOT, dtype=np.int64)
            claims = np.zeros(n_states, dtype=np.int64)
            holder = np.full(n_states, -1, dtype=np.int64)
            # The engine's trick (ose_marl.learning.intrinsics.unowned): no reference counts in the
            # loop.
            owners = (
                q, e, trace, trace_len, states, allowed, last_visit, counts, left,
                insignificance, eliminated, protected, tallies, cells, actions, live, new_cells,
                bumped, reached, target, flags, claim, claims, holder,
            )  # fmt: skip
            (
                q, e, trace, trace_len, states, allowed, last_visit, counts, left,
                insignificance, eliminated, protected, tallies, cells, actions, live, new_cells,
                bumped, reached, target, flags, claim, claims, holder,
            ) = unowned(owners)  # fmt: skip
            for k in range(epsilons.shape[0]):
                epsilon = epsilons[k]
                for i in range(n_robots):
                    cells[i] = starts[i]
                    live[i] = True
                    trace_len[i] = 0
                    if tally:
                        tallies[i, :] = 0.0
                    if ose:
                        last_visit[i, cells[i]] = k + 1
                    actions[i] = _choose(q, allowed, i, cells[i], epsilon, states)
                t = 0
                n_live = n_robots
                while n_live > 0:
                    t += 1
                    if rule:
                        resolve_moves_into(
                            cells, actions, live, obstacle, goal, new_cells, bumped, reached,
                            target, flags, claim,
                        )  # fmt: skip
                    else:
                        for i in range(n_robots):
                            if live[i]:
                                holder[cells[i]] = i
                                target[i] = moves[cells[i], actions[i]]
                                claims[target[i]] += 1
                        for i in range(n_robots):
                            if live[i]:
                                goes = target[i] != cells[i] and claims[target[i]] == 1
                                goes = goes and holder[target[i]] < 0
                                new_cells[i] = target[i] if goes else cells[i]
                                bumped[i] = not goes and actions[i] != STAY
                                reached[i] = goes and goal[target[i] // width, target[i] % width]
                        for i in range(n_robots):
                            if live[i]:
                                holder[cells[i]] = -1
                                claims[target[i]] = 0
                    for i in range(n_robots):
                        if not live[i]:
                            continue
                        robot_steps += 1
                        cell, action, next_cell = cells[i], actions[i], new_cells[i]
                        reward = rewards[0]
                        if reached[i]:
                            reward = rewards[1]
                        elif bumped[i]:
                            reward = rewards[2]
                        if tally:
                            tallies[i, 0] += 1.0
                            tallies[i, 1] += reward
                            if bumped[i]:
                                tallies[i, 2] += 1.0
                        if ose:
                            last_visit[i, next_cell] = k + 1
                            counts[i, cell, action] += 1
                            if next_cell != cell:
                                left[i, cell, action] = True
                        done = reached[i] or t >= max_cycles
                        next_action = STAY
                        if not reached[i]:
                            next_action = _choose(q, allowed, i, next_cell, epsilon, states)
                        if reached[i]:
                            if ose:
                                protected[i, next_cell] = True
                            goal_target = reward
                            exploratory = False
                        else:
                            best = -np.inf
                            for a in range(N_ACTIONS):
                                value = q[i, next_cell, a]
                                if (not ose or allowed[i, next_cell, a]) and value > best:
                                    best = value
                            goal_target = reward + gamma * best
                            exploratory = q[i, next_cell, next_action] < best
                        step = alpha * (goal_target - q[i, cell, action])
                        kept = 0
                        listed = False
                        for j in range(trace_len[i]):
                            s, a = trace[i, j, 0], trace[i, j, 1]
                            eligibility = e[i, j]
                            if s == cell and a == action:
                                listed = True
                                eligibility += 1.0
                            q[i, s, a] += step * eligibility
                            eligibility *= decay
                            if eligibility >= cutoff:
                                trace[i, kept, 0] = s
                                trace[i, kept, 1] = a
                                e[i, kept] = eligibility
                                kept += 1
                        if not listed:
                            q[i, cell, action] += step
                            if decay >= cutoff:
                                trace[i, kept, 0] = cell
                                trace[i, kept, 1] = action
                                e[i, kept] = decay
                                kept += 1
                        trace_len[i] = 0 if reached[i] or exploratory or decay == 0.0 else kept
                        cells[i] = next_cell
                        actions[i] = next_action
                        if done:
                            live[i] = False
                            n_live -= 1
                if ose and k + 1 >= 5:
                    for i in range(n_robots):
                        eliminate_step(
                            q[i], insignificance[i], eliminated[i], protected[i], allowed[i],
                            neighbours, targets, thresholds[k], last_visit[i], k + 1, ose_settings,
                        )  # fmt: skip
            keep_alive(owners)
        return robot_steps

    @numba.njit(inline="always")
    def _draw(states, i):
        return next_double(states[i]) if streams else np.random.random()

    @numba.njit(inline="always")
    def _choose(q, allowed, i, cell, epsilon, states):
        """epsilon-greedy with a uniform tie-break; over the allowed actions with ``ose``. It
        indexes the robot's row rather than taking a view of it, as the engine's kernels do."""
        coin = _draw(states, i)
        pick = _draw(states, i)
        if coin < epsilon:
            if not ose:
                return int(pick * N_ACTIONS)
            n_allowed = 0
            for a in range(N_ACTIONS):
                n_allowed += allowed[i, cell, a]
            choice = int(pick * n_allowed)
            for a in range(N_ACTIONS):
                if allowed[i, cell, a]:
                    if choice == 0:
                        return a
                    choice -= 1
        best = -np.inf
        n_best = 0
        for a in range(N_ACTIONS):
            if not ose or allowed[i, cell, a]:
                value = q[i, cell, a]
                if value > best:
                    best = value
                    n_best = 1
                elif value == best:
                    n_best += 1
        choice = int(pick * n_best)
        for a in range(N_ACTIONS):
            if (not ose or allowed[i, cell, a]) and q[i, cell, a] == best:
                if choice == 0:
                    return a
                choice -= 1
        return STAY

    return floor


def floor_arguments(config: TrainConfig, seeds) -> tuple:
    """The floor's arguments for ``config``'s world and learner, one run per seed."""
    world = config.map
    height, width = world.height, world.width
    td = td_params(config.learner)
    episodes = range(1, config.episodes + 1)
    return (
        np.ascontiguousarray(world.obstacle),
        np.ascontiguousarray(world.goal),
        np.asarray(world.starts, dtype=np.int64),
        blocked_moves(world.obstacle),
        make_action_targets(height, width),
        make_neighbours(height, width, config.elimination.connectivity),
        np.array([config.learner.epsilon(k) for k in episodes]),
        np.array([config.elimination.threshold(k) for k in episodes]),
        np.array(config.rewards, dtype=np.float64),
        config.max_cycles,
        td.alpha,
        td.gamma,
        td.trace_decay,
        td.trace_cutoff,
        trace_capacity(height * width, N_ACTIONS, td),
        np.stack([robot_states(int(seed), world.n_robots) for seed in seeds]),
        int(seeds[0]),
        ose_params(config.elimination),
    )


def rate(job, repeats: int) -> float:
    """The best robot-steps per CPU second of ``repeats`` calls of ``job`` (returns steps)."""
    best = 0.0
    for _ in range(repeats):
        started = time.process_time()
        steps = job()
        best = max(best, steps / max(time.process_time() - started, 1e-9))
    return best


#: The large world of the scaling target (at least 0.8x the paper map's rate).
LARGE = "random-100x100-r32-s1"
#: Path-bound elimination's Q(lambda) against Q(lambda)'s rate: on the paper map, on LARGE.
PATH_BOUND_TARGETS = (0.85, 0.7)


def rows(runs: int, episodes: int, large: str) -> list[tuple[str, object]]:
    """(name, job) of every row of the table: the floor, each part added, the real kernel, and
    the kernel on ``large`` (one run, the scaling study's episodes and max_cycles)."""
    seeds = list(range(runs))
    base = TrainConfig().override(
        {"episodes": episodes, "elimination.enabled": False, "learner.algorithm": "q_lambda"}
    )
    lambda0 = base.override({"learner.trace_decay": 0.0})
    ose = base.override({"elimination.enabled": True, "elimination.start": 5})
    sarsa = base.override({"learner.algorithm": "sarsa_lambda"})
    sarsa_ose = ose.override({"learner.algorithm": "sarsa_lambda"})
    dead_end = base.override({"elimination.enabled": True, "elimination.rule": "dead_end"})
    path_bound = {"elimination.enabled": True, "elimination.rule": "path_bound"}

    def floor_job(config, **parts):
        kernel = make_floor(**parts)
        arguments = floor_arguments(config, seeds)
        return lambda: kernel(*arguments)

    def engine_job(config, runs=seeds):
        return lambda: int(run_batch(config, runs, threads=1, keep_tables=False).steps.sum())

    world = rung_config(load_map(large), base).override({"episodes": episodes})

    table = [
        ("floor, lambda = 0", floor_job(lambda0)),
        ("floor, lambda = 0.5", floor_job(base)),
    ]
    for part in PARTS:
        table.append((f"floor + {part}", floor_job(ose if part == "ose" else base, **{part: True})))
    every = dict.fromkeys(PARTS, True)
    table.append(("floor + every part (OSE-Q)", floor_job(ose, **every)))
    table += [
        ("engine Q(lambda), lambda = 0", engine_job(lambda0)),
        ("engine Q(lambda)", engine_job(base)),
        ("engine SARSA(lambda)", engine_job(sarsa)),
        ("engine OSE-Q(lambda) p=5", engine_job(ose)),
        ("engine OSE-SARSA(lambda) p=5", engine_job(sarsa_ose)),
        ("engine DeadEnd-Q(lambda)", engine_job(dead_end)),
        ("engine PathBound-Q(lambda)", engine_job(base.override(path_bound))),
        ("engine Q(lambda), large world", engine_job(world, [0])),
        (
            "engine SARSA(lambda), large world",
            engine_job(world.override({"learner.algorithm": "sarsa_lambda"}), [0]),
        ),
        ("engine PathBound-Q, large world", engine_job(world.override(path_bound), [0])),
    ]
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="2 runs x 5 episodes (CI)")
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per row, best kept")
    args = parser.parse_args()
    runs, episodes, repeats = (2, 5, 1) if args.smoke else (args.runs, args.episodes, args.repeats)
    numba.set_num_threads(1)
    large = "open-20x20-r10-s0" if args.smoke else LARGE
    table = rows(runs, episodes, large)
    for _, job in table:
        job()  # compile before timing
    rates = {name: 0.0 for name, _ in table}
    # Rows alternate within each repeat, so a slow spell of the machine hits every row alike.
    for _ in range(repeats):
        for name, job in table:
            rates[name] = max(rates[name], rate(job, 1))
    floor = rates["floor, lambda = 0.5"]
    print(f"machine: {describe_machine()}")
    print(
        f"paper map, {runs} runs x {episodes} episodes, one thread, best of {repeats}; large "
        f"world: {large}, one run, max_cycles 5 x cells"
    )
    print(f"{'':34} {'M robot-steps / CPU s':>22} {'x floor':>8}")
    for name, value in rates.items():
        print(f"{name:34} {value / 1e6:22.2f} {value / floor:8.2f}")
    for algorithm in ("Q(lambda)", "SARSA(lambda)"):
        ratio = rates[f"engine {algorithm}, large world"] / rates[f"engine {algorithm}"]
        print(f"{algorithm}: large world / paper map = {ratio:.2f} (target >= 0.8)")
    for world, q_row, target in (
        ("paper map", "engine Q(lambda)", PATH_BOUND_TARGETS[0]),
        ("large world", "engine Q(lambda), large world", PATH_BOUND_TARGETS[1]),
    ):
        suffix = "(lambda)" if world == "paper map" else ", large world"
        ratio = rates[f"engine PathBound-Q{suffix}"] / rates[q_row]
        print(f"PathBound-Q / Q(lambda), {world} = {ratio:.2f} (target >= {target})")


if __name__ == "__main__":
    main()
