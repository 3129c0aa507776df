"""How long the CLI takes to start: ``ose-marl table1`` with a cold and a warm numba cache.

``ose-marl table1 --runs 10`` runs into a fresh folder, first with a fresh numba cache (cold:
every kernel compiles, the notice on stderr says so) and then twice with the same cache (warm:
the kernels load from it; the better of the two). The ratio cold / warm is printed beside its
target, 4x, with the notice the cold run printed and the number the warm runs printed (none).

Every command runs in its own process, as a user would run it (``python -m ose_marl``, this
checkout's), with ``NUMBA_CACHE_DIR`` pointing at a temporary folder: the user's own cache is
neither read nor written.

    python benchmarks/bench_startup.py            # the full measurement
    python benchmarks/bench_startup.py --smoke    # table1 --runs 2 --episodes 5, one of each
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
#: The cold start's target, as a multiple of the warm one.
COMPILE_TARGET_RATIO = 4.0
#: The line a cold cache prints on stderr (ose_marl.learning.compiling).
NOTICE = "ose-marl: compiling"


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="a tiny table1, one of each (CI)")
    args = parser.parse_args()
    table1_flags = ["--runs", "2", "--episodes", "5"] if args.smoke else ["--runs", "10"]
    result = measure_compile(table1_flags, warm_repeats=1 if args.smoke else 2)
    print(f"machine: {describe_machine()}")
    print(f"ose-marl {version('ose-marl')}, numba {version('numba')}")
    for line in measure_compile_report(result):
        print(line)


if __name__ == "__main__":
    main()
