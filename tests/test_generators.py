"""Generated maps: every kind valid at every size, the placement rule, names that reproduce.

Expected layouts are counted by hand from each generator's documented rule (cells of a lattice,
walls of rooms); the placement rule is checked against an independent count of the farthest
cells; reproducibility compares two calls and two processes, and :data:`PINNED_DIGESTS` pins the
digests of a few maps (the project's figures depend on every generated map staying the same).
"""

from __future__ import annotations

import hashlib
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from ose_marl.envs import grid_navigation_v0
from ose_marl.envs.maps import (
    GENERATOR_KINDS,
    GENERATOR_OPTIONS,
    GENERATORS,
    START_POOL_FRACTION,
    generate_map,
    generated_map_name,
    goal_distances,
    load_map,
    parse_generated_name,
    parse_map,
)


def regions(free: np.ndarray) -> list[set[tuple[int, int]]]:
    """The 4-connected regions of ``free`` cells, by a plain flood fill."""
    height, width = free.shape
    seen: set[tuple[int, int]] = set()
    found = []
    for start in zip(*np.nonzero(free), strict=True):
        if start in seen:
            continue
        region, stack = {start}, [start]
        while stack:
            row, col = stack.pop()
            for cell in ((row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)):
                r, c = cell
                if 0 <= r < height and 0 <= c < width and free[r, c] and cell not in region:
                    region.add(cell)
                    stack.append(cell)
        seen |= region
        found.append(region)
    return found


def cycles(free: np.ndarray) -> int:
    """Independent cycles of the free cells' grid graph: edges - cells + regions."""
    edges = int((free[1:, :] & free[:-1, :]).sum() + (free[:, 1:] & free[:, :-1]).sum())
    return edges - int(free.sum()) + len(regions(free))


def far_cutoff(distances: np.ndarray, n_robots: int) -> int:
    """The distance from which starts may be drawn, counted from the documented rule."""
    reach = np.sort(distances[distances > 0])[::-1]
    pool = min(reach.size, max(2 * n_robots, math.ceil(START_POOL_FRACTION * reach.size)))
    return int(reach[pool - 1])


@pytest.mark.parametrize("kind", GENERATOR_KINDS)
@pytest.mark.parametrize(
    ("height", "width", "n_robots"), [(9, 9, 3), (31, 50, 16), (100, 100, 32), (200, 200, 64)]
)
def test_every_kind_gives_a_valid_named_map_that_prints_and_parses_back(
    kind: str, height: int, width: int, n_robots: int
) -> None:
    name = f"{kind}-{height}x{width}-r{n_robots}-s5"
    grid = generate_map(kind, height, width, n_robots, seed=5)
    assert grid.name == name
    assert (grid.height, grid.width, grid.n_robots) == (height, width, n_robots)
    assert grid.goal.sum() == 1
    distances = goal_distances(grid.obstacle, grid.goal).reshape(-1)
    assert (distances[grid.starts] > 0).all()  # every start reaches the goal and is not on it
    assert np.all(np.diff(grid.starts) > 0)  # distinct and in reading order
    assert parse_map(grid.to_text(), name=name) == grid
    assert load_map(name) == grid


@pytest.mark.parametrize("kind", GENERATOR_KINDS)
@pytest.mark.parametrize("seed", range(5))
def test_starts_are_among_the_farthest_cells_and_the_goal_nearest_the_centre(
    kind: str, seed: int
) -> None:
    grid = generate_map(kind, 23, 36, 6, seed)
    distances = goal_distances(grid.obstacle, grid.goal).reshape(-1)
    assert distances[grid.starts].min() >= far_cutoff(distances, 6)
    # No free cell that may hold the goal is nearer the centre (11, 17.5) than the goal.
    ((goal_row, goal_col),) = np.argwhere(grid.goal)
    rows, cols = np.nonzero(~grid.obstacle)
    if kind == "rooms":  # rooms keep the goal off the doors, which lie in wall rows/columns
        # 23 rows: rooms of 7, 7, 7 (walls 7, 15); 36 columns: 9, 8, 8, 8 (walls 9, 18, 27).
        inside = ~np.isin(rows, [7, 15]) & ~np.isin(cols, [9, 18, 27])
        rows, cols = rows[inside], cols[inside]
    squared = (2 * rows - 22) ** 2 + (2 * cols - 35) ** 2
    assert (2 * goal_row - 22) ** 2 + (2 * goal_col - 35) ** 2 == squared.min()


