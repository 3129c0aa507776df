"""A real Ray cluster of one or more nodes on this machine, bound to 127.0.0.1, for the tests.

Each node is a ``ray start --block`` child process of the test (the head with
``--node-ip-address 127.0.0.1``, the others with ``--address``), one CPU, a small object store, no
dashboard, Ray's files under a short temporary folder; :meth:`LocalCluster.stop` ends them, and
their Ray processes with them. Processes are found by walking ``/proc`` from a pid, never by name.

Ray rewrites a loopback address into the machine's network address (so that other machines could
reach the node): the head is kept on 127.0.0.1 by Ray's single-machine switch, and the other
nodes, which Ray's CLI refuses to start under that switch, by a launcher that leaves their
``--address`` as given.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: ``ray start`` for a non-head node, with the head's loopback address left as it is.
NODE_LAUNCHER = (
    "import sys, ray._private.services as services; "
    "services.resolve_ip_for_localhost = lambda host: host; "
    "from ray.scripts.scripts import main; sys.argv[0] = 'ray'; main()"
)
OBJECT_STORE_BYTES = 80 * 2**20
#: Names of Ray's processes (their command line's first word) that must not outlive a test.
RAY_PROCESSES = ("raylet", "gcs_server", "ray::", "default_worker", "ray/_private", "ray/dashboard",
                 "ray/autoscaler")  # fmt: skip
#: A token for the tests' clusters and drivers, so that Ray writes none into the home folder.
TEST_TOKEN = "0123456789abcdef0123456789abcdef"
RAY_ENV = {
    "RAY_USAGE_STATS_ENABLED": "0",
    "RAY_AUTH_TOKEN": TEST_TOKEN,
}
PR_SET_CHILD_SUBREAPER = 36


def set_subreaper(on: bool) -> None:
    """Make this process the parent of its orphaned descendants, so that a Ray process whose
    parent died is still found among them (Linux)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_CHILD_SUBREAPER, int(on), 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_CHILD_SUBREAPER)")


def reap_zombies() -> None:
    """Collect the exit status of every finished child (orphans adopted as subreaper)."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def process_table() -> dict[int, tuple[int, str, str]]:
    """pid -> (parent pid, state, command line) of every process."""
    table = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
        except OSError:
            continue
        fields = stat.rpartition(")")[2].split()
        table[int(entry.name)] = (int(fields[1]), fields[0], command)
    return table


def descendants(pid: int) -> dict[int, tuple[str, str]]:
    """Every live descendant of ``pid``: pid -> (state, command line)."""
    table = process_table()
    children: dict[int, list[int]] = {}
    for child, (parent, _, _) in table.items():
        children.setdefault(parent, []).append(child)
    found, stack = {}, list(children.get(pid, []))
    while stack:
        child = stack.pop()
        found[child] = table[child][1:]
        stack.extend(children.get(child, []))
    return found


def ray_processes(pid: int) -> dict[int, str]:
    """Ray's live (not zombie) processes among the descendants of ``pid``."""
    return {
        child: command
        for child, (state, command) in descendants(pid).items()
        if state != "Z" and any(name in command for name in RAY_PROCESSES)
    }


def wait_until_ray_is_gone(timeout: float = 30) -> dict[int, str]:
    """Wait (reaping) until no Ray process descended from this one is left, at most
    ``timeout`` seconds; the Ray processes still there (none, normally)."""
    deadline = time.monotonic() + timeout
    while ray_processes(os.getpid()) and time.monotonic() < deadline:
        reap_zombies()
        time.sleep(0.5)
    left = ray_processes(os.getpid())
    reap_zombies()
    return left


def wait_for_port(port: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.2)
    raise TimeoutError(f"no Ray head node listened on 127.0.0.1:{port} within {timeout} s")


