"""How long the CLI takes to start: a bare interpreter beside ``ose-marl --help``, ``--version``
and every command's ``--help``.

(a) ``python -c pass``: the interpreter alone;
(b) ``ose-marl --help``;
(c) ``ose-marl --version``;
(d) ``ose-marl <command> --help`` for every command of the parser: the slowest, and the one with
    the most memory.

Each figure is the best of ``--repeats`` runs (wall time, and the peak resident memory of that
run's process alone), every command in its own process, as a user would run it (``python -m
ose_marl``, this checkout's). The target, 0.3 s and 60 MB, is printed beside (b), (c) and (d).

    python benchmarks/bench_startup.py            # best of 5
    python benchmarks/bench_startup.py --smoke    # one run of each (CI)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

from machine import describe_machine

ROOT = Path(__file__).resolve().parent.parent
#: The start-up target of ``--help``: wall seconds and peak resident MB.
TARGET_SECONDS = 0.3
TARGET_MB = 60.0


def timed(command: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """Wall seconds and peak resident MB of ``command`` (its process alone)."""
    started = time.perf_counter()
    process = subprocess.Popen(
        command, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    with process.stderr:
        stderr = process.stderr.read()
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - started
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{stderr}")
    return wall, usage.ru_maxrss / 1024


def best(repeats: int, command: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """The shortest wall time of ``repeats`` runs of ``command`` and the peak memory of that run."""
    return min(timed(command, env, cwd) for _ in range(repeats))


def commands(env: dict[str, str]) -> list[str]:
    """Every command of ``ose-marl``, read from its parser (in a process of its own)."""
    script = (
        "import argparse; from ose_marl.cli.main import build_parser; "
        "action = next(a for a in build_parser()._actions "
        "if isinstance(a, argparse._SubParsersAction)); print(' '.join(action.choices))"
    )
    listed = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    return listed.stdout.split()


def verdict(wall: float, memory: float) -> str:
    met = wall < TARGET_SECONDS and memory < TARGET_MB
    return f"(target < {TARGET_SECONDS} s and {TARGET_MB:.0f} MB: {'met' if met else 'not met'})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="one run of each (CI)")
    parser.add_argument("--repeats", type=int, default=5, help="runs of each; the best is kept")
    args = parser.parse_args()
    repeats = 1 if args.smoke else args.repeats
    cli = [sys.executable, "-m", "ose_marl"]
    # This checkout's ose_marl first, whatever else is installed.
    path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "PYTHONPATH": path, "CI": "true"}
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as folder:
        work = Path(folder)
        bare, bare_memory = best(repeats, [sys.executable, "-c", "pass"], env, work)
        top, top_memory = best(repeats, [*cli, "--help"], env, work)
        shown, shown_memory = best(repeats, [*cli, "--version"], env, work)
        each = {name: best(repeats, [*cli, name, "--help"], env, work) for name in commands(env)}
    slowest = max(each, key=lambda name: each[name][0])
    largest = max(each, key=lambda name: each[name][1])
    print(f"machine: {describe_machine()}")
    print(f"ose-marl {version('ose-marl')}, best of {repeats}")
    print(f"(a) python -c pass:            {bare:5.2f} s, peak memory {bare_memory:3.0f} MB")
    print(f"(b) ose-marl --help:           {top:5.2f} s, peak memory {top_memory:3.0f} MB "
          f"{verdict(top, top_memory)}")  # fmt: skip
    print(f"(c) ose-marl --version:        {shown:5.2f} s, peak memory {shown_memory:3.0f} MB "
          f"{verdict(shown, shown_memory)}")  # fmt: skip
    wall, memory = each[slowest][0], max(peak for _, peak in each.values())
    print(f"(d) ose-marl <command> --help: {wall:5.2f} s at most ({slowest}), peak memory "
          f"{memory:3.0f} MB at most ({largest}) {verdict(wall, memory)}")  # fmt: skip
    for name, (wall, memory) in each.items():
        print(f"    {name + ' --help:':<22} {wall:5.2f} s, {memory:3.0f} MB")


if __name__ == "__main__":
    main()
