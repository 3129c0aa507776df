"""What ``ose-marl table1`` loads (issue 18 item 6): the command imports what it uses.

Each import below costs CPU seconds that the kernel does not: ``scipy.stats`` (about 0.8 s,
it parses its docstrings) only once the summary computes its intervals (its bootstrap and
Wilson interval), matplotlib (about 0.5 s) only for the figures, rerun only with ``--record``.
Each check runs in a fresh interpreter, as the command does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

#: Modules the fast-engine table1 path must not load before its figures (or at all).
HEAVY = ("scipy.stats", "matplotlib", "rerun")


def loaded_modules(script: str) -> dict:
    """Run ``script`` in a fresh interpreter; it prints a JSON document as its last line."""
    completed = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "CI": "true"},
    )
    return json.loads(completed.stdout.splitlines()[-1])


def test_the_cli_and_the_table1_study_load_neither_scipy_stats_nor_matplotlib_nor_rerun() -> None:
    script = (
        "import json, sys\n"
        "import ose_marl.cli.main, ose_marl.studies.table1, ose_marl.running.experiments\n"
        "import ose_marl.evaluation.metrics, ose_marl.evaluation.reports, ose_marl.learning.engine\n"
        f"print(json.dumps([name for name in {HEAVY!r} if name in sys.modules]))\n"
    )
    assert loaded_modules(script) == []


@pytest.mark.slow  # a whole (small) table1 run in a fresh interpreter
def test_table1_loads_scipy_stats_for_its_intervals_and_matplotlib_for_its_figures_only(
    tmp_path,
) -> None:
    # The summary and the figures' functions are wrapped to note what is loaded when each is
    # first called; the notes after the command show that the probe works.
    out = tmp_path / "t1"
    script = f"""
import json, sys
import ose_marl.evaluation.figures as report
import ose_marl.running.experiments as experiment
seen = {{}}
def noting(when, draw):
    def wrapper(*args, **kwargs):
        seen.setdefault(when, [m for m in {HEAVY!r} if m in sys.modules])
        return draw(*args, **kwargs)
    return wrapper
experiment.summarize = noting("before the summary", experiment.summarize)
report.plot_figure6 = noting("before the figures", report.plot_figure6)
report.plot_delta = noting("before the figures", report.plot_delta)
from ose_marl.cli import main
status = main(["table1", "--runs", "2", "--episodes", "11", "--workers", "1",
               "--out", {str(out)!r}])
seen["after"] = [m for m in {HEAVY!r} if m in sys.modules]
seen["status"] = status
print(json.dumps(seen))
"""
    seen = loaded_modules(script)
    assert seen == {
        "before the summary": [],
        "before the figures": ["scipy.stats"],
        "after": ["scipy.stats", "matplotlib"],
        "status": 0,
    }
    assert Path(out, "figure6.png").stat().st_size > 0
