"""Grid maps: the text format, the built-in maps, parsing and validation, a random generator.

A map is text, one character per cell and one line per grid row, row 0 at the top (SPEC
section 1)::

    .      free cell
    #      obstacle
    G      goal (shared by every robot; a map may have several)
    0..9   start cell of robot_0..robot_9 (the cell itself is free)

Blank lines at either end and trailing whitespace are ignored. Anything else that is wrong is
refused with a ``ValueError`` naming the line and column (both 1-based, counted in the text as
given) and the fix, e.g. ``map line 3, column 7: unknown character 'x' (expected one of . # G
0-9)``. The same characters are used by ``render_mode="ansi"``, so parsing a rendered grid gives
the grid back.

Examples
--------
>>> grid = parse_map("0.#\\n..G")
>>> grid.height, grid.width, grid.n_robots
(2, 3, 1)
>>> print(grid.to_text(), end="")
0.#
..G
>>> load_map("paper").starts.tolist()
[0, 9, 99]
"""

from __future__ import annotations

import hashlib
import os
import re
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.core import Cell

FREE_CHAR, OBSTACLE_CHAR, GOAL_CHAR = ".", "#", "G"
ROBOT_CHARS = "0123456789"
MAP_CHARS = FREE_CHAR + OBSTACLE_CHAR + GOAL_CHAR + ROBOT_CHARS
MAX_ROBOTS = len(ROBOT_CHARS)

_EXPECTED_CHARS = "expected one of . # G 0-9"

#: Built-in maps: name -> map text.
MAPS: dict[str, str] = {
    # Our reconstruction of the paper's world (its figures are lost): 10 x 10, a pocket of 9
    # obstacles around the goal with the only way in from below, three robots in the corners.
    "paper": """\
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
""",
    # Two robots whose shortest paths (8 steps each) meet in the single cell before the goal.
    "corridor": """\
0......#
.#####.G
1......#
""",
    # Four rooms joined by one-cell doors; the goal is in the south-east room.
    "rooms": """\
0....#.....1
.....#......
............
.....#......
.....#......
##.#####.###
.....#......
.....#......
.....#..G...
............
.....#......
2....#.....3
""",
}


