"""Dead-end filling (docs/semantics.md#dead-end-filling) and the count bonus (docs/semantics.md#exploration-bonus): hand-drawn cases, the fixpoint's
independence of order, the guarantee for a lone robot, and how often robots fool the guard."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
from cli_run import run as run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ose_marl.config import EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.envs.core import action_targets, neighbours
from ose_marl.envs.maps import GridMap, generate_map, parse_map
from ose_marl.evaluation.walled_off import walled_off
from ose_marl.learning.hooks import NullRecorder
from ose_marl.learning.learners import Learner
from ose_marl.learning.rng import robot_states
from ose_marl.learning.rules import rule_params
from ose_marl.learning.rules.dead_end import (
    BY_DEAD_END,
    MOVES,
    OFF_GRID,
    fill_dead_ends,
    known_closed,
)
from ose_marl.learning.rules.dead_end import params as dead_end_params
from ose_marl.learning.td import td_params
from ose_marl.learning.training import train

DEAD_END = dead_end_params(EliminationConfig(rule="dead_end"))


class Experience:
    """One robot's record (docs/semantics.md#dead-end-records) as if it had stood on ``visited`` and tried every move
    there ``tries`` times, alone: a move leaves its cell exactly when the true map lets it."""

    def __init__(self, world: GridMap, visited, *, tries: int = 3, goal_reached: bool = True):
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
        self.started = np.zeros(n_states, dtype=np.bool_)
        self.started[world.starts] = True
        self.protected = np.zeros(n_states, dtype=np.bool_)
        if goal_reached:
            self.protected[world.goal.reshape(-1)] = True
        self.eliminated = np.zeros(n_states, dtype=np.bool_)
        self.eliminated_by = np.zeros(n_states, dtype=np.int8)
        self.allowed = np.ones((n_states, 5), dtype=np.bool_)

    def fill(self, params=DEAD_END, current=OFF_GRID) -> int:
        return fill_dead_ends(
            self.eliminated, self.eliminated_by, self.protected, self.started, self.allowed,
            self.counts, self.left, self.last_visit, self.targets, self.neighbours, current,
            -1, -1, params,
        )  # fmt: skip

    def filled(self) -> list[tuple[int, int]]:
        rows, cols = np.divmod(np.flatnonzero(self.eliminated), self.world.width)
        return list(zip(rows.tolist(), cols.tolist(), strict=True))


def everywhere(world: GridMap) -> np.ndarray:
    return np.flatnonzero(~world.obstacle.reshape(-1))


def test_a_corridor_with_nothing_behind_the_start_or_the_goal_is_not_filled():
    world = parse_map("0..G")
    experience = Experience(world, everywhere(world))
    assert experience.fill() == 0 and experience.filled() == []


def test_a_corridor_beyond_the_start_fills_from_its_end():
    # "G0..": (0, 3) is a leaf (only W open); once it is in E, so is (0, 2).
    world = parse_map("G0..")
    experience = Experience(world, everywhere(world))
    assert experience.fill() == 2
    assert experience.filled() == [(0, 2), (0, 3)]
    assert (experience.eliminated_by == BY_DEAD_END).sum() == 2
    # Entering E is no longer allowed: E from the start, E from (0, 2); STAY always is.
    start = 1
    assert not experience.allowed[start, 3] and experience.allowed[start, 4]


def test_a_t_junction_fills_its_stem_and_keeps_the_way_to_the_goal():
    world = parse_map("0...G\n##.##\n##.##")
    experience = Experience(world, everywhere(world))
    experience.fill()
    assert experience.filled() == [(1, 2), (2, 2)]


def test_a_dead_end_next_to_the_goal_is_filled_but_the_goal_is_not():
    world = parse_map("0..G.\n###.#")
    experience = Experience(world, everywhere(world))
    experience.fill()
    assert experience.filled() == [(0, 4), (1, 3)]


def test_a_start_inside_a_dead_end_is_kept_and_so_is_its_way_out():
    # The branch "..0" behind the start fills up to the start, which is protected (docs/semantics.md#dead-end):
    # the start itself has one open move but stays, and so does everything between it and G.
    world = parse_map("..0.G\n##.##")
    experience = Experience(world, everywhere(world))
    experience.fill()
    assert experience.filled() == [(0, 0), (0, 1), (1, 2)]


def test_only_visited_cells_are_filled_and_untried_moves_stay_open():
    world = parse_map("G0..")
    # (0, 3) never visited: not a dead end yet, and (0, 2) has two open moves (E was never
    # tried, so it is not known closed).
    experience = Experience(world, [0, 1, 2])
    assert experience.fill() == 0
    # With fewer than k tries a wall is not known closed either (the edges always are).
    world = parse_map("0...G\n##.##\n##.##")
    experience = Experience(world, everywhere(world), tries=2)
    assert experience.fill() == 0
    params = dead_end_params(EliminationConfig(rule="dead_end", closed_after=2))
    assert experience.fill(params) == 2


def test_the_cell_the_robot_stands_on_is_protected_with_step_timing():
    world = parse_map("G0..")
    experience = Experience(world, everywhere(world))
    assert experience.fill(current=3) == 0  # (0, 3) protected, so (0, 2) has two open moves
    assert experience.fill(current=2) == 1 and experience.filled() == [(0, 3)]


def test_the_visited_guard_keeps_a_stood_on_cell_open():
    # (0, 1) tried E three times without leaving, but (0, 2) has been stood on: a robot was
    # there, not a wall, so E stays open (docs/semantics.md#known-closed); without the guard it counts as closed.
    world = parse_map("0...G")
    experience = Experience(world, everywhere(world))
    experience.left[1, 3] = False
    with_guard, without_guard = DEAD_END, DEAD_END._replace(visited_guard=False)
    args = (experience.targets, experience.eliminated, experience.counts, experience.left)
    assert not known_closed(1, 3, *args, experience.last_visit, with_guard)
    assert known_closed(1, 3, *args, experience.last_visit, without_guard)
    assert experience.fill(with_guard) == 0
    # Without it the one wrong closure walls the robot off: (0, 1) is a leaf, then (0, 2) has
    # lost its way W, then (0, 3): the whole corridor between the start and the goal.
    assert experience.fill(without_guard) == 3
    assert experience.filled() == [(0, 1), (0, 2), (0, 3)]
    assert walled_off(world, experience.eliminated[None]).tolist() == [True]


def reference_fixpoint(experience: Experience, current: int, order: np.random.Generator):
    """Dead-end filling written as plainly as docs/semantics.md#dead-end and #filling reads, one dead end at a time, picked
    at random among all present: the fixpoint reached whatever the order."""
    eliminated = experience.eliminated.copy()

    def closed(cell, move, eliminated):
        return known_closed(
            cell, move, experience.targets, eliminated, experience.counts, experience.left,
            experience.last_visit, DEAD_END,
        )  # fmt: skip

    while True:
        dead = [
            s
            for s in range(eliminated.shape[0])
            if experience.last_visit[s] > 0
            and not eliminated[s]
            and not experience.protected[s]
            and not experience.started[s]
            and s != current
            and sum(not closed(s, d, eliminated) for d in range(MOVES)) <= 1
        ]
        if not dead:
            return eliminated
        eliminated[order.choice(dead)] = True


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), kind=st.sampled_from(["maze", "random", "rooms"]))
def test_the_fixpoint_does_not_depend_on_the_order(seed, kind):
    # A record with noise (moves that failed against robots, unvisited cells, few tries), so
    # that the fill meets every case; every random order gives the kernel's result.
    world = generate_map(kind, 9, 9, 1, seed)
    rng = np.random.default_rng(seed)
    visited = [s for s in everywhere(world) if rng.random() < 0.8]
    experience = Experience(world, visited, tries=3)
    experience.counts[...] = rng.integers(0, 5, size=experience.counts.shape)
    experience.left &= rng.random(experience.left.shape) < 0.7
    current = int(rng.choice(visited))
    expected = [reference_fixpoint(experience, current, np.random.default_rng(k)) for k in range(3)]
    experience.fill(current=current)
    for reference in expected:
        np.testing.assert_array_equal(experience.eliminated, reference)


def lone_robot_configs(kind: str, size: int, seed: int):
    world = generate_map(kind, size, size, 1, seed)
    for timing in ("episode", "step"):
        for closed_after in (1, 3):
            yield TrainConfig(
                elimination=EliminationConfig(
                    rule="dead_end", timing=timing, closed_after=closed_after
                ),
                episodes=8,
                map=world,
                max_cycles=300,
                seed=seed,
            )


class EveryEpisode(NullRecorder):
    """A recorder that checks the guarantee after every episode's fills (E only grows, so every
    fill inside an episode left a subset of this E: checking here covers them)."""

    def __init__(self, world):
        self.world = world
        self.checked = 0
        self.filled = 0

    def on_episode_end(self, episode, learners, rows):
        learner = learners["robot_0"]
        assert not walled_off(self.world, learner.eliminated[None])[0], f"episode {episode}"
        self.checked += 1
        self.filled = int(learner.eliminated.sum())


def check_lone_robot(kind: str, size: int, seed: int) -> int:
    filled = 0
    for config in lone_robot_configs(kind, size, seed):
        watcher = EveryEpisode(config.map)
        result = train(config, recorder=watcher)
        assert watcher.checked == config.episodes
        assert (result.learners["robot_0"].eliminated_by != 1).all()  # no OSE here
        filled += watcher.filled
    return filled


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), kind=st.sampled_from(["maze", "random", "rooms"]))
def test_a_lone_robot_is_never_walled_off_by_dead_end_filling(seed, kind):
    check_lone_robot(kind, 9, seed)


def test_the_guarantee_test_does_fill_on_mazes():
    # Guard against a vacuous property test: on mazes the fill really happens.
    assert check_lone_robot("maze", 9, 0) > 0


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10**6),
    kind=st.sampled_from(["maze", "random", "rooms"]),
    size=st.sampled_from([9, 15, 21]),
)
def test_a_lone_robot_is_never_walled_off_by_dead_end_filling_large(seed, kind, size):
    check_lone_robot(kind, size, seed)


# The count bonus (docs/semantics.md#exploration-bonus) on the 1 x 3 corridor of test_learners: one action "right",
# 0 -> 1 -> 2 (goal), step reward -1, goal +10; alpha 0.5, gamma 0.9, lambda 0.5, beta 2.
CORRIDOR_TARGETS = np.array([[1], [2], [2]], dtype=np.int64)
CORRIDOR_NEIGHBOURS = np.array([[1, -1], [0, 2], [1, -1]], dtype=np.int64)


def run_corridor_episode(learner: Learner) -> None:
    assert learner.begin_episode(0) == 0
    assert learner.step(-1.0, 1) == 0
    assert learner.step(10.0, 2, terminated=True) is None
    learner.end_episode()


def test_the_count_bonus_enters_the_update_but_not_the_return():
    config = LearnerConfig(alpha=0.5, gamma=0.9, trace_decay=0.5, exploration_bonus=2.0)
    learner = Learner(
        config, EliminationConfig(enabled=False), CORRIDOR_TARGETS, CORRIDOR_NEIGHBOURS,
        robot_states(0, 1)[0],
    )  # fmt: skip
    # Episode 1, n = 1 everywhere: r' = -1 + 2 = 1, delta = 1 -> Q0 = 0.5, e0 = 0.45; then
    # r' = 10 + 2 = 12, delta = 12 -> Q1 = 6, Q0 = 0.5 + 0.5 * 12 * 0.45 = 3.2.
    run_corridor_episode(learner)
    np.testing.assert_allclose(learner.q[:, 0], [3.2, 6.0, 0.0])
    assert learner.episode_stats()["return"] == 9.0  # the true rewards
    # Episode 2, n = 2: r' = -1 + 2 / sqrt(2); delta = r' + 0.9 * 6 - 3.2 -> Q0 += delta / 2;
    # r'' = 10 + 2 / sqrt(2); delta'' = r'' - 6 -> Q1 += delta'' / 2, Q0 += delta'' * 0.45 / 2.
    run_corridor_episode(learner)
    bonus = 2.0 / math.sqrt(2.0)
    first = -1.0 + bonus + 0.9 * 6.0 - 3.2
    last = 10.0 + bonus - 6.0
    expected = [3.2 + 0.5 * first + 0.5 * last * 0.45, 6.0 + 0.5 * last, 0.0]
    np.testing.assert_allclose(learner.q[:, 0], expected, rtol=0, atol=1e-12)
    assert learner.counts[:, 0].tolist() == [2, 2, 0]
    assert td_params(config).exploration_bonus == 2.0


def test_step_filling_reaches_the_full_fixpoint_after_every_step():
    # The step fill examines only the two cells a step touched; after every step of real
    # episodes (three robots, so moves fail against robots too) a fill over every visited
    # state finds nothing more: the incremental fill is the fixpoint of docs/semantics.md#filling.
    world = generate_map("maze", 9, 9, 3, 0)
    for guard, closed_after in ((True, 3), (False, 1)):
        elimination = EliminationConfig(
            rule="dead_end", timing="step", closed_after=closed_after, visited_guard=guard
        )
        config = TrainConfig(elimination=elimination, map=world, episodes=6, max_cycles=150)
        checked, _ = run_checking_fixpoint(config)
        assert checked > 100


@pytest.mark.parametrize("timing", ["episode", "step"])
@pytest.mark.parametrize(
    ("rule", "kind"), [("dead_end", "maze"), ("dead_end", "random"), ("ose+dead_end", "maze")]
)
def test_episode_filling_reaches_the_full_fixpoint_after_every_episode(rule, kind, timing):
    # After an episode the fill examines only the cells visited in it (every visited cell
    # after OSE eliminated some); a fill over every visited state then finds nothing more.
    world = generate_map(kind, 11, 11, 3, 4)
    # OSE's start and threshold only where OSE runs: dead_end alone reads neither (refused).
    ose = {"start": 2, "initial_threshold": 2.0} if "ose" in rule.split("+") else {}
    elimination = EliminationConfig(rule=rule, timing=timing, closed_after=2, **ose)
    config = TrainConfig(elimination=elimination, map=world, episodes=12, max_cycles=200)
    checked, filled = run_checking_fixpoint(config, after_steps=timing == "step")
    assert checked >= 3 * 12 and filled > 0  # not vacuous: states were filled


def run_checking_fixpoint(config: TrainConfig, after_steps: bool = True) -> tuple[int, int]:
    from ose_marl.envs.grid_navigation_v0 import parallel_env

    env = parallel_env(map=config.map, max_cycles=config.max_cycles)
    geometry = env.unwrapped
    states = robot_states(config.seed, config.map.n_robots)
    targets, around = geometry.action_targets, geometry.neighbours(4)
    learners = {
        agent: Learner(config.learner, config.elimination, targets, around, states[i])
        for i, agent in enumerate(env.possible_agents)
    }
    params = dead_end_params(config.elimination)
    checked = 0
    for episode in range(1, config.episodes + 1):
        observations, _ = env.reset(seed=config.seed if episode == 1 else None)
        actions = {a: learners[a].begin_episode(observations[a]) for a in env.agents}
        while env.agents:
            observations, rewards, terminations, truncations, infos = env.step(actions)
            next_actions = {}
            for agent in actions:
                learner = learners[agent]
                action = learner.step(
                    rewards[agent], observations[agent], terminated=terminations[agent],
                    truncated=truncations[agent], bumped=infos[agent]["bumped"],
                )  # fmt: skip
                if after_steps:
                    more = fill_dead_ends(
                        learner.eliminated.copy(), learner.eliminated_by.copy(),
                        learner.protected, learner.started, learner.allowed.copy(),
                        learner.counts, learner.left, learner._last_visit,
                        learner.action_targets, learner.neighbours, int(observations[agent]),
                        -1, -1, params,
                    )  # fmt: skip
                    assert more == 0, f"episode {episode}: {agent}'s step fill missed {more}"
                    checked += 1
                if action is not None:
                    next_actions[agent] = action
            actions = next_actions
        for agent, learner in learners.items():
            learner.end_episode()
            more = fill_dead_ends(
                learner.eliminated.copy(), learner.eliminated_by.copy(), learner.protected,
                learner.started, learner.allowed.copy(), learner.counts, learner.left,
                learner._last_visit, learner.action_targets, learner.neighbours, OFF_GRID,
                -1, -1, params,
            )  # fmt: skip
            assert more == 0, f"episode {episode}: {agent}'s end-of-episode fill missed {more}"
            checked += 1
    filled = sum(int((learner.eliminated_by == BY_DEAD_END).sum()) for learner in learners.values())
    return checked, filled


@pytest.mark.parametrize(
    ("section", "name", "value", "message"),
    [
        (EliminationConfig, "rule", "deadend", "elimination.rule='deadend' is out of range: "
         "must be one of ose, dead_end, ose+dead_end"),
        (EliminationConfig, "closed_after", 0, "elimination.closed_after=0 is out of range"),
        (EliminationConfig, "closed_after", 2.0, "elimination.closed_after=2.0 has the wrong type"),
        (EliminationConfig, "timing", "steps", "elimination.timing='steps' is out of range: "
         "must be one of episode, step"),
        (EliminationConfig, "visited_guard", 1, "elimination.visited_guard=1 has the wrong type"),
        (LearnerConfig, "exploration_bonus", -0.5, "learner.exploration_bonus=-0.5 is out of"),
        (LearnerConfig, "exploration_bonus", True, "learner.exploration_bonus=True has the wrong"),
    ],
)  # fmt: skip
def test_new_settings_are_validated_with_named_errors(section, name, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("+", r"\+")):
        section(**{name: value})


def test_rules_decide_which_elimination_runs_and_when():
    ose, dead_end = EliminationConfig(), EliminationConfig(rule="dead_end")
    both = EliminationConfig(rule="ose+dead_end")
    assert ose.uses_ose and not ose.fills_dead_ends
    assert dead_end.fills_dead_ends and not dead_end.uses_ose
    assert both.uses_ose and both.fills_dead_ends
    assert not dead_end.active(10) and math.isnan(dead_end.threshold(10))
    assert both.active(5) and not both.active(4) and both.threshold(5) == 32.0
    off = EliminationConfig(enabled=False, rule="dead_end")
    assert not off.fills_dead_ends and not rule_params(off).dead_end.on


def test_labels_and_run_names_name_the_rule_and_keep_the_old_names():
    def config(**elimination):
        bonus = elimination.pop("bonus", 0.0)
        return TrainConfig(
            learner=LearnerConfig(exploration_bonus=bonus),
            elimination=EliminationConfig(**elimination),
        )

    assert config().label == "OSE-Q(lambda) p=5"
    assert config().run_name == "paper__q_lambda__p5__seed0"
    assert config(enabled=False).run_name == "paper__q_lambda__pnone__seed0"
    assert config(rule="dead_end").label == "DeadEnd-Q(lambda)"
    assert config(rule="dead_end").run_name == "paper__q_lambda__deadend-k3__seed0"
    step = config(rule="dead_end", timing="step", closed_after=1, visited_guard=False)
    assert step.label == "DeadEnd-Q(lambda) [closed_after=1, timing=step, visited_guard=False]"
    assert step.run_name == "paper__q_lambda__deadend-k1-step-noguard__seed0"
    both = config(rule="ose+dead_end", bonus=1.0)
    assert both.label == "OSE+DeadEnd-Q(lambda) p=5 [exploration_bonus=1]"
    assert both.run_name == "paper__q_lambda__p5-deadend-k3__bonus1__seed0"
    assert both.baseline_label == "Q(lambda) [exploration_bonus=1]"


def test_config_files_carry_the_new_settings():
    config = TrainConfig(
        learner=LearnerConfig(exploration_bonus=0.5),
        elimination=EliminationConfig(
            rule="ose+dead_end", closed_after=2, timing="step", visited_guard=False
        ),
    )
    data = config.to_dict()
    assert data["elimination"]["rule"] == "ose+dead_end"
    assert data["learner"]["exploration_bonus"] == 0.5
    assert TrainConfig.from_dict(data) == config
    with pytest.raises(ValueError, match=r"config: elimination.timing='later' is out of range"):
        TrainConfig.from_dict({"elimination": {"timing": "later"}})


# -- the command line -------------------------------------------------------------------------


def test_every_new_flag_reaches_the_config(tmp_path, capsys):
    import json

    argv = [
        "train", "--no-record", "--out", tmp_path, "--map", "corridor", "--episodes", "2",
        "--rule", "ose+dead_end", "--closed-after", "1", "--timing", "step",
        "--no-visited-guard", "--exploration-bonus", "0.5",
    ]  # fmt: skip
    status, _, err = run_cli(argv, capsys)
    assert status == 0, err
    (written,) = tmp_path.glob("*.json")
    assert written.name == (
        "corridor__q_lambda__p5-deadend-k1-step-noguard__bonus0.5__episodes=2__seed0.json"
    )
    config = TrainConfig.from_dict(json.loads(written.read_text())["config"])
    assert config.elimination == EliminationConfig(
        rule="ose+dead_end", closed_after=1, timing="step", visited_guard=False
    )
    assert config.learner.exploration_bonus == 0.5


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--rule", "dead-end"], "--rule dead-end is out of range"),
        (["train", "--closed-after", "0"], "--closed-after 0 is out of range"),
        (["experiment", "--timing", "never"], "--timing never is out of range"),
        (["experiment", "--exploration-bonus=-1"], "--exploration-bonus -1.0 is out of"),
    ],
)
def test_bad_values_print_one_line_and_exit_2(argv, message, capsys):
    status, out, err = run_cli(argv, capsys)
    assert status == 2 and out == ""
    assert err.startswith(f"ose-marl: error: {message}") and err.count("\n") == 1


def test_experiment_runs_the_dead_end_rule_beside_its_baseline(tmp_path, capsys):
    argv = [
        "experiment", "--runs", "2", "--episodes", "4", "--map", "maze-9x9-r1-s0",
        "--rule", "dead_end", "--elimination-starts", "none,1", "--algorithms", "q_lambda",
        "--workers", "1", "--out", tmp_path / "exp",
    ]  # fmt: skip
    status, stdout, err = run_cli(argv, capsys)
    assert status == 0, err
    summary = pl.read_parquet(tmp_path / "exp" / "summary.parquet")
    assert summary["config"].to_list() == ["Q(lambda)", "DeadEnd-Q(lambda)"]
    assert summary["walled_runs"].to_list() == [
        0,
        0,
    ]  # one robot: never walled off (docs/semantics.md#dead-end-guarantee)
    assert summary["eliminated_per_robot"][1] > 0
    assert "DeadEnd-Q(lambda)  " in stdout


# -- several robots: how often the visited guard is fooled (docs/semantics.md#dead-end-guarantee) --------------------------

#: Steps a blocker stays parked beside the learner, then steps it wanders before parking again.
PARK_STEPS, WANDER_STEPS = 12, 6


def false_walls(learner: Learner, world: GridMap) -> tuple[int, int]:
    """The learner's moves known closed by failed tries (docs/semantics.md#known-closed) although the true map has a
    free cell there: another robot stood in the way. Returns (how many, how many of them point
    into a cell the learner has stood on: the guard forbids those, so this must be 0)."""
    free = ~world.obstacle.reshape(-1)
    targets = learner.action_targets
    params = dead_end_params(learner.elimination)
    wrong = into_visited = 0
    for cell in np.flatnonzero(learner._last_visit > 0):
        for move in range(MOVES):
            target = targets[cell, move]
            if target == cell or learner.eliminated[target] or not free[target]:
                continue
            no_e = np.zeros_like(learner.eliminated)
            args = (targets, no_e, learner.counts, learner.left, learner._last_visit, params)
            if known_closed(cell, move, *args):
                wrong += 1
                into_visited += int(learner._last_visit[target] > 0)
    return wrong, into_visited


def blocked_run(world: GridMap, elimination: EliminationConfig, seed: int, episodes: int):
    """robot_0 learns with ``elimination``; every other robot is a scripted blocker that walks
    towards robot_0 and parks beside it on a cell robot_0 has never stood on, so that robot_0's
    moves into that free cell fail. Returns robot_0's learner."""
    from ose_marl.envs.grid_navigation_v0 import parallel_env
    from ose_marl.envs.maps import goal_distances

    env = parallel_env(map=world, max_cycles=150)
    geometry = env.unwrapped
    targets = geometry.action_targets
    learner = Learner(
        LearnerConfig(), elimination, targets, geometry.neighbours(4), robot_states(seed, 1)[0]
    )
    rng = np.random.default_rng(seed)
    free = ~world.obstacle
    goal = world.goal.reshape(-1)
    for episode in range(1, episodes + 1):
        observations, _ = env.reset(seed=seed if episode == 1 else None)
        action = learner.begin_episode(observations["robot_0"])
        parked = {agent: 0 for agent in env.agents}
        while action is not None:
            me = int(observations["robot_0"])
            toward = goal_distances(
                world.obstacle, (np.arange(free.size) == me).reshape(free.shape)
            )
            toward = toward.reshape(-1)
            actions = {"robot_0": action}
            for agent in env.agents:
                if agent == "robot_0":
                    continue
                cell = int(observations[agent])
                beside = toward[cell] == 1 and learner._last_visit[cell] == 0
                if beside and 0 <= parked[agent] < PARK_STEPS:
                    actions[agent], parked[agent] = 4, parked[agent] + 1
                    continue
                # Parked long enough (or never beside): wander a while, then walk to it again.
                if parked[agent] >= PARK_STEPS:
                    parked[agent] = -WANDER_STEPS
                elif parked[agent] < 0:
                    parked[agent] += 1
                else:
                    parked[agent] = 0
                moves = [
                    a for a in range(MOVES)
                    if targets[cell, a] != cell and free.reshape(-1)[targets[cell, a]]
                    and not goal[targets[cell, a]]
                ]  # fmt: skip
                closer = [a for a in moves if toward[targets[cell, a]] < toward[cell]]
                pool = closer if closer and parked[agent] == 0 else moves
                actions[agent] = int(rng.choice(pool)) if pool else 4
            observations, rewards, terminations, truncations, infos = env.step(actions)
            action = learner.step(
                rewards["robot_0"], observations["robot_0"],
                terminated=terminations["robot_0"], truncated=truncations["robot_0"],
                bumped=infos["robot_0"]["bumped"],
            )  # fmt: skip
        learner.end_episode()
    return learner


