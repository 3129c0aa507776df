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
from pathlib import Path

from numba.core.caching import FunctionCache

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


class FingerprintedCache(FunctionCache):
    """numba's on-disk cache of one function, its key extended by :func:`kernel_fingerprint`."""

    def _index_key(self, sig, codegen):
        key = super()._index_key(sig, codegen)
        return (*key[:-1], (*key[-1], kernel_fingerprint()))


def cached_with_fingerprint(dispatcher):
    """``dispatcher`` (``numba.njit`` without ``cache``), cached on disk under a key that
    changes with any of :data:`INLINED_FILES`; returns it."""
    dispatcher._cache = FingerprintedCache(dispatcher.py_func)
    return dispatcher