def test_open_maps_by_hand() -> None:
    assert load_map("open-1x3-r2-s0").to_text() == "0G1\n"
    assert load_map("open-3x3-r8-s4").to_text() == "012\n3G4\n567\n"
    assert np.argwhere(load_map("open-10x10-r1-s0").goal).tolist() == [[4, 4]]
    assert np.argwhere(load_map("open-9x9-r1-s0").goal).tolist() == [[4, 4]]
    # Centre (0.5, 2): (0, 2) and (1, 2) tie, the first in reading order wins.
    assert np.argwhere(load_map("open-2x5-r1-s0").goal).tolist() == [[0, 2]]


def test_the_seed_chooses_among_the_farthest_cells() -> None:
    # Goal (2, 2) of a 5 x 5 grid; the pool is ceil(0.1 * 24) = 3 cells but every cell as far
    # as the third farthest joins it: the four corners, 4 steps away.
    starts = {int(load_map(f"open-5x5-r1-s{seed}").starts[0]) for seed in range(40)}
    assert starts == {0, 4, 20, 24}


@pytest.mark.parametrize(
    ("openings", "free_cells", "loops"), [(0.0, 49, 0), (0.1, 51, 2), (0.25, 53, 4), (1.0, 65, 16)]
)
def test_a_maze_is_a_spanning_tree_of_its_lattice_plus_the_openings(
    openings: float, free_cells: int, loops: int
) -> None:
    # 9 x 9: a 5 x 5 lattice of 25 cells and 40 walls between them; a tree opens 24 of the
    # walls (49 free cells, no loop); each of round(openings * 16) openings adds a cell and a loop.
    grid = generate_map("maze", 9, 9, 2, seed=11, openings=openings)
    free = ~grid.obstacle
    assert free[::2, ::2].all()
    assert grid.obstacle[1::2, 1::2].all()
    assert (free.sum(), cycles(free), len(regions(free))) == (free_cells, loops, 1)


def test_an_even_sided_maze_ends_in_a_wall() -> None:
    grid = generate_map("maze", 10, 12, 3, seed=2, openings=0.0)
    assert grid.obstacle[-1, :].all() and grid.obstacle[:, -1].all()
    assert (~grid.obstacle).sum() == 2 * 5 * 6 - 1


def test_the_maze_layout_does_not_depend_on_the_robots() -> None:
    few, many = load_map("maze-30x30-r2-s1"), load_map("maze-30x30-r40-s1")
    assert np.array_equal(few.obstacle, many.obstacle)
    assert np.array_equal(few.goal, many.goal)
    assert not np.array_equal(few.obstacle, load_map("maze-30x30-r2-s2").obstacle)


def test_rooms_of_a_12x12_map_by_hand() -> None:
    # (12 + 1) // (5 + 1) = 2 rooms a side, 11 cells shared as 6 + 5: walls at row and column
    # 6, one door in each of the 4 walls between neighbouring rooms.
    grid = generate_map("rooms", 12, 12, 4, seed=0, room=5)
    assert grid.name == "rooms-12x12-r4-s0-room5"
    walls = np.zeros((12, 12), bool)
    walls[6, :] = walls[:, 6] = True
    assert not (grid.obstacle & ~walls).any()
    doors = walls & ~grid.obstacle
    assert [int(doors[6, :6].sum()), int(doors[6, 7:].sum())] == [1, 1]
    assert [int(doors[:6, 6].sum()), int(doors[7:, 6].sum())] == [1, 1]
    assert not doors[6, 6]


def test_rooms_at_the_default_size_by_hand() -> None:
    # 25 rows: 26 // 8 = 3 rooms (8, 8, 7), walls at rows 8 and 17; 40 columns: 5 rooms
    # (8, 7, 7, 7, 7), walls at columns 8, 16, 24, 32. Doors: 2 x 5 + 4 x 3 = 22.
    grid = load_map("rooms-25x40-r12-s2")
    wall_rows, wall_cols = [8, 17], [8, 16, 24, 32]
    assert np.flatnonzero(grid.obstacle.sum(axis=1) >= 30).tolist() == wall_rows
    assert np.flatnonzero(grid.obstacle.sum(axis=0) >= 20).tolist() == wall_cols
    assert grid.obstacle.sum() == 2 * 40 + 4 * 25 - 2 * 4 - 22
    assert len(regions(~grid.obstacle)) == 1
    assert load_map("rooms-6x6-r2-s0").obstacle.sum() == 0  # smaller than one room: open