def stress(elimination: EliminationConfig, runs: int, episodes: int = 8):
    """(runs with a false wall, false walls in all, runs walled off) over ``runs`` seeds."""
    world = generate_map("maze", 11, 11, 5, 3)
    fooled_runs = false_total = walled = 0
    for seed in range(runs):
        learner = blocked_run(world, elimination, seed, episodes)
        wrong, into_visited = false_walls(learner, world)
        assert into_visited == 0 or not elimination.visited_guard
        fooled_runs += wrong > 0
        false_total += wrong
        eliminated = np.zeros((1, world.n_robots, learner.eliminated.size), dtype=np.bool_)
        eliminated[0, 0] = learner.eliminated
        is_walled = bool(walled_off(world, eliminated)[0, 0])
        assert (
            not is_walled or wrong > 0
        )  # alone on the grid it could not happen (docs/semantics.md#dead-end-guarantee)
        walled += is_walled
    return fooled_runs, false_total, walled


def test_blockers_on_never_visited_cells_fool_the_guard_and_it_is_counted(capsys):
    # Counted, not forbidden (docs/semantics.md#dead-end-guarantee): the guard cannot see a robot parked on a cell the
    # learner never stood on. The counts are printed for the report; k = 1 without the guard
    # must be fooled here (else the blockers test nothing), and k = 3 with the guard no more
    # often than k = 1 without it.
    runs = 10
    results = {}
    for name, closed_after, guard in (("k=3 guard", 3, True), ("k=1 guard", 1, True),
                                      ("k=1 no guard", 1, False)):  # fmt: skip
        elimination = EliminationConfig(
            rule="dead_end", closed_after=closed_after, visited_guard=guard
        )
        results[name] = stress(elimination, runs)
    with capsys.disabled():
        for name, (fooled, total, walled) in results.items():
            print(f"\nguard stress, {name}: {fooled}/{runs} runs with a false wall "
                  f"({total} false walls), {walled}/{runs} runs walled off")  # fmt: skip
    assert results["k=1 no guard"][0] > 0
    assert results["k=3 guard"][1] <= results["k=1 no guard"][1]


