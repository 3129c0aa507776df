"""Every configuration flag a study command accepts changes the configurations it runs (issue 18:
a flag a study cannot honour is refused, never dropped). New fields of the configuration are
covered as they come: each flag gets a valid value other than its default, found from the field's
own checks."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from cli_run import run

from ose_marl.cli import main
from ose_marl.cli.main import build_parser
from ose_marl.config import EliminationConfig, TrainConfig
from ose_marl.elimination_rules import RULE_CHOICES, unread_remedy, unread_settings

#: The rule that runs every rule, under which every elimination setting is read.
EVERY_RULE = RULE_CHOICES[-1]

#: Values for fields whose neighbours of the default are not valid: (words, value).
SPECIAL = {
    "elimination.connectivity": (["--connectivity", "8"], 8),
    "map": (["--map", "corridor"], "corridor"),
    "rewards": (["--rewards=-1,5,-3"], (-1.0, 5.0, -3.0)),
}
#: Flags a study sets per configuration from its own flags: refused (not offered), never
#: accepted and dropped.
REFUSED = {"ablation": ["--initial-threshold", "--i0", "--threshold-warmup", "--h"]}
#: The arguments that keep each command small and in this process.
COMMANDS = {
    "experiment": ["--runs", "2", "--algorithms", "q_lambda", "--elimination-starts", "none,2"],
    "table1": ["--runs", "2"],
    "ablation": [
        "--runs",
        "2",
        "--readings",
        "spec",
        "--initial-thresholds",
        "8",
        "--threshold-warmups",
        "0",
        "--algorithms",
        "q_lambda",
    ],
}


class Stop(Exception):
    pass


def config_flags(command: str) -> list[tuple[str, str, argparse.Action]]:
    """(dotted field, flag, action) of every configuration flag of ``command``."""
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    found = []
    for action in commands.choices[command]._actions:
        section, dot, name = action.dest.partition(".")
        if dot and section in ("learner", "elimination", "training"):
            field = name if section == "training" else action.dest
            found.append((field, action.option_strings[0], action))
    return found


def other_value(field: str, action: argparse.Action) -> tuple[list[str], object]:
    """Command-line words that set ``field`` to a valid value other than its default, and the
    value; a rule's own setting that the default rule (ose) does not read with the ``--rule``
    that runs its rule too (alone it is refused: it would change nothing)."""
    if field in SPECIAL:
        return SPECIAL[field]
    words, value = _other_value(field, action)
    name = field.removeprefix("elimination.").partition(".")[0]
    if field.startswith("elimination.") and unread_settings("ose", (name,)):
        words = ["--rule", unread_remedy(name, "ose")[1], *words]
    return words, value


def _other_value(field: str, action: argparse.Action) -> tuple[list[str], object]:
    default = TrainConfig(elimination=EliminationConfig(rule=EVERY_RULE))
    value = dotted(default, field)
    flag = action.option_strings[0]
    if isinstance(value, bool):
        return [flag.replace("--", "--no-", 1) if value else flag], not value
    if isinstance(value, str):
        try:
            default.override({field: "?"})
        except ValueError as error:
            choices = str(error).rpartition("one of ")[2].split(", ")
        other = next(c for c in choices if c != value)
        return [flag, other], other
    for candidate in (value + 1, value - 1, value / 2) if value else (1, 0.5):
        candidate = type(value)(candidate)
        try:
            default.override({field: candidate})
        except ValueError:
            continue
        return [flag, str(candidate)], candidate
    raise AssertionError(f"no other valid value found for {field}")


def dotted(config: TrainConfig, field: str):
    """The value of the dotted setting ``field`` (``elimination.path_bound.slack``) of ``config``."""
    value = config
    for part in field.split("."):
        value = getattr(value, part)
    return value


def read(config: TrainConfig, field: str):
    value = dotted(config, field)
    return value.name if field == "map" else value


CASES = [(command, field, action) for command in COMMANDS for field, _, action in
         config_flags(command)]  # fmt: skip


@pytest.mark.parametrize(
    ("command", "field", "action"), CASES, ids=[f"{c}-{f}" for c, f, _ in CASES]
)
def test_every_config_flag_changes_what_the_study_runs(command, field, action, tmp_path,
                                                       monkeypatch, capsys):  # fmt: skip
    """Each flag changes every configuration the study runs, or the study refuses it in one
    line naming the flag (``table1 --rule dead_end``: a rule without OSE's start p, which the
    paper's protocol varies); never accepted and dropped."""
    seen = []

    def capture(checked, out):
        seen.extend(checked.configs)
        raise Stop

    monkeypatch.setattr("ose_marl.studies.runner.run_checked", capture)
    words, value = other_value(field, action)
    argv = [command, *COMMANDS[command], "--out", str(tmp_path / "out"), *words]
    try:
        status = main(argv)
    except Stop:
        assert seen and all(read(config, field) == value for config in seen), (field, words)
        return
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and words[0] in err, (status, err)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("command", "flag"), [(command, flag) for command, flags in REFUSED.items() for flag in flags]
)
def test_a_flag_the_study_sets_itself_is_never_dropped(command, flag, tmp_path, capsys,
                                                        monkeypatch):  # fmt: skip
    """Regression: ``ablation --threshold-warmup 5`` (``--h 5``) was accepted and every setting
    ran with the grid's h. Now the flag is no flag of the command: refused, or read by
    argparse as the abbreviation of the study's own flag (``--threshold-warmups``), which sets
    it, or of ``--help``; never accepted and dropped."""
    seen = []

    def capture(checked, out):
        seen.extend(checked.configs)
        raise Stop

    monkeypatch.setattr("ose_marl.studies.runner.run_checked", capture)
    argv = [command, *COMMANDS[command], "--out", str(tmp_path / "out"), flag, "3"]
    try:
        main(argv)
    except Stop:
        field = "initial_threshold" if "i" in flag.lstrip("-")[:1] else "threshold_warmup"
        ose = [config for config in seen if config.elimination.enabled]
        assert ose and all(getattr(c.elimination, field) == 3.0 for c in ose)
        return
    except SystemExit as exit_:
        assert exit_.code in (0, 2) and not seen  # --help, or refused in one line
        if exit_.code == 2:
            assert capsys.readouterr().err.count("\n") == 1
        return
    raise AssertionError(f"{flag} neither ran, nor was refused")


