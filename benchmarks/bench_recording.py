"""What recording costs: a 100-episode, three-robot paper-map run, with and without the recorder.

    python benchmarks/bench_recording.py [--repeats 3]

Prints the training time without and with ``RunRecorder`` (best of the repeats), the overhead,
the recording's size, and the machine. Targets (issue 4): overhead well under 2 s, file < 5 MB.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import rerun as rr
from machine import describe_machine

from ose_marl.config import TrainConfig
from ose_marl.training import train
from viz import RunRecorder

CONFIG = TrainConfig(episodes=100, map="paper")


def best_time(run, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--repeats", type=int, default=3, help="runs of each variant; the best counts"
    )
    args = parser.parse_args()
    os.environ.setdefault("CI", "true")  # rerun writes nothing to the home folder
    train(TrainConfig(episodes=2))  # compile the numba kernels outside the timings
    with tempfile.TemporaryDirectory() as folder:
        paths = iter(Path(folder) / f"run{i}.rrd" for i in range(args.repeats))
        plain = best_time(lambda: train(CONFIG), args.repeats)
        recorded = best_time(lambda: train(CONFIG, recorder=RunRecorder(next(paths))), args.repeats)
        size = (Path(folder) / "run0.rrd").stat().st_size
    print(f"machine: {describe_machine()}, rerun-sdk {rr.__version__}")
    print(f"run: {CONFIG.run_name}, {CONFIG.episodes} episodes, per-step positions recorded")
    print(f"training without recorder: {plain:.3f} s (best of {args.repeats})")
    print(f"training with recorder:    {recorded:.3f} s")
    print(f"recording overhead:        {recorded - plain:.3f} s (target < 2 s)")
    print(f"recording size:            {size / 1e6:.2f} MB (target < 5 MB)")


if __name__ == "__main__":
    main()
