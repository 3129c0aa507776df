"""Grid maps: the text format, built-in and generated maps, parsing, validation and loading.

A map is text, one character per cell and one line per grid row, row 0 at the top (SPEC
section 1)::

    .      free cell
    #      obstacle
    G      goal (shared by every robot; a map may have several)
    0..9   start cell of robot_0..robot_9 (the cell itself is free)
    @      an unnumbered start: the @ cells are robot_0, robot_1, ... in reading order

A map numbers its robots with digits or marks every start with ``@``, never both; ``@`` is how a
map holds more than ten robots. Blank lines at either end and trailing whitespace are ignored.
Anything else that is wrong is refused with a ``ValueError`` naming the line and column (both
1-based, counted in the text as given) and the fix, e.g. ``map line 3, column 7: unknown
character 'x' (expected one of . # G 0-9 @)``. :meth:`GridMap.to_text` prints digits for up to
ten robots and ``@`` for more, and ``render_mode="ansi"`` uses the same characters, so parsing a
printed map gives the map back.

Generated maps are named ``<kind>-<H>x<W>-r<N>-s<seed>`` (e.g. ``maze-50x50-r16-s3``), kinds
:data:`GENERATOR_KINDS`; see :func:`generate_map` for the kinds, their options and where the goal
and the starts go. A name is accepted wherever a built-in name is, and gives the same map every
time.

Examples
--------
>>> grid = parse_map("0.#\\n..G")
>>> grid.height, grid.width, grid.n_robots
(2, 3, 1)
>>> print(grid.to_text(), end="")
0.#
..G
>>> parse_map("@.@\\n.#G").starts.tolist()
[0, 2]
>>> load_map("paper").starts.tolist()
[0, 9, 99]
>>> print(load_map("open-3x3-r8-s0").to_text(), end="")
012
3G4
567
"""

from __future__ import annotations

import codecs
import functools
import hashlib
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from ose_marl.envs.core import Cell

FREE_CHAR, OBSTACLE_CHAR, GOAL_CHAR = ".", "#", "G"
ROBOT_CHARS = "0123456789"
UNNUMBERED_START_CHAR = "@"
MAP_CHARS = FREE_CHAR + OBSTACLE_CHAR + GOAL_CHAR + ROBOT_CHARS + UNNUMBERED_START_CHAR

_EXPECTED_CHARS = "expected one of . # G 0-9 @"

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

#: The kinds of generated maps, see :func:`generate_map`.
GENERATOR_KINDS = ("maze", "rooms", "random", "open")

#: Each kind's options and their defaults; a map generated with other values carries them in
#: its name (``random-40x40-r8-s1-density0.3``).
GENERATOR_OPTIONS: dict[str, dict[str, float | int]] = {
    "maze": {"openings": 0.1},
    "rooms": {"room": 7},
    "random": {"density": 0.2},
    "open": {},
}

#: The largest side of a generated map: larger grids are refused before anything is allocated.
MAX_GENERATED_SIDE = 1000
#: The largest seed of a generated map, the bound of a run's seed too (``ose_marl.config``).
MAX_GENERATED_SEED = 2**62

#: Starts are drawn from this fraction of the goal's reachable cells farthest from it (but from
#: at least twice as many cells as there are robots).
START_POOL_FRACTION = 0.1

# (low, high, high included) of every option's value.
_OPTION_RANGES: dict[str, tuple[float, float, bool]] = {
    "openings": (0.0, 1.0, True),
    "room": (1, MAX_GENERATED_SIDE, True),
    "density": (0.0, 1.0, False),
}

_NAME_FORM = "<kind>-<H>x<W>-r<N>-s<seed>"
_GENERATED_NAME = re.compile(
    r"(?P<kind>[a-z]+)-(?P<height>\d+)x(?P<width>\d+)-r(?P<robots>\d+)-s(?P<seed>\d+)"
    r"(?P<options>(?:-[a-z]+[0-9.]+)*)"
)
_NAME_OPTION = re.compile(r"-([a-z]+)([0-9.]+)")


