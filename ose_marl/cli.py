"""The ``ose-marl`` command line: parse, build configurations, call the library, print.

Commands: ``train`` (one run, the main job), ``experiment`` (many runs of several configurations),
``table1`` (the paper's protocol), ``sweep`` (a grid of configurations from a file), ``ablation``
and ``scaling`` (the studies), ``maps``, ``inspect`` and ``view`` (recordings). Every command that
runs an experiment takes the backend flags of :func:`add_backend_flags` (``--backend local|ray``,
``--address``). The flags of every configuration field are generated from the dataclasses of
:mod:`ose_marl.config`, their help from the fields' ``help`` metadata, and the paper's symbol of a
field is an alias (``--h``).

A user mistake prints one line ``ose-marl: error: <message>`` to stderr and exits with status 2;
so does a file that cannot be written (named, with the system's reason). Ctrl-C prints what was
kept and exits with 130, also when the shell started the command with Ctrl-C ignored (a
background job); a closed output pipe (``| head``) ends the command quietly.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import signal
import sys
import time
import typing
from collections.abc import Callable, Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from envs.maps import GENERATOR_KINDS, MAPS, generate_map, load_map
from ose_marl.backends import BACKENDS, ENGINES, Backend, LocalBackend, make_backend
from ose_marl.config import (
    ALGORITHMS,
    MAX_EPISODES,
    EliminationConfig,
    LearnerConfig,
    TrainConfig,
)
from ose_marl.experiment import run_experiment, run_table1
from ose_marl.io import write_atomic_text
from ose_marl.metrics import CONFIDENCE, WINDOW
from ose_marl.paper import PAPER_STARTS, variant
from ose_marl.processes import DeferredInterrupt
from ose_marl.recording import EpisodeCounter, FanOut
from ose_marl.report import summary_table, text_table, train_summary
from ose_marl.runs import check_run_files, run_files, save_run
from ose_marl.sweep import DEFAULT_RUNS, read_sweep, run_sweep
from ose_marl.training import train

PROG = "ose-marl"
#: Exit status of a user mistake (argparse's own), of Ctrl-C (128 + SIGINT) and of a closed
#: output pipe (128 + SIGPIPE, as if the pipe's signal had ended the command).
USAGE_ERROR, INTERRUPTED, BROKEN_PIPE = 2, 130, 141

#: The configuration sections: (name, dataclass); "training" is TrainConfig's own fields.
SECTIONS: tuple[tuple[str, type], ...] = (
    ("learner", LearnerConfig),
    ("elimination", EliminationConfig),
    ("training", TrainConfig),
)
#: Flag names that differ from ``--<field-name>``; the aliases after the first are the paper's
#: symbols, which users know.
FLAG_NAMES = {
    ("learner", "trace_decay"): ("--trace-decay", "--lambda", "--lam"),
    ("elimination", "enabled"): ("--elimination",),
    ("elimination", "start"): ("--elimination-start",),
    ("elimination", "insignificance_step"): ("--insignificance-step", "--mu"),
    ("elimination", "initial_threshold"): ("--initial-threshold", "--i0"),
    ("elimination", "threshold_warmup"): ("--threshold-warmup", "--h"),
}
#: Fields the experiment commands set per configuration instead of taking one value.
PER_CONFIG_FIELDS = {("learner", "algorithm"), ("elimination", "enabled"), ("elimination", "start")}
#: How a value is written on the command line, when that is not obvious from the help.
SYNTAX_NOTES = {
    (
        "training",
        "rewards",
    ): "; write them as --rewards=-1,10,-2 (with '=', as they start with '-')",
}
#: ``--connect`` without a URL: rerun's default viewer address (resolved when recording).
CONNECT_DEFAULT = "default"
#: Largest sensible --workers: more processes than cores only add start-up and memory.
MAX_WORKERS = 256


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (and exit status 2, as argparse's)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(USAGE_ERROR, f"{PROG}: error: {message} (see {self.prog} --help)\n")


# -- configuration flags ----------------------------------------------------------------------


def _config_fields(section: str, cls: type):
    """The plain (non-section) fields of ``cls`` with their resolved types."""
    hints = typing.get_type_hints(cls)
    for item in fields(cls):
        if section == "training" and item.name in ("learner", "elimination"):
            continue
        yield item, hints[item.name]


def _rewards(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(value) for value in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not three numbers MOVE,GOAL,BUMP (e.g. --rewards=-1,10,-2)"
        )
    return values


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(f"{item:g}" for item in value)
    if isinstance(value, bool):
        return "on" if value else "off"
    return str(getattr(value, "name", value))


def add_config_flags(parser: argparse.ArgumentParser, *, per_config: bool = True) -> None:
    """One flag per configuration field, grouped by section; ``per_config=False`` leaves out
    the fields an experiment sets per configuration (algorithm, elimination on/off and start)."""
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="load a whole configuration from a TOML file ([learner], [elimination] tables and "
        "the training settings at top level) or a run's .json; flags given explicitly override it",
    )
    defaults = TrainConfig()
    for section, cls in SECTIONS:
        group = parser.add_argument_group(f"{section} settings")
        instance = defaults if section == "training" else getattr(defaults, section)
        for item, kind in _config_fields(section, cls):
            if not per_config and (section, item.name) in PER_CONFIG_FIELDS:
                continue
            default = getattr(instance, item.name)
            help_text = item.metadata["help"]
            if (section, item.name) in SYNTAX_NOTES:
                help_text += " " + SYNTAX_NOTES[section, item.name]
            options: dict[str, Any] = {
                "dest": f"{section}.{item.name}",
                "default": argparse.SUPPRESS,  # only explicitly given flags override a --config
                "help": f"{help_text} (default: {_show(default)})".replace("%", "%%"),
            }
            if kind is bool:
                options["action"] = argparse.BooleanOptionalAction
            elif kind in (int, float, str):
                options.update(type=kind, metavar=item.name.upper())
            elif item.name == "rewards":
                options.update(type=_rewards, metavar="MOVE,GOAL,BUMP")
            else:  # the map: a name, a path or map text, resolved by TrainConfig
                options.update(type=str, metavar=item.name.upper())
            names = FLAG_NAMES.get((section, item.name), ("--" + item.name.replace("_", "-"),))
            group.add_argument(*names, **options)


def build_config(args: argparse.Namespace) -> TrainConfig:
    """The ``--config`` file (or the defaults) with every explicitly given flag applied."""
    base = TrainConfig.from_file(args.config) if args.config else TrainConfig()
    given: dict[str, dict[str, Any]] = {section: {} for section, _ in SECTIONS}
    for dest, value in vars(args).items():
        section, dot, name = dest.partition(".")
        if dot and section in given:
            given[section][name] = value
    return replace(
        base,
        learner=replace(base.learner, **given["learner"]),
        elimination=replace(base.elimination, **given["elimination"]),
        **given["training"],
    )


# -- argument types ---------------------------------------------------------------------------


def _comma_list(kind: Callable[[str], Any]) -> Callable[[str], list[Any]]:
    def parse(text: str) -> list[Any]:
        items = [item.strip() for item in text.split(",") if item.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"{text!r} is an empty list")
        return [kind(item) for item in items]

    return parse


def _start(text: str) -> int | None:
    if text.lower() == "none":
        return None
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= MAX_EPISODES:
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither 'none' (the baseline) nor an episode number in "
            f"[1, {MAX_EPISODES}]"
        )
    return value


def _bounded_int(low: int, high: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = low - 1
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer in [{low}, {high}]")
        return value

    return parse


_positive_int = _bounded_int(1, 2**31 - 1)


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number >= 0")
    return value


def _show_list(values) -> str:
    return ",".join(f"{value:g}" for value in values)


def _confidence(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a confidence level in (0, 1)")
    return value


def _progress_bar(total: int, unit: str):
    from tqdm import tqdm

    # disable=None: no bar when stderr is not a terminal (logs, CI, tests).
    return tqdm(
        total=total, unit=unit, desc=unit + "s", disable=None, file=sys.stderr, dynamic_ncols=True
    )


# -- commands ---------------------------------------------------------------------------------


class _GuardedRecording:
    """The dashboard recorder, whose writer's failure (a full disk, say) becomes one ``OSError``
    naming the recording instead of the recording library's traceback."""

    def __init__(self, recorder, path: Path) -> None:
        self.recorder = recorder
        self.path = path

    def on_run_start(self, info) -> None:
        try:
            self.recorder.on_run_start(info)
        except (RuntimeError, OSError) as error:  # what rerun raises when its file sink fails
            raise self._failed(error) from None

    def on_episode_start(self, episode, cells) -> None:
        try:
            self.recorder.on_episode_start(episode, cells)
        except (RuntimeError, OSError) as error:
            raise self._failed(error) from None

    def on_step(self, step, cells) -> None:
        try:
            self.recorder.on_step(step, cells)
        except (RuntimeError, OSError) as error:
            raise self._failed(error) from None

    def on_episode_end(self, episode, learners, rows) -> None:
        try:
            self.recorder.on_episode_end(episode, learners, rows)
        except (RuntimeError, OSError) as error:
            raise self._failed(error) from None

    def on_run_end(self, completed) -> None:
        try:
            self.recorder.on_run_end(completed)
        except (RuntimeError, OSError) as error:
            raise self._failed(error) from None

    def _failed(self, error: Exception) -> OSError:
        reason = error.strerror if isinstance(error, OSError) and error.strerror else error
        free = shutil.disk_usage(self.path.parent).free
        return OSError(
            f"cannot write the recording {self.path}: {reason} ({free // 1024} kB free on its "
            "file system; --no-record trains without a recording)"
        )


