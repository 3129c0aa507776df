"""Path-bound elimination's rate against Q(lambda)'s, pair by pair, and what its bookkeeping costs.

The targets (``bench_floor.PATH_BOUND_TARGETS``): path-bound elimination's Q(lambda) at >= 0.85 of
Q(lambda)'s robot-steps per CPU second on the paper map, >= 0.7 on ``random-100x100-r32-s1``.
A best-of rate per row (``bench_floor.py``) moves by ±10% from one minute to the next on a shared
machine, which is the size of what is measured here; so each pair times Q(lambda), the rule, and
the rule's **bookkeeping alone** one after the other, in an order that rotates from pair to pair,
and the figures are the median of the per-pair ratios with their 10-90% range.

The bookkeeping alone is the rule with ``closed_after`` and ``slack`` at their largest: it keeps
every record (n(s, a), left(s, a), the visits, the walk), reads the allowed mask in every choice
and max, and searches the bound whenever L drops, but no move is ever known closed and no walk is
longer than L + slack, so nothing is eliminated and its robots walk exactly as Q(lambda)'s (the
script checks that the Q tables and per-episode counts are equal before it times anything). Its
ratio is what the rule costs before it changes a single choice: the ceiling of the rule's own.

    python benchmarks/bench_path_bound.py              # 21 pairs; paper map 25 runs x 100 episodes
    python benchmarks/bench_path_bound.py --pairs 41 paper
    python benchmarks/bench_path_bound.py --smoke      # 1 pair on small worlds: keeps it working
"""

from __future__ import annotations

import argparse
import statistics
import time

import numba
import numpy as np
from bench_floor import LARGE, PATH_BOUND_TARGETS
from machine import describe_machine

from ose_marl.config import MAX_CLOSED_AFTER, MAX_CYCLES, TrainConfig
from ose_marl.envs.maps import load_map
from ose_marl.learning.engine import run_batch
from ose_marl.studies.scaling import rung_config

#: The rule, and the rule that never eliminates (see the module docstring).
RULE = {"elimination.enabled": True, "elimination.rule": "path_bound"}
BOOKKEEPING = {
    **RULE,
    "elimination.path_bound.closed_after": MAX_CLOSED_AFTER,
    "elimination.path_bound.slack": MAX_CYCLES,
}
SIDES = ("Q(lambda)", "path-bound", "bookkeeping alone")


def worlds(runs: int, episodes: int, large: str) -> dict[str, tuple[TrainConfig, int]]:
    """name -> (Q(lambda)'s configuration, runs per timed call)."""
    base = TrainConfig().override(
        {"episodes": episodes, "elimination.enabled": False, "learner.algorithm": "q_lambda"}
    )
    world = rung_config(load_map(large), base).override({"episodes": episodes})
    return {"paper": (base, runs), "large": (world, 1)}


def check_same_walks(q_config: TrainConfig, runs: int) -> None:
    """The bookkeeping alone eliminates nothing and learns exactly what Q(lambda) learns."""
    seeds = range(runs)
    plain = run_batch(q_config, seeds, threads=1)
    kept = run_batch(q_config.override(BOOKKEEPING), seeds, threads=1)
    if (kept.eliminated_by != 0).any():
        raise SystemExit("the bookkeeping-alone configuration eliminated states: not comparable")
    if not (np.array_equal(plain.q, kept.q) and np.array_equal(plain.steps, kept.steps)):
        raise SystemExit("the bookkeeping-alone configuration walked otherwise than Q(lambda)")


def rate(config: TrainConfig, runs: int) -> float:
    """M robot-steps per CPU second of one call of the engine."""
    started = time.process_time()
    steps = int(run_batch(config, range(runs), threads=1, keep_tables=False).steps.sum())
    return steps / max(time.process_time() - started, 1e-9) / 1e6


def spread(ratios: list[float]) -> str:
    """``'0.802 [0.713, 0.871]'``: the median and the 10-90% range."""
    ordered = sorted(ratios)
    tail = len(ordered) // 10
    return f"{statistics.median(ordered):.3f} [{ordered[tail]:.3f}, {ordered[-1 - tail]:.3f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("worlds", nargs="*", help="paper, large (default: both)")
    parser.add_argument("--pairs", type=int, default=21, help="rounds of the three, alternated")
    parser.add_argument("--runs", type=int, default=25, help="paper-map runs per timed call")
    parser.add_argument("--smoke", action="store_true", help="one round on small worlds (CI)")
    args = parser.parse_args()
    unknown = sorted(set(args.worlds) - {"paper", "large"})
    if unknown:
        parser.error(f"unknown world(s) {unknown}: choose from paper, large")
    runs, episodes, pairs = (2, 5, 1) if args.smoke else (args.runs, 100, args.pairs)
    large = "open-20x20-r10-s0" if args.smoke else LARGE
    numba.set_num_threads(1)
    table = worlds(runs, episodes, large)
    print(f"machine: {describe_machine()}")
    print(
        f"paper map {runs} runs x {episodes} episodes per call, large world {large} one run; "
        f"one thread, {pairs} round(s) of {', '.join(SIDES)}, the order rotating"
    )
    targets = dict(zip(("paper", "large"), PATH_BOUND_TARGETS, strict=True))
    for name in args.worlds or list(table):
        q_config, calls = table[name]
        check_same_walks(q_config, min(calls, 4))
        configs = (q_config, q_config.override(RULE), q_config.override(BOOKKEEPING))
        for config in configs:
            rate(config, calls)  # compile or load before timing
        rule_ratios, bookkeeping_ratios = [], []
        for k in range(pairs):
            order = [(k + j) % 3 for j in range(3)]
            rates = [0.0, 0.0, 0.0]
            for side in order:
                rates[side] = rate(configs[side], calls)
            rule_ratios.append(rates[1] / rates[0])
            bookkeeping_ratios.append(rates[2] / rates[0])
        print(
            f"{name}: path-bound / Q(lambda) {spread(rule_ratios)} (target >= {targets[name]}); "
            f"bookkeeping alone / Q(lambda) {spread(bookkeeping_ratios)}",
            flush=True,
        )


if __name__ == "__main__":
    main()
