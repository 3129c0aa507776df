"""Path-bound elimination (docs/semantics.md#path-bound) and the best walk
(docs/semantics.md#best-walk): hand-drawn cases with their eliminated sets computed by hand, the
kernel against a plain reference of the rule, the bound's records, and the guarantees (never
walled off, never a cell of the best walk, and with ``protect_best_walk`` no rule walls a robot
off after its first success) with 1, 3 and 8 robots."""

from __future__ import annotations

from collections import deque

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ose_marl.config import (
    MAX_CLOSED_AFTER,
    MAX_CYCLES,
    EliminationConfig,
    LearnerConfig,
    PathBoundConfig,
    TrainConfig,
)
from ose_marl.envs.core import action_targets, neighbours
from ose_marl.envs.maps import GridMap, generate_map, goal_distances, parse_map
from ose_marl.evaluation.walled_off import walled_off
from ose_marl.learning.engine import run_batch
from ose_marl.learning.hooks import NullRecorder
from ose_marl.learning.learners import Learner
from ose_marl.learning.rng import robot_states
from ose_marl.learning.rules import rule_params
from ose_marl.learning.rules.dead_end import MOVES, known_closed
from ose_marl.learning.rules.path_bound import (
    BOUND_SIZE,
    BY_PATH_BOUND,
    DIRTY,
    LENGTH,
    NO_BOUND,
    NO_SHIELD,
    PathBoundParams,
    bound_states,
    closes_a_move,
    record_success,
)
from ose_marl.learning.training import train


def params(slack: int = 0, closed_after: int = 3, guard: bool = True) -> PathBoundParams:
    return PathBoundParams(True, closed_after, guard, slack, False)


class Record:
    """One robot's record (docs/semantics.md#path-bound-records) as if, alone, it had stood on
    ``visited`` and tried every move there ``tries`` times (a move leaves exactly when the true
    map lets it), and had reached the map's goal: L is set by :meth:`bound`."""

    def __init__(self, world: GridMap, visited, *, tries: int = 3):
        n_states = world.height * world.width
        self.world = world
        self.targets = action_targets(world.height, world.width)
        self.neighbours = neighbours(world.height, world.width)
        self.counts = np.zeros((n_states, 5), dtype=np.int64)
        self.left = np.zeros((n_states, 5), dtype=np.bool_)
        self.last_visit = np.zeros(n_states, dtype=np.int64)
        free = ~world.obstacle.reshape(-1)
        for cell in visited:
            self.last_visit[cell] = 1
            for move in range(MOVES):
                target = self.targets[cell, move]
                self.counts[cell, move] = tries
                self.left[cell, move] = target != cell and free[target]
        self.start = int(world.starts[0])
        self.started = np.zeros(n_states, dtype=np.bool_)
        self.started[self.start] = True
        self.goals = world.goal.reshape(-1).copy()
        self.protected = self.goals.copy()  # the episodes terminated there
        self.eliminated = np.zeros(n_states, dtype=np.bool_)
        self.eliminated_by = np.zeros(n_states, dtype=np.int8)
        self.allowed = np.ones((n_states, 5), dtype=np.bool_)
        self.record = np.zeros(BOUND_SIZE, dtype=np.int64)

    def bound(self, length: int, settings=None, shielded_episode: int = NO_SHIELD) -> int:
        self.record[LENGTH] = length
        return bound_states(
            self.eliminated, self.eliminated_by, self.protected, self.started, self.allowed,
            self.counts, self.left, self.last_visit, self.goals, self.record, self.targets,
            self.neighbours, self.start, shielded_episode, settings or params(),
        )  # fmt: skip

    def free_eliminated(self) -> list[tuple[int, int]]:
        free = ~self.world.obstacle.reshape(-1)
        rows, cols = np.divmod(np.flatnonzero(self.eliminated & free), self.world.width)
        return list(zip(rows.tolist(), cols.tolist(), strict=True))

    def obstacles_eliminated(self) -> bool:
        return bool(self.eliminated[self.world.obstacle.reshape(-1)].all())


def everywhere(world: GridMap) -> np.ndarray:
    return np.flatnonzero(~world.obstacle.reshape(-1))


