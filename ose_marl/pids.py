"""Processes and signals: who holds a file, and Ctrl-C at points where it is safe.

A process is identified by its pid *and* its start time (``/proc/<pid>/stat`` on Linux): a pid
alone is reused by the system once its process is gone, so a lock or a temporary file that names
only a pid could be mistaken for a live one's. :func:`is_running` is the one test of whether the
process that left something behind still runs.

:class:`DeferredInterrupt` holds Ctrl-C while compiled code runs: numba's compiled functions
cannot be interrupted, and a KeyboardInterrupt raised while numba's dispatcher is calling back
into Python surfaces as a ``SystemError`` (or a broken compilation) instead. Where Ctrl-C cannot
be deferred, a library may still turn it into another exception: :func:`interrupt_behind` finds
the KeyboardInterrupt such an exception was raised from.
"""

from __future__ import annotations

import os
import signal
import threading
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType


def interrupt_behind(error: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt that ``error`` was raised from (its ``__cause__`` or ``__context__``,
    at any depth), or None. Ctrl-C while a pybind11 extension initialises (``scipy.fft``'s, when
    ``scipy.stats`` is first imported for the summary's intervals) comes out of the import as
    ``ImportError: initialization failed``, raised from the KeyboardInterrupt: still Ctrl-C."""
    seen: set[int] = set()
    link: BaseException | None = error
    while link is not None and id(link) not in seen:
        if isinstance(link, KeyboardInterrupt):
            return link
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return None


@dataclass(frozen=True)
class ProcessStat:
    """What ``/proc/<pid>/stat`` says of a process."""

    state: str
    """One letter: R running, S sleeping, ..., Z zombie (exited, not yet reaped)."""
    start_time: int
    """Clock ticks after boot at which the process started: with the pid, its identity."""


def process_stat(pid: int) -> ProcessStat | None:
    """The state and start time of process ``pid``; None if it does not exist or there is no
    ``/proc`` (not Linux)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text(encoding="ascii", errors="replace")
    except OSError:
        return None
    # The command name (field 2) is in parentheses and may itself hold spaces and parentheses.
    fields = text[text.rfind(")") + 2 :].split()
    return ProcessStat(state=fields[0], start_time=int(fields[19]))


def process_start_time(pid: int) -> int | None:
    """Process ``pid``'s start time in clock ticks after boot, or None where it is unknown."""
    stat = process_stat(pid)
    return None if stat is None else stat.start_time


def is_running(pid: int, start_time: int | None = None) -> bool:
    """Whether process ``pid`` runs (a zombie does not), and, given ``start_time``, is the same
    process that had that start time rather than a later one that reuses its pid."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # another user's process: it exists
    stat = process_stat(pid)
    if stat is None:  # no /proc: existence is all that can be known
        return True
    if stat.state == "Z":
        return False
    return start_time is None or stat.start_time == start_time


class DeferredInterrupt:
    """Within ``with DeferredInterrupt() as interrupt:``, Ctrl-C (SIGINT) only sets a flag, and
    :meth:`check` raises KeyboardInterrupt at the points of the caller's choosing. A Ctrl-C after
    the last check is dropped: the work it came during has finished.

    Nothing is deferred outside the main thread (signals are only delivered there) or when
    SIGINT has no Python handler (ignored, or the system default): then Ctrl-C acts as usual.
    """

    def __init__(self) -> None:
        self.pending = False
        self._previous: signal.Handlers | object | None = None

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            handler = signal.getsignal(signal.SIGINT)
            if callable(handler):
                self._previous = handler
                signal.signal(signal.SIGINT, self._note)
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C came while deferred (once)."""
        if self.pending:
            self.pending = False
            raise KeyboardInterrupt

    def _note(self, signum: int, frame: object) -> None:
        self.pending = True
