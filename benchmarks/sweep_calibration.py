"""Calibrate the parameters the paper does not give: the epsilon schedule, I0 and h (issue 5).

Criterion, fixed before looking at results: among the settings whose OSE-Q(lambda) p=5 succeeds in
at least 98% of runs, take the one with the best Sr/PI x 100 of OSE-Q(lambda) p=5. The baselines
(no OSE) depend only on the epsilon schedule and are reported beside it.

mu is fixed at 1: a state is eliminated once it has been a minimum n episodes in a row with
n * mu >= I0 exp(h / k), so only I0 / mu matters and sweeping mu too would repeat the grid.

    python benchmarks/sweep_calibration.py [--runs 200] [--out docs/calibration-sweep.md] [--smoke]
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import replace
from pathlib import Path

import polars as pl
from machine import describe_machine

from ose_marl.config import EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.engine import run_batch
from ose_marl.io import write_atomic_text
from ose_marl.metrics import summarize

SCHEDULES = {
    "exponential 0.90": ("exponential", 0.90),
    "exponential 0.95": ("exponential", 0.95),
    "inverse": ("inverse", 1.0),
}
CONNECTIVITIES = (4, 8)
INITIAL_THRESHOLDS = (4.0, 8.0, 16.0, 32.0, 64.0)
HS = (0.0, 5.0, 20.0)
START = 5


def run(config: TrainConfig, runs: int) -> pl.DataFrame:
    frame = run_batch(config, range(config.seed, config.seed + runs)).table()
    start = config.elimination.start if config.elimination.enabled else None
    return frame.with_columns(
        config=pl.lit(config.label),
        algorithm=pl.lit(config.learner.algorithm),
        elimination_start=pl.lit(start, dtype=pl.Int64),
    )


def sweep(runs: int, *, smoke: bool = False) -> pl.DataFrame:
    rows = []
    schedules = dict(list(SCHEDULES.items())[:1]) if smoke else SCHEDULES
    grid = list(itertools.product(CONNECTIVITIES, INITIAL_THRESHOLDS, HS))
    for name, (schedule, decay) in schedules.items():
        learner = LearnerConfig(
            algorithm="q_lambda", epsilon_schedule=schedule, epsilon_decay=decay
        )
        baseline_config = TrainConfig(learner=learner, elimination=EliminationConfig(enabled=False))
        baseline = run(baseline_config, runs)
        for connectivity, initial, h in grid[:1] if smoke else grid:
            elimination = EliminationConfig(
                start=START,
                insignificance_step=1.0,
                initial_threshold=initial,
                threshold_warmup=h,
                connectivity=connectivity,
            )
            variant = run(replace(baseline_config, elimination=elimination), runs)
            summary = summarize(pl.concat([baseline, variant]))
            base, ose = summary.row(0, named=True), summary.row(1, named=True)
            rows.append(
                {
                    "schedule": name,
                    "neighbours": connectivity,
                    "I0": initial,
                    "h": h,
                    "Sp": ose["success_rate"],
                    "conv_episode": ose["convergence_episode"],
                    "acceleration": ose["acceleration"],
                    "PI": ose["performance_index"],
                    "Sr/PI x100": ose["sr_per_pi_x100"],
                    "eliminated": ose["eliminated_per_robot"],
                    "y_c": ose["convergence_value"],
                    "baseline_conv": base["convergence_episode"],
                    "baseline_PI": base["performance_index"],
                    "baseline_Sr/PI": base["sr_per_pi_x100"],
                }
            )
            print(rows[-1], file=sys.stderr)
    return pl.DataFrame(rows)


def choose(table: pl.DataFrame) -> tuple[dict, bool]:
    """The best Sr/PI with Sp >= 98%; when no setting gets there, the best Sp (then Sr/PI)."""
    eligible = table.filter(pl.col("Sp") >= 0.98)
    if eligible.is_empty():
        ranked = table.sort("Sp", "Sr/PI x100", descending=True, nulls_last=True)
        return ranked.row(0, named=True), False
    return eligible.sort("Sr/PI x100", descending=True, nulls_last=True).row(0, named=True), True


def _cell(value, decimals: int) -> str:
    if value is None:
        return "n/a"  # Sr/PI is undefined when PI <= 0
    return f"{value:.{decimals}f}" if isinstance(value, float) else str(value)


def markdown(table: pl.DataFrame, best: dict, met: bool, runs: int, seconds: float) -> str:
    header = list(table.columns)
    lines = [
        f"Sweep of OSE-Q(lambda) p={START} on the paper map, {runs} runs x 100 episodes "
        "per setting, "
        f"mu = 1, alpha 0.3, gamma 0.95, lambda 0.5, epsilon0 0.5; took {seconds:.0f} s on "
        f"{describe_machine()}.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for row in table.iter_rows(named=True):
        cells = []
        for key in header:
            value = row[key]
            cells.append(_cell(value, 3 if key == "Sp" else 2))
        lines.append("| " + " | ".join(cells) + " |")
    rule = (
        "best Sr/PI x 100 with Sp >= 98%"
        if met
        else ("no setting reached Sp >= 98%, so the highest Sp, then the best Sr/PI x 100")
    )
    lines += [
        "",
        f"Chosen ({rule}): schedule {best['schedule']}, "
        f"{best['neighbours']} neighbours, I0 = {best['I0']}, "
        f"h = {best['h']} (Sp {best['Sp']:.3f}, Sr/PI x 100 {_cell(best['Sr/PI x100'], 2)}).",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--out", type=Path, default=None, help="write the table as markdown here")
    parser.add_argument("--smoke", action="store_true", help="one setting only (CI)")
    args = parser.parse_args()
    started = time.perf_counter()
    table = sweep(args.runs, smoke=args.smoke)
    best, met = choose(table)
    text = markdown(table, best, met, args.runs, time.perf_counter() - started)
    print(text)
    if args.out is not None:
        write_atomic_text(args.out, text)


if __name__ == "__main__":
    main()
