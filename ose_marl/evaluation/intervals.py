"""How a study's numbers are estimated: one :class:`Statistics` value (docs/semantics.md#metrics and
4.1).

A command builds it once from its flags and hands it whole to everything that estimates: the
summary (:func:`ose_marl.evaluation.summary.summarize`), the reports and the experiment recordings,
so an interval in a recording has the summary's confidence level, resamples and seed.

The estimators (Wilson for a proportion, the percentile bootstrap for everything else) load
numpy and scipy when first called, so that the command line builds a ``Statistics`` from its
flags without loading either.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

#: Defaults (docs/semantics.md#intervals): the window W of the excess metric in episodes, one
#: confidence level per table, the percentile bootstrap's resamples and its generator's seed (fixed:
#: the same input always gives the same interval), and the convergence band max(rel_tol y_c,
#: abs_tol) (docs/semantics.md#metrics).
WINDOW = 50
CONFIDENCE = 0.9
RESAMPLES = 2000
BOOTSTRAP_SEED = 2014
REL_TOL = 0.05
ABS_TOL = 1.0
#: Bounds past which a value only costs time or memory; far beyond any use.
MAX_WINDOW = 1_000_000
MAX_RESAMPLES = 1_000_000
MAX_SEED = 2**63 - 1


def minimum_resamples(confidence: float) -> int:
    """The fewest resamples of a percentile bootstrap at ``confidence`` whose interval has a
    resample beyond each of its bounds: R (1 - confidence) / 2 >= 1 (20 at 0.9, 40 at 0.95).
    Fewer put a bound on the most extreme resample, and one resample gives a zero-width
    interval."""
    # A hair below, so that 2 / (1 - 0.9) = 20.000000000000004 gives 20.
    return max(2, math.ceil(2 / (1 - confidence) - 1e-9))


@dataclass(frozen=True)
class Statistics:
    """The estimation settings of a study, validated once.

    >>> Statistics(confidence=0.95).confidence
    0.95
    >>> Statistics(confidence=1.5)
    Traceback (most recent call last):
    ...
    ValueError: statistics.confidence=1.5 is out of range: must be in (0, 1)
    """

    window: int = WINDOW
    """Episodes 1..W over which the excess steps are averaged."""
    confidence: float = CONFIDENCE
    """Confidence level of every interval."""
    rel_tol: float = REL_TOL
    """Relative band of the convergence episode."""
    abs_tol: float = ABS_TOL
    """Absolute band of the convergence episode, in steps."""
    resamples: int = RESAMPLES
    """Resamples of the percentile bootstrap."""
    seed: int = BOOTSTRAP_SEED
    """Seed of the bootstrap's generator."""

    def __post_init__(self) -> None:
        _integer("window", self.window, 1, MAX_WINDOW)
        _integer("resamples", self.resamples, 1, MAX_RESAMPLES)
        _integer("seed", self.seed, 0, MAX_SEED)
        if not _number(self.confidence) or not 0 < self.confidence < 1:
            _fail("confidence", self.confidence, "in (0, 1)")
        least = minimum_resamples(self.confidence)
        if self.resamples < least:
            _fail(
                "resamples",
                self.resamples,
                f"at least {least} at confidence {self.confidence:g}, so that every interval "
                "has a resample beyond each bound (fewer give a bound on the extreme, and 1 a "
                "zero-width interval)",
            )
        for name in ("rel_tol", "abs_tol"):
            value = getattr(self, name)
            if not _number(value) or not 0 <= value < math.inf:
                _fail(name, value, "a number >= 0")

    @property
    def tolerances(self) -> dict[str, float]:
        """``rel_tol`` and ``abs_tol``, as keyword arguments."""
        return {"rel_tol": self.rel_tol, "abs_tol": self.abs_tol}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _integer(name: str, value: Any, low: int, high: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        _fail(name, value, f"an integer in [{low}, {high}]")


def _fail(name: str, value: Any, allowed: str) -> None:
    raise ValueError(f"statistics.{name}={value!r} is out of range: must be {allowed}")


#: Resamples evaluated at once (bounds the bootstrap's memory).
_BATCH = 500


#: Multiply-adds of a matrix product that OpenBLAS (numpy's) computes on the calling thread
#: (65536 x its GEMM_MULTITHREAD_THRESHOLD of 4). The convergence interval's products of 500
#: resamples are larger, and spread over every core their threads' start and spin cost several
#: times the CPU of the arithmetic (docs/performance.md), so they are split into blocks this
#: small. The sums are whole numbers, so the result does not depend on how the product is split.
_ONE_THREAD_PRODUCT = 65536 * 4


def one_thread_product(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``left @ right`` (2-D) in blocks of ``left``'s rows small enough that OpenBLAS computes
    each on the calling thread (:data:`_ONE_THREAD_PRODUCT`): a bootstrap's resampled means,
    many small products whose threads would cost several times their arithmetic. Of whole
    numbers (the summary's sums, a recording's steps) every product is exact, so the split
    changes no value; of others the rounding may differ with the block's size (OpenBLAS picks
    its kernels by the matrices' sizes and the CPU).

    >>> import numpy as np
    >>> one_thread_product(np.arange(6.0).reshape(3, 2), np.eye(2)).tolist()
    [[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]]
    """
    import numpy as np

    block = max(1, _ONE_THREAD_PRODUCT // max(1, right.size))
    if len(left) <= block:
        return left @ right
    return np.concatenate(
        [left[first : first + block] @ right for first in range(0, len(left), block)]
    )


def wilson_interval(successes: int, trials: int, *, confidence: float = CONFIDENCE):
    """The Wilson score interval of a binomial proportion, as ``(low, high)``.

    Examples
    --------
    >>> low, high = wilson_interval(8, 10, confidence=0.95)
    >>> round(low, 3), round(high, 3)
    (0.49, 0.943)
    """
    from scipy import stats  # on first use: scipy.stats is slow to import (docs/performance.md)

    interval = stats.binomtest(successes, trials).proportion_ci(confidence, method="wilson")
    return float(interval.low), float(interval.high)


def bootstrap_interval(
    samples: tuple[np.ndarray, ...],
    statistic: Callable[..., np.ndarray],
    *,
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    paired: bool = False,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float] | tuple[None, None]:
    """A percentile-bootstrap interval over observations (runs) of a scalar statistic, its
    generator seeded by ``seed``; ``(None, None)`` with fewer than two observations.

    ``statistic(*samples, axis=-1)`` must be vectorised (reduce the last axis), as
    :func:`scipy.stats.bootstrap` calls it on batches of resamples.
    """
    import numpy as np

    if len(samples[0]) < 2:
        return None, None
    low, high = bootstrap_bounds(
        samples, statistic, confidence=confidence, resamples=resamples, paired=paired,
        rng=np.random.default_rng(seed), batch=_BATCH,
    )  # fmt: skip
    return float(low), float(high)


def bootstrap_bounds(
    samples: tuple[np.ndarray, ...],
    statistic: Callable[..., np.ndarray],
    *,
    confidence: float,
    resamples: int,
    rng: np.random.Generator,
    paired: bool = False,
    batch: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The one percentile bootstrap (:func:`scipy.stats.bootstrap`) behind every interval, the
    summary's and the recordings' (a statistic may be a vector, such as a mean curve): the
    interval's ``(low, high)`` bounds. ``batch``: resamples evaluated at once (bounds memory)."""
    from scipy import stats  # on first use: scipy.stats is slow to import (docs/performance.md)

    result = stats.bootstrap(
        samples,
        statistic,
        n_resamples=resamples,
        batch=batch,
        vectorized=True,
        paired=paired,
        confidence_level=confidence,
        method="percentile",
        rng=rng,
    )
    interval = result.confidence_interval
    return interval.low, interval.high


def mean_interval(values: np.ndarray, **options) -> tuple[float, float] | tuple[None, None]:
    """:func:`bootstrap_interval` of the mean of ``values`` (one per run)."""
    import numpy as np

    return bootstrap_interval((np.asarray(values, dtype=np.float64),), np.mean, **options)


def paired_difference_interval(variant: np.ndarray, baseline: np.ndarray, **options):
    """:func:`bootstrap_interval` of mean(variant - baseline), resampling run indices jointly."""
    import numpy as np

    def mean_difference(x, y, axis=-1):
        return np.mean(x - y, axis=axis)

    samples = (np.asarray(variant, dtype=np.float64), np.asarray(baseline, dtype=np.float64))
    return bootstrap_interval(samples, mean_difference, paired=True, **options)