def test_random_maps_have_their_density_and_use_only_the_largest_region() -> None:
    grid = generate_map("random", 200, 200, 64, seed=8, density=0.3)
    assert abs(grid.obstacle.mean() - 0.3) < 0.01  # about 4 standard deviations
    largest = max(regions(~grid.obstacle), key=len)
    reachable = goal_distances(grid.obstacle, grid.goal) >= 0
    assert set(zip(*np.nonzero(reachable), strict=True)) == largest
    assert load_map("random-40x40-r8-s1").obstacle.mean() == pytest.approx(0.2, abs=0.05)


def test_a_random_map_without_obstacles_is_the_open_map() -> None:
    empty, open_map = load_map("random-20x30-r5-s3-density0"), load_map("open-20x30-r5-s3")
    assert empty.to_text() == open_map.to_text()


@pytest.mark.parametrize("kind", GENERATOR_KINDS)
def test_hundreds_of_robots(kind: str) -> None:
    grid = generate_map(kind, 60, 60, 300, seed=1)
    assert grid.n_robots == 300
    assert parse_map(grid.to_text(), name=grid.name) == grid


def test_options_other_than_the_defaults_are_written_into_the_name() -> None:
    assert generated_map_name("maze", 50, 50, 16, 3) == "maze-50x50-r16-s3"
    assert generated_map_name("maze", 50, 50, 16, 3, openings=0.1) == "maze-50x50-r16-s3"
    assert generated_map_name("maze", 50, 50, 16, 3, openings=1) == "maze-50x50-r16-s3-openings1"
    assert generated_map_name("rooms", 9, 9, 1, 0, room=3) == "rooms-9x9-r1-s0-room3"
    tiny = generated_map_name("random", 9, 9, 1, 0, density=1e-5)
    assert tiny == "random-9x9-r1-s0-density0.00001"
    grid = generate_map("random", 30, 30, 4, seed=2, density=0.35)
    assert grid.name == "random-30x30-r4-s2-density0.35"
    assert load_map(grid.name) == grid
    assert set(GENERATOR_OPTIONS) == set(GENERATOR_KINDS)


