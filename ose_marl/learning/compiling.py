"""Whether the compiled kernels a command needs are in numba's on-disk cache yet, and the one line
that says so before they compile.

A first run (a cold cache: a new install, a new numba, an edited kernel source) compiles for
a while before its first result; later runs load the compiled code from the cache at once. What
a command needs is a set of kernels (:data:`KERNEL_SETS`): the fast engine's, or the episode
protocol and the environment's that ``train`` and the PettingZoo engine run. The check reads
numba's small cache index files, compiles nothing and imports only the modules of the kernels
it checks. :func:`announce_compiling` prints one line on stderr when something has to compile
and nothing otherwise.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Iterable

#: What each command's kernels are: name -> (what the notice calls them, the dispatchers as
#: ``module:attribute``). The engine's kernel links in the protocol's three functions, which
#: it compiles too unless ``train`` has already (docs/performance.md#compiling-the-kernels).
KERNEL_SETS = {
    "engine": (
        "the engine's kernels",
        (
            "ose_marl.learning.engine:_run_range",
            "ose_marl.learning.episode:begin_episode",
            "ose_marl.learning.episode:transition",
            "ose_marl.learning.episode:end_episode",
            "ose_marl.learning.rules.dead_end:fill_dead_ends",
            "ose_marl.learning.rules.path_bound:bound_states",
        ),
    ),
    "protocol": (
        "the learners' and the environment's kernels",
        (
            "ose_marl.learning.episode:begin_episode",
            "ose_marl.learning.episode:transition",
            "ose_marl.learning.episode:end_episode",
            "ose_marl.learning.rules.dead_end:fill_dead_ends",
            "ose_marl.learning.rules.path_bound:bound_states",
            "ose_marl.envs.core:resolve_moves",
            "ose_marl.envs.core:step_rewards",
        ),
    ),
}

#: Seconds each kernel takes to compile on its own (one core of a 2-core AMD EPYC server under
#: load, numba 0.68; ``benchmarks/bench_startup.py`` measures a whole cold start): the engine's
#: kernel without the protocol's functions, which it compiles only when they are not cached
#: (8.1 CPU s after ``train`` had compiled them), and transition without fill_dead_ends and
#: bound_states.
COMPILE_SECONDS = {
    "ose_marl.learning.engine:_run_range": 8.0,
    "ose_marl.learning.episode:begin_episode": 0.7,
    "ose_marl.learning.episode:transition": 1.9,
    "ose_marl.learning.episode:end_episode": 1.8,
    "ose_marl.learning.rules.dead_end:fill_dead_ends": 1.7,
    "ose_marl.learning.rules.path_bound:bound_states": 1.0,
    "ose_marl.envs.core:resolve_moves": 1.3,
    "ose_marl.envs.core:step_rewards": 0.3,
}

#: The kernel sets this process has announced (or found cached): each is announced once.
_announced: set[str] = set()


def _dispatcher(name: str):
    module, attribute = name.split(":")
    return getattr(importlib.import_module(module), attribute)


def is_cached(dispatcher) -> bool | None:
    """Whether ``dispatcher`` needs no compiling: compiled in this process already, or in numba's
    cache for its source as it is now (any signature: each kernel has one). None when that
    cannot be told (caching off, or numba's cache laid out otherwise than this reads)."""
    if dispatcher.overloads:
        return True
    cache = getattr(dispatcher, "_cache", None)
    try:
        # The key of every compilation but its signature: the machine, the bytecode, the
        # closure (and, for the protocol, the fingerprint of the files it inlines).
        wanted = cache._index_key((), dispatcher.targetctx.codegen())[1:]
        index = cache._cache_file._load_index()
        path = cache._cache_path
    except Exception:  # NullCache (no caching), or another numba's internals
        return None
    return any(
        tuple(key[1:]) == wanted and os.path.exists(os.path.join(path, data))
        for key, data in index.items()
    )


def to_compile(sets: Iterable[str]) -> list[str]:
    """The dispatchers of the kernel sets ``sets`` that will compile (``module:attribute``)."""
    cold: list[str] = []
    for name in sets:
        _, dispatchers = KERNEL_SETS[name]
        first = dispatchers[0]
        if name == "engine" and is_cached(_dispatcher(first)) is not False:
            continue  # the kernel links its callees in: cached, it needs none of them
        for entry in dispatchers:
            if entry not in cold and is_cached(_dispatcher(entry)) is False:
                cold.append(entry)
    return cold


def about(seconds: float) -> str:
    """A duration as the notice words it: ``a few seconds``, ``about 15 s``, ``about 2 min``."""
    if seconds < 7.5:
        return "a few seconds"
    if seconds < 55:
        return f"about {5 * round(seconds / 5)} s"
    return f"about {max(1, round(seconds / 60))} min"


def compile_notice(sets: Iterable[str]) -> str | None:
    """The line that says what compiles and for about how long, or None if nothing does."""
    sets = list(sets)
    cold = to_compile(sets)
    if not cold:
        return None
    what = KERNEL_SETS[sets[0]][0] if len(sets) == 1 else "the kernels"
    seconds = sum(COMPILE_SECONDS.get(entry, 1.0) for entry in cold)
    return (
        f"ose-marl: compiling {what} (first run only, {about(seconds)}; later runs start at once)"
    )


def announce_compiling(sets: Iterable[str], write=None) -> bool:
    """Print :func:`compile_notice` of the kernel sets not announced yet in this process, on
    stderr (or through ``write``, e.g. ``tqdm.write`` beside a progress bar); returns whether
    anything will compile."""
    sets = [name for name in dict.fromkeys(sets) if name not in _announced]
    if not sets:
        return False
    notice = compile_notice(sets)
    _announced.update(sets)
    if notice is None:
        return False
    if write is None:
        print(notice, file=sys.stderr, flush=True)
    else:
        write(notice)
    return True


def kernel_sets_of(engines: Iterable[str]) -> list[str]:
    """The kernel sets that tasks of these engines (``fast``, ``pettingzoo``) run."""
    return list(dict.fromkeys("engine" if engine == "fast" else "protocol" for engine in engines))