# -- hand-drawn cases -------------------------------------------------------------------------

#: A corridor from the start to the goal, 5 moves, with a pocket of two cells below its middle.
POCKET = "0....G\n##.###\n##.###"


def test_a_corridor_loses_its_side_pocket_once_l_is_known():
    # L = 5 (the corridor). The pocket's (1, 2): d_s = 3, d_g = 1 + 3 = 4, 7 > 5; (2, 2): 4 + 5
    # = 9 > 5. Every corridor cell has d_s + d_g = 5. The obstacles were tried 3 times from every
    # side and never entered: no edge leads into them, so they cannot be reached and go too
    # (they change nothing: an obstacle is never entered anyway).
    world = parse_map(POCKET)
    record = Record(world, everywhere(world))
    assert record.bound(5) == 2 + int(world.obstacle.sum())
    assert record.free_eliminated() == [(1, 2), (2, 2)]
    assert record.obstacles_eliminated()
    assert (record.eliminated_by[record.eliminated] == BY_PATH_BOUND).all()
    # Entering E is no longer allowed: S from (0, 2) aims at (1, 2).
    assert not record.allowed[2, 1] and record.allowed[2, 4]


def test_slack_keeps_the_ways_within_l_plus_slack():
    # With slack 2 the bound is 7: (1, 2) (7) stays, (2, 2) (9) goes.
    world = parse_map(POCKET)
    record = Record(world, everywhere(world))
    record.bound(5, params(slack=2))
    assert record.free_eliminated() == [(2, 2)]


#: Two ways from the start (1, 0) to the goal (1, 4): above, 6 moves; below, 10 moves.
TWO_WAYS = ".....\n0###G\n.###.\n.###.\n....."
#: The lower way's cells in its order p1 .. p9 from the start: d_s(p_i) = i, and d_g(p_i) =
#: min(10 - i, i + 6) (on along the lower way, or back to the start and along the upper one),
#: so d_s + d_g is 8 for p1 and 10 for every other; every cell of the upper way has 6.
LOWER = [(2, 0), (3, 0), (4, 0), (4, 1), (4, 2), (4, 3), (4, 4), (3, 4), (2, 4)]


def test_of_two_ways_the_longer_goes_once_l_is_the_shorter():
    world = parse_map(TWO_WAYS)
    record = Record(world, everywhere(world))
    record.bound(6)
    assert record.free_eliminated() == sorted(LOWER)
    # The start, the goal and the upper way stay: the robot is not walled off.
    assert not walled_off(world, record.eliminated[None])[0]


def test_the_bound_tightens_as_l_drops():
    world = parse_map(TWO_WAYS)
    record = Record(world, everywhere(world))
    assert record.bound(10) == int(world.obstacle.sum())  # every free cell within 10
    assert record.free_eliminated() == []
    record.bound(8)  # p2 .. p9 have 10 > 8, p1 has 8
    assert record.free_eliminated() == sorted(LOWER[1:])
    record.bound(6)  # p1 now too (its d_g is 7, back through the start)
    assert record.free_eliminated() == sorted(LOWER)


def test_cells_never_seen_are_assumed_free():
    # The robot knows only the corridor's row; the two rows below it it never stood on, so every
    # move into them is an edge. L = 4: a cell of row 1 needs 1 + 4 + 1 = 6 moves, of row 2, 8.
    world = parse_map("0...G\n.....\n.....")
    visited = list(range(5))
    record = Record(world, visited)
    record.bound(4)
    assert record.free_eliminated() == [(r, c) for r in (1, 2) for c in range(5)]
    record = Record(world, visited)
    record.bound(4, params(slack=2))
    assert record.free_eliminated() == [(2, c) for c in range(5)]


def test_the_start_the_goals_and_the_shielded_cells_are_protected():
    world = parse_map(TWO_WAYS)
    record = Record(world, everywhere(world))
    record.last_visit[[10, 21]] = 7  # (2, 0) and (4, 1) stood on in episode 7
    record.bound(6, shielded_episode=7)
    assert record.free_eliminated() == sorted(set(LOWER) - {(2, 0), (4, 1)})
    assert not record.eliminated[world.starts[0]] and not record.eliminated[9]  # start, goal


