"""Every study resumes after a real kill, and runs on Ray, with the files of an uninterrupted local
run (issue 18, "Done when").

One tiny invocation per study. Its uninterrupted run (in this process) is the reference; a
second one runs in a subprocess that is SIGKILLed as soon as its first configuration's file
appears, and is then resumed here with ``--resume``; a third runs on a private Ray instance
(one head node on 127.0.0.1, shared by every study of the module, stopped whatever happens).

Files compared byte for byte: every file of the output folder, but for the wall-second texts
that a re-run measures anew, which are masked first: the ``wall_seconds`` column of
``scaling.parquet`` and ``deadends.parquet``, the ``measures.json`` times (only their labels are
compared), and the wall seconds that ``ablation.md``, ``scaling.md`` and ``deadends.md`` print.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest

from ose_marl.cli import main
from ose_marl.running.folders import LOCK_FILE

pytestmark = pytest.mark.slow

GRID = """\
runs = 2
baselines = true
[base]
episodes = 4
map = "corridor"
[grid]
elimination.initial_threshold = [4, 8, 16, 32]
"""
TINY = ["--episodes", "4", "--map", "corridor"]
#: Each study's command, small: a few configurations of a few episodes on tiny maps.
STUDIES = {
    "experiment": ["experiment", "--runs", "2", *TINY, "--algorithms", "q_lambda",
                   "--elimination-starts", "none,1,2,3,4"],
    # Eleven episodes: table1's p = 1..11 each eliminate (fewer are refused).
    "table1": ["table1", "--runs", "2", "--episodes", "11", "--map", "corridor"],
    "sweep": ["sweep", "{grid}"],
    "ablation": ["ablation", "--runs", "2", *TINY, "--start", "2", "--readings", "spec,visited",
                 "--initial-thresholds", "8", "--threshold-warmups", "0"],
    "scaling": ["scaling", "--runs", "2", "--ladder", "corridor,open-4x4-r1-s0", "--reading",
                "spec"],
    "deadends": ["deadends", "--runs", "2", "--ladder", "open-4x4-r1-s0"],
    "rules": ["rules", "--runs", "2", "--ladder", "open-4x4-r1-s0"],
}  # fmt: skip
#: The wall seconds a report prints (masked before the comparison).
WALL_TEXTS = (
    (re.compile(r"\d+ s (wall|of runs)"), r"_ s \1"),
    # The tables' wall column: the last number of a row, or the one before a verdict.
    (re.compile(r"(\s)\d+(\s*(helps|hurts|no effect shown)?)$", re.MULTILINE), r"\1_\2"),
)
WALL_REPORTS = ("ablation.md", "scaling.md", "deadends.md", "rules.md")


def argv(study: str, grid: Path, out: Path, *more: str) -> list[str]:
    words = [word.format(grid=grid) for word in STUDIES[study]]
    return [*words, "--workers", "1", "--out", str(out), *more]


def comparable(out: Path) -> dict[str, bytes]:
    """Every file of a study's folder, its wall-second texts masked (module docstring)."""
    files = {}
    for path in sorted(out.rglob("*")):
        name = str(path.relative_to(out))
        if not path.is_file() or path.name == LOCK_FILE:
            continue
        data = path.read_bytes()
        if path.name == "measures.json":
            data = json.dumps(sorted(json.loads(data))).encode()
        elif path.name in WALL_REPORTS:
            text = data.decode()
            for pattern, replacement in WALL_TEXTS:
                text = pattern.sub(replacement, text)
            data = text.encode()
        elif path.suffix == ".parquet":
            frame = pl.read_parquet(path)
            if "wall_seconds" in frame.columns:
                buffer = io.BytesIO()
                frame.drop("wall_seconds").write_ipc(buffer)
                data = buffer.getvalue()
        files[name] = data
    return files


def differing(ours: dict[str, bytes], reference: dict[str, bytes]) -> list[str]:
    """The files that differ, or are in only one of the two."""
    return sorted(name for name in {*ours, *reference} if ours.get(name) != reference.get(name))


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("grid") / "grid.toml"
    path.write_text(GRID)
    return path


#: What each study's uninterrupted run printed, and its folder (filled by ``references``).
PRINTED: dict[str, tuple[str, Path]] = {}


