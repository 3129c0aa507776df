"""Every configuration flag a study command accepts changes the configurations it runs (issue 18:
a flag a study cannot honour is refused, never dropped). New fields of the configuration are
covered as they come: each flag gets a valid value other than its default, found from the field's
own checks."""

from __future__ import annotations

import argparse

import pytest

from ose_marl.cli import main
from ose_marl.cli.main import build_parser
from ose_marl.config import TrainConfig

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
    value."""
    default = TrainConfig()
    if field in SPECIAL:
        return SPECIAL[field]
    section, _, name = field.rpartition(".")
    value = getattr(getattr(default, section) if section else default, name)
    flag = action.option_strings[0]
    if isinstance(value, bool):
        return [flag.replace("--", "--no-", 1) if value else flag], not value
    if isinstance(value, str):
        try:
            TrainConfig().override({field: "?"})
        except ValueError as error:
            choices = str(error).rpartition("one of ")[2].split(", ")
        other = next(c for c in choices if c != value)
        return [flag, other], other
    for candidate in (value + 1, value - 1, value / 2) if value else (1, 0.5):
        candidate = type(value)(candidate)
        try:
            TrainConfig().override({field: candidate})
        except ValueError:
            continue
        return [flag, str(candidate)], candidate
    raise AssertionError(f"no other valid value found for {field}")


def read(config: TrainConfig, field: str):
    section, _, name = field.rpartition(".")
    value = getattr(getattr(config, section) if section else config, name)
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

    def capture(configs, runs, **options):
        seen.extend(configs)
        raise Stop

    monkeypatch.setattr("ose_marl.studies.runner.run_experiment", capture)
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

    def capture(configs, runs, **options):
        seen.extend(configs)
        raise Stop

    monkeypatch.setattr("ose_marl.studies.runner.run_experiment", capture)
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
