"""Colours of the world, one definition for every picture of it.

The env's ``rgb_array`` frames and the rerun dashboard draw the same cells and the same robots
with these colours, so two pictures of one run agree. Robot colours are the Okabe-Ito palette
(distinguishable with the common colour-vision deficiencies), cycled beyond its length.
"""

from __future__ import annotations

RGB = tuple[int, int, int]

FREE_COLOUR: RGB = (235, 235, 235)
OBSTACLE_COLOUR: RGB = (60, 60, 60)
GOAL_COLOUR: RGB = (40, 170, 70)

#: Okabe-Ito, without its black (the obstacles' near-black would hide it), then two greys.
ROBOT_COLOURS: tuple[RGB, ...] = (
    (230, 159, 0),
    (86, 180, 233),
    (204, 121, 167),
    (0, 114, 178),
    (213, 94, 0),
    (240, 228, 66),
    (0, 158, 115),
    (117, 112, 179),
    (153, 153, 153),
    (102, 51, 0),
)


def robot_colour(index: int) -> RGB:
    """robot_``index``'s colour (the palette repeats after ten robots)."""
    return ROBOT_COLOURS[index % len(ROBOT_COLOURS)]
