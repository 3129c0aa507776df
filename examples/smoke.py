"""Smoke runs of the torch-based recipes: a few hundred steps through each library, as a user runs
them, each of which must write a learning curve with the expected evaluation points.

Not part of the test suite: the recipes need torch, which ``pip install '.[test]'`` does not
bring (a CPU build has to be installed first, see docs/examples.md), and a test that CI always
skips could never fail. Run it by hand after changing the env's API or a recipe::

    pip install torch==2.13.0 && pip install -e '.[sb3,tianshou,torchrl]'
    python examples/smoke.py            # all three; or name some: python examples/smoke.py sb3

It prints one line per recipe and exits with status 1 if any failed.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent
#: recipe -> (script, arguments, the agent_steps of its evaluation points).
RECIPES = {
    # PPO collects whole rollouts: 128 steps x 3 robots x 8 copies = 3072 robot-steps each.
    "sb3": ("sb3_ppo.py", ["--timesteps", "600", "--eval-every", "300"], [0, 3072]),
    "tianshou": (
        "tianshou_dqn.py",
        ["--steps", "1000", "--eval-every", "1000", "--envs", "1"],
        [0, 1000],
    ),
    # A frame is one env step of all three robots.
    "torchrl": (
        "torchrl_mappo.py",
        [
            *("--frames", "200", "--frames-per-batch", "200", "--minibatch", "100"),
            *("--epochs", "1", "--eval-every", "1"),
        ],
        [0, 600],
    ),
}


def run_recipe(name: str, folder: Path) -> str | None:
    """None when recipe ``name`` ran and wrote the expected curve; else what went wrong."""
    script, arguments, expected_steps = RECIPES[name]
    out = folder / f"{name}.csv"
    completed = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--out", str(out), *arguments],
        capture_output=True,
        text=True,
        cwd=folder,
        timeout=600,
        check=False,
    )
    if completed.returncode != 0:
        return f"exit status {completed.returncode}: {completed.stderr.strip()[-500:]}"
    if f"wrote {out}" not in completed.stdout:
        return f"did not say it wrote {out}"
    with out.open(newline="") as file:
        rows = list(csv.DictReader(file))
    steps = [int(row["agent_steps"]) for row in rows]
    if steps != expected_steps:
        return f"evaluated at agent steps {steps}, expected {expected_steps}"
    for row in rows:
        if not (0.0 <= float(row["reached"]) <= 1.0 and 1.0 <= float(row["mean_steps"]) <= 500):
            return f"implausible row {row}"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recipes", nargs="*", help=f"some of {', '.join(RECIPES)} (default: all)")
    names = parser.parse_args(argv).recipes or list(RECIPES)
    unknown = sorted(set(names) - set(RECIPES))
    if unknown:
        parser.error(f"unknown recipe {', '.join(unknown)}: choose from {', '.join(RECIPES)}")
    failed = 0
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            problem = run_recipe(name, Path(folder))
            print(f"{name}: {'ok' if problem is None else 'FAILED: ' + problem}")
            failed += problem is not None
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
