"""The Ray backend on real clusters: a private instance and a two-node cluster on 127.0.0.1.

Every run is compared byte for byte with the local backend's files; faults are real (a worker
process or a node's raylet killed by its pid mid-run, the driver killed, the whole cluster
killed). The clusters are this module's child processes (``tests/ray_cluster.py``); this process
is made their subreaper so that an orphaned Ray process is still found, and the module's
teardown asserts that none is left.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import polars as pl
import pytest
from ray_cluster import (
    RAY_ENV,
    LocalCluster,
    free_port,
    ray_processes,
    set_subreaper,
    wait_until_ray_is_gone,
)

from ose_marl.cli import main
from ose_marl.config import TrainConfig
from ose_marl.evaluation.published import variant
from ose_marl.running.experiments import ExperimentInterrupted, run_experiment
from ose_marl.running.ray_backend import LOST_AFTER, ClusterError, RayBackend, parse_address, probe

pytestmark = pytest.mark.slow

#: The experiment every test runs: the CLI's configurations for these flags.
FLAGS = ["--runs", "4", "--episodes", "30", "--seed", "3", "--algorithms", "q_lambda",
         "--elimination-starts", "none,3"]  # fmt: skip
BASE = TrainConfig(episodes=30, seed=3)
CONFIGS = [variant(BASE, "q_lambda", None), variant(BASE, "q_lambda", 3)]
RUNS = 4
FILES = ("episodes.parquet", "summary.parquet")


@pytest.fixture(scope="module", autouse=True)
def ray_environment():
    """Ray's settings for the tests (no usage reports, a token that is not in the home folder);
    at the end, no Ray process started here may be left."""
    patch = pytest.MonkeyPatch()
    for name, value in RAY_ENV.items():
        patch.setenv(name, value)
    set_subreaper(True)
    try:
        yield
    finally:
        import ray

        ray.shutdown()
        left = wait_until_ray_is_gone()
        set_subreaper(False)
        patch.undo()
        assert not left, f"Ray processes left behind: {left}"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The experiment's files from the local backend, in this process."""
    out = tmp_path_factory.mktemp("local")
    assert main(["experiment", *FLAGS, "--workers", "1", "--out", str(out)]) == 0
    return {name: (out / name).read_bytes() for name in FILES}


@pytest.fixture(scope="module")
def cluster():
    nodes = LocalCluster(2)
    try:
        yield nodes
    finally:
        nodes.stop()


def same_files(out: Path, reference: dict[str, bytes]) -> bool:
    return all((out / name).read_bytes() == data for name, data in reference.items())


def run_cli(*arguments: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ose_marl", *arguments],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **RAY_ENV},
        check=False,
    )


class Watched:
    """A backend that records its status messages and calls ``after_first`` after the first
    result (where the tests inject their faults)."""

    def __init__(self, backend, after_first=None) -> None:
        self.backend = backend
        self.after_first = after_first
        self.statuses: list[str] = []
        self.results = 0

    @property
    def workers(self) -> int:
        return self.backend.workers

    def run(self, tasks, on_result, on_status):
        def result(task_result):
            on_result(task_result)
            self.results += 1
            if self.results == 1 and self.after_first is not None:
                self.after_first()

        def status(message):
            self.statuses.append(message)
            on_status(message)

        self.backend.run(tasks, result, status)


def listening_addresses(pids) -> set[str]:
    """The local addresses the processes ``pids`` listen on (TCP, from /proc)."""
    inodes = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    found = set()
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            parts = line.split()
            if parts[3] == "0A" and parts[9] in inodes:  # LISTEN
                found.add(_address(parts[1].rpartition(":")[0]))
    return found


def _address(hex_ip: str) -> str:
    raw = bytes.fromhex(hex_ip)
    words = [raw[i : i + 4][::-1] for i in range(0, len(raw), 4)]
    data = b"".join(words)
    if len(data) == 16 and data[:12] == b"\0" * 10 + b"\xff\xff":
        data = data[12:]  # an IPv4 address in an IPv6 socket
    return socket.inet_ntop(socket.AF_INET if len(data) == 4 else socket.AF_INET6, data)