@dataclass(frozen=True, eq=False)
class GridMap:
    """A validated map: the world a robot team lives in.

    The arrays are read-only copies, so a ``GridMap`` can be shared freely. Build one with
    :func:`parse_map`, :func:`load_map` or :func:`generate_random_map`; the constructor checks
    the same rules as the parser but reports places as ``(row, col)``.
    """

    name: str
    """Built-in name, file name without ``.txt``, ``custom-<digest>`` for map text, or the
    generated map's recipe. Names are for people and file names; :attr:`digest` is identity."""
    obstacle: np.ndarray
    """``(height, width)`` bool, True where a cell is an obstacle."""
    goal: np.ndarray
    """``(height, width)`` bool, True where a cell is a goal."""
    starts: np.ndarray
    """``(n_robots,)`` int64, robot i's start cell as a flat index ``row * width + col``."""

    def __post_init__(self) -> None:
        obstacle = _frozen_array(self.obstacle, np.bool_, "obstacle")
        goal = _frozen_array(self.goal, np.bool_, "goal")
        starts = _frozen_array(self.starts, np.int64, "starts")
        if obstacle.ndim != 2 or obstacle.size == 0:
            raise ValueError(
                f"GridMap {self.name!r}: obstacle must be a non-empty 2-D array, "
                f"got shape {obstacle.shape}"
            )
        if goal.shape != obstacle.shape:
            raise ValueError(
                f"GridMap {self.name!r}: goal has shape {goal.shape} but obstacle has shape "
                f"{obstacle.shape} (give both the grid's (height, width))"
            )
        if starts.ndim != 1 or not 1 <= starts.size <= MAX_ROBOTS:
            raise ValueError(
                f"GridMap {self.name!r}: starts must list 1 to {MAX_ROBOTS} cells, "
                f"got shape {starts.shape}"
            )
        height, width = obstacle.shape
        if np.any(obstacle & goal):
            row, col = np.argwhere(obstacle & goal)[0]
            raise ValueError(
                f"GridMap {self.name!r}: cell ({row}, {col}) is both obstacle and goal"
            )
        if not goal.any():
            raise ValueError(f"GridMap {self.name!r}: no goal cell (mark at least one)")
        for i, cell in enumerate(starts.tolist()):
            if not 0 <= cell < height * width:
                raise ValueError(
                    f"GridMap {self.name!r}: robot_{i} starts at cell {cell}, outside the "
                    f"{height} x {width} grid (cells are 0..{height * width - 1})"
                )
            row, col = divmod(cell, width)
            if obstacle[row, col] or goal[row, col]:
                kind = "an obstacle" if obstacle[row, col] else "a goal"
                raise ValueError(
                    f"GridMap {self.name!r}: robot_{i} starts at ({row}, {col}), which is "
                    f"{kind} (robots start on free cells)"
                )
        if np.unique(starts).size != starts.size:
            raise ValueError(
                f"GridMap {self.name!r}: two robots share a start cell, starts="
                f"{starts.tolist()} (give every robot its own cell)"
            )
        reachable = reachable_from_goal(obstacle, goal)
        for i, cell in enumerate(starts.tolist()):
            if not reachable.flat[cell]:
                raise ValueError(
                    f"GridMap {self.name!r}: robot_{i} at {divmod(cell, width)} cannot reach "
                    f"a goal through free cells"
                )
        object.__setattr__(self, "obstacle", obstacle)
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "starts", starts)

    @property
    def height(self) -> int:
        return int(self.obstacle.shape[0])

    @property
    def width(self) -> int:
        return int(self.obstacle.shape[1])

    @property
    def n_robots(self) -> int:
        return int(self.starts.shape[0])

    @property
    def digest(self) -> str:
        """The map's identity: a SHA-256 of its text (obstacles, goals, starts), hex.

        Two maps with the same digest are the same world whatever they are called or where
        they were loaded from; results files and the resume check compare digests.
        """
        return hashlib.sha256(self.to_text().encode("utf-8")).hexdigest()

    @property
    def slug(self) -> str:
        """:attr:`name` made safe for a file name: ``[A-Za-z0-9_.-]``, never starting with a dot."""
        return re.sub(r"[^A-Za-z0-9_.-]+", "-", self.name).lstrip(".-") or "map"

    def cell_grid(self) -> np.ndarray:
        """``(height, width)`` int8 :class:`envs.core.Cell` codes: FREE, OBSTACLE or GOAL."""
        grid = np.full(self.obstacle.shape, Cell.FREE, dtype=np.int8)
        grid[self.obstacle] = Cell.OBSTACLE
        grid[self.goal] = Cell.GOAL
        return grid

    def to_text(self, cells: np.ndarray | None = None) -> str:
        """The map in its text format, one line per row with a final newline.

        Robots are drawn as digits at ``cells`` (``(n_robots,)`` flat indices, -1 for a robot
        that is not on the grid), by default at their starts.
        """
        chars = np.full(self.obstacle.shape, FREE_CHAR, dtype="<U1")
        chars[self.obstacle] = OBSTACLE_CHAR
        chars[self.goal] = GOAL_CHAR
        flat = chars.reshape(-1)
        for i, cell in enumerate((self.starts if cells is None else cells).tolist()):
            if cell >= 0:
                flat[cell] = ROBOT_CHARS[i]
        return "".join("".join(row) + "\n" for row in chars)

    def __reduce__(self) -> tuple:
        # Rebuilt through the constructor, so an unpickled map is validated and read-only too.
        return (GridMap, (self.name, self.obstacle, self.goal, self.starts))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GridMap):
            return NotImplemented
        return (
            self.name == other.name
            and np.array_equal(self.obstacle, other.obstacle)
            and np.array_equal(self.goal, other.goal)
            and np.array_equal(self.starts, other.starts)
        )

    def __hash__(self) -> int:
        return hash((self.name, self.obstacle.shape, self.to_text()))


def _frozen_array(values: object, dtype: type, field: str) -> np.ndarray:
    array = np.array(values)
    if array.dtype != dtype and not np.can_cast(array.dtype, dtype, casting="same_kind"):
        raise ValueError(f"GridMap {field} must have dtype {np.dtype(dtype)}, got {array.dtype}")
    array = np.ascontiguousarray(array, dtype=dtype)
    array.flags.writeable = False
    return array


