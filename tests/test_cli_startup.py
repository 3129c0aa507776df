"""The command line starts at once: ``ose-marl --help``, ``--version`` and every command's
``--help`` import none of the heavy libraries (the figures: benchmarks/bench_startup.py). Every
study's command is declared apart from the study (``ose_marl/studies/<study>_command.py``), and
the defaults its help shows are the ones the study runs with."""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import inspect
import subprocess
import sys

from ose_marl.cli.main import build_parser
from ose_marl.cli.study_parsers import STUDIES

#: What a --help must not load (each costs a tenth of a second to seconds, and memory).
HEAVY = ("numpy", "polars", "numba", "scipy", "matplotlib", "rerun", "pettingzoo", "gymnasium")


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def heavy_modules_after(argvs: list[list[str]]) -> dict[str, list[str]]:
    """For each argv, run in one fresh interpreter one after the other, the heavy libraries
    loaded once it has run (SystemExit, as --help ends, caught)."""
    script = f"""
import sys
from ose_marl.cli import main
for argv in {argvs!r}:
    try:
        main(argv)
    except SystemExit:
        pass
    loaded = sorted({{name.partition(".")[0] for name in sys.modules}} & set({HEAVY!r}))
    print("LOADED", " ".join(argv), "=", ",".join(loaded), file=sys.stderr)
"""
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True
    )
    found = {}
    for line in done.stderr.splitlines():
        if line.startswith("LOADED "):
            words, _, loaded = line.removeprefix("LOADED ").partition(" = ")
            found[words] = [name for name in loaded.split(",") if name]
    return found


def test_help_version_and_every_commands_help_load_no_heavy_library():
    argvs = [["--help"], ["--version"], *([name, "--help"] for name in subcommands())]
    found = heavy_modules_after(argvs)
    assert list(found) == [" ".join(argv) for argv in argvs]  # every one ran
    assert found == {words: [] for words in found}


def test_the_check_sees_a_heavy_library_when_one_loads():
    """The check above can fail: a command that runs (maps lists the built-in maps) loads
    numpy, and the check says so."""
    assert "numpy" in heavy_modules_after([["maps"]])["maps"]


def test_every_command_is_checked_and_each_study_command_is_declared_apart_from_its_study():
    names = set(subcommands())
    assert {"train", "experiment", "table1", "ablation", "sweep", "scaling", "deadends", "maps",
            "inspect", "view", "compare"} <= names  # fmt: skip
    for module, _ in STUDIES:
        study, _, part = module.rpartition("_")
        assert part == "command" and importlib.util.find_spec(study) is not None, module
        assert importlib.import_module(module).COMMAND.name in names


def declared(module) -> list[str]:
    """The names a module assigns at its top level (not those it imports), in order."""
    tree = ast.parse(inspect.getsource(module))
    names = []
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        names += [target.id for target in targets if isinstance(target, ast.Name)]
    return names


def test_each_study_takes_the_constants_its_command_shows_from_the_declaration():
    """One source: a constant of a command's declaration that the study has too is the same
    object, imported, never a copy."""
    shared = {}
    for module, _ in STUDIES:
        command = importlib.import_module(module)
        study = importlib.import_module(module.removesuffix("_command"))
        names = [name for name in declared(command) if name.isupper() and name != "COMMAND"]
        shared[module] = [name for name in names if hasattr(study, name)]
        for name in shared[module]:
            assert getattr(study, name) is getattr(command, name), (module, name)
    assert shared["ose_marl.studies.ablation_command"] == [
        "READINGS", "INITIAL_THRESHOLDS", "THRESHOLD_WARMUPS", "ELIMINATION_START", "RUNS", "FILES",
    ]  # fmt: skip
    assert shared["ose_marl.studies.deadends_command"] == ["FULL_LADDER", "LADDER", "RUNS", "FILES"]


