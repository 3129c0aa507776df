"""The ``ose-marl`` command line: parse, build configurations, call the library, print.

Commands: ``train`` (one run, the main job), ``experiment`` (many runs of several configurations),
``table1`` (the paper's protocol), ``maps``, ``inspect`` and ``view`` (recordings). The flags of
every configuration field are generated from the dataclasses of :mod:`ose_marl.config`, their help
from the fields' ``help`` metadata.

A user mistake prints one line ``ose-marl: error: <message>`` to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
import typing
from collections.abc import Callable, Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import polars as pl

from envs.maps import MAPS, load_map
from ose_marl.config import ALGORITHMS, EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.experiment import (
    ENGINES,
    PAPER_STARTS,
    config_slug,
    package_versions,
    paper_protocol,
    run_experiment,
    variant,
)
from ose_marl.io import write_atomic_text, write_parquet_atomic
from ose_marl.training import train

PROG = "ose-marl"
#: Exit status of a user mistake (argparse's own) and of Ctrl-C (128 + SIGINT).
USAGE_ERROR, INTERRUPTED = 2, 130

#: What ``table1`` writes beside run_experiment's files.
TABLE1_FILES = ("table1.md", "figure6.png", "config.json")
#: Episodes at the end of a run the train summary averages over (as y_c does, SPEC section 4).
LAST_EPISODES = 10

#: The configuration sections: (name, dataclass); "training" is TrainConfig's own fields.
SECTIONS: tuple[tuple[str, type], ...] = (
    ("learner", LearnerConfig),
    ("elimination", EliminationConfig),
    ("training", TrainConfig),
)
#: Flag names that differ from ``--<field-name>``; the first is the flag, the rest aliases.
FLAG_NAMES = {
    ("learner", "lam"): ("--lam", "--lambda"),
    ("elimination", "enabled"): ("--elimination",),
    ("elimination", "start"): ("--elimination-start",),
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
    return str(value)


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
            names = FLAG_NAMES.get((section, item.name), ("--" + item.name.replace("_", "-"),))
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
            else:
                options.update(type=_rewards, metavar="MOVE,GOAL,BUMP")
            group.add_argument(*names, **options)


def load_config_file(path: str) -> TrainConfig:
    """A configuration from a TOML file, or from a run's JSON (``ose-marl train`` writes them)."""
    if not path.endswith(".json"):
        return TrainConfig.from_toml(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"config file {path} does not exist") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"config file {path}: invalid JSON: {error}") from None
    if isinstance(data, dict) and isinstance(data.get("config"), dict):
        data = data["config"]  # a run's .json: the resolved config beside versions and paths
    if not isinstance(data, dict):
        raise ValueError(f"config file {path}: expected a JSON object of settings")
    return TrainConfig.from_dict(data, source=f"config file {path}")


def build_config(args: argparse.Namespace) -> TrainConfig:
    """The ``--config`` file (or the defaults) with every explicitly given flag applied."""
    base = load_config_file(args.config) if args.config else TrainConfig()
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


# -- small helpers ----------------------------------------------------------------------------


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
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither 'none' (the baseline) nor an episode number"
        ) from None


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer >= 1")
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number >= 0")
    return value