class LocalCluster:
    """``nodes`` Ray nodes of one CPU each on 127.0.0.1; ``address`` is the head's."""

    def __init__(self, nodes: int = 2, *, timeout: float = 120.0) -> None:
        self.temp = tempfile.mkdtemp(prefix="ose-ray-test-", dir="/tmp")  # short socket paths
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.timeout = timeout
        self.nodes: list[subprocess.Popen] = []
        self.env = {**os.environ, **RAY_ENV}
        self.ray = str(Path(sys.executable).parent / "ray")
        try:
            self._start_head()
            for _ in range(nodes - 1):
                self.add_node()
        except BaseException:
            self.stop()
            raise

    def _common(self) -> list[str]:
        return ["--num-cpus", "1", "--object-store-memory", str(OBJECT_STORE_BYTES),
                "--disable-usage-stats", "--block"]  # fmt: skip

    def _spawn(self, command: list[str], env: dict[str, str]) -> subprocess.Popen:
        log = open(Path(self.temp) / f"node{len(self.nodes)}.log", "w")  # noqa: SIM115
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env)
        log.close()
        self.nodes.append(process)
        return process

    def _start_head(self) -> None:
        command = [self.ray, "start", "--head", "--node-ip-address", "127.0.0.1",
                   "--port", str(self.port), "--include-dashboard=false",
                   "--temp-dir", self.temp, *self._common()]  # fmt: skip
        self._spawn(command, {**self.env, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"})
        wait_for_port(self.port, self.timeout)
        self._wait_for_nodes(1)

    def add_node(self) -> subprocess.Popen:
        command = [sys.executable, "-c", NODE_LAUNCHER, "start", "--address", self.address,
                   *self._common()]  # fmt: skip
        process = self._spawn(command, self.env)
        self._wait_for_nodes(self.alive_nodes() + 1)
        return process

    def alive_nodes(self) -> int:
        """Nodes whose raylet runs (counted from the processes, without asking Ray)."""
        return sum(
            any(
                command.startswith(self.raylet_binary())
                for command in ray_processes(p.pid).values()
            )
            for p in self.nodes
        )

    def raylet_binary(self) -> str:
        import ray

        return str(Path(ray.__file__).parent / "core" / "src" / "ray" / "raylet" / "raylet")

    def _wait_for_nodes(self, count: int) -> None:
        deadline = time.monotonic() + self.timeout
        while self.alive_nodes() < count:
            if time.monotonic() > deadline:
                logs = "\n".join(p.read_text()[-2000:] for p in Path(self.temp).glob("node*.log"))
                raise TimeoutError(
                    f"{count} Ray nodes did not start within {self.timeout} s:\n{logs}"
                )
            time.sleep(0.5)
        time.sleep(1.0)  # the raylet registers with the head shortly after it starts

    def raylet_pid(self, node: int) -> int:
        """The pid of node ``node``'s raylet (0 is the head)."""
        for pid, command in ray_processes(self.nodes[node].pid).items():
            if command.startswith(self.raylet_binary()):
                return pid
        raise LookupError(f"node {node} has no raylet")

    def task_workers(self) -> list[int]:
        """Worker processes running an ose-marl task now (Ray titles them ``ray::<function>``)."""
        return sorted(
            pid
            for node in self.nodes
            for pid, command in ray_processes(node.pid).items()
            if command.startswith("ray::run_task")
        )

    def kill_everything(self) -> None:
        """SIGKILL every process of the cluster at once: the cluster goes away."""
        pids = [pid for node in self.nodes for pid in ray_processes(node.pid)]
        for pid in pids + [node.pid for node in self.nodes]:
            _kill(pid, signal.SIGKILL)

    def stop(self) -> None:
        """End every node (SIGTERM, then SIGKILL whatever remains) and remove Ray's files."""
        left = {pid for node in self.nodes for pid in ray_processes(node.pid)}
        for node in reversed(self.nodes):
            if node.poll() is None:
                node.send_signal(signal.SIGTERM)
        for node in reversed(self.nodes):
            try:
                node.wait(timeout=45)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait(timeout=10)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and any(_alive(pid) for pid in left):
            time.sleep(0.2)
        for pid in left:
            _kill(pid, signal.SIGKILL)
        shutil.rmtree(self.temp, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except OSError:
        return False
    return state != "Z"


def _kill(pid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, sig)
