"""The engine of a git revision against the working tree's, in one process, calls alternated.

A kernel change of a few percent is smaller than what a shared or virtual machine does to a
timing from one minute to the next, even an idle one (docs/performance.md quotes such swings).
Timing two versions in two processes one after the other then measures the machine. This
script instead imports both versions into one process: ``--base`` (a git revision, default
``main``) is extracted with ``git archive`` into a temporary folder and renamed
``ose_marl_base`` throughout, the working tree's ``ose_marl`` is imported as it is, and each
row calls the two engines in turn (A B, then B A, ...), so both see the same moments of the
machine. The figure of merit is the median of the per-pair ratios new / base, with their
range; the best rate of each side is printed beside it. Both engines run the same
configurations, built by each version's own config code.

    python benchmarks/bench_kernel_ab.py                    # main against the working tree
    python benchmarks/bench_kernel_ab.py --base HEAD~3 --pairs 9 OSE-Q OSE-SARSA
    python benchmarks/bench_kernel_ab.py --smoke            # HEAD, 2 runs x 5 episodes (CI)

Rows: the paper map, 100 runs x 100 episodes, one thread (Q, SARSA, OSE-Q, OSE-SARSA, DeadEnd-Q,
DeadEnd-SARSA, PathBound-Q, PathBound-SARSA), and one run of the 100 x 100 world with 32 robots
(Q large, SARSA large, PathBound-Q large), as in ``bench_floor.py``; the path-bound rows only
where both versions have the rule. Rates are robot-steps per CPU second of this process.
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe_machine

ROOT = Path(__file__).resolve().parent.parent
#: The large world of the scaling target, as in bench_floor.py.
LARGE = "random-100x100-r32-s1"


def extract(revision: str, folder: Path) -> None:
    """``revision``'s ``ose_marl`` (with ``envs`` and ``viz`` in it, as installed) in ``folder``
    as the package ``ose_marl_base``."""
    source = folder / "source"
    source.mkdir()
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", revision, "ose_marl", "envs", "viz"],
        check=True,
        capture_output=True,
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(source)], input=archive, check=True)
    package = source / "ose_marl"
    for part in ("envs", "viz"):  # symlinks in the repository, folders once installed
        link = package / part
        if link.is_symlink() or link.is_file():
            link.unlink()
        if not link.exists():
            shutil.copytree(source / part, link)
    target = folder / "ose_marl_base"
    package.rename(target)
    for path in target.rglob("*"):
        if path.is_file() and path.suffix in {".py", ".toml", ".txt", ".json", ".md"}:
            text = path.read_text(encoding="utf-8")
            if "ose_marl" in text:
                path.write_text(text.replace("ose_marl", "ose_marl_base"), encoding="utf-8")


def import_engine(package: str):
    """``package``'s engine module: ``learning/engine.py``, or ``engine.py`` in revisions before
    the package had subpackages."""
    try:
        return importlib.import_module(f"{package}.learning.engine")
    except ModuleNotFoundError:
        return importlib.import_module(f"{package}.engine")


def rows(package: str, runs: int, episodes: int) -> dict[str, tuple[object, int]]:
    """name -> (configuration, runs), built by ``package``'s own config code."""
    config = importlib.import_module(f"{package}.config")
    maps = importlib.import_module(f"{package}.envs.maps")
    scaling = importlib.import_module(f"{package}.studies.scaling")
    base = config.TrainConfig().override(
        {"episodes": episodes, "elimination.enabled": False, "learner.algorithm": "q_lambda"}
    )
    sarsa = {"learner.algorithm": "sarsa_lambda"}
    ose = base.override({"elimination.enabled": True, "elimination.start": 5})
    dead_end = base.override({"elimination.enabled": True, "elimination.rule": "dead_end"})
    large = scaling.rung_config(maps.load_map(LARGE), base).override({"episodes": episodes})
    table = {
        "Q": (base, runs),
        "SARSA": (base.override(sarsa), runs),
        "OSE-Q": (ose, runs),
        "OSE-SARSA": (ose.override(sarsa), runs),
        "DeadEnd-Q": (dead_end, runs),
        "DeadEnd-SARSA": (dead_end.override(sarsa), runs),
        "Q large": (large, 1),
        "SARSA large": (large.override(sarsa), 1),
    }
    path_bound = {"elimination.enabled": True, "elimination.rule": "path_bound"}
    try:
        table["PathBound-Q"] = (base.override(path_bound), runs)
    except ValueError:  # a revision without path-bound elimination: its rows are left out
        return table
    table["PathBound-SARSA"] = (base.override({**path_bound, **sarsa}), runs)
    table["PathBound-Q large"] = (large.override(path_bound), 1)
    return table


def rate(engine, config, runs: int) -> float:
    """M robot-steps per CPU second of one call of ``engine.run_batch``."""
    started = time.process_time()
    batch = engine.run_batch(config, range(runs), threads=1, keep_tables=False)
    steps = int(batch.steps.sum())
    return steps / max(time.process_time() - started, 1e-9) / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rows", nargs="*", help="rows to time (default: all)")
    parser.add_argument("--base", default="main", help="git revision to compare against")
    parser.add_argument("--pairs", type=int, default=7, help="alternated pairs per row")
    parser.add_argument("--smoke", action="store_true", help="HEAD, 2 runs x 5 episodes, 1 pair")
    args = parser.parse_args()
    runs, episodes = (2, 5) if args.smoke else (100, 100)
    base_revision = "HEAD" if args.smoke else args.base
    pairs = 1 if args.smoke else args.pairs
    with tempfile.TemporaryDirectory(prefix="bench-kernel-ab-") as folder:
        extract(base_revision, Path(folder))
        sys.path.insert(0, folder)
        base_engine = import_engine("ose_marl_base")
        new_engine = import_engine("ose_marl")
        base_rows = rows("ose_marl_base", runs, episodes)
        new_rows = rows("ose_marl", runs, episodes)
        unknown = sorted(set(args.rows) - set(new_rows))
        if unknown:
            parser.error(f"unknown row(s) {unknown}: choose from {sorted(new_rows)}")
        if args.smoke:  # one world of each kind is enough to keep the script working
            base_rows = {name: base_rows[name] for name in ("Q", "OSE-SARSA", "PathBound-Q")}
        print(f"machine: {describe_machine()}")
        print(
            f"{base_revision} (base) against the working tree (new), paper map {runs} runs x "
            f"{episodes} episodes, large world {LARGE} one run; one thread, {pairs} pair(s)"
        )
        print(f"{'row':15s} {'base':>7s} {'new':>7s}  new/base, median of pairs [range]")
        for name, (base_config, base_runs) in base_rows.items():
            if (args.rows and name not in args.rows) or name not in new_rows:
                continue
            new_config, new_runs = new_rows[name]
            rate(base_engine, base_config, base_runs)  # compile or load both first
            rate(new_engine, new_config, new_runs)
            ratios, best_base, best_new = [], 0.0, 0.0
            for k in range(pairs):
                if k % 2:
                    new = rate(new_engine, new_config, new_runs)
                    base = rate(base_engine, base_config, base_runs)
                else:
                    base = rate(base_engine, base_config, base_runs)
                    new = rate(new_engine, new_config, new_runs)
                ratios.append(new / base)
                best_base, best_new = max(best_base, base), max(best_new, new)
            print(
                f"{name:15s} {best_base:7.2f} {best_new:7.2f}  {statistics.median(ratios):.3f} "
                f"[{min(ratios):.3f}, {max(ratios):.3f}]",
                flush=True,
            )


if __name__ == "__main__":
    main()
