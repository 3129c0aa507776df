"""Pictures of dead-end filling in the dashboard: a run on a maze and an experiment's fill heatmaps.

    python benchmarks/dashboard_deadends.py [--docs] [--no-browser] [--only run|experiment]

Records ``ose-marl train --map maze-15x15-r1-s0 --rule dead_end --episodes 50`` and an experiment
on the same maze (Q(lambda) and DeadEnd-Q(lambda), 20 runs of 50 episodes each, recorded as
``ose-marl experiment --record`` records it: it opens on DeadEnd-Q(lambda)'s heatmaps), prints
what ``inspect`` says of both, then serves each with ``view --web`` and opens it in headless
Chromium (Debian's ``/usr/bin/chromium``, the machinery of ``tests/test_viz_browser.py``),
paused on the last episode. Saves ``dashboard-deadend.png`` and
``dashboard-deadend-experiment.png`` in the current folder, or with ``--docs`` in ``docs/``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from test_viz_browser import CHROMIUM, CHROMIUM_ARGS, Page, time_panel, web_view  # noqa: E402

from ose_marl.config import EliminationConfig, TrainConfig  # noqa: E402
from ose_marl.evaluation.intervals import Statistics  # noqa: E402
from ose_marl.learning.training import train  # noqa: E402
from ose_marl.running.experiments import run_experiment  # noqa: E402
from ose_marl.studies.runner import write_recording  # noqa: E402
from ose_marl.viz import RunRecorder  # noqa: E402
from ose_marl.viz.commands import inspect_recording  # noqa: E402

MAP = "maze-15x15-r1-s0"
EPISODES, RUNS = 50, 20
OPEN_SECONDS = 400


def recordings(folder: Path) -> tuple[Path, Path]:
    """The run's and the experiment's recordings, written into ``folder``."""
    run = folder / "deadend-run.rrd"
    config = TrainConfig(map=MAP, episodes=EPISODES, elimination=EliminationConfig(rule="dead_end"))
    start = time.perf_counter()
    train(config, recorder=RunRecorder(run))
    print(f"run recorded in {time.perf_counter() - start:.1f} s: {run.stat().st_size / 1e6:.2f} MB")
    configs = [
        TrainConfig(map=MAP, episodes=EPISODES, elimination=EliminationConfig(enabled=False)),
        config,
    ]
    start = time.perf_counter()
    result = run_experiment(configs, RUNS, keep_eliminations=True, progress=False)
    experiment = folder / "deadend-experiment.rrd"
    write_recording(result, configs, experiment, Statistics())
    print(f"experiment of {len(configs)} x {RUNS} runs in {time.perf_counter() - start:.1f} s")
    return run, experiment


def picture(playwright, path: Path, out: Path, folder: Path) -> None:
    """Open ``path`` in the web viewer, wait until it is paused on the last episode, save it."""
    start = time.monotonic()
    with web_view([path]) as url:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        page = Page(browser, url, folder)
        image = page.paused_at_the_end(OPEN_SECONDS)
        cursor, end, playing = time_panel(image)
        print(
            f"{path.name}: open after {time.monotonic() - start:.0f} s, "
            f"time cursor at x={cursor}, last episode at x={end}, playing: {playing}"
        )
        page.save(out)
        browser.close()
    print(f"saved {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", action="store_true", help="save the pictures into docs/")
    parser.add_argument("--no-browser", action="store_true", help="record and inspect only")
    parser.add_argument("--only", choices=("run", "experiment"), help="take one picture only")
    args = parser.parse_args()
    os.environ.setdefault("CI", "true")  # rerun writes nothing to the home folder
    out = REPO / "docs" if args.docs else Path.cwd()
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        run, experiment = recordings(folder)
        for path in (run, experiment):
            text = inspect_recording(path)
            lines = text.splitlines()
            print("\n".join(line for line in lines if "map.text" not in line)[-2500:])
        if args.no_browser:
            return
        from playwright.sync_api import sync_playwright

        with sync_playwright() as playwright:
            if args.only != "experiment":
                picture(playwright, run, out / "dashboard-deadend.png", folder)
            if args.only != "run":
                picture(playwright, experiment, out / "dashboard-deadend-experiment.png", folder)


if __name__ == "__main__":
    main()