def test_the_visited_guard_keeps_a_move_blocked_by_a_robot_open():
    # (0, 1) tried E three times without leaving, but (0, 2) has been stood on: a robot was
    # there, so the move stays an edge (docs/semantics.md#known-closed) and nothing goes. Without
    # the guard the move is closed, and (0, 1), (0, 2), (0, 3) lie on no way within L: a walk
    # of L moves through them has all its moves left, so that record never comes with such an L,
    # but it shows what the guard is for.
    world = parse_map("0...G")
    record = Record(world, everywhere(world))
    record.left[1, 3] = False
    assert record.bound(4) == 0
    assert record.bound(4, params(guard=False)) == 3
    assert record.free_eliminated() == [(0, 1), (0, 2), (0, 3)]


def test_a_move_closes_on_its_kth_failed_try_into_a_cell_never_stood_on():
    # What sets the bound's dirty flag after a step: the only way a step takes an edge away.
    targets = action_targets(1, 4)
    counts, left = np.zeros((4, 5), dtype=np.int64), np.zeros((4, 5), dtype=np.bool_)
    visits = np.array([1, 0, 0, 0], dtype=np.int64)
    closed = []
    for _ in range(4):
        counts[0, 3] += 1  # E from (0, 0), which fails
        closed.append(closes_a_move(0, 3, 0, targets, counts, left, visits, params()))
    assert closed == [False, False, True, False]  # on the third try, once
    counts[0, 0] = 3  # N: off the grid, known closed from the start: no news
    assert not closes_a_move(0, 0, 0, targets, counts, left, visits, params())
    counts[0, 3] = 3
    visits[1] = 1  # (0, 1) has been stood on: with the guard a failed move into it never closes
    assert not closes_a_move(0, 3, 0, targets, counts, left, visits, params())
    assert closes_a_move(0, 3, 0, targets, counts, left, visits, params(guard=False))
    assert not closes_a_move(0, 3, 1, targets, counts, left, visits, params())  # it left
    left[0, 3] = True  # once a move has left, it never closes
    assert not closes_a_move(0, 3, 0, targets, counts, left, visits, params(guard=False))


def test_the_best_walk_is_the_first_walk_of_the_fewest_steps():
    n_states = 12
    walk, best = np.zeros(20, dtype=np.int64), np.zeros(20, dtype=np.int64)
    on_best, goals = np.zeros(n_states, dtype=np.bool_), np.zeros(n_states, dtype=np.bool_)
    protected = np.zeros(n_states, dtype=np.bool_)
    record = np.zeros(BOUND_SIZE, dtype=np.int64)
    record[LENGTH] = NO_BOUND

    def success(cells, shield=False):
        walk[: len(cells)] = cells
        steps = len(cells) - 1
        return record_success(walk, best, on_best, goals, protected, record, steps, shield)

    assert success([0, 1, 2, 3, 7, 11])  # the first success: L = 5
    assert record[LENGTH] == 5 and record[DIRTY] == 1
    record[DIRTY] = 0
    assert not success([0, 4, 8, 9, 10, 11])  # as short: the first one stays
    assert not success([0, 1, 1, 2, 3, 7, 11])  # longer
    assert record[DIRTY] == 0 and best[:6].tolist() == [0, 1, 2, 3, 7, 11]
    assert np.flatnonzero(on_best).tolist() == [0, 1, 2, 3, 7, 11]
    assert np.flatnonzero(goals).tolist() == [11]
    assert not protected.any()  # nothing protected without protect_best_walk
    # With protect_best_walk the best walk's cells are protected; a shorter walk takes the
    # protection over, and the old cells keep it only if they are goals.
    assert not success([0, 1, 5, 6, 7, 11], shield=True)  # as short again: no change
    assert success([0, 4, 5, 6, 10], shield=True)  # to another goal, L = 4
    assert np.flatnonzero(protected).tolist() == [0, 4, 5, 6, 10, 11]
    assert success([0, 4, 8, 9], shield=True)  # L = 3
    assert np.flatnonzero(protected).tolist() == [0, 4, 8, 9, 10, 11]
    assert np.flatnonzero(on_best).tolist() == [0, 4, 8, 9]
    assert record[LENGTH] == 3 and best[:4].tolist() == [0, 4, 8, 9]