# -- the studies' own flags ---------------------------------------------------------------------

GRID_FILE = 'runs = 2\n[base]\nepisodes = 3\nmap = "corridor"\n[grid]\nelimination.start = [1, 2]\n'
#: A --config file: a setting none of the commands below sets otherwise.
CONFIG_FILE = "[learner]\nalpha = 0.5\n"
TINY = ["--episodes", "3", "--map", "corridor"]
#: Each command's arguments that keep it small ("{grid}": a sweep file, "{other}": another).
OWN_COMMANDS = {
    "experiment": [*COMMANDS["experiment"], *TINY],
    # table1's p = 1..11 need 11 episodes, the ablation's start p = 5 five (fewer: refused).
    "table1": [*COMMANDS["table1"], "--episodes", "11", "--map", "corridor"],
    "ablation": [*COMMANDS["ablation"], "--episodes", "5", "--map", "corridor"],
    "sweep": ["{grid}"],
    "scaling": ["--ladder", "corridor", "--runs", "2", "--reading", "spec"],
    "deadends": ["--ladder", "corridor", "--runs", "2"],
    "rules": ["--ladder", "corridor", "--runs", "2"],
}
#: The flags of the commands that summarize with the command line's statistics.
STATISTICS_FLAGS = {
    "--window": (["--window", "2"], "statistics"),
    "--resamples": (["--resamples", "500"], "statistics"),
    "--bootstrap-seed": (["--bootstrap-seed", "3"], "statistics"),
}
#: flag -> (words that set it to a value other than the one above, what it changes in the first
#: experiment the study runs); "refused": refused in one line naming the flag. The
#: configuration's own flags (--alpha, --mu, ...) are the tests above.
OWN_FLAGS = {
    "experiment": {
        **STATISTICS_FLAGS,
        "--algorithms": (["--algorithms", "sarsa_lambda"], "configs"),
        "--elimination-starts": (["--elimination-starts", "none,3"], "configs"),
        "--runs": (["--runs", "3"], "runs"),
        "--record": (["--record"], "keep_eliminations"),
        "--config": (["--config", "{config}"], "configs"),
    },
    "table1": {
        **STATISTICS_FLAGS,
        "--runs": (["--runs", "3"], "runs"),
        "--rel-tol": (["--rel-tol", "0.1"], "statistics"),
        "--abs-tol": (["--abs-tol", "2"], "statistics"),
        "--record": (["--record"], "keep_eliminations"),
        "--config": (["--config", "{config}"], "configs"),
    },
    "ablation": {
        **STATISTICS_FLAGS,
        # The selection phase runs first; the confirmation's seeds follow its R seeds.
        "--runs": (["--runs", "3"], "runs"),
        "--readings": (["--readings", "visited"], "configs"),
        "--initial-thresholds": (["--initial-thresholds", "16"], "configs"),
        "--threshold-warmups": (["--threshold-warmups", "5"], "configs"),
        "--algorithms": (["--algorithms", "sarsa_lambda"], "configs"),
        "--start": (["--start", "2"], "configs"),
        "--config": (["--config", "{config}"], "configs"),
    },
    "sweep": {
        **STATISTICS_FLAGS,
        "grid": (["{other}"], "configs"),
        "--runs": (["--runs", "3"], "runs"),
        "--record": (["--record"], "keep_eliminations"),
    },
    "scaling": {
        "--ladder": (["--ladder", "open-4x4-r1-s0"], "configs"),
        "--runs": (["--runs", "3"], "runs"),
        "--reading": (["--reading", "visited"], "configs"),
        "--seed": (["--seed", "5"], "configs"),
    },
    "deadends": {
        "--ladder": (["--ladder", "open-4x4-r1-s0"], "configs"),
        # The confirmation phase's seeds follow the selection's R seeds.
        "--runs": (["--runs", "3"], ("runs", "configs")),
        "--seed": (["--seed", "5"], "configs"),
    },
    "rules": {
        # The dead-ends study's configurations, on the same ladder and runs.
        "--preset": (["--preset", "deadends"], "configs"),
        "--ladder": (["--ladder", "open-4x4-r1-s0"], "configs"),
        "--runs": (["--runs", "3"], ("runs", "configs")),
        "--seed": (["--seed", "5"], "configs"),
    },
}
#: The run flags every one of these commands has.
RUN_FLAGS = {
    "--out": (["--out", "{elsewhere}"], "out"),
    "--workers": (["--workers", "2"], "workers"),
    "--engine": (["--engine", "pettingzoo"], "engine"),
    "--confidence": (["--confidence", "0.8"], "statistics"),
    "--resume": (["--resume"], "resume"),
    "--force": (["--force"], "force"),
    "--backend": (["--backend", "ray"], "backend"),
    "--address": (["--address", "127.0.0.1:1"], "refused"),
    # Lifts the time limit of a study estimated over it: these small studies run the same.
    "--yes": (["--yes"], ()),
}
OWN_CASES = [(command, flag) for command in OWN_COMMANDS
             for flag in {**RUN_FLAGS, **OWN_FLAGS[command]}]  # fmt: skip


