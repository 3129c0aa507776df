"""The rules study (ose_marl/studies/rules.py): the reachable share computed by hand, the
pre-registered selection and confirmation on hand-made tables, and a small study end to end
(its files, its columns, resume to the same bytes, the command)."""

from __future__ import annotations

import polars as pl
import pytest

from ose_marl.cli import main
from ose_marl.studies import rules
from ose_marl.studies.rules import CONFIGURATIONS, default_rule, recommend, run_rules
from ose_marl.studies.rules_report import RULES_SCHEMA, Decision, identical_prefix, reachable_share

# -- the identical prefix and the reachable share ---------------------------------------------


def episodes(steps, eliminated=None, *, seeds=(0,), robots=1, shortest=2):
    """A long table: ``steps[s][e][r]`` for seed s, episode e + 1, robot r (a flat list per
    episode when there is one robot)."""
    rows = []
    for s, seed in enumerate(seeds):
        for e, row in enumerate(steps[s]):
            row = row if isinstance(row, list) else [row]
            for r in range(robots):
                rows.append({
                    "seed": seed, "episode": e + 1, "robot": f"robot_{r}", "steps": row[r],
                    "reached_goal": True, "bumps": 0, "return": 1.0, "shortest_path": shortest,
                    "eliminated": 0 if eliminated is None else eliminated[s][e],
                })  # fmt: skip
    return pl.DataFrame(rows)


def test_the_identical_prefix_ends_at_the_first_difference_or_after_the_first_elimination():
    base = episodes([[9, 8, 7, 6, 5]])
    # Never eliminates, never differs: every episode is shared.
    assert identical_prefix(episodes([[9, 8, 7, 6, 5]]), base) == {0: 5}
    # Differs in episode 3 before eliminating anything: episodes 1 and 2.
    assert identical_prefix(episodes([[9, 8, 1, 6, 5]]), base) == {0: 2}
    # Eliminates after episode 2 (E grows then): the same steps after it are not counted, as
    # its actions may differ from then on.
    assert identical_prefix(episodes([[9, 8, 7, 6, 5]], [[0, 3, 3, 3, 3]]), base) == {0: 2}


def test_one_robot_that_differs_ends_the_shared_episodes_of_the_run():
    base = episodes([[[5, 5], [5, 5], [5, 5]]], robots=2)
    other = episodes([[[5, 5], [5, 4], [5, 5]]], robots=2)  # robot_1 differs in episode 2
    assert identical_prefix(other, base) == {0: 1}
    # A difference in another column than steps counts too (a bump).
    bumped = other.with_columns(
        steps=pl.lit(5, pl.Int64),
        bumps=pl.when((pl.col("episode") == 3) & (pl.col("robot") == "robot_0"))
        .then(1)
        .otherwise(0),
    )
    assert identical_prefix(bumped, base) == {0: 2}


def test_the_reachable_share_is_the_baselines_excess_outside_the_shared_episodes():
    # Seed 0: baseline excess 6, 4, 2 (steps 8, 6, 4 over 2); shared episodes 1.
    # Seed 1: baseline excess 2, 2, 2; shared episodes 3 (never eliminates).
    base = episodes([[8, 6, 4], [4, 4, 4]], seeds=(0, 1))
    rule = episodes([[8, 3, 3], [4, 4, 4]], [[1, 1, 1], [0, 0, 0]], seeds=(0, 1))
    share, low, high = reachable_share(rule, base, window=3)
    assert share == pytest.approx(1 - (6 + 6) / (12 + 6))  # 1/3
    assert low <= share <= high
    # The window cuts the baseline's excess: over 1..2, 1 - (6 + 4) / (10 + 4).
    assert reachable_share(rule, base, window=2)[0] == pytest.approx(1 - 10 / 14)
    # A baseline that wastes nothing leaves nothing to reach.
    perfect = episodes([[2, 2, 2], [2, 2, 2]], seeds=(0, 1))
    assert reachable_share(perfect, perfect, window=3) == (None, None, None)


# -- the pre-registered rule on hand-made tables ----------------------------------------------


