"""Issue 12: every defect found by trying to break ose-marl, each reproduced as it was found.

The numbers in the section titles are the issue's items. Tests that start ``ose-marl`` as a
process of its own do so where the defect lives in the process (signals, pipes, kill -9,
capabilities, rerun's own logging); they kill, by pid, only the processes they started and
those processes' children, in teardown whatever happens.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import polars as pl
import pytest
from cli_run import run

from ose_marl.config import TrainConfig
from ose_marl.running.experiments import run_experiment
from ose_marl.running.folders import LOCK_FILE, FolderInUseError, FolderLock, folder_lock
from ose_marl.studies.table1 import run_table1

CLI = [sys.executable, "-m", "ose_marl"]
#: A small experiment of two configurations, in this process.
SMALL = ["experiment", "--runs", "2", "--episodes", "3", "--algorithms", "q_lambda",
         "--elimination-starts", "none,2", "--workers", "1"]  # fmt: skip
#: What SMALL writes.
SMALL_FILES = ["configs/ose-q-lambda-p2.parquet", "configs/q-lambda.parquet", "episodes.parquet",
               "experiment.json", "study.json", "summary.parquet"]  # fmt: skip
#: What a kill test's experiment runs: robots that walk at random (epsilon 1) for up to 5000
#: steps an episode, so that it works long enough to be killed while it works.
LONG = ["experiment", "--runs", "200", "--episodes", "50", "--epsilon-schedule", "constant",
        "--epsilon0", "1.0", "--max-cycles", "5000", "--algorithms", "q_lambda",
        "--elimination-starts", "none,1"]  # fmt: skip
#: Seconds a test waits at most for a process to reach a state or end.
PATIENCE = 120


def files_under(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (hidden ones too) by relative path, with its bytes."""
    return {
        str(path.relative_to(folder)): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }


def wait_for(condition, what: str, timeout: float = PATIENCE) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up after {timeout} s waiting for {what}")
        time.sleep(0.05)


def process_state(pid: int) -> str | None:
    """The state letter of process ``pid`` (Z for a zombie), None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rfind(")") + 2]


def running(pid: int) -> bool:
    return process_state(pid) not in (None, "Z")


def children(pid: int) -> list[int]:
    """The pids of the running processes whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                text = (entry / "stat").read_text()
            except OSError:
                continue
            fields = text[text.rfind(")") + 2 :].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                found.append(int(entry.name))
    return found


def dead_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)  # fmt: skip
    return int(ended.stdout)


class Processes:
    """The processes a test starts. ``stop_all`` kills those still running, and every child
    they were seen with, by pid."""

    def __init__(self) -> None:
        self.started: list[subprocess.Popen] = []
        self.seen: set[int] = set()

    def start(self, argv, **options) -> subprocess.Popen:
        options.setdefault("stdout", subprocess.PIPE)
        options.setdefault("stderr", subprocess.PIPE)
        process = subprocess.Popen(argv, text=True, **options)
        self.started.append(process)
        self.seen.add(process.pid)
        return process

    def note_children(self, pid: int) -> list[int]:
        found = children(pid)
        self.seen.update(found)
        return found

    def stop_all(self) -> None:
        for pid in self.seen:
            if running(pid):
                os.kill(pid, signal.SIGKILL)
        for process in self.started:
            process.kill()
            process.communicate()


@pytest.fixture
def processes():
    started = Processes()
    try:
        yield started
    finally:
        started.stop_all()


# -- 1. one process per output folder -----------------------------------------------------------


HOLDER = """
import sys, time
from ose_marl.running.folders import folder_lock
with folder_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(600)
"""


def test_a_folder_in_use_is_refused_naming_its_holder_and_freed_by_its_death(
    tmp_path, capsys, processes
):
    out = tmp_path / "X"
    assert run([*SMALL, "--out", out], capsys)[0] == 0
    before = files_under(out)
    holder = processes.start([*CLI[:1], "-c", HOLDER, str(out)])
    assert holder.stdout.readline() == "held\n"

    status, stdout, err = run([*SMALL, "--seed", "8", "--out", out, "--force"], capsys)
    assert (status, stdout) == (2, "")
    assert err.startswith(f"ose-marl: error: output folder {out} is in use by process "
                          f"{holder.pid} (")  # fmt: skip
    assert err.endswith("); wait for it to end, or choose another --out\n")
    assert err.count("\n") == 1
    assert set(files_under(out)) == {*before, LOCK_FILE}  # nothing removed, nothing mixed
    assert all(files_under(out)[name] == data for name, data in before.items())

    holder.kill()  # kill -9: the holder cannot clean up; its lock record stays behind
    holder.wait()
    assert json.loads((out / LOCK_FILE).read_text())["pid"] == holder.pid
    status, _, err = run([*SMALL, "--seed", "8", "--out", out, "--force"], capsys)
    assert status == 0, err
    assert f"ose-marl: note: took over the lock of process {holder.pid} (" in err
    assert pl.read_parquet(out / "episodes.parquet")["seed"].unique().sort().to_list() == [8, 9]
    assert not (out / LOCK_FILE).exists()