def command_train(args: argparse.Namespace) -> int:
    config = build_config(args)
    files = run_files(config, args.out)
    removed = check_run_files(files, force=args.force)
    _print_notes([f"removed {path}, left half-written by a killed run" for path in removed])
    # The recording is written under a hidden name and published whole when the run is saved.
    partial = files.partial_recording()
    dashboard = None
    if args.record:
        # rerun logs its writer's errors on stderr itself; the one-line error below says them.
        os.environ.setdefault("RUST_LOG", "off")
        import viz  # lazily: rerun is only needed when recording

        live = viz.SPAWN if args.spawn else args.connect
        if live == CONNECT_DEFAULT:
            live = viz.DEFAULT_VIEWER_URL
        dashboard = _GuardedRecording(
            viz.RunRecorder(partial, record_steps=args.record_steps, live=live), files.recording
        )
    elif args.spawn or args.connect:
        raise ValueError("--spawn and --connect stream the recording: drop --no-record")
    try:
        # Ctrl-C takes effect at the end of an episode, never inside compiled code; once the
        # last episode is done the run is saved whatever.
        with DeferredInterrupt() as interrupt, _progress_bar(config.episodes, "episode") as bar:

            def episode_done(episode: int) -> None:
                bar.update(1)
                interrupt.check()

            result = train(config, recorder=FanOut(EpisodeCounter(episode_done), dashboard))
            save_run(result, files, recorded=args.record)
            if args.record:
                os.replace(partial, files.recording)
    except KeyboardInterrupt:
        raise KeyboardInterrupt("interrupted: training stopped, nothing written") from None
    finally:
        partial.unlink(missing_ok=True)
    print(train_summary(config, result.table))
    print()
    written = [("per-episode table", files.table), ("resolved config", files.config)]
    if args.record:
        written.append(("recording", files.recording))
    for what, path in written:
        print(f"wrote {what + ':':<19} {path}")
    if args.record:
        print(f"\nopen the recording with: {PROG} view {shlex.quote(str(files.recording))}")
    return 0


