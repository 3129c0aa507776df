"""What ``ose-marl inspect`` and ``ose-marl view`` do (the CLI parses arguments and calls these)."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from urllib.parse import quote

import numpy as np

from viz.reader import Recording, RecordingError, load_recording, open_reader
from viz.recorder import ELIMINATED, ELIMINATED_OBSTACLE

#: The web viewer and its data server listen here only (rerun's own default is every interface).
LOCALHOST = "127.0.0.1"
SERVER_START_SECONDS = 30.0
SERVER_STOP_SECONDS = 10.0


def _flatten(config: dict, prefix: str = "") -> list[tuple[str, object]]:
    items: list[tuple[str, object]] = []
    for key in sorted(config):
        value = config[key]
        if isinstance(value, dict):
            items += _flatten(value, f"{prefix}{key}.")
        else:
            items.append((f"{prefix}{key}", value))
    return items


def _status(recording: Recording) -> str:
    planned = recording.config.get("episodes", "?")
    finished = f"{len(recording.episodes)} of {planned} episodes finished"
    if recording.completed:
        return f"{finished}, run completed"
    if recording.completed is False:
        return f"{finished}, run stopped early (error or interrupt)"
    return f"{finished}, writer did not close the file (killed?)"


def _cells(cells: np.ndarray) -> str:
    return ", ".join(f"({row}, {col})" for row, col in cells)


def elimination_summary(recording: Recording) -> list[str]:
    """Per robot, the episodes after which states were newly eliminated, and which cells."""
    lines = []
    for robot in recording.robots:
        classes = recording.images["eliminated"][robot]  # (n_episodes, H, W)
        lines.append(f"{robot}:")
        before = np.zeros(recording.grid.shape, dtype=bool)
        changed = False
        for episode, mask in zip(recording.episodes, classes, strict=False):
            gone = np.isin(mask, (ELIMINATED, ELIMINATED_OBSTACLE))
            new = gone & ~before
            before = gone
            if not new.any():
                continue
            changed = True
            free = np.argwhere(new & (mask == ELIMINATED))
            obstacle = np.argwhere(new & (mask == ELIMINATED_OBSTACLE))
            parts = [f"  episode {episode}: {int(gone.sum())} eliminated (+{int(new.sum())})"]
            if len(free):
                parts.append(f"free {_cells(free)}")
            if len(obstacle):
                parts.append(f"obstacle {_cells(obstacle)}")
            lines.append("; ".join(parts))
        if not changed:
            lines.append("  no state eliminated")
    return lines


def inspect_recording(path: str | os.PathLike[str]) -> str:
    """What ``ose-marl inspect FILE.rrd`` prints: the run's config and its elimination history."""
    recording = load_recording(path)
    height, width = recording.grid.shape
    lines = [
        f"recording {recording.path}",
        f"run {recording.run_name}: {_status(recording)}",
        f"map {height} x {width}, robots {', '.join(recording.robots)}",
        "",
        "configuration:",
        *(f"  {key} = {value}" for key, value in _flatten(recording.config)),
        "",
        "elimination (after each episode that eliminated something; cells as (row, col)):",
        *elimination_summary(recording),
    ]
    return "\n".join(lines)


def rerun_executable() -> str:
    """The ``rerun`` CLI of this environment (beside the Python interpreter), else that on PATH."""
    beside = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if beside.is_file():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the `rerun` viewer is not installed; pip install rerun-sdk")
    return found


def web_viewer_url(port: int, grpc_port: int) -> str:
    """The address that opens the served recordings in a browser."""
    data = quote(f"rerun+http://{LOCALHOST}:{grpc_port}/proxy", safe="")
    return f"http://{LOCALHOST}:{port}/?url={data}"


def _wait_listening(port: int, process: subprocess.Popen, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        with socket.socket() as probe:
            if probe.connect_ex((LOCALHOST, port)) == 0:
                return True
        time.sleep(0.1)
    return False


def _signal_group(process: subprocess.Popen, signum: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signum)


def _group_alive(process: subprocess.Popen) -> bool:
    try:
        os.killpg(process.pid, 0)
    except ProcessLookupError:
        return False
    return True


def view_recordings(
    paths: Sequence[str | os.PathLike[str]],
    *,
    web: bool = False,
    port: int = 9090,
    grpc_port: int = 9876,
) -> int:
    """Open recordings in the native viewer, or with ``web=True`` serve the web viewer on 127.0.0.1.

    Every file is validated first (:class:`RecordingError`). The web server runs until Ctrl-C
    (SIGINT), then shuts down; the return value is the exit status for the CLI.
    """
    if not paths:
        raise RecordingError("no recording given; pass one or more .rrd files")
    for path in paths:
        open_reader(path)
    files = [str(path) for path in paths]
    if not web:
        return subprocess.run([rerun_executable(), *files], check=False).returncode
    command = [
        rerun_executable(),
        "--serve-web",
        "--bind", LOCALHOST,
        "--web-viewer-port", str(port),
        "--port", str(grpc_port),
        *files,
    ]  # fmt: skip
    # Its own session: Ctrl-C reaches only us, and we stop the server (no race with its own exit).
    process = subprocess.Popen(command, start_new_session=True)
    # A shell starts background jobs with SIGINT ignored; Ctrl-C must still stop the server.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        if _wait_listening(port, process, SERVER_START_SECONDS):
            print(f"Web viewer at {web_viewer_url(port, grpc_port)} (Ctrl-C stops it)", flush=True)
        return_code = process.wait()
        print(
            f"the rerun web viewer exited early (status {return_code}); "
            f"is port {port} or {grpc_port} taken?"
        )
        return return_code or 1
    except KeyboardInterrupt:
        return _stop(process)
    finally:
        signal.signal(signal.SIGINT, previous)
        if process.poll() is None:
            _stop(process)


def _stop(process: subprocess.Popen) -> int:
    """Stop the server: SIGINT (what Ctrl-C sends), then SIGKILL if it does not exit in time.

    The signals go to the server's whole process group: the venv's ``rerun`` is a Python wrapper
    around the viewer binary, and signalling only the wrapper would orphan the binary.
    """
    _signal_group(process, signal.SIGINT)
    try:
        process.wait(timeout=SERVER_STOP_SECONDS)
    except subprocess.TimeoutExpired:
        _signal_group(process, signal.SIGKILL)
        process.wait()
    # The wrapper may exit before the binary: give the binary time to finish, then make sure.
    deadline = time.monotonic() + SERVER_STOP_SECONDS
    while _group_alive(process) and time.monotonic() < deadline:
        time.sleep(0.05)
    if _group_alive(process):
        _signal_group(process, signal.SIGKILL)
    print("web viewer stopped", flush=True)
    return 0