# -- the kernel against the rule as docs/semantics.md#path-bound-elimination reads ---------------


def reference_bound(record: Record, length: int, settings: PathBoundParams) -> np.ndarray:
    """The rule written as plainly as docs/semantics.md#path-bound-elimination reads: edges from
    the known-closed test, both breadth-first searches in Python, every unprotected state over
    the bound or unreachable into E, again until nothing changes."""
    eliminated = record.eliminated.copy()
    n_states = eliminated.shape[0]

    def edge(cell, move):
        return not known_closed(
            cell, move, record.targets, eliminated, record.counts, record.left,
            record.last_visit, settings,
        )  # fmt: skip

    def search(sources, step):
        distance = {cell: 0 for cell in sources}
        queue = deque(sources)
        while queue:
            cell = queue.popleft()
            for other in step(cell):
                if other not in distance:
                    distance[other] = distance[cell] + 1
                    queue.append(other)
        return distance

    def forward(cell):
        if record.goals[cell]:
            return []
        return [record.targets[cell, m] for m in range(MOVES) if edge(cell, m)]

    def backward(cell):
        return [
            s
            for s in range(n_states)
            for m in range(MOVES)
            if s != cell and record.targets[s, m] == cell and edge(s, m)
        ]

    while True:
        from_start = search([record.start], forward)
        to_goal = search([s for s in range(n_states) if record.goals[s] and not eliminated[s]],
                         backward)  # fmt: skip
        out = [
            s
            for s in range(n_states)
            if not (eliminated[s] or record.protected[s] or record.started[s])
            and (
                s not in from_start
                or s not in to_goal
                or from_start[s] + to_goal[s] > length + settings.slack
            )
        ]
        if not out:
            return eliminated
        eliminated[out] = True


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10**6),
    kind=st.sampled_from(["maze", "random", "rooms", "open"]),
    slack=st.integers(0, 3),
    guard=st.booleans(),
)
def test_the_kernel_is_the_rule_and_one_pass_is_its_fixpoint(seed, kind, slack, guard):
    # A record with noise (moves that failed against robots, cells never stood on, few tries),
    # L anywhere from the shortest path to twice it: the kernel's set is the reference's, and a
    # second pass finds nothing (the one-pass argument of bound_states).
    world = generate_map(kind, 7, 7, 1, seed)
    rng = np.random.default_rng(seed)
    visited = [s for s in everywhere(world) if rng.random() < 0.8]
    record = Record(world, visited)
    record.counts[...] = rng.integers(0, 5, size=record.counts.shape)
    record.left &= rng.random(record.left.shape) < 0.7
    shortest = int(goal_distances(world.obstacle, world.goal).reshape(-1)[record.start])
    length = int(rng.integers(shortest, 2 * shortest + 1))
    settings = params(slack=slack, guard=guard)
    expected = reference_bound(record, length, settings)
    record.bound(length, settings)
    np.testing.assert_array_equal(record.eliminated, expected)
    assert record.bound(length, settings) == 0


# -- whole runs: the guarantees, with 1, 3 and 8 robots ------------------------------------------


def all_eliminated(learners: dict[str, Learner]) -> np.ndarray:
    return np.stack([learner.eliminated for learner in learners.values()])