def reachable_from_goal(obstacle: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Cells from which a goal can be reached through non-obstacle cells: ``(H, W)`` bool.

    Moves are the four compass steps of the action set; robots do not block (they move).
    """
    height, width = obstacle.shape
    reachable = goal.copy()
    queue = deque(map(tuple, np.argwhere(goal).tolist()))
    while queue:
        row, col = queue.popleft()
        for r, c in ((row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)):
            if 0 <= r < height and 0 <= c < width and not reachable[r, c] and not obstacle[r, c]:
                reachable[r, c] = True
                queue.append((r, c))
    return reachable


def goal_distances(obstacle: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Steps from every cell to the nearest goal through free cells: ``(H, W)`` int64, -1 where
    no goal can be reached. Robots are ignored (they move), as in :func:`reachable_from_goal`."""
    height, width = obstacle.shape
    distance = np.full((height, width), -1, dtype=np.int64)
    distance[goal] = 0
    queue = deque(map(tuple, np.argwhere(goal).tolist()))
    while queue:
        row, col = queue.popleft()
        for r, c in ((row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)):
            if 0 <= r < height and 0 <= c < width and distance[r, c] < 0 and not obstacle[r, c]:
                distance[r, c] = distance[row, col] + 1
                queue.append((r, c))
    return distance


def shortest_paths(world: GridMap) -> np.ndarray:
    """L_r: each robot's shortest path length from its start to a goal, ``(n_robots,)`` int64.

    Evaluation-side knowledge (SPEC 4.1): the excess-steps metric uses it, no learner sees it.

    Examples
    --------
    >>> shortest_paths(load_map("paper")).tolist()
    [14, 15, 10]
    """
    return goal_distances(world.obstacle, world.goal).reshape(-1)[world.starts]


def parse_map(text: str, name: str | None = None) -> GridMap:
    """Parse map text (see the module docstring) into a validated :class:`GridMap`.

    Without a ``name`` the map is called ``custom-<first 8 hex digits of its digest>``, so two
    different inline maps never share a name.

    Raises
    ------
    ValueError
        ``"map line L, column C: <reason> (<fix>)"`` for ragged rows, unknown characters,
        repeated or non-contiguous robot digits and robots that cannot reach a goal; the
        map-wide faults (no goal, no robot) read ``"map: <reason> (<fix>)"``.

    Examples
    --------
    >>> parse_map("0x.G")
    Traceback (most recent call last):
    ...
    ValueError: map line 1, column 2: unknown character 'x' (expected one of . # G 0-9)
    """
    lines = [line.rstrip() for line in text.split("\n")]
    first = next((i for i, line in enumerate(lines) if line), None)
    if first is None:
        raise ValueError("map: the text is empty (write one line of . # G 0-9 per grid row)")
    last = max(i for i, line in enumerate(lines) if line)
    rows = lines[first : last + 1]
    width = len(rows[0])

    def where(row: int, col: int) -> str:
        return f"map line {first + row + 1}, column {col + 1}"

    robot_cells: dict[int, tuple[int, int]] = {}
    for row, line in enumerate(rows):
        if not line:
            raise ValueError(
                f"{where(row, 0)}: blank line inside the map (remove it; blank lines are "
                f"allowed only before and after the grid)"
            )
        if len(line) != width:
            raise ValueError(
                f"{where(row, min(len(line), width))}: row has {len(line)} cells but the first "
                f"row has {width} (make every row {width} characters long)"
            )
        for col, char in enumerate(line):
            if char not in MAP_CHARS:
                raise ValueError(
                    f"{where(row, col)}: unknown character {char!r} ({_EXPECTED_CHARS})"
                )
            if char in ROBOT_CHARS:
                robot = int(char)
                if robot in robot_cells:
                    first_row, first_col = robot_cells[robot]
                    raise ValueError(
                        f"{where(row, col)}: robot digit {char!r} appears again, first at "
                        f"{where(first_row, first_col)[4:]} (give each robot exactly one start)"
                    )
                robot_cells[robot] = (row, col)

    chars = np.array([list(line) for line in rows])
    goal = chars == GOAL_CHAR
    obstacle = chars == OBSTACLE_CHAR
    if not goal.any():
        raise ValueError(f"map: no goal cell (put a {GOAL_CHAR!r} on a free cell)")
    if not robot_cells:
        raise ValueError("map: no robot (put the digit '0' on robot_0's start cell)")
    for robot in sorted(robot_cells):
        if robot > 0 and robot - 1 not in robot_cells:
            raise ValueError(
                f"{where(*robot_cells[robot])}: robot digit '{robot}' but no '{robot - 1}' "
                f"(number the robots 0, 1, 2, ... without gaps)"
            )
    reachable = reachable_from_goal(obstacle, goal)
    for robot in sorted(robot_cells):
        row, col = robot_cells[robot]
        if not reachable[row, col]:
            raise ValueError(
                f"{where(row, col)}: robot_{robot} cannot reach a goal from its start through "
                f"free cells (open a path through the '#' cells or move the robot)"
            )
    starts = np.array(
        [row * width + col for _, (row, col) in sorted(robot_cells.items())], dtype=np.int64
    )
    if name is None:
        unnamed = GridMap(name="custom", obstacle=obstacle, goal=goal, starts=starts)
        name = f"custom-{unnamed.digest[:8]}"
    return GridMap(name=name, obstacle=obstacle, goal=goal, starts=starts)


def load_map(spec: str | os.PathLike[str] | GridMap) -> GridMap:
    """A map from a built-in name, a path to a map file, the map text itself, or a ``GridMap``.

    Examples
    --------
    >>> load_map("corridor").n_robots
    2
    >>> load_map("0.G").width
    3
    """
    if isinstance(spec, GridMap):
        return spec
    if isinstance(spec, os.PathLike):
        return _load_file(Path(spec))
    if not isinstance(spec, str):
        raise TypeError(
            f"map must be a built-in name, a path, map text or a GridMap, got {type(spec).__name__}"
        )
    if spec in MAPS:
        return parse_map(MAPS[spec], name=spec)
    if "\n" in spec or (spec and set(spec.strip()) <= set(MAP_CHARS)):
        return parse_map(spec)
    if Path(spec).is_file():
        return _load_file(Path(spec))
    raise ValueError(
        f"unknown map {spec!r} (built-in maps: {', '.join(MAPS)}; or pass a path to a map file "
        f"or the map text itself)"
    )


def _load_file(path: Path) -> GridMap:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"map file {str(path)!r} does not exist (check the path)") from None
    try:
        return parse_map(text, name=path.name.removesuffix(".txt"))
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None