def row(world, phase, algorithm, configuration, high=None, *, mean=None, walled=0, success=1.0,
        verdict=None, runs=10, origin="generated", kind="maze", robots=1):  # fmt: skip
    return {
        "map": world, "origin": origin, "kind": kind, "openings": 0.1 if kind == "maze" else None,
        "robots": robots, "phase": phase, "algorithm": algorithm, "configuration": configuration,
        "runs": runs, "relative_50": (high - 0.05) if mean is None and high is not None else mean,
        "relative_50_high": high, "walled_runs": walled, "walled_high": 0.21,
        "success_rate": success, "success_low": 0.7, "verdict": verdict,
    }  # fmt: skip


def study_table(figures, *, runs=10, worlds=("maze-a", "maze-b"), **where):
    """Rows for both phases and algorithms: ``figures[name] = (selection high, confirmation
    verdict)`` on every world (a dict per world to tell them apart)."""
    rows = []
    for world in worlds:
        for algorithm in ("q_lambda", "sarsa_lambda"):
            rows.append(row(world, "selection", algorithm, "baseline", runs=runs, **where))
            rows.append(row(world, "confirmation", algorithm, "baseline", runs=runs, **where))
            for name, figure in figures.items():
                figure = figure[world] if isinstance(figure, dict) else figure
                high, verdict, *rest = figure
                extra = rest[0] if rest else {}
                rows.append(row(world, "selection", algorithm, name, high, runs=runs, **where,
                                **extra))  # fmt: skip
                rows.append(row(world, "confirmation", algorithm, name, -0.1, verdict=verdict,
                                runs=runs, **where))  # fmt: skip
    return pl.DataFrame(rows)


def test_the_selection_takes_the_lowest_mean_that_qualifies_on_every_world_of_the_family():
    table = study_table({
        "ose": (0.02, "no effect shown"),  # its upper bound is above 0: not selectable
        "dead_end": (-0.10, "helps"),  # mean -0.15
        "path_bound": (-0.20, "helps"),  # mean -0.25: the lowest
    })  # fmt: skip
    decisions = recommend(table)
    assert [(d.family, d.algorithm) for d in decisions] == [
        ("maze, openings 0.1, 1 robot", "q_lambda"), ("maze, openings 0.1, 1 robot", "sarsa_lambda")
    ]  # fmt: skip
    assert all(d.selected == "path_bound" and d.recommended for d in decisions)
    assert decisions[0].worlds == ("maze-a", "maze-b")


def test_a_configuration_must_qualify_on_every_world_and_be_safe():
    table = study_table({
        # Below 0 on maze-a only: not selectable for the family.
        "path_bound": {"maze-a": (-0.30, "helps"), "maze-b": (0.01, "no effect shown")},
        # Below 0 on both, but walls off 3 of 10 runs on maze-b (> the baseline's 21%).
        "dead_end": {"maze-a": (-0.20, "helps"), "maze-b": (-0.20, "helps", {"walled": 3})},
        # Below 0, safe, but Sp below the baseline's lower bound (0.7) on maze-a.
        "ose": {"maze-a": (-0.10, "helps", {"success": 0.5}), "maze-b": (-0.10, "helps")},
    })  # fmt: skip
    assert {d.selected for d in recommend(table)} == {None}


def test_a_selection_not_confirmed_on_every_world_is_not_recommended():
    table = study_table({"path_bound": {"maze-a": (-0.2, "helps"),
                                        "maze-b": (-0.2, "no effect shown")}})  # fmt: skip
    decisions = recommend(table)
    assert {(d.selected, d.recommended) for d in decisions} == {("path_bound", False)}


def test_ties_go_to_the_earlier_configuration():
    table = study_table({"dead_end": (-0.2, "helps"), "path_bound": (-0.2, "helps")})
    assert {d.selected for d in recommend(table)} == {"dead_end"}


def test_nothing_is_judged_below_the_minimum_runs_nor_for_a_file_map():
    assert recommend(study_table({"path_bound": (-0.2, "helps")}, runs=9)) == []
    files = study_table({"path_bound": (-0.2, "helps")}, origin="file", kind=None)
    assert recommend(files) == []


