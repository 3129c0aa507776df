"""The world's type: :class:`GridMap`, its text characters, and the distances to the goal.

This module knows nothing of map text or generators (``envs/maps.py`` parses and loads maps,
``envs/generators.py`` builds them); both import it, it imports neither. :meth:`GridMap.to_text`
writes the text format of ``envs/maps.py``: ``.`` free, ``#`` obstacle, ``G`` goal, ``0``-``9``
the starts of up to ten robots, ``@`` every start of a map with more.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass

import numba
import numpy as np

from ose_marl.envs.core import Cell

FREE_CHAR, OBSTACLE_CHAR, GOAL_CHAR = ".", "#", "G"
ROBOT_CHARS = "0123456789"
UNNUMBERED_START_CHAR = "@"
MAP_CHARS = FREE_CHAR + OBSTACLE_CHAR + GOAL_CHAR + ROBOT_CHARS + UNNUMBERED_START_CHAR


@dataclass(frozen=True, eq=False)
class GridMap:
    """A validated map: the world a robot team lives in.

    The arrays are read-only copies, so a ``GridMap`` can be shared freely. Build one with
    ``parse_map``, ``load_map`` (``envs/maps.py``) or ``generate_map`` (``envs/generators.py``);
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
    # Read-only views of C-contiguous bool arrays, whatever the caller passes: one compiled
    # signature for the maps' (read-only) arrays and the ones computed from them.
    return _goal_distances(_read_only(obstacle), _read_only(goal))


def _read_only(array) -> np.ndarray:
    view = np.ascontiguousarray(array, dtype=np.bool_).view()
    view.flags.writeable = False
    return view


@numba.njit(cache=True)
def _goal_distances(obstacle, goal):
    """:func:`goal_distances`, compiled."""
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
    return goal_distances(obstacle, goal) >= 0


def shortest_paths(world: GridMap) -> np.ndarray:
    """L_r: each robot's shortest path length from its start to a goal, ``(n_robots,)`` int64.

    Evaluation-side knowledge (docs/semantics.md#intervals): the excess-steps metric uses it, no
    learner sees it.

    Examples
    --------
    >>> from ose_marl.envs.maps import load_map
    >>> shortest_paths(load_map("paper")).tolist()
    [14, 15, 10]
    """
    return goal_distances(world.obstacle, world.goal).reshape(-1)[world.starts]
