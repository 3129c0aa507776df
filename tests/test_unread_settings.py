"""Settings that would do nothing are refused in one line that says why (docs/guarantees.md): a
rule's own setting while that rule does not run, ``--no-elimination`` beside an elimination
flag, p-variants after the last episode, a repeated reading, too few bootstrap resamples, and
a held-out seed past the largest; the defaults keep working."""

from __future__ import annotations

import contextlib
from dataclasses import fields

import pytest
from cli_run import run

from ose_marl.config import MAX_SEED, EliminationConfig, PathBoundConfig, TrainConfig
from ose_marl.elimination_rules import RULE_CHOICES, RULES, SHARED_PARAMETERS
from ose_marl.evaluation.intervals import Statistics, minimum_resamples

#: Which rules read which elimination field, written out by hand from the kernels
#: (learning/rules/*.py: ``params``) so that the registry is checked against them; every other
#: field (enabled, rule, connectivity, protect_starts, protect_best_walk) every rule reads.
READ_BY = {
    "start": {"ose"},
    "insignificance_step": {"ose"},
    "initial_threshold": {"ose"},
    "threshold_warmup": {"ose"},
    "counters": {"ose"},
    "minimum": {"ose"},
    "eliminated_neighbours": {"ose"},
    "threshold_schedule": {"ose"},
    "closed_after": {"dead_end"},
    "timing": {"dead_end"},
    "visited_guard": {"dead_end"},
    "path_bound": {"path_bound"},
}
#: A valid value other than the default of every elimination field.
OTHER = {
    "start": 2,
    "insignificance_step": 2.0,
    "initial_threshold": 3.0,
    "threshold_warmup": 1.0,
    "counters": "visited",
    "minimum": "non-strict",
    "eliminated_neighbours": "exclude",
    "threshold_schedule": "figure3",
    "closed_after": 2,
    "timing": "step",
    "visited_guard": False,
    "path_bound": PathBoundConfig(slack=2),
    "connectivity": 8,
    "protect_starts": True,
    "protect_best_walk": True,
}


def one_line(err: str) -> str:
    assert err.count("\n") == 1, err
    return err


def test_every_field_has_a_value_here():
    assert set(OTHER) == {item.name for item in fields(EliminationConfig)} - {"enabled", "rule"}


def test_the_registry_gives_every_field_one_owner_or_every_rule():
    owned = [name for rule in RULES for name in rule.parameters]
    assert len(owned) == len(set(owned))  # no field is two rules' own
    assert {*owned, *SHARED_PARAMETERS} == {item.name for item in fields(EliminationConfig)}
    assert {name: {rule.name for rule in RULES if name in rule.parameters} for name in owned} == (
        READ_BY
    )


@pytest.mark.parametrize("rule", RULE_CHOICES)
@pytest.mark.parametrize("name", sorted(OTHER))
def test_a_setting_is_refused_exactly_when_no_rule_that_runs_reads_it(rule, name):
    readers = READ_BY.get(name)
    running = set(rule.split("+"))
    if readers is None or readers & running:
        config = EliminationConfig(rule=rule, **{name: OTHER[name]})
        assert getattr(config, name) == OTHER[name]
        return
    with pytest.raises(ValueError) as raised:
        EliminationConfig(rule=rule, **{name: OTHER[name]})
    message = str(raised.value)
    (reader,) = readers
    assert message.startswith(f"elimination.{name}")
    assert f"is read only by the {reader} rule, which rule={rule!r} does not run" in message
    # The remedy runs the rules given and the reader, in the registry's order.
    remedy = "+".join(r for r in ("ose", "dead_end", "path_bound") if r in running | readers)
    assert message.endswith(f"(rule={remedy!r})")


def test_defaults_and_baselines_keep_working():
    # Set to its default, a setting no rule reads changes nothing and is accepted.
    assert EliminationConfig(rule="ose", timing="episode", visited_guard=True).rule == "ose"
    assert EliminationConfig(rule="dead_end", start=5).start == 5
    # A baseline runs no rule: it keeps the settings of the variant it is the baseline of.
    baseline = EliminationConfig(enabled=False, rule="ose", timing="step")
    assert baseline.timing == "step"
    # The library's override names the dotted setting.
    with pytest.raises(ValueError, match=r"^elimination\.path_bound\.slack=2 is read only by "):
        TrainConfig().override({"elimination.path_bound.slack": 2})
    # A run's own JSON (every field written, at its default) loads.
    data = TrainConfig(elimination=EliminationConfig(rule="dead_end")).to_dict()
    assert TrainConfig.from_dict(data).elimination.rule == "dead_end"


