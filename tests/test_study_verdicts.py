"""What a study may judge: a world's kind from what made it, not its name, and the same cells
once (ose_marl/studies/worlds.py); the rule that ran named in the report; no verdict below the
runs a study's rule was written for. Regression tests, each with its variants."""

from __future__ import annotations

import polars as pl
import pytest

from ose_marl.cli import main
from ose_marl.envs.maps import GridMap, load_map, parse_map
from ose_marl.studies import deadends_protocol, scaling
from ose_marl.studies.deadends import CONFIGURATIONS, run_deadends
from ose_marl.studies.scaling import run_scaling
from ose_marl.studies.worlds import distinct_worlds, world_origin

TWO = {name: CONFIGURATIONS[name] for name in ("baseline", "dead_end-k3")}
OPEN = "open-4x4-r1-s0"
MAZE = "maze-7x7-r1-s0-openings0"


def tiny_deadends(ladder, out, runs=2, **options):
    return run_deadends(ladder, runs, out=out, episodes=6, configurations=TWO, workers=1,
                        progress=False, **options)  # fmt: skip


def saved(path, name: str):
    """``name``'s map written to the file ``path``; its path as a string."""
    path.write_text(load_map(name).to_text())
    return str(path)


# -- a world's kind from what made it ---------------------------------------------------------


def test_the_origin_of_a_world_is_read_from_its_cells_not_its_name(tmp_path):
    maze = world_origin(load_map(MAZE))
    assert (maze.source, maze.kind, maze.parameters["openings"]) == ("generated", "maze", 0.0)
    default = world_origin(load_map("maze-9x9-r1-s0"))  # the default openings, from the parser
    assert default.parameters == {"openings": 0.1, "kind": "maze", "height": 9, "width": 9,
                                  "n_robots": 1, "seed": 0}  # fmt: skip
    assert world_origin(load_map("rooms-21x21-r1-s0")).description == "rooms"
    assert world_origin(load_map("paper")).description == "paper map"
    assert world_origin(load_map("corridor")).description == "built-in map corridor"
    # A file is judged by its cells: named like a generated maze or a built-in map, or not.
    assert world_origin(load_map(saved(tmp_path / "maze.txt", OPEN))).known is False
    fake = world_origin(load_map(saved(tmp_path / "maze-7x7-r1-s0.txt", OPEN)))
    assert fake.description == "file map, kind unknown"
    assert world_origin(load_map(saved(tmp_path / "paper.txt", "corridor"))).known is False
    real = world_origin(load_map(saved(tmp_path / f"{MAZE}.txt", MAZE)))
    assert real.description == "maze, openings 0"  # the generator's own cells: that maze
    made = GridMap(name="custom", obstacle=load_map(OPEN).obstacle, goal=load_map(OPEN).goal,
                   starts=load_map(OPEN).starts)  # fmt: skip
    assert world_origin(made).source == "file"
    assert world_origin(parse_map(load_map(OPEN).to_text(), name=OPEN)).kind == "open"


def test_the_same_cells_are_one_world_and_two_maps_under_one_name_are_refused(tmp_path):
    copy = load_map(saved(tmp_path / "room.txt", OPEN))
    kept, notes = distinct_worlds([copy, load_map(OPEN), load_map("paper")])
    assert [world.name for world in kept] == [OPEN, "paper"]  # the known origin is kept
    assert notes == [f"the ladder's map room has the same cells as {OPEN} (digest "
                     f"{load_map(OPEN).digest[:12]}): one world, run once as {OPEN}"]  # fmt: skip
    kept, notes = distinct_worlds([load_map("paper")] * 3)
    assert len(kept) == 1 and notes == ["the ladder names the map paper 3 times: it is run once"]
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    twins = [load_map(saved(tmp_path / folder / "m.txt", name))
             for folder, name in (("a", OPEN), ("b", MAZE))]  # fmt: skip
    with pytest.raises(ValueError, match="two different maps 'm'"):
        distinct_worlds(twins)


