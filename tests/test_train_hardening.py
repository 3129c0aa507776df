"""The hardening of ``ose-marl train``, each defect reproduced as it was found.

The numbers in the section titles are the issue's items: 3 (two runs to one name), 4 (the
partial recordings of killed runs), 5 (Ctrl-C keeps nothing) and 14 (messages). Tests that start
``ose-marl`` as a process of its own do so where the defect lives in the process (signals, a
second process); they kill, by pid, only the processes they started, in teardown whatever
happens.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import polars as pl
import pytest
from cli_run import run

from ose_marl.config import EliminationConfig, TrainConfig
from ose_marl.running.folders import FolderLock
from ose_marl.running.run_files import check_run_files, run_files
from ose_marl.settings import MAX_RUN_NAME
from ose_marl.viz.rrd_files import END_OF_STREAM, FRAME_HEADER, RRD_HEADER_BYTES

CLI = [sys.executable, "-m", "ose_marl"]
#: Seconds a test waits at most for a process to reach a state or end.
PATIENCE = 120


def wait_for(condition, what: str, timeout: float = PATIENCE) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up after {timeout} s waiting for {what}")
        time.sleep(0.05)


@pytest.fixture
def processes():
    """Start processes with ``processes(argv)``; those still running are killed, by pid, in
    teardown."""
    started: list[subprocess.Popen] = []

    def start(argv, **options) -> subprocess.Popen:
        options.setdefault("stdout", subprocess.PIPE)
        options.setdefault("stderr", subprocess.PIPE)
        process = subprocess.Popen([str(arg) for arg in argv], text=True, **options)
        started.append(process)
        return process

    try:
        yield start
    finally:
        for process in started:
            if process.poll() is None:
                process.kill()
            process.communicate()


# -- 3. a run's name names every setting it was run with ----------------------------------------

#: A value other than the default for every setting ``TrainConfig.override`` takes.
VARIANTS = {
    "episodes": 40,
    "seed": 1,
    "map": "corridor",
    "max_cycles": 50,
    "rewards": (-1.0, 5.0, -3.0),
    "learner.algorithm": "sarsa_lambda",
    "learner.alpha": 0.2,
    "learner.gamma": 0.9,
    "learner.trace_decay": 0.1,
    "learner.epsilon0": 0.4,
    "learner.epsilon_schedule": "exponential",
    "learner.epsilon_decay": 0.9,
    "learner.traces": "replacing",
    "learner.trace_cutoff": 0.001,
    "learner.exploration_bonus": 1.0,
    "elimination.enabled": False,
    "elimination.start": 3,
    "elimination.insignificance_step": 0.5,
    "elimination.initial_threshold": 8.0,
    "elimination.threshold_warmup": 2.0,
    "elimination.connectivity": 8,
    "elimination.counters": "visited",
    "elimination.minimum": "non-strict",
    "elimination.eliminated_neighbours": "exclude",
    "elimination.threshold_schedule": "figure3",
    "elimination.protect_starts": True,
    "elimination.rule": "dead_end",
    "elimination.closed_after": 2,
    "elimination.timing": "step",
    "elimination.visited_guard": False,
    "elimination.path_bound.closed_after": 2,
    "elimination.path_bound.visited_guard": False,
    "elimination.path_bound.slack": 1,
    "elimination.path_bound.timing": "step",
    "elimination.protect_best_walk": True,
}
#: Both elimination rules, so that every elimination setting changes the run.
BOTH_RULES = TrainConfig(elimination=EliminationConfig(rule="ose+dead_end"))
#: Every rule at once: the path-bound rule's settings name it too.
ALL_RULES = TrainConfig(elimination=EliminationConfig(rule="ose+dead_end+path_bound"))


def test_the_default_settings_keep_their_names():
    assert TrainConfig(seed=3).run_name == "paper__q_lambda__p5__seed3"
    assert TrainConfig(elimination=EliminationConfig(enabled=False)).run_name == (
        "paper__q_lambda__pnone__seed0"
    )


def test_every_setting_tells_the_run_name_apart():
    assert set(VARIANTS) == set(TrainConfig.setting_names())  # a new field needs a variant here
    names = {setting: ALL_RULES.override({setting: value}).run_name
             for setting, value in VARIANTS.items()}  # fmt: skip
    assert len(set(names.values()) | {ALL_RULES.run_name}) == len(VARIANTS) + 1, names


@pytest.mark.parametrize(
    ("settings", "name"),
    [
        ({"episodes": 40, "seed": 3}, "paper__q_lambda__p5__episodes=40__seed3"),
        ({"learner.alpha": 0.2, "max_cycles": 50},
         "paper__q_lambda__p5__max_cycles=50__alpha=0.2__seed0"),
        ({"rewards": (-1, 5, -3), "elimination.protect_starts": True},
         "paper__q_lambda__p5__rewards=-1,5,-3__protect_starts=true__seed0"),
        # Without elimination its settings change nothing, and are not named.
        ({"elimination.enabled": False, "elimination.initial_threshold": 8.0},
         "paper__q_lambda__pnone__seed0"),
    ],
)  # fmt: skip
def test_a_setting_off_its_default_is_named_before_the_seed(settings, name):
    assert TrainConfig().override(settings).run_name == name


def test_values_that_differ_past_six_digits_get_different_names():
    close = [TrainConfig().override({"learner.alpha": alpha}) for alpha in (0.1234567, 0.1234571)]
    assert [config.run_name for config in close] == [
        "paper__q_lambda__p5__alpha=0.1234567__seed0",
        "paper__q_lambda__p5__alpha=0.1234571__seed0",
    ]
    bonus = TrainConfig().override({"learner.exploration_bonus": 0.1234567})
    assert bonus.run_name == "paper__q_lambda__p5__bonus0.1234567__seed0"


def test_too_many_settings_are_named_by_a_stable_digest():
    # Every setting the two rules read (the path bound's are refused: neither reads them).
    skip = ("elimination.enabled", "elimination.rule", "elimination.path_bound.")
    sections = {k: v for k, v in VARIANTS.items() if "." in k and not k.startswith(skip)}
    every = BOTH_RULES.override(sections)
    every = every.override({"episodes": 40, "max_cycles": 50, "rewards": (-1, 5, -3)})
    name = every.run_name
    assert re.fullmatch(r"paper__sarsa_lambda__p3-deadend-k2-step-noguard-bestwalk__bonus1__"
                        r"settings-[0-9a-f]{12}__seed0", name), name  # fmt: skip
    assert name == TrainConfig.from_dict(every.to_dict()).run_name
    assert every.override({"episodes": 41}).run_name != name


def test_a_map_name_too_long_for_a_file_name_is_cut_and_told_apart_by_its_content(tmp_path):
    names = []
    for goal_row in (0, 1):
        text = "0.G\n..." if goal_row == 0 else "0..\n..G"
        path = tmp_path / str(goal_row) / ("m" * 240 + ".txt")
        path.parent.mkdir()
        path.write_text(text + "\n")
        config = TrainConfig(map=str(path), episodes=2)
        names.append(config.run_name)
        assert len(config.run_name.encode()) <= MAX_RUN_NAME
        assert config.run_name.endswith(
            f"-{config.map.digest[:12]}__q_lambda__p5__episodes=2__seed0"
        )
    assert names[0] != names[1]


def test_two_trains_with_other_settings_keep_two_runs(tmp_path, capsys):
    for episodes in ("2", "3"):
        argv = ["train", "--episodes", episodes, "--map", "corridor", "--no-record"]
        assert run([*argv, "--out", tmp_path], capsys)[0] == 0
    assert sorted(path.name for path in tmp_path.iterdir()) == [
        f"corridor__q_lambda__p5__episodes={k}__seed0{suffix}"
        for k in (2, 3)
        for suffix in (".json", ".parquet")
    ]
    runs = [json.loads(path.read_text()) for path in sorted(tmp_path.glob("*.json"))]
    assert [document["config"]["episodes"] for document in runs] == [2, 3]
    assert [document["run_name"] for document in runs] == [path.stem for path in
                                                           sorted(tmp_path.glob("*.json"))]  # fmt: skip


def test_a_run_name_is_its_configs_whatever_the_order_of_the_settings():
    one = TrainConfig().override({"learner.alpha": 0.2, "episodes": 40})
    other = replace(TrainConfig(episodes=40), learner=replace(TrainConfig().learner, alpha=0.2))
    assert one.run_name == other.run_name == "paper__q_lambda__p5__episodes=40__alpha=0.2__seed0"


# -- 3. one process per run ---------------------------------------------------------------------

#: A run that trains for as long as a test needs it to.
ENDLESS = ["train", "--episodes", "1000000", "--no-record"]


def test_a_second_train_of_a_run_in_training_is_refused_naming_the_first(tmp_path, capsys):
    files = run_files(TrainConfig(episodes=2, map="corridor"), tmp_path)
    holder = FolderLock(tmp_path, name=files.lock.name, subject="the other run")
    holder.acquire()
    try:
        argv = ["train", "--episodes", "2", "--map", "corridor", "--out", tmp_path]
        status, out, err = run(argv, capsys)
    finally:
        holder.release()
    assert (status, out) == (2, "")
    assert err.startswith(
        f"ose-marl: error: run {files.name} in {tmp_path} is in use by process {os.getpid()} ("
    )
    assert err.endswith("; wait for it to end, or choose another --out\n") and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []  # nothing of the refused run, and the lock released


def test_runs_of_other_names_share_the_folder_while_one_trains(tmp_path, capsys):
    files = run_files(TrainConfig(episodes=1000000), tmp_path)
    holder = FolderLock(tmp_path, name=files.lock.name)
    holder.acquire()
    try:
        argv = ["train", "--episodes", "2", "--map", "corridor", "--no-record", "--out", tmp_path]
        assert run(argv, capsys)[0] == 0
    finally:
        holder.release()
    assert sorted(path.suffix for path in tmp_path.iterdir()) == [".json", ".parquet"]


def test_the_lock_of_a_killed_train_is_taken_over_with_a_note(tmp_path, capsys):
    name = "corridor__q_lambda__p5__episodes=2__seed0"
    record = {"pid": 2**22 + 1, "host": socket.gethostname(), "command": "ose-marl train (killed)"}
    (tmp_path / f".{name}.lock").write_text(json.dumps(record))
    argv = ["train", "--episodes", "2", "--map", "corridor", "--no-record", "--out", tmp_path]
    status, _, err = run(argv, capsys)
    assert status == 0
    assert err == (
        f"ose-marl: note: took over the lock of process {2**22 + 1} (ose-marl train (killed)), "
        "which has ended\n"
    )
    assert not (tmp_path / f".{name}.lock").exists()


@pytest.mark.slow  # CLI runs in subprocesses
def test_two_trains_of_one_run_at_once_one_trains_the_other_is_refused(tmp_path, processes):
    out = tmp_path / "r"
    lock = out / f".{TrainConfig(episodes=1000000).run_name}.lock"
    first = processes([*CLI, *ENDLESS, "--out", out])
    wait_for(lambda: lock.exists() or first.poll() is not None, "the first train to start")
    second = subprocess.run(
        [*CLI, *ENDLESS, "--out", str(out)], capture_output=True, text=True, timeout=PATIENCE
    )
    assert second.returncode == 2 and second.stdout == ""
    assert second.stderr.startswith(
        f"ose-marl: error: run {lock.name[1:-5]} in {out} is in use by process {first.pid} "
        f"(ose_marl {' '.join(ENDLESS)} --out {out}, since "
    )
    assert second.stderr.count("\n") == 1
    assert first.poll() is None  # the first trains on
    first.send_signal(signal.SIGKILL)
    first.wait(PATIENCE)
    assert sorted(path.name for path in out.iterdir()) == [lock.name]  # a killed holder's record


# -- 4. what killed runs leave: their own readable recording kept, only theirs touched ----------


def dead_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)  # fmt: skip
    return int(ended.stdout)


def as_if_killed(recording, partial, *, cut: bool = False) -> None:
    """``recording`` copied to ``partial`` as a killed writer leaves it: without rerun's end of
    stream and footer, and with ``cut`` a last frame cut short."""
    data = recording.read_bytes()
    offset = RRD_HEADER_BYTES
    while True:
        kind, length = FRAME_HEADER.unpack_from(data, offset)
        if kind == END_OF_STREAM:
            break
        offset += FRAME_HEADER.size + length
    partial.write_bytes(data[:offset] + (FRAME_HEADER.pack(1, 4096) + b"x" * 100 if cut else b""))


def started_only(partial) -> None:
    """A recording as a run killed in its first episode leaves it: its settings, no episode."""
    from ose_marl.envs.grid_navigation_v0 import parallel_env
    from ose_marl.learning.training import run_info
    from ose_marl.viz import RunRecorder

    config = TrainConfig(episodes=2, map="corridor")
    started = partial.with_name("started.rrd")
    recorder = RunRecorder(started)
    recorder.on_run_start(run_info(config, parallel_env(map=config.map)))
    shutil.copyfile(started, partial)
    recorder.on_run_end(False)
    started.unlink()


#: The run the tests below train, and its name.
KILLED = ["train", "--episodes", "2", "--map", "corridor", "--no-record"]
KILLED_NAME = "corridor__q_lambda__p5__episodes=2__seed0"


@pytest.mark.parametrize("cut", [False, True], ids=["between-frames", "inside-a-frame"])
def test_train_keeps_its_killed_runs_readable_recording_under_a_name_saying_what_it_holds(
    cut, recorded, tmp_path, capsys
):
    pid = dead_pid()
    partial = tmp_path / f".{KILLED_NAME}.rrd.{pid}.0a1b2c3d.partial"
    as_if_killed(recorded[0], partial, cut=cut)
    status, _, err = run([*KILLED, "--out", tmp_path], capsys)
    assert status == 0, err
    kept = tmp_path / f"{KILLED_NAME}.interrupted-12-episodes.rrd"
    assert err == (
        f"ose-marl: note: kept {kept}: the 12 finished episodes that a killed run of "
        f"{KILLED_NAME} recorded (left as {partial.name})\n"
    )
    from ose_marl.viz import load_recording

    assert load_recording(kept).episodes == list(range(1, 13))
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted(
        [kept.name, f"{KILLED_NAME}.json", f"{KILLED_NAME}.parquet"]
    )


def test_train_touches_only_its_own_runs_leftovers(recorded, tmp_path, capsys):
    pid = dead_pid()
    other = "corridor__q_lambda__p5__episodes=3__seed0"  # another run in the same folder
    mine_unreadable = f".{KILLED_NAME}.rrd.{pid}.0a1b2c3d.partial"
    mine_half_written = f".{KILLED_NAME}.parquet.{pid}.deadbeef.tmp"
    mine_empty = f".{KILLED_NAME}.rrd.{pid}.0a1b2c3e.partial"
    left = [
        f".{other}.rrd.{pid}.0a1b2c3d.partial",  # another run's, readable or not
        f".{other}.parquet.{pid}.deadbeef.tmp",
        f".{KILLED_NAME}.rrd.{os.getpid()}.0a1b2c3d.partial",  # a process that still runs
        "notes.partial",
        f"{KILLED_NAME}.interrupted-7-episodes.rrd",  # kept before: never touched
    ]
    for name in [mine_unreadable, mine_half_written, *left]:
        (tmp_path / name).write_text("x")
    shutil.copyfile(recorded[0], tmp_path / left[0])
    started_only(tmp_path / mine_empty)
    status, _, err = run([*KILLED, "--out", tmp_path], capsys)
    assert status == 0, err
    assert err.splitlines() == [
        f"ose-marl: note: removed {tmp_path / mine_half_written}, left half-written by a killed "
        "run",
        f"ose-marl: note: removed {tmp_path / mine_unreadable}: a killed run's recording that "
        "cannot be read (not a rerun recording (.rrd))",
        f"ose-marl: note: removed {tmp_path / mine_empty}: a killed run's recording that holds "
        "no finished episode",
    ]
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted(
        [*left, f"{KILLED_NAME}.json", f"{KILLED_NAME}.parquet"]
    )


def test_a_second_kept_recording_of_as_many_episodes_takes_the_next_name(recorded, tmp_path):
    files = run_files(TrainConfig(episodes=2, map="corridor"), tmp_path)
    first = tmp_path / f"{KILLED_NAME}.interrupted-12-episodes.rrd"
    first.write_bytes(b"kept before")
    as_if_killed(recorded[0], tmp_path / f".{KILLED_NAME}.rrd.{dead_pid()}.0a1b2c3d.partial")
    from ose_marl.viz.reader import salvage_recording

    (note,) = check_run_files(files, force=False, count_episodes=salvage_recording)
    assert note.startswith(f"kept {tmp_path / KILLED_NAME}.interrupted-12-episodes-2.rrd: ")
    assert first.read_bytes() == b"kept before"


def test_a_library_caller_without_a_reader_leaves_killed_recordings_alone(tmp_path):
    files = run_files(TrainConfig(episodes=2, map="corridor"), tmp_path)
    partial = tmp_path / f".{KILLED_NAME}.rrd.{dead_pid()}.0a1b2c3d.partial"
    partial.write_text("x")
    assert check_run_files(files, force=False) == []
    assert partial.exists()


@pytest.mark.slow  # a CLI run in a subprocess, killed
def test_a_run_killed_while_it_records_is_kept_episode_for_episode(tmp_path, processes):
    from ose_marl.learning.training import train
    from ose_marl.viz import load_recording
    from ose_marl.viz.reader import salvage_recording

    config = TrainConfig(episodes=100000, map="corridor")
    files = run_files(config, tmp_path)
    process = processes([*CLI, "train", "--episodes", "100000", "--map", "corridor",
                         "--out", tmp_path])  # fmt: skip

    def recorded_enough() -> bool:
        """Whether a copy of the recording, as far as it is written, holds 3 episodes whole."""
        if process.poll() is not None:
            return True
        partials = list(tmp_path.glob(f".{files.name}.rrd.*.partial"))
        if not partials:
            return False
        copy = scratch / "copy.rrd"
        shutil.copyfile(partials[0], copy)
        try:
            return salvage_recording(copy) >= 3
        except ValueError:  # not even the run's settings yet
            return False

    scratch = tmp_path.parent / f"{tmp_path.name}-scratch"
    scratch.mkdir()
    wait_for(recorded_enough, "the run to record some episodes")
    assert process.poll() is None, process.communicate()
    process.send_signal(signal.SIGKILL)
    process.wait(PATIENCE)
    (note,) = check_run_files(files, force=False, count_episodes=salvage_recording)
    (kept,) = tmp_path.glob("*.interrupted-*.rrd")
    episodes = int(re.fullmatch(rf"{re.escape(files.name)}\.interrupted-(\d+)-episodes\.rrd",
                                kept.name).group(1))  # fmt: skip
    assert episodes >= 1 and note.startswith(f"kept {kept}: the {episodes} finished episode")
    recording = load_recording(kept)
    assert recording.episodes == list(range(1, episodes + 1))
    # The same seed, the same episodes: the killed run's are those of a run of as many.
    again = train(config.override({"episodes": episodes})).table
    assert recording.metrics.equals(again)


# -- 5. Ctrl-C keeps the episodes done -------------------------------------------------------------

#: A run of three episodes on the corridor, and its name.
THREE = ["train", "--episodes", "3", "--map", "corridor"]
THREE_CONFIG = TrainConfig(episodes=3, map="corridor")


def stop_at(monkeypatch, episode: int, *, signal_it: bool = False) -> None:
    """Ctrl-C at the end of ``episode``: a KeyboardInterrupt raised there, or with ``signal_it``
    a real SIGINT to this process, which ``train`` defers to its next check."""
    from ose_marl.learning import hooks

    original = hooks.EpisodeCounter.on_episode_end

    def ctrl_c(self, number, learners, rows):
        if number == episode:
            if not signal_it:
                raise KeyboardInterrupt
            os.kill(os.getpid(), signal.SIGINT)
        original(self, number, learners, rows)

    monkeypatch.setattr(hooks.EpisodeCounter, "on_episode_end", ctrl_c)


@pytest.mark.parametrize("record", [True, False], ids=["recorded", "no-record"])
@pytest.mark.parametrize("signal_it", [False, True], ids=["raised", "sigint"])
def test_ctrl_c_keeps_the_episodes_done_marked_as_interrupted(
    record, signal_it, tmp_path, capsys, monkeypatch
):
    from ose_marl.learning.training import train

    stop_at(monkeypatch, 2, signal_it=signal_it)
    flags = [] if record else ["--no-record"]
    status, out, err = run([*THREE, *flags, "--out", tmp_path], capsys)
    stem = tmp_path / f"{THREE_CONFIG.run_name}.interrupted-2-episodes"
    others = ", .json and .rrd" if record else " and .json"
    assert (status, out) == (130, "")
    assert err == (
        f"ose-marl: interrupted after 2 of 3 episodes: kept the 2 finished episodes in "
        f"{stem}.parquet{others}\n"
    )
    suffixes = [".json", ".parquet", *([".rrd"] if record else [])]
    assert sorted(path.name for path in tmp_path.iterdir()) == [f"{stem.name}{s}" for s in suffixes]
    table = pl.read_parquet(f"{stem}.parquet")
    # The same seed, the same episodes: those of the uninterrupted run.
    assert table.equals(train(THREE_CONFIG).table.filter(pl.col("episode") <= 2))
    document = json.loads(Path(f"{stem}.json").read_text())
    assert document["interrupted"] == {"episodes_done": 2, "episodes": 3}
    assert document["run_name"] == THREE_CONFIG.run_name
    assert TrainConfig.from_dict(document["config"]) == THREE_CONFIG  # the run to do again
    assert document["outputs"]["table"] == f"{stem}.parquet"
    if record:
        from ose_marl.viz import load_recording

        recording = load_recording(f"{stem}.rrd")
        assert recording.episodes == [1, 2] and recording.completed is False
        assert recording.metrics.equals(table)


def test_a_second_ctrl_c_at_as_many_episodes_keeps_both(tmp_path, capsys, monkeypatch):
    stop_at(monkeypatch, 2)
    for _ in range(2):
        assert run([*THREE, "--no-record", "--out", tmp_path], capsys)[0] == 130
    stem = f"{THREE_CONFIG.run_name}.interrupted-2-episodes"
    assert sorted(path.name for path in tmp_path.iterdir()) == [
        f"{stem}-2.json", f"{stem}-2.parquet", f"{stem}.json", f"{stem}.parquet"
    ]  # fmt: skip
    # The interrupted run's files are not the run's: the whole run can still be trained.
    monkeypatch.undo()
    assert run([*THREE, "--no-record", "--out", tmp_path], capsys)[0] == 0


@pytest.mark.parametrize("signal_it", [False, True], ids=["raised-after", "sigint"])
def test_ctrl_c_during_the_last_episode_saves_the_run_whole(
    signal_it, tmp_path, capsys, monkeypatch
):
    from ose_marl.learning.training import train

    stop_at(monkeypatch, 3, signal_it=signal_it)
    status, out, err = run([*THREE, "--no-record", "--out", tmp_path], capsys)
    if signal_it:  # deferred past the last check: the run ends as usual
        assert status == 0
        assert err == (
            "ose-marl: note: Ctrl-C came once the last episode had begun: the run is complete "
            "and saved whole\n"
        )
        assert f"wrote per-episode table:  {tmp_path / THREE_CONFIG.run_name}.parquet" in out
    else:  # a KeyboardInterrupt that was not deferred stops the command, after the last episode
        assert (status, out) == (130, "")
        assert err == (
            "ose-marl: interrupted after the last episode: kept the whole run in "
            f"{tmp_path / THREE_CONFIG.run_name}.parquet and .json\n"
        )
    assert sorted(path.name for path in tmp_path.iterdir()) == [
        f"{THREE_CONFIG.run_name}.json", f"{THREE_CONFIG.run_name}.parquet"
    ]  # fmt: skip
    table = pl.read_parquet(tmp_path / f"{THREE_CONFIG.run_name}.parquet")
    assert table.equals(train(THREE_CONFIG).table)
    document = json.loads((tmp_path / f"{THREE_CONFIG.run_name}.json").read_text())
    assert "interrupted" not in document


def test_a_library_caller_gets_the_episodes_done_and_saves_them_as_the_cli_does(tmp_path):
    import ose_marl
    from ose_marl.learning.hooks import NullRecorder
    from ose_marl.running.run_files import save_run

    class CtrlCAfterTwo(NullRecorder):
        def on_episode_end(self, episode, learners, rows):
            if episode == 2:
                raise KeyboardInterrupt

    with pytest.raises(ose_marl.TrainingInterrupted) as caught:
        ose_marl.train(THREE_CONFIG, recorder=CtrlCAfterTwo())
    assert isinstance(caught.value, KeyboardInterrupt)
    result = caught.value.result
    assert result.episodes_done == 2
    assert result.table.equals(ose_marl.train(THREE_CONFIG).table.filter(pl.col("episode") <= 2))
    kept = run_files(THREE_CONFIG, tmp_path).interrupted(result.episodes_done)
    save_run(result, kept, recorded=False)
    document = json.loads(kept.config.read_text())
    assert document["interrupted"] == {"episodes_done": 2, "episodes": 3}
    assert pl.read_parquet(kept.table).equals(result.table)


@pytest.mark.slow  # a CLI run in a subprocess, sent SIGINT
def test_sigint_to_a_recording_train_keeps_its_episodes(tmp_path, processes):
    from ose_marl.learning.training import train
    from ose_marl.viz import load_recording
    from ose_marl.viz.reader import salvage_recording

    config = TrainConfig(episodes=100000, map="corridor")
    process = processes([*CLI, "train", "--episodes", "100000", "--map", "corridor",
                         "--out", tmp_path])  # fmt: skip
    scratch = tmp_path.parent / f"{tmp_path.name}-scratch"
    scratch.mkdir()

    def recorded_some() -> bool:
        if process.poll() is not None:
            return True
        partials = list(tmp_path.glob(f".{config.run_name}.rrd.*.partial"))
        if not partials:
            return False
        shutil.copyfile(partials[0], scratch / "copy.rrd")
        try:
            return salvage_recording(scratch / "copy.rrd") >= 3
        except ValueError:
            return False

    wait_for(recorded_some, "the run to record some episodes")
    assert process.poll() is None, process.communicate()
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=PATIENCE)
    assert (process.returncode, out) == (130, "")
    found = re.fullmatch(
        r"ose-marl: interrupted after (\d+) of 100000 episodes: kept the \1 finished episodes in "
        r"(.*)\.parquet, \.json and \.rrd\n",
        err,
    )
    assert found, err
    episodes, stem = int(found.group(1)), found.group(2)
    assert stem == f"{tmp_path / config.run_name}.interrupted-{episodes}-episodes"
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted(
        f"{Path(stem).name}{suffix}" for suffix in (".json", ".parquet", ".rrd")
    )  # nothing hidden left: no lock, no partial
    again = train(config.override({"episodes": episodes})).table
    assert pl.read_parquet(f"{stem}.parquet").equals(again)
    assert json.loads(Path(f"{stem}.json").read_text())["interrupted"] == {
        "episodes_done": episodes, "episodes": 100000
    }  # fmt: skip
    assert load_recording(f"{stem}.rrd").episodes == list(range(1, episodes + 1))


# -- 14. messages ----------------------------------------------------------------------------------

#: One past the largest seed, 2**62 + 1.
PAST_SEED = "4611686018427387905"


@pytest.mark.parametrize("command", ["train", "table1", "experiment"])
def test_a_seed_out_of_range_names_the_flag_and_its_range(command, tmp_path, capsys):
    status, out, err = run([command, "--seed", PAST_SEED, "--out", tmp_path / "x"], capsys)
    assert (status, out) == (2, "")
    assert err == (
        f"ose-marl: error: --seed {PAST_SEED} is out of range: must be an integer in "
        "[0, 4611686018427387904]\n"
    )
    assert not (tmp_path / "x").exists()


def test_the_largest_seed_is_taken(tmp_path, capsys):
    argv = ["train", "--seed", str(2**62), *KILLED[1:], "--out", tmp_path]
    assert run(argv, capsys)[0] == 0


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--alpha", "1.5"], "--alpha 1.5 is out of range: must be in (0, 1]"),
        (["--lambda", "2"], "--trace-decay 2.0 is out of range: must be in [0, 1]"),  # an alias
        (["--rule", "deadend"], "--rule deadend is out of range: must be one of ose, dead_end, "
                                "ose+dead_end, path_bound, ose+path_bound, dead_end+path_bound, "
                                "ose+dead_end+path_bound"),
        (["--rewards=-1,1e7,-2"], "--rewards -1,1e+07,-2 is out of range: must be in "
                                  "[-1000000, 1000000]"),
    ],
)  # fmt: skip
def test_a_flags_value_refused_is_named_by_the_flag(flags, message, tmp_path, capsys):
    status, _, err = run(["train", *flags, "--out", tmp_path], capsys)
    assert (status, err) == (2, f"ose-marl: error: {message}\n")


@pytest.mark.parametrize(
    ("name", "text", "key"),
    [
        ("run.toml", "episodes = 0\n", "episodes=0"),
        ("run.toml", "[learner]\nalpha = 5\n", "learner.alpha=5"),
        ("run.toml", "learner.alpha = 5\n", "learner.alpha=5"),
        ("run.json", '{"max_cycles": 0}', "max_cycles=0"),
        # A run's own .json holds its config under "config".
        ("run.json", '{"config": {"episodes": 0}, "run_name": "x"}', "config.episodes=0"),
    ],
)
def test_a_config_files_value_refused_is_named_by_its_key_as_the_file_spells_it(
    name, text, key, tmp_path, capsys
):
    path = tmp_path / name
    path.write_text(text)
    status, _, err = run(["train", "--config", path, "--out", tmp_path / "x"], capsys)
    assert status == 2 and err.count("\n") == 1
    assert err.startswith(f"ose-marl: error: config file {path}: {key} is out of range: must be ")
    assert "training." not in err


def test_a_flag_over_a_config_file_is_named_as_the_flag(tmp_path, capsys):
    path = tmp_path / "run.toml"
    path.write_text("episodes = 3\n")
    status, _, err = run(["train", "--config", path, "--episodes", "0"], capsys)
    assert (status, err) == (
        2,
        "ose-marl: error: --episodes 0 is out of range: must be an integer in [1, 1000000]\n",
    )


@pytest.mark.parametrize("size", ["-5x5", "5by5", "x5", "5x"])
def test_a_size_that_is_no_size_says_what_to_type(size, capsys):
    status, out, err = run(["maps", "generate", "maze", "--size", size], capsys)
    assert (status, out) == (2, "")
    assert err == (
        "ose-marl: error: argument --size: must be HEIGHTxWIDTH, two whole numbers such as "
        f"21x21, not {size!r} (see ose-marl maps --help)\n"
    )


def test_rewards_that_start_with_a_minus_are_taken_without_an_equals_sign(tmp_path, capsys):
    for form in (["--rewards", "-1,5,-3"], ["--rewards=-1,5,-3"]):
        status, _, err = run([*KILLED, *form, "--out", tmp_path / form[0]], capsys)
        assert status == 0, err
    name = "corridor__q_lambda__p5__episodes=2__rewards=-1,5,-3__seed0.parquet"
    tables = [
        pl.read_parquet(tmp_path / folder / name) for folder in ("--rewards", "--rewards=-1,5,-3")
    ]
    assert tables[0].equals(tables[1])
    status, _, err = run(["train", "--rewards", "-1,x,-2"], capsys)
    assert status == 2
    assert err.startswith("ose-marl: error: argument --rewards: '-1,x,-2' is not three numbers")


def test_only_a_dashed_number_is_attached_to_its_flag():
    from ose_marl.cli.options import attach_dashed_values

    assert attach_dashed_values(["train", "--rewards", "-1,5,-3", "--seed", "-1"]) == [
        "train", "--rewards=-1,5,-3", "--seed", "-1"
    ]  # fmt: skip
    assert attach_dashed_values(["train", "--rewards", "--episodes", "3"]) == [
        "train", "--rewards", "--episodes", "3"
    ]  # fmt: skip
    assert attach_dashed_values(["maps", "--size", "-.5x5"]) == ["maps", "--size=-.5x5"]
    assert attach_dashed_values(["x", "--", "--size", "-5x5"]) == ["x", "--", "--size", "-5x5"]
    assert attach_dashed_values(["train", "--rewards"]) == ["train", "--rewards"]


@pytest.mark.slow  # a viewer in a subprocess
def test_view_web_prints_one_address_for_its_one_viewer(recorded, tmp_path, processes):
    environment = {key: value for key, value in os.environ.items() if key != "RUST_LOG"}
    with open(tmp_path / "stderr", "w") as stderr:
        server = processes([*CLI, "view", "--web", recorded[0]], env=environment, stderr=stderr)
        line = server.stdout.readline()
        assert line.startswith("Web viewer at "), line
        time.sleep(1)  # rerun's own log lines, had they come, are out by now
        server.send_signal(signal.SIGINT)
        rest, _ = server.communicate(timeout=PATIENCE)
    origin = line.split()[3].split("/?")[0]  # http://127.0.0.1:PORT
    output = line + rest + (tmp_path / "stderr").read_text()
    assert output.count(origin) == 1, output
    assert "Hosting a web-viewer" not in output


@pytest.mark.parametrize("details", [False, True])
def test_inspect_indents_every_line_of_the_configuration_block(details, recorded, capsys):
    status, out, _ = run(["inspect", recorded[0], *(["--details"] if details else [])], capsys)
    assert status == 0
    lines = out.splitlines()
    start = lines.index("configuration:") + 1
    block = lines[start : lines.index("", start)]
    assert block and all(line.startswith("  ") for line in block), block
    rows = recorded[1].config.map.to_text().splitlines()
    assert lines[start + block.index("  map.text =") + 1 :][: len(rows)] == [
        f"    {row}" for row in rows
    ]
