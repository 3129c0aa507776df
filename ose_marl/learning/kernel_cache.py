"""The key that makes numba's on-disk cache of the compiled kernels follow every file they inline.

numba tracks only the file that defines a cached function; the engine's kernel
(:mod:`ose_marl.learning.kernel`) and the episode protocol (:mod:`ose_marl.learning.episode`)
inline compiled functions of the modules below, so their sources' hash is part of those
functions' cache keys, and an edit in any of them recompiles instead of reusing stale code.

The modules are read as files, not imported, so that the protocol's module can use this one.
The elimination rules' modules come from their registry (:mod:`ose_marl.elimination_rules`), so
a rule added there is hashed here too.
"""

from __future__ import annotations

import functools
import hashlib
import pickle
from pathlib import Path

from numba.core.caching import FunctionCache, IndexDataCacheFile

from ose_marl.elimination_rules import RULES

_LEARNING = Path(__file__).resolve().parent
_PACKAGE = _LEARNING.parent


def _source(module: str) -> Path:
    """The source file of ``module``, a module of this package, found without importing it."""
    return _PACKAGE.parent.joinpath(*module.split(".")).with_suffix(".py")


#: The source files whose compiled functions the engine's loop and the protocol inline: the
#: world's rule, the generators, the TD kernels, every elimination rule's module (in the
#: registry's order) and their common parameters, the episode protocol, the intrinsics.
INLINED_FILES = (
    _PACKAGE / "envs" / "core.py",
    _LEARNING / "rng.py",
    _LEARNING / "td.py",
    *(_source(rule.module) for rule in RULES),
    _LEARNING / "rules" / "__init__.py",
    _LEARNING / "rules" / "named.py",
    _LEARNING / "episode.py",
    _LEARNING / "intrinsics.py",
)


@functools.cache
def kernel_fingerprint() -> str:
    """A hash of the source files whose compiled functions the engine's loop inlines."""
    digest = hashlib.sha256()
    for path in INLINED_FILES:
        digest.update(path.read_bytes())
    return digest.hexdigest()


class _LenientIndex(IndexDataCacheFile):
    """numba's index of a function's cache entries, read as empty when it cannot be read.

    The index pickles each entry's signature, the classes of the rules' settings among them; an
    index written by another version of ose-marl (an upgrade, another branch of a checkout) may
    name a class this one does not have, and numba's own reading then raises. Its entries are
    stale anyway (numba discards an index whose source stamp differs): read as empty, the
    kernels compile and the index is written afresh.
    """

    def _load_index(self):
        try:
            return super()._load_index()
        except (AttributeError, ImportError, EOFError, pickle.UnpicklingError):
            return {}


def tolerate_stale_index(dispatcher):
    """``dispatcher`` (``numba.njit(cache=True)``) with its cache index read by
    :class:`_LenientIndex`; returns it."""
    cache_file = getattr(dispatcher._cache, "_cache_file", None)
    if type(cache_file) is IndexDataCacheFile:
        cache_file.__class__ = _LenientIndex
    return dispatcher


class FingerprintedCache(FunctionCache):
    """numba's on-disk cache of one function, its key extended by :func:`kernel_fingerprint`,
    its index read by :class:`_LenientIndex`."""

    def __init__(self, py_func):
        super().__init__(py_func)
        self._cache_file.__class__ = _LenientIndex

    def _index_key(self, sig, codegen):
        key = super()._index_key(sig, codegen)
        return (*key[:-1], (*key[-1], kernel_fingerprint()))


def cached_with_fingerprint(dispatcher):
    """``dispatcher`` (``numba.njit`` without ``cache``), cached on disk under a key that
    changes with any of :data:`INLINED_FILES`; returns it."""
    dispatcher._cache = FingerprintedCache(dispatcher.py_func)
    return dispatcher