def test_a_config_file_names_the_key_it_holds(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[elimination]\nrule = "dead_end"\ncounters = "visited"\n')
    with pytest.raises(ValueError) as raised:
        TrainConfig.from_file(path)
    assert str(raised.value).startswith(f"config file {path}: elimination.counters='visited' is")
    assert "read only by the ose rule" in str(raised.value)


#: (rule, the words of a flag that rule does not read, the flag as named, the rule that reads it,
#: the --rule that runs both): train offers every field, experiment all but the start.
UNREAD_FLAGS = [
    ("ose", ["--timing", "step"], "--timing step", "dead_end", "ose+dead_end"),
    ("ose", ["--no-visited-guard"], "--visited-guard off", "dead_end", "ose+dead_end"),
    ("ose", ["--closed-after", "2"], "--closed-after 2", "dead_end", "ose+dead_end"),
    ("ose", ["--path-bound-slack", "2"], "--path-bound-slack 2", "path_bound", "ose+path_bound"),
    ("dead_end", ["--elimination-start", "2"], "--elimination-start 2", "ose", "ose+dead_end"),
    ("dead_end", ["--i0", "3"], "--initial-threshold 3.0", "ose", "ose+dead_end"),
    ("dead_end", ["--counters", "visited"], "--counters visited", "ose", "ose+dead_end"),
    ("path_bound", ["--timing", "step"], "--timing step", "dead_end", "dead_end+path_bound"),
    ("dead_end+path_bound", ["--mu", "2"], "--insignificance-step 2.0", "ose",
     "ose+dead_end+path_bound"),
]  # fmt: skip


@pytest.mark.parametrize("command", ["train", "experiment"])
@pytest.mark.parametrize(("rule", "words", "named", "reader", "remedy"), UNREAD_FLAGS)
def test_a_flag_the_rule_does_not_read_is_refused_in_one_line(
    command, rule, words, named, reader, remedy, tmp_path, capsys
):
    if command == "experiment" and words[0] == "--elimination-start":
        words, named = ["--i0", "3"], "--initial-threshold 3.0"  # experiment sets p itself
    out = tmp_path / "out"
    argv = [command, "--rule", rule, *words, "--episodes", "2", "--out", out]
    status, stdout, err = run(argv, capsys)
    assert status == 2 and stdout == ""
    # Path-bound elimination has a timing, a k and a guard of its own: named beside the remedy.
    own = (
        {"--timing": "--path-bound-timing"}.get(named.split()[0]) if "path_bound" in rule else None
    )
    also = f", or {own} for the path_bound rule's own" if own else ""
    assert one_line(err) == (
        f"ose-marl: error: {named} is read only by the {reader} rule, which --rule {rule} does "
        f"not run, so it would change nothing: drop {named.split()[0]}, or use --rule "
        f"{remedy}{also}\n"
    )
    assert not out.exists()


@pytest.mark.parametrize(
    ("rule", "words", "own"),
    [
        ("path_bound", ["--closed-after", "1"], "--path-bound-closed-after"),
        ("path_bound", ["--no-visited-guard"], "--path-bound-visited-guard"),
        ("ose+path_bound", ["--timing", "step"], "--path-bound-timing"),
    ],
)
def test_a_dead_end_setting_under_path_bound_names_path_bounds_own_flag(
    rule, words, own, tmp_path, capsys
):
    status, _, err = run(["train", "--rule", rule, *words, "--out", tmp_path / "o"], capsys)
    assert status == 2
    assert one_line(err).endswith(f", or {own} for the path_bound rule's own\n"), err
    # Under a rule without path-bound elimination, no such flag is named.
    status, _, err = run(["train", "--rule", "ose", *words, "--out", tmp_path / "o"], capsys)
    assert status == 2 and "--path-bound" not in err


def test_the_same_flags_run_under_a_rule_that_reads_them(tmp_path, capsys):
    argv = ["train", "--rule", "dead_end", "--timing", "step", "--no-visited-guard",
            "--episodes", "2", "--map", "corridor", "--no-record", "--out", tmp_path]  # fmt: skip
    status, _, err = run(argv, capsys)
    assert status == 0, err
    (written,) = tmp_path.glob("*.json")
    assert written.name == "corridor__q_lambda__deadend-k3-step-noguard__episodes=2__seed0.json"


@pytest.mark.parametrize(
    ("words", "named"),
    [
        (["--rule", "dead_end"], "--rule dead_end"),
        (["--timing", "step"], "--timing step"),
        (["--i0", "4"], "--initial-threshold 4.0"),
        (["--path-bound-slack", "1"], "--path-bound-slack 1"),
    ],
)
def test_no_elimination_beside_an_elimination_flag_is_refused(words, named, tmp_path, capsys):
    status, _, err = run(["train", "--no-elimination", *words, "--out", tmp_path / "o"], capsys)
    assert status == 2
    assert one_line(err) == (
        f"ose-marl: error: --no-elimination runs no elimination rule, so {named} would change "
        f"nothing: drop {named.split()[0]}, or drop --no-elimination\n"
    )
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("starts", ["none,1,3", "1,3", "none,2,2,5"])
def test_experiment_refuses_several_starts_of_a_rule_without_one(starts, tmp_path, capsys):
    argv = ["experiment", "--rule", "dead_end", "--elimination-starts", starts, "--out", tmp_path]
    status, _, err = run(argv, capsys)
    shown = ",".join(dict.fromkeys(s for s in starts.split(",") if s != "none"))
    assert status == 2
    assert one_line(err) == (
        f"ose-marl: error: --rule dead_end has no elimination start (it eliminates from episode "
        f"1), so --elimination-starts {shown} would run one variant several times: give "
        "--elimination-starts none,1 (the baseline and the rule)\n"
    )


@pytest.mark.parametrize("rule", ["dead_end", "path_bound", "dead_end+path_bound"])
def test_experiment_without_starts_runs_the_baseline_and_a_rule_without_a_start(
    rule, tmp_path, capsys
):
    out = tmp_path / "e"
    argv = ["experiment", "--rule", rule, "--runs", "2", "--episodes", "3", "--map", "corridor",
            "--workers", "1", "--out", out]  # fmt: skip
    status, _, err = run(argv, capsys)
    assert status == 0, err
    label = {"dead_end": "DeadEnd", "path_bound": "PathBound",
             "dead_end+path_bound": "DeadEnd+PathBound"}[rule]  # fmt: skip
    import polars as pl

    configs = pl.read_parquet(out / "summary.parquet")["config"].to_list()
    assert configs == ["Q(lambda)", f"{label}-Q(lambda)", "SARSA(lambda)", f"{label}-SARSA(lambda)"]


def _stop_before_runs(monkeypatch):
    class Stop(Exception):
        pass

    def capture(checked, out):
        raise Stop

    monkeypatch.setattr("ose_marl.studies.runner.run_checked", capture)
    monkeypatch.setattr("ose_marl.studies.runner.hold", lambda *a, **k: contextlib.nullcontext())
    return Stop


@pytest.mark.parametrize(("episodes", "late"), [(1, "3,5,7,9,11"), (4, "5,7,9,11"), (10, "11")])
def test_table1_refuses_the_variants_that_never_eliminate(episodes, late, tmp_path, capsys):
    argv = ["table1", "--episodes", str(episodes), "--runs", "2", "--out", tmp_path / "t"]
    status, _, err = run(argv, capsys)
    verb = "is" if "," not in late else "are"
    assert status == 2
    assert one_line(err) == (
        f"ose-marl: error: table1's elimination starts p = {late} {verb} after the last episode "
        f"(--episodes {episodes}): the run would never eliminate, yet be labelled "
        f"p={late.split(',')[0]}; use --episodes 11 or more (the paper's: 100)\n"
    )
    assert not (tmp_path / "t").exists()


def test_table1_of_eleven_episodes_and_an_ablation_start_at_the_last_are_run(
    tmp_path, capsys, monkeypatch
):
    stop = _stop_before_runs(monkeypatch)
    with pytest.raises(stop):
        run(["table1", "--episodes", "11", "--runs", "2", "--out", tmp_path / "t"], capsys)
    ablation = ["ablation", "--runs", "2", "--readings", "spec", "--initial-thresholds", "8",
                "--threshold-warmups", "0", "--algorithms", "q_lambda"]  # fmt: skip
    with pytest.raises(stop):
        run([*ablation, "--start", "5", "--episodes", "5", "--out", tmp_path / "a"], capsys)
    capsys.readouterr()  # what the two runs printed before they were stopped
    status, _, err = run([*ablation, "--start", "6", "--episodes", "5", "--out", tmp_path / "b"],
                         capsys)  # fmt: skip
    assert status == 2
    assert one_line(err) == (
        "ose-marl: error: --start 6 is after the last episode (--episodes 5): the run would "
        "never eliminate, yet be labelled p=6; use --start 5 or less, or more --episodes\n"
    )


@pytest.mark.parametrize("command", ["table1", "ablation"])
def test_a_study_of_oses_start_refuses_a_rule_without_it(command, tmp_path, capsys):
    status, _, err = run([command, "--rule", "path_bound", "--out", tmp_path / "x"], capsys)
    assert status == 2 and "--rule path_bound" in one_line(err)
    assert "--rule ose+path_bound" in err and not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("readings", "message"),
    [
        (["spec", "spec"], "--reading spec is given twice: give each reading once"),
        (["visited", "ablation-best", "visited"],
         "--reading visited is given twice: give each reading once"),
        (["spec", "initial_threshold=32"],
         "the readings spec and initial_threshold=32 give the same elimination settings: give "
         "each one once"),
    ],
)  # fmt: skip
def test_scaling_refuses_a_reading_given_twice(readings, message, tmp_path, capsys):
    words = [word for reading in readings for word in ("--reading", reading)]
    status, _, err = run(["scaling", *words, "--out", tmp_path / "s"], capsys)
    assert status == 2 and one_line(err) == f"ose-marl: error: {message}\n"
    assert not (tmp_path / "s").exists()