def test_table1_holds_the_folder_for_its_report_too(tmp_path, processes):
    out = tmp_path / "t1"
    holder = processes.start([*CLI[:1], "-c", HOLDER, str(out)])
    assert holder.stdout.readline() == "held\n"
    with pytest.raises(FolderInUseError, match=f"in use by process {holder.pid} "):
        run_table1(TrainConfig(episodes=2), 1, out=out, workers=1, progress=False)
    assert sorted(path.name for path in out.iterdir()) == [LOCK_FILE]


def write_record(folder: Path, **record) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / LOCK_FILE).write_text(json.dumps(record))


def live_record(pid: int) -> dict:
    from ose_marl.pids import process_start_time

    return {"pid": pid, "start_time": process_start_time(pid), "host": os.uname().nodename,
            "command": "ose-marl experiment", "since": "today"}  # fmt: skip


@pytest.fixture
def no_flock(monkeypatch):
    """A file system whose flock is not shared between processes: only the record decides."""
    import errno

    from ose_marl.running import folders as folder

    def unsupported(descriptor, operation):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(folder.fcntl, "flock", unsupported)


def test_a_record_naming_a_running_process_refuses_even_without_flock(
    tmp_path, processes, no_flock
):
    sleeper = processes.start(["sleep", "600"])
    write_record(tmp_path, **live_record(sleeper.pid))
    with pytest.raises(FolderInUseError, match=f"in use by process {sleeper.pid} "), \
            folder_lock(tmp_path):  # fmt: skip
        pass
    assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == sleeper.pid


def test_a_reused_pid_does_not_hold_the_lock(tmp_path, processes, no_flock):
    # The pid runs, but it is a later process than the one that wrote the record.
    sleeper = processes.start(["sleep", "600"])
    record = live_record(sleeper.pid)
    write_record(tmp_path, **{**record, "start_time": record["start_time"] - 1})
    with folder_lock(tmp_path) as lock:
        assert lock.stale["pid"] == sleeper.pid
        assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == os.getpid()
    assert not (tmp_path / LOCK_FILE).exists()


def test_a_dead_or_zombie_holder_does_not_hold_the_lock(tmp_path, no_flock):
    pid = dead_pid()
    write_record(tmp_path, **{**live_record(os.getpid()), "pid": pid, "start_time": 1})
    with folder_lock(tmp_path) as lock:
        assert lock.stale["pid"] == pid
    zombie = subprocess.Popen(["true"])  # not waited for: a zombie until reaped
    wait_for(lambda: process_state(zombie.pid) == "Z", "a zombie")
    write_record(tmp_path, **live_record(zombie.pid))
    with folder_lock(tmp_path) as lock:
        assert lock.stale["pid"] == zombie.pid
    zombie.wait()


def test_a_record_from_another_host_says_how_to_free_the_folder(tmp_path, no_flock):
    write_record(tmp_path, **{**live_record(os.getpid()), "host": "elsewhere", "pid": 12})
    with pytest.raises(FolderInUseError) as refused, folder_lock(tmp_path):
        pass
    assert str(refused.value) == (
        f"output folder {tmp_path} is in use by process 12 on host elsewhere (ose-marl "
        f"experiment, since today); wait for it to end, or choose another --out; if it has "
        f"ended, delete {tmp_path / LOCK_FILE}"
    )


def test_the_lock_is_reentrant_in_one_process_and_released_by_the_outermost(tmp_path):
    with folder_lock(tmp_path) as outer:
        with folder_lock(tmp_path) as inner:
            assert inner is outer
        assert (tmp_path / LOCK_FILE).exists()
        with pytest.raises(FolderInUseError):  # another holder in this process is refused
            FolderLock(tmp_path).acquire()
    assert not (tmp_path / LOCK_FILE).exists()


def test_what_a_killed_run_left_does_not_make_a_folder_non_empty(tmp_path, capsys):
    out = tmp_path / "X"
    pid = dead_pid()
    write_record(out, pid=pid, start_time=1, host=os.uname().nodename, command="killed")
    (out / f".experiment.json.{pid}.0123abcd.tmp").write_text("{")
    status, _, err = run([*SMALL, "--out", out], capsys)
    assert status == 0, err
    removed = f".experiment.json.{pid}.0123abcd.tmp"
    assert f"ose-marl: note: removed what killed processes left half-written: {removed}\n" in err
    assert f"ose-marl: note: took over the lock of process {pid} (killed), which has ended" in err
    assert sorted(files_under(out)) == SMALL_FILES


# -- 2. resume checks the map's content ------------------------------------------------------------


def test_resume_refuses_a_map_file_edited_after_the_run_was_killed(tmp_path, capsys, monkeypatch):
    from ose_marl.running import backends

    world = tmp_path / "m.txt"
    world.write_text("0......#\n.#####.G\n1......#\n")
    out = tmp_path / "X"
    argv = [*SMALL, "--map", world, "--out", out]
    real = backends.run_task

    def killed_in_second(task):
        if task.index == 1:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(backends, "run_task", killed_in_second)
    assert run(argv, capsys)[0] == 130
    monkeypatch.setattr(backends, "run_task", real)
    world.write_text("0......#\n.####..G\n1......#\n")  # one obstacle fewer
    status, _, err = run([*argv, "--resume"], capsys)
    assert status == 2
    assert err == (
        f"ose-marl: error: cannot resume in {out}: it holds a different experiment "
        "(configuration 1: map content differs); repeat the original command with --resume, "
        "or pass --force to start over\n"
    )
    world.write_text("0......#\n.#####.G\n1......#\n")  # back as it was: resumes
    assert run([*argv, "--resume"], capsys)[0] == 0


