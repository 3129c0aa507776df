"""The dashboard at scale in the web viewer: a 100 x 100 maze with 32 robots, 100 episodes.

    python benchmarks/dashboard_scale.py [--recording FILE.rrd] [--docs]

Records ``ose-marl train --map maze-100x100-r32-s1`` (unless ``--recording`` gives one), serves
it with ``view --web``, opens it in headless Chromium (Debian's ``/usr/bin/chromium``, the
machinery of ``tests/test_viz_browser.py``) and prints the recording's size, the training time
and how long the viewer took to open it paused on the last episode. Saves the opening view
(the "all robots" tab) and robot_0's tab as ``dashboard-scale.png`` and
``dashboard-scale-robot.png`` in the current folder, or with ``--docs`` in ``docs/``.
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

from machine import describe_machine  # noqa: E402
from test_viz_browser import (  # noqa: E402
    CHROMIUM,
    CHROMIUM_ARGS,
    ROBOT_0_TAB,
    Page,
    blank_fraction,
    colours,
    pixels,
    time_panel,
    web_view,
)

from ose_marl.config import TrainConfig  # noqa: E402
from ose_marl.learning.training import train  # noqa: E402
from ose_marl.viz import RunRecorder  # noqa: E402

MAP = "maze-100x100-r32-s1"
#: Software rendering of a 40 MB recording: the viewer takes minutes to open it.
OPEN_SECONDS = 1200
POLL_SECONDS = 10


def opened(image) -> bool:
    """The dashboard is drawn and the time panel paused on the last episode."""
    try:
        cursor, end, lit = time_panel(image)
    except IndexError:  # no timeline drawn yet
        return False
    drawn = colours(image) > 500 and blank_fraction(image) < 0.3
    return drawn and not lit and abs(cursor - end) <= 6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recording", type=Path, help="an existing recording of the run")
    parser.add_argument("--docs", action="store_true", help="save the pictures into docs/")
    args = parser.parse_args()
    os.environ.setdefault("CI", "true")  # rerun writes nothing to the home folder
    out = REPO / "docs" if args.docs else Path.cwd()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as folder:
        path = args.recording
        if path is None:
            path = Path(folder) / f"{MAP}.rrd"
            start = time.perf_counter()
            train(TrainConfig(episodes=100, map=MAP), recorder=RunRecorder(path))
            print(f"trained and recorded in {time.perf_counter() - start:.1f} s")
        print(f"recording: {path.stat().st_size / 1e6:.2f} MB (target < 50 MB)")
        start = time.monotonic()
        with web_view([path]) as url, sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            page = Page(browser, url, Path(folder))
            deadline = time.monotonic() + OPEN_SECONDS
            while time.monotonic() < deadline:
                time.sleep(POLL_SECONDS)
                if opened(pixels(page.page.screenshot(timeout=180_000))):
                    break
            else:
                raise SystemExit(f"the viewer did not open {path} within {OPEN_SECONDS} s")
            waited = time.monotonic() - start
            print(f"web viewer open, paused on the last episode, after {waited:.0f} s")
            page.settled()
            page.save(out / "dashboard-scale.png")
            page.page.mouse.click(*ROBOT_0_TAB)
            page.settled()
            page.save(out / "dashboard-scale-robot.png")
            browser.close()
    print(f"saved {out / 'dashboard-scale.png'} and {out / 'dashboard-scale-robot.png'}")
    print(f"machine: {describe_machine()}")


if __name__ == "__main__":
    main()
