"""The Table 1 protocol end to end against the kernel alone, in one run (issue 10).

(a) the kernel: :func:`ose_marl.engine.run_batch` of the paper's 14 configurations x ``--runs``
    runs on ``--workers`` threads, in this (warm) process: the work itself;
(b) ``ose-marl table1 --runs R --workers N`` as a fresh process: the interpreter, the imports,
    the runs, the tables, the summary with its bootstrap intervals, the figures and the files.

They alternate ``--repeats`` times, so that both see the same load on a shared machine; the
figure of merit is (b) / (a), wall time, reported for the best pair and as the median of the
ratios. CPU time (this process or the child, all threads) is printed beside it: on a busy
machine it says how much work each side did when wall times say little.

    python benchmarks/bench_protocol.py              # 400 runs, as the paper
    python benchmarks/bench_protocol.py --smoke      # 4 runs, to keep the script working (CI)
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe_machine

from ose_marl.config import TrainConfig
from ose_marl.engine import run_batch
from ose_marl.paper import paper_protocol


def cpu_seconds(who: int) -> float:
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def kernel_alone(runs: int, workers: int) -> tuple[float, float, int]:
    """Wall and CPU seconds of the 14 configurations' runs, and their robot-steps."""
    wall, cpu = time.perf_counter(), cpu_seconds(resource.RUSAGE_SELF)
    steps = 0
    for config in paper_protocol(TrainConfig()):
        batch = run_batch(config, range(runs), threads=workers, keep_tables=False)
        steps += int(batch.steps.sum())
    return time.perf_counter() - wall, cpu_seconds(resource.RUSAGE_SELF) - cpu, steps


def end_to_end(runs: int, workers: int, out: Path) -> tuple[float, float]:
    """Wall and CPU seconds of ``ose-marl table1`` in a fresh process."""
    command = [sys.executable, "-m", "ose_marl", "table1", "--runs", str(runs)]
    command += ["--workers", str(workers), "--out", str(out), "--force"]
    wall, cpu = time.perf_counter(), cpu_seconds(resource.RUSAGE_CHILDREN)
    subprocess.run(command, check=True, capture_output=True, env={**os.environ, "CI": "true"})
    return time.perf_counter() - wall, cpu_seconds(resource.RUSAGE_CHILDREN) - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=400)
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--smoke", action="store_true", help="4 runs, one repeat (CI)")
    args = parser.parse_args()
    runs, repeats = (4, 1) if args.smoke else (args.runs, args.repeats)

    run_batch(TrainConfig(episodes=2), [0], threads=args.workers)  # load the kernel once
    out = Path(tempfile.mkdtemp(prefix="bench-protocol-"))
    pairs = []
    try:
        for _ in range(repeats):
            kernel = kernel_alone(runs, args.workers)
            whole = end_to_end(runs, args.workers, out)
            pairs.append((kernel, whole))
    finally:
        shutil.rmtree(out, ignore_errors=True)

    print(f"machine: {describe_machine()}")
    steps = pairs[0][0][2]
    print(f"Table 1 protocol: 14 configurations x {runs} runs = {steps:,} robot-steps, "
          f"{args.workers} workers, {repeats} alternating repeats")  # fmt: skip
    for (k_wall, k_cpu, _), (e_wall, e_cpu) in pairs:
        print(
            f"  kernel {k_wall:6.2f} s wall ({k_cpu:6.2f} s CPU, {steps / k_wall:,.0f} "
            f"robot-steps/s) | ose-marl table1 {e_wall:6.2f} s wall ({e_cpu:6.2f} s CPU) | "
            f"ratio {e_wall / k_wall:.2f} wall, {e_cpu / k_cpu:.2f} CPU"
        )
    best_kernel, best_whole = min(pairs, key=lambda pair: pair[1][0])
    ratios = [whole[0] / kernel[0] for kernel, whole in pairs]
    print(
        f"end to end / kernel: {best_whole[0] / best_kernel[0]:.2f} (fastest end to end and "
        f"its kernel), median {statistics.median(ratios):.2f}; CPU "
        f"{statistics.median(whole[1] / kernel[1] for kernel, whole in pairs):.2f}"
    )


if __name__ == "__main__":
    main()