# -- 3. corrupt files on resume --------------------------------------------------------------------


def corrupt(kind: str, path: Path, good: pl.DataFrame) -> None:
    data = path.read_bytes()
    if kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "garbage":
        path.write_bytes(b"PAR1 not really\n" * 40)
    elif kind == "other columns":
        good.drop("threshold").write_parquet(path)
    elif kind == "fewer rows":
        good.head(5).write_parquet(path)
    elif kind == "other seeds":
        good.with_columns(pl.col("seed") + 100).write_parquet(path)


CORRUPT_REASONS = {
    "truncated": "unreadable (",
    "empty": "unreadable (",
    "garbage": "unreadable (",
    "other columns": "not a configuration's table (other columns)",
    "fewer rows": "incomplete (5 rows where 2 runs have 18)",
    "other seeds": "not runs 0..1 with seeds 0..1",
}


@pytest.mark.parametrize("kind", list(CORRUPT_REASONS))
def test_a_corrupt_configuration_file_is_named_and_re_run(kind, tmp_path, capsys):
    out = tmp_path / "X"
    assert run([*SMALL, "--out", out], capsys)[0] == 0
    reference = files_under(out)
    path = out / "configs" / "q-lambda.parquet"
    corrupt(kind, path, pl.read_parquet(path))
    status, _, err = run([*SMALL, "--out", out, "--resume"], capsys)
    assert status == 0, err
    note = f"ose-marl: note: {path} is {CORRUPT_REASONS[kind]}"
    assert note in err and err.count("ose-marl: note:") == 1
    assert ": re-running 'Q(lambda)'\n" in err
    assert files_under(out) == reference


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        ("[1, 2]", "holds list, not an experiment's settings; pass --force to start over"),
        ('"experiment"', "holds str, not an experiment's settings; pass --force to start over"),
        ("", "is unreadable (Expecting value: line 1 column 1 (char 0)); pass --force"),
        ('{"runs": 2', "is unreadable (Expecting ',' delimiter"),
    ],
)
def test_a_corrupt_experiment_json_is_named_with_what_to_do(content, problem, tmp_path, capsys):
    out = tmp_path / "X"
    assert run([*SMALL, "--out", out], capsys)[0] == 0
    (out / "experiment.json").write_text(content)
    status, _, err = run([*SMALL, "--out", out, "--resume"], capsys)
    assert status == 2
    assert err.startswith(f"ose-marl: error: cannot resume in {out}: {out}/experiment.json ")
    assert problem in err and err.count("\n") == 1
    assert run([*SMALL, "--out", out, "--force"], capsys)[0] == 0


# -- 4. workers end with their parent --------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM], ids=["kill-9", "kill-TERM"])
def test_workers_end_when_the_experiment_process_is_killed(how, tmp_path, processes):
    # Worker processes run PettingZoo tasks (the fast engine runs on threads in this process).
    command = [*CLI, *LONG, "--engine", "pettingzoo", "--workers", "2", "--out", tmp_path / "X"]
    main_process = processes.start(command)

    def two_workers() -> bool:
        workers = []
        for pid in processes.note_children(main_process.pid):
            with contextlib.suppress(OSError):  # a child that ended meanwhile
                if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    workers.append(pid)
        return len(workers) == 2

    wait_for(two_workers, "the experiment's two workers")
    family = processes.note_children(main_process.pid)
    os.kill(main_process.pid, how)
    main_process.wait(PATIENCE)
    wait_for(lambda: not any(running(pid) for pid in family), "every worker to end")


# -- 5. the interrupt message counts what is on disk -----------------------------------------------


def test_interrupt_during_a_save_counts_only_finished_saves(tmp_path, capsys, monkeypatch):
    out = tmp_path / "X"
    real = pl.DataFrame.write_parquet
    saves = []

    def interrupted_second_save(frame, file, *args, **kwargs):
        if Path(file).parent.name == "configs":
            saves.append(file)
            if len(saves) == 2:
                Path(file).write_bytes(b"half a file")
                raise KeyboardInterrupt
        return real(frame, file, *args, **kwargs)

    monkeypatch.setattr(pl.DataFrame, "write_parquet", interrupted_second_save)
    status, _, err = run([*SMALL, "--out", out], capsys)
    assert status == 130
    assert err.startswith(f"ose-marl: interrupted: 1 of 2 configurations saved in {out};")
    assert sorted(files_under(out)) == ["configs/q-lambda.parquet", "experiment.json", "study.json"]


# -- 6. map names keep their dots ------------------------------------------------------------------


