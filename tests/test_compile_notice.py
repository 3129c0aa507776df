"""A first run says what it does: with a cold numba cache one line on stderr says what compiles,
for about how long, and that later runs start at once; with a warm one nothing is said."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numba
import pytest

from ose_marl.learning import compiling
from ose_marl.running import backends

NOTICE = "ose-marl: compiling"


ROOT = Path(__file__).resolve().parent.parent


def _train(tmp_path, cache):
    # This checkout's ose_marl, whatever else is installed.
    path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": path}
    command = [sys.executable, "-m", "ose_marl", "train", "--episodes", "1", "--no-record"]
    return subprocess.run(
        [*command, "--out", str(tmp_path / "out"), "--force"],
        capture_output=True, text=True, env=env, timeout=600, check=True,
    )  # fmt: skip


@pytest.mark.slow  # compiles the learners' kernels into a fresh cache
def test_a_cold_cache_is_announced_once_on_stderr_and_a_warm_one_not_at_all(tmp_path):
    cold = _train(tmp_path, tmp_path / "numba-cache")
    lines = [line for line in cold.stderr.splitlines() if line.startswith(NOTICE)]
    assert lines == [
        "ose-marl: compiling the learners' and the environment's kernels (first run only, "
        "about 10 s; later runs start at once)"
    ]
    assert NOTICE not in cold.stdout  # machine-readable output stays clean
    warm = _train(tmp_path, tmp_path / "numba-cache")
    assert NOTICE not in warm.stderr and NOTICE not in warm.stdout


def test_durations_are_worded_as_approximate():
    assert compiling.about(1.6) == "a few seconds"
    assert compiling.about(13.4) == "about 15 s"
    assert compiling.about(95) == "about 2 min"


def test_tasks_name_the_kernels_they_run():
    assert compiling.kernel_sets_of(["fast", "fast"]) == ["engine"]
    assert compiling.kernel_sets_of(["pettingzoo", "fast"]) == ["protocol", "engine"]


def test_a_dispatcher_without_a_disk_cache_cannot_tell():
    @numba.njit
    def uncached(x):
        return x + 1

    assert compiling.is_cached(uncached) is None
    uncached(1)
    assert compiling.is_cached(uncached) is True  # compiled in this process


def test_the_progress_bar_says_compiling_until_the_first_result(monkeypatch):
    monkeypatch.setattr(compiling, "announce_compiling", lambda sets, write=None: True)
    statuses, results = [], []
    tasks = [SimpleNamespace(engine="fast")]
    on_result, compiles = backends._compiling_first(tasks, results.append, statuses.append)
    assert compiles and statuses == ["compiling"]
    on_result("first")
    on_result("second")
    assert statuses == ["compiling", "runs"] and results == ["first", "second"]


def test_nothing_is_said_when_nothing_compiles(monkeypatch):
    monkeypatch.setattr(compiling, "announce_compiling", lambda sets, write=None: False)
    statuses, results = [], []
    tasks = [SimpleNamespace(engine="fast")]
    on_result, compiles = backends._compiling_first(tasks, results.append, statuses.append)
    assert not compiles and statuses == [] and on_result == results.append
