"""Map text: built-in maps, parsing and its error messages, ``@`` starts, loading. The generators
are tested in ``tests/test_generators.py``."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from ose_marl.envs.maps import (
    MAPS,
    GridMap,
    generate_map,
    goal_distances,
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
        ("0.x\n..G", "map line 1, column 3: unknown character 'x' (expected one of . # G 0-9 @)"),
        ("\n0.G\n. .", "map line 3, column 2: unknown character ' '"),
        ("0..\n\n..G", "map line 2, column 1: blank line inside the map"),
        ("0..\n...", "map: no goal cell (put a 'G' on a free cell)"),
        ("...\n..G", "map: no robot (put the digit '0', or '@', on a start cell)"),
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


def test_at_signs_are_robots_in_reading_order() -> None:
    grid = parse_map(".@.@\n@.G.\n...@")
    assert grid.starts.tolist() == [1, 3, 4, 11]
    assert grid.n_robots == 4
    # Four robots print as digits, in the same order, so the text parses back to the same map.
    assert grid.to_text() == ".0.1\n2.G.\n...3\n"
    assert parse_map(grid.to_text(), name=grid.name) == grid


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "0.@\n..G",
            "map line 1, column 3: '@' in a map whose first start is '0' at line 1, column 1 "
            "(mark every start with its robot's digit 0-9 or every start with '@', not both)",
        ),
        ("..\n@.\n.0\nG.", "map line 3, column 2: '0' in a map whose first start is '@' at line 2"),
        ("@#@\n##G", "map line 1, column 1: robot_0 cannot reach a goal from its start"),
        (".#@\n@#G", "map line 2, column 1: robot_1 cannot reach a goal from its start"),
    ],
)
def test_at_sign_maps_are_refused_with_place_and_reason(text: str, message: str) -> None:
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        parse_map(text)


def many_robots_text(n_robots: int, width: int = 40) -> str:
    """A map whose first ``n_robots`` cells in reading order are '@' starts, goal last."""
    cells = ["@"] * n_robots + ["."] * (-(n_robots + 1) % width) + ["G"]
    return "".join(char + "\n" * ((i + 1) % width == 0) for i, char in enumerate(cells))


@pytest.mark.parametrize("n_robots", [11, 64, 300])
def test_more_than_ten_robots_print_as_at_signs_and_parse_back(n_robots: int) -> None:
    grid = parse_map(many_robots_text(n_robots))
    assert grid.n_robots == n_robots
    assert grid.starts.tolist() == list(range(n_robots))
    assert grid.to_text() == many_robots_text(n_robots)
    assert parse_map(grid.to_text(), name=grid.name) == grid


def test_ten_robots_keep_their_digits() -> None:
    grid = parse_map(many_robots_text(10, width=11))
    assert grid.to_text() == "0123456789G\n"


def test_a_grid_map_of_more_than_ten_robots_needs_its_starts_in_reading_order() -> None:
    obstacle, goal = np.zeros((2, 6), bool), np.zeros((2, 6), bool)
    goal[1, 5] = True
    assert GridMap("ten", obstacle, goal, np.array([9, 8, 7, 6, 5, 4, 3, 2, 1, 0])).n_robots == 10
    with pytest.raises(
        ValueError,
        match=r"GridMap 'eleven': with more than 10 robots the starts must be in reading order, "
        r"as '@' numbers them, but robot_2 starts at cell 3 and robot_3 at cell 2 \(sort the",
    ):
        GridMap("eleven", obstacle, goal, np.array([0, 1, 3, 2, 4, 5, 6, 7, 8, 9, 10]))


def test_a_map_file_with_a_byte_order_mark_is_read(tmp_path: Path) -> None:
    path = tmp_path / "bom.txt"
    path.write_bytes(b"\xef\xbb\xbf0.\r\n.G\r\n")
    assert load_map(path).to_text() == "0.\n.G\n"
    assert load_map(str(path)).name == "bom"


@pytest.mark.parametrize(
    ("content", "detail"),
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00", "byte 0x89 at offset 0"),
        (b"0.G\n\x00\x00\n", "byte 0x00 at offset 4"),
        (b"\xef\xbb\xbf0.G\n\xff\n", "byte 0xff at offset 7"),
    ],
)
def test_a_binary_map_file_is_not_a_text_file(tmp_path: Path, content: bytes, detail: str) -> None:
    path = tmp_path / "picture.txt"
    path.write_bytes(content)
    message = f"map file {str(path)!r} is not a text file ({detail}; a map file is UTF-8 text"
    for spec in (path, str(path)):
        with pytest.raises(ValueError, match="^" + re.escape(message)):
            load_map(spec)


@pytest.mark.parametrize("spec", ["maps/missing", "missing.txt", "/no/such/folder/map"])
def test_a_missing_map_file_is_named_as_such(spec: str) -> None:
    with pytest.raises(ValueError, match="^" + re.escape(f"map file {spec!r} does not exist")):
        load_map(spec)
    with pytest.raises(ValueError, match="^" + re.escape(f"map file {spec!r} does not exist")):
        load_map(Path(spec))


def test_a_directory_is_not_a_map_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "maps"
    folder.mkdir()
    with pytest.raises(ValueError, match=re.escape(f"map {str(folder)!r} is a directory")):
        load_map(str(folder))
    with pytest.raises(ValueError, match=re.escape(f"map file {str(folder)!r} is a directory")):
        load_map(folder)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"^map 'maps' is a directory \(give the path of a map"):
        load_map("maps")
    with pytest.raises(ValueError, match=r"^map '\.' is a directory"):
        load_map(".")


def test_an_empty_string_is_empty_map_text() -> None:
    with pytest.raises(ValueError, match=r"^map: the text is empty"):
        load_map("")


def test_goal_distances_count_steps_around_obstacles() -> None:
    grid = parse_map("0.#G\n..#.\n....")
    assert goal_distances(grid.obstacle, grid.goal).tolist() == [
        [7, 6, -1, 0],
        [6, 5, -1, 1],
        [5, 4, 3, 2],
    ]


@pytest.mark.parametrize("seed", range(20))
def test_random_maps_are_valid_and_parse_back_to_themselves(seed: int) -> None:
    grid = generate_map("random", 6, 7, 3, seed, density=0.35)
    assert (grid.height, grid.width, grid.n_robots) == (6, 7, 3)
    assert grid.goal.sum() == 1
    assert parse_map(grid.to_text(), name=grid.name) == grid
    assert load_map(grid.name) == grid
    assert reachable_from_goal(grid.obstacle, grid.goal).flat[grid.starts].all()


def test_random_maps_differ_between_seeds() -> None:
    texts = {generate_map("random", 6, 6, 2, seed).to_text() for seed in range(10)}
    assert len(texts) == 10


def test_generated_maps_number_robots_in_reading_order_also_beyond_ten() -> None:
    grid = generate_map("random", 12, 12, 64, 3, density=0.1)
    assert grid.n_robots == 64
    assert np.all(np.diff(grid.starts) > 0)
    assert parse_map(grid.to_text(), name=grid.name) == grid


def test_docstring_examples_run() -> None:
    import doctest

    from ose_marl.envs import generators, grid, maps

    results = {module.__name__: doctest.testmod(module) for module in (grid, maps, generators)}
    assert {name: tuple(result) for name, result in results.items()} == {
        "ose_marl.envs.grid": (0, 2),
        "ose_marl.envs.maps": (0, 10),
        "ose_marl.envs.generators": (0, 7),
    }
