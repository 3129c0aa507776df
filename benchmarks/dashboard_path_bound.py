"""Pictures of path-bound elimination in the dashboard: a run on a maze, an experiment's heatmaps.

    python benchmarks/dashboard_path_bound.py [--docs] [--no-browser] [--only run|experiment]
        [--map MAP] [--episodes K] [--max-cycles T] [--runs R]

Records ``ose-marl train --map maze-21x21-r3-s0 --rule path_bound --episodes 60 --max-cycles
2205`` and an experiment on the same world (Q(lambda) and PathBound-Q(lambda), 10 runs each,
recorded as ``ose-marl experiment --record`` records it: it opens on PathBound-Q(lambda)'s
heatmaps), prints what ``inspect`` says of both, then serves each with ``view --web`` and opens it
in headless Chromium (Debian's ``/usr/bin/chromium``, the machinery of
``tests/test_viz_browser.py``), paused on the last episode; in the run, a click on the tab "best
walk length L" puts the robots' L where the steps were. Saves ``dashboard-path-bound.png`` and
``dashboard-path-bound-experiment.png`` in the current folder, or with ``--docs`` in ``docs/``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

import numpy as np  # noqa: E402
from test_viz_browser import (  # noqa: E402
    CHROMIUM,
    CHROMIUM_ARGS,
    Page,
    time_panel,
    timeline_row,
    web_view,
)

from ose_marl.config import EliminationConfig, TrainConfig  # noqa: E402
from ose_marl.elimination_rules import BY_NAME  # noqa: E402
from ose_marl.evaluation.intervals import Statistics  # noqa: E402
from ose_marl.learning.training import train  # noqa: E402
from ose_marl.running.experiments import run_experiment  # noqa: E402
from ose_marl.studies.runner import write_recording  # noqa: E402
from ose_marl.viz import RunRecorder  # noqa: E402
from ose_marl.viz.commands import inspect_recording  # noqa: E402

MAP = "maze-21x21-r3-s0"
EPISODES, MAX_CYCLES, RUNS = 60, 2205, 10
OPEN_SECONDS = 400
#: Where the run's tab "best walk length L" sits at the browser test's 1440 x 900 (the metrics
#: panel's second tab, right of "steps per episode").
L_TAB = (1050, 468)
#: robot_0's eliminated mask in the run (x, y ranges at that size): the mouse rests on one of the
#: bound's cells there, so that the viewer shows the cell's class and legend.
MASK_VIEW = (slice(600, 845), slice(62, 300))
POLL_SECONDS = 2


def at_the_end(image: np.ndarray) -> bool:
    """Paused with the time cursor on the last episode. ``time_panel`` alone takes a map's dark
    cells at the views' bottom edge (a 21 x 21 maze's obstacles in the mask) for the cursor, so
    only the cursor rows near the timeline's end are searched."""
    panel = time_panel(image)
    if panel is None:
        return False
    _, end, lit = panel
    near = image.copy()
    strip = near[-40:]
    strip[: timeline_row(image) - 3, : max(end - 20, 0)] = 255
    cursor, _, _ = time_panel(near)
    return not lit and abs(cursor - end) <= 6


def bound_cell(image: np.ndarray) -> tuple[int, int] | None:
    """A pixel of robot_0's mask in the bound's colour, away from a cell's edge, or None: the
    top-most row's right-most, so that the viewer's tooltip, which opens below and right of the
    mouse, covers the map's top rows (the robots' ways lie below them) and not the masks."""
    xs, ys = MASK_VIEW
    area = image[ys, xs]
    match = (np.abs(area - np.array(BY_NAME["path_bound"].colour)).sum(axis=2) < 30).astype(int)
    # the middle of a 5 x 5 block of the colour
    inner = match[:-4, :-4].copy()
    for dy in range(5):
        for dx in range(5):
            inner &= match[dy : dy + inner.shape[0], dx : dx + inner.shape[1]]
    found = np.argwhere(inner)
    if found.size == 0:
        return None
    top = found[found[:, 0] == found[0, 0]]
    y, x = top[-1]  # the top-most row's right-most
    return xs.start + int(x) + 2, ys.start + int(y) + 2