@pytest.fixture(scope="module")
def references(tmp_path_factory, grid):
    """Each study's uninterrupted local run, made once: study -> its comparable files."""
    made: dict[str, dict[str, bytes]] = {}

    def reference(study: str) -> dict[str, bytes]:
        if study not in made:
            out = tmp_path_factory.mktemp(f"{study}-whole") / "out"
            with contextlib.redirect_stdout(io.StringIO()) as printed:
                assert main(argv(study, grid, out)) == 0
            made[study], PRINTED[study] = comparable(out), (printed.getvalue(), out)
        return made[study]

    return reference


def test_the_deadends_command_prints_its_table(references):
    references("deadends")
    printed, out = PRINTED["deadends"]
    assert "open-4x4-r1-s0" in printed and "dead_end-k3" in printed
    assert f"wrote {out}/: deadends.parquet" in printed


def kill_after_the_first_configuration(command: list[str], out: Path) -> None:
    """Run ``command`` in a subprocess and SIGKILL it once a configuration's file is saved."""
    process = subprocess.Popen(
        [sys.executable, "-m", "ose_marl", *command],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "CI": "true"},
    )
    try:
        deadline = time.monotonic() + 300
        while not any(out.rglob("configs/*.parquet")):
            assert process.poll() is None, process.stderr.read().decode()
            assert time.monotonic() < deadline, "no configuration saved within 300 s"
            time.sleep(0.01)
        # The rest of a study (its other configurations, summary and report) takes far longer
        # than this poll: the kill lands mid-study (checked below).
        process.send_signal(signal.SIGKILL)
    finally:
        if process.poll() is None:
            process.kill()
        process.wait()
        process.stderr.close()
    assert process.returncode == -signal.SIGKILL, "the study ended before it was killed"


@pytest.mark.parametrize("study", list(STUDIES))
def test_a_study_killed_mid_way_resumes_with_the_files_of_an_uninterrupted_run(
    study, grid, references, tmp_path, capsys
):
    out = tmp_path / "out"
    kill_after_the_first_configuration(argv(study, grid, out), out)
    reference = references(study)
    killed = comparable(out)
    assert killed != reference  # killed mid-study: files are missing
    assert main(argv(study, grid, out, "--resume")) == 0
    # The killed process's lock is taken over, and said so once.
    assert capsys.readouterr().err.count("note: took over the lock of process") == 1
    assert differing(comparable(out), reference) == []


@pytest.fixture(scope="module")
def ray_head():
    """One private Ray head node on 127.0.0.1 for every study of the module, stopped (and its
    processes checked gone) whatever happens."""
    pytest.importorskip("ray", reason="the Ray backend is an extra: pip install 'ose-marl[ray]'")
    from ray_cluster import (
        RAY_ENV,
        LocalCluster,
        set_subreaper,
        wait_until_ray_is_gone,
    )

    patch = pytest.MonkeyPatch()
    for name, value in RAY_ENV.items():
        patch.setenv(name, value)
    set_subreaper(True)
    cluster = None
    try:
        cluster = LocalCluster(1)
        yield cluster
    finally:
        import ray

        ray.shutdown()
        if cluster is not None:
            cluster.stop()
        left = wait_until_ray_is_gone()
        set_subreaper(False)
        patch.undo()
        assert not left, f"Ray processes left behind: {left}"


@pytest.fixture(scope="module")
def ray_backend(ray_head):
    """One driver connection to the head for every study (so that Ray's workers, started once,
    serve them all), made as ``--backend ray --address`` makes it."""
    from ose_marl.running.backends import make_backend

    backend = make_backend("ray", workers=1, address=ray_head.address)
    with backend.held(start=True):
        yield backend


@pytest.mark.parametrize("study", list(STUDIES))
def test_a_study_on_ray_writes_the_files_of_a_local_run(study, grid, references, ray_head,
                                                        ray_backend, tmp_path, monkeypatch):  # fmt: skip
    from ose_marl.cli import options

    made = []

    def held_backend(name, *, workers=None, address=None):
        made.append((name, workers, address))
        return ray_backend

    monkeypatch.setattr(options, "make_backend", held_backend)
    out = tmp_path / "out"
    ray = ["--backend", "ray", "--address", ray_head.address]
    assert main(argv(study, grid, out, *ray)) == 0
    assert made == [("ray", 1, ray_head.address)]
    assert differing(comparable(out), references(study)) == []
