"""An experiment's output folder: what it holds, who may use it, and how it is started, resumed
and forced.

::

    out/experiment.json          what is being run: configurations (each map by name and
                                 digest, its text once in "maps"), runs, engine, the files
                                 the experiment writes, versions
    out/configs/<slug>.parquet   one configuration's rows, written as soon as it is complete
    out/episodes.parquet         every configuration's rows (tables.EXPERIMENT_SCHEMA)
    out/summary.parquet          one row per configuration (tables.SUMMARY_SCHEMA)
    out/.ose-marl.lock           while a process uses the folder: which one (FolderLock)
    out/study.json               a study's phases, report files and recording (STUDY_FILE)

A study (:mod:`ose_marl.studies`) keeps one experiment in its folder or several in sub-folders
(its phases), and its report's files; ``out/study.json`` (:data:`STUDY_FILE`) lists them all, so
that ``force`` replaces a study whole (:func:`remove_study`): every phase's listed files, its
report and recording, the record last, so that a kill half-way leaves a record of what is left.

One process at a time: :class:`FolderLock` refuses a folder that another running process uses,
naming it, and takes over the lock a killed process left behind. Every file is written
atomically. A folder that already holds files is refused unless ``resume`` (finished
configurations are read back instead of run again; the folder must hold the same experiment,
compared field by field, maps by content; a corrupt configuration file is noted and re-run) or
``force`` (the files this experiment's ``experiment.json`` lists are removed first, and nothing
else; a study's phase folders and report with it, by :data:`STUDY_FILE`). This module
knows nothing of how the runs are scheduled (:mod:`ose_marl.running.backends`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import socket
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ose_marl.atomic import (
    ensure_folder,
    remove_stale_temporaries,
    write_atomic_text,
    write_parquet_atomic,
)
from ose_marl.config import TrainConfig
from ose_marl.pids import is_running, process_start_time
from ose_marl.running.records import current_form
from ose_marl.settings import flatten_settings

if TYPE_CHECKING:
    import polars as pl

EXPERIMENT_FILE = "experiment.json"
EPISODES_FILE = "episodes.parquet"
SUMMARY_FILE = "summary.parquet"
CONFIGS_DIR = "configs"
LOCK_FILE = ".ose-marl.lock"
STUDY_FILE = "study.json"
#: What every experiment writes into its folder (``configs/`` holds one file per configuration).
EXPERIMENT_FILES = (EPISODES_FILE, SUMMARY_FILE, EXPERIMENT_FILE, CONFIGS_DIR + "/")
#: flock errors of file systems that do not support it; the lock record alone then decides.
NO_FLOCK = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS)


def label_slug(label: str) -> str:
    """A configuration's file stem, from its label: ``OSE-Q(lambda) p=5`` -> ``ose-q-lambda-p5``."""
    return re.sub(r"[^a-z0-9]+", "-", label.lower().replace("p=", "p")).strip("-")


#: Longest file name, in bytes, that common file systems take (ext4, xfs, btrfs, APFS, NTFS).
MAX_FILE_NAME = 255
#: The longest configuration file stem: its file name is ``<stem>.parquet``.
MAX_SLUG = MAX_FILE_NAME - len(".parquet")


def check_label_file_name(label: str, *, what: str = "configuration") -> None:
    """Refuse a label whose file (``configs/<slug>.parquet``) would have too long a name: checked
    before any run, since a run's results could not be saved under it."""
    slug = label_slug(label)
    if len(slug.encode()) > MAX_SLUG:
        shown = label if len(label) <= 60 else label[:57] + "..."
        raise ValueError(
            f"{what} label {shown!r} is too long for a file name ({len(slug.encode())} bytes of "
            f"file stem, at most {MAX_SLUG}): give fewer or shorter settings"
        )


def config_slug(config: TrainConfig) -> str:
    """The file stem of a configuration labelled by ``TrainConfig.label``."""
    return label_slug(config.label)


class FolderInUseError(OSError):
    """The output folder is used by another running process (the message names it)."""