def configs(world: str, episodes: int, max_cycles: int) -> list[TrainConfig]:
    """Q(lambda) without elimination, then with path-bound elimination (the run's config)."""
    bound = TrainConfig(
        map=world,
        episodes=episodes,
        max_cycles=max_cycles,
        elimination=EliminationConfig(rule="path_bound"),
    )
    return [replace(bound, elimination=EliminationConfig(enabled=False)), bound]


def recordings(folder: Path, plan: list[TrainConfig], runs: int) -> tuple[Path, Path]:
    """The run's and the experiment's recordings, written into ``folder``."""
    run = folder / "path-bound-run.rrd"
    start = time.perf_counter()
    train(plan[-1], recorder=RunRecorder(run))
    print(f"run recorded in {time.perf_counter() - start:.1f} s: {run.stat().st_size / 1e6:.2f} MB")
    start = time.perf_counter()
    result = run_experiment(plan, runs, keep_eliminations=True, progress=False)
    experiment = folder / "path-bound-experiment.rrd"
    write_recording(result, plan, experiment, Statistics())
    print(f"experiment of {len(plan)} x {runs} runs in {time.perf_counter() - start:.1f} s")
    return run, experiment


def picture(browser, path: Path, out: Path, folder: Path, *, run: bool = False) -> None:
    """Open ``path`` in the web viewer, wait until it is paused on the last episode; in a
    ``run``, click the tab of L and rest the mouse on a cell the bound cut; save it."""
    start = time.monotonic()
    with web_view([path]) as url:
        page = Page(browser, url, folder)
        deadline = time.monotonic() + OPEN_SECONDS
        image = page.settled(OPEN_SECONDS)
        while not at_the_end(image) and time.monotonic() < deadline:
            time.sleep(POLL_SECONDS)
            image = page.settled(OPEN_SECONDS)
        print(
            f"{path.name}: open after {time.monotonic() - start:.0f} s, "
            f"paused on the last episode: {at_the_end(image)}"
        )
        if run:
            page.page.mouse.click(*L_TAB)
            image = page.settled(OPEN_SECONDS)
            cell = bound_cell(image)
            print(f"the mouse rests on the bound's cell at {cell}")
            if cell is not None:
                page.page.mouse.move(*cell)
                page.settled(OPEN_SECONDS)
        page.save(out)
        page.close()
    print(f"saved {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", action="store_true", help="save the pictures into docs/")
    parser.add_argument("--no-browser", action="store_true", help="record and inspect only")
    parser.add_argument("--only", choices=("run", "experiment"), help="take one picture only")
    parser.add_argument("--map", default=MAP, help=f"the world (default {MAP})")
    parser.add_argument("--episodes", type=int, default=EPISODES)
    parser.add_argument("--max-cycles", type=int, default=MAX_CYCLES)
    parser.add_argument("--runs", type=int, default=RUNS, help="experiment runs per configuration")
    args = parser.parse_args()
    os.environ.setdefault("CI", "true")  # rerun writes nothing to the home folder
    out = REPO / "docs" if args.docs else Path.cwd()
    with tempfile.TemporaryDirectory(prefix="dashboard-path-bound-") as name:
        folder = Path(name)
        os.environ.setdefault("XDG_CONFIG_HOME", str(folder / "config"))
        plan = configs(args.map, args.episodes, args.max_cycles)
        run, experiment = recordings(folder, plan, args.runs)
        for path in (run, experiment):
            text = inspect_recording(path)
            lines = text.splitlines()
            print("\n".join(line for line in lines if "map.text" not in line)[-2500:])
        if args.no_browser:
            return
        from playwright.sync_api import sync_playwright

        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            try:
                if args.only != "experiment":
                    picture(browser, run, out / "dashboard-path-bound.png", folder, run=True)
                if args.only != "run":
                    shot = out / "dashboard-path-bound-experiment.png"
                    picture(browser, experiment, shot, folder)
            finally:
                browser.close()


if __name__ == "__main__":
    main()
