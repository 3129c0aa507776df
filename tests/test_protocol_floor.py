"""``benchmarks/bench_protocol.py``'s fixed floor: what the imports ``ose-marl table1`` cannot
avoid leave of issue 18's budget (end to end within 1.3x the kernel's wall, 1.25x its CPU).
Hand-computed cases; the script itself runs in ``tests/test_benchmarks.py`` (slow)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture(scope="module")
def bench_protocol():
    sys.path.insert(0, str(BENCHMARKS))  # the script imports its neighbour machine.py
    try:
        spec = importlib.util.spec_from_file_location(
            "bench_protocol", BENCHMARKS / "bench_protocol.py"
        )
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.path.remove(str(BENCHMARKS))


def test_the_idle_figures_put_the_wall_target_below_the_floor(bench_protocol):
    # Kernel 4.06 s wall, 8.00 s CPU; floor 1.60 s wall, 1.77 s CPU (the lead's idle figures):
    # 0.3 x 4.06 = 1.218 s of wall budget, 1.218 - 1.60 = -0.382; 0.25 x 8 = 2 s of CPU budget,
    # 2 - 1.77 = 0.23; at best (4.06 + 1.60) / 4.06 = 1.394x wall, (8 + 1.77) / 8 = 1.221x CPU.
    assert bench_protocol.floor_lines((4.06, 8.0), (1.6, 1.77)) == [
        "floor, the imports table1 cannot avoid: 1.60 s wall, 1.77 s CPU",
        "budget outside the kernel at 1.3x / 1.25x: 1.22 s wall, 2.00 s CPU",
        "left after the floor: -0.38 s wall, 0.23 s CPU",
        "best possible with the floor: 1.39x wall, 1.22x CPU: the wall target is below the floor",
    ]


def test_a_floor_under_both_budgets_leaves_room(bench_protocol):
    # 10 s kernel: 3 s and 2.5 s of budget; a 1 s floor leaves 2 s and 1.5 s; 1.10x at best.
    lines = bench_protocol.floor_lines((10.0, 10.0), (1.0, 1.0))
    assert lines[2] == "left after the floor: 2.00 s wall, 1.50 s CPU"
    assert lines[3] == (
        "best possible with the floor: 1.10x wall, 1.10x CPU: both targets are above the floor"
    )


def test_a_floor_over_both_budgets_says_so(bench_protocol):
    lines = bench_protocol.floor_lines((1.0, 1.0), (0.5, 0.5))
    assert lines[3] == (
        "best possible with the floor: 1.50x wall, 1.50x CPU: the wall and CPU targets are "
        "below the floor"
    )