# -- no cluster needed --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("http://10.0.0.5:8265", "is a dashboard URL"),
        ("ray://10.0.0.5:10001", "is a Ray Client address"),
        ("10.0.0.5", "is not HOST:PORT"),
        ("10.0.0.5:99999", "is not HOST:PORT"),
    ],
)
def test_malformed_addresses_are_refused(address, message):
    with pytest.raises(ValueError, match=message):
        parse_address(address)


def test_an_address_without_a_ray_head_is_refused_at_once():
    class Web(BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = HTTPServer(("127.0.0.1", 0), Web)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        started = time.monotonic()
        with pytest.raises(ClusterError, match="answers but is not a Ray head node"):
            probe("127.0.0.1", server.server_port, timeout=5)
        assert time.monotonic() - started < 5
    finally:
        server.shutdown()
        server.server_close()
    with pytest.raises(ClusterError, match=r"cannot reach a Ray cluster at 127\.0\.0\.1:\d+"):
        probe("127.0.0.1", free_port(), timeout=5)


def test_a_wrong_address_fails_fast_with_one_line_and_writes_nothing(tmp_path):
    port = free_port()
    started = time.monotonic()
    completed = run_cli(
        "experiment", *FLAGS, "--backend", "ray", "--address", f"127.0.0.1:{port}",
        "--out", str(tmp_path / "out"), timeout=60,
    )  # fmt: skip
    assert time.monotonic() - started < 30
    assert completed.returncode == 2
    assert completed.stderr.startswith(
        f"ose-marl: error: cannot reach a Ray cluster at 127.0.0.1:{port}"
    )
    assert completed.stderr.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_without_ray_the_backend_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a)
    )
    status = main(["experiment", *FLAGS, "--backend", "ray", "--out", str(tmp_path / "out")])
    assert status == 2
    assert capsys.readouterr().err == (
        "ose-marl: error: --backend ray needs Ray, which is not installed: "
        "pip install 'ose-marl[ray]'\n"
    )


def test_address_needs_the_ray_backend(tmp_path, capsys):
    assert main(["experiment", *FLAGS, "--address", "auto", "--out", str(tmp_path)]) == 2
    assert "--address needs --backend ray" in capsys.readouterr().err


# -- a private instance -------------------------------------------------------------------------


def test_private_instance_gives_identical_files_on_127_0_0_1_and_leaves_nothing(
    reference, tmp_path
):
    import ray

    temp = Path("/tmp") / f"ose-ray-test-{os.getpid()}"  # short: Ray's socket paths
    temp.mkdir()
    seen = {}

    def look():
        seen["gcs"] = ray.get_runtime_context().gcs_address
        seen["listening"] = listening_addresses(ray_processes(os.getpid()))

    backend = Watched(RayBackend(2, temp_dir=temp), after_first=look)
    result = run_experiment(CONFIGS, RUNS, out=tmp_path, backend=backend, progress=False)
    assert same_files(tmp_path, reference)
    assert result.summary["config"].to_list() == ["Q(lambda)", "OSE-Q(lambda) p=3"]
    assert backend.statuses == ["compiling on 127.0.0.1", "runs"]
    assert seen["gcs"].startswith("127.0.0.1:")
    assert seen["listening"] and seen["listening"] <= {"127.0.0.1"}, seen["listening"]
    assert not ray.is_initialized()
    assert list(temp.iterdir()) == []  # Ray's files are removed with the instance
    temp.rmdir()