def _text_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain aligned table: the first column left-aligned, the others right-aligned."""
    widths = [max(len(str(cell)) for cell in column) for column in zip(headers, *rows, strict=True)]

    def line(cells: Sequence[str]) -> str:
        parts = [
            str(cell).ljust(width) if i == 0 else str(cell).rjust(width)
            for i, (cell, width) in enumerate(zip(cells, widths, strict=True))
        ]
        return "  ".join(parts).rstrip()

    return "\n".join([line(headers), line(["-" * width for width in widths]), *map(line, rows)])


def _number(value: float | None, decimals: int) -> str:
    if value is None:
        return "-"
    text = f"{value:.{decimals}f}"
    return text.lstrip("-") if float(text) == 0 else text  # no "-0.0"


def summary_table(summary: pl.DataFrame, *, episodes: int) -> str:
    """The Table-1-shaped text table of a summary frame (``metrics.SUMMARY_COLUMNS``)."""
    headers = ["config", "Sr", "Sp", "conv. episode", "acceleration", "PI", "Sr/PI x 100",
               "eliminated per robot"]  # fmt: skip
    rows = [
        [
            row["config"],
            f"{row['successful_runs']}/{row['runs']}",
            f"{100 * row['success_rate']:.1f}%",
            f"> {episodes}"
            if row["convergence_episode"] > episodes
            else str(row["convergence_episode"]),
            _number(row["acceleration"], 2),
            _number(row["performance_index"], 1),
            _number(row["sr_per_pi_x100"], 2),
            _number(row["eliminated_per_robot"], 1),
        ]
        for row in summary.iter_rows(named=True)
    ]
    return _text_table(headers, rows)


def _make_folder(folder: Path) -> None:
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"output folder {folder} is a file; choose another --out")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OSError(f"cannot create output folder {folder}: {error.strerror or error}") from None


def _progress_bar(total: int, unit: str):
    from tqdm import tqdm

    # disable=None: no bar when stderr is not a terminal (logs, CI, tests).
    return tqdm(
        total=total, unit=unit, desc=unit + "s", disable=None, file=sys.stderr, dynamic_ncols=True
    )


class EpisodeProgress:
    """A recorder that advances a progress bar per episode and passes every hook on to ``inner``."""

    def __init__(self, bar, inner=None) -> None:
        self.bar = bar
        self.inner = inner

    def on_run_start(self, info) -> None:
        if self.inner is not None:
            self.inner.on_run_start(info)

    def on_episode_start(self, episode, cells) -> None:
        if self.inner is not None:
            self.inner.on_episode_start(episode, cells)

    def on_step(self, step, cells) -> None:
        if self.inner is not None:
            self.inner.on_step(step, cells)

    def on_episode_end(self, episode, learners, rows) -> None:
        if self.inner is not None:
            self.inner.on_episode_end(episode, learners, rows)
        self.bar.update(1)

    def on_run_end(self, completed) -> None:
        if self.inner is not None:
            self.inner.on_run_end(completed)


# -- commands ---------------------------------------------------------------------------------


def command_train(args: argparse.Namespace) -> int:
    config = build_config(args)
    world = load_map(config.map)
    out = Path(args.out)
    stem = out / config.run_name
    outputs = {"table": stem.with_suffix(".parquet"), "config": stem.with_suffix(".json")}
    recording = stem.with_suffix(".rrd")
    if args.record:
        outputs["recording"] = recording
    # A stale recording counts too: it would sit beside tables it does not belong to.
    existing = [
        str(path) for path in dict.fromkeys((*outputs.values(), recording)) if path.exists()
    ]
    if existing and not args.force:
        raise FileExistsError(
            f"{', '.join(existing)} already exist{'s' if len(existing) == 1 else ''}; pass --force "
            "to overwrite, or choose another --out"
        )
    _make_folder(out)
    partial = out / f".{config.run_name}.rrd.{os.getpid()}.partial"
    inner = None
    if args.record:
        import viz  # lazily: rerun is only needed when recording

        inner = viz.RunRecorder(partial, record_steps=args.record_steps)
    try:
        with _progress_bar(config.episodes, "episode") as bar:
            result = train(config, recorder=EpisodeProgress(bar, inner))
        write_parquet_atomic(result.episodes, outputs["table"])
        document = {
            "run_name": config.run_name,
            "seed": config.seed,
            "config": config.to_dict(),
            "versions": package_versions(),
            "outputs": {name: str(path) for name, path in outputs.items()},
        }
        write_atomic_text(outputs["config"], json.dumps(document, indent=2) + "\n")
        if args.record:
            os.replace(partial, recording)  # the recording is closed: publish it whole
        else:
            recording.unlink(missing_ok=True)  # only reached with --force
    except KeyboardInterrupt:
        raise KeyboardInterrupt("interrupted: training stopped, nothing written") from None
    finally:
        partial.unlink(missing_ok=True)
    print(train_summary(config, world.n_robots, result.episodes))
    print()
    described = {
        "table": "per-episode table",
        "config": "resolved config",
        "recording": "recording",
    }
    for name, path in outputs.items():
        print(f"wrote {described[name] + ':':<19} {path}")
    if args.record:
        print(f"\nopen the recording with: {PROG} view {shlex.quote(str(outputs['recording']))}")
    return 0


def train_summary(config: TrainConfig, n_robots: int, episodes: pl.DataFrame) -> str:
    """Per robot: mean steps of the last episodes, success in the final one, states eliminated."""
    final = config.episodes
    last = min(LAST_EPISODES, final)
    per_robot = (
        episodes.group_by("robot")
        .agg(
            mean_steps=pl.col("steps").filter(pl.col("episode") > final - last).mean(),
            reached=pl.col("reached_goal").filter(pl.col("episode") == final).first(),
            eliminated=pl.col("eliminated").filter(pl.col("episode") == final).first(),
        )
        .sort("robot")
    )
    rows = [
        [
            row["robot"],
            f"{row['mean_steps']:.1f}",
            "yes" if row["reached"] else "no",
            str(row["eliminated"]),
        ]
        for row in per_robot.iter_rows(named=True)
    ]
    title = (
        f"{config.run_name}: {config.label} on map {config.map_name}, {n_robots} robots, "
        f"{final} episodes, seed {config.seed}"
    )
    headers = [
        "robot",
        f"mean steps (last {last})",
        f"goal in episode {final}",
        "states eliminated",
    ]
    return title + "\n\n" + _text_table(headers, rows)


def _experiment_configs(args: argparse.Namespace, algorithms, starts) -> list[TrainConfig]:
    base = build_config(args)
    return [variant(base, algorithm, start) for algorithm in algorithms for start in starts]


def _run(args: argparse.Namespace, configs: list[TrainConfig], out: Path, **options: Any):
    return run_experiment(
        configs,
        args.runs,
        out=out,
        workers=args.workers,
        engine=args.engine,
        resume=args.resume,
        force=args.force,
        **options,
    )


def command_experiment(args: argparse.Namespace) -> int:
    configs = _experiment_configs(args, args.algorithms, args.elimination_starts)
    out = Path(args.out or f"results/experiment-{time.strftime('%Y%m%d-%H%M%S')}")
    result = _run(args, configs, out)
    print(summary_table(result.summary, episodes=configs[0].episodes))
    print(
        f"\n{len(configs)} configurations x {args.runs} runs (run i: seed {configs[0].seed} + i) "
        f"written to {out}/: episodes.parquet ({result.episodes.height} rows), summary.parquet, "
        "experiment.json, configs/"
    )
    return 0


def command_table1(args: argparse.Namespace) -> int:
    from ose_marl.report import plot_figure6, table1_markdown

    configs = paper_protocol(build_config(args))
    out = Path(args.out)
    if args.force and out.is_dir():  # our own files only; run_experiment removes its own
        for name in TABLE1_FILES:
            (out / name).unlink(missing_ok=True)
    tolerances = {"rel_tol": args.rel_tol, "abs_tol": args.abs_tol}
    result = _run(args, configs, out, **tolerances)
    episodes = configs[0].episodes
    markdown = table1_markdown(result.summary, runs=args.runs, episodes=episodes, **tolerances)
    write_atomic_text(out / "table1.md", markdown)
    plot_figure6(result.episodes, out / "figure6.png", **tolerances)
    document = {
        "protocol": "paper Table 1 (SPEC section 4): q_lambda and sarsa_lambda, each as baseline "
        "and with OSE for elimination start p in 1, 3, 5, 7, 9, 11",
        "runs": args.runs,
        "episodes": episodes,
        "seed": configs[0].seed,
        "seeds": "run i of every configuration uses seed + i",
        **tolerances,
        "last": LAST_EPISODES,
        "engine": args.engine,
        "configurations": [
            {
                "label": config.label,
                "file": f"configs/{config_slug(config)}.parquet",
                "config": config.to_dict(),
            }
            for config in configs
        ],  # fmt: skip
        "versions": package_versions(),
    }
    write_atomic_text(out / "config.json", json.dumps(document, indent=2) + "\n")
    print(markdown)
    print(
        f"wrote {out}/: episodes.parquet, summary.parquet, table1.md, figure6.png, config.json "
        "(and experiment.json, configs/)"
    )
    return 0


def command_maps(args: argparse.Namespace) -> int:
    if args.name is not None:
        print(load_map(args.name).to_text(), end="")
        return 0
    rows = []
    for name in MAPS:
        world = load_map(name)
        rows.append([name, f"{world.height} x {world.width}", str(world.n_robots)])
    print(_text_table(["map", "size", "robots"], rows))
    print(f"\nprint one with: {PROG} maps NAME (its text is a valid map file)")
    return 0


def command_inspect(args: argparse.Namespace) -> int:
    from viz.commands import inspect_recording

    print(inspect_recording(args.recording))
    return 0


def command_view(args: argparse.Namespace) -> int:
    from viz.commands import view_recordings

    return view_recordings(args.recordings, web=args.web, port=args.port)


# -- the parser -------------------------------------------------------------------------------


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("ose-marl")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def _add_experiment_flags(parser: argparse.ArgumentParser, *, runs: int, out_help: str) -> None:
    group = parser.add_argument_group("experiment")
    group.add_argument("--runs", type=_positive_int, default=runs,
                       help=f"independent runs per configuration; run i uses seed --seed + i (default: {runs})")  # fmt: skip
    group.add_argument("--out", metavar="DIR", default=None, help=out_help)
    group.add_argument("--workers", type=_positive_int, default=None,
                       help="worker processes (default: every core); 1 runs in this process")  # fmt: skip
    group.add_argument("--engine", choices=ENGINES, default="fast",
                       help="fast (compiled, many runs at once) or pettingzoo (the reference loop); "
                       "both give identical tables (default: fast)")  # fmt: skip
    exclusive = group.add_mutually_exclusive_group()
    exclusive.add_argument("--resume", action="store_true",
                           help="continue the experiment in --out: finished configurations are kept")  # fmt: skip
    exclusive.add_argument("--force", action="store_true",
                           help="start over in a non-empty --out, removing its results files")  # fmt: skip


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Online State Elimination for multi-robot reinforcement learning "
        "(OSE-Q(lambda), OSE-SARSA(lambda)) on a PettingZoo grid world.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {_version()}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    train = commands.add_parser(
        "train",
        help="train one learner per robot and record the run (the main job)",
        description="Train one independent learner per robot for --episodes episodes and write "
        "the per-episode table, the resolved config and a rerun recording into --out.",
    )
    add_config_flags(train)
    output = train.add_argument_group("output")
    output.add_argument("--out", metavar="DIR", default="recordings",
                        help="folder of <run-name>.parquet, .json and .rrd (default: recordings)")  # fmt: skip
    output.add_argument("--no-record", dest="record", action="store_false",
                        help="do not write the .rrd recording")  # fmt: skip
    output.add_argument("--record-steps", action=argparse.BooleanOptionalAction, default=True,
                        help="record every robot's position at every step (default: on)")  # fmt: skip
    output.add_argument(
        "--force", action="store_true", help="overwrite this run's existing outputs"
    )
    train.set_defaults(handler=command_train)

    experiment = commands.add_parser(
        "experiment",
        help="many runs of several configurations, in parallel; writes Parquet tables",
        description="Run every combination of --algorithms and --elimination-starts --runs "
        "times and print the Table-1-shaped summary. The other flags set what they share.",
    )
    experiment.add_argument("--algorithms", type=_comma_list(str), default=list(ALGORITHMS),
                            metavar="LIST", help=f"comma-separated (default: {','.join(ALGORITHMS)})")  # fmt: skip
    experiment.add_argument(
        "--elimination-starts", type=_comma_list(_start), default=list(PAPER_STARTS),
        metavar="LIST",
        help="comma-separated elimination starts p, 'none' for the baseline (default: "
        "none,1,3,5,7,9,11)",
    )  # fmt: skip
    _add_experiment_flags(experiment, runs=20, out_help="output folder (default: a new folder "
                          "results/experiment-<timestamp>)")  # fmt: skip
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
    tolerance = table1.add_argument_group("convergence (SPEC section 4)")
    tolerance.add_argument("--rel-tol", type=_non_negative_float, default=0.05,
                           help="relative band of the convergence episode (default: 0.05)")  # fmt: skip
    tolerance.add_argument("--abs-tol", type=_non_negative_float, default=1.0,
                           help="absolute band of the convergence episode, in steps (default: 1.0)")  # fmt: skip
    add_config_flags(table1, per_config=False)
    table1.set_defaults(handler=command_table1, out="results/table1")

    maps = commands.add_parser("maps", help="list the built-in maps, or print one",
                               description="List the built-in maps; with NAME print that map as text.")  # fmt: skip
    maps.add_argument(
        "name", nargs="?", metavar="NAME", help="a built-in map name or a map file path"
    )
    maps.set_defaults(handler=command_maps)

    inspect = commands.add_parser("inspect", help="summarize a .rrd recording",
                                  description="Print a recording's run, configuration and eliminations.")  # fmt: skip
    inspect.add_argument("recording", metavar="FILE.rrd")
    inspect.set_defaults(handler=command_inspect)

    view = commands.add_parser("view", help="open recordings in the rerun viewer",
                               description="Open .rrd recordings in the native rerun viewer, or "
                               "serve the web viewer on 127.0.0.1 with --web.")  # fmt: skip
    view.add_argument("recordings", nargs="+", metavar="FILE.rrd")
    view.add_argument("--web", action="store_true", help="serve the web viewer instead")
    view.add_argument(
        "--port", type=_positive_int, default=9090, help="web viewer port (default: 9090)"
    )
    view.set_defaults(handler=command_view)
    return parser


def _one_line(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror and error.filename:
        return f"{error.filename}: {error.strerror}"
    return " ".join(str(error).split("\n")) or type(error).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ose-marl``; returns the exit status (2 for a user mistake, 130 for Ctrl-C)."""
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except KeyboardInterrupt as interrupt:
        print(
            f"{PROG}: {_one_line(interrupt) if str(interrupt) else 'interrupted'}", file=sys.stderr
        )
        return INTERRUPTED
    except (ValueError, OSError) as error:  # user mistakes: bad values, files, folders
        print(f"{PROG}: error: {_one_line(error)}", file=sys.stderr)
        return USAGE_ERROR