def backend_from_args(args: argparse.Namespace) -> Backend:
    """The backend that :func:`add_backend_flags`' flags (and ``--workers``) choose."""
    return make_backend(args.backend, workers=args.workers, address=args.address)


def _experiment_options(args: argparse.Namespace) -> dict[str, Any]:
    backend = backend_from_args(args)
    if isinstance(backend, LocalBackend) and args.workers and backend.workers < args.workers:
        _print_notes(
            [
                f"--workers {args.workers} is more than the {backend.workers} cores this "
                f"process may use: running {backend.workers} (more processes than cores only "
                "add start-up time and a few hundred MB of memory each)"
            ]
        )
    return {
        "backend": backend,
        "workers": args.workers,
        "engine": args.engine,
        "resume": args.resume,
        "window": args.window,
        "confidence": args.confidence,
    }


def _print_notes(notes: list[str]) -> None:
    for note in notes:
        print(f"{PROG}: note: {note}", file=sys.stderr)


def command_experiment(args: argparse.Namespace) -> int:
    base = build_config(args)
    configs = [
        variant(base, algorithm, start)
        for algorithm in args.algorithms
        for start in args.elimination_starts
    ]
    out = args.out or f"results/experiment-{time.strftime('%Y%m%d-%H%M%S')}"
    result = run_experiment(
        configs, args.runs, out=out, force=args.force, keep_eliminations=args.record,
        **_experiment_options(args),
    )  # fmt: skip
    _print_notes(result.notes)
    if args.record:
        _record_experiment(result, configs, Path(out) / "experiment.rrd")
    print(summary_table(result.summary, episodes=base.episodes))
    print(
        f"\n{len(configs)} configurations x {args.runs} runs (run i: seed {base.seed} + i) "
        f"written to {out}/: episodes.parquet ({result.table.height} rows), summary.parquet, "
        "experiment.json, configs/"
    )
    return 0


