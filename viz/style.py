"""How recordings look: mask classes, colormaps and their ranges, colour scales, cell labels.

Colours come from ``envs.palette`` (the env's frames and the dashboard draw the same world); the
classes only the dashboard has (an eliminated cell, an eliminated obstacle, a cell another rule
eliminated) are defined here, each rule's class, colour and legend from the rules' registry.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from ose_marl.elimination_rules import BY_NAME, RULES, rules_of
from ose_marl.envs.core import Cell
from ose_marl.envs.palette import FREE_COLOUR, GOAL_COLOUR, OBSTACLE_COLOUR
from ose_marl.viz.blueprint import LARGE_MAP_CELLS, SCALE_GAP, SCALE_LABELS, SCALE_WIDTH, scale_unit

# Classes of the per-robot eliminated mask (docs/semantics.md#learner-knowledge: an "eliminated"
# obstacle changes nothing but must be told apart from an eliminated free cell). 0..2 are the map's
# own classes; each elimination rule's class, colour and legend come from the registry
# (ose_marl.elimination_rules).
ELIMINATED = BY_NAME["ose"].mask_class
ELIMINATED_OBSTACLE = 4
ELIMINATED_COLOUR = BY_NAME["ose"].colour
ELIMINATED_OBSTACLE_COLOUR = (120, 30, 110)
#: A cell eliminated by dead-end filling (docs/semantics.md#dead-end-filling), in runs whose rule
#: fills dead ends. It has no obstacle twin: the rule fills only cells the robot has stood on, and
#: no robot stands on an obstacle (an obstacle in E is always OSE's: class 4).
FILLED = BY_NAME["dead_end"].mask_class
FILLED_COLOUR = BY_NAME["dead_end"].colour
#: The rules other than OSE, each with a class of its own for the free cells it eliminated (an
#: obstacle in E is class 4 whatever the reason: it is an obstacle first).
OWN_CLASS_RULES = tuple(rule for rule in RULES if rule.name != "ose")
#: Every class of an eliminated state (what the readers and ``inspect`` count as eliminated).
ELIMINATED_CLASSES = (
    ELIMINATED,
    ELIMINATED_OBSTACLE,
    *(rule.mask_class for rule in OWN_CLASS_RULES),
)

MAP_CLASSES = (
    (Cell.FREE, "free", FREE_COLOUR),
    (Cell.OBSTACLE, "obstacle", OBSTACLE_COLOUR),
    (Cell.GOAL, "goal", GOAL_COLOUR),
)
MASK_CLASSES = (
    *MAP_CLASSES,
    (ELIMINATED, BY_NAME["ose"].legend, ELIMINATED_COLOUR),
    (ELIMINATED_OBSTACLE, "eliminated-but-obstacle", ELIMINATED_OBSTACLE_COLOUR),
)
#: The classes of a run whose rule fills dead ends: OSE's classes (unchanged ids) and the fill's.
FILL_MASK_CLASSES = (*MASK_CLASSES, (FILLED, BY_NAME["dead_end"].legend, FILLED_COLOUR))


def mask_classes(rule: str) -> tuple[tuple[int, str, tuple[int, int, int]], ...]:
    """The mask classes of a run of ``rule`` (``EliminationConfig.rule``): OSE's alone for
    ``ose``, and for any other rule OSE's (their ids unchanged) followed by the class of each
    rule of ``rule`` other than OSE."""
    if rule == "ose":
        return MASK_CLASSES
    own = [r for r in rules_of(rule) if r.name != "ose"]
    return (*MASK_CLASSES, *((r.mask_class, r.legend, r.colour) for r in own))


#: The map drawn over a heatmap: free cells transparent, obstacles and the goal opaque.
OVERLAY_CLASSES = (
    (Cell.FREE, "free", (*FREE_COLOUR, 0)),
    (Cell.OBSTACLE, "obstacle", OBSTACLE_COLOUR),
    (Cell.GOAL, "goal", GOAL_COLOUR),
)

VALUE_COLORMAP = rr.components.Colormap.Viridis
# Plasma starts at deep blue, not black: a counter of 0 stands out from the view's black
# background, and the labels give every non-zero counter's value.
INSIGNIFICANCE_COLORMAP = rr.components.Colormap.Plasma
FREQUENCY_COLORMAP = rr.components.Colormap.Inferno
#: How many robots eliminated a cell, over [0, N]: black (none) to yellow (all), as the
#: experiment's frequencies.
ELIMINATED_BY_COLORMAP = rr.components.Colormap.Inferno
#: The neutral colour of curves shared by all robots (threshold, epsilon).
SHARED_SERIES_COLOUR = OBSTACLE_COLOUR
#: The three series of an aggregate curve (``paths.SPREAD_SERIES``): the mean strong, the min and
#: max lighter, so the mean reads as the curve and the others as its band.
SPREAD_COLOURS = ((31, 119, 180), (158, 202, 225), (158, 202, 225))
#: Radii of a robot's position and of its path: in cells, and (negative: in screen points, as rerun
#: reads a negative radius) on a large map, where a fraction of a cell is under a pixel.
ROBOT_RADIUS, PATH_RADIUS = 0.3, 0.08
LARGE_MAP_ROBOT_RADIUS, LARGE_MAP_PATH_RADIUS = -3.0, -1.0
#: The best walk's 2D draw order: above every image (rerun draws depth images at -20, the masks and
#: the map at 0, the map over the aggregates at 1), under the episode's path (lines: 20) and the
#: robots (points: 30). Below 0 the mask and the map would hide it.
BEST_WALK_DRAW_ORDER = 10.0
#: The obstacles over the count of robots that eliminated a cell: lighter than the map's, so they
#: stand out from Inferno's black (no robot).
ELIMINATED_BY_OBSTACLE_COLOUR = (128, 128, 128)
ELIMINATED_BY_OVERLAY_CLASSES = (
    (Cell.FREE, "free", (*FREE_COLOUR, 0)),
    (Cell.OBSTACLE, "obstacle", ELIMINATED_BY_OBSTACLE_COLOUR),
    (Cell.GOAL, "goal", GOAL_COLOUR),
)
#: How far above a cell's centre its label's point sits (the label hangs below its point).
LABEL_LIFT = 0.4
#: Rows of a colour scale's ramp.
SCALE_STEPS = 64


def value_range(config: dict[str, Any]) -> tuple[float, float]:
    """A fixed colour range for V(s) that holds for the whole run.

    Low end: the discounted value of moving for ``max_cycles`` steps without reaching the goal,
    ``r_move * (1 - gamma^T) / (1 - gamma)`` (-20 for the paper's parameters); only states a robot
    keeps bumping from go lower, and they are clamped. High end: ``r_goal`` (the best one step can
    give). Unvisited states stay at V = 0, inside the range.
    """
    r_move, r_goal, _ = config["rewards"]
    gamma = config["learner"]["gamma"]
    horizon = config["max_cycles"]
    discounted = horizon if gamma == 1 else (1 - gamma**horizon) / (1 - gamma)
    return min(0.0, r_move * discounted), max(0.0, r_goal)


def radii(shape: tuple[int, int]) -> tuple[float, float]:
    """The radii of a robot's position and of its path on an ``(H, W)`` map."""
    if shape[0] * shape[1] > LARGE_MAP_CELLS:
        return LARGE_MAP_ROBOT_RADIUS, LARGE_MAP_PATH_RADIUS
    return ROBOT_RADIUS, PATH_RADIUS


def mask_image(
    grid: np.ndarray, eliminated: np.ndarray, reasons: np.ndarray | None = None
) -> np.ndarray:
    """``(H, W)`` uint8 mask classes from the map ``grid`` and a flat ``(H*W,)`` eliminated mask.

    With ``reasons`` (the learner's flat ``eliminated_by``, given for runs whose rule is not OSE
    alone), a free cell eliminated by a rule other than OSE has that rule's class (:data:`FILLED`
    for dead-end filling); without it every eliminated free cell is :data:`ELIMINATED`, as in
    OSE's runs.
    """
    classes = grid.astype(np.uint8)
    gone = np.asarray(eliminated, dtype=bool).reshape(grid.shape)
    classes[gone & (grid == Cell.OBSTACLE)] = ELIMINATED_OBSTACLE
    classes[gone & (grid != Cell.OBSTACLE)] = ELIMINATED
    if reasons is not None:
        codes = np.asarray(reasons).reshape(grid.shape)
        for rule in OWN_CLASS_RULES:
            classes[gone & (codes == rule.code) & (grid != Cell.OBSTACLE)] = rule.mask_class
    return classes


def cell_centres(cells: np.ndarray, width: int) -> np.ndarray:
    """``(n, 2)`` float32 ``(x, y)`` centres of flat cell indices, in the map's pixel space."""
    rows, cols = np.divmod(np.asarray(cells, dtype=np.int64), width)
    return np.stack([cols + 0.5, rows + 0.5], axis=1).astype(np.float32)


def path_offset(index: int, n_robots: int) -> float:
    """How far robot ``index``'s path is shifted (in cells, along x and y) off the cell centres,
    so that robots walking the same cells draw side by side, not on top of each other."""
    spread = min(0.2, 0.6 / max(n_robots, 1))
    return (index - (n_robots - 1) / 2) * spread


def scale_ticks(low: float, high: float) -> list[float]:
    """The values a colour scale labels: its ends, and 0 when it lies strictly inside."""
    ticks = [high, low]
    if low < 0 < high:
        ticks.insert(1, 0.0)
    return ticks


def colour_scale(
    low: float,
    high: float,
    colormap: rr.components.Colormap,
    shape: tuple[int, int],
    top: float = 0.0,
) -> dict[str, Any]:
    """The archetypes of a colour scale beside an ``(H, W)`` map whose top edge is at ``top``,
    by sub-entity (log them static).

    ``ramp``: a column of ``SCALE_STEPS`` values from ``high`` (top) to ``low`` stretched to the
    map's height just right of it; ``ticks``: the values of :func:`scale_ticks` as labels.
    """
    height, width = shape
    unit = scale_unit(shape)
    ramp = np.linspace(high, low, SCALE_STEPS, dtype=np.float32).reshape(SCALE_STEPS, 1)
    span = (high - low) or 1.0
    ticks = scale_ticks(low, high)
    lift = LABEL_LIFT * unit
    # A label hangs below its point: lift the points, and keep the end labels inside the view.
    heights = [min(max((high - t) / span * height - lift, 0.05), height - 3 * lift) for t in ticks]
    x = width + (SCALE_GAP + SCALE_WIDTH + SCALE_LABELS / 2) * unit
    return {
        "ramp": [
            rr.Transform3D(
                translation=[width + SCALE_GAP * unit, top, 0.0],
                scale=[SCALE_WIDTH * unit, height / SCALE_STEPS, 1.0],
            ),
            rr.DepthImage(ramp, colormap=colormap, depth_range=[low, high], meter=1.0),
        ],
        "ticks": [
            rr.Points2D(
                [[x, top + y] for y in heights],
                radii=0.01,
                labels=[f"{t:.3g}" for t in ticks],
                show_labels=True,
            )
        ],
    }


def cell_labels(image: np.ndarray, top: float) -> rr.Points2D:
    """The value of every cell strictly between 0 and ``top`` as a text label inside the cell.

    Those are the values a colormap shows badly (low ones look like 0); a cell at ``top`` has the
    scale's brightest colour.
    """
    values = image.ravel()
    cells = np.flatnonzero((values > 0) & (values < top))
    # The viewer draws a label below its point: lift the point so the label sits in the cell.
    centres = cell_centres(cells, image.shape[1]) - np.array([0.0, LABEL_LIFT], dtype=np.float32)
    values = values[cells]
    return rr.Points2D(
        centres,
        radii=0.01,
        labels=[f"{value:.3g}" for value in values],
        show_labels=True,
    )
