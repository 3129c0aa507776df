"""A smoke run of the experiment-recording benchmark, so that it keeps working."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_experiment_recording.py"


def test_experiment_recording_benchmark_smoke(tmp_path: Path):
    completed = subprocess.run(
        [sys.executable, str(SCRIPT), "--runs", "4", "--repeats", "1"],
        capture_output=True,
        text=True,
        env={**os.environ, "CI": "true", "XDG_CONFIG_HOME": str(tmp_path)},
        cwd=tmp_path,
        timeout=600,
        check=False,
    )
    assert completed.returncode == 0, completed.stderr
    out = completed.stdout
    # 14 configurations x 4 runs x 100 episodes x 3 robots
    assert "input: 14 configurations x 4 runs x 100 episodes x 3 robots (16,800 rows)" in out
    assert "record_experiment: " in out and "recording size:" in out and "machine:" in out
