"""The engine's unowned and flat views and prefetch hint; smoke runs of the kernel benchmarks."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

from ose_marl.learning.intrinsics import flat, keep_alive, prefetch, prefetch_entry, unowned

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@numba.njit
def _write_through_views(q, counts):
    """Write through unowned views of ``q`` and ``counts``; returns what the views see."""
    owners = (q, counts)
    view_q, view_counts = unowned(owners)
    view_q[1, 2] = 7.5
    view_counts[0] += 3
    seen = (view_q.shape[0], view_q.shape[1], view_q.strides[0], view_q[0, 1], view_counts[1])
    keep_alive(owners)
    return seen


def test_unowned_views_share_the_owners_data_shapes_and_strides():
    q = np.arange(6.0).reshape(2, 3)
    counts = np.array([1, 2], dtype=np.int64)
    assert _write_through_views(q, counts) == (2, 3, 24, 1.0, 2)
    assert q[1, 2] == 7.5 and q[0, 1] == 1.0
    assert counts.tolist() == [4, 2]


def test_unowned_views_of_a_strided_slice_keep_its_strides():
    base = np.arange(12.0).reshape(3, 4)
    column = base[:, 1]  # strides (32,): not contiguous
    assert _column_sum(column) == 1.0 + 5.0 + 9.0


@numba.njit
def _column_sum(column):
    owners = (column,)
    (view,) = unowned(owners)
    total = 0.0
    for k in range(view.shape[0]):
        total += view[k]
    keep_alive(owners)
    return total


def test_unowned_refuses_what_is_not_a_tuple_of_arrays():
    @numba.njit
    def bad(x):
        return unowned(x)

    with pytest.raises(numba.core.errors.TypingError):
        bad(np.zeros(3))


@numba.njit
def _through_flat_views(q):
    """Write q[1, 2, 3] and read q[0, 1, 0] through flat views of ``q[1]`` and ``q[0]``, one of
    them taken of an unowned view; returns (length of the first, value read)."""
    owners = (q,)
    (view,) = unowned(owners)
    row_major = flat(view[1])
    row_major[2 * q.shape[2] + 3] = -4.0
    seen = (row_major.shape[0], flat(q[0])[1 * q.shape[2] + 0])
    keep_alive(owners)
    return seen


def test_flat_views_index_the_table_in_c_order():
    q = np.arange(2 * 3 * 5, dtype=np.float64).reshape(2, 3, 5)
    # q[0, 1, 0] = 5 (row-major: 0 * 15 + 1 * 5 + 0); flat index of q[1, 2, 3] = 2 * 5 + 3 = 13.
    assert _through_flat_views(q) == (15, 5.0)
    assert q[1, 2, 3] == -4.0
    assert np.count_nonzero(q == -4.0) == 1


def test_flat_refuses_an_array_that_is_not_c_contiguous():
    @numba.njit
    def bad(x):
        return flat(x[:, 1])

    with pytest.raises(numba.core.errors.TypingError):
        bad(np.zeros((3, 4)))


@numba.njit
def _prefetched_read(q, row):
    prefetch(q, row)
    return q[row, 0] + q[row, q.shape[1] - 1]


def test_prefetch_hints_both_ends_of_the_row_and_changes_nothing():
    q = np.arange(12.0).reshape(3, 4)
    assert _prefetched_read(q, 2) == 8.0 + 11.0
    assert q.tolist() == np.arange(12.0).reshape(3, 4).tolist()
    # The compiled code asks for two addresses, the row's first element and its last: a read
    # (0) kept in every cache level (3) of data (1). Read from LLVM's IR, so on any processor.
    code = "\n".join(_prefetched_read.inspect_llvm().values())
    hints = [line for line in code.splitlines() if "call void @llvm.prefetch" in line]
    assert len(hints) == 2
    assert all(line.rstrip().endswith("i32 0, i32 3, i32 1)") for line in hints)
    assert len({line.split("(")[1].split(",")[0] for line in hints}) == 2  # two addresses


def test_prefetch_refuses_what_is_not_a_row_of_a_c_contiguous_table():
    @numba.njit
    def column(x):
        prefetch(x[:, 1:], 0)

    @numba.njit
    def vector(x):
        prefetch(x[0], 0)

    for bad in (column, vector):
        with pytest.raises(numba.core.errors.TypingError):
            bad(np.zeros((3, 4)))


@numba.njit
def _prefetched_write(values, index):
    prefetch_entry(values, index)
    values[index] += 1


def test_prefetch_entry_hints_one_address_for_a_write_and_changes_nothing():
    values = np.arange(6)
    _prefetched_write(values, 4)
    assert values.tolist() == [0, 1, 2, 3, 5, 5]  # only the write of the function itself
    # One address, for a write (1), kept in every cache level (3), of data (1).
    code = "\n".join(_prefetched_write.inspect_llvm().values())
    hints = [line for line in code.splitlines() if "call void @llvm.prefetch" in line]
    assert len(hints) == 1
    assert hints[0].rstrip().endswith("i32 1, i32 3, i32 1)")


def test_prefetch_entry_refuses_what_is_not_an_entry_of_a_c_contiguous_vector():
    @numba.njit
    def table(x):
        prefetch_entry(x, 0)

    @numba.njit
    def strided(x):
        prefetch_entry(x[::2], 0)

    for bad, argument in ((table, np.zeros((3, 4))), (strided, np.zeros(6))):
        with pytest.raises(numba.core.errors.TypingError):
            bad(argument)


def smoke_run(script: str, tmp_path: Path) -> str:
    """The output of ``benchmarks/<script> --smoke`` in a fresh process (which must succeed)."""
    env = {**os.environ, "CI": "true", "XDG_CONFIG_HOME": str(tmp_path)}
    completed = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), "--smoke"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=900,
        check=False,
    )
    assert completed.returncode == 0, completed.stderr
    return completed.stdout


@pytest.mark.slow
def test_floor_benchmark_smoke_prints_every_row(tmp_path):
    out = smoke_run("bench_floor.py", tmp_path)
    assert "machine:" in out
    rows = {}
    for line in out.splitlines():
        # A row: its name in the first 34 columns, then the rate and its ratio to the floor.
        figures = line[34:].split()
        if len(figures) == 2 and all(f.replace(".", "", 1).isdigit() for f in figures):
            rows[line[:34].strip()] = (float(figures[0]), float(figures[1]))
    expected = {
        "floor, lambda = 0",
        "floor, lambda = 0.5",
        "floor + rule",
        "floor + streams",
        "floor + tally",
        "floor + ose",
        "floor + every part (OSE-Q)",
        "engine Q(lambda)",
        "engine SARSA(lambda)",
        "engine OSE-Q(lambda) p=5",
        "engine OSE-SARSA(lambda) p=5",
        "engine DeadEnd-Q(lambda)",
        "engine Q(lambda), large world",
        "engine SARSA(lambda), large world",
        "engine PathBound-Q(lambda)",
        "engine PathBound-Q, large world",
    }
    assert expected <= set(rows), out
    assert rows["floor, lambda = 0.5"][1] == 1.0  # the reference row of the ratios
    assert all(rate > 0 for rate, _ in rows.values())
    assert "Q(lambda): large world / paper map = " in out
    # Path-bound elimination's rate over Q(lambda)'s, the quotient of the two rows' rates.
    for world, row, q_row in (
        ("paper map", "engine PathBound-Q(lambda)", "engine Q(lambda)"),
        ("large world", "engine PathBound-Q, large world", "engine Q(lambda), large world"),
    ):
        line = next(
            x for x in out.splitlines() if x.startswith(f"PathBound-Q / Q(lambda), {world}")
        )
        ratio = float(line.split("= ")[1].split()[0])
        # Within the rounding of the printed rates (2 decimals) and of the ratio itself.
        rate, q_rate = rows[row][0], rows[q_row][0]
        low, high = (rate - 0.005) / (q_rate + 0.005), (rate + 0.005) / max(q_rate - 0.005, 1e-9)
        assert low - 0.005 <= ratio <= high + 0.005, line


@pytest.mark.slow
def test_path_bound_benchmark_smoke_prints_both_worlds_ratios(tmp_path):
    # The script exits non-zero unless the bookkeeping-alone rule walked exactly as Q(lambda).
    out = smoke_run("bench_path_bound.py", tmp_path)
    assert "machine:" in out
    lines = {line.split(":")[0]: line for line in out.splitlines()}
    for world, target in (("paper", "0.85"), ("large", "0.7")):
        line = lines[world]
        assert f"(target >= {target})" in line, out
        rule = float(line.split("path-bound / Q(lambda) ")[1].split()[0])
        bookkeeping = float(line.split("bookkeeping alone / Q(lambda) ")[1].split()[0])
        assert 0.0 < rule < 10.0 and 0.0 < bookkeeping < 10.0, line


@pytest.mark.slow
def test_kernel_ab_benchmark_smoke_times_both_versions_in_one_process(tmp_path):
    # The base version is HEAD extracted with git archive and renamed ose_marl_base; both
    # engines give every row a rate, and the ratio column is their quotient's median.
    out = smoke_run("bench_kernel_ab.py", tmp_path)
    assert "machine:" in out and "HEAD (base) against the working tree (new)" in out
    rows = {}
    for line in out.splitlines():
        name, _, figures = line.partition("  ")
        parts = figures.split()
        if len(parts) >= 3 and parts[0].replace(".", "", 1).isdigit():
            rows[name.strip()] = [float(p.strip("[],")) for p in parts]
    assert set(rows) == {"Q", "OSE-SARSA", "PathBound-Q"}, out
    for base, new, ratio, low, high in rows.values():
        assert base > 0 and new > 0
        # One pair: the median, the low and the high are the one ratio, new / base (rounded).
        assert low == ratio == high
        # The rates are printed to 2 decimals, the ratio to 3: the rounding of both bounds it.
        assert abs(ratio - new / base) <= 0.0005 + 0.005 * (1 + new / base) / base