class Guarantees(NullRecorder):
    """Checks after every episode (E only grows, so every elimination inside an episode left a
    subset of this E): no robot walled off (all robots, or with ``after_success`` those that have
    reached a goal), no cell of a best walk in E; and that the bound's records leave nothing for
    a bound applied afresh."""

    def __init__(self, world: GridMap, *, after_success: bool = False, check_bound: bool = True):
        self.world = world
        self.after_success = after_success
        self.check_bound = check_bound
        self.checked = 0
        self.bounded = 0

    def on_episode_end(self, episode, learners, rows):
        walled = walled_off(self.world, all_eliminated(learners))
        for index, learner in enumerate(learners.values()):
            # Its start may be in E (OSE's, before the first success): a start does not wall a
            # robot in (docs/semantics.md#walled-off), and it stands there at every step it stays.
            best = learner.best_walk
            cells = best[best != self.world.starts[index]]
            assert not learner.eliminated[cells].any(), f"episode {episode}: best walk cut"
            if not self.after_success or learner.best_length is not None:
                assert not walled[index], f"episode {episode}: robot {index} walled off"
            if self.check_bound and learner.best_length is not None:
                self.check_fixpoint(learner)
            self.bounded += int((learner.eliminated_by == BY_PATH_BOUND).sum())
        self.checked += 1

    def check_fixpoint(self, learner: Learner) -> None:
        """The dirty flag skipped no needed application: afresh, the bound finds nothing."""
        settings = rule_params(learner.elimination).path_bound
        more = bound_states(
            learner.eliminated.copy(), learner.eliminated_by.copy(), learner.protected,
            learner.started, learner.allowed.copy(), learner.counts, learner.left,
            learner._last_visit, learner.walks.goals, learner.walks.bound.copy(),
            learner.action_targets, learner.neighbours, int(learner.walks.walk[0]), NO_SHIELD,
            settings,
        )  # fmt: skip
        assert more == 0, f"episode {learner.episode}: the bound missed {more} states"


def guarantee_config(kind, robots, seed, timing, slack, closed_after, guard, rule="path_bound"):
    world = generate_map(kind, 9, 9, robots, seed)
    bound = PathBoundConfig(
        closed_after=closed_after, visited_guard=guard, slack=slack, timing=timing
    )
    return TrainConfig(
        elimination=EliminationConfig(rule=rule, path_bound=bound),
        episodes=10,
        map=world,
        max_cycles=120,
        seed=seed,
    )


def check_guarantee(config: TrainConfig) -> Guarantees:
    watcher = Guarantees(config.map)
    train(config, recorder=watcher)
    assert watcher.checked == config.episodes
    return watcher


GUARANTEE_CASES = dict(
    kind=st.sampled_from(["maze", "random", "rooms", "open"]),
    robots=st.sampled_from([1, 3, 8]),
    seed=st.integers(0, 10**6),
    timing=st.sampled_from(["episode", "step"]),
    slack=st.sampled_from([0, 0, 2]),
    closed_after=st.sampled_from([1, 3]),
    guard=st.booleans(),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**GUARANTEE_CASES)
def test_path_bound_never_walls_a_robot_off_nor_cuts_its_best_walk(
    kind, robots, seed, timing, slack, closed_after, guard
):
    # Several robots: moves fail against robots too, the records are wrong where the guard and
    # k let them be, and still (docs/semantics.md#path-bound-guarantee) no robot is walled off.
    check_guarantee(guarantee_config(kind, robots, seed, timing, slack, closed_after, guard))


@pytest.mark.parametrize("robots", [1, 3, 8])
def test_the_guarantee_test_does_bound_with_every_crowd(robots):
    # Guard against a vacuous property test: on mazes with k = 1 and no guard (the record most
    # often wrong with several robots) the bound really eliminates, after every episode checked.
    config = guarantee_config("maze", robots, 0, "episode", 0, 1, False)
    assert check_guarantee(config).bounded > 0


# -- protect_best_walk: no rule walls a robot off after its first success ------------------------

#: The rules that can wall a robot off on their own, made to eliminate early and often: OSE with
#: a low threshold from episode 2, dead-end filling with k = 1 and no guard.
AGGRESSIVE = {
    "ose": {"start": 2, "initial_threshold": 2.0},
    "dead_end": {"closed_after": 1, "visited_guard": False},
    "ose+dead_end": {"start": 2, "initial_threshold": 2.0, "closed_after": 1},
}


def protected_config(rule, kind, robots, seed, timing, protect=True):
    return TrainConfig(
        elimination=EliminationConfig(
            # The fill's timing where dead-end filling runs: OSE alone does not read it.
            rule=rule,
            protect_best_walk=protect,
            **({"timing": timing} if "dead_end" in rule else {}),
            **AGGRESSIVE[rule],
        ),
        episodes=12,
        map=generate_map(kind, 9, 9, robots, seed),
        max_cycles=120,
        seed=seed,
    )


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    rule=st.sampled_from(list(AGGRESSIVE)),
    kind=st.sampled_from(["maze", "random", "rooms", "open"]),
    robots=st.sampled_from([1, 3, 8]),
    seed=st.integers(0, 10**6),
    timing=st.sampled_from(["episode", "step"]),
)
def test_with_the_best_walk_protected_no_rule_walls_a_robot_off_after_its_success(
    rule, kind, robots, seed, timing
):
    config = protected_config(rule, kind, robots, seed, timing)
    watcher = Guarantees(config.map, after_success=True, check_bound=False)
    train(config, recorder=watcher)
    assert watcher.checked == config.episodes