def test_run_files_keep_every_dot_of_a_map_name_and_are_never_hidden(tmp_path, capsys):
    corridor = "0......#\n.#####.G\n1......#\n"
    for name in ("my.map.txt", "my.other.txt", ".hidden.txt"):
        (tmp_path / name).write_text(corridor)
    out = tmp_path / "runs"
    for spec in ("my.map.txt", "my.other.txt", ".hidden.txt"):
        argv = ["train", "--episodes", "1", "--map", tmp_path / spec, "--no-record", "--out", out]
        assert run(argv, capsys)[0] == 0
    assert run(["train", "--episodes", "1", "--map", "..0G", "--no-record", "--out", out],
               capsys)[0] == 0  # fmt: skip
    digest = TrainConfig(map="..0G").map.digest[:8]
    stems = ["hidden", f"custom-{digest}", "my.map", "my.other"]
    assert sorted(path.name for path in out.iterdir()) == sorted(
        f"{stem}__q_lambda__p5__episodes=1__seed0{suffix}"
        for stem in stems
        for suffix in (".json", ".parquet")
    )


# -- 7. --force removes only what the experiment wrote ---------------------------------------------


def test_force_keeps_a_users_files_and_never_leaves_the_folder(tmp_path, capsys):
    out = tmp_path / "X"
    assert run([*SMALL, "--out", out], capsys)[0] == 0
    (out / "configs" / "mine.parquet").write_bytes(b"my own table")
    (tmp_path / "outside.txt").write_text("not the experiment's")
    settings = json.loads((out / "experiment.json").read_text())
    settings["files"] += ["../outside.txt", "configs/../../outside.txt", LOCK_FILE]
    (out / "experiment.json").write_text(json.dumps(settings))
    assert run([*SMALL, "--out", out, "--force"], capsys)[0] == 0
    assert (out / "configs" / "mine.parquet").read_bytes() == b"my own table"
    assert (tmp_path / "outside.txt").read_text() == "not the experiment's"


def test_force_removes_a_table1_report_so_that_nothing_of_it_is_mixed_in(tmp_path, capsys):
    out = tmp_path / "t1"
    argv = ["table1", "--runs", "2", "--episodes", "12", "--workers", "1", "--out", out]
    assert run(argv, capsys)[0] == 0
    assert {"table1.md", "figure6.png", "config.json"} <= set(files_under(out))
    assert run([*SMALL, "--out", out, "--force"], capsys)[0] == 0
    assert sorted(files_under(out)) == SMALL_FILES


# -- 8. and 15. Ctrl-C and kill -INT ---------------------------------------------------------------


def test_deferred_interrupt_holds_ctrl_c_until_checked():
    from ose_marl.pids import DeferredInterrupt

    with DeferredInterrupt() as interrupt:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)  # the handler runs between bytecodes: it must not raise here
        assert interrupt.pending
        with pytest.raises(KeyboardInterrupt):
            interrupt.check()
        interrupt.check()  # once
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with DeferredInterrupt() as interrupt:  # an ignored Ctrl-C stays ignored
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
            assert not interrupt.pending
    finally:
        signal.signal(signal.SIGINT, previous)


def interrupt_when(process, ready, delay: float) -> tuple[int, str]:
    """Wait until ``ready()`` and ``delay`` seconds more, send SIGINT to ``process``, and return
    its exit status and stderr."""
    wait_for(lambda: ready() or process.poll() is not None, "the command to start working")
    time.sleep(delay)
    assert process.poll() is None, process.communicate()
    os.kill(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=PATIENCE)
    return process.returncode, err


@pytest.mark.slow
@pytest.mark.parametrize(
    "shape",
    [["--workers", "1"], ["--runs", "1", "--episodes", "2500", "--elimination-starts", "none"]],
    ids=["workers-1", "a-single-task"],
)
def test_ctrl_c_of_an_in_process_experiment_says_what_is_saved(shape, tmp_path, processes):
    out = tmp_path / "X"
    process = processes.start([*CLI, *LONG, *shape, "--out", out])
    status, err = interrupt_when(process, (out / "experiment.json").exists, delay=0.5)
    saved = len(list((out / "configs").glob("*.parquet")))
    total = 1 if "--runs" in shape else 2
    # A study of minutes says its estimate as its runs start (ose_marl/studies/estimates.py).
    lines = err.splitlines(keepends=True)
    told = [line for line in lines if line.startswith("ose-marl: estimate: at most ")]
    assert len(told) <= 1 and lines[: len(told)] == told, err
    err = "".join(lines[len(told) :])
    assert (status, err) == (
        130,
        f"ose-marl: interrupted: {saved} of {total} configurations saved in {out}; run the same "
        "command again with --resume to finish the rest\n",
    )