def test_the_default_changes_only_for_a_rule_other_than_ose_recommended_for_both_algorithms():
    def paper(selected, recommended=(True, True)):
        return [Decision("paper map, 3 robots", algorithm, name, ok, ("paper",))
                for algorithm, name, ok in zip(("q_lambda", "sarsa_lambda"), selected,
                                               recommended, strict=True)]  # fmt: skip

    assert default_rule(paper(("path_bound", "path_bound"))) == "path_bound"
    assert default_rule(paper(("ose", "ose"))) is None
    assert default_rule(paper(("path_bound", "dead_end"))) is None
    assert default_rule(paper(("path_bound", "path_bound"), (True, False))) is None
    maze = [Decision("maze, openings 0.1, 1 robot", a, "path_bound", True, ("m",))
            for a in ("q_lambda", "sarsa_lambda")]  # fmt: skip
    assert default_rule(maze) is None


# -- a small study end to end ------------------------------------------------------------------

THREE = {name: CONFIGURATIONS[name] for name in ("baseline", "dead_end", "path_bound")}


def test_a_small_study_writes_its_table_and_resumes_to_the_same_bytes(tmp_path):
    out = tmp_path / "rules"
    options = dict(out=out, episodes=8, configurations=THREE, workers=1, progress=False)
    result = run_rules(["maze-7x7-r1-s0", "paper"], 2, **options)
    table = result.table
    assert table.columns == list(RULES_SCHEMA)
    # 2 worlds x 2 phases x 2 algorithms x 3 configurations.
    assert table.height == 24
    assert sorted(p.name for p in out.iterdir() if p.name.startswith("rules")) == [
        "rules.md", "rules.parquet", "rules.png"
    ]  # fmt: skip
    baselines = table.filter(pl.col("configuration") == "baseline")
    assert baselines["reachable_50"].null_count() == baselines.height
    rules_rows = table.filter(pl.col("configuration") != "baseline")
    shares = rules_rows["reachable_50"].drop_nulls()
    assert shares.len() > 0 and ((shares >= 0) & (shares <= 1)).all()
    assert ((rules_rows["identical_episodes"] >= 0) & (rules_rows["identical_episodes"] <= 8)).all()
    # Path-bound elimination never walls a robot off (docs/semantics.md#path-bound-guarantee).
    assert table.filter(pl.col("configuration") == "path_bound")["walled_runs"].sum() == 0
    assert "too few runs for a verdict (2 < 10)" in result.markdown.lower()
    assert table["verdict"].null_count() == table.height
    before = (out / "rules.parquet").read_bytes()
    again = run_rules(["maze-7x7-r1-s0", "paper"], 2, resume=True, **options)
    assert (out / "rules.parquet").read_bytes() == before
    assert again.table.equals(table)


def test_the_command_refuses_a_folder_of_another_study_in_one_line(tmp_path, capsys):
    out = tmp_path / "x"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code = main(["rules", "--runs", "1", "--ladder", "maze-5x5-r1-s0", "--out", str(out)])
    assert code == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and str(out) in error
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


@pytest.mark.slow
def test_the_command_runs_the_study_and_names_its_files(tmp_path, capsys):
    out = tmp_path / "rules"
    code = main(["rules", "--runs", "1", "--ladder", "maze-5x5-r1-s0", "--out", str(out),
                 "--workers", "1"])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert (
        "# Rules study" in printed
        and f"wrote {out}/: rules.parquet, rules.md, rules.png" in printed
    )
    table = pl.read_parquet(out / "rules.parquet")
    assert set(table["configuration"]) == set(rules.CONFIGURATIONS)


@pytest.mark.slow
def test_the_deadends_preset_writes_what_the_deadends_command_writes(tmp_path, capsys):
    words = ["--ladder", "open-4x4-r1-s0", "--runs", "1", "--workers", "1"]
    assert main(["deadends", *words, "--out", str(tmp_path / "a")]) == 0
    assert main(["rules", "--preset", "deadends", *words, "--out", str(tmp_path / "b")]) == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir())
    assert "deadends.md" in names and "rules.md" not in names
    tables = [pl.read_parquet(tmp_path / f / "deadends.parquet").drop("wall_seconds")
              for f in ("a", "b")]  # fmt: skip
    assert tables[0].equals(tables[1])
    assert (tmp_path / "a" / "episodes.parquet").read_bytes() == (
        tmp_path / "b" / "episodes.parquet"
    ).read_bytes()