@pytest.mark.parametrize("rule", list(AGGRESSIVE))
def test_the_protection_is_what_keeps_the_way_open(rule):
    # Not vacuous: the same configurations without the protection do wall a robot off after its
    # first success on some of these runs, and with it none of them does.
    seeds = range(6)
    walled_without = 0
    for seed in seeds:
        for protect in (False, True):
            config = protected_config(rule, "maze", 3, seed, "episode", protect=protect)
            result = train(config)
            walled = walled_off(config.map, all_eliminated(result.learners))
            reached = result.table.group_by("robot", maintain_order=True).agg(
                pl.col("reached_goal").any()
            )
            succeeded = reached["reached_goal"].to_numpy()
            if protect:
                assert not (walled & succeeded).any(), f"seed {seed}"
            else:
                walled_without += int((walled & succeeded).any())
    assert walled_without > 0


# -- the learner's side ------------------------------------------------------------------------

#: A 1 x 3 grid, its start on the left and its goal on the right (the learner is told the cells
#: it reaches; which action it chose does not matter here).
CORRIDOR_TARGETS, CORRIDOR_NEIGHBOURS = action_targets(1, 3), neighbours(1, 3)


@pytest.mark.parametrize(
    "elimination",
    [EliminationConfig(rule="path_bound"), EliminationConfig(protect_best_walk=True)],
    ids=["path-bound", "protect-best-walk"],
)
def test_a_second_start_is_refused(elimination):
    # The bound needs one fixed start per robot (docs/semantics.md#path-bound-records): a robot
    # moved to another start (random_starts=True) is refused in one line.
    learner = Learner(
        LearnerConfig(), elimination, CORRIDOR_TARGETS, CORRIDOR_NEIGHBOURS, robot_states(0, 1)[0]
    )
    learner.begin_episode(0)
    learner.step(-1.0, 1)
    learner.step(10.0, 2, terminated=True)
    learner.end_episode()
    with pytest.raises(ValueError, match=r"one fixed start per robot.*random_starts=False"):
        learner.begin_episode(1)
    assert learner.best_length == 2 and learner.best_walk.tolist() == [0, 1, 2]


def test_walks_are_kept_only_for_a_rule_that_reads_them():
    for elimination, kept in (
        (EliminationConfig(), False),
        (EliminationConfig(rule="dead_end"), False),
        (EliminationConfig(rule="path_bound"), True),
        (EliminationConfig(protect_best_walk=True), True),
        (EliminationConfig(enabled=False, protect_best_walk=True), False),
    ):
        learner = Learner(
            LearnerConfig(), elimination, CORRIDOR_TARGETS, CORRIDOR_NEIGHBOURS,
            robot_states(0, 1)[0], max_cycles=7,
        )  # fmt: skip
        assert rule_params(elimination).shared.tracks_walk is kept
        assert learner.walks.walk.shape == ((8,) if kept else (0,))
        assert learner.walks.on_best.shape == ((3,) if kept else (0,))


def test_a_learner_without_max_cycles_grows_its_walks():
    learner = Learner(
        LearnerConfig(), EliminationConfig(rule="path_bound"), CORRIDOR_TARGETS,
        CORRIDOR_NEIGHBOURS, robot_states(0, 1)[0],
    )  # fmt: skip
    size = len(learner.walks.walk)
    learner.begin_episode(0)
    for _ in range(size + 5):
        learner.step(-2.0, 0)  # bumps, in place
    learner.step(10.0, 2, terminated=True)
    learner.end_episode()
    assert learner.best_length == size + 6 and len(learner.walks.walk) > size + 6
    assert learner.best_walk.tolist() == [0] * (size + 6) + [2]


