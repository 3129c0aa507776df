"""Whether the compiled kernels a command needs are in numba's on-disk cache yet, and the one line
that says so before they compile.

A first run (a cold cache: a new install, a new numba, an edited kernel source) compiles for
a while before its first result; later runs load the compiled code from the cache at once. What
a command needs is a set of kernels (:data:`KERNEL_SETS`): the fast engine's, or the episode
protocol and the environment's that ``train`` and the PettingZoo engine run, each compiled for the
rules its configurations name (:mod:`ose_marl.learning.rules.named`: the paper's OSE, which
``train``, ``table1`` and the baselines share, path-bound elimination, ...). The check reads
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

#: The kernels with the rules among their arguments: one compilation per rule named alone, and
#: one for the combinations (ose_marl.learning.rules.named). The others have one signature each.
PER_RULES = (
    "ose_marl.learning.engine:_run_range",
    "ose_marl.learning.episode:begin_episode",
    "ose_marl.learning.episode:transition",
    "ose_marl.learning.episode:end_episode",
)
#: A rule's kernels: compiled only for configurations that name the rule.
RULE_KERNELS = {
    "ose_marl.learning.rules.dead_end:fill_dead_ends": "dead_end",
    "ose_marl.learning.rules.path_bound:bound_states": "path_bound",
}

#: Seconds each kernel takes to compile on its own (one core of a 2-core AMD EPYC server,
#: numba 0.68, for the paper's OSE; ``benchmarks/bench_startup.py`` measures a whole cold
#: start): the engine's kernel without the protocol's functions, which it compiles only when
#: they are not cached, and transition without fill_dead_ends and bound_states.
COMPILE_SECONDS = {
    "ose_marl.learning.engine:_run_range": 6.5,
    "ose_marl.learning.episode:begin_episode": 0.9,
    "ose_marl.learning.episode:transition": 2.2,
    "ose_marl.learning.episode:end_episode": 1.9,
    "ose_marl.learning.rules.dead_end:fill_dead_ends": 1.6,
    "ose_marl.learning.rules.path_bound:bound_states": 2.3,
    "ose_marl.envs.core:resolve_moves": 1.3,
    "ose_marl.envs.core:step_rewards": 0.3,
}

#: The kernel sets this process has announced (or found cached), with the rules they were
#: for: each is announced once.
_announced: set[tuple[str, object]] = set()


def _dispatcher(name: str):
    module, attribute = name.split(":")
    return getattr(importlib.import_module(module), attribute)


def is_cached(dispatcher, argument=None) -> bool | None:
    """Whether ``dispatcher`` needs no compiling: compiled in this process already, or in numba's
    cache for its source as it is now; with ``argument`` (a numba type), for a signature that
    has an argument of that type (the rules' settings), else for any. None when that cannot be
    told (caching off, or numba's cache laid out otherwise than this reads)."""
    if any(argument is None or argument in signature for signature in dispatcher.overloads):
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
        tuple(key[1:]) == wanted
        and (argument is None or argument in tuple(getattr(key[0], "args", key[0])))
        and os.path.exists(os.path.join(path, data))
        for key, data in index.items()
    )


def _rules_types(eliminations) -> dict[object, object]:
    """The numba types of the compiled rule settings of ``eliminations``
    (:class:`ose_marl.config.EliminationConfig`; none given: the default one), each once, with
    settings of that type."""
    import numba

    from ose_marl.config import EliminationConfig
    from ose_marl.learning.rules import rule_params

    kinds: dict[object, object] = {}
    for item in list(eliminations) or [EliminationConfig()]:
        settings = rule_params(item)
        kinds.setdefault(numba.typeof(settings), settings)
    return kinds


def _named(settings, rule: str) -> bool:
    """Whether the compiled rule settings ``settings`` have ``rule``'s kernels."""
    from ose_marl.learning.rules.named import is_absent

    return not is_absent(getattr(settings, rule))


def to_compile(sets: Iterable[str], eliminations: Iterable[object] = ()) -> list[str]:
    """The dispatchers of the kernel sets ``sets`` that will compile (``module:attribute``, once
    each) for configurations of these ``eliminations`` (:class:`ose_marl.config.EliminationConfig`;
    none: the default one)."""
    return _cold(sets, _rules_types(eliminations))


def _cold(sets: Iterable[str], kinds: dict[object, object]) -> list[str]:
    """:func:`to_compile` for the compiled rule settings' types ``kinds`` (type -> settings)."""
    cold: list[str] = []
    for name in sets:
        _, dispatchers = KERNEL_SETS[name]
        for rules_type, settings in kinds.items():
            if name == "engine" and is_cached(_dispatcher(dispatchers[0]), rules_type) is not False:
                continue  # the kernel links its callees in: cached, it needs none of them
            for entry in dispatchers:
                if entry in RULE_KERNELS and not _named(settings, RULE_KERNELS[entry]):
                    continue  # not called for these rules
                argument = rules_type if entry in PER_RULES else None
                if entry not in cold and is_cached(_dispatcher(entry), argument) is False:
                    cold.append(entry)
    return cold


def about(seconds: float) -> str:
    """A duration as the notice words it: ``a few seconds``, ``about 15 s``, ``about 2 min``."""
    if seconds < 7.5:
        return "a few seconds"
    if seconds < 55:
        return f"about {5 * round(seconds / 5)} s"
    return f"about {max(1, round(seconds / 60))} min"


def compile_notice(sets: Iterable[str], eliminations: Iterable[object] = ()) -> str | None:
    """The line that says what compiles and for about how long, or None if nothing does."""
    return _notice(list(sets), _rules_types(eliminations))


def _notice(sets: list[str], kinds: dict[object, object]) -> str | None:
    """:func:`compile_notice` for the compiled rule settings' types ``kinds`` (type -> settings)."""
    cold = _cold(sets, kinds)
    if not cold:
        return None
    what = KERNEL_SETS[sets[0]][0] if len(sets) == 1 else "the kernels"
    seconds = sum(COMPILE_SECONDS.get(entry, 1.0) for entry in cold)
    return (
        f"ose-marl: compiling {what} (first run only, {about(seconds)}; later runs start at once)"
    )


def announce_compiling(
    sets: Iterable[str], write=None, eliminations: Iterable[object] = ()
) -> bool:
    """Print :func:`compile_notice` of the kernel sets not announced yet in this process for
    these ``eliminations`` (:class:`ose_marl.config.EliminationConfig` of the configurations to
    run; none: the default one), on stderr (or through ``write``, e.g. ``tqdm.write`` beside a
    progress bar); returns whether anything will compile."""
    kinds = _rules_types(eliminations)
    fresh = [(name, kind) for name in dict.fromkeys(sets) for kind in kinds]
    fresh = [item for item in fresh if item not in _announced]
    if not fresh:
        return False
    _announced.update(fresh)
    notice = _notice(
        list(dict.fromkeys(name for name, _ in fresh)),
        {kind: kinds[kind] for _, kind in fresh},
    )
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