def test_a_held_backend_with_a_sample_loads_the_kernel_in_every_worker_first():
    """Regression: ``scaling --backend ray`` timed its first configuration with the workers'
    start-up (~1.8 s of 1.9 s on an idle 2-core machine): held with a sample task, every worker
    process has imported the engine and loaded its kernel before the block's first run, and
    without one (before, always) none has. Fails on main ac145b0 (held takes no sample)."""
    from ose_marl.running.tasks import Task

    temp = Path(tempfile.mkdtemp(prefix="ose-ray-warm-", dir="/tmp"))  # short: socket paths

    def kernel_in_worker():
        import sys
        import time

        time.sleep(1.0)  # the probes run at once, one per worker process
        engine = sys.modules.get("ose_marl.learning.engine")
        loaded = engine is not None and bool(engine._run_range.signatures)
        return os.getpid(), loaded

    def probe_workers(backend):
        import ray

        probe = ray.remote(num_cpus=1)(kernel_in_worker)
        return sorted(ray.get([probe.remote() for _ in range(2)]))

    sample = Task(0, CONFIGS[1], 0, 1, "fast")
    backend = RayBackend(2, temp_dir=temp)
    try:
        with backend.held(start=True):  # started: its workers, but no engine in them
            cold = probe_workers(backend)
            with backend.held(start=True, sample=sample):
                warm = probe_workers(backend)
                statuses = []
                backend.run([sample], lambda result: None, statuses.append)
        assert list(temp.iterdir()) == []  # Ray's files are removed with the instance
    finally:
        shutil.rmtree(temp, ignore_errors=True)
    assert len({pid for pid, _ in cold}) == 2 and [loaded for _, loaded in cold] == [False] * 2
    assert len({pid for pid, _ in warm}) == 2 and [loaded for _, loaded in warm] == [True] * 2
    assert statuses == ["runs"]  # compiled and checked already: not again in the first run


# -- a two-node cluster -------------------------------------------------------------------------


def test_cli_on_a_two_node_cluster_gives_identical_files(cluster, reference, tmp_path):
    out = tmp_path / "out"
    completed = run_cli("experiment", *FLAGS, "--backend", "ray", "--address", cluster.address,
                        "--out", str(out))  # fmt: skip
    assert completed.returncode == 0, completed.stderr
    assert same_files(out, reference)
    assert cluster.alive_nodes() == 2  # the cluster keeps running


def test_every_node_compiles_once_before_the_tasks(cluster, reference, tmp_path):
    backend = Watched(RayBackend(address=cluster.address))
    run_experiment(CONFIGS, RUNS, out=tmp_path, backend=backend, progress=False)
    assert same_files(tmp_path, reference)
    compiling = [s for s in backend.statuses if s.startswith("compiling on ")]
    first_two = {status.removeprefix("compiling on ") for status in compiling[:2]}
    assert len(first_two) == 2 and all(name.startswith("127.0.0.1 #") for name in first_two)
    assert backend.statuses[-1] == "runs"
    assert len(compiling) == 3  # both nodes, then the one still compiling


def test_a_killed_worker_is_retried_and_the_files_are_identical(cluster, reference, tmp_path):
    killed = []

    def kill_a_busy_worker():
        deadline = time.monotonic() + 20
        while not killed and time.monotonic() < deadline:
            busy = cluster.task_workers()
            if busy:
                os.kill(busy[0], signal.SIGKILL)
                killed.append(busy[0])
            time.sleep(0.05)

    backend = Watched(RayBackend(address=cluster.address), after_first=kill_a_busy_worker)
    run_experiment(CONFIGS, RUNS, out=tmp_path, backend=backend, engine="pettingzoo",
                   progress=False)  # fmt: skip
    assert killed, "no worker was running a task"
    assert same_files(tmp_path, reference)