class FolderLock:
    """Exclusive use of an output folder by one process at a time.

    The lock is the file ``.ose-marl.lock`` in the folder: its process holds an ``flock`` on it
    while it runs, and writes into it who it is (pid, process start time, host, command). The
    system releases the flock when a process ends in any way, ``kill -9`` included; the record it
    leaves behind is then *stale* and the next process takes the lock over. A record counts as
    live only while a process with its pid *and* start time runs (a later process that reuses the
    pid does not count), or when it comes from another host, which cannot be checked: so a file
    system whose flock is not shared between processes (some network mounts) still refuses a
    folder in use.

    Use it through :func:`folder_lock`. ``name`` and ``subject`` make it the lock of one thing
    in the folder instead of the whole folder: ``ose-marl train`` locks its run by the file
    ``.<run name>.lock`` (:func:`ose_marl.running.run_files.run_lock`), and the message of
    :class:`FolderInUseError` then names that run.
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        *,
        name: str = LOCK_FILE,
        subject: str | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.path = self.folder / name
        self.subject = f"output folder {self.folder}" if subject is None else subject
        self.stale: dict[str, Any] | None = None
        """The record of the ended process whose lock was taken over, if any."""
        self._descriptor: int | None = None

    def acquire(self) -> None:
        """Take the lock, or raise :class:`FolderInUseError` naming the process that holds it."""
        while True:
            descriptor = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_record(descriptor)
                os.close(descriptor)
                raise FolderInUseError(self._in_use(holder)) from None
            except OSError as error:
                if error.errno not in NO_FLOCK:
                    os.close(descriptor)
                    raise
            # A releasing holder unlinks the file before it unlocks: locking that unlinked file
            # locks nothing, so open the file now at the path again.
            try:
                same = os.path.samestat(os.fstat(descriptor), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(descriptor)
        previous = _read_record(descriptor)
        if previous is not None and _record_is_live(previous):
            os.close(descriptor)
            raise FolderInUseError(self._in_use(previous))
        self.stale = previous
        record = {
            "pid": os.getpid(),
            "start_time": process_start_time(os.getpid()),
            "host": socket.gethostname(),
            "since": time.strftime("%Y-%m-%d %H:%M:%S"),
            "command": _command_line()[:300],
        }
        data = (json.dumps(record) + "\n").encode()
        try:
            os.ftruncate(descriptor, 0)
            os.pwrite(descriptor, data, 0)
            os.fsync(descriptor)
        except OSError as error:  # a full disk, say: name the file, and leave no empty lock
            self.path.unlink(missing_ok=True)
            os.close(descriptor)
            raise OSError(error.errno, error.strerror, str(self.path)) from None
        self._descriptor = descriptor

    def release(self) -> None:
        if self._descriptor is None:
            return
        self.path.unlink(missing_ok=True)  # before unlocking: see acquire
        os.close(self._descriptor)
        self._descriptor = None

    def _in_use(self, holder: dict[str, Any] | None) -> str:
        if holder is None:
            return (
                f"{self.subject} is in use by another process (its lock "
                f"{self.path} names none); wait for it to end, or choose another --out"
            )
        pid, host = holder.get("pid"), holder.get("host")
        where = "" if host == socket.gethostname() else f" on host {host}"
        what = f"{holder.get('command', '?')}, since {holder.get('since', '?')}"
        advice = "wait for it to end, or choose another --out"
        if where:
            advice += f"; if it has ended, delete {self.path}"
        return f"{self.subject} is in use by process {pid}{where} ({what}); {advice}"


#: The locks this process holds, by resolved folder (see :func:`folder_lock`).
_HELD: dict[Path, FolderLock] = {}


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike[str]) -> Iterator[FolderLock]:
    """Create ``folder`` if needed and hold its :class:`FolderLock` for the block. A process may
    take a lock it already holds (a study's runner holds it around ``run_experiment``): the inner
    block gets the same lock, and the outermost releases it."""
    folder = ensure_folder(folder)
    key = folder.resolve()
    if key in _HELD:
        yield _HELD[key]
        return
    lock = FolderLock(folder)
    lock.acquire()
    _HELD[key] = lock
    try:
        yield lock
    finally:
        del _HELD[key]
        lock.release()


def _command_line() -> str:
    """This process's command line as its user typed it (``python -m ose_marl`` as ose_marl)."""
    program = Path(sys.argv[0])
    name = program.parent.name if program.name == "__main__.py" else program.name
    return " ".join([name, *sys.argv[1:]])


def _read_record(descriptor: int) -> dict[str, Any] | None:
    """The lock record in the open lock file, or None if it holds none (empty or garbage)."""
    try:
        data = os.pread(descriptor, 65536, 0)
        record = json.loads(data.decode("utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or not isinstance(record.get("pid"), int):
        return None
    return record


def _record_is_live(record: dict[str, Any]) -> bool:
    """Whether the process a lock record names still runs (see :class:`FolderLock`)."""
    if record.get("host") != socket.gethostname():
        return True
    if record["pid"] == os.getpid():
        return False  # this process, which does not hold the lock: left by a failed release
    start_time = record.get("start_time")
    return is_running(record["pid"], start_time if isinstance(start_time, int) else None)


class ExperimentFolder:
    """The output folder of one experiment (see the module docstring).

    ``settings`` is what identifies the experiment (configurations, runs, ...): it is stored in
    ``experiment.json`` and compared on resume. ``extra_files`` are files a caller writes into
    the folder beside the experiment's own (a study's report), listed with them so that a
    later ``force`` removes them too. ``labels`` name the configurations (default:
    ``TrainConfig.label``): the ``config`` column and the file names. ``notes`` collects what a
    user should be told (a corrupt file that will be re-run, a killed process's lock taken over).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        configs: list[TrainConfig],
        extra_files: Sequence[str] = (),
        labels: Sequence[str] | None = None,
    ) -> None:
        self.path = Path(path)
        self.configs = configs
        self.extra_files = list(extra_files)
        self.labels = [config.label for config in configs] if labels is None else list(labels)
        self.notes: list[str] = []

    def config_path(self, index: int) -> Path:
        return self.path / CONFIGS_DIR / f"{label_slug(self.labels[index])}.parquet"

    @property
    def own_files(self) -> list[str]:
        """Every file (relative to the folder) this experiment writes."""
        configs = [f"{CONFIGS_DIR}/{label_slug(label)}.parquet" for label in self.labels]
        return [EXPERIMENT_FILE, EPISODES_FILE, SUMMARY_FILE, *configs, *self.extra_files]

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Create the folder if needed and hold its lock (:func:`folder_lock`) for the block."""
        with folder_lock(self.path) as lock:
            if lock.stale is not None:
                self.notes.append(
                    f"took over the lock of process {lock.stale['pid']} "
                    f"({lock.stale.get('command', '?')}), which has ended"
                )
            yield

    def prepare(self, settings: dict[str, Any], *, resume: bool, force: bool) -> None:
        """Check that the folder may be used (see the module docstring) and write
        ``experiment.json``; call it, and run the experiment, inside :meth:`locked`."""
        folder = self.path
        removed = [
            path
            for where in (folder, folder / CONFIGS_DIR)
            for path in remove_stale_temporaries(where)
        ]
        if removed:
            names = ", ".join(str(path.relative_to(folder)) for path in removed)
            self.notes.append(f"removed what killed processes left half-written: {names}")
        if any(path.name not in (LOCK_FILE, STUDY_FILE) for path in folder.iterdir()):
            if force:
                self._remove_own_files()
            elif resume:
                self._check_same_experiment(settings)
            elif self._foreign_files():
                raise self._foreign_error()
            else:
                raise FileExistsError(
                    f"output folder {folder} is not empty; pass --resume to continue the "
                    "experiment in it, --force to start over, or choose another --out"
                )
        document = {**settings, "files": self.own_files}
        write_atomic_text(folder / EXPERIMENT_FILE, json.dumps(document, indent=2) + "\n")
        ensure_folder(folder / CONFIGS_DIR)

    def finished(self, runs: int) -> dict[int, pl.DataFrame]:
        """The configurations already on disk, by index; a corrupt file is noted and re-run."""
        import polars as pl  # here: the command line reads this module's names without polars

        done = {}
        for index, (config, label) in enumerate(zip(self.configs, self.labels, strict=True)):
            path = self.config_path(index)
            if not path.exists():
                continue
            try:
                frame = pl.read_parquet(path)
            except Exception as error:  # whatever makes it unreadable, it is re-run
                problem = f"unreadable ({type(error).__name__})"
            else:
                problem = _config_file_problem(frame, config, label, runs)
            if problem is None:
                done[index] = frame
            else:
                self.notes.append(f"{path} is {problem}: re-running {label!r}")
        return done

    def save_config(self, index: int, frame: pl.DataFrame) -> Path:
        """Write configuration number ``index``'s rows (atomically)."""
        return write_parquet_atomic(frame, self.config_path(index))

    def save_tables(self, table: pl.DataFrame, summary: pl.DataFrame) -> None:
        write_parquet_atomic(table, self.path / EPISODES_FILE)
        write_parquet_atomic(summary, self.path / SUMMARY_FILE)

    def _stored_settings(self) -> dict[str, Any]:
        path = self.path / EXPERIMENT_FILE
        try:
            stored = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(
                f"cannot resume in {self.path}: it holds no {EXPERIMENT_FILE}; choose another "
                "--out, or pass --force to start over there"
            ) from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ValueError(
                f"cannot resume in {self.path}: {path} is unreadable ({error}); pass --force to "
                "start over"
            ) from None
        if not isinstance(stored, dict):
            raise ValueError(
                f"cannot resume in {self.path}: {path} holds {type(stored).__name__}, not an "
                "experiment's settings; pass --force to start over"
            )
        return stored

    def _check_same_experiment(self, settings: dict[str, Any]) -> None:
        # A record written before maps were held once reads as today's (running.records).
        stored = current_form(self._stored_settings())
        # The most telling difference first: runs, then which configurations, then their fields.
        keys = ["runs", "labels", "configs", *(k for k in settings if k not in ("runs", "labels"))]
        for key in dict.fromkeys(keys):
            value = settings.get(key)
            if key == "versions" or key not in settings:
                continue
            if stored.get(key) != value:
                raise ValueError(
                    f"cannot resume in {self.path}: it holds a different experiment "
                    f"({_difference(key, stored.get(key), value)}); repeat the original command "
                    "with --resume, or pass --force to start over"
                )

    def _foreign_files(self) -> list[str]:
        """The files this experiment would write that are in the folder with no record of
        ose-marl's there (no ``experiment.json``): someone else's, which ``force`` must not
        replace."""
        if (self.path / EXPERIMENT_FILE).exists():
            return []
        return [name for name in self.own_files if (self.path / name).exists()]

    def _foreign_error(self) -> FileExistsError:
        foreign = self._foreign_files()
        return FileExistsError(
            f"output folder {self.path} holds {', '.join(foreign[:3])}"
            f"{', ...' if len(foreign) > 3 else ''} and no {EXPERIMENT_FILE} that says ose-marl "
            "wrote it: ose-marl replaces only its own files; move those away, or choose another "
            "--out"
        )

    def _remove_own_files(self) -> None:
        """Remove what an experiment wrote into the folder: the files its ``experiment.json``
        lists and this experiment's, nothing else; with no ``experiment.json`` there, a file
        of this experiment's name is someone else's: refused, and nothing is removed."""
        if self._foreign_files():
            raise self._foreign_error()
        listed = set(self.own_files)
        try:
            stored = self._stored_settings()
        except ValueError:
            stored = {}
        files = stored.get("files")
        if isinstance(files, list):
            listed |= {name for name in files if isinstance(name, str)}
        _remove_listed(self.path, listed)


def _remove_listed(folder: Path, names: set[str]) -> None:
    """Remove the files ``names`` (relative) of an experiment's folder, in it or in its
    ``configs/``; ``experiment.json`` last, so that what a kill leaves is still described."""
    ours = (folder.resolve(), (folder / CONFIGS_DIR).resolve())
    for name in sorted(names, key=lambda name: (name == EXPERIMENT_FILE, name)):
        path = (folder / name).resolve()
        if path.parent in ours and path.name not in (LOCK_FILE, STUDY_FILE) and path.is_file():
            path.unlink()


def _config_file_problem(
    frame: pl.DataFrame, config: TrainConfig, label: str, runs: int
) -> str | None:
    """What is wrong with a configuration's stored rows, or None if they are what it writes."""
    from ose_marl.tables import EXPERIMENT_SCHEMA

    if dict(frame.schema) != EXPERIMENT_SCHEMA:
        return "not a configuration's table (other columns)"
    expected = runs * config.episodes * config.map.n_robots
    if frame.height != expected:
        return f"incomplete ({frame.height} rows where {runs} runs have {expected})"
    if frame["config"].unique().to_list() != [label]:
        return f"not the rows of {label!r}"
    run_seeds = frame.select("run", "seed").unique().sort("run")
    if run_seeds.rows() != [(run, config.seed + run) for run in range(runs)]:
        return f"not runs 0..{runs - 1} with seeds {config.seed}..{config.seed + runs - 1}"
    return None


def _difference(key: str, there: Any, here: Any) -> str:
    if key == "configs" and isinstance(there, list) and len(there) == len(here):
        for index, (old, new) in enumerate(zip(there, here, strict=True)):
            for field, value in _flatten(new).items():
                if _flatten(old).get(field) != value:
                    name = "map content" if field.startswith("map.") else field
                    return f"configuration {index + 1}: {name} differs"
    if isinstance(there, list) and isinstance(here, list):
        # The first point that differs, not two lists cut to the same prefix.
        for index, (old, new) in enumerate(zip(there, here, strict=False)):
            if old != new:
                return f"{key}, item {index + 1}: {_short(old)} there, {_short(new)} now"
        longer, extra = (there, "there") if len(there) > len(here) else (here, "now")
        return (
            f"{key}: {len(there)} there, {len(here)} now; the first {min(len(there), len(here))} "
            f"agree, then {_short(longer[min(len(there), len(here))])} only {extra}"
        )
    return f"{key}: {_short(there)} there, {_short(here)} now"


def _flatten(data: Any) -> dict[str, Any]:
    return flatten_settings(data) if isinstance(data, dict) else {"": data}


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 80 else text[:77] + "..."


# A study's folder: what study.json records, and removing a study whole.


def read_study(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The record of the study in ``folder`` (:data:`STUDY_FILE`), or None if it holds none.

    ``phases``: every phase folder the study has run or started (relative; ``""`` the folder
    itself); ``declared``: those it declares up front (what ``resume`` compares); ``files``: its
    report's files; ``recording``: its recording's file name, or None.
    """
    path = Path(folder) / STUDY_FILE
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(
            f"{path} is unreadable ({error}); it says what the study in {folder} wrote: restore "
            "it, or remove that study's files yourself"
        ) from None
    names = ("phases", "declared", "files")
    if not (
        isinstance(record, dict)
        and all(
            isinstance(record.get(key), list) and all(isinstance(n, str) for n in record[key])
            for key in names
        )
        and isinstance(record.get("recording"), str | None)
    ):
        raise ValueError(
            f"{path} is not a study's record (lists of phases, declared and files); restore it, "
            f"or remove the study's files in {folder} yourself"
        )
    return record


def write_study(
    folder: str | os.PathLike[str],
    *,
    phases: Sequence[str],
    declared: Sequence[str],
    files: Sequence[str],
    recording: str | None,
) -> None:
    """Write the record of the study in ``folder`` (see :func:`read_study`), atomically."""
    record = {
        "phases": list(phases),
        "declared": list(declared),
        "files": list(files),
        "recording": recording,
    }
    write_atomic_text(Path(folder) / STUDY_FILE, json.dumps(record, indent=2) + "\n")


def remove_study(folder: str | os.PathLike[str], record: dict[str, Any]) -> None:
    """Remove what the study ``record`` (:func:`read_study`) lists from ``folder``, and nothing
    else: each phase's listed files (its ``experiment.json`` says which), its folders once empty,
    the report's files and the recording, and the record last. Killed half-way, the record still
    lists what is left, so another ``force`` finishes the removal and ``resume`` compares the
    study. Each phase's lock is held while its files go (another process using it refuses)."""
    folder = Path(folder)
    top = folder.resolve()
    for phase in record["phases"]:
        path = (folder / phase).resolve()
        if not (path == top or top in path.parents) or not path.is_dir():
            continue  # outside the study's folder (a hand-edited record), or already removed
        with folder_lock(path):
            for where in (path, path / CONFIGS_DIR):
                remove_stale_temporaries(where)
            stored = _listed_files(path / EXPERIMENT_FILE)
            _remove_listed(path, stored)
        for empty in (path / CONFIGS_DIR, *_parents_below(path, top)):
            with contextlib.suppress(OSError):  # not empty: it holds what the study did not write
                empty.rmdir()
    for name in (*record["files"], *([record["recording"]] if record["recording"] else [])):
        path = (folder / name).resolve()
        if path.parent == top and path.name not in (LOCK_FILE, STUDY_FILE) and path.is_file():
            path.unlink()
    (folder / STUDY_FILE).unlink(missing_ok=True)


def experiments_below(folder: str | os.PathLike[str], depth: int = 2) -> list[str]:
    """The sub-folders of ``folder`` (down to ``depth`` levels) that hold an experiment
    (``experiment.json``), relative, sorted."""
    folder = Path(folder)
    found = []
    for level in range(1, depth + 1):
        pattern = "/".join(["*"] * level) + f"/{EXPERIMENT_FILE}"
        found += [str(path.parent.relative_to(folder)) for path in folder.glob(pattern)]
    return sorted(found)


def _listed_files(path: Path) -> set[str]:
    """The files an ``experiment.json`` lists (with itself), or none if it is missing or
    unreadable (then nothing of that experiment is removed)."""
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return set()
    files = stored.get("files") if isinstance(stored, dict) else None
    if not isinstance(files, list):
        return set()
    return {EXPERIMENT_FILE, *(name for name in files if isinstance(name, str))}


def _parents_below(path: Path, top: Path) -> list[Path]:
    """``path`` and its parents up to, not including, ``top``: innermost first."""
    return [] if path == top else [path, *(p for p in path.parents if top in p.parents)]