# -- its settings: a section of its own --------------------------------------------------------


def test_its_settings_are_its_own_by_dotted_names_tables_and_files():
    config = TrainConfig().override(
        {
            "elimination.rule": "dead_end+path_bound",
            "elimination.closed_after": 1,  # dead-end filling's k, not the bound's
            "elimination.path_bound.slack": 2,
            "elimination.path_bound.timing": "step",
        }
    )
    bound = config.elimination.path_bound
    assert bound == PathBoundConfig(slack=2, timing="step")
    assert config.elimination.closed_after == 1 and bound.closed_after == 3
    assert config.label == (
        "DeadEnd+PathBound-Q(lambda) [closed_after=1, path_bound.slack=2, path_bound.timing=step]"
    )
    assert config.run_name == "paper__q_lambda__deadend-k1-pathbound-k3-slack2-step__seed0"
    assert TrainConfig.from_dict(config.to_dict()) == config
    table = {"elimination": {"rule": "path_bound", "path_bound": {"slack": 2, "timing": "step"}}}
    assert TrainConfig.from_dict(table).elimination.path_bound == bound
    protected = TrainConfig().override({"elimination.protect_best_walk": True})
    assert protected.label == "OSE-Q(lambda) p=5 [protect_best_walk=True]"
    assert protected.run_name == "paper__q_lambda__p5-bestwalk__seed0"
    names = TrainConfig.setting_names()
    assert "elimination.path_bound.slack" in names and "elimination.path_bound" not in names


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"elimination.path_bound.slack": -1}, "elimination.path_bound.slack=-1 is out of range"),
        ({"elimination.path_bound.slack": 1.0}, "elimination.path_bound.slack=1.0 has the wrong"),
        ({"elimination.path_bound.timing": "later"}, "elimination.path_bound.timing='later' is"),
        ({"elimination.path_bound.closed_after": 0}, "path_bound.closed_after=0 is out of range"),
        ({"elimination.path_bound.visited_guard": 1}, "path_bound.visited_guard=1 has the wrong"),
        ({"elimination.path_bound.slak": 1}, r"did you mean elimination.path_bound.slack\?\): "
         r"\[elimination.path_bound\] has the fields closed_after, visited_guard, slack, timing"),
        ({"elimination.path_bound": "fast"}, "elimination.path_bound='fast' has the wrong type"),
        ({"elimination.rule": "path_bound+ose"}, "must be one of ose, dead_end, ose[+]dead_end, "
         "path_bound, ose[+]path_bound, dead_end[+]path_bound, ose[+]dead_end[+]path_bound"),
        ({"elimination.protect_best_walk": "yes"}, "protect_best_walk='yes' has the wrong type"),
    ],
)  # fmt: skip
def test_its_settings_are_checked_with_named_errors(overrides, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig().override(overrides)


def test_results_files_of_the_other_rules_stay_as_they_were():
    # The new fields are written only when they matter, so every existing configuration writes
    # the same file (and a resumed experiment, which compares them, finds it unchanged).
    before = [
        "enabled", "start", "insignificance_step", "initial_threshold", "threshold_warmup",
        "connectivity", "counters", "minimum", "eliminated_neighbours", "threshold_schedule",
        "protect_starts", "rule", "closed_after", "timing", "visited_guard",
    ]  # fmt: skip
    for rule in ("ose", "dead_end", "ose+dead_end"):
        assert list(EliminationConfig(rule=rule).to_dict()) == before
    assert list(EliminationConfig(rule="path_bound").to_dict()) == [*before, "path_bound"]
    # Written whenever it differs from its defaults (a baseline keeps its variant's settings).
    baseline = EliminationConfig(enabled=False, rule="ose", path_bound=PathBoundConfig(slack=1))
    assert baseline.to_dict()["path_bound"] == {
        "closed_after": 3, "visited_guard": True, "slack": 1, "timing": "episode"
    }  # fmt: skip
    assert EliminationConfig(protect_best_walk=True).to_dict()["protect_best_walk"] is True


def test_every_path_bound_flag_reaches_the_config(tmp_path, capsys):
    import json

    from cli_run import run as run_cli

    argv = [
        "train", "--no-record", "--out", tmp_path, "--map", "corridor", "--episodes", "2",
        "--rule", "path_bound", "--path-bound-closed-after", "1", "--path-bound-slack", "2",
        "--path-bound-timing", "step", "--no-path-bound-visited-guard", "--protect-best-walk",
    ]  # fmt: skip
    status, _, err = run_cli(argv, capsys)
    assert status == 0, err
    (written,) = tmp_path.glob("*.json")
    assert (
        written.name
        == "corridor__q_lambda__pathbound-k1-slack2-step-noguard-bestwalk__episodes=2__seed0.json"
    )
    config = TrainConfig.from_dict(json.loads(written.read_text())["config"])
    assert config.elimination == EliminationConfig(
        rule="path_bound",
        protect_best_walk=True,
        path_bound=PathBoundConfig(closed_after=1, visited_guard=False, slack=2, timing="step"),
    )
    status, out, _ = run_cli(["train", "--help"], capsys)
    assert status == 0 and "elimination.path_bound settings" in out


def test_scripted_blockers_fool_the_records_but_wall_no_robot_off():
    # robot_0 learns; four scripted robots park beside it on cells it never stood on, so its
    # moves there fail (test_deadend's blockers). Its records then hold walls that are not there
    # (k = 1 without the guard believes every one), and still the bound never walls it off nor
    # cuts its best walk (docs/semantics.md#path-bound-guarantee).
    from test_deadend import blocked_run

    world = generate_map("maze", 11, 11, 5, 3)
    free = ~world.obstacle.reshape(-1)
    false_walls = bounded = 0
    for seed in range(6):
        for closed_after, guard in ((1, False), (3, True)):
            bound = PathBoundConfig(closed_after=closed_after, visited_guard=guard)
            elimination = EliminationConfig(rule="path_bound", path_bound=bound)
            learner = blocked_run(world, elimination, seed, 8)
            settings = rule_params(elimination).path_bound
            no_e = np.zeros_like(learner.eliminated)
            for cell in np.flatnonzero(learner._last_visit > 0):
                for move in range(MOVES):
                    target = learner.action_targets[cell, move]
                    if target != cell and free[target]:
                        false_walls += known_closed(
                            cell, move, learner.action_targets, no_e, learner.counts,
                            learner.left, learner._last_visit, settings,
                        )  # fmt: skip
            eliminated = np.zeros((world.n_robots, no_e.size), dtype=np.bool_)
            eliminated[0] = learner.eliminated
            assert not walled_off(world, eliminated)[0], f"seed {seed}, k = {closed_after}"
            best = learner.best_walk
            assert not learner.eliminated[best[best != world.starts[0]]].any()
            bounded += int((learner.eliminated_by == BY_PATH_BOUND).sum())
    assert false_walls > 0 and bounded > 0  # the blockers did fool it, and it did eliminate


def test_the_rule_that_never_eliminates_learns_exactly_what_q_lambda_learns():
    # With k and the slack at their largest no move is known closed and no walk is too long:
    # the records, walks, masked choices and searches change nothing, so the robots' values
    # and episodes are Q(lambda)'s, draw for draw (what bench_path_bound.py's bookkeeping row
    # relies on). A record or a mask read that changed a choice would show here.
    plain = TrainConfig().override(
        {"episodes": 40, "learner.algorithm": "q_lambda", "elimination.enabled": False}
    )
    never = plain.override(
        {
            "elimination.enabled": True,
            "elimination.rule": "path_bound",
            "elimination.path_bound.closed_after": MAX_CLOSED_AFTER,
            "elimination.path_bound.slack": MAX_CYCLES,
        }
    )
    seeds = (0, 1, 2)
    a, b = run_batch(plain, seeds), run_batch(never, seeds)
    assert (b.eliminated_by == 0).all()
    assert b.reached.any()  # L exists, so the bound was searched
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tally[..., :4], b.tally[..., :4])
    # With the rule's own k the same runs do eliminate: the comparison is not vacuous.
    cutting = never.override({"elimination.path_bound.slack": 0})
    assert (run_batch(cutting, seeds).eliminated_by == 3).any()
