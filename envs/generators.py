"""Generated maps: one registry of generator kinds, their names, and the generators.

:data:`GENERATORS` is the one registry: kind -> :class:`GeneratorKind` (its layout function,
its options with their defaults and ranges, the description of its layout). Everything else
derives from it: :data:`GENERATOR_KINDS`, :data:`GENERATOR_OPTIONS`, the names
(:func:`generated_map_name`, :func:`parse_generated_name`), the flags of ``ose-marl maps
generate`` and the kinds' table of ``docs/maps.md`` (:func:`kinds_table`). A new kind is one
layout function, its entry in :data:`LAYOUTS` and its options and description in
:data:`ose_marl.envs.generator_options.KINDS`.

A generated map is named ``<kind>-<H>x<W>-r<N>-s<seed>`` followed by ``-<option><value>`` for
every option that differs from its default (``maze-21x21-r1-s0-openings0``); the name gives the
same map every time, and :func:`parse_generated_name` reads it back.

This module imports ``envs/grid.py`` and the registry's light half, ``envs/generator_options.py``
(each kind's options and description), only; ``envs/maps.py`` imports it (and re-exports its
public names), so ``load_map`` accepts a generated name wherever a built-in one is.

Examples
--------
>>> generated_map_name(**parse_generated_name("maze-21x21-r1-s0-openings0"))
'maze-21x21-r1-s0-openings0'
>>> print(generate_map("open", 3, 3, 8, seed=0).to_text(), end="")
012
3G4
567
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from ose_marl.envs.generator_options import KINDS, MAX_GENERATED_SIDE, GeneratorOption
from ose_marl.envs.grid import GridMap, goal_distances

#: The largest seed of a generated map, the bound of a run's seed too (``ose_marl.config``).
MAX_GENERATED_SEED = 2**62

#: Starts are drawn from this fraction of the goal's reachable cells farthest from it (but from
#: at least twice as many cells as there are robots).
START_POOL_FRACTION = 0.1

GENERATED_NAME_FORM = "<kind>-<H>x<W>-r<N>-s<seed>"
_GENERATED_NAME = re.compile(
    r"(?P<kind>[a-z]+)-(?P<height>\d+)x(?P<width>\d+)-r(?P<robots>\d+)-s(?P<seed>\d+)"
    r"(?P<options>(?:-[a-z]+[0-9.]+)*)"
)
_NAME_OPTION = re.compile(r"-([a-z]+)([0-9.]+)")


@dataclass(frozen=True)
class GeneratorKind:
    """One kind of generated map.

    ``layout(rng, height, width, **options) -> (obstacle, cells that may hold the goal)``, both
    ``(height, width)`` bool; the placement of the goal and the starts is the same for every
    kind (:func:`generate_map`).
    """

    layout: Callable[..., tuple[np.ndarray, np.ndarray]]
    options: tuple[GeneratorOption, ...]
    doc: str
    """The layout, in one paragraph of Markdown (the docs' table)."""

    @property
    def defaults(self) -> dict[str, float | int]:
        return {option.name: option.default for option in self.options}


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


#: kind -> layout(rng, height, width, **options) -> (obstacle, cells that may hold the goal).
LAYOUTS: dict[str, Callable[..., tuple[np.ndarray, np.ndarray]]] = {
    "maze": _maze_layout,
    "rooms": _rooms_layout,
    "random": _random_layout,
    "open": _open_layout,
}

#: The one registry of generator kinds: each kind's layout function joined to its options and
#: description (:data:`~ose_marl.envs.generator_options.KINDS`, the order of the CLI and the docs).
GENERATORS: dict[str, GeneratorKind] = {
    kind: GeneratorKind(layout=LAYOUTS[kind], options=kind_options.options, doc=kind_options.doc)
    for kind, kind_options in KINDS.items()
}

#: The kinds of generated maps, the keys of :data:`GENERATORS`.
GENERATOR_KINDS = tuple(GENERATORS)

#: Each kind's options and their defaults; a map generated with other values carries them in
#: its name (``random-40x40-r8-s1-density0.3``).
GENERATOR_OPTIONS: dict[str, dict[str, float | int]] = {
    kind: generator.defaults for kind, generator in GENERATORS.items()
}


def kinds_table() -> str:
    """The Markdown table of the kinds, their layouts and options, as ``docs/maps.md`` has it."""
    rows = ["| Kind | Layout | Option (default) |", "|---|---|---|"]
    for kind, generator in GENERATORS.items():
        options = "; ".join(
            f"`{option.name}` ({option.default}), "
            + ("" if isinstance(option.default, int) else "in ")
            + option.interval
            for option in generator.options
        )
        rows.append(f"| `{kind}` | {generator.doc} | {options or 'none'} |")
    return "\n".join(rows) + "\n"


def is_generated_name(spec: str) -> bool:
    """Whether ``spec`` has the form of a generated map's name (it may still be refused)."""
    return _GENERATED_NAME.fullmatch(spec) is not None


def generated_map_name(
    kind: str, height: int, width: int, n_robots: int, seed: int, **options: float
) -> str:
    """The canonical name of a generated map, after checking every argument.

    ``<kind>-<H>x<W>-r<N>-s<seed>``, followed by ``-<option><value>`` for every option that
    differs from its default, in the order of the kind's options (:data:`GENERATORS`).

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
    >>> generated_map_name("maze", 21, 21, 1, 0, openings=0)
    'maze-21x21-r1-s0-openings0'
    """
    if not isinstance(kind, str) or kind not in GENERATORS:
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


def parse_generated_name(name: str) -> dict[str, object]:
    """The arguments of a generated map's name, such that ``generated_map_name(**them) == name``.

    Returns ``{"kind", "height", "width", "n_robots", "seed", <option>: value ...}`` with the
    options the name carries (those that differ from their defaults).

    Raises
    ------
    ValueError
        When ``name`` is not of the form ``<kind>-<H>x<W>-r<N>-s<seed>[-<option><value>...]``,
        is refused by :func:`generated_map_name`, or is not written canonically (the message
        gives the canonical spelling).

    Examples
    --------
    >>> parse_generated_name("rooms-60x60-r8-s2-room5")
    {'kind': 'rooms', 'height': 60, 'width': 60, 'n_robots': 8, 'seed': 2, 'room': 5}
    """
    match = _GENERATED_NAME.fullmatch(name) if isinstance(name, str) else None
    if match is None:
        raise ValueError(
            f"map name {name!r} is not of the form {GENERATED_NAME_FORM}[-<option><value>...] "
            f"(e.g. maze-50x50-r16-s3)"
        )
    kind = match["kind"]
    options: dict[str, float | int] = {}
    for option, text in _NAME_OPTION.findall(match["options"]):
        default = GENERATOR_OPTIONS.get(kind, {}).get(option)
        try:
            options[option] = int(text) if isinstance(default, int) else float(text)
        except ValueError:
            raise ValueError(
                f"map name {name!r}: {option} value {text!r} is not a number"
            ) from None
    arguments: dict[str, object] = {
        "kind": kind,
        "height": int(match["height"]),
        "width": int(match["width"]),
        "n_robots": int(match["robots"]),
        "seed": int(match["seed"]),
        **options,
    }
    canonical = generated_map_name(**arguments)
    if canonical != name:
        raise ValueError(f"map name {name!r} is not written canonically (write {canonical!r})")
    return arguments


def generate_map(
    kind: str, height: int, width: int, n_robots: int, seed: int, **options: float
) -> GridMap:
    """A generated map, named :func:`generated_map_name`, in which every robot can reach the goal.

    The kinds, their layouts and their options (with defaults and ranges) are
    :data:`GENERATORS`; ``docs/maps.md`` prints them as a table (:func:`kinds_table`).

    Placement, the same for every kind: the goal is the free cell nearest the grid's centre
    (Euclidean; on a tie the first in reading order), among the cells the layout allows (the
    largest region for ``random``, the rooms' cells, not the doors, for ``rooms``). The starts
    are drawn by the seed, without replacement, from the cells farthest from the goal by
    shortest-path distance: the :data:`START_POOL_FRACTION` of the cells that can reach the
    goal, at least twice as many cells as robots, and every cell as far as the nearest of
    those. Robots are numbered in reading order of their starts.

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
    obstacle, goal_candidates = GENERATORS[kind].layout(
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
def load_generated(name: str) -> GridMap:
    """The map of a generated name; cached because experiments load one map many times."""
    return generate_map(**parse_generated_name(name))


def _option_values(kind: str, options: dict[str, float], name: str) -> dict[str, float | int]:
    """Every option of ``kind``, given or default, checked against its range."""
    generator = GENERATORS[kind]
    defaults = generator.defaults
    for option in options:
        if option not in defaults:
            known = f"options: {', '.join(defaults)}" if defaults else "it has no options"
            raise ValueError(f"map {name!r}: kind {kind!r} has no option {option!r} ({known})")
    given = {**defaults, **options}
    return {option.name: option.check(given[option.name], name) for option in generator.options}


def _format_value(value: float | int) -> str:
    """An option's value as a name writes it: shortest digits, no exponent (0.3, 7, 0.00001)."""
    if isinstance(value, int):
        return str(value)
    return np.format_float_positional(value, trim="-")
