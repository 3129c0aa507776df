"""``ose-marl train``: one run, the main job. The run's modules (the learners, the run's files,
the reports) are imported when it runs, so that building the parser loads none of them."""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ose_marl.cli.options import (
    PROG,
    add_config_flags,
    build_config,
    print_notes,
    progress_bar,
)
from ose_marl.pids import DeferredInterrupt
from ose_marl.studies.command_line import check_starts

if TYPE_CHECKING:
    from ose_marl.running.run_files import RunFiles

#: ``--connect`` without a URL: rerun's default viewer address (resolved when recording).
CONNECT_DEFAULT = "default"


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
    created = _first_missing(Path(args.out))
    try:
        return _train(args)
    except Exception:
        # A refused or failed run leaves no folder of its own behind (the folders it created,
        # if they stayed empty); an interrupted one keeps it, as it always did.
        if created is not None:
            _remove_empty(Path(args.out), created)
        raise


def _first_missing(folder: Path) -> Path | None:
    """The outermost of ``folder`` and its parents that does not exist yet (None: it exists)."""
    missing = None
    for candidate in (folder, *folder.parents):
        if candidate.exists():
            break
        missing = candidate
    return missing


def _remove_empty(folder: Path, top: Path) -> None:
    for candidate in (folder, *folder.parents):
        try:
            candidate.rmdir()  # only an empty folder
        except OSError:
            return
        if candidate == top:
            return


def _train(args: argparse.Namespace) -> int:
    from ose_marl.running.run_files import run_files, run_lock

    config = build_config(args)
    if "elimination.start" in vars(args) and config.elimination.enabled:
        check_starts([config.elimination.start], config.episodes)
    _check_memory(config, record=args.record)
    files = run_files(config, args.out)
    # Held for the run's whole life: a second `train` of this run is refused, not lost.
    with run_lock(files) as lock:
        if lock.stale is not None:
            print_notes([
                f"took over the lock of process {lock.stale['pid']} "
                f"({lock.stale.get('command', '?')}), which has ended"
            ])  # fmt: skip
        return _train_locked(args, config, files)


def _train_locked(args: argparse.Namespace, config, files: RunFiles) -> int:
    from ose_marl.evaluation.reports import train_summary
    from ose_marl.learning.compiling import announce_compiling
    from ose_marl.learning.hooks import EpisodeCounter, FanOut
    from ose_marl.learning.training import TrainingInterrupted, train
    from ose_marl.running.run_files import check_run_files, save_run

    print_notes(check_run_files(files, force=args.force, count_episodes=_salvaged_episodes))
    # The recording is written under a hidden name and published whole when the run is saved.
    partial = files.partial_recording()
    dashboard = None
    if args.record:
        # rerun logs its writer's errors on stderr itself; the one-line error below says them.
        os.environ.setdefault("RUST_LOG", "off")
        from ose_marl import viz  # lazily: rerun is only needed when recording

        live = viz.SPAWN if args.spawn else args.connect
        if live == CONNECT_DEFAULT:
            live = viz.DEFAULT_VIEWER_URL
        dashboard = _GuardedRecording(
            viz.RunRecorder(
                partial,
                record_steps=args.record_steps,
                live=live,
                notify=lambda message: print_notes([message]),
            ),
            files.recording,
        )
    elif args.spawn or args.connect:
        raise ValueError("--spawn and --connect stream the recording: drop --no-record")
    stopped = None  # what a Ctrl-C kept: the one line to end with
    try:
        # Ctrl-C takes effect at the end of an episode, never inside compiled code, and keeps
        # the episodes done; one during the last episode is dropped: the run is saved whole.
        with DeferredInterrupt() as interrupt, progress_bar(config.episodes, "episode") as bar:
            # A cold numba cache: one line says so, and the bar says "compiling" until the
            # first episode is done.
            compiling = announce_compiling(
                ["protocol"],
                write=lambda line: bar.write(line, file=sys.stderr),
                eliminations=[config.elimination],
            )
            if compiling:
                bar.set_description("compiling")

            def episode_done(episode: int) -> None:
                if compiling and episode == 1:
                    bar.set_description("episodes")
                bar.update(1)
                if episode < config.episodes:
                    interrupt.check()

            # The dashboard first: an episode it has not recorded is never counted as done.
            recorder = FanOut(dashboard, EpisodeCounter(episode_done))
            try:
                result = train(config, recorder=recorder)
            except TrainingInterrupted as interrupted:
                stopped = _keep(interrupted.result, files, partial, recorded=args.record)
            else:
                save_run(result, files, recorded=args.record)
                if args.record:
                    os.replace(partial, files.recording)
            late = interrupt.pending
    except KeyboardInterrupt:  # not during training (Ctrl-C not deferred, outside the main thread)
        raise KeyboardInterrupt("interrupted: training stopped, nothing written") from None
    finally:
        partial.unlink(missing_ok=True)
    if stopped is not None:
        raise KeyboardInterrupt(stopped)
    if late:
        print_notes(
            ["Ctrl-C came once the last episode had begun: the run is complete and saved whole"]
        )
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


def _keep(result, files: RunFiles, partial: Path, *, recorded: bool) -> str:
    """Save what a stopped run did, as a run of its own names (``RunFiles.interrupted``), each
    file atomically; return the one line that says what was kept."""
    from ose_marl.running.run_files import save_run

    done, planned = result.episodes_done, result.config.episodes
    if done == 0:
        return "interrupted: training stopped before its first episode ended, nothing written"
    # Stopped after its last episode (a Ctrl-C that was not deferred), the run is whole.
    kept = files if done == planned else files.interrupted(done)
    save_run(result, kept, recorded=recorded)
    if recorded:
        # A free name: an interrupted one nothing has, or the run's own, checked before training.
        os.replace(partial, kept.recording)
    others = f"{kept.table}, .json and .rrd" if recorded else f"{kept.table} and .json"
    if done == planned:
        return f"interrupted after the last episode: kept the whole run in {others}"
    episodes = "the finished episode" if done == 1 else f"the {done} finished episodes"
    return f"interrupted after {done} of {planned} episodes: kept {episodes} in {others}"


def _salvaged_episodes(path: Path) -> int:
    """How many episodes a killed run's recording holds whole, made readable (RecordingError:
    it cannot be)."""
    from ose_marl.viz.reader import salvage_recording  # lazily: rerun, only for such a file

    return salvage_recording(path)


def _check_memory(config, *, record: bool) -> None:
    """The run and its recording, estimated together before anything is allocated or written."""
    from ose_marl.learning import memory

    world = config.map
    cells, robots = world.height * world.width, world.n_robots
    run = memory.run_bytes(config)
    parts = {memory.describe_run(config): run}
    hint = memory.RUN_HINT
    if record:
        parts[memory.describe_recording(config.episodes, robots, cells)] = memory.recording_bytes(
            config.episodes, robots, cells, elimination=config.elimination.enabled
        )
        available, _ = memory.available_memory()
        if available is None or run <= available:
            hint = "train without a recording (--no-record), or fewer --episodes"
        else:
            hint += ", and train without a recording (--no-record) or fewer --episodes"
    memory.check_memory(parts, hint)


def add_parser(commands) -> None:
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