def test_deadends_keeps_a_file_map_out_of_the_families_and_the_bar(tmp_path, monkeypatch):
    """Regression: an open room saved as maze.txt was reported as "maze, openings 0.1, 1
    robot" and entered the bar for recommending rule = dead_end."""
    monkeypatch.setattr(deadends_protocol, "MIN_RUNS", 2, raising=False)
    room = saved(tmp_path / "maze.txt", OPEN)
    result = tiny_deadends([room, "paper"], tmp_path / "study")
    rows = result.table.filter(pl.col("map") == "maze")
    assert "openings 0.1" not in result.markdown
    assert rows["kind"].null_count() == rows["openings"].null_count() == rows.height
    assert set(rows["origin"]) == {"file"}
    assert "- maze (file map, kind unknown; of no family: kept out of the bar): " in (
        result.markdown
    )
    assert "no generated one-robot maze was run" in result.markdown
    paper = result.table.filter(pl.col("map") == "paper")
    assert set(paper["origin"]) == {"built-in"} and set(paper["kind"]) == {"paper"}


def test_deadends_judges_a_generated_maze_as_a_maze_whatever_the_files_name(tmp_path, monkeypatch):
    monkeypatch.setattr(deadends_protocol, "MIN_RUNS", 2, raising=False)
    maze = load_map(MAZE)
    named = parse_map(maze.to_text(), name=MAZE)  # the generator's cells, read from text
    result = tiny_deadends([named], tmp_path / "study")
    assert set(result.table["origin"]) == {"generated"}
    assert result.table["openings"].unique().to_list() == [0.0]
    assert f"- {MAZE} (maze, openings 0, 1 robot): " in result.markdown


@pytest.mark.slow
def test_deadends_runs_the_same_cells_once_with_a_note(tmp_path, capsys):
    """Regression: the same map under two names ran twice."""
    copy = saved(tmp_path / "room.txt", OPEN)
    result = tiny_deadends([OPEN, copy], tmp_path / "study")
    assert result.table["map"].unique().to_list() == [OPEN]
    assert any("room has the same cells as open-4x4-r1-s0" in note for note in result.notes)
    assert "The ladder's map room has the same cells as open-4x4-r1-s0" in result.markdown
    # The command prints it as a note; the same name twice is a note too, not a mistake.
    out = tmp_path / "command"
    argv = ["deadends", "--ladder", f"{OPEN},{copy},{OPEN}", "--runs", "1", "--out", str(out),
            "--workers", "1"]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "ose-marl: note: the ladder's map room has the same cells as open-4x4-r1-s0" in err


