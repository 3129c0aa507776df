"""Map text: built-in maps, parsing and its error messages, loading, the random generator."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from envs.maps import (
    MAPS,
    GridMap,
    generate_random_map,
    load_map,
    parse_map,
    reachable_from_goal,
)

PAPER = """\
0........1
..........
..........
...###....
...#G#....
...#.#....
...#.#....
..........
..........
.........2
"""


def test_paper_map_is_the_specified_pocket() -> None:
    grid = load_map("paper")
    assert MAPS["paper"] == PAPER
    assert (grid.height, grid.width, grid.n_robots) == (10, 10, 3)
    assert grid.obstacle.sum() == 9
    assert np.argwhere(grid.goal).tolist() == [[4, 4]]
    assert grid.starts.tolist() == [0, 9, 99]
    # The only free neighbour of the goal is below it.
    assert [grid.obstacle[4 + dr, 4 + dc] for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))] == [
        True,
        False,
        True,
        True,
    ]


def test_other_built_ins_differ_in_size_and_robot_count() -> None:
    sizes = {name: (load_map(name).height, load_map(name).width) for name in MAPS}
    robots = {name: load_map(name).n_robots for name in MAPS}
    assert sizes == {"paper": (10, 10), "corridor": (3, 8), "rooms": (12, 12)}
    assert robots == {"paper": 3, "corridor": 2, "rooms": 4}


@pytest.mark.parametrize("name", list(MAPS))
def test_built_in_map_round_trips(name: str) -> None:
    grid = load_map(name)
    assert grid.name == name
    assert grid.to_text() == MAPS[name]
    assert parse_map(grid.to_text(), name=name) == grid


def test_blank_end_lines_and_trailing_whitespace_are_ignored() -> None:
    grid = parse_map("\n\n0.G   \r\n.#.\t\n\n")
    assert grid.to_text() == "0.G\n.#.\n"
    assert grid.starts.tolist() == [0]


def test_to_text_draws_robots_at_given_cells_and_drops_absent_ones() -> None:
    grid = parse_map("0.1\n..G")
    assert grid.to_text(np.array([4, -1])) == "...\n.0G\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "0..\n..\n..G",
            "map line 2, column 3: row has 2 cells but the first row has 3 "
            "(make every row 3 characters long)",
        ),
        ("0..\n....\n..G", "map line 2, column 4: row has 4 cells but the first row has 3"),
        ("0.x\n..G", "map line 1, column 3: unknown character 'x' (expected one of . # G 0-9)"),
        ("\n0.G\n. .", "map line 3, column 2: unknown character ' '"),
        ("0..\n\n..G", "map line 2, column 1: blank line inside the map"),
        ("0..\n...", "map: no goal cell (put a 'G' on a free cell)"),
        ("...\n..G", "map: no robot (put the digit '0' on robot_0's start cell)"),
        (
            "1..\n..G",
            "map line 1, column 1: robot digit '1' but no '0' "
            "(number the robots 0, 1, 2, ... without gaps)",
        ),
        ("0.2\n..G", "map line 1, column 3: robot digit '2' but no '1'"),
        (
            "0.0\n..G",
            "map line 1, column 3: robot digit '0' appears again, first at line 1, "
            "column 1 (give each robot exactly one start)",
        ),
        (
            "0#.\n##G",
            "map line 1, column 1: robot_0 cannot reach a goal from its start through "
            "free cells (open a path through the '#' cells or move the robot)",
        ),
        ("0.#1\n.G##", "map line 1, column 4: robot_1 cannot reach a goal"),
        ("", "map: the text is empty"),
    ],
)
def test_invalid_map_is_refused_with_place_and_reason(text: str, message: str) -> None:
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        parse_map(text)


def test_several_goals_are_allowed_and_any_one_suffices() -> None:
    grid = parse_map("G#0\n.#G")
    assert np.argwhere(grid.goal).tolist() == [[0, 0], [1, 2]]


def test_load_map_from_name_text_path_and_gridmap(tmp_path: Path) -> None:
    path = tmp_path / "little.txt"
    path.write_text("0.\n.G\n", encoding="utf-8")
    from_path = load_map(path)
    assert from_path.name == "little"
    assert load_map(str(path)) == from_path
    assert load_map("0.\n.G") == parse_map("0.\n.G")
    assert load_map("0.G").name == "custom-" + load_map("0.G").digest[:8]
    assert load_map("0.G").name != load_map("G.0").name
    assert load_map(from_path) is from_path
    assert load_map("corridor").to_text() == MAPS["corridor"]


def test_map_names_keep_every_dot_but_a_leading_one(tmp_path: Path) -> None:
    (tmp_path / "my.map.txt").write_text("0.G\n", encoding="utf-8")
    (tmp_path / "other.map.txt").write_text("0.G\n", encoding="utf-8")
    mine, other = load_map(tmp_path / "my.map.txt"), load_map(tmp_path / "other.map.txt")
    assert (mine.name, other.name) == ("my.map", "other.map")
    assert mine.digest == other.digest  # the same world under two names
    assert mine != other
    dotted = parse_map("0.G\n", name="..hidden map")
    assert dotted.slug == "hidden-map"


def test_map_digest_is_the_sha256_of_its_text() -> None:
    import hashlib

    world = load_map("paper")
    assert world.digest == hashlib.sha256(MAPS["paper"].encode()).hexdigest()


def test_load_map_names_the_file_in_its_errors(tmp_path: Path) -> None:
    path = tmp_path / "broken.txt"
    path.write_text("0.x\n..G\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"broken\.txt: map line 1, column 3: unknown character"):
        load_map(path)


def test_unknown_map_name_lists_the_built_ins() -> None:
    with pytest.raises(
        ValueError, match=r"unknown map 'papr' \(built-in maps: paper, corridor, rooms;"
    ):
        load_map("papr")


def test_grid_map_is_immutable() -> None:
    grid = load_map("paper")
    with pytest.raises(ValueError, match="read-only"):
        grid.obstacle[0, 0] = True
    with pytest.raises(AttributeError):
        grid.name = "other"  # type: ignore[misc]


def test_grid_map_constructor_checks_starts() -> None:
    obstacle = np.array([[False, True, False]])
    goal = np.array([[False, False, True]])
    with pytest.raises(ValueError, match=r"robot_0 starts at \(0, 1\), which is an obstacle"):
        GridMap("bad", obstacle, goal, np.array([1]))
    with pytest.raises(ValueError, match=r"robot_0 at \(0, 0\) cannot reach a goal"):
        GridMap("bad", obstacle, goal, np.array([0]))
    with pytest.raises(ValueError, match="two robots share a start cell"):
        GridMap("bad", np.zeros((1, 3), bool), goal, np.array([0, 0]))


def test_reachable_from_goal_follows_four_neighbour_moves() -> None:
    obstacle = np.array([[False, True], [True, False]])
    goal = np.array([[False, False], [False, True]])
    # (0, 0) touches the goal only diagonally, which no action can cross.
    assert reachable_from_goal(obstacle, goal).tolist() == [[False, False], [False, True]]


@pytest.mark.parametrize("seed", range(20))
def test_random_maps_are_valid_and_deterministic_per_seed(seed: int) -> None:
    grid = generate_random_map(6, 7, 3, obstacle_density=0.35, seed=seed)
    assert (grid.height, grid.width, grid.n_robots) == (6, 7, 3)
    assert grid == generate_random_map(6, 7, 3, obstacle_density=0.35, seed=seed)
    assert grid.goal.sum() == 1
    assert parse_map(grid.to_text(), name=grid.name) == grid
    assert reachable_from_goal(grid.obstacle, grid.goal).flat[grid.starts].all()


def test_random_maps_differ_between_seeds() -> None:
    texts = {generate_random_map(6, 6, 2, seed=seed).to_text() for seed in range(10)}
    assert len(texts) == 10


def test_random_map_with_hopeless_density_falls_back_to_an_open_grid() -> None:
    grid = generate_random_map(2, 2, 3, obstacle_density=0.99, seed=0)
    assert grid.obstacle.sum() == 0
    assert grid.n_robots == 3


@pytest.mark.parametrize(
    ("args", "kwargs", "message"),
    [
        ((0, 3, 1), {}, "height and width must be >= 1"),
        ((3, 3, 11), {}, "n_robots must be 1..10"),
        ((1, 2, 2), {}, "a 1 x 2 grid has 2 cells, too few for 2 robots and a goal"),
        ((3, 3, 1), {"obstacle_density": 1.0}, r"obstacle_density must be in \[0, 1\)"),
    ],
)
def test_random_map_refuses_impossible_requests(args: tuple, kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        generate_random_map(*args, **kwargs)


def test_docstring_examples_run() -> None:
    import doctest

    import envs.maps

    result = doctest.testmod(envs.maps)
    assert (result.failed, result.attempted) == (0, 8)