def first_experiment(command: str, words: list[str], folder, monkeypatch) -> dict | None:
    """What ``command`` with ``words`` would run first (its first experiment's plan, runs and
    options), caught before anything runs and before any backend starts; None if the command
    refused its arguments (exit 2)."""
    import contextlib

    seen = {}

    def capture(checked, out):
        backend = checked.backend
        seen.update(
            configs=[(label, config.to_dict()) for label, config in zip(
                checked.labels, checked.configs, strict=True)],
            runs=checked.runs, backend=type(backend).__name__, out=str(out),
            statistics=repr(checked.statistics), engine=checked.engine, resume=checked.resume,
            force=checked.force, progress=checked.progress,
            keep_eliminations=checked.keep_eliminations,
            workers=getattr(backend, "requested", getattr(backend, "_workers", None)),
            address=getattr(backend, "address", None),
        )  # fmt: skip
        raise Stop

    monkeypatch.setattr("ose_marl.studies.runner.run_checked", capture)
    # No Ray instance is started: the backend is only built (and caught above).
    monkeypatch.setattr("ose_marl.studies.runner.hold", lambda *a, **k: contextlib.nullcontext())
    folder.mkdir()
    (folder / "grid.toml").write_text(GRID_FILE)
    (folder / "other.toml").write_text(GRID_FILE.replace("[1, 2]", "[1, 3]"))
    (folder / "config.toml").write_text(CONFIG_FILE)
    places = {"grid": folder / "grid.toml", "other": folder / "other.toml",
              "config": folder / "config.toml", "elsewhere": folder / "elsewhere"}  # fmt: skip
    argv = [command, *OWN_COMMANDS[command], "--out", str(folder / "out"), *words]
    argv = [word.format(**places) for word in argv]
    if command == "sweep" and "{other}" in words:
        argv.remove(str(places["grid"]))
    try:
        status = main(argv)
    except Stop:
        seen["out"] = str(Path(seen["out"]).relative_to(folder))
        return seen
    assert status == 2
    return None


