"""The collision rule as it was before issue 10 (O(n_robots^2) per step), kept as the reference.

``ose_marl.envs.core.resolve_moves_into`` must give exactly the same outcome on every world:
``tests/test_collision.py`` checks it with hypothesis and ``benchmarks/bench_collision.py``
times the two side by side. The body below is the former ``resolve_moves_into``, unchanged.
"""

from __future__ import annotations

import numba
import numpy as np

from ose_marl.envs.core import ACTION_DELTAS, STAY


@numba.njit(cache=True, inline="always")
def reference_resolve_moves_into(
    cells, actions, live, obstacle, goal, new_cells, bumped, reached, target, flags
):
    """The former rule, with the arguments of ``ose_marl.envs.core.resolve_moves_into`` but no claim.

    ``new_cells, bumped, reached, target``: (n_robots,) outputs and scratch; ``flags``:
    (2, n_robots) bool scratch.
    """
    height, width = obstacle.shape
    n = cells.shape[0]
    moving = flags[0]
    blocked = flags[1]
    for i in range(n):
        new_cells[i] = cells[i]
        target[i] = cells[i]
        bumped[i] = False
        reached[i] = False
        moving[i] = False
        blocked[i] = False

    # Rule 1: off the grid or into an obstacle is blocked.
    for i in range(n):
        if not live[i] or actions[i] == STAY:
            continue
        row = cells[i] // width + ACTION_DELTAS[actions[i], 0]
        col = cells[i] % width + ACTION_DELTAS[actions[i], 1]
        if row < 0 or row >= height or col < 0 or col >= width or obstacle[row, col]:
            bumped[i] = True
        else:
            target[i] = row * width + col
            moving[i] = True

    # Rules 2 and 3: several robots proposing one cell, and swaps, are all blocked.
    for i in range(n):
        if not moving[i]:
            continue
        for j in range(n):
            if j == i or not moving[j]:
                continue
            if target[j] == target[i] or (target[i] == cells[j] and target[j] == cells[i]):
                blocked[i] = True
                break
    for i in range(n):
        if blocked[i]:
            moving[i] = False
            bumped[i] = True

    # Rule 4: a target held by a robot that ends the step in place is blocked; repeat.
    changed = True
    while changed:
        changed = False
        for i in range(n):
            if not moving[i]:
                continue
            for j in range(n):
                if j != i and live[j] and not moving[j] and cells[j] == target[i]:
                    moving[i] = False
                    bumped[i] = True
                    changed = True
                    break

    # Rule 5: movers arrive; a robot on a goal cell has reached it.
    for i in range(n):
        if moving[i]:
            new_cells[i] = target[i]
            if goal[target[i] // width, target[i] % width]:
                reached[i] = True


@numba.njit(cache=True)
def reference_resolve_moves(cells, actions, live, obstacle, goal):
    """The former rule's outcome ``(new_cells, bumped, reached)``, allocating its arrays."""
    n = cells.shape[0]
    new_cells = np.empty(n, dtype=np.int64)
    bumped = np.empty(n, dtype=np.bool_)
    reached = np.empty(n, dtype=np.bool_)
    reference_resolve_moves_into(
        cells,
        actions,
        live,
        obstacle,
        goal,
        new_cells,
        bumped,
        reached,
        np.empty(n, dtype=np.int64),
        np.empty((2, n), dtype=np.bool_),
    )
    return new_cells, bumped, reached
