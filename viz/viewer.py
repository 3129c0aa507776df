"""Starting, reaching and stopping rerun viewers: ports, displays, addresses and process groups.

Everything a viewer or server of ours listens on is bound to 127.0.0.1 (rerun's own default is
every interface), on free ports unless the user names one, so two viewers can run at once.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlsplit

LOCALHOST = "127.0.0.1"
VIEWER_URL_SCHEMES = ("rerun", "rerun+http", "rerun+https")
START_SECONDS = 30.0
STOP_SECONDS = 10.0
CONNECT_SECONDS = 2.0
NO_DISPLAY = (
    "no display: the native rerun viewer needs DISPLAY or WAYLAND_DISPLAY; use --web to serve the "
    "web viewer on 127.0.0.1 and open it in a browser"
)


def has_display() -> bool:
    """Whether a native window can open here (an X11 or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def check_port(port: int, flag: str) -> int:
    """``port`` if it is a TCP port number, else a ValueError naming ``flag`` and the fix."""
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ValueError(
            f"{flag} {port!r} is out of range: a TCP port is 1-65535 (leave {flag} out to pick a "
            "free one)"
        )
    return port


def free_port() -> int:
    """A TCP port nothing listens on at 127.0.0.1 right now."""
    with socket.socket() as probe:
        probe.bind((LOCALHOST, 0))
        return int(probe.getsockname()[1])


def port_is_free(port: int) -> bool:
    with socket.socket() as probe:
        try:
            probe.bind((LOCALHOST, port))
        except OSError:
            return False
    return True


def choose_port(port: int | None, flag: str) -> int:
    """``port`` checked and free, or a free port when ``port`` is None."""
    if port is None:
        return free_port()
    check_port(port, flag)
    if not port_is_free(port):
        raise ValueError(
            f"{flag} {port}: 127.0.0.1:{port} is already in use (another viewer?); choose another "
            f"{flag} or leave it out to pick a free one"
        )
    return port


def proxy_url(port: int, host: str = LOCALHOST) -> str:
    """The gRPC address a recording stream connects to: ``rerun+http://HOST:PORT/proxy``."""
    return f"rerun+http://{host}:{port}/proxy"


def viewer_address(url: str) -> tuple[str, int]:
    """``(host, port)`` of a viewer URL ``rerun+http://HOST:PORT/proxy``; ValueError if not one."""
    parts = urlsplit(url)
    fix = f"pass a viewer address such as {proxy_url(9876)} (ose-marl view prints its own)"
    if parts.scheme not in VIEWER_URL_SCHEMES or parts.path != "/proxy" or not parts.hostname:
        raise ValueError(f"viewer URL {url!r} is malformed: {fix}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if port is None:
        raise ValueError(f"viewer URL {url!r} has no valid port: {fix}")
    return parts.hostname, port


def is_listening(host: str, port: int, timeout: float = CONNECT_SECONDS) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


#: The client's opening of an HTTP/2 connection (RFC 9113, section 3.4), which gRPC runs on: the
#: preface and an empty SETTINGS frame. A server answers it at once with a SETTINGS frame.
HTTP2_OPENING = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
HTTP2_SETTINGS = 0x4


def viewer_problem(host: str, port: int, timeout: float) -> str | None:
    """What is wrong with the gRPC server at ``host:port`` (None: it answers as one), found in at
    most about ``timeout`` seconds: nothing listens, it never answers, it closes the connection,
    or it answers as something else (an HTTP/1 server)."""
    try:
        connection = socket.create_connection((host, port), timeout=timeout)
    except OSError as error:
        return f"nothing answers at {host}:{port} ({error.strerror or error})"
    with connection:
        try:
            connection.settimeout(timeout)
            connection.sendall(HTTP2_OPENING)
            answer = connection.recv(9)
        except TimeoutError:
            return f"{host}:{port} accepted the connection but did not answer within {timeout:g} s"
        except OSError as error:
            return f"{host}:{port} dropped the connection ({error.strerror or error})"
    if not answer:
        return f"{host}:{port} closed the connection without answering"
    if answer.startswith(b"HTTP/"):
        return f"{host}:{port} answered as an HTTP/1 server, not as a rerun viewer (gRPC)"
    if len(answer) < 4 or answer[3] != HTTP2_SETTINGS:
        return f"{host}:{port} answered, but not as a rerun viewer (gRPC)"
    return None


def wait_listening(port: int, process: subprocess.Popen, timeout: float = START_SECONDS) -> bool:
    """Wait until ``process`` listens on 127.0.0.1:``port``; False if it exits or time runs out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        if is_listening(LOCALHOST, port, timeout=0.5):
            return True
        time.sleep(0.1)
    return False


def rerun_executable() -> str:
    """The ``rerun`` CLI of this environment (beside the Python interpreter), else PATH's."""
    beside = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if beside.is_file():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the `rerun` viewer is not installed; pip install rerun-sdk")
    return found


def native_viewer_command(grpc_port: int, files: list[str] | None = None) -> list[str]:
    """The native viewer on 127.0.0.1:``grpc_port``, opening ``files`` or waiting for a stream."""
    command = [rerun_executable(), "--bind", LOCALHOST, "--port", str(grpc_port)]
    if not files:
        command += ["--hide-welcome-screen", "--expect-data-soon"]
    return command + list(files or ())


def start_group(command: list[str], **kwargs) -> subprocess.Popen:
    """``command`` in its own session and process group, so that we alone decide when it stops."""
    return subprocess.Popen(command, start_new_session=True, **kwargs)


def signal_group(process: subprocess.Popen, signum: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signum)


def group_alive(process: subprocess.Popen) -> bool:
    try:
        os.killpg(process.pid, 0)
    except ProcessLookupError:
        return False
    return True


def stop_group(process: subprocess.Popen) -> None:
    """Stop a started viewer: SIGINT (what Ctrl-C sends) to its group, SIGKILL if it lingers.

    The signals go to the whole process group: the venv's ``rerun`` is a Python wrapper around the
    viewer binary, and signalling only the wrapper would orphan the binary and its ports.
    """
    signal_group(process, signal.SIGINT)
    try:
        process.wait(timeout=STOP_SECONDS)
    except subprocess.TimeoutExpired:
        signal_group(process, signal.SIGKILL)
        process.wait()
    # The wrapper may exit before the binary: give the binary time to finish, then make sure.
    deadline = time.monotonic() + STOP_SECONDS
    while group_alive(process) and time.monotonic() < deadline:
        time.sleep(0.05)
    if group_alive(process):
        signal_group(process, signal.SIGKILL)


def require_spawn_display() -> None:
    """ValueError unless a native viewer can open a window here (``--spawn`` needs one)."""
    if not has_display():
        raise ValueError(
            "--spawn: no display (neither DISPLAY nor WAYLAND_DISPLAY is set) for the native "
            "viewer; serve the web viewer with `ose-marl view --web` and stream into it with "
            "--connect and the address it prints"
        )


def spawn_viewer() -> tuple[str, subprocess.Popen]:
    """Start a native viewer on a free port of 127.0.0.1; its gRPC URL and its process.

    The viewer runs in its own session: it outlives the training that spawned it (close its window
    to stop it). ValueError without a display, or when the viewer exits before it listens.
    """
    require_spawn_display()
    port = free_port()
    process = start_group(
        native_viewer_command(port), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    if not wait_listening(port, process):
        stop_group(process)
        raise ValueError(
            f"--spawn: the rerun viewer exited (status {process.returncode}) before listening on "
            f"{LOCALHOST}:{port}; run `rerun` by hand to see why, or use `ose-marl view --web`"
        )
    return proxy_url(port), process