#: Each command's first experiment without any of the flags (made once per command).
PLAIN: dict[str, dict] = {}


def test_every_flag_of_the_studies_is_in_the_table():
    """A flag added to a study command needs its row here, or among the configuration's flags
    (a dotted destination: the tests above), or the test fails."""
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for command in OWN_COMMANDS:
        flags = {
            (action.option_strings or [action.dest])[0]
            for action in commands.choices[command]._actions
            if "." not in action.dest
        }
        flags -= {"-h"}
        assert flags == {*RUN_FLAGS, *OWN_FLAGS[command]}, command


@pytest.mark.parametrize(("command", "flag"), OWN_CASES, ids=[f"{c}{f}" for c, f in OWN_CASES])
def test_every_flag_of_a_study_changes_what_it_runs_or_is_refused(command, flag, tmp_path,
                                                                  monkeypatch, capsys):  # fmt: skip
    words, changes = {**RUN_FLAGS, **OWN_FLAGS[command]}[flag]
    if command not in PLAIN:
        PLAIN[command] = first_experiment(command, [], tmp_path / "plain", monkeypatch)
    plain = PLAIN[command]
    assert plain is not None
    flagged = first_experiment(command, words, tmp_path / "flagged", monkeypatch)
    if changes == "refused":
        err = capsys.readouterr().err
        assert flagged is None and err.count("\n") == 1 and flag in err, err
        return
    assert flagged is not None, capsys.readouterr().err
    changes = {changes} if isinstance(changes, str) else set(changes)
    changed = {key for key in plain if plain[key] != flagged[key]}
    # Nothing else changes (but the folder of a phase named after its map: scaling's rungs).
    assert changes <= changed <= {*changes, "out"}, (flag, changed)


@pytest.mark.parametrize(
    ("command", "module"),
    [
        ("table1", "ose_marl.studies.table1"),
        ("ablation", "ose_marl.studies.ablation"),
        ("scaling", "ose_marl.studies.scaling"),
        ("deadends", "ose_marl.studies.deadends"),
        ("rules", "ose_marl.studies.rules"),
        ("experiment", None),
        ("sweep", None),
    ],
)
def test_a_studys_help_lists_every_file_its_declaration_writes(command, module, capsys):
    import importlib

    from ose_marl.running.folders import EXPERIMENT_FILES

    status, out, _ = run([command, "--help"], capsys)
    assert status == 0
    text = " ".join(out.split())  # argparse wraps the description
    files = importlib.import_module(module).FILES if module else ()
    for name in (*files, *EXPERIMENT_FILES, "study.json"):
        assert name in text, f"{command} --help does not name {name}"


def test_every_command_that_runs_experiments_says_the_same_of_workers(capsys):
    helps = set()
    for command in ("experiment", "table1", "ablation", "sweep", "scaling", "deadends", "rules"):
        _, out, _ = run([command, "--help"], capsys)
        text = " ".join(out.split())
        start = text.index("--workers WORKERS ", text.index("options:")) + len("--workers WORKERS")
        helps.add(text[start : text.index(")", text.index("cluster", start)) + 1].strip())
    assert len(helps) == 1, helps
    assert "worker processes (default: every core" in helps.pop()


def test_every_study_command_is_declared_with_its_study_and_lists_its_record_files():
    """Each study module declares its command line (COMMAND) with the files its record lists."""
    import importlib

    from ose_marl.cli.study_parsers import STUDIES

    names = []
    for module, _ in STUDIES:
        study = importlib.import_module(module)
        names.append(study.COMMAND.name)
        assert study.COMMAND.files == getattr(study, "FILES", ())
    assert names == ["experiment", "table1", "ablation", "sweep", "scaling", "deadends", "rules"]


def test_a_study_command_refuses_an_unknown_group_of_flags():
    from ose_marl.studies.command_line import StudyCommand

    with pytest.raises(ValueError, match=r"unknown option group\(s\) \['workers'\]"):
        StudyCommand("x", "x", "x", (), parts=("experiment", "workers"))
    with pytest.raises(ValueError, match="needs the recording's name"):
        StudyCommand("x", "x", "x", (), parts=("record",))