@pytest.mark.slow
def test_kill_int_stops_a_background_train_whose_shell_ignored_ctrl_c(tmp_path, processes):
    # A shell starts `ose-marl train &` with SIGINT ignored; Python keeps it so unless told.
    out = tmp_path / "runs"
    process = processes.start(
        [*CLI, "train", "--episodes", "1000000", "--no-record", "--out", out],
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    status, err = interrupt_when(process, out.is_dir, delay=2.0)
    # What it kept: the episodes done (tests/test_train_hardening.py, 5).
    found = re.fullmatch(r"ose-marl: interrupted after (\d+) of 1000000 episodes: kept the "
                         r"(\d+ finished episodes|finished episode) in (.*)\.parquet and "
                         r"\.json\n", err)  # fmt: skip
    assert status == 130 and found, err
    # One episode is "the finished episode", more "the N finished episodes".
    assert (found.group(1) == "1") == (found.group(2) == "finished episode"), err
    assert sorted(path.name for path in out.iterdir()) == [
        f"{Path(found.group(3)).name}{suffix}" for suffix in (".json", ".parquet")
    ]


# -- 9. a full disk --------------------------------------------------------------------------------


def _can_mount_tmpfs() -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    probe = tempfile.mkdtemp()
    try:
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", probe],
                                 capture_output=True, check=False).returncode == 0  # fmt: skip
        if mounted:
            subprocess.run(["umount", probe], check=True)
        return mounted
    finally:
        os.rmdir(probe)


#: Where mounting is not permitted the disk is simulated (ENOSPC raised past a budget), and the
#: tests' ids say so: "full-disk-simulated" instead of "full-disk-tmpfs".
DISK_KIND = "tmpfs" if _can_mount_tmpfs() else "simulated"


class FullDisk:
    """A folder on a 200 kB file system that :meth:`fill` leaves ``free`` bytes on."""

    def __init__(self, path: Path, monkeypatch) -> None:
        self.path = path
        self.monkeypatch = monkeypatch
        self.budget: list[int] = []

    def fill(self, free: int) -> None:
        if DISK_KIND == "tmpfs":
            size = max(shutil.disk_usage(self.path).free - free, 0)
            with open(self.path / "filler", "wb") as filler, contextlib.suppress(OSError):
                for _ in range(0, size, 4096):  # page by page, up to what the disk takes
                    filler.write(b"\0" * 4096)
                    filler.flush()
        else:
            self.budget = [free]
            self._simulate()

    def _simulate(self) -> None:
        import errno

        real_parquet, real_fsync = pl.DataFrame.write_parquet, os.fsync
        disk = self

        def charge(path: str) -> None:
            if Path(path).resolve().is_relative_to(disk.path.resolve()):
                disk.budget[0] -= os.path.getsize(path)
                if disk.budget[0] < 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def write_parquet(frame, file, *args, **kwargs):
            real_parquet(frame, file, *args, **kwargs)
            try:
                charge(str(file))
            except OSError:
                raise pl.exceptions.ComputeError(
                    "parquet: underlying IO error: No space left on device (os error 28)"
                ) from None

        def fsync(descriptor: int) -> None:
            real_fsync(descriptor)
            charge(os.readlink(f"/proc/self/fd/{descriptor}"))

        self.monkeypatch.setattr(pl.DataFrame, "write_parquet", write_parquet)
        self.monkeypatch.setattr(os, "fsync", fsync)


@pytest.fixture(params=[DISK_KIND], ids=lambda kind: f"full-disk-{kind}")
def full_disk(request, tmp_path, monkeypatch):
    path = tmp_path / "disk"
    path.mkdir()
    if request.param == "tmpfs":
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(path)],
                       check=True)  # fmt: skip
    try:
        yield FullDisk(path, monkeypatch)
    finally:
        if request.param == "tmpfs":
            subprocess.run(["umount", "--lazy", str(path)], check=True)


def assert_nothing_half_written(folder: Path) -> None:
    for path in folder.rglob("*"):
        assert not path.name.endswith((".tmp", ".partial")), path
        if path.suffix == ".parquet":
            pl.read_parquet(path)  # every table left is whole


ENOSPC = "No space left on device"


def test_a_full_disk_stops_an_experiment_with_one_line_naming_the_file(full_disk, capsys):
    out = full_disk.path / "X"
    full_disk.fill(16 * 1024)
    argv = ["experiment", "--runs", "50", "--episodes", "100", "--algorithms", "q_lambda",
            "--elimination-starts", "none,2", "--workers", "1", "--out", out]  # fmt: skip
    status, _, err = run(argv, capsys)
    assert status == 2
    assert err == (
        f"ose-marl: error: {out}/configs/q-lambda.parquet: {ENOSPC}; 0 of 2 configurations saved "
        f"in {out}: fix that, then run the same command again with --resume to finish the rest\n"
    )
    assert_nothing_half_written(out)
    assert not (out / LOCK_FILE).exists()


def test_a_full_disk_stops_table1_with_one_line_naming_the_file(full_disk, capsys):
    out = full_disk.path / "t1"
    full_disk.fill(24 * 1024)
    status, _, err = run(["table1", "--runs", "2", "--episodes", "12", "--workers", "1",
                          "--out", out], capsys)  # fmt: skip
    assert status == 2
    assert err.startswith(f"ose-marl: error: {out}/") and err.count("\n") == 1
    assert f": {ENOSPC}" in err
    assert_nothing_half_written(out)