def test_two_maps_under_one_name_are_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    first, second = saved(tmp_path / "a" / "m.txt", OPEN), saved(tmp_path / "b" / "m.txt", MAZE)
    for command in ("deadends", "scaling", "rules"):
        out = tmp_path / command
        assert main([command, "--ladder", f"{first},{second}", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("ose-marl: error: the ladder names two different maps 'm'")
        assert err.count("\n") == 1 and not out.exists()


@pytest.mark.slow
def test_scaling_runs_the_same_cells_once_and_names_kinds_from_what_made_them(tmp_path):
    copy = saved(tmp_path / "maze.txt", "corridor")
    result = run_scaling(["corridor", copy, OPEN, "corridor"], 2, out=tmp_path / "study",
                         readings={"spec": {}}, workers=1, progress=False)  # fmt: skip
    assert result.table["map"].unique(maintain_order=True).to_list() == ["corridor", OPEN]
    assert any("maze has the same cells as corridor" in note for note in result.notes)
    assert "corridor (built-in map corridor, 17 free cells, 2 robots)" in result.markdown
    assert f"{OPEN} (open, 16 free cells, 1 robot)" in result.markdown
    other = saved(tmp_path / "maze-5x5-r1-s0.txt", OPEN)  # a generated name, other cells
    result = run_scaling([other], 2, out=tmp_path / "file", readings={"spec": {}}, workers=1,
                         progress=False)  # fmt: skip
    assert "maze-5x5-r1-s0 (file map, kind unknown, 16 free cells" in result.markdown


# -- the rule that ran is named ---------------------------------------------------------------


@pytest.mark.slow
def test_scaling_names_the_rule_that_ran(tmp_path):
    """Regression: a reading rule=dead_end was reported as "OSE (rule=dead_end)" while its
    rows were DeadEnd-Q(lambda)."""
    readings = {"rule=dead_end": {"rule": "dead_end"}, "both": {"rule": "ose+dead_end"},
                "spec": {}}  # fmt: skip
    result = run_scaling(["corridor"], 2, out=tmp_path, readings=readings, workers=1,
                         progress=False)  # fmt: skip
    text = result.markdown
    assert "OSE (rule=dead_end)" not in text and "OSE (both)" not in text
    assert text.count("- DeadEnd (rule=dead_end): ") == 2  # one line per algorithm
    assert text.count("- OSE+DeadEnd (both): ") == 2 and text.count("- OSE (spec): ") == 2
    assert "rule=dead_end (DeadEnd): rule=dead_end" in text
    assert text.startswith("# Scaling study: DeadEnd and OSE+DeadEnd and OSE as the world grows")
    labels = result.table.filter(pl.col("reading") == "rule=dead_end")["config"].to_list()
    assert labels == ["DeadEnd-Q(lambda)", "DeadEnd-SARSA(lambda)"]


# -- no verdict below the runs a rule was written for -----------------------------------------


@pytest.mark.slow
def test_deadends_gives_no_verdict_below_its_minimum_runs(tmp_path):
    """Regression: deadends --runs 2 printed "helps" and "the rule recommends rule =
    dead_end" from bootstraps over two runs."""
    result = tiny_deadends([MAZE, OPEN], tmp_path / "study")
    assert result.table["verdict"].null_count() == result.table.height
    stored = pl.read_parquet(tmp_path / "study" / "deadends.parquet")
    assert stored["verdict"].null_count() == stored.height
    text = result.markdown
    assert "Too few runs for a verdict (2 < 10): the rule was written for 10 runs per phase" in (
        text
    )
    verdicts = text.partition("## Verdicts by the rule")[2]
    assert "helps" not in verdicts and "hurts" not in verdicts
    assert "recommends" not in text
    assert "too few runs for a verdict (2 < 10): no recommendation" in text
    figures = result.table.filter(pl.col("configuration") == "dead_end-k3")
    assert figures["relative_50_low"].null_count() == 0  # the figures, with their intervals
    assert deadends_protocol.MIN_RUNS == 10  # as the module's docstring states


@pytest.mark.slow
def test_deadends_gives_its_verdict_at_the_minimum_runs(tmp_path, monkeypatch):
    monkeypatch.setattr(deadends_protocol, "MIN_RUNS", 2, raising=False)
    result = tiny_deadends([MAZE, OPEN], tmp_path / "study")
    judged = result.table.filter(pl.col("verdict").is_not_null())
    # Every non-baseline confirmation row: 2 worlds x 2 algorithms x dead_end-k3.
    assert judged.height == 4 and set(judged["phase"]) == {"confirmation"}
    assert "too few runs" not in result.markdown
    assert f"- {MAZE} (maze, openings 0, 1 robot): " in result.markdown


@pytest.mark.slow
def test_scaling_gives_no_verdict_below_its_minimum_runs(tmp_path, monkeypatch, capsys):
    """Regression: scaling --runs 2 said where OSE wasted fewer or more steps."""
    out = tmp_path / "study"
    argv = ["scaling", "--ladder", "corridor", "--runs", "2", "--reading", "spec", "--out",
            str(out), "--workers", "1"]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert printed.count("- OSE (spec): too few runs for a verdict (2 < 10).") == 2
    assert "no evidence either way" not in printed and "fewer wasted steps on" not in printed
    assert "+0.0 [+0.0, +0.0]" in printed  # the figures, with their intervals
    assert scaling.MIN_RUNS == 10  # as the module's docstring states
    monkeypatch.setattr(scaling, "MIN_RUNS", 2, raising=False)
    result = run_scaling(["corridor"], 2, out=tmp_path / "judged", readings={"spec": {}},
                         workers=1, progress=False)  # fmt: skip
    assert result.markdown.count("- OSE (spec): no evidence either way on corridor.") == 2
    assert "too few runs" not in result.markdown


# -- a failed configuration's convergence is not meaningful -----------------------------------


def summary_rows(*rows: dict) -> pl.DataFrame:
    """A summary frame (SUMMARY_SCHEMA) of ``rows``: each a config, algorithm, start, runs,
    successes and the convergence figures; Wilson intervals of Sp as the summary has them."""
    from ose_marl.evaluation.intervals import wilson_interval
    from ose_marl.tables import SUMMARY_SCHEMA

    filled = []
    for row in rows:
        low, high = wilson_interval(row["successful_runs"], row["runs"])
        filled.append(
            {name: None for name in SUMMARY_SCHEMA}
            | {"success_rate": row["successful_runs"] / row["runs"], "success_low": low,
               "success_high": high, "convergence_value": 400.0, "eliminated_per_robot": 1.0,
               "final_steps": 400.0, "excess_steps": 10.0, "excess_steps_low": 9.0,
               "excess_steps_high": 11.0}
            | row
        )  # fmt: skip
    return pl.DataFrame(filled, schema=SUMMARY_SCHEMA, orient="row")


def config_row(config, successful, runs=3, *, start=5, episode=35, acceleration=2.26,
               pi=-650.0, algorithm="q_lambda", delta=(-9.7, -17.7, -1.8)):  # fmt: skip
    return {"config": config, "algorithm": algorithm, "elimination_start": start, "runs": runs,
            "successful_runs": successful, "convergence_episode": episode,
            "acceleration": acceleration, "performance_index": pi,
            "sr_per_pi_x100": None if pi <= 0 else successful / pi * 100,
            "delta_excess": None if delta is None else delta[0],
            "delta_excess_low": None if delta is None else delta[1],
            "delta_excess_high": None if delta is None else delta[2]}  # fmt: skip


BASELINE = config_row("Q(lambda)", 3, start=None, episode=79, acceleration=1.0, pi=25181.3,
                      delta=None)  # fmt: skip


def table_line(text: str, config: str) -> str:
    return next(line for line in text.splitlines() if line.startswith(config + "  "))


def test_a_configuration_that_failed_every_run_shows_no_speed_up():
    """Regression: experiment --rule ose+dead_end --runs 3 --map maze-21x21-r2-s0 printed Sp
    0%, 3/3 walled off, acceleration 2.26 and a negative PI, with no flag."""
    from ose_marl.evaluation import reports

    summary = summary_rows(BASELINE, config_row("OSE+DeadEnd-Q(lambda) p=5", 0))
    text = reports.summary_table(summary, episodes=100)
    line = table_line(text, "OSE+DeadEnd-Q(lambda) p=5")
    assert "2.26" not in line and "-650" not in line and " 35 " not in line
    assert line.count("—*") == 4  # convergence episode, acceleration, PI, Sr/PI
    assert reports.FAILED_NOTE in text.splitlines()
    assert "-9.70 [-17.70, -1.80]" in line  # the Δ excess column, with its interval
    assert "Δ excess" in text.splitlines()[0]
    assert "—*" not in table_line(text, "Q(lambda)")  # the baseline is shown as it is


def test_a_configuration_below_its_baselines_success_interval_is_failed_too():
    from ose_marl.evaluation.reports import failed_configurations, summary_table

    base = config_row("Q(lambda)", 400, 400, start=None, episode=60, acceleration=1.0,
                      pi=2852.0, delta=None)  # fmt: skip
    losing = config_row("OSE-Q(lambda) p=1", 300, 400, start=1, pi=900.0)
    close = config_row("OSE-Q(lambda) p=5", 397, 400, pi=2800.0)  # intervals overlap
    summary = summary_rows(base, losing, close)
    assert failed_configurations(summary) == {"OSE-Q(lambda) p=1": "Sp below its baseline's"}
    text = summary_table(summary, episodes=100)
    assert table_line(text, "OSE-Q(lambda) p=1").count("—*") == 4
    assert "—" not in table_line(text, "OSE-Q(lambda) p=5")
    assert "2.26" in table_line(text, "OSE-Q(lambda) p=5")


def test_an_acceleration_against_a_failed_baseline_is_not_meaningful():
    from ose_marl.evaluation.reports import FAILED_BASELINE_NOTE, summary_table

    base = config_row("Q(lambda)", 0, start=None, episode=20, acceleration=1.0, delta=None)
    summary = summary_rows(base, config_row("OSE-Q(lambda) p=5", 3, pi=300.0))
    text = summary_table(summary, episodes=100)
    line = table_line(text, "OSE-Q(lambda) p=5")
    assert "—**" in line and "2.26" not in line and " 35 " in line  # its own convergence stays
    assert FAILED_BASELINE_NOTE in text.splitlines()


def test_the_baselines_are_read_from_the_episodes_table_where_there_is_one():
    from ose_marl.evaluation.reports import configuration_baselines, failed_configurations

    # Two baselines of one algorithm (a sweep's groups): by algorithm there is none to compare.
    other = config_row("Q(lambda) [gamma=0.5]", 0, start=None, acceleration=1.0, delta=None)
    base = config_row("Q(lambda)", 400, 400, start=None, acceleration=1.0, pi=2852.0)
    losing = config_row("OSE-Q(lambda) p=1", 300, 400, start=1, pi=900.0)
    summary = summary_rows(base, other, losing)
    assert configuration_baselines(summary) == {}
    assert failed_configurations(summary) == {"Q(lambda) [gamma=0.5]": "no successful run"}
    episodes = pl.DataFrame({"config": ["OSE-Q(lambda) p=1", "Q(lambda)", "Q(lambda) [gamma=0.5]"],
                             "baseline": ["Q(lambda)", "Q(lambda)", "Q(lambda) [gamma=0.5]"]})  # fmt: skip
    baselines = configuration_baselines(summary, episodes)
    assert baselines["OSE-Q(lambda) p=1"] == "Q(lambda)"
    assert failed_configurations(summary, baselines)["OSE-Q(lambda) p=1"] == (
        "Sp below its baseline's"
    )


def test_table1_marks_a_failed_configuration_too():
    from ose_marl.evaluation.reports import table1_markdown

    summary = summary_rows(BASELINE, config_row("OSE-Q(lambda) p=5", 0))
    markdown = table1_markdown(summary, rel_tol=0.05, abs_tol=1.0, runs=3, episodes=100)
    row = next(line for line in markdown.splitlines() if line.startswith("| OSE-Q(lambda) p=5"))
    assert "2.26" not in row and row.count("—\\*") == 4
    assert "—\\*: not meaningful: the configuration failed" in markdown
    assert "—\\*" not in next(line for line in markdown.splitlines()
                              if line.startswith("| Q(lambda) |"))  # fmt: skip


def test_the_experiment_command_prints_the_delta_excess_and_the_note(tmp_path, capsys):
    out = tmp_path / "experiment"
    argv = ["experiment", "--map", "corridor", "--runs", "2", "--episodes", "5",
            "--algorithms", "q_lambda", "--elimination-starts", "none,1", "--out", str(out),
            "--workers", "1"]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    header = next(line for line in printed.splitlines() if line.startswith("config "))
    assert "excess" in header and "Δ excess" in header
    line = table_line(printed, "OSE-Q(lambda) p=1")
    assert "[" in line  # the paired difference with its interval


@pytest.mark.slow
def test_the_ablation_gives_no_verdict_below_its_minimum_runs(tmp_path, monkeypatch):
    from ose_marl.config import TrainConfig
    from ose_marl.studies import ablation
    from ose_marl.studies.ablation import run_ablation, settings

    options = {"runs": 2, "grid": settings(["spec"], [8.0], [0.0]), "algorithms": ["q_lambda"],
               "workers": 1, "progress": False}  # fmt: skip
    base = TrainConfig(episodes=3, map="corridor")
    result = run_ablation(base, out=tmp_path / "few", **options)
    assert result.confirmed == {"q_lambda": None}
    text = result.markdown
    assert "confirmed**" not in text and "may become the default" not in text
    assert "Verdict: too few runs for a verdict (2 < 100): the rule was written for 100" in text
    assert ablation.MIN_RUNS == 100  # as the module's docstring states
    monkeypatch.setattr(ablation, "MIN_RUNS", 2)
    result = run_ablation(base, out=tmp_path / "enough", **options)
    assert result.confirmed["q_lambda"] in (True, False)
    assert "too few runs" not in result.markdown
    assert "Verdict: " in result.markdown
