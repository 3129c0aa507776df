"""The measuring half of the recipes (examples/evaluate.py), which needs no torch."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from ose_marl.envs.core import Action

EVALUATE = Path(__file__).resolve().parent.parent / "examples" / "evaluate.py"
spec = importlib.util.spec_from_file_location("examples_evaluate", EVALUATE)
evaluate_module = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = evaluate_module  # its dataclass looks its module up by name
spec.loader.exec_module(evaluate_module)


def always_west(observations: dict) -> dict:
    return dict.fromkeys(observations, int(Action.W))


def test_evaluate_counts_robots_at_the_goal_and_their_steps() -> None:
    # robot_1 walks west into the goal in one step; robot_0 bumps into the edge until the
    # episode is cut after 4 steps: half the robots arrive, after (4 + 1) / 2 steps on average.
    reached, mean_steps = evaluate_module.evaluate(always_west, map="0G1", max_cycles=4)
    assert (reached, mean_steps) == (0.5, 2.5)


def test_evaluate_averages_over_episodes_of_random_starts() -> None:
    # On a 1 x 3 corridor the start is cell 0 or cell 1 of "..G"; walking east takes 2 or 1.
    def east(observations: dict) -> dict:
        return dict.fromkeys(observations, int(Action.E))

    reached, mean_steps = evaluate_module.evaluate(east, episodes=20, map="0.G", random_starts=True)
    assert reached == 1.0
    assert 1.0 < mean_steps < 2.0


def test_learning_curve_writes_its_points_and_refuses_to_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "curve.csv"
    curve = evaluate_module.LearningCurve(path)
    curve.add(0, always_west, map="0G1", max_cycles=4)
    curve.add(300, always_west, map="0G1", max_cycles=4)
    assert curve.save() == path
    points = evaluate_module.read_curve(path)
    assert [(p.agent_steps, p.reached, p.mean_steps) for p in points] == [
        (0, 0.5, 2.5),
        (300, 0.5, 2.5),
    ]
    assert points[0].cpu_seconds <= points[1].cpu_seconds
    assert points[0].wall_seconds <= points[1].wall_seconds
    with pytest.raises(FileExistsError, match=r"curve.csv exists \(pass --force to overwrite"):
        evaluate_module.LearningCurve(path)
    evaluate_module.LearningCurve(path, force=True).save()
    assert evaluate_module.read_curve(path) == []
