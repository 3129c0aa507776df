"""The commands that run experiments: ``experiment``, ``table1``, ``ablation``, ``sweep``,
``scaling``, ``deadends`` and ``rules``. Each builds its configurations, calls one library
function and prints its report; their parsers are :mod:`ose_marl.cli.study_parsers`. Each
handler imports the study it runs, so that building the parsers loads none of them."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ose_marl.cli.options import (
    PROG,
    backend_from_args,
    build_config,
    experiment_options,
    print_notes,
)
from ose_marl.config import TrainConfig
from ose_marl.elimination_rules import unread_settings
from ose_marl.evaluation.intervals import Statistics
from ose_marl.evaluation.published import PAPER_EPISODES, PAPER_STARTS
from ose_marl.studies.command_line import check_held_out_seed, check_starts


def command_experiment(args: argparse.Namespace) -> int:
    from ose_marl.evaluation.published import variant
    from ose_marl.evaluation.reports import configuration_baselines, summary_table
    from ose_marl.studies.runner import run_study
    from ose_marl.studies.single import Configurations

    base = build_config(args)
    rule = base.elimination.rule
    given = args.elimination_starts != list(PAPER_STARTS)  # the paper's list is the default
    if not given and unread_settings(rule, ("start",)):
        args.elimination_starts = [None, 1]  # a rule without a start: the baseline and the rule
    starts = [start for start in args.elimination_starts if start is not None]
    if unread_settings(rule, ("start",)) and len(set(starts)) > 1:
        raise ValueError(
            f"--rule {rule} has no elimination start (it eliminates from episode 1), so "
            f"--elimination-starts {','.join(map(str, dict.fromkeys(starts)))} would run one "
            "variant several times: give --elimination-starts none,1 (the baseline and the rule)"
        )
    if given and not unread_settings(rule, ("start",)):
        check_starts(args.elimination_starts, base.episodes, flag="--elimination-starts")
    configs = [
        variant(base, algorithm, start)
        for algorithm in args.algorithms
        for start in args.elimination_starts
    ]
    out = args.out or f"results/experiment-{time.strftime('%Y%m%d-%H%M%S')}"
    study = run_study(
        Configurations(configs), args.runs, out=out, force=args.force,
        record="experiment.rrd" if args.record else None, **experiment_options(args),
    )  # fmt: skip
    result = study.experiment
    print_notes(result.notes)
    _recorded(study.recording)
    baselines = configuration_baselines(result.summary, result.table)
    print(summary_table(result.summary, episodes=base.episodes, baselines=baselines))
    print(
        f"\n{len(configs)} configurations x {args.runs} runs (run i: seed {base.seed} + i) "
        f"written to {out}/: episodes.parquet ({result.table.height} rows), summary.parquet, "
        "experiment.json, configs/"
    )
    return 0


def command_table1(args: argparse.Namespace) -> int:
    from ose_marl.studies.runner import run_study
    from ose_marl.studies.table1 import Table1

    base = build_config(args)
    study = Table1(base)
    # train's check, on the protocol's starts: a p after the last episode never eliminates.
    last = max(start for start in PAPER_STARTS if start is not None)
    check_starts(
        list(PAPER_STARTS), base.episodes, flag="table1's elimination starts p =",
        remedy=f"use --episodes {last} or more (the paper's: {PAPER_EPISODES})",
    )  # fmt: skip
    result = run_study(
        study,
        args.runs,
        out=args.out,
        force=args.force,
        record="table1.rrd" if args.record else None,
        **experiment_options(args),
    )
    print_notes(result.notes)
    _recorded(result.recording)
    print(result.report)
    print(
        f"wrote {args.out}/: episodes.parquet, summary.parquet, table1.md, figure6.png, "
        "delta.png, config.json (and experiment.json, configs/)"
    )
    return 0


def command_ablation(args: argparse.Namespace) -> int:
    from ose_marl.studies.ablation import run_ablation, settings

    grid = settings(args.readings, args.initial_thresholds, args.threshold_warmups)
    base = build_config(args)
    check_held_out_seed(base.seed, args.runs, study="the ablation")
    # train's check: a start after the last episode never eliminates.
    check_starts([args.start], base.episodes, flag="--start",
                 remedy=f"use --start {base.episodes} or less, or more --episodes")  # fmt: skip
    result = run_ablation(
        base,
        out=args.out,
        runs=args.runs,
        grid=grid,
        algorithms=args.algorithms,
        start=args.start,
        force=args.force,
        **experiment_options(args),
    )
    print_notes(result.notes)
    print(result.markdown)
    print(f"wrote {args.out}/: ablation.parquet, ablation.md, ablation.png (and selection/, "
          "confirmation/)")  # fmt: skip
    return 0


def command_sweep(args: argparse.Namespace) -> int:
    from ose_marl.evaluation.reports import configuration_baselines, summary_table
    from ose_marl.studies.sweep import DEFAULT_RUNS, read_sweep, run_sweep

    sweep = read_sweep(args.grid)
    runs = args.runs or sweep.runs or DEFAULT_RUNS
    out = args.out or f"results/sweep-{time.strftime('%Y%m%d-%H%M%S')}"
    record = "sweep.rrd" if args.record else None
    options = experiment_options(args)
    result = run_sweep(sweep, runs, out=out, force=args.force, record=record, **options)
    print_notes(result.notes)
    _recorded(None if record is None else Path(out) / record)
    baselines = configuration_baselines(result.summary, result.table)
    episodes = max(c.episodes for c in sweep.configs)
    print(summary_table(result.summary, episodes=episodes, baselines=baselines))
    groups = len(set(sweep.groups))
    print(
        f"\n{len(sweep.points)} grid points ({groups} group{'s' * (groups > 1)} sharing a "
        f"baseline) x {runs} runs written to {out}/: episodes.parquet ({result.table.height} "
        "rows), summary.parquet, experiment.json, configs/"
    )
    return 0


def command_scaling(args: argparse.Namespace) -> int:
    from ose_marl.studies import scaling
    from ose_marl.studies.scaling import READINGS, parse_reading, run_scaling

    given = [parse_reading(text) for text in args.reading or ()]
    names = [name for name, _ in given]
    twice = next((name for name in names if names.count(name) > 1), None)
    if twice is not None:  # as every other list flag: a repeat is refused, never run twice
        raise ValueError(f"--reading {twice} is given twice: give each reading once")
    readings = dict(given) if given else READINGS
    result = run_scaling(
        args.ladder,
        args.runs,
        out=args.out,
        readings=readings,
        base=TrainConfig(seed=args.seed),
        force=args.force,
        resume=args.resume,
        statistics=Statistics(window=scaling.WINDOW, confidence=args.confidence),
        backend=backend_from_args(args),
        workers=args.workers,
        engine=args.engine,
        yes=args.yes,
    )
    print_notes(result.notes)
    print(result.markdown)
    print(f"wrote {args.out}/: scaling.parquet, scaling.md, scaling.png ({result.seconds:.0f} s)")
    return 0


def command_deadends(args: argparse.Namespace) -> int:
    from ose_marl.studies.deadends import Deadends

    return _ladder_study(args, Deadends)


def command_rules(args: argparse.Namespace) -> int:
    from ose_marl.studies.rules_command import PRESETS

    ladder, runs, _, out = PRESETS[args.preset]
    args.ladder = list(ladder) if args.ladder is None else args.ladder
    args.runs = runs if args.runs is None else args.runs
    args.out = out if args.out is None else args.out
    if args.preset == "deadends":
        return command_deadends(args)
    from ose_marl.studies.rules import Rules

    return _ladder_study(args, Rules)


def _ladder_study(args: argparse.Namespace, declaration) -> int:
    """A study over the dead-ends study's ladder machinery (``declaration``:
    :class:`~ose_marl.studies.deadends.Deadends` or a subclass), run and reported."""
    check_held_out_seed(args.seed, args.runs, study=declaration.study_name)
    result = declaration.run(
        args.ladder,
        args.runs,
        out=args.out,
        base=TrainConfig(seed=args.seed),
        force=args.force,
        resume=args.resume,
        confidence=args.confidence,
        backend=backend_from_args(args),
        workers=args.workers,
        engine=args.engine,
        yes=args.yes,
    )
    print_notes(result.notes)
    print(result.markdown)
    files = ", ".join(declaration.files)
    print(f"wrote {args.out}/: {files} (and experiment.json, configs/, "
          f"episodes.parquet, summary.parquet; {result.seconds:.0f} s of runs)")  # fmt: skip
    return 0


def _recorded(recording: Path | None) -> None:
    if recording is not None:
        print(f"wrote the experiment recording {recording}; open it with: {PROG} view {recording}")
