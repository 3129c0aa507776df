"""What a study will cost, estimated before it runs: an upper bound of its time and its memory.

Every study passes through :func:`ose_marl.studies.runner.run_study`, which estimates the phases
it declares up front (:func:`estimate`), refuses a study estimated to take longer than
:data:`TIME_LIMIT` unless told ``yes`` (``--yes``), and prints the estimate on stderr (one line)
before the runs start. Memory beyond what this machine has left is refused whatever ``yes``
says (:func:`ose_marl.running.experiments.check_memory_of`): it could only fail.

The time is a budget of work over a rate: every robot's every step up to ``max_cycles``
(an episode ends early once every robot has reached a goal, so real runs take less) and, per
robot and episode, one pass over the map's cells (OSE's sweep, dead-end filling), at
:data:`RATES` units per second on each worker, a rate below what the engines measure
(docs/performance.md). It is an upper bound, not a forecast.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ose_marl.config import TrainConfig
from ose_marl.learning.memory import format_bytes

#: Units of work (a robot's step, or one cell of a robot's end-of-episode pass) per second on
#: one worker, per engine: a fifth of the fast engine's 4.2 M robot-steps/s on one thread and
#: under half the PettingZoo loop's 66,500 (docs/performance.md; on a loaded 2-core machine the
#: loop made 35,000 on the paper map and 13,000 on a 200 x 200 world of 16 robots, whose cell
#: passes the units count), so that the time is an upper bound.
RATES = {"fast": 800_000.0, "pettingzoo": 25_000.0}
#: A study estimated to take longer than this (seconds) is refused unless ``yes``.
TIME_LIMIT = 24 * 3600.0


@dataclass(frozen=True)
class Estimate:
    """An upper bound of a study's runs: ``work`` units at ``rate`` per second on each of
    ``workers`` workers, ``seconds`` in all; ``memory``: the bytes of its largest phase."""

    work: float
    rate: float
    workers: int
    seconds: float
    memory: float

    def line(self) -> str:
        """The one line the command prints."""
        return (
            f"estimate: at most {duration(self.seconds)} of runs and {format_bytes(self.memory)} "
            f"of memory (an upper bound: {self.work:.3g} robot-steps and cells swept, at "
            f"{self.rate:.3g} per second on each of {self.workers} worker(s); episodes that "
            "end early take less)"
        )


def config_work(config: TrainConfig) -> float:
    """One run's units of work: every robot's every step up to ``max_cycles`` in each episode,
    and one pass over the cells per robot and episode."""
    world = config.map
    per_episode = config.max_cycles + world.height * world.width
    return float(config.episodes) * world.n_robots * per_episode


def estimate(
    phases: Sequence[Sequence[TrainConfig]],
    runs: int,
    workers: int,
    engine: str,
    keep_eliminations: bool = False,
) -> Estimate:
    """The :class:`Estimate` of phases (each its configurations) of ``runs`` runs each, run one
    phase after another on ``workers`` workers with ``engine``."""
    work = sum(runs * config_work(config) for configs in phases for config in configs)
    tasks = max(runs * len(configs) for configs in phases)
    used = max(1, min(workers, tasks))
    rate = RATES.get(engine, min(RATES.values()))
    memory = max(
        sum(_memory_parts(list(configs), runs, used, keep_eliminations).values())
        for configs in phases
    )
    return Estimate(work, rate, used, work / (rate * used), memory)


def check_estimate(estimate: Estimate, *, yes: bool, limit: float = TIME_LIMIT) -> None:
    """Refuse a study whose estimate is over ``limit`` seconds, unless ``yes``: one line naming
    the estimate, the limit and what to do."""
    if estimate.seconds > limit and not yes:
        raise ValueError(
            f"this study may take up to {duration(estimate.seconds)}, more than the "
            f"{duration(limit)} that ose-marl runs without asking ({estimate.work:.3g} "
            f"robot-steps and cells swept at {estimate.rate:.3g} per second on each of "
            f"{estimate.workers} worker(s), an upper bound): pass --yes to run it anyway, or "
            "use fewer --runs, episodes or maps, or smaller maps"
        )


def duration(seconds: float) -> str:
    """``90`` -> ``'1.5 min'``; seconds, minutes, hours or (from two days) days, two
    significant figures."""
    for unit, size, least in (("days", 86400.0, 2), ("h", 3600.0, 1), ("min", 60.0, 1)):
        if seconds >= least * size:
            return f"{seconds / size:.2g} {unit}"
    return f"{seconds:.2g} s"


def _memory_parts(*args):
    """:func:`ose_marl.running.experiments.memory_parts`, imported when a study is estimated: the
    command line reads :data:`TIME_LIMIT` from here without loading the experiments."""
    from ose_marl.running.experiments import memory_parts

    return memory_parts(*args)
