"""The top-level ``ose-marl`` parser and :func:`main`: run a command, turn a user mistake into one
line and exit status 2, Ctrl-C into 130, a closed pipe into a quiet exit."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Sequence

from ose_marl.cli import recording_commands, study_parsers, train_command, world_commands
from ose_marl.cli.options import (
    BROKEN_PIPE,
    INTERRUPTED,
    PROG,
    USAGE_ERROR,
    ArgumentParser,
    attach_dashed_values,
)
from ose_marl.pids import interrupt_behind


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("ose-marl")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Online State Elimination for multi-robot reinforcement learning "
        "(OSE-Q(lambda), OSE-SARSA(lambda)) on a PettingZoo grid world.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {_version()}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    train_command.add_parser(commands)
    study_parsers.add_parsers(commands)
    world_commands.add_parser(commands)
    recording_commands.add_parsers(commands)
    return parser


def _one_line(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror and error.filename:
        return f"{error.filename}: {error.strerror}"
    return " ".join(str(error).split("\n")) or type(error).__name__


def _interrupted(interrupt: KeyboardInterrupt) -> int:
    """Say that Ctrl-C stopped the command (with what it saved, if it says); the exit status."""
    message = _one_line(interrupt) if str(interrupt) else "interrupted"
    print(f"{PROG}: {message}", file=sys.stderr)
    return INTERRUPTED


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ose-marl``; returns the exit status (2 for a user mistake, 130 for Ctrl-C)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(attach_dashed_values(argv))
    # A shell starts a background job (`ose-marl train &`) with SIGINT ignored, and Python then
    # leaves it ignored: `kill -INT` must still stop the command.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        status = args.handler(args)
        sys.stdout.flush()  # here, so that a closed pipe is met below, not at exit
        return status
    except KeyboardInterrupt as interrupt:
        return _interrupted(interrupt)
    except BrokenPipeError:
        # The reader went away (`| head`): stop quietly, and let nothing flush into the pipe.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return BROKEN_PIPE
    except Exception as error:
        interrupt = interrupt_behind(error)
        if interrupt is not None:  # Ctrl-C that a library turned into an error (an import's)
            return _interrupted(interrupt)
        if not isinstance(error, (ValueError, OSError)):
            raise
        # User mistakes: bad values, files, folders.
        print(f"{PROG}: error: {_one_line(error)}", file=sys.stderr)
        return USAGE_ERROR
