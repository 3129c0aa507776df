"""Smoke runs of the benchmark scripts, so that they keep working (their figures are in the docs)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ose_marl.envs.maps import GENERATOR_KINDS

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"

#: Every test runs a benchmark script in its own Python process (imports, numba's cache).
pytestmark = pytest.mark.slow


def run_script(name: str, *args: str, tmp_path: Path) -> str:
    env = {**os.environ, "CI": "true", "XDG_CONFIG_HOME": str(tmp_path)}
    completed = subprocess.run(
        [sys.executable, str(BENCHMARKS / name), *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=600,
        check=False,
    )
    assert completed.returncode == 0, completed.stderr
    return completed.stdout


def test_env_benchmark_prints_steps_per_second(tmp_path):
    out = run_script("bench_env.py", "--steps", "2000", "--repeats", "1", tmp_path=tmp_path)
    assert "parallel steps/s" in out and "machine:" in out


@pytest.mark.slow
def test_engine_benchmark_smoke(tmp_path):
    out = run_script("bench_engine.py", "--smoke", tmp_path=tmp_path)
    assert "(a) PettingZoo loop" in out and "the PettingZoo loop)" in out
    assert "(c) Table 1 protocol, 14 configurations x 4 runs" in out
    assert "peak memory" in out


def test_recording_benchmark_smoke(tmp_path):
    out = run_script("bench_recording.py", "--repeats", "1", tmp_path=tmp_path)
    assert "recording size:" in out and "MB" in out


def test_calibration_sweep_smoke(tmp_path):
    out = run_script("sweep_calibration.py", "--smoke", "--runs", "3", tmp_path=tmp_path)
    assert "| exponential 0.90 | 4 | 4.00 | 0.00 |" in out
    assert "Chosen (" in out


def test_failure_analysis_smoke(tmp_path):
    out = run_script("failure_analysis.py", "--runs", "3", tmp_path=tmp_path)
    assert out.count("failing robots") == 6 and "of 9 robot-runs" in out


def test_statistics_benchmark_smoke(tmp_path):
    out = run_script("bench_statistics.py", "--runs", "5", "--repeats", "1", tmp_path=tmp_path)
    assert "the statistics add" in out and "machine:" in out


@pytest.mark.slow
def test_scaling_benchmark_smoke(tmp_path):
    out = run_script("bench_scaling.py", "--smoke", "--repeats", "1", tmp_path=tmp_path)
    assert out.count("(target >= 0.5)") == 2  # both algorithms
    assert "    10 | " in out and "10 x 10: cutoff 0 " in out


@pytest.mark.slow
def test_protocol_benchmark_smoke(tmp_path):
    out = run_script("bench_protocol.py", "--smoke", tmp_path=tmp_path)
    assert "14 configurations x 4 runs" in out and "end to end / kernel: " in out
    # The fixed floor beside the ratio (its arithmetic: tests/test_protocol_floor.py).
    assert "floor: a fresh interpreter importing numpy, polars, numba, scipy.stats" in out
    assert out.count(" | floor ") == 1 and "left after the floor: " in out
    assert "best possible with the floor: " in out


@pytest.mark.slow
def test_pruning_check_smoke(tmp_path):
    out = run_script("pruning_check.py", "--runs", "3", tmp_path=tmp_path)
    assert out.count("| OSE-") == 12 and "pruned figures lie outside" in out


@pytest.mark.slow  # compiles the three variants afresh
def test_collision_benchmark_runs_and_names_the_machine(tmp_path):
    out = run_script("bench_collision.py", "--smoke", tmp_path=tmp_path)
    assert "machine:" in out
    assert out.count("| 10 x 10 |") == 4  # one row per robot count


def test_the_map_benchmark_runs_and_names_the_machine(tmp_path):
    out = run_script("bench_maps.py", "--smoke", tmp_path=tmp_path)
    assert "machine:" in out
    assert [line.split(" | ")[0] for line in out.splitlines()[-4:]] == [
        f"| {kind}-50x50-r64-s0" for kind in GENERATOR_KINDS
    ]


def test_experiment_recording_benchmark_smoke(tmp_path):
    out = run_script(
        "bench_experiment_recording.py", "--runs", "4", "--repeats", "1", tmp_path=tmp_path
    )
    # 14 configurations x 4 runs x 100 episodes x 3 robots
    assert "input: 14 configurations x 4 runs x 100 episodes x 3 robots (16,800 rows)" in out
    assert "record_experiment: " in out and "recording size:" in out and "machine:" in out


def test_startup_benchmark_smoke(tmp_path):
    out = run_script("bench_startup.py", "--smoke", tmp_path=tmp_path)
    assert "machine:" in out and "(a) python -c pass:" in out
    assert "(b) ose-marl --help:" in out and "(c) ose-marl --version:" in out
    assert "(d) ose-marl <command> --help:" in out and "deadends --help:" in out
    assert out.count("(target < 0.3 s and 60 MB:") == 3
    assert "ose-marl 0.1.0" in out
    assert "cold cache:" in out and "warm cache:" in out and "peak memory" in out
    assert "cold / warm: " in out and "(target <= 4x: " in out
    assert "cold stderr: ose-marl: compiling the engine's kernels (first run only" in out
    assert "warm stderr: 0 notice(s)" in out


def test_path_bound_dashboard_script_records_and_inspects_without_a_browser(tmp_path):
    args = ("--no-browser", "--map", "paper", "--episodes", "8", "--runs", "2")
    out = run_script("dashboard_path_bound.py", *args, tmp_path=tmp_path)
    assert "experiment of 2 x 2 runs" in out
    # the run's inspect counts the bound's cells, the experiment's names the reason
    assert "by the path bound); bounded (" in out
    assert "PathBound-Q(lambda): 2 runs, 0 failed" in out and " cut by the path bound" in out
    assert not list(tmp_path.glob("*.png"))  # no browser, no picture