def defaults(command: str) -> argparse.Namespace:
    """The values a study command runs with when no flag is given."""
    parser = subcommands()[command]
    required = {"sweep": ["grid.toml"]}
    return parser.parse_args(required.get(command, []))


def help_text(command: str) -> str:
    """The command's help without its white space (argparse wraps lines, and long words)."""
    return "".join(subcommands()[command].format_help().split())


def test_every_study_commands_help_shows_the_defaults_the_study_runs_with():
    from ose_marl.config import ALGORITHMS
    from ose_marl.evaluation.intervals import Statistics
    from ose_marl.evaluation.published import PAPER_RUNS, PAPER_STARTS
    from ose_marl.studies import ablation, deadends, scaling, sweep

    plain = defaults("experiment")
    assert plain.algorithms == ["q_lambda", "sarsa_lambda"] == list(ALGORITHMS)
    assert plain.elimination_starts == [None, 1, 3, 5, 7, 9, 11] == list(PAPER_STARTS)
    assert "(default:none,1,3,5,7,9,11;witha--rulethathasnostart" in help_text("experiment")

    table1 = defaults("table1")
    assert (table1.runs, table1.rel_tol, table1.abs_tol) == (400, 0.05, 1.0)
    assert (PAPER_RUNS, Statistics().rel_tol, Statistics().abs_tol) == (400, 0.05, 1.0)
    assert "(default:0.05)" in help_text("table1") and "(default:1.0)" in help_text("table1")

    grid = inspect.signature(ablation.settings).parameters
    run = inspect.signature(ablation.run_ablation).parameters
    study = defaults("ablation")
    assert study.readings == list(grid["readings"].default) == list(ablation.READINGS)
    assert study.initial_thresholds == [8.0, 16.0, 32.0, 64.0]
    assert tuple(study.initial_thresholds) == grid["initial_thresholds"].default
    assert study.threshold_warmups == [0.0, 5.0, 20.0]
    assert tuple(study.threshold_warmups) == grid["threshold_warmups"].default
    assert (study.runs, study.start, study.out) == (100, 5, "results/ablation")
    assert (run["runs"].default, run["start"].default, run["out"].default) == (
        100, 5, "results/ablation"
    )  # fmt: skip
    assert "I0values(default:8,16,32,64)" in help_text("ablation")

    for module, runs in ((scaling, 10), (deadends, 10)):
        name = module.__name__.rpartition(".")[2]
        run = inspect.signature(getattr(module, f"run_{name}")).parameters
        study = defaults(name)
        assert tuple(study.ladder) == run["ladder"].default == module.LADDER
        assert study.runs == run["runs"].default == runs
        assert study.out == run["out"].default == f"results/{name}"
        assert f"(default:{','.join(module.LADDER)}" in help_text(name)
    assert deadends.LADDER[0] == "maze-21x21-r1-s0-openings0"
    assert scaling.LADDER[-1] == "random-100x100-r32-s1"

    assert defaults("sweep").runs is None  # the file's runs, else DEFAULT_RUNS
    assert sweep.DEFAULT_RUNS == 20 and "thesweepfile'sruns,else20)" in help_text("sweep")

    from ose_marl.studies import rules
    from ose_marl.studies.rules_command import PRESETS

    run = inspect.signature(rules.run_rules).parameters
    study = defaults("rules")
    # --ladder, --runs and --out are the preset's (the handler fills them in): none is set here.
    assert (study.preset, study.ladder, study.runs, study.out) == ("rules", None, None, None)
    assert PRESETS["rules"] == (rules.LADDER, 50, rules.FILES, "results/rules")
    ladder, runs, _, out = PRESETS["rules"]
    assert (run["ladder"].default, run["runs"].default, run["out"].default) == (ladder, runs, out)
    assert PRESETS["deadends"][:2] == (deadends.LADDER, 10)
    assert f"(default:{','.join(rules.LADDER)};with--presetdeadends" in help_text("rules")
    assert "(default:50;with--presetdeadends10)" in help_text("rules")
