"""How long the CLI takes to start: a bare interpreter, ``ose-marl --help``, and ``ose-marl table1``
with a cold and a warm numba cache.

(a) ``python -c pass``: the interpreter alone (best of 5);
(b) ``ose-marl --help``: wall time and peak resident memory (best of 5);
(c) ``ose-marl table1 --runs 10`` into a fresh folder, first with a fresh numba cache (cold:
    every kernel compiles, the notice on stderr says so) and then twice with the same cache
    (warm: the kernels load from it; the better of the two). The ratio cold / warm is printed
    beside its target, 4x.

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
TARGET_RATIO = 4.0
#: The line a cold cache prints on stderr (ose_marl.learning.compiling).
NOTICE = "ose-marl: compiling"


def timed(command: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float, str]:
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


def best(repeats: int, command: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """The shortest wall time of ``repeats`` runs of ``command`` and the peak memory of that run."""
    runs = [timed(command, env, cwd)[:2] for _ in range(repeats)]
    return min(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="a tiny table1, one of each (CI)")
    args = parser.parse_args()
    repeats = 1 if args.smoke else 5
    table1_flags = ["--runs", "2", "--episodes", "5"] if args.smoke else ["--runs", "10"]
    cli = [sys.executable, "-m", "ose_marl"]
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as folder:
        work = Path(folder)
        # This checkout's ose_marl first, whatever else is installed.
        path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
        env = {**os.environ, "NUMBA_CACHE_DIR": str(work / "numba-cache"), "PYTHONPATH": path}
        bare, _ = best(repeats, [sys.executable, "-c", "pass"], env, work)
        help_wall, help_memory = best(repeats, [*cli, "--help"], env, work)

        def table1(name: str) -> tuple[float, float, str]:
            return timed([*cli, "table1", *table1_flags, "--out", str(work / name)], env, work)

        cold, cold_memory, cold_stderr = table1("cold")
        warm_runs = [table1(f"warm-{k}") for k in range(1 if args.smoke else 2)]
        warm, warm_memory, warm_stderr = min(warm_runs)
    ratio = cold / warm
    print(f"machine: {describe_machine()}")
    print(f"ose-marl {version('ose-marl')}, numba {version('numba')}")
    print(f"(a) python -c pass:         {bare:6.2f} s")
    print(f"(b) ose-marl --help:        {help_wall:6.2f} s, peak memory {help_memory:.0f} MB")
    command = "ose-marl table1 " + " ".join(table1_flags)
    print(f"(c) {command}, cold cache: {cold:6.2f} s, peak memory {cold_memory:.0f} MB")
    print(f"    {command}, warm cache: {warm:6.2f} s, peak memory {warm_memory:.0f} MB")
    verdict = "met" if ratio <= TARGET_RATIO else "not met"
    print(
        f"    cold / warm: {ratio:.1f}x (target <= {TARGET_RATIO:.0f}x: {verdict}); "
        f"the bare interpreter: {bare:.2f} s"
    )
    notices = [line for line in cold_stderr.splitlines() if line.startswith(NOTICE)]
    warm_notices = [line for line in warm_stderr.splitlines() if line.startswith(NOTICE)]
    print(f"    cold stderr: {notices[0] if notices else '(no notice)'}")
    print(f"    warm stderr: {len(warm_notices)} notice(s)")


if __name__ == "__main__":
    main()