def test_a_full_disk_stops_train_with_one_line_naming_the_file(full_disk, capsys):
    out = full_disk.path / "runs"
    out.mkdir()
    full_disk.fill(0)
    status, _, err = run(["train", "--episodes", "5", "--no-record", "--out", out], capsys)
    assert status == 2
    # The run's lock is its first file, written before any training.
    assert err == f"ose-marl: error: {out}/.paper__q_lambda__p5__episodes=5__seed0.lock: {ENOSPC}\n"
    assert list(out.iterdir()) == []


@pytest.mark.slow  # CLI runs in subprocesses
def test_a_full_disk_stops_a_recorded_train_with_one_line_naming_the_recording(
    full_disk, tmp_path, capsys, monkeypatch
):
    out = full_disk.path / "runs"
    out.mkdir()
    full_disk.fill(64 * 1024)
    recording = out / "paper__q_lambda__p5__seed0.rrd"
    argv = ["train", "--episodes", "100", "--out", out]
    if DISK_KIND == "tmpfs":  # rerun's writer fails, and rerun itself logs on stderr
        result = subprocess.run([*CLI, *argv], capture_output=True, text=True, check=False)
        status, err = result.returncode, result.stderr
    else:
        from ose_marl import viz

        def sink_failed(self, completed):
            raise RuntimeError("File-writer thread shut down prematurely")

        monkeypatch.setattr(viz.RunRecorder, "on_run_end", sink_failed)
        status, _, err = run(argv, capsys)
    assert status == 2
    assert err.startswith(f"ose-marl: error: cannot write the recording {recording}: ")
    assert "kB free on its file system; --no-record trains without a recording)\n" in err
    assert err.count("\n") == 1
    assert list(out.iterdir()) == []


# -- 10. and 11. bounds and types ------------------------------------------------------------------


OUT_OF_BOUNDS = {
    "--h 710": (["train", "--h", "710"], "--threshold-warmup 710.0 is out of range: "
                "must be in [0, 100]"),
    "experiment --seed 2**63": (
        ["experiment", "--seed", "9223372036854775808"],
        "--seed 9223372036854775808 is out of range: must be an integer in "
        "[0, 4611686018427387904]",
    ),
    "--max-cycles 1e20": (["train", "--max-cycles", "99999999999999999999"],
                          "--max-cycles 99999999999999999999 is out of range: must be an "
                          "integer in [1, 10000000]"),
    "--episodes 1e6+1": (["train", "--episodes", "1000001"],
                         "--episodes 1000001 is out of range: must be an integer in "
                         "[1, 1000000]"),
    "--elimination-starts 1e20": (
        ["experiment", "--elimination-starts", "99999999999999999999"],
        "'99999999999999999999' is neither 'none' (the baseline) nor an episode number in "
        "[1, 1000000]",
    ),
    "--mu 1e10": (["train", "--mu", "1e10"], "--insignificance-step 10000000000.0 is "
                  "out of range: must be in (0, 1000000000]"),
    "--rewards huge": (["train", "--rewards=-1,1e7,-2"], "--rewards -1,1e+07,-2 is out of "
                       "range: must be in [-1000000, 1000000]"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(OUT_OF_BOUNDS))
def test_numbers_past_their_bound_are_refused_naming_it(case, tmp_path, capsys):
    argv, message = OUT_OF_BOUNDS[case]
    status, out, err = run([*argv, "--out", tmp_path / "x"], capsys)
    assert (status, out) == (2, "")
    assert err.startswith("ose-marl: error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()


TYPED = {
    'alpha = "0.3"': "learner.alpha='0.3' has the wrong type str: must be a number",
    "alpha = [0.3]": "learner.alpha=[0.3] has the wrong type list: must be a number",
    "alpha = { value = 0.3 }": "learner.alpha={'value': 0.3} has the wrong type dict",
    "alpha = true": "learner.alpha=True has the wrong type bool: must be a number",
    "insignificance_step = true": "elimination.insignificance_step=True has the wrong type bool",
    "connectivity = 4.0": "elimination.connectivity=4.0 has the wrong type float: must be an "
    "integer",
    # A training setting is a key at the top of the file: named as it is spelled there.
    "rewards = 5": "rewards=5 is out of range: must be three numbers (move, goal, bump)",
    'rewards = [-1, 10, "-2"]': "rewards='-2' has the wrong type str: must be a number",
    "episodes = 1e3": "episodes=1000.0 has the wrong type float: must be an integer",
    "learner = 3": "[learner] must be a table of settings",
}
SECTIONS = {"alpha": "learner", "insignificance_step": "elimination", "connectivity": "elimination"}


@pytest.mark.parametrize("line", list(TYPED))
def test_a_toml_value_of_the_wrong_type_is_refused_naming_the_key(line, tmp_path, capsys):
    section = SECTIONS.get(line.split(" ")[0])
    path = tmp_path / "run.toml"
    path.write_text(f"[{section}]\n{line}\n" if section else f"{line}\n")
    status, _, err = run(["train", "--config", path], capsys)
    assert status == 2
    assert err.startswith(f"ose-marl: error: config file {path}: {TYPED[line]}")
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"learner": {"alpha": 1' + "0" * 400 + "}}", "learner.alpha=1000"),
        ('{"episodes": 1' + "0" * 5000 + "}", "invalid JSON: Exceeds the limit"),
        ('{"learner": {"gamma": NaN}}', "learner.gamma=nan is out of range"),
        ('{"seed": -Infinity}', "seed=-inf has the wrong type float"),
        ("[" * 100_000 + "]" * 100_000, "invalid JSON: maximum recursion depth exceeded"),
    ],
    ids=["integer-of-400-digits", "integer-of-5000-digits", "nan", "infinity", "deep-nesting"],
)
def test_hostile_json_configs_are_refused_with_one_line(text, message, tmp_path, capsys):
    path = tmp_path / "run.json"
    path.write_text(text)
    status, _, err = run(["train", "--config", path], capsys)
    assert status == 2
    assert err.startswith(f"ose-marl: error: config file {path}: {message}")
    assert err.count("\n") == 1


def test_binary_and_bom_config_files(tmp_path, capsys):
    binary = tmp_path / "run.toml"
    binary.write_bytes(b"\xff\xfe\x00episodes = 3\n")
    assert run(["train", "--config", binary], capsys)[2] == (
        f"ose-marl: error: config file {binary} is not a UTF-8 text file\n"
    )
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b'\xef\xbb\xbfepisodes = 2\nmap = "corridor"\n')
    assert TrainConfig.from_file(bom) == TrainConfig(episodes=2, map="corridor")


