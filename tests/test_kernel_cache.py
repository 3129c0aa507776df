"""numba's on-disk cache must serve the compiled kernels to every new process (a CLI run, a
worker, a test's subprocess): a kernel that misses it compiles afresh, ~10 s of CPU or more.

numba keys a cached function by its bytecode and a pickle of its closure variables; a closure
variable that pickles differently in each process (a dispatcher: it carries an id new in every
process) makes every process miss. This happened once (the kernel closed over ``run_one``).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

# In a fresh interpreter: every compiled function with a cache among the modules of ose_marl
# (module attributes and the kernel), and the hash of what numba puts in its cache key.
SCRIPT = """
import hashlib, importlib, json, pkgutil
import numba
from numba.core.serialize import dumps
import ose_marl
names = ["ose_marl.learning.engine", "ose_marl.learning.kernel", "ose_marl.learning.episode", "ose_marl.learning.td", "ose_marl.learning.rules.ose",
         "ose_marl.learning.rules.dead_end", "ose_marl.learning.rng", "ose_marl.learning.intrinsics", "ose_marl.learning.learners",
         "ose_marl.envs.core", "ose_marl.envs.grid"]
found = {}
for name in names:
    module = importlib.import_module(name)
    for attribute, value in vars(module).items():
        if isinstance(value, numba.core.registry.CPUDispatcher) and value._cache is not None:
            found[f"{name}.{attribute}"] = value
keys = {}
for name, dispatcher in sorted(found.items()):
    closure = dispatcher.py_func.__closure__ or ()
    cells = tuple(cell.cell_contents for cell in closure)
    keys[name] = hashlib.sha256(dumps(cells)).hexdigest()
print(json.dumps(keys))
"""


def _cache_keys() -> dict[str, str]:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True, timeout=120
    )
    return json.loads(done.stdout)


def test_every_cached_kernel_has_the_same_cache_key_in_every_process():
    first, second = _cache_keys(), _cache_keys()
    assert "ose_marl.learning.engine._run_range" in first
    assert len(first) >= 10  # the episode protocol's, the TD, OSE and dead-end kernels too
    differing = sorted(name for name in first if first[name] != second.get(name))
    assert differing == [], f"these kernels would compile afresh in every process: {differing}"


def test_the_protocol_is_cached_under_a_key_that_follows_the_files_it_inlines(tmp_path):
    """The episode protocol's functions are compiled on their own and linked into the engine's
    kernel: a cached one that missed an edit of td.py (say) would put stale code into both
    engines. Their key carries the fingerprint of every file they inline."""
    from ose_marl.learning import episode
    from ose_marl.learning.kernel_cache import FingerprintedCache, kernel_fingerprint

    for function in (episode.begin_episode, episode.transition, episode.end_episode):
        assert isinstance(function._cache, FingerprintedCache)
        key = function._cache._index_key((), function.targetctx.codegen())
        assert key[-1][-1] == kernel_fingerprint()


def test_an_index_naming_a_class_this_version_lacks_reads_as_empty(tmp_path, monkeypatch):
    """An index written by another version of ose-marl (an upgrade, another branch) may pickle a
    rule-settings class this one does not have: numba's own reading raises, ours reads nothing
    and the kernels compile afresh."""
    import pickle
    import types

    import numba
    from numba.core.caching import IndexDataCacheFile

    from ose_marl.learning.kernel_cache import FingerprintedCache, _LenientIndex

    module = types.ModuleType("ose_marl_gone")
    monkeypatch.setitem(sys.modules, module.__name__, module)
    gone = type("SettingsGone", (tuple,), {"__module__": module.__name__})
    module.SettingsGone = gone
    stamp = (1.0, 2)
    data = pickle.dumps((stamp, {((gone(),), "magic", ("a", "b")): "kernel-1.nbc"}))
    del module.SettingsGone
    index = tmp_path / "kernel.nbi"
    with open(index, "wb") as file:
        pickle.dump(numba.__version__, file, protocol=-1)
        file.write(data)
    with pytest.raises(AttributeError, match="SettingsGone"):
        IndexDataCacheFile(str(tmp_path), "kernel", stamp)._load_index()
    assert _LenientIndex(str(tmp_path), "kernel", stamp)._load_index() == {}
    # The protocol's caches and the engine's kernel read their index so.
    from ose_marl.learning import episode
    from ose_marl.learning.engine import _run_range

    assert isinstance(episode.transition._cache, FingerprintedCache)
    for dispatcher in (episode.transition, _run_range):
        assert type(dispatcher._cache._cache_file) is _LenientIndex