@dataclass(frozen=True, eq=False)
class GridMap:
    """A validated map: the world a robot team lives in.

    The arrays are read-only copies, so a ``GridMap`` can be shared freely. Build one with
    :func:`parse_map`, :func:`load_map`, :func:`generate_map` or :func:`generate_random_map`;
    the constructor checks the same rules as the parser but reports places as ``(row, col)``.
    With more than ten robots the starts must be in reading order (ascending cells), the order
    in which ``@`` numbers them, so that :meth:`to_text` describes the map completely.
    """

    name: str
    """Built-in name, file name without ``.txt``, ``custom-<digest>`` for map text, or the
    generated map's name. Names are for people and file names; :attr:`digest` is identity."""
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
        if starts.ndim != 1 or starts.size == 0:
            raise ValueError(
                f"GridMap {self.name!r}: starts must list at least one cell, got shape "
                f"{starts.shape}"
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
        if starts.size > len(ROBOT_CHARS) and np.any(np.diff(starts) < 0):
            i = int(np.flatnonzero(np.diff(starts) < 0)[0])
            raise ValueError(
                f"GridMap {self.name!r}: with more than {len(ROBOT_CHARS)} robots the starts "
                f"must be in reading order, as '{UNNUMBERED_START_CHAR}' numbers them, but "
                f"robot_{i} starts at cell {starts[i]} and robot_{i + 1} at cell "
                f"{starts[i + 1]} (sort the starts)"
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
        """``(height, width)`` int8 :class:`~.core.Cell` codes: FREE, OBSTACLE or GOAL."""
        grid = np.full(self.obstacle.shape, Cell.FREE, dtype=np.int8)
        grid[self.obstacle] = Cell.OBSTACLE
        grid[self.goal] = Cell.GOAL
        return grid

    def to_text(self, cells: np.ndarray | None = None) -> str:
        """The map in its text format, one line per row with a final newline.

        Robots are drawn at ``cells`` (``(n_robots,)`` flat indices, -1 for a robot that is not
        on the grid), by default at their starts: as their digits when the map has at most ten
        robots, as ``@`` when it has more (at the starts, which are then in reading order, that
        is the same map; elsewhere it is a picture that no longer tells the robots apart).
        """
        chars = np.full(self.obstacle.shape, FREE_CHAR, dtype="<U1")
        chars[self.obstacle] = OBSTACLE_CHAR
        chars[self.goal] = GOAL_CHAR
        flat = chars.reshape(-1)
        numbered = self.n_robots <= len(ROBOT_CHARS)
        for i, cell in enumerate((self.starts if cells is None else cells).tolist()):
            if cell >= 0:
                flat[cell] = ROBOT_CHARS[i] if numbered else UNNUMBERED_START_CHAR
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


@numba.njit(cache=True)
def goal_distances(obstacle, goal):
    """Steps from every cell to the nearest goal through non-obstacle cells.

    Moves are the four compass steps of the action set; robots do not block (they move).

    Parameters
    ----------
    obstacle, goal : (height, width) bool

    Returns
    -------
    (height, width) int64
        0 on a goal, -1 where no goal can be reached (obstacles included).
    """
    height, width = obstacle.shape
    distance = np.full((height, width), -1, dtype=np.int64)
    queue = np.empty(height * width, dtype=np.int64)
    tail = 0
    for row in range(height):
        for col in range(width):
            if goal[row, col]:
                distance[row, col] = 0
                queue[tail] = row * width + col
                tail += 1
    head = 0
    while head < tail:
        row, col = queue[head] // width, queue[head] % width
        head += 1
        for r, c in ((row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)):
            if 0 <= r < height and 0 <= c < width and distance[r, c] < 0 and not obstacle[r, c]:
                distance[r, c] = distance[row, col] + 1
                queue[tail] = r * width + c
                tail += 1
    return distance


def reachable_from_goal(obstacle: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Cells from which a goal can be reached through non-obstacle cells: ``(H, W)`` bool."""
    return goal_distances(np.asarray(obstacle, dtype=np.bool_), np.asarray(goal, np.bool_)) >= 0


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
        repeated or non-contiguous robot digits, digits and ``@`` mixed, and robots that cannot
        reach a goal; the map-wide faults (no goal, no robot) read ``"map: <reason> (<fix>)"``.

    Examples
    --------
    >>> parse_map("0x.G")
    Traceback (most recent call last):
    ...
    ValueError: map line 1, column 2: unknown character 'x' (expected one of . # G 0-9 @)
    """
    if not isinstance(text, str):
        raise TypeError(f"map text must be a string, got {type(text).__name__} {text!r}")
    lines = [line.rstrip() for line in text.split("\n")]
    first = next((i for i, line in enumerate(lines) if line), None)
    if first is None:
        raise ValueError("map: the text is empty (write one line of . # G 0-9 @ per grid row)")
    last = max(i for i, line in enumerate(lines) if line)
    rows = lines[first : last + 1]
    width = len(rows[0])

    def where(row: int, col: int) -> str:
        return f"map line {first + row + 1}, column {col + 1}"

    numbered: dict[int, tuple[int, int]] = {}
    unnumbered: list[tuple[int, int]] = []
    first_start: tuple[str, int, int] | None = None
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
            if char != UNNUMBERED_START_CHAR and char not in ROBOT_CHARS:
                continue
            if first_start is None:
                first_start = (char, row, col)
            elif (char == UNNUMBERED_START_CHAR) != (first_start[0] == UNNUMBERED_START_CHAR):
                first_char, first_row, first_col = first_start
                raise ValueError(
                    f"{where(row, col)}: {char!r} in a map whose first start is {first_char!r} "
                    f"at {where(first_row, first_col)[4:]} (mark every start with its robot's "
                    f"digit 0-9 or every start with '{UNNUMBERED_START_CHAR}', not both)"
                )
            if char == UNNUMBERED_START_CHAR:
                unnumbered.append((row, col))
                continue
            robot = int(char)
            if robot in numbered:
                first_row, first_col = numbered[robot]
                raise ValueError(
                    f"{where(row, col)}: robot digit {char!r} appears again, first at "
                    f"{where(first_row, first_col)[4:]} (give each robot exactly one start)"
                )
            numbered[robot] = (row, col)

    chars = np.array([list(line) for line in rows])
    goal = chars == GOAL_CHAR
    obstacle = chars == OBSTACLE_CHAR
    if not goal.any():
        raise ValueError(f"map: no goal cell (put a {GOAL_CHAR!r} on a free cell)")
    if first_start is None:
        raise ValueError(
            f"map: no robot (put the digit '0', or '{UNNUMBERED_START_CHAR}', on a start cell)"
        )
    for robot in sorted(numbered):
        if robot > 0 and robot - 1 not in numbered:
            raise ValueError(
                f"{where(*numbered[robot])}: robot digit '{robot}' but no '{robot - 1}' "
                f"(number the robots 0, 1, 2, ... without gaps)"
            )
    # Rows are read top to bottom and left to right, so the @ cells are in reading order.
    robot_cells = [numbered[robot] for robot in sorted(numbered)] or unnumbered
    reachable = reachable_from_goal(obstacle, goal)
    for robot, (row, col) in enumerate(robot_cells):
        if not reachable[row, col]:
            raise ValueError(
                f"{where(row, col)}: robot_{robot} cannot reach a goal from its start through "
                f"free cells (open a path through the '#' cells or move the robot)"
            )
    starts = np.array([row * width + col for row, col in robot_cells], dtype=np.int64)
    if name is None:
        unnamed = GridMap(name="custom", obstacle=obstacle, goal=goal, starts=starts)
        name = f"custom-{unnamed.digest[:8]}"
    return GridMap(name=name, obstacle=obstacle, goal=goal, starts=starts)


def load_map(spec: str | os.PathLike[str] | GridMap) -> GridMap:
    """A map from a built-in name, a generated map's name, a map file, map text, or a ``GridMap``.

    A string is tried in this order: a built-in name (:data:`MAPS`); a generated map's name
    (``<kind>-<H>x<W>-r<N>-s<seed>``, see :func:`generate_map`); map text (it has a line break
    or only map characters); a path to a map file. A ``PathLike`` is always a file. A file
    named ``X.txt`` gives a map named ``X``; map text gets ``custom-<digest>``.

    Map files are UTF-8 text; a leading byte-order mark is ignored.

    Raises
    ------
    ValueError
        The parser's message (prefixed with the file's path for a file); for a generated name,
        what is wrong with it; ``map file X does not exist``, ``X is a directory`` or ``map file
        X is not a text file`` for such paths; ``unknown map`` otherwise.

    Examples
    --------
    >>> load_map("corridor").n_robots
    2
    >>> load_map("0.G").width
    3
    >>> load_map("maze-9x9-r2-s0").name
    'maze-9x9-r2-s0'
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
    if _GENERATED_NAME.fullmatch(spec):
        return _load_generated(spec)
    if "\n" in spec or not spec.strip():
        return parse_map(spec)
    path = Path(spec)
    if path.is_dir():
        raise ValueError(f"map {spec!r} is a directory (give the path of a map file in it)")
    if set(spec.strip()) <= set(MAP_CHARS):
        return parse_map(spec)
    if path.is_file():
        return _load_file(path)
    if "/" in spec or os.sep in spec or spec.endswith(".txt"):
        raise ValueError(f"map file {spec!r} does not exist (check the path)")
    if "-" in spec and spec.split("-", 1)[0] in GENERATOR_KINDS:
        raise ValueError(
            f"map name {spec!r} is not of the form {_NAME_FORM}[-<option><value>...] "
            f"(e.g. maze-50x50-r16-s3)"
        )
    raise ValueError(
        f"unknown map {spec!r} (built-in maps: {', '.join(MAPS)}; generated maps: "
        f"{_NAME_FORM} with kind {', '.join(GENERATOR_KINDS)}, e.g. maze-50x50-r16-s3; or pass "
        f"a path to a map file or the map text itself)"
    )


def _load_file(path: Path) -> GridMap:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"map file {str(path)!r} does not exist (check the path)") from None
    except IsADirectoryError:
        raise ValueError(
            f"map file {str(path)!r} is a directory (give the path of a map file in it)"
        ) from None
    except OSError as error:
        raise ValueError(
            f"map file {str(path)!r} cannot be read: {error.strerror} (check its permissions)"
        ) from None
    bom = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    try:
        text = data[bom:].decode("utf-8")
    except UnicodeDecodeError as error:
        offset = bom + error.start
    else:
        offset = data.find(b"\0")  # valid UTF-8, but a text file holds no NUL byte
    if offset >= 0:
        raise ValueError(
            f"map file {str(path)!r} is not a text file (byte 0x{data[offset]:02x} at offset "
            f"{offset}; a map file is UTF-8 text, one line per grid row)"
        )
    try:
        return parse_map(text, name=path.name.removesuffix(".txt"))
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None


def generated_map_name(
    kind: str, height: int, width: int, n_robots: int, seed: int, **options: float
) -> str:
    """The canonical name of a generated map, after checking every argument.

    ``<kind>-<H>x<W>-r<N>-s<seed>``, followed by ``-<option><value>`` for every option that
    differs from its default, in the order of :data:`GENERATOR_OPTIONS`.

    Raises
    ------
    ValueError
        An unknown kind or option, a side below 1 or above :data:`MAX_GENERATED_SIDE`, no robot
        or more robots than the grid has cells besides a goal, a negative seed, an option value
        out of its range; each message names the map and the fix.

    Examples
    --------
    >>> generated_map_name("maze", 50, 50, 16, 3)
    'maze-50x50-r16-s3'
    >>> generated_map_name("random", 40, 40, 8, 1, density=0.3)
    'random-40x40-r8-s1-density0.3'
    """
    if not isinstance(kind, str) or kind not in GENERATOR_KINDS:
        raise ValueError(f"unknown map kind {kind!r} (kinds: {', '.join(GENERATOR_KINDS)})")
    for what, value in (("height", height), ("width", width), ("robots", n_robots)):
        if not isinstance(value, int | np.integer) or isinstance(value, bool):
            raise ValueError(f"map kind {kind!r}: {what} must be an integer, got {value!r}")
    if (
        not isinstance(seed, int | np.integer)
        or isinstance(seed, bool)
        or not 0 <= seed <= MAX_GENERATED_SEED
    ):
        raise ValueError(f"map kind {kind!r}: seed must be an integer in [0, 2^62], got {seed!r}")
    provisional = f"{kind}-{height}x{width}-r{n_robots}-s{seed}"
    if min(height, width) < 1:
        raise ValueError(
            f"map {provisional!r}: a {height} x {width} grid is too small (each side at least 1)"
        )
    if max(height, width) > MAX_GENERATED_SIDE:
        raise ValueError(
            f"map {provisional!r}: a {height} x {width} grid is too large (each side at most "
            f"{MAX_GENERATED_SIDE})"
        )
    if n_robots < 1:
        raise ValueError(f"map {provisional!r}: {n_robots} robots (a map needs at least 1)")
    if n_robots + 1 > height * width:
        fix = f"use at most {height * width - 1} robots or" if height * width > 1 else "use"
        raise ValueError(
            f"map {provisional!r}: {n_robots} robots and a goal need {n_robots + 1} cells, more "
            f"than the {height * width} of a {height} x {width} grid ({fix} a larger map)"
        )
    values = _option_values(kind, options, provisional)
    suffix = "".join(
        f"-{option}{_format_value(value)}"
        for option, value in values.items()
        if value != GENERATOR_OPTIONS[kind][option]
    )
    return provisional + suffix


def generate_map(
    kind: str, height: int, width: int, n_robots: int, seed: int, **options: float
) -> GridMap:
    """A generated map, named :func:`generated_map_name`, in which every robot can reach the goal.

    Kinds (options and their defaults in :data:`GENERATOR_OPTIONS`):

    ``maze``
        A perfect maze (a random spanning tree, Kruskal's algorithm) on the lattice of cells
        with even row and column, its passages one cell wide, the cells with both coordinates
        odd always walls; then a fraction ``openings`` (default 0.1, rounded half up) of the
        walls the tree left between two lattice cells is opened too, so that the maze has loops
        where robots can pass each other. An even side ends in a row or column of walls.
    ``rooms``
        Rooms of about ``room`` x ``room`` cells (default 7) separated by walls one cell thick:
        ``(side + 1) // (room + 1)`` rooms along each side (at least one), sized as evenly as
        the side allows; every wall between two neighbouring rooms has one door, one cell at a
        random place along it.
    ``random``
        Every cell an obstacle with probability ``density`` (default 0.2), independently; only
        the largest region of free cells (4-connected; the first in reading order on a tie)
        holds the goal and the starts.
    ``open``
        No obstacles.

    Placement, the same for every kind: the goal is the free cell nearest the grid's centre
    (Euclidean; on a tie the first in reading order), among the cells of the largest region for
    ``random`` and the rooms' cells, not the doors, for ``rooms``. The starts are drawn by the
    seed, without replacement, from the cells farthest from the goal by shortest-path distance:
    the :data:`START_POOL_FRACTION` of the cells that can reach the goal, at least twice as
    many cells as robots, and every cell as far as the nearest of those. Robots are numbered in
    reading order of their starts.

    The seed is split (``SeedSequence(seed).spawn(2)``) into the layout's stream and the starts'
    stream, so maps that differ only in the number of robots share their layout.

    Raises
    ------
    ValueError
        As :func:`generated_map_name`; also when fewer cells than ``n_robots`` besides the goal
        can reach it (only an unlucky ``random`` map or a tiny ``maze`` or ``rooms``).

    Examples
    --------
    With every wall of a 3 x 3 maze opened, its lattice is a ring round the wall at its centre;
    the goal is the first of the four cells nearest the centre, and seven robots fill the rest:

    >>> print(generate_map("maze", 3, 3, 7, seed=0, openings=1.0).to_text(), end="")
    0G1
    2#3
    456
    """
    name = generated_map_name(kind, height, width, n_robots, seed, **options)
    values = _option_values(kind, options, name)
    layout_stream, starts_stream = np.random.SeedSequence(int(seed)).spawn(2)
    obstacle, goal_candidates = _LAYOUTS[kind](
        np.random.default_rng(layout_stream), int(height), int(width), **values
    )
    if not goal_candidates.any():
        raise ValueError(
            f"map {name!r}: every cell is an obstacle (lower the density or enlarge the map)"
        )
    goal = np.zeros_like(obstacle)
    goal.flat[_central_cell(goal_candidates)] = True
    distances = goal_distances(obstacle, goal).reshape(-1)
    starts = _far_starts(distances, int(n_robots), np.random.default_rng(starts_stream), name)
    return GridMap(name=name, obstacle=obstacle, goal=goal, starts=starts)


@functools.lru_cache(maxsize=16)
def _load_generated(spec: str) -> GridMap:
    """The map of a generated name; cached because experiments load one map many times."""
    match = _GENERATED_NAME.fullmatch(spec)
    kind = match["kind"]
    options: dict[str, float] = {}
    for option, text in _NAME_OPTION.findall(match["options"]):
        default = GENERATOR_OPTIONS.get(kind, {}).get(option)
        try:
            options[option] = int(text) if isinstance(default, int) else float(text)
        except ValueError:
            raise ValueError(
                f"map name {spec!r}: {option} value {text!r} is not a number"
            ) from None
    args = (kind, int(match["height"]), int(match["width"]), int(match["robots"]))
    canonical = generated_map_name(*args, int(match["seed"]), **options)
    if canonical != spec:
        raise ValueError(f"map name {spec!r} is not written canonically (write {canonical!r})")
    return generate_map(*args, int(match["seed"]), **options)


def _option_values(kind: str, options: dict[str, float], name: str) -> dict[str, float | int]:
    """Every option of ``kind``, given or default, checked against its range."""
    defaults = GENERATOR_OPTIONS[kind]
    for option in options:
        if option not in defaults:
            known = f"options: {', '.join(defaults)}" if defaults else "it has no options"
            raise ValueError(f"map {name!r}: kind {kind!r} has no option {option!r} ({known})")
    values = {**defaults, **options}
    for option, value in values.items():
        low, high, high_included = _OPTION_RANGES[option]
        wanted_int = isinstance(defaults[option], int)
        is_number = isinstance(value, int | float | np.integer | np.floating)
        if not is_number or isinstance(value, bool) or (wanted_int and value != int(value)):
            kind_of = "an integer" if wanted_int else "a number"
            raise ValueError(f"map {name!r}: {option} must be {kind_of}, got {value!r}")
        if not (low <= value <= high if high_included else low <= value < high):
            interval = f"[{low}, {high}]" if high_included else f"[{low}, {high})"
            raise ValueError(f"map {name!r}: {option}={value} is outside {interval}")
        values[option] = int(value) if wanted_int else float(value)
    return values


def _format_value(value: float | int) -> str:
    """An option's value as a name writes it: shortest digits, no exponent (0.3, 7, 0.00001)."""
    if isinstance(value, int):
        return str(value)
    return np.format_float_positional(value, trim="-")


def _central_cell(candidates: np.ndarray) -> int:
    """The flat index of the ``candidates`` cell nearest the grid's centre, first on a tie."""
    height, width = candidates.shape
    rows, cols = np.nonzero(candidates)
    # Twice the offsets from the centre ((H - 1) / 2, (W - 1) / 2), to stay in integers.
    squared = (2 * rows - (height - 1)) ** 2 + (2 * cols - (width - 1)) ** 2
    best = int(np.argmin(squared))
    return int(rows[best] * width + cols[best])


def _far_starts(
    distances: np.ndarray, n_robots: int, rng: np.random.Generator, name: str
) -> np.ndarray:
    """``n_robots`` start cells drawn from the farthest reachable cells, in reading order.

    ``distances``: ``(H * W,)`` int64 steps to the goal, -1 where unreachable.
    """
    reachable = np.flatnonzero(distances > 0)
    if reachable.size < n_robots:
        raise ValueError(
            f"map {name!r}: only {reachable.size} cells besides the goal can reach it, too few "
            f"for {n_robots} robots (use fewer robots or a larger map)"
        )
    pool_size = max(2 * n_robots, math.ceil(START_POOL_FRACTION * reachable.size))
    pool_size = min(pool_size, reachable.size)
    reach = distances[reachable]
    cutoff = np.partition(reach, reach.size - pool_size)[reach.size - pool_size]
    pool = reachable[reach >= cutoff]
    return np.sort(rng.choice(pool, size=n_robots, replace=False)).astype(np.int64)


@numba.njit(cache=True)
def _spanning_tree(node_rows, node_cols, order):
    """Kruskal's algorithm on a ``node_rows x node_cols`` lattice, edges tried in ``order``.

    Edge ``e < node_rows * (node_cols - 1)`` joins node ``(r, c)`` to ``(r, c + 1)`` with
    ``r, c = divmod(e, node_cols - 1)``; the others join ``(r, c)`` to ``(r + 1, c)``. Returns
    ``(n_edges,)`` bool, True for the tree's edges.
    """
    n_horizontal = node_rows * (node_cols - 1)
    parent = np.arange(node_rows * node_cols)
    in_tree = np.zeros(order.size, dtype=np.bool_)
    for edge in order:
        if edge < n_horizontal:
            a = edge // (node_cols - 1) * node_cols + edge % (node_cols - 1)
            b = a + 1
        else:
            a = edge - n_horizontal
            b = a + node_cols
        while parent[a] != a:  # find with path halving
            parent[a] = parent[parent[a]]
            a = parent[a]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a != b:
            parent[a] = b
            in_tree[edge] = True
    return in_tree


@numba.njit(cache=True)
def _largest_region(free):
    """``(H, W)`` bool mask of the largest 4-connected region of ``free`` cells (first on a tie)."""
    height, width = free.shape
    label = np.full(height * width, -1, dtype=np.int64)
    queue = np.empty(height * width, dtype=np.int64)
    best_label, best_size = -1, 0
    n_labels = 0
    for start in range(height * width):
        if not free[start // width, start % width] or label[start] >= 0:
            continue
        label[start] = n_labels
        queue[0] = start
        head, tail = 0, 1
        while head < tail:
            row, col = queue[head] // width, queue[head] % width
            head += 1
            for r, c in ((row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)):
                if 0 <= r < height and 0 <= c < width and free[r, c] and label[r * width + c] < 0:
                    label[r * width + c] = n_labels
                    queue[tail] = r * width + c
                    tail += 1
        if tail > best_size:
            best_label, best_size = n_labels, tail
        n_labels += 1
    if best_label < 0:
        return np.zeros((height, width), dtype=np.bool_)
    return (label == best_label).reshape(height, width)


def _maze_layout(
    rng: np.random.Generator, height: int, width: int, openings: float
) -> tuple[np.ndarray, np.ndarray]:
    node_rows, node_cols = (height + 1) // 2, (width + 1) // 2
    n_horizontal = node_rows * (node_cols - 1)
    n_edges = n_horizontal + (node_rows - 1) * node_cols
    passage = _spanning_tree(node_rows, node_cols, rng.permutation(n_edges))
    walls = np.flatnonzero(~passage)
    n_openings = math.floor(openings * walls.size + 0.5)
    passage[rng.choice(walls, size=n_openings, replace=False)] = True
    obstacle = np.ones((height, width), dtype=np.bool_)
    last_row, last_col = 2 * node_rows - 1, 2 * node_cols - 1  # one past the last node
    obstacle[0:last_row:2, 0:last_col:2] = False
    obstacle[0:last_row:2, 1 : last_col - 1 : 2] = ~passage[:n_horizontal].reshape(
        node_rows, node_cols - 1
    )
    obstacle[1 : last_row - 1 : 2, 0:last_col:2] = ~passage[n_horizontal:].reshape(
        node_rows - 1, node_cols
    )
    return obstacle, ~obstacle


def _bands(length: int, room: int) -> list[tuple[int, int]]:
    """``(start, stop)`` of each room along a side of ``length`` cells, walls between them."""
    n_bands = max(1, (length + 1) // (room + 1))
    larger, extra = divmod(length - (n_bands - 1), n_bands)
    bands, start = [], 0
    for band in range(n_bands):
        size = larger + (band < extra)
        bands.append((start, start + size))
        start += size + 1
    return bands


def _rooms_layout(
    rng: np.random.Generator, height: int, width: int, room: int
) -> tuple[np.ndarray, np.ndarray]:
    row_bands, col_bands = _bands(height, room), _bands(width, room)
    wall = np.zeros((height, width), dtype=np.bool_)
    for _, stop in row_bands[:-1]:
        wall[stop, :] = True
    for _, stop in col_bands[:-1]:
        wall[:, stop] = True
    obstacle = wall.copy()
    # One door in every wall between two rooms: first the walls below rooms, then those to
    # their right, each in reading order.
    col_lows = np.array([start for start, _ in col_bands])
    col_highs = np.array([stop for _, stop in col_bands])
    for _, stop in row_bands[:-1]:
        obstacle[stop, rng.integers(col_lows, col_highs)] = False
    row_lows = np.array([start for start, _ in row_bands])
    row_highs = np.array([stop for _, stop in row_bands])
    for _, stop in col_bands[:-1]:
        obstacle[rng.integers(row_lows, row_highs), stop] = False
    return obstacle, ~wall


def _random_layout(
    rng: np.random.Generator, height: int, width: int, density: float
) -> tuple[np.ndarray, np.ndarray]:
    obstacle = rng.random((height, width)) < density
    return obstacle, _largest_region(~obstacle)


def _open_layout(
    rng: np.random.Generator, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    obstacle = np.zeros((height, width), dtype=np.bool_)
    return obstacle, ~obstacle


# kind -> layout(rng, height, width, **options) -> (obstacle, cells that may hold the goal).
_LAYOUTS = {
    "maze": _maze_layout,
    "rooms": _rooms_layout,
    "random": _random_layout,
    "open": _open_layout,
}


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
    free cells connected to the goal, so every robot can reach it, and the robots are numbered
    in reading order of their starts. Draws that leave too few connected cells are repeated; if
    a hundred draws fail, the grid is left without obstacles. The same ``seed`` gives the same
    map (numpy ``SeedSequence``); ``seed=None`` draws fresh entropy. Unlike the ``random`` kind
    of :func:`generate_map`, the goal and the starts land anywhere and the map has no
    reproducible name.

    Examples
    --------
    >>> generate_random_map(4, 5, 2, seed=7) == generate_random_map(4, 5, 2, seed=7)
    True
    """
    for what, value in (("height", height), ("width", width), ("n_robots", n_robots)):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"{what} must be an integer, got {value!r}")
    if height < 1 or width < 1:
        raise ValueError(f"height and width must be >= 1, got {height} x {width}")
    if max(height, width) > MAX_GENERATED_SIDE:
        raise ValueError(
            f"height and width must be at most {MAX_GENERATED_SIDE}, got {height} x {width}"
        )
    if n_robots < 1:
        raise ValueError(f"n_robots must be >= 1, got {n_robots}")
    if n_robots + 1 > height * width:
        raise ValueError(
            f"a {height} x {width} grid has {height * width} cells, too few for {n_robots} "
            f"robots and a goal (make the grid larger)"
        )
    if (
        isinstance(obstacle_density, (bool, np.bool_))
        or not isinstance(obstacle_density, (int, float, np.number))
        or not 0.0 <= obstacle_density < 1.0
    ):
        raise ValueError(f"obstacle_density must be in [0, 1), got {obstacle_density!r}")
    if seed is not None and (
        isinstance(seed, (bool, np.bool_))
        or not isinstance(seed, (int, np.integer))
        or not 0 <= seed <= MAX_GENERATED_SEED
    ):
        raise ValueError(f"seed must be None or an integer in [0, 2^62], got {seed!r}")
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
            starts = np.sort(rng.choice(candidates, size=n_robots, replace=False))
            break
    name = f"random_{height}x{width}_{n_robots}robots_seed{seed}"
    return GridMap(name=name, obstacle=obstacle, goal=goal, starts=starts.astype(np.int64))