def command_table1(args: argparse.Namespace) -> int:
    result = run_table1(
        build_config(args),
        args.runs,
        out=args.out,
        rel_tol=args.rel_tol,
        abs_tol=args.abs_tol,
        force=args.force,
        keep_eliminations=args.record,
        **_experiment_options(args),
    )
    _print_notes(result.experiment.notes)
    if args.record:
        base = build_config(args)
        from ose_marl.paper import paper_protocol

        _record_experiment(result.experiment, paper_protocol(base), Path(args.out) / "table1.rrd")
    print(result.markdown)
    print(
        f"wrote {args.out}/: episodes.parquet, summary.parquet, table1.md, figure6.png, "
        "delta.png, config.json (and experiment.json, configs/)"
    )
    return 0


def command_ablation(args: argparse.Namespace) -> int:
    from ose_marl.ablation import run_ablation, settings

    grid = settings(args.readings, args.initial_thresholds, args.threshold_warmups)
    result = run_ablation(
        build_config(args),
        out=args.out,
        runs=args.runs,
        grid=grid,
        algorithms=args.algorithms,
        start=args.start,
        force=args.force,
        **_experiment_options(args),
    )
    print(result.markdown)
    print(f"wrote {args.out}/: ablation.parquet, ablation.md, ablation.png (and selection/, "
          "confirmation/)")  # fmt: skip


def command_sweep(args: argparse.Namespace) -> int:
    sweep = read_sweep(args.grid)
    runs = args.runs or sweep.runs or DEFAULT_RUNS
    out = args.out or f"results/sweep-{time.strftime('%Y%m%d-%H%M%S')}"
    result = run_sweep(sweep, runs, out=out, force=args.force, **_experiment_options(args))
    _print_notes(result.notes)
    print(summary_table(result.summary, episodes=max(c.episodes for c in sweep.configs)))
    groups = len(set(sweep.groups))
    print(
        f"\n{len(sweep.points)} grid points ({groups} group{'s' * (groups > 1)} sharing a "
        f"baseline) x {runs} runs written to {out}/: episodes.parquet ({result.table.height} "
        "rows), summary.parquet, experiment.json, configs/"
    )
    return 0


def command_scaling(args: argparse.Namespace) -> int:
    from ose_marl.scaling import READINGS, parse_reading, run_scaling

    readings = dict(parse_reading(text) for text in args.reading) if args.reading else READINGS
    result = run_scaling(
        args.ladder,
        args.runs,
        out=args.out,
        readings=readings,
        base=TrainConfig(seed=args.seed),
        force=args.force,
        confidence=args.confidence,
        backend=backend_from_args(args),
        workers=args.workers,
        engine=args.engine,
    )
    print(result.markdown)
    print(f"wrote {args.out}/: scaling.parquet, scaling.md, scaling.png ({result.seconds:.0f} s)")
    return 0


def command_maps(args: argparse.Namespace) -> int:
    if args.name == "generate":
        return _generate_map(args)
    if args.kind is not None:
        raise ValueError(f"maps takes one NAME, got {args.name!r} and {args.kind!r}")
    if args.name is not None:
        print(load_map(args.name).to_text(), end="")
        return 0
    rows = []
    for name in MAPS:
        world = load_map(name)
        rows.append([name, f"{world.height} x {world.width}", str(world.n_robots)])
    print(text_table(["map", "size", "robots"], rows))
    print(f"\nprint one with: {PROG} maps NAME (its text is a valid map file)")
    return 0


def _generate_map(args: argparse.Namespace) -> int:
    if args.kind is None:
        raise ValueError(f"maps generate needs a KIND: one of {', '.join(GENERATOR_KINDS)}")
    height, width = args.size
    world = generate_map(args.kind, height, width, args.robots, args.seed)
    if args.out is None:
        print(world.to_text(), end="")
        return 0
    out = Path(args.out)
    if out.exists() and not args.force:
        raise FileExistsError(f"{out} already exists; pass --force to overwrite it")
    write_atomic_text(out, world.to_text())
    print(f"wrote {world.name} ({height} x {width}, {world.n_robots} robots) to {out}")
    return 0