def test_a_map_path_the_system_refuses_is_a_value_error():
    with pytest.raises(ValueError, match=r"'x{300}'"):  # a path too long to look up
        TrainConfig(map="x" * 300)


# -- 12. folders that cannot be written ------------------------------------------------------------


def unwritable_command(argv) -> list[str]:
    """``argv`` run so that a mode-555 folder really refuses writes: as root, only with the
    capabilities that override file modes dropped."""
    if os.geteuid() != 0:
        return argv
    capsh = shutil.which("capsh")
    assert capsh, "as root this test needs capsh (package libcap2-bin) to drop capabilities"
    return [capsh, "--drop=cap_dac_override,cap_dac_read_search", "--", "-c",
            'exec "$@"', "capsh", *argv]  # fmt: skip


@pytest.mark.slow  # CLI runs in subprocesses
@pytest.mark.parametrize("record", [True, False], ids=["recorded", "no-record"])
def test_train_into_a_read_only_folder_fails_before_training(record, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    # A run that would take hours: the test ends only if the check comes first.
    argv = [*CLI, "train", "--episodes", "1000000", "--max-cycles", "10000000", "--out", folder]
    if not record:
        argv.append("--no-record")
    try:
        result = subprocess.run(unwritable_command([str(arg) for arg in argv]), text=True,
                                capture_output=True, timeout=PATIENCE, check=False)  # fmt: skip
    finally:
        folder.chmod(0o755)
    assert result.returncode == 2
    assert result.stderr == (
        f"ose-marl: error: output folder {folder} is not writable (Permission denied); choose "
        "another --out\n"
    )


@pytest.fixture
def read_only_mount(tmp_path, monkeypatch):
    path = tmp_path / "ro"
    path.mkdir()
    if DISK_KIND != "tmpfs":  # simulated: creating anything under it fails as on a read-only mount
        import errno

        real_open, real_mkdir = os.open, os.mkdir

        def refused(real):
            def call(target, *args, **kwargs):
                if Path(target).resolve().is_relative_to(path.resolve()):
                    raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(target))
                return real(target, *args, **kwargs)

            return call

        monkeypatch.setattr(os, "open", refused(real_open))
        monkeypatch.setattr(os, "mkdir", refused(real_mkdir))
        yield path
        return
    subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(path)], check=True)
    try:
        yield path
    finally:
        subprocess.run(["umount", "--lazy", str(path)], check=True)


def test_train_on_a_read_only_file_system_names_the_folder_not_a_partial_file(
    read_only_mount, capsys
):
    status, _, err = run(["train", "--no-record", "--out", read_only_mount], capsys)
    assert (status, err) == (
        2,
        f"ose-marl: error: output folder {read_only_mount} is not writable (Read-only file "
        "system); choose another --out\n",
    )
    status, _, err = run(["train", "--no-record", "--out", read_only_mount / "new"], capsys)
    assert status == 2 and ".partial" not in err
    assert err.startswith(f"ose-marl: error: cannot create output folder {read_only_mount}/new: ")


def test_experiment_into_a_read_only_file_system_fails_before_running(read_only_mount, capsys):
    status, _, err = run([*SMALL, "--out", read_only_mount], capsys)
    assert status == 2
    assert err.startswith(f"ose-marl: error: output folder {read_only_mount} is not writable (")


# -- 14. --workers beyond the cores ----------------------------------------------------------------


def test_workers_beyond_the_cores_are_capped_with_the_reason(tmp_path, capsys):
    from ose_marl.running.backends import LocalBackend, available_cores

    cores = available_cores()
    assert LocalBackend(cores + 10).workers == cores
    assert LocalBackend().workers == cores
    assert LocalBackend(1).workers == 1
    argv = [*SMALL[:-2], "--runs", "1", "--elimination-starts", "none", "--workers", "256"]
    status, _, err = run([*argv, "--out", tmp_path / "X"], capsys)
    assert status == 0, err
    assert err.startswith(
        f"ose-marl: note: --workers 256 is more than the {cores} cores this process may use: "
        f"running {cores} (more processes than cores only add start-up time and a few hundred "
        "MB of memory each)\n"
    )
    status, _, err = run(["experiment", "--workers", "257"], capsys)
    assert status == 2 and "'257' is not an integer in [1, 256]" in err


