"""How long the CLI takes to start: a bare interpreter beside ``ose-marl --help``, ``--version``
and every command's ``--help``; and ``ose-marl table1`` with a cold and a warm numba cache.

(a) ``python -c pass``: the interpreter alone;
(b) ``ose-marl --help``;
(c) ``ose-marl --version``;
(d) ``ose-marl <command> --help`` for every command of the parser: the slowest, and the one with
    the most memory;
(e) ``ose-marl table1 --runs 10`` into a fresh folder, first with a fresh numba cache (cold: every
    kernel compiles, the notice on stderr says so) and then twice with the same cache (warm: the
    kernels load from it; the better of the two); the ratio cold / warm beside its target, 4x,
    with the notice the cold run printed and the number the warm runs printed (none).

(a)-(d): the best of ``--repeats`` runs (wall time, and the peak resident memory of that run's
process alone), every command in its own process, as a user would run it (``python -m
ose_marl``, this checkout's). The target, 0.3 s and 60 MB, is printed beside (b), (c) and (d).
(e): ``NUMBA_CACHE_DIR`` points at a temporary folder: the user's own cache is neither read nor
written.

    python benchmarks/bench_startup.py            # best of 5; table1 --runs 10
    python benchmarks/bench_startup.py --smoke    # one run of each; table1 --runs 2 --episodes 11
    python benchmarks/bench_startup.py --only help    # (a)-(d) only; --only compile: (e) only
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
#: The cold start's target, as a multiple of the warm one.
COMPILE_TARGET_RATIO = 4.0
#: The line a cold cache prints on stderr (ose_marl.learning.compiling).
NOTICE = "ose-marl: compiling"


def timed(command: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """Wall seconds and peak resident MB of ``command`` (its process alone)."""
    wall, memory, _ = measure_compile_timed(command, env, cwd)
    return wall, memory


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


def measure_compile_env(cache: Path) -> dict[str, str]:
    """The environment of a command of this checkout's ose_marl (its root first on PYTHONPATH,
    whatever else is installed), its numba cache in ``cache``."""
    path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    return {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": path}


def measure_compile_timed(
    command: list[str], env: dict[str, str], cwd: Path
) -> tuple[float, float, str]:
    """Wall seconds and peak resident MB of ``command`` (its process alone), and its stderr."""
    started = time.perf_counter()
    process = subprocess.Popen(
        command, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    with process.stderr:
        stderr = process.stderr.read()
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - started
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({process.returncode}):\n{stderr}")
    return wall, usage.ru_maxrss / 1024, stderr


def measure_compile(table1_flags: list[str], warm_repeats: int) -> dict[str, object]:
    """``ose-marl table1 *table1_flags`` with a fresh numba cache (cold), then ``warm_repeats``
    times with the cache it filled (warm, the best kept): wall seconds, peak MB and stderr of
    each."""
    cli = [sys.executable, "-m", "ose_marl"]
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as folder:
        work = Path(folder)
        env = measure_compile_env(work / "numba-cache")

        def table1(name: str) -> tuple[float, float, str]:
            return measure_compile_timed(
                [*cli, "table1", *table1_flags, "--out", str(work / name)], env, work
            )

        cold = table1("cold")
        warm = min(table1(f"warm-{k}") for k in range(warm_repeats))
    return {"command": "ose-marl table1 " + " ".join(table1_flags), "cold": cold, "warm": warm}


def measure_compile_report(result: dict[str, object]) -> list[str]:
    """The lines that report :func:`measure_compile`'s ``result``."""
    command = result["command"]
    cold, cold_memory, cold_stderr = result["cold"]
    warm, warm_memory, warm_stderr = result["warm"]
    ratio = cold / warm
    verdict = "met" if ratio <= COMPILE_TARGET_RATIO else "not met"
    notices = [line for line in cold_stderr.splitlines() if line.startswith(NOTICE)]
    warm_notices = [line for line in warm_stderr.splitlines() if line.startswith(NOTICE)]
    return [
        f"{command}, cold cache: {cold:6.2f} s, peak memory {cold_memory:.0f} MB",
        f"{command}, warm cache: {warm:6.2f} s, peak memory {warm_memory:.0f} MB",
        f"cold / warm: {ratio:.1f}x (target <= {COMPILE_TARGET_RATIO:.0f}x: {verdict})",
        f"cold stderr: {notices[0] if notices else '(no notice)'}",
        f"warm stderr: {len(warm_notices)} notice(s)",
    ]


def measure_help(repeats: int) -> None:
    """(a)-(d): the interpreter, --help, --version and every command's --help."""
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
    print(f"best of {repeats}")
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="one run of each, a tiny table1 (CI)")
    parser.add_argument("--repeats", type=int, default=5, help="runs of each; the best is kept")
    parser.add_argument("--only", choices=("help", "compile"), help="one part only")
    args = parser.parse_args()
    print(f"machine: {describe_machine()}")
    print(f"ose-marl {version('ose-marl')}, numba {version('numba')}")
    if args.only != "compile":
        measure_help(1 if args.smoke else args.repeats)
    if args.only != "help":
        flags = ["--runs", "2", "--episodes", "11"] if args.smoke else ["--runs", "10"]
        for line in measure_compile_report(measure_compile(flags, 1 if args.smoke else 2)):
            print(line)


if __name__ == "__main__":
    main()
