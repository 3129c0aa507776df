"""The light half of the generators' registry (:data:`ose_marl.envs.generators.GENERATORS`): each
kind's options, with their defaults and ranges, and the description of its layout. It imports
neither numpy nor numba, so that ``ose-marl maps --help`` (and ``ose-marl --help``) lists the
flags of ``maps generate`` at once; :mod:`ose_marl.envs.generators` joins each kind's layout
function to them.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

#: The largest side of a generated map: larger grids are refused before anything is allocated.
MAX_GENERATED_SIDE = 1000


@dataclass(frozen=True)
class GeneratorOption:
    """One option of a generator kind: its name (the name's suffix and the CLI's flag), its
    default (an ``int`` default makes an integer option), and its range."""

    name: str
    default: float | int
    low: float | int
    high: float | int
    high_included: bool
    doc: str
    """What the option does, one short phrase (the CLI's help)."""

    @property
    def interval(self) -> str:
        """The range as the docs and the messages write it: ``[0, 1)``, ``1..1000``."""
        if isinstance(self.default, int):
            return f"{self.low}..{self.high if self.high_included else self.high - 1}"
        return f"[{self.low:g}, {self.high:g}{']' if self.high_included else ')'}"

    def check(self, value: object, name: str) -> float | int:
        """``value`` as this option's type, or a ``ValueError`` naming the map ``name``."""
        wanted_int = isinstance(self.default, int)
        is_number = isinstance(value, numbers.Real)  # numpy's integers and floats too
        # An integer option refuses a float that is not a whole number, infinite or NaN too.
        whole = is_number and math.isfinite(value) and value == int(value)
        if not is_number or isinstance(value, bool) or (wanted_int and not whole):
            kind_of = "an integer" if wanted_int else "a number"
            raise ValueError(f"map {name!r}: {self.name} must be {kind_of}, got {value!r}")
        low, high = self.low, self.high
        if not (low <= value <= high if self.high_included else low <= value < high):
            interval = f"[{low}, {high}]" if self.high_included else f"[{low}, {high})"
            raise ValueError(f"map {name!r}: {self.name}={value} is outside {interval}")
        return int(value) if wanted_int else float(value)


@dataclass(frozen=True)
class KindOptions:
    """What a kind of generated map takes and lays out, without its layout function."""

    options: tuple[GeneratorOption, ...]
    doc: str
    """The layout, in one paragraph of Markdown (the docs' table)."""


#: Each kind of generated map: its options and its layout in one paragraph of Markdown (the docs'
#: table), in the order of the CLI and the docs.
KINDS: dict[str, KindOptions] = {
    "maze": KindOptions(
        options=(
            GeneratorOption(
                "openings", 0.1, 0.0, 1.0, True, "the fraction of the tree's walls opened"
            ),
        ),
        doc="A perfect maze: a random spanning tree (Kruskal's algorithm) of the lattice of "
        "cells with even row and column, passages one cell wide; then a fraction `openings` of "
        "the walls the tree left between two lattice cells (rounded half up) is opened as well, "
        "so the maze has loops where robots can pass each other. Cells with both coordinates "
        "odd are always walls; an even side ends in a row or column of walls.",
    ),
    "rooms": KindOptions(
        options=(
            GeneratorOption("room", 7, 1, MAX_GENERATED_SIDE, True, "the side of a room in cells"),
        ),
        doc="Rooms of about `room` x `room` cells separated by walls one cell thick: "
        "`(side + 1) // (room + 1)` rooms along each side (at least one), sized as evenly as "
        "the side allows; every wall between two neighbouring rooms has one door, a single cell "
        "at a random place along it.",
    ),
    "random": KindOptions(
        options=(
            GeneratorOption(
                "density", 0.2, 0.0, 1.0, False, "the probability of a cell to be an obstacle"
            ),
        ),
        doc="Every cell an obstacle with probability `density`, independently. Only the "
        "largest 4-connected region of free cells (the first in reading order on a tie) holds "
        "the goal and the starts; other regions stay free but unused.",
    ),
    "open": KindOptions(options=(), doc="No obstacles."),
}