def _size(text: str) -> tuple[int, int]:
    height, x, width = text.lower().partition("x")
    if not (x and height.isdigit() and width.isdigit()):
        raise argparse.ArgumentTypeError(f"{text!r} is not a size HxW (e.g. 50x50)")
    return int(height), int(width)


def command_inspect(args: argparse.Namespace) -> int:
    from viz.commands import inspect_recording

    print(inspect_recording(args.recording, details=args.details))
    return 0


def command_view(args: argparse.Namespace) -> int:
    from viz.commands import view_recordings

    return view_recordings(
        args.recordings, web=args.web, port=args.port, grpc_port=args.grpc_port,
        compare=args.compare,
    )  # fmt: skip


def command_compare(args: argparse.Namespace) -> int:
    from viz.commands import compare_runs

    print(compare_runs(args.recordings, out=args.output))
    return 0


def _record_experiment(result, configs: list[TrainConfig], path: Path) -> None:
    """The experiment recording (``--record``): elimination across runs, per configuration."""
    import viz

    world = configs[0].map
    viz.record_experiment(
        path=path,
        grid=world.cell_grid(),
        agents=tuple(f"robot_{i}" for i in range(world.n_robots)),
        table=result.table,
        eliminated_at=result.eliminated_at,
    )
    print(f"wrote the experiment recording {path}; open it with: {PROG} view {path}")


# -- the parser -------------------------------------------------------------------------------


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("ose-marl")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def add_backend_flags(parser: argparse.ArgumentParser) -> None:
    """``--backend local|ray`` and ``--address``, for every command that runs an experiment
    (with ``--workers``, which :func:`_add_experiment_flags` adds); see
    :func:`backend_from_args`."""
    group = parser.add_argument_group("where the runs happen")
    group.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local: a pool of processes on this machine; ray: a Ray cluster, a private one on "
        "this machine unless --address is given (needs pip install 'ose-marl[ray]'); both give "
        "identical files (default: local)",
    )
    group.add_argument(
        "--address",
        metavar="HOST:PORT",
        default=None,
        help="with --backend ray: join the running cluster whose head node is there (port 6379 "
        "unless `ray start --port` said otherwise), or 'auto' for the one started on this "
        "machine; the cluster keeps running afterwards",
    )


def _add_experiment_flags(
    parser: argparse.ArgumentParser, *, runs: int | None, out_help: str, runs_help: str = ""
) -> None:
    group = parser.add_argument_group("experiment")
    group.add_argument(
        "--runs",
        type=_bounded_int(1, 1_000_000),
        default=runs,
        help="independent runs per configuration; run i uses seed --seed + i "
        f"(default: {runs_help or runs})",
    )
    group.add_argument("--out", metavar="DIR", default=None, help=out_help)
    group.add_argument(
        "--workers",
        type=_bounded_int(1, MAX_WORKERS),
        default=None,
        help="worker processes (default: every core; 1 runs in this process); with --backend "
        "ray the CPUs of the private instance, or with --address the most tasks at once "
        "(default: every CPU of the cluster)",
    )
    group.add_argument(
        "--engine",
        choices=ENGINES,
        default="fast",
        help="fast (compiled, many runs at once) or pettingzoo (the reference loop); "
        "both give identical tables (default: fast)",
    )
    statistics = parser.add_argument_group("statistics (SPEC section 4.1)")
    statistics.add_argument(
        "--window",
        type=_bounded_int(1, 1_000_000),
        default=WINDOW,
        help=f"episodes 1..W over which excess steps are averaged (default: {WINDOW})",
    )
    statistics.add_argument(
        "--confidence",
        type=_confidence,
        default=CONFIDENCE,
        help=f"confidence level of every interval in the summary (default: {CONFIDENCE})",
    )
    exclusive = group.add_mutually_exclusive_group()
    exclusive.add_argument(
        "--resume",
        action="store_true",
        help="continue the experiment in --out: finished configurations are kept",
    )
    exclusive.add_argument(
        "--force",
        action="store_true",
        help="start over in a non-empty --out, removing the files the experiment wrote",
    )


