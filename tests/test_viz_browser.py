"""End to end: serve a recording with the web viewer, open it in headless Chromium, screenshot it.

The screenshot lands in the test's output folder; with ``OSE_MARL_UPDATE_SCREENSHOT=1`` it is also
copied to ``docs/dashboard.png`` (the README's picture of the dashboard).
"""

from __future__ import annotations

import io
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ose_marl.config import TrainConfig
from ose_marl.training import train
from viz import RunRecorder

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",
]
CRASH_TEXTS = ("Rerun has crashed", "An error occurred during loading")
LOAD_SECONDS = 150
SCREENSHOT = REPO / "docs" / "dashboard.png"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    # Outside CI a missing browser skips; in CI (CI=true) it is a failure, never a silent skip.
    pytest.mark.skipif(
        not CHROMIUM.exists() and os.environ.get("CI") != "true",
        reason=f"Chromium is not installed at {CHROMIUM} (apt-get install chromium)",
    ),
]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def colours(png: bytes) -> int:
    from PIL import Image

    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3)
    return len(np.unique(pixels, axis=0))


def test_dashboard_renders_in_chromium(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    from playwright.sync_api import sync_playwright

    monkeypatch.setenv("CI", "true")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    recording = tmp_path / "dashboard.rrd"
    train(TrainConfig(episodes=100), recorder=RunRecorder(recording))
    port, grpc_port = free_port(), free_port()
    script = (
        "import sys; from viz.commands import view_recordings; "
        f"sys.exit(view_recordings([{str(recording)!r}], web=True, port={port}, grpc_port={grpc_port}))"
    )
    server = subprocess.Popen(
        [sys.executable, "-c", script],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.PIPE,
        text=True,
    )
    shot = tmp_path / "dashboard.png"
    try:
        line = server.stdout.readline()
        assert line.startswith("Web viewer at "), line
        url = line.split()[3] + "&renderer=webgl"
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            page.wait_for_function("document.title.length > 0")
            # The software renderer takes tens of seconds to draw every view: wait until two
            # screenshots a few seconds apart agree and the picture is rich, not a loading screen.
            deadline = time.monotonic() + LOAD_SECONDS
            previous = b""
            while time.monotonic() < deadline:
                time.sleep(5)
                png = page.screenshot()
                if png == previous and colours(png) > 500:
                    break
                previous = png
            title, text = page.title(), page.inner_text("body")
            shot.write_bytes(png)
            browser.close()
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
        server.stdout.close()
    assert title == "Rerun Viewer"
    assert not any(crash in text for crash in CRASH_TEXTS), text[:500]
    assert colours(png) > 500, f"screenshot {shot} looks like a loading screen"
    assert server.returncode == 0
    assert shot.stat().st_size < 300_000
    if os.environ.get("OSE_MARL_UPDATE_SCREENSHOT") == "1":
        SCREENSHOT.parent.mkdir(exist_ok=True)
        shutil.copyfile(shot, SCREENSHOT)