def generate_random_map(
    height: int,
    width: int,
    n_robots: int,
    *,
    obstacle_density: float = 0.2,
    seed: int | None = None,
) -> GridMap:
    """A random valid map: one goal, ``n_robots`` starts, obstacles with the given density.

    Obstacles are drawn independently per cell; the goal and the starts are drawn from the
    free cells connected to the goal, so every robot can reach it. Draws that leave too few
    connected cells are repeated; if a hundred draws fail, the grid is left without obstacles.
    The same ``seed`` gives the same map (numpy ``SeedSequence``); ``seed=None`` draws fresh
    entropy.

    Examples
    --------
    >>> generate_random_map(4, 5, 2, seed=7) == generate_random_map(4, 5, 2, seed=7)
    True
    """
    if height < 1 or width < 1:
        raise ValueError(f"height and width must be >= 1, got {height} x {width}")
    if not 1 <= n_robots <= MAX_ROBOTS:
        raise ValueError(f"n_robots must be 1..{MAX_ROBOTS}, got {n_robots}")
    if n_robots + 1 > height * width:
        raise ValueError(
            f"a {height} x {width} grid has {height * width} cells, too few for {n_robots} "
            f"robots and a goal (make the grid larger)"
        )
    if not 0.0 <= obstacle_density < 1.0:
        raise ValueError(f"obstacle_density must be in [0, 1), got {obstacle_density}")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    n_cells = height * width
    goal = np.zeros((height, width), dtype=bool)
    for attempt in range(101):
        if attempt < 100:
            obstacle = rng.random((height, width)) < obstacle_density
        else:
            obstacle = np.zeros((height, width), dtype=bool)
        free = np.flatnonzero(~obstacle)
        if free.size < n_robots + 1:
            continue
        goal_cell = int(rng.choice(free))
        goal[:] = False
        goal.flat[goal_cell] = True
        connected = np.flatnonzero(reachable_from_goal(obstacle, goal).reshape(n_cells))
        candidates = connected[connected != goal_cell]
        if candidates.size >= n_robots:
            starts = rng.choice(candidates, size=n_robots, replace=False).astype(np.int64)
            break
    name = f"random_{height}x{width}_{n_robots}robots_seed{seed}"
    return GridMap(name=name, obstacle=obstacle, goal=goal, starts=starts)
