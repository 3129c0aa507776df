"""The move/collision rule of SPEC section 1, case by case, on hand-checkable grids.

Each case calls ``envs.core.resolve_moves`` directly and, where the case fits on a valid map,
goes through the environment too.
"""

from __future__ import annotations

import numpy as np
import pytest

from envs import grid_navigation_v0
from envs.core import Action, resolve_moves, step_rewards

N, S, W, E, STAY = Action.N, Action.S, Action.W, Action.E, Action.STAY
MOVE, GOAL, BUMP = -1.0, 10.0, -2.0


def world(text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robot cells ``(n,)``, obstacle and goal ``(H, W)`` of a grid drawn in map characters.

    Unlike ``parse_map`` nothing is validated, so a rule can be checked on any layout.
    """
    rows = text.split()
    chars = np.array([list(row) for row in rows])
    digits = sorted((char, cell) for cell, char in enumerate(chars.reshape(-1)) if char.isdigit())
    cells = np.array([cell for _, cell in digits], dtype=np.int64)
    return cells, chars == "#", chars == "G"


def resolve(text: str, actions: list[int], live: list[bool] | None = None) -> tuple:
    cells, obstacle, goal = world(text)
    live_array = np.ones(cells.size, dtype=bool) if live is None else np.array(live)
    new_cells, bumped, reached = resolve_moves(
        cells, np.array(actions, dtype=np.int64), live_array, obstacle, goal
    )
    rewards = step_rewards(bumped, reached, MOVE, GOAL, BUMP)
    return new_cells.tolist(), bumped.tolist(), reached.tolist(), rewards.tolist()


def env_step(map_text: str, actions: dict[str, int]) -> tuple:
    env = grid_navigation_v0.parallel_env(map=map_text)
    env.reset()
    _, rewards, terminations, _, infos = env.step(actions)
    positions = {agent: info["position"] for agent, info in infos.items()}
    bumped = {agent: info["bumped"] for agent, info in infos.items()}
    return positions, bumped, rewards, terminations, env


def test_head_on_into_the_same_cell_blocks_both() -> None:
    assert resolve("0.1", [E, W]) == ([0, 2], [True, True], [False, False], [BUMP, BUMP])

    positions, bumped, rewards, _, _ = env_step("0.1\n.G.", {"robot_0": E, "robot_1": W})
    assert positions == {"robot_0": (0, 0), "robot_1": (0, 2)}
    assert bumped == {"robot_0": True, "robot_1": True}
    assert rewards == {"robot_0": BUMP, "robot_1": BUMP}


def test_swap_is_blocked() -> None:
    assert resolve("01", [E, W]) == ([0, 1], [True, True], [False, False], [BUMP, BUMP])

    positions, bumped, _, _, _ = env_step("01\nG.", {"robot_0": E, "robot_1": W})
    assert positions == {"robot_0": (0, 0), "robot_1": (0, 1)}
    assert bumped == {"robot_0": True, "robot_1": True}


def test_vertical_swap_is_blocked() -> None:
    assert resolve("0\n1", [S, N]) == ([0, 1], [True, True], [False, False], [BUMP, BUMP])


def test_following_a_robot_that_moves_away() -> None:
    assert resolve("01.", [E, E]) == ([1, 2], [False, False], [False, False], [MOVE, MOVE])

    positions, bumped, rewards, _, _ = env_step("01.\n..G", {"robot_0": E, "robot_1": E})
    assert positions == {"robot_0": (0, 1), "robot_1": (0, 2)}
    assert bumped == {"robot_0": False, "robot_1": False}
    assert rewards == {"robot_0": MOVE, "robot_1": MOVE}


def test_chain_behind_a_robot_that_stays_is_blocked() -> None:
    # 2 stays; 1 aims at 2's cell, 0 at 1's: both blocked in turn (rule 4 repeated).
    assert resolve("012.", [E, E, STAY]) == (
        [0, 1, 2],
        [True, True, False],
        [False, False, False],
        [BUMP, BUMP, MOVE],
    )


def test_chain_behind_a_robot_that_bumps_the_edge_is_blocked() -> None:
    assert resolve("012", [E, E, E]) == ([0, 1, 2], [True, True, True], [False] * 3, [BUMP] * 3)


def test_chain_behind_a_head_on_collision_is_blocked() -> None:
    # 1 and 2 both aim at cell 2 (rule 2); 0 aims at 1's cell, which stays held (rule 4).
    assert resolve("01.2", [E, E, W]) == ([0, 1, 3], [True, True, True], [False] * 3, [BUMP] * 3)


def test_ring_of_four_in_a_2x2_block_all_move() -> None:
    # 0 (0,0) -> E, 1 (0,1) -> S, 2 (1,1) -> W, 3 (1,0) -> N: each into the next one's cell.
    assert resolve("01\n32", [E, S, W, N]) == ([1, 3, 2, 0], [False] * 4, [False] * 4, [MOVE] * 4)

    positions, bumped, rewards, _, env = env_step(
        "01\n32\n.G", {"robot_0": E, "robot_1": S, "robot_2": W, "robot_3": N}
    )
    assert positions == {
        "robot_0": (0, 1),
        "robot_1": (1, 1),
        "robot_2": (1, 0),
        "robot_3": (0, 0),
    }
    assert set(bumped.values()) == {False}
    assert set(rewards.values()) == {MOVE}
    assert env.cells == {"robot_0": 1, "robot_1": 3, "robot_2": 2, "robot_3": 0}


def test_bumping_the_edge_and_an_obstacle() -> None:
    assert resolve("0#", [N]) == ([0], [True], [False], [BUMP])
    assert resolve("0#", [W]) == ([0], [True], [False], [BUMP])
    assert resolve("0#", [E]) == ([0], [True], [False], [BUMP])
    assert resolve("0#", [S]) == ([0], [True], [False], [BUMP])

    env = grid_navigation_v0.parallel_env(map="0#\n.G")
    env.reset()
    for action in (N, W, E):
        observations, rewards, _, _, infos = env.step({"robot_0": action})
        assert observations == {"robot_0": 0}
        assert rewards == {"robot_0": BUMP}
        assert infos["robot_0"]["bumped"] is True


def test_stay_is_neither_a_bump_nor_a_move_elsewhere() -> None:
    assert resolve("0.", [STAY]) == ([0], [False], [False], [MOVE])


def test_two_robots_reaching_a_shared_goal_on_the_same_step_are_both_blocked() -> None:
    assert resolve("0G1", [E, W]) == ([0, 2], [True, True], [False, False], [BUMP, BUMP])

    positions, _bumped, rewards, terminations, env = env_step("0G1", {"robot_0": E, "robot_1": W})
    assert positions == {"robot_0": (0, 0), "robot_1": (0, 2)}
    assert rewards == {"robot_0": BUMP, "robot_1": BUMP}
    assert terminations == {"robot_0": False, "robot_1": False}
    assert env.agents == ["robot_0", "robot_1"]


def test_robot_enters_the_goal_vacated_by_a_finished_one() -> None:
    # Robot 0 finished on the goal (cell 1) and is not live: its stale cell blocks nobody.
    assert resolve("0G1", [STAY, W], live=[False, True]) == (
        [0, 1],
        [False, False],
        [False, True],
        [MOVE, GOAL],
    )

    env = grid_navigation_v0.parallel_env(map="0G1", render_mode="ansi")
    env.reset()
    observations, rewards, terminations, _, _ = env.step({"robot_0": E, "robot_1": STAY})
    assert observations == {"robot_0": 1, "robot_1": 2}
    assert rewards == {"robot_0": GOAL, "robot_1": MOVE}
    assert terminations == {"robot_0": True, "robot_1": False}
    assert env.agents == ["robot_1"]
    assert env.render() == ".G1\n"
    observations, rewards, terminations, _, _ = env.step({"robot_1": W})
    assert observations == {"robot_1": 1}
    assert rewards == {"robot_1": GOAL}
    assert terminations == {"robot_1": True}
    assert env.agents == []


def test_robot_follows_one_into_the_goal_cell_it_leaves() -> None:
    assert resolve("G01", [W, W]) == ([0, 1], [False, False], [True, False], [GOAL, MOVE])

    positions, _, rewards, terminations, env = env_step("G01", {"robot_0": W, "robot_1": W})
    assert positions == {"robot_0": (0, 0), "robot_1": (0, 1)}
    assert rewards == {"robot_0": GOAL, "robot_1": MOVE}
    assert terminations == {"robot_0": True, "robot_1": False}
    assert env.cells == {"robot_1": 1}


@pytest.mark.parametrize(
    ("rewards", "expected"),
    [((-1.0, 10.0, -2.0), [10.0, -2.0, -1.0]), ((0.0, 1.0, -5.0), [1.0, -5.0, 0.0])],
)
def test_step_rewards_pick_goal_then_bump_then_move(rewards: tuple, expected: list) -> None:
    bumped = np.array([False, True, False])
    reached = np.array([True, False, False])
    assert step_rewards(bumped, reached, *rewards).tolist() == expected