def test_the_fewest_resamples_leave_one_beyond_each_bound():
    # R (1 - c) / 2 >= 1: 0.9 -> 20, 0.95 -> 40, 0.99 -> 200, 0.5 -> 4, and never below 2.
    assert [minimum_resamples(c) for c in (0.9, 0.95, 0.99, 0.5, 0.01)] == [20, 40, 200, 4, 3]
    assert Statistics(resamples=20).resamples == 20
    with pytest.raises(ValueError, match=r"^statistics\.resamples=19 is out of range: must be at "
                       r"least 20 at confidence 0\.9"):  # fmt: skip
        Statistics(resamples=19)
    with pytest.raises(ValueError, match="at least 40 at confidence 0.95"):
        Statistics(confidence=0.95, resamples=39)


@pytest.mark.parametrize("command", ["experiment", "table1", "ablation"])
@pytest.mark.parametrize(
    ("words", "least"),
    [(["--resamples", "1"], 20), (["--resamples", "39", "--confidence", "0.95"], 40)],
)
def test_too_few_resamples_are_refused_with_the_minimum(command, words, least, tmp_path, capsys):
    status, _, err = run([command, *words, "--out", tmp_path / "o"], capsys)
    confidence = words[-1] if "--confidence" in words else "0.9"
    assert status == 2
    assert one_line(err) == (
        f"ose-marl: error: --resamples {words[1]} is too few for intervals at --confidence "
        f"{confidence}: use --resamples {least} or more, so that every interval has a resample "
        "beyond each bound (1 gives a zero-width interval)\n"
    )
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("command", "words", "study"),
    [
        ("deadends", ["--ladder", "corridor"], "deadends"),
        ("ablation", ["--episodes", "5", "--map", "corridor"], "the ablation"),
    ],
)
@pytest.mark.parametrize("runs", [2, 7])
def test_a_seed_whose_held_out_runs_do_not_fit_is_named_by_its_flag(
    command, words, study, runs, tmp_path, capsys, monkeypatch
):
    largest = MAX_SEED - runs
    argv = [command, *words, "--runs", str(runs), "--out", tmp_path / "o"]
    for seed in (2**62, largest + 1):
        status, _, err = run([*argv, "--seed", str(seed)], capsys)
        assert status == 2
        assert one_line(err) == (
            f"ose-marl: error: --seed {seed} is too large for {study} with --runs {runs}: its "
            f"confirmation runs use the seeds --seed + {runs} .. --seed + {2 * runs - 1}, and a "
            f"configuration's seed may be at most {MAX_SEED} (2**62); use --seed {largest} or "
            "less\n"
        )
        assert not (tmp_path / "o").exists()
    stop = _stop_before_runs(monkeypatch)
    with pytest.raises(stop):  # the largest is run
        run([*argv, "--seed", str(largest)], capsys)