def test_sweep_grids_take_the_new_fields_by_their_dotted_names():
    from ose_marl.studies.sweep import apply_overrides, point_label

    overrides = {
        "elimination.rule": "dead_end",
        "elimination.closed_after": 1,
        "elimination.timing": "step",
        "elimination.visited_guard": False,
        "learner.exploration_bonus": 1.0,
    }
    config = apply_overrides(TrainConfig(), overrides)
    assert config.elimination == EliminationConfig(
        rule="dead_end", closed_after=1, timing="step", visited_guard=False
    )
    assert point_label(config, overrides) == (
        "DeadEnd-Q(lambda) [exploration_bonus=1, closed_after=1, timing=step, visited_guard=False]"
    )
    with pytest.raises(ValueError, match="elimination.rule='both' is out of range"):
        apply_overrides(TrainConfig(), {"elimination.rule": "both"})


def test_a_dead_end_run_tells_its_recorder_there_is_no_threshold():
    from ose_marl.envs.grid_navigation_v0 import parallel_env
    from ose_marl.learning.training import run_info

    config = TrainConfig(elimination=EliminationConfig(rule="dead_end"), episodes=3)
    assert run_info(config, parallel_env(map=config.map)).threshold_max is None
    assert run_info(TrainConfig(episodes=3), parallel_env()).threshold_max == 32.0


