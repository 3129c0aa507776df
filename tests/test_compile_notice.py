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

from ose_marl.config import TrainConfig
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
        "a few seconds; later runs start at once)"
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
    # For a signature with an argument of a type: int64 compiled here, float64 not.
    assert compiling.is_cached(uncached, numba.int64) is True
    assert compiling.is_cached(uncached, numba.float64) is None


# In a fresh interpreter and cache: what compiles for configurations naming these rules.
RULES_SCRIPT = """
import json, sys
from ose_marl.config import TrainConfig
from ose_marl.learning.compiling import to_compile
from ose_marl.learning.engine import _run_range, run_batch
from ose_marl.learning.rules.dead_end import fill_dead_ends
from ose_marl.learning.rules.path_bound import bound_states
seen = {}
for rule, enabled in (("ose", False), ("ose", True), ("path_bound", True)):
    config = TrainConfig().override({"episodes": 2, "elimination.rule": rule,
                                     "elimination.enabled": enabled})
    before = to_compile(["engine"], [config.elimination])
    run_batch(config, [0], threads=1, keep_tables=False)
    seen[f"{rule} {enabled}"] = {
        "to_compile": before, "kernels": len(_run_range.signatures),
        "fill_dead_ends": len(fill_dead_ends.signatures),
        "bound_states": len(bound_states.signatures),
    }
print(json.dumps(seen))
"""


#: The episode protocol's functions, compiled for each set of named rules.
PROTOCOL = ("begin_episode", "transition", "end_episode")


@pytest.mark.slow  # compiles the engine's kernel twice into a fresh cache
def test_a_configuration_compiles_the_kernels_of_the_rules_it_names_only(tmp_path):
    import json

    path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": path}
    done = subprocess.run(
        [sys.executable, "-c", RULES_SCRIPT],
        capture_output=True, text=True, env=env, timeout=600, check=True,
    )  # fmt: skip
    seen = json.loads(done.stdout)
    engine = "ose_marl.learning.engine:_run_range"
    # The paper's OSE: neither rule of ose-marl's own is compiled, and its baseline (elimination
    # off) shares the kernel.
    assert seen["ose False"]["to_compile"][0] == engine
    assert "ose_marl.learning.rules.dead_end:fill_dead_ends" not in seen["ose False"]["to_compile"]
    assert seen["ose False"] == {**seen["ose False"], "kernels": 1, "fill_dead_ends": 0}
    assert seen["ose False"]["bound_states"] == 0
    assert seen["ose True"] == {
        "to_compile": [],
        "kernels": 1,
        "fill_dead_ends": 0,
        "bound_states": 0,
    }
    # Path-bound elimination: a kernel of its own, with bound_states and without the fill.
    protocol = [f"ose_marl.learning.episode:{name}" for name in PROTOCOL]
    assert seen["path_bound True"]["to_compile"] == [
        engine,
        *protocol,
        "ose_marl.learning.rules.path_bound:bound_states",
    ]
    assert seen["path_bound True"]["kernels"] == 2
    assert seen["path_bound True"]["bound_states"] == 1
    assert seen["path_bound True"]["fill_dead_ends"] == 0


def test_the_progress_bar_says_compiling_until_the_first_result(monkeypatch):
    monkeypatch.setattr(
        compiling, "announce_compiling", lambda sets, write=None, eliminations=(): True
    )
    statuses, results = [], []
    tasks = [SimpleNamespace(engine="fast", config=TrainConfig())]
    on_result, compiles = backends._compiling_first(tasks, results.append, statuses.append)
    assert compiles and statuses == ["compiling"]
    on_result("first")
    on_result("second")
    assert statuses == ["compiling", "runs"] and results == ["first", "second"]


def test_nothing_is_said_when_nothing_compiles(monkeypatch):
    monkeypatch.setattr(
        compiling, "announce_compiling", lambda sets, write=None, eliminations=(): False
    )
    statuses, results = [], []
    tasks = [SimpleNamespace(engine="fast", config=TrainConfig())]
    on_result, compiles = backends._compiling_first(tasks, results.append, statuses.append)
    assert not compiles and statuses == [] and on_result == results.append