# -- 15. the small ones ----------------------------------------------------------------------------


@pytest.mark.slow  # CLI runs in subprocesses
@pytest.mark.parametrize("command", ["maps", "inspect"])
def test_a_closed_output_pipe_ends_the_command_quietly(command, recorded):
    argv = [*CLI, command, "paper" if command == "maps" else str(recorded[0])]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()  # as `| head` does once it has its lines
    err = process.stderr.read()
    process.stderr.close()
    assert (process.wait(PATIENCE), err) == (141, b"")


def test_train_removes_what_killed_runs_of_it_left_half_written(tmp_path, capsys):
    # Only the run's own: other runs' files are left alone (tests/test_train_hardening.py, 4).
    out = tmp_path / "runs"
    out.mkdir()
    pid = dead_pid()
    run_name = "paper__q_lambda__p5__episodes=2__seed0"
    stale = [f".{run_name}.json.{pid}.0a1b2c3d.tmp", f".{run_name}.parquet.{pid}.deadbeef.tmp"]
    others = [f".paper__q_lambda__p5__seed1.rrd.{pid}.0a1b2c3d.partial",
              f".paper__q_lambda__p5__seed1.parquet.{pid}.deadbeef.tmp",
              f".{run_name}.rrd.{os.getpid()}.0a1b2c3d.partial", "notes.partial"]  # fmt: skip
    for name in [*stale, *others]:
        (out / name).write_text("x")
    status, _, err = run(["train", "--episodes", "2", "--no-record", "--out", out], capsys)
    assert status == 0, err
    for name in stale:
        assert f"ose-marl: note: removed {out / name}, left half-written by a killed run\n" in err
    assert sorted(path.name for path in out.iterdir()) == sorted(
        [*others, f"{run_name}.json", f"{run_name}.parquet"]
    )


def test_a_library_caller_gets_the_same_guarantees(tmp_path):
    config = TrainConfig(episodes=2, map="corridor")
    configs = [config, replace(config, elimination=replace(config.elimination, enabled=False))]
    with folder_lock(tmp_path / "X"), pytest.raises(FolderInUseError):
        FolderLock(tmp_path / "X").acquire()
    result = run_experiment(configs, 1, out=tmp_path / "X", workers=1, progress=False)
    assert result.table.height == 2 * 2 * 2
    assert not (tmp_path / "X" / LOCK_FILE).exists()


# -- beyond the list: kill at a random moment, then resume ----------------------------------------


#: Six configurations on two workers: a pool, several saves, and the final tables to kill into.
KILLED = ["experiment", "--runs", "20", "--episodes", "30", "--algorithms", "q_lambda,sarsa_lambda",
          "--elimination-starts", "none,1,3", "--seed", "7", "--workers", "2"]  # fmt: skip


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The files of the experiment run without a kill, and when, in seconds after its start,
    it began to work (its experiment.json appeared) and ended."""
    out = tmp_path_factory.mktemp("uninterrupted") / "X"
    started = time.monotonic()
    process = subprocess.Popen([*CLI, *KILLED, "--out", str(out)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        wait_for(lambda: (out / "experiment.json").exists() or process.poll() is not None,
                 "the experiment to start")  # fmt: skip
        working = time.monotonic() - started
        assert process.wait(PATIENCE) == 0
    finally:
        process.kill()
        process.wait()
    return files_under(out), working, time.monotonic() - started


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(5))
def test_resume_after_a_kill_at_a_random_moment_gives_the_uninterrupted_files(
    seed, uninterrupted, tmp_path, processes
):
    import random

    reference, working, ended = uninterrupted
    chance = random.Random(seed)
    moment = chance.uniform(0.9 * working, ended)  # mostly while it runs and saves
    how = chance.choice([signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
    out = tmp_path / "X"
    killed = processes.start([*CLI, *KILLED, "--out", out])
    deadline = time.monotonic() + moment
    while time.monotonic() < deadline and killed.poll() is None:
        processes.note_children(killed.pid)
        time.sleep(0.02)
    family = processes.note_children(killed.pid)
    if killed.poll() is None:
        os.kill(killed.pid, how)
    _, err = killed.communicate(timeout=PATIENCE)
    left = sorted(files_under(out)) if out.exists() else []
    context = f"killed with {how.name} after {moment:.2f} s, leaving {left}"
    assert killed.returncode in (0, 130, -how), (context, err)
    wait_for(lambda: not any(running(pid) for pid in family), "the killed run's workers to end")

    resumed = subprocess.run([*CLI, *KILLED, "--out", str(out), "--resume"], text=True,
                             capture_output=True, timeout=5 * PATIENCE, check=False)  # fmt: skip
    assert resumed.returncode == 0, (context, resumed.stderr)
    assert files_under(out) == reference, context