@pytest.mark.parametrize(
    ("learner", "elimination", "counted"),
    [
        (LearnerConfig(), EliminationConfig(enabled=False), False),
        (LearnerConfig(), EliminationConfig(rule="ose"), False),
        (LearnerConfig(exploration_bonus=2.0), EliminationConfig(enabled=False), True),
        (LearnerConfig(), EliminationConfig(rule="dead_end"), True),
    ],
    ids=["no-rule", "ose", "count-bonus", "dead-end"],
)
def test_the_moves_are_counted_only_for_a_rule_that_reads_them(learner, elimination, counted):
    # n(s, a) and left(s, a) feed the count bonus and dead-end filling only; without either the
    # protocol writes neither (one store less per step) and they stay 0 / False.
    robot = Learner(
        learner, elimination, CORRIDOR_TARGETS, CORRIDOR_NEIGHBOURS, robot_states(0, 1)[0]
    )
    run_corridor_episode(robot)
    run_corridor_episode(robot)
    expected = [2, 2, 0] if counted else [0, 0, 0]
    assert robot.counts[:, 0].tolist() == expected
    assert robot.left[:, 0].tolist() == [counted, counted, False]


@pytest.mark.parametrize(
    ("elimination", "recorded"),
    [
        (EliminationConfig(enabled=False), False),
        (EliminationConfig(counters="all"), False),
        (EliminationConfig(counters="visited"), True),
        (EliminationConfig(enabled=False, counters="visited"), False),
        (EliminationConfig(rule="dead_end"), True),
        (EliminationConfig(rule="ose+dead_end"), True),
    ],
    ids=["no-rule", "ose-all", "ose-visited", "disabled-visited", "dead-end", "ose+dead-end"],
)
def test_visits_are_recorded_only_for_a_rule_that_reads_them(elimination, recorded):
    assert rule_params(elimination).shared.records_visits is recorded
    robot = Learner(
        LearnerConfig(), elimination, CORRIDOR_TARGETS, CORRIDOR_NEIGHBOURS, robot_states(0, 1)[0]
    )
    run_corridor_episode(robot)
    run_corridor_episode(robot)
    # The corridor 0 -> 1 -> 2 in episodes 1 and 2: the last episode each cell was stood on.
    assert robot._last_visit.tolist() == ([2, 2, 2] if recorded else [0, 0, 0])