def test_the_library_names_the_seed_of_a_study_too(tmp_path):
    from ose_marl.studies.deadends import run_deadends

    with pytest.raises(ValueError, match=r"^seed 4611686018427387903 is too large for deadends "
                       r"with runs=2: .* use seed 4611686018427387902 or less$"):  # fmt: skip
        run_deadends(["corridor"], 2, out=tmp_path / "d", base=TrainConfig(seed=MAX_SEED - 1))
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize(
    ("base", "grid", "point", "named", "reader"),
    [
        ("", 'elimination.timing = ["episode", "step"]', "2 (elimination.timing=step)",
         "elimination.timing='step'", "dead_end"),
        ('elimination.rule = "dead_end"\n', "elimination.start = [1, 2]",
         "1 (elimination.start=1)", "elimination.start=1", "ose"),
    ],
)  # fmt: skip
def test_a_sweep_point_no_rule_reads_is_refused_naming_it(
    base, grid, point, named, reader, tmp_path, capsys
):
    path = tmp_path / "g.toml"
    path.write_text(f'runs = 2\n[base]\nepisodes = 3\nmap = "corridor"\n{base}[grid]\n{grid}\n')
    status, _, err = run(["sweep", path, "--out", tmp_path / "s"], capsys)
    assert status == 2
    assert one_line(err).startswith(
        f"ose-marl: error: sweep file {path}: grid point {point}: {named} is read only by the "
        f"{reader} rule"
    )
    assert not (tmp_path / "s").exists()
