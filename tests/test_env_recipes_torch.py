"""Smoke runs of the torch-based recipes in examples/: a few hundred steps through each library.

Each recipe runs as a script, as a user would run it, through its library's real collector and
learner, and must write a learning curve. The file is skipped only when torch is not
importable (``pip install '.[test]'`` does not bring torch; see docs/examples.md); with torch
installed a missing library is a failure, not a skip.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch", reason="the recipes need torch (pip install torch==2.13.0)")

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def run_recipe(script: str, tmp_path: Path, *args: str) -> list[dict[str, str]]:
    out = tmp_path / "curve.csv"
    completed = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--out", str(out), *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
        check=False,
    )
    assert completed.returncode == 0, completed.stderr[-3000:]
    assert f"wrote {out}" in completed.stdout
    with out.open(newline="") as file:
        rows = list(csv.DictReader(file))
    for row in rows:
        assert 0.0 <= float(row["reached"]) <= 1.0
        assert 1.0 <= float(row["mean_steps"]) <= 500.0
    return rows


def test_sb3_ppo_recipe_trains_and_writes_its_curve(tmp_path: Path) -> None:
    rows = run_recipe("sb3_ppo.py", tmp_path, "--timesteps", "600", "--eval-every", "300")
    # PPO collects whole rollouts: 128 steps x 3 robots x 8 copies = 3072 robot-steps each.
    assert [int(row["agent_steps"]) for row in rows] == [0, 3072]


def test_tianshou_dqn_recipe_trains_and_writes_its_curve(tmp_path: Path) -> None:
    rows = run_recipe(
        "tianshou_dqn.py", tmp_path, "--steps", "1000", "--eval-every", "1000", "--envs", "1"
    )
    assert [int(row["agent_steps"]) for row in rows] == [0, 1000]


def test_torchrl_mappo_recipe_trains_and_writes_its_curve(tmp_path: Path) -> None:
    rows = run_recipe(
        "torchrl_mappo.py",
        tmp_path,
        *("--frames", "200", "--frames-per-batch", "200", "--minibatch", "100"),
        *("--epochs", "1", "--eval-every", "1"),
    )
    # A frame is one env step of all three robots.
    assert [int(row["agent_steps"]) for row in rows] == [0, 600]