def _add_record_flag(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument(
        "--record",
        action="store_true",
        help=f"also write {name} into --out: per configuration and robot, how often each cell "
        "is eliminated by each episode across runs, the mean curve with its interval, success "
        "by episode, and the cells eliminated in failed against successful runs (rerun)",
    )


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Online State Elimination for multi-robot reinforcement learning "
        "(OSE-Q(lambda), OSE-SARSA(lambda)) on a PettingZoo grid world.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {_version()}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    train_parser = commands.add_parser(
        "train",
        help="train one learner per robot and record the run (the main job)",
        description="Train one independent learner per robot for --episodes episodes and write "
        "the per-episode table, the resolved config and a rerun recording into --out.",
    )
    add_config_flags(train_parser)
    output = train_parser.add_argument_group("output")
    output.add_argument(
        "--out",
        metavar="DIR",
        default="recordings",
        help="folder of <run-name>.parquet, .json and .rrd (default: recordings)",
    )
    output.add_argument(
        "--no-record", dest="record", action="store_false", help="do not write the .rrd recording"
    )
    live = output.add_mutually_exclusive_group()
    live.add_argument(
        "--spawn",
        action="store_true",
        help="also stream the run live into a new rerun viewer (on a free 127.0.0.1 port)",
    )
    live.add_argument(
        "--connect",
        nargs="?",
        const=CONNECT_DEFAULT,
        default=None,
        metavar="URL",
        help="also stream the run live into a viewer already open (default URL: "
        "rerun+http://127.0.0.1:9876/proxy; `ose-marl view` with no file opens one)",
    )
    output.add_argument(
        "--record-steps",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="record every robot's position at every step (default: on)",
    )
    output.add_argument(
        "--force", action="store_true", help="overwrite this run's existing outputs"
    )
    train_parser.set_defaults(handler=command_train)

    experiment = commands.add_parser(
        "experiment",
        help="many runs of several configurations, in parallel; writes Parquet tables",
        description="Run every combination of --algorithms and --elimination-starts --runs "
        "times and print the Table-1-shaped summary. The other flags set what they share.",
    )
    experiment.add_argument(
        "--algorithms",
        type=_comma_list(str),
        default=list(ALGORITHMS),
        metavar="LIST",
        help=f"comma-separated (default: {','.join(ALGORITHMS)})",
    )
    experiment.add_argument(
        "--elimination-starts",
        type=_comma_list(_start),
        default=list(PAPER_STARTS),
        metavar="LIST",
        help="comma-separated elimination starts p, 'none' for the baseline (default: "
        "none,1,3,5,7,9,11)",
    )
    _add_experiment_flags(
        experiment,
        runs=20,
        out_help="output folder (default: a new folder results/experiment-<timestamp>)",
    )
    add_backend_flags(experiment)
    _add_record_flag(experiment, "experiment.rrd")
    add_config_flags(experiment, per_config=False)
    experiment.set_defaults(handler=command_experiment)

    table1 = commands.add_parser(
        "table1",
        help="the paper's protocol: Table 1 and Figure 6 beside the paper's numbers",
        description="Q(lambda) and SARSA(lambda), each as baseline and with OSE for p in "
        "1,3,5,7,9,11 (14 configurations), --runs runs each; writes episodes.parquet, "
        "summary.parquet, table1.md, figure6.png and config.json into --out.",
    )
    _add_experiment_flags(table1, runs=400, out_help="output folder (default: results/table1)")
    add_backend_flags(table1)
    tolerance = table1.add_argument_group("convergence (SPEC section 4)")
    tolerance.add_argument(
        "--rel-tol",
        type=_non_negative_float,
        default=0.05,
        help="relative band of the convergence episode (default: 0.05)",
    )
    tolerance.add_argument(
        "--abs-tol",
        type=_non_negative_float,
        default=1.0,
        help="absolute band of the convergence episode, in steps (default: 1.0)",
    )
    _add_record_flag(table1, "table1.rrd")
    add_config_flags(table1, per_config=False)
    table1.set_defaults(handler=command_table1, out="results/table1")

    from ose_marl import ablation as study

    ablation = commands.add_parser(
        "ablation",
        help="the pre-registered ablation of OSE's readings x I0 x h, with held-out confirmation",
        description="Compare every reading of OSE (and combinations) over a grid of I0 and h "
        "on both algorithms by the paired excess metric; select the best on seeds "
        "seed..seed+R-1 by the rule in ose_marl/ablation.py and confirm it on seeds "
        "seed+R..seed+2R-1. Writes ablation.parquet, ablation.md and ablation.png into --out.",
    )
    _add_experiment_flags(
        ablation, runs=study.RUNS, out_help="output folder (default: results/ablation)"
    )
    grid = ablation.add_argument_group("the grid")
    grid.add_argument(
        "--readings",
        type=_comma_list(str),
        default=list(study.READINGS),
        metavar="LIST",
        help=f"readings to compare (default: all: {','.join(study.READINGS)})",
    )
    grid.add_argument(
        "--initial-thresholds",
        type=_comma_list(float),
        default=list(study.INITIAL_THRESHOLDS),
        metavar="LIST",
        help=f"I0 values (default: {_show_list(study.INITIAL_THRESHOLDS)})",
    )
    grid.add_argument(
        "--threshold-warmups",
        type=_comma_list(float),
        default=list(study.THRESHOLD_WARMUPS),
        metavar="LIST",
        help=f"h values (default: {_show_list(study.THRESHOLD_WARMUPS)})",
    )
    grid.add_argument(
        "--algorithms",
        type=_comma_list(str),
        default=list(ALGORITHMS),
        metavar="LIST",
        help=f"comma-separated (default: {','.join(ALGORITHMS)})",
    )
    grid.add_argument(
        "--start",
        type=_bounded_int(1, 1_000_000),
        default=study.ELIMINATION_START,
        help=f"elimination start p of every setting (default: {study.ELIMINATION_START})",
    )
    add_config_flags(ablation, per_config=False)
    ablation.set_defaults(handler=command_ablation, out="results/ablation")
    add_backend_flags(ablation)

    sweep = commands.add_parser(
        "sweep",
        help="a base configuration and a grid of overrides from a file, run as one experiment",
        description="Run every grid point of GRID.toml (a [base] configuration, a [grid] of "
        "field = [values] and/or a list of [[points]]) --runs times and print one summary row "
        "per grid point; each grid point's acceleration is relative to the baseline "
        "(elimination.enabled = false) that shares its other settings. See docs/distributed.md "
        "and ose_marl/sweep.py for the file's format.",
    )
    sweep.add_argument("grid", metavar="GRID.toml", help="the sweep file")
    _add_experiment_flags(
        sweep,
        runs=None,
        runs_help=f"the sweep file's runs, else {DEFAULT_RUNS}",
        out_help="output folder (default: a new folder results/sweep-<timestamp>)",
    )
    add_backend_flags(sweep)
    sweep.set_defaults(handler=command_sweep)

    from ose_marl import scaling

    study_parser = commands.add_parser(
        "scaling",
        help="the scaling study: baseline and OSE on worlds from 10 x 10 up to 100 x 100",
        description="On every map of --ladder, both algorithms as baseline and with OSE in each "
        "--reading, --runs runs each, episodes and max_cycles by the rule in "
        "ose_marl/scaling.py; writes scaling.parquet, scaling.md and scaling.png into --out.",
    )
    study_parser.add_argument(
        "--ladder",
        type=_comma_list(str),
        default=list(scaling.LADDER),
        metavar="LIST",
        help=f"comma-separated maps, smallest first (default: {','.join(scaling.LADDER)})",
    )
    study_parser.add_argument(
        "--runs",
        type=_bounded_int(2, 1_000_000),
        default=scaling.RUNS,
        help="runs per configuration and map; run i uses seed --seed + i (default: "
        f"{scaling.RUNS})",
    )
    study_parser.add_argument(
        "--reading",
        action="append",
        metavar="READING",
        help="a reading of OSE: spec, ablation-best, a name of the ablation's readings (e.g. "
        "visited+protect-starts) or FIELD=VALUE,... of the elimination settings; repeat for "
        "several (default: spec and ablation-best, see ose_marl/scaling.py)",
    )
    study_parser.add_argument(
        "--seed", type=_bounded_int(0, 2**62), default=0, help="seed of run 0 (default: 0)"
    )
    study_parser.add_argument(
        "--confidence",
        type=_confidence,
        default=CONFIDENCE,
        help=f"confidence level of every interval (default: {CONFIDENCE})",
    )
    study_parser.add_argument(
        "--out", metavar="DIR", default="results/scaling", help="default: results/scaling"
    )
    study_parser.add_argument(
        "--workers",
        type=_bounded_int(1, MAX_WORKERS),
        default=None,
        help="cores to use (default: every core); with --backend ray as for experiment",
    )
    study_parser.add_argument(
        "--engine", choices=ENGINES, default="fast", help="fast or pettingzoo (default: fast)"
    )
    study_parser.add_argument(
        "--force", action="store_true", help="replace a scaling study already in --out"
    )
    study_parser.set_defaults(handler=command_scaling)
    add_backend_flags(study_parser)

    maps = commands.add_parser(
        "maps",
        help="list the built-in maps, print one, or generate one",
        description="List the built-in maps; with NAME print that map (a built-in, generated "
        "or file map) as text; 'maps generate KIND --size HxW --robots N --seed S' prints (or "
        "with --out writes) a generated map, the same text as the name "
        "KIND-HxW-rN-sS gives everywhere a map is accepted.",
    )
    maps.add_argument(
        "name", nargs="?", metavar="NAME", help="a map name or file path, or 'generate'"
    )
    maps.add_argument(
        "kind", nargs="?", metavar="KIND", help=f"with generate: {', '.join(GENERATOR_KINDS)}"
    )
    generator = maps.add_argument_group("generate")
    generator.add_argument("--size", type=_size, default=(20, 20), help="HxW (default: 20x20)")
    generator.add_argument(
        "--robots", type=_bounded_int(1, 1_000_000), default=3, help="robots (default: 3)"
    )
    generator.add_argument("--seed", type=_bounded_int(0, 2**62), default=0, help="(default: 0)")
    generator.add_argument("--out", metavar="FILE", default=None, help="write the map text here")
    generator.add_argument("--force", action="store_true", help="overwrite --out")
    maps.set_defaults(handler=command_maps)

    inspect = commands.add_parser(
        "inspect",
        help="summarize a .rrd recording",
        description="Print a recording's run, configuration and eliminations.",
    )
    inspect.add_argument("recording", metavar="FILE.rrd")
    inspect.add_argument(
        "--details",
        action="store_true",
        help="a run with many robots or a large map is summarised; print its map text and "
        "every episode's newly eliminated cells instead",
    )
    inspect.set_defaults(handler=command_inspect)

    view = commands.add_parser(
        "view",
        help="open recordings in the rerun viewer",
        description="Open .rrd recordings in the native rerun viewer, or serve the web viewer "
        "on 127.0.0.1 with --web.",
    )
    view.add_argument(
        "recordings", nargs="*", metavar="FILE.rrd", help="none: an empty viewer to --connect to"
    )
    view.add_argument("--web", action="store_true", help="serve the web viewer instead")
    view.add_argument(
        "--compare", action="store_true", help="show the runs side by side in one recording"
    )
    view.add_argument(
        "--port",
        type=_bounded_int(1, 65535),
        default=None,
        help="web viewer port (default: a free one)",
    )
    view.add_argument(
        "--grpc-port",
        type=_bounded_int(1, 65535),
        default=None,
        help="the viewer's data port (default: a free one; 9876 is what --connect expects)",
    )
    view.set_defaults(handler=command_view)

    compare = commands.add_parser(
        "compare",
        help="put two or more recorded runs side by side in one recording",
        description="Build one recording with each run under its own root and a blueprint that "
        "shows them side by side on a shared episode timeline.",
    )
    compare.add_argument("recordings", nargs="+", metavar="FILE.rrd")
    compare.add_argument(
        "-o", "--output", metavar="OUT.rrd", required=True, help="the comparison to write"
    )
    compare.set_defaults(handler=command_compare)
    return parser


def _one_line(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror and error.filename:
        return f"{error.filename}: {error.strerror}"
    return " ".join(str(error).split("\n")) or type(error).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ose-marl``; returns the exit status (2 for a user mistake, 130 for Ctrl-C)."""
    args = build_parser().parse_args(argv)
    # A shell starts a background job (`ose-marl train &`) with SIGINT ignored, and Python then
    # leaves it ignored: `kill -INT` must still stop the command.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        status = args.handler(args)
        sys.stdout.flush()  # here, so that a closed pipe is met below, not at exit
        return status
    except KeyboardInterrupt as interrupt:
        message = _one_line(interrupt) if str(interrupt) else "interrupted"
        print(f"{PROG}: {message}", file=sys.stderr)
        return INTERRUPTED
    except BrokenPipeError:
        # The reader went away (`| head`): stop quietly, and let nothing flush into the pipe.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return BROKEN_PIPE
    except (ValueError, OSError) as error:  # user mistakes: bad values, files, folders
        print(f"{PROG}: error: {_one_line(error)}", file=sys.stderr)
        return USAGE_ERROR
