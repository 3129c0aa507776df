"""``inspect`` and ``view``: what they print, what they refuse, where the web viewer listens."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from short_run import SHORT

from viz import RecordingError, commands
from viz.commands import inspect_recording, view_recordings, web_viewer_url

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def bad_files(tmp_path: Path, recorded) -> dict[str, Path]:
    good = recorded[0].read_bytes()
    files = {
        "missing": tmp_path / "missing.rrd",
        "empty": tmp_path / "empty.rrd",
        "garbage": tmp_path / "garbage.rrd",
        "truncated": tmp_path / "truncated.rrd",
    }
    files["empty"].write_bytes(b"")
    files["garbage"].write_bytes(b"this is not a recording at all\n" * 10)
    files["truncated"].write_bytes(good[: len(good) // 2 + 7])
    return files


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def listening_addresses(port: int) -> set[str]:
    """Local addresses with a listening TCP socket on ``port``, from /proc/net/tcp and tcp6."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as lines:
            for line in list(lines)[1:]:
                local, state = line.split()[1], line.split()[3]
                address, hex_port = local.split(":")
                if state == "0A" and int(hex_port, 16) == port:
                    if len(address) == 8:
                        found.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
                    else:
                        found.add(f"ipv6:{address}")
    return found


def test_inspect_prints_config_and_elimination_history(recorded):
    path, result = recorded
    text = inspect_recording(path)
    assert f"run {SHORT.run_name}: 12 of 12 episodes finished, run completed" in text
    assert "  elimination.start = 2" in text
    assert "  learner.algorithm = q_lambda" in text
    for robot, learner in result.learners.items():
        section = text.split(f"{robot}:\n", 1)[1].split("\nrobot_", 1)[0]
        total = int(learner.eliminated.sum())
        if total:
            last = section.strip().splitlines()[-1]
            assert f" {total} eliminated (+" in last
            row, col = divmod(int(learner.eliminated.nonzero()[0][-1]), 10)
            assert f"({row}, {col})" in section
        else:
            assert "no state eliminated" in section


@pytest.mark.parametrize(
    ("kind", "reason"),
    [
        ("missing", "no such recording"),
        ("empty", "the recording is empty"),
        ("garbage", "not a rerun recording"),
        ("truncated", "truncated"),
    ],
)
def test_view_and_inspect_refuse_bad_files(bad_files, kind, reason):
    path = bad_files[kind]
    for call in (lambda: view_recordings([path]), lambda: inspect_recording(path)):
        with pytest.raises(RecordingError) as caught:
            call()
        message = str(caught.value)
        assert str(path) in message and reason in message
        assert "\n" not in message and ";" in message  # one line: what, then the fix


def test_view_checks_every_file_before_starting_anything(bad_files, recorded, monkeypatch):
    monkeypatch.setattr(commands.subprocess, "run", lambda *a, **k: pytest.fail("viewer started"))
    with pytest.raises(RecordingError, match="garbage.rrd"):
        view_recordings([recorded[0], bad_files["garbage"]])


def test_native_view_opens_the_files_in_the_venvs_rerun(recorded, monkeypatch):
    calls = []
    monkeypatch.setattr(
        commands.subprocess,
        "run",
        lambda command, **k: calls.append(command) or subprocess.CompletedProcess(command, 0),
    )
    assert view_recordings([recorded[0]]) == 0
    assert calls == [[str(Path(sys.executable).parent / "rerun"), str(recorded[0])]]


def start_web_view(path: Path, port: int, grpc_port: int) -> subprocess.Popen:
    script = (
        "import sys; from viz.commands import view_recordings; "
        f"sys.exit(view_recordings([{str(path)!r}], web=True, port={port}, grpc_port={grpc_port}))"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [sys.executable, "-c", script], cwd=REPO, env=env, stdout=subprocess.PIPE, text=True
    )


def wait_for_url(server: subprocess.Popen) -> str:
    assert server.stdout is not None
    line = server.stdout.readline()
    assert line.startswith("Web viewer at "), line
    return line.split()[3]


def test_web_view_listens_on_localhost_only_and_stops_on_sigint(recorded):
    port, grpc_port = free_port(), free_port()
    server = start_web_view(recorded[0], port, grpc_port)
    try:
        url = wait_for_url(server)
        assert url == web_viewer_url(port, grpc_port)
        assert url.startswith(
            f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}"
        )
        deadline = time.monotonic() + 10
        while listening_addresses(grpc_port) != {"127.0.0.1"} and time.monotonic() < deadline:
            time.sleep(0.1)
        assert listening_addresses(port) == {"127.0.0.1"}
        assert listening_addresses(grpc_port) == {"127.0.0.1"}
        server.send_signal(signal.SIGINT)
        assert server.wait(timeout=30) == 0
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
        output = server.stdout.read()
        server.stdout.close()
    assert "web viewer stopped" in output
    deadline = time.monotonic() + 10
    while (
        listening_addresses(port) or listening_addresses(grpc_port)
    ) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert listening_addresses(port) == set() and listening_addresses(grpc_port) == set()