def test_resume_after_the_driver_is_killed(cluster, reference, tmp_path):
    out = tmp_path / "out"
    command = [sys.executable, "-m", "ose_marl", "experiment", *FLAGS, "--engine", "pettingzoo",
               "--backend", "ray", "--address", cluster.address, "--out", str(out)]  # fmt: skip
    driver = subprocess.Popen(command, env={**os.environ, **RAY_ENV}, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while not list((out / "configs").glob("*.parquet")) and time.monotonic() < deadline:
            assert driver.poll() is None, "the experiment finished before it could be killed"
            time.sleep(0.1)
        driver.kill()
    finally:
        driver.kill()
        driver.wait(timeout=30)
    assert list((out / "configs").glob("*.parquet"))
    assert not (out / "episodes.parquet").exists()
    completed = run_cli("experiment", *FLAGS, "--engine", "pettingzoo", "--backend", "ray",
                        "--address", cluster.address, "--out", str(out), "--resume")  # fmt: skip
    assert completed.returncode == 0, completed.stderr
    assert same_files(out, reference)


def test_ctrl_c_cancels_the_outstanding_tasks_and_keeps_finished_configurations(cluster, tmp_path):
    def interrupt():
        raise KeyboardInterrupt

    backend = Watched(RayBackend(address=cluster.address), after_first=interrupt)
    one_run_per_task = {"engine": "pettingzoo"}
    with pytest.raises(ExperimentInterrupted, match="--resume"):
        run_experiment(CONFIGS, RUNS, out=tmp_path, backend=backend, progress=False,
                       **one_run_per_task)  # fmt: skip
    assert not (tmp_path / "episodes.parquet").exists()
    for path in (tmp_path / "configs").glob("*.parquet"):
        assert pl.read_parquet(path).height == RUNS * 30 * 3
    deadline = time.monotonic() + 20
    while cluster.task_workers() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert cluster.task_workers() == []


def test_sweep_on_the_cluster_gives_the_local_files(cluster, tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(
        "runs = 3\nbaselines = true\n[base]\nepisodes = 20\nseed = 5\n"
        "[grid]\nelimination.initial_threshold = [8, 16]\n"
    )
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert main(["sweep", str(grid), "--workers", "1", "--out", str(local)]) == 0
    completed = run_cli("sweep", str(grid), "--backend", "ray", "--address", cluster.address,
                        "--out", str(remote))  # fmt: skip
    assert completed.returncode == 0, completed.stderr
    assert same_files(remote, {name: (local / name).read_bytes() for name in FILES})
    assert pl.read_parquet(remote / "summary.parquet").height == 3


def test_a_killed_node_is_replaced_and_the_files_are_identical(cluster, reference, tmp_path):
    """Last of the cluster's tests: its second node stays dead."""
    killed = []

    def kill_the_second_node():
        killed.append(cluster.raylet_pid(1))
        os.kill(killed[0], signal.SIGKILL)

    backend = Watched(RayBackend(address=cluster.address), after_first=kill_the_second_node)
    run_experiment(CONFIGS, RUNS, out=tmp_path, backend=backend, engine="pettingzoo",
                   progress=False)  # fmt: skip
    assert killed and cluster.alive_nodes() == 1
    assert same_files(tmp_path, reference)


#: ``ose-marl`` whose Ray backends give up on an unreachable head node after
#: :data:`TEST_LOST_AFTER` seconds instead of the 30 s a user gets (the test waits it out).
SHORT_WATCHDOG_CLI = (
    "import sys; from ose_marl.running.ray_backend import RayBackend; "
    "RayBackend.__init__.__kwdefaults__['lost_after'] = {lost_after}; "
    "from ose_marl.cli import main; sys.exit(main())"
)
TEST_LOST_AFTER = 6.0


def test_a_cluster_that_goes_away_ends_the_command_with_one_line(tmp_path):
    doomed = LocalCluster(1)
    out = tmp_path / "out"
    launcher = SHORT_WATCHDOG_CLI.format(lost_after=TEST_LOST_AFTER)
    command = [sys.executable, "-c", launcher, "experiment", *FLAGS, "--runs", "12",
               "--engine", "pettingzoo", "--backend", "ray", "--address", doomed.address,
               "--out", str(out)]  # fmt: skip
    try:
        driver = subprocess.Popen(
            command, env={**os.environ, **RAY_ENV}, stderr=subprocess.PIPE, text=True
        )
        deadline = time.monotonic() + 240
        while not list((out / "configs").glob("*.parquet")) and time.monotonic() < deadline:
            time.sleep(0.1)
        doomed.kill_everything()
        killed_at = time.monotonic()
        _, stderr = driver.communicate(timeout=120)
    finally:
        doomed.stop()
    # the watchdog's seconds, not Ray's own 60 s or more
    assert time.monotonic() - killed_at < TEST_LOST_AFTER + 30
    assert driver.returncode == 2
    last = stderr.splitlines()[-1]
    assert last.startswith(f"ose-marl: error: the Ray cluster at {doomed.address} went away"), last
    silent = int(re.search(r"has not answered for (\d+) s", last)[1])
    assert TEST_LOST_AFTER <= silent < LOST_AFTER, last
    assert "Traceback" not in stderr  # at most Ray's own log lines before ours
    for path in (out / "configs").glob("*.parquet"):
        assert pl.read_parquet(path).height == 12 * 30 * 3
    assert not (out / "episodes.parquet").exists()