@pytest.mark.slow  # a second Python process
def test_the_same_name_gives_the_same_text_in_another_process() -> None:
    names = [
        "maze-50x50-r16-s3",
        "rooms-40x60-r12-s7",
        "random-30x30-r8-s2-density0.3",
        "open-20x20-r64-s9",
    ]
    program = (
        "import hashlib, sys\n"
        "from ose_marl.envs.maps import load_map\n"
        "for name in sys.argv[1:]:\n"
        "    print(hashlib.sha256(load_map(name).to_text().encode()).hexdigest())\n"
    )
    completed = subprocess.run(
        [sys.executable, "-c", program, *names], capture_output=True, text=True, check=True
    )
    here = [hashlib.sha256(load_map(name).to_text().encode()).hexdigest() for name in names]
    assert completed.stdout.split() == here
    kind, size, robots, seed = "maze", (50, 50), 16, 3
    assert generate_map(kind, *size, robots, seed) == generate_map(kind, *size, robots, seed)
    assert len({load_map(f"maze-50x50-r16-s{seed}").to_text() for seed in range(5)}) == 5


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("mazes-10x10-r2-s0", "unknown map kind 'mazes' (kinds: maze, rooms, random, open)"),
        ("maze-10x10-r0-s0", "map 'maze-10x10-r0-s0': 0 robots (a map needs at least 1)"),
        (
            "open-3x3-r9-s0",
            "map 'open-3x3-r9-s0': 9 robots and a goal need 10 cells, more than the 9 of a "
            "3 x 3 grid (use at most 8 robots or a larger map)",
        ),
        (
            "maze-3x3-r7-s0",
            "map 'maze-3x3-r7-s0': only 6 cells besides the goal can reach it, too few for 7 "
            "robots (use fewer robots or a larger map)",
        ),
        (
            "maze-0x10-r1-s0",
            "map 'maze-0x10-r1-s0': a 0 x 10 grid is too small (each side at least 1)",
        ),
        (
            "maze-100000x100000-r1-s0",
            "map 'maze-100000x100000-r1-s0': a 100000 x 100000 grid is too large (each side at "
            "most 1000)",
        ),
        (
            "maze-10x10-r1",
            "map name 'maze-10x10-r1' is not of the form <kind>-<H>x<W>-r<N>-s<seed>"
            "[-<option><value>...] (e.g. maze-50x50-r16-s3)",
        ),
        (
            "maze-010x10-r1-s0",
            "map name 'maze-010x10-r1-s0' is not written canonically (write 'maze-10x10-r1-s0')",
        ),
        ("random-10x10-r1-s0-density0.2", "(write 'random-10x10-r1-s0')"),
        (
            "random-10x10-r1-s0-density1.5",
            "map 'random-10x10-r1-s0': density=1.5 is outside [0.0, 1.0)",
        ),
        (
            "random-10x10-r1-s0-density0.1.2",
            "map name 'random-10x10-r1-s0-density0.1.2': density value '0.1.2' is not a number",
        ),
        (
            "open-10x10-r1-s0-density0.5",
            "map 'open-10x10-r1-s0': kind 'open' has no option 'density' (it has no options)",
        ),
        (
            "maze-10x10-r1-s0-room3",
            "map 'maze-10x10-r1-s0': kind 'maze' has no option 'room' (options: openings)",
        ),
        ("rooms-10x10-r1-s0-room0", "map 'rooms-10x10-r1-s0': room=0 is outside [1, 1000]"),
    ],
)
def test_a_bad_name_says_what_and_the_fix(name: str, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        load_map(name)


def test_a_bare_kind_is_an_unknown_map_that_shows_the_name_form() -> None:
    with pytest.raises(
        ValueError,
        match=re.escape(
            "unknown map 'maze' (built-in maps: paper, corridor, rooms; generated maps: "
            "<kind>-<H>x<W>-r<N>-s<seed> with kind maze, rooms, random, open, e.g. "
            "maze-50x50-r16-s3; or pass a path to a map file or the map text itself)"
        ),
    ):
        load_map("maze")


@pytest.mark.parametrize(
    ("args", "options", "message"),
    [
        (("hex", 5, 5, 1, 0), {}, "unknown map kind 'hex'"),
        (("maze", 5.0, 5, 1, 0), {}, "map kind 'maze': height must be an integer, got 5.0"),
        (("maze", 5, 5, True, 0), {}, "map kind 'maze': robots must be an integer, got True"),
        (
            ("maze", 5, 5, 1, -1),
            {},
            "map kind 'maze': seed must be an integer in [0, 2^62], got -1",
        ),
        (("maze", 5, 5, 1, 0), {"openings": "many"}, "openings must be a number, got 'many'"),
        (("rooms", 5, 5, 1, 0), {"room": 2.5}, "room must be an integer, got 2.5"),
        (("rooms", 7, 7, 2, 0), {"room": float("nan")}, "room must be an integer, got nan"),
        (("rooms", 7, 7, 2, 0), {"room": float("inf")}, "room must be an integer, got inf"),
        (("maze", 5, 5, 1, 0), {"openings": float("nan")}, "openings=nan is outside [0.0, 1.0]"),
        (("random", 1, 2, 1, 0), {"density": 0.999999}, "every cell is an obstacle"),
    ],
)
def test_generate_map_refuses_bad_arguments(args: tuple, options: dict, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        generate_map(*args, **options)


def test_the_env_takes_a_generated_name() -> None:
    env = grid_navigation_v0.parallel_env(map="maze-50x50-r16-s3")
    observations, _ = env.reset()
    assert env.possible_agents == [f"robot_{i}" for i in range(16)]
    assert [int(observations[agent]) for agent in env.agents] == (
        load_map("maze-50x50-r16-s3").starts.tolist()
    )


def test_the_env_passes_the_parallel_api_test_on_100x100_with_32_robots() -> None:
    parallel_api_test(grid_navigation_v0.parallel_env(map="maze-100x100-r32-s1"), num_cycles=300)


def test_64_robots_step_through_the_env_without_sharing_a_tile() -> None:
    env = grid_navigation_v0.parallel_env(map="open-12x12-r64-s0", max_cycles=50)
    env.reset()
    rng = np.random.default_rng(0)
    while env.agents:
        env.step({agent: int(rng.integers(5)) for agent in env.agents})
        cells = list(env.cells.values())
        assert len(set(cells)) == len(cells)


#: The digests of a few generated maps, computed before the maps module was split in three
#: (``envs/grid.py``, ``envs/maps.py``, ``envs/generators.py``): a generator's change of output
#: shows here. A deliberate change updates them and says so (figures and results change with it).
PINNED_DIGESTS = {
    "maze-21x21-r1-s0": "c4f6856785ffe5ccde3cc3c67afe97e3b2e369dec582b880d7fed126f30674ee",
    "maze-21x21-r1-s0-openings0": "809514a358c8e9f12baa5a0e5d95cad750052142f833532bdead3237cabe44b9",
    "maze-31x41-r8-s3-openings0.3": "3fcffb0df72c94dcf707c5e4aada9b099e386dd57cbfaf013e965d4ff9b862d7",
    "maze-200x200-r64-s5": "41f45deb48f461049d723ce8b6c8e213c59902d83d73c661047d3af62f4763cd",
    "rooms-30x30-r4-s1": "9d86e6bacfc604c4e61989af65de6141338619fe11544a224feb4815f21e8609",
    "rooms-24x37-r6-s2-room5": "fd1f0aef546cf4494c6e4d348d9481a50471fdb878462b35bc275563abecf747",
    "random-25x25-r5-s7": "4cb52ee21c2d7c21c7816009b84fa625e79d94ffb2a0474a8228d5a7a2a854d5",
    "random-40x40-r8-s1-density0.3": "2e15992a1b16da5a2968f6c4e176446aef032f7a92120e0fcfd21bc380e2e5cb",
    "open-9x13-r3-s4": "71f2e2db80cf2f5e8ad85237143c13981d74fbece909b8c1f7b048bf0cb42035",
    "open-50x50-r64-s2": "014b5fb946bc7118aadb15ea85b69fe601deae9244abc5da27575e88f30cffc0",
}


@pytest.mark.parametrize("name", PINNED_DIGESTS)
def test_generated_maps_keep_their_pinned_digests(name: str) -> None:
    assert load_map(name).digest == PINNED_DIGESTS[name]


@pytest.mark.parametrize("kind", GENERATORS)
def test_every_option_of_every_kind_is_in_the_name_and_read_back(kind: str) -> None:
    generator = GENERATORS[kind]
    assert tuple(GENERATORS) == GENERATOR_KINDS
    assert GENERATOR_OPTIONS[kind] == {o.name: o.default for o in generator.options}
    plain = generated_map_name(kind, 11, 13, 2, 5)
    assert plain == f"{kind}-11x13-r2-s5"
    assert parse_generated_name(plain) == {
        "kind": kind, "height": 11, "width": 13, "n_robots": 2, "seed": 5,
    }  # fmt: skip
    # Every option at its default is left out of the name; every other value is written.
    assert generated_map_name(kind, 11, 13, 2, 5, **generator.defaults) == plain
    others = {o.name: o.low if o.low != o.default else o.high for o in generator.options}
    name = generated_map_name(kind, 11, 13, 2, 5, **others)
    for option in generator.options:
        assert f"-{option.name}" in name
        one = generated_map_name(kind, 11, 13, 2, 5, **{option.name: others[option.name]})
        assert generated_map_name(**parse_generated_name(one)) == one
        assert parse_generated_name(one)[option.name] == others[option.name]
        assert type(parse_generated_name(one)[option.name]) is type(option.default)
        with pytest.raises(ValueError, match=f"{option.name}.* is outside"):
            beyond = option.high + 1 if option.high_included else option.high
            generate_map(kind, 11, 13, 2, 5, **{option.name: beyond})
    assert generated_map_name(**parse_generated_name(name)) == name
    assert load_map(name) == generate_map(kind, 11, 13, 2, 5, **others)
    assert load_map(name).name == name
