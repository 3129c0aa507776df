"""The ose-marl command line: help, train, experiment, table1, maps, and every user mistake."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import polars as pl
import pytest
from cli_run import run

from ose_marl.config import EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.envs.maps import GENERATORS, generated_map_name, load_map, parse_generated_name
from ose_marl.evaluation.published import PAPER_TABLE1
from ose_marl.learning.training import train
from ose_marl.running.records import configs_from

TINY = ["--episodes", "3", "--map", "corridor"]
TINY_CONFIG = TrainConfig(episodes=3, map="corridor")
RUN_NAME = "corridor__q_lambda__p5__episodes=3__seed0"


def flat(text: str) -> str:
    # argparse wraps help at hyphens too ("non-\neliminated"): join such breaks back.
    return " ".join(text.split()).replace("- ", "-")


def config_helps(*, per_config: bool):
    skipped = {"algorithm", "enabled", "start"}
    for cls in (LearnerConfig, EliminationConfig, TrainConfig):
        for item in fields(cls):
            if "help" in item.metadata and (per_config or item.name not in skipped):
                yield item.metadata["help"]


# -- help and version -------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["train", "experiment", "table1"])
def test_help_lists_every_config_flag_with_its_field_doc(command, capsys):
    status, out, _ = run([command, "--help"], capsys)
    assert status == 0
    text = flat(out)
    for help_text in config_helps(per_config=command == "train"):
        assert flat(help_text) in text
    for flag in ("--alpha", "--lam", "--lambda", "--epsilon-schedule", "--mu",
                 "--initial-threshold", "--connectivity", "--max-cycles", "--rewards", "--config",
                 "--out"):  # fmt: skip
        assert flag in out
    assert ("--algorithm " in out) == (command == "train")
    assert "(default: 0.3)" in text  # alpha's default comes from TrainConfig()


@pytest.mark.parametrize(
    ("command", "flags"),
    [
        (
            "train",
            [
                "--no-elimination",
                "--elimination-start",
                "--no-record",
                "--no-record-steps",
                "--force",
            ],
        ),
        (
            "experiment",
            ["--runs", "--algorithms", "--elimination-starts", "--workers", "--engine", "--resume"],
        ),
        (
            "table1",
            ["--runs", "--rel-tol", "--abs-tol", "--workers", "--engine", "--resume", "--force"],
        ),
        ("maps", ["NAME"]),
        ("inspect", ["FILE.rrd", "--details"]),
        ("view", ["--web", "--port"]),
        (
            "ablation",
            [
                "--runs",
                "--readings",
                "--initial-thresholds",
                "--threshold-warmups",
                "--confidence",
                "--window",
            ],
        ),
    ],
)
def test_help_of_every_command(command, flags, capsys):
    status, out, _ = run([command, "--help"], capsys)
    assert status == 0
    for flag in flags:
        assert flag in out


def test_version(capsys):
    status, out, _ = run(["--version"], capsys)
    assert status == 0
    assert out.strip() == "ose-marl 0.1.0"


# -- train ------------------------------------------------------------------------------------


def test_train_writes_the_table_the_config_and_the_recording(tmp_path, capsys):
    status, out, err = run(["train", *TINY, "--out", tmp_path], capsys)
    assert status == 0, err
    table, document, recording = (
        tmp_path / f"{RUN_NAME}{suffix}" for suffix in (".parquet", ".json", ".rrd")
    )
    assert pl.read_parquet(table).equals(train(TINY_CONFIG).table)
    data = json.loads(document.read_text())
    assert TrainConfig.from_dict(data["config"]) == TINY_CONFIG
    assert data["seed"] == 0 and data["run_name"] == RUN_NAME
    assert set(data["versions"]) >= {
        "python",
        "numpy",
        "numba",
        "polars",
        "pettingzoo",
        "gymnasium",
        "rerun-sdk",
    }
    assert recording.stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        p.name for p in (table, document, recording)
    )
    # The summary: one row per robot, the paths, and how to open the recording.
    assert f"{RUN_NAME}: OSE-Q(lambda) p=5 on map corridor, 2 robots, 3 episodes, seed 0" in out
    frame = train(TINY_CONFIG).table
    for robot in ("robot_0", "robot_1"):
        rows = frame.filter(robot=robot)
        line = next(line for line in out.splitlines() if line.startswith(robot))
        assert line.split() == [
            robot, f"{rows['steps'].mean():.1f}", "yes" if rows["reached_goal"][-1] else "no",
            str(rows["eliminated"][-1]),
        ]  # fmt: skip
    assert str(table) in out and str(document) in out
    assert f"ose-marl view {recording}" in out

    status, out, _ = run(["inspect", recording], capsys)
    assert status == 0
    assert f"run {RUN_NAME}: 3 of 3 episodes finished, run completed" in out


def test_train_refuses_to_overwrite_without_force(tmp_path, capsys):
    argv = ["train", *TINY, "--out", tmp_path, "--no-record"]
    assert run(argv, capsys)[0] == 0
    before = (tmp_path / f"{RUN_NAME}.parquet").stat().st_mtime_ns
    status, out, err = run(argv, capsys)
    assert status == 2 and out == ""
    assert err.startswith(f"ose-marl: error: {tmp_path / RUN_NAME}.parquet, ")
    assert "already exist; pass --force" in err and err.count("\n") == 1
    assert (tmp_path / f"{RUN_NAME}.parquet").stat().st_mtime_ns == before
    assert run([*argv, "--force"], capsys)[0] == 0


def test_no_record_with_force_removes_the_stale_recording(tmp_path, capsys):
    assert run(["train", *TINY, "--out", tmp_path, "--no-record-steps"], capsys)[0] == 0
    assert run(["train", *TINY, "--out", tmp_path, "--no-record", "--force"], capsys)[0] == 0
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".json", ".parquet"]


def test_train_interrupted_before_its_first_episode_ended_leaves_no_files(
    tmp_path, capsys, monkeypatch
):
    # After some episodes it keeps them: tests/test_train_hardening.py, 5.
    from ose_marl.learning import hooks as recording

    def stop_in_the_first_episode(self, step, cells):
        raise KeyboardInterrupt

    monkeypatch.setattr(recording.EpisodeCounter, "on_step", stop_in_the_first_episode)
    status, out, err = run(["train", *TINY, "--out", tmp_path], capsys)
    assert (status, out) == (130, "")
    assert err == (
        "ose-marl: interrupted: training stopped before its first episode ended, nothing written\n"
    )
    assert list(tmp_path.iterdir()) == []


def test_config_file_is_loaded_and_explicit_flags_override_it(tmp_path, capsys):
    toml = tmp_path / "run.toml"
    toml.write_text('episodes = 4\nmap = "corridor"\nrewards = [-1, 5, -3]\n'
                    "[learner]\nalpha = 0.2\ntrace_decay = 0.0\n"
                    "[elimination]\nenabled = false\n")  # fmt: skip
    argv = [
        "train",
        "--config",
        toml,
        "--episodes",
        "2",
        "--lambda",
        "0.7",
        "--no-record",
        "--out",
        tmp_path,
    ]
    assert run(argv, capsys)[0] == 0
    name = (
        "corridor__q_lambda__pnone__episodes=2__rewards=-1,5,-3__alpha=0.2__trace_decay=0.7__seed0"
    )
    data = json.loads((tmp_path / f"{name}.json").read_text())
    expected = TrainConfig(
        learner=LearnerConfig(alpha=0.2, trace_decay=0.7),
        elimination=EliminationConfig(enabled=False),
        episodes=2,
        map="corridor",
        rewards=(-1, 5, -3),
    )
    assert TrainConfig.from_dict(data["config"]) == expected
    # A run's own .json is a valid --config: the same run again.
    again = tmp_path / "again"
    json_config = tmp_path / f"{name}.json"
    assert run(["train", "--config", json_config, "--no-record", "--out", again], capsys)[0] == 0
    assert pl.read_parquet(again / json_config.with_suffix(".parquet").name).equals(
        pl.read_parquet(json_config.with_suffix(".parquet"))
    )


def test_every_config_flag_reaches_the_config(tmp_path, capsys):
    argv = [
        "train", "--no-record", "--out", tmp_path, "--algorithm", "sarsa_lambda", "--alpha", "0.4",
        "--gamma", "0.9", "--lam", "0.3", "--epsilon0", "0.2", "--epsilon-schedule", "inverse",
        "--epsilon-decay", "0.8", "--traces", "replacing", "--elimination-start", "2",
        "--mu", "0.5",
        "--initial-threshold", "2.5", "--h", "0.5", "--connectivity", "8", "--episodes", "2",
        "--seed", "4", "--map", "corridor", "--max-cycles", "50", "--rewards=-2,8,-4",
    ]  # fmt: skip
    assert run(argv, capsys)[0] == 0
    expected = TrainConfig(
        learner=LearnerConfig("sarsa_lambda", 0.4, 0.9, 0.3, 0.2, "inverse", 0.8, "replacing"),
        elimination=EliminationConfig(True, 2, 0.5, 2.5, 0.5, 8),
        episodes=2, seed=4, map="corridor", max_cycles=50, rewards=(-2, 8, -4),
    )  # fmt: skip
    # So many settings make too long a name: they are named by a digest.
    assert re.fullmatch(
        r"corridor__sarsa_lambda__p2__settings-[0-9a-f]{12}__seed4", expected.run_name
    )
    data = json.loads((tmp_path / f"{expected.run_name}.json").read_text())
    assert TrainConfig.from_dict(data["config"]) == expected


# -- user mistakes ----------------------------------------------------------------------------


@pytest.fixture
def files(tmp_path):
    (tmp_path / "bad_map.txt").write_text("0.x\n..G\n")
    (tmp_path / "unknown.toml").write_text("episodes = 3\ncolour = 'red'\n")
    (tmp_path / "a_file").write_text("not a folder")
    (tmp_path / "not.rrd").write_bytes(b"hello")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    return tmp_path


BAD_INPUTS = {
    "alpha": (["train", "--alpha", "1.5"], "--alpha 1.5 is out of range: must be in (0, 1]"),
    "algorithm": (
        ["train", "--algorithm", "dqn"],
        "--algorithm dqn is out of range: must be one of q_lambda, sarsa_lambda",
    ),
    "connectivity": (
        ["train", "--connectivity", "6"],
        "--connectivity 6 is out of range: must be 4 or 8",
    ),
    "not a number": (["train", "--gamma", "high"], "argument --gamma: invalid float value: 'high'"),
    "unknown flag": (["train", "--speed", "3"], "unrecognized arguments: --speed 3"),
    "map file": (
        ["train", "--map", "{tmp}/bad_map.txt"],
        "bad_map.txt: map line 1, column 3: unknown character 'x' (expected one of . # G 0-9 @)",
    ),
    "map name": (
        ["train", "--map", "atlantis"],
        "unknown map 'atlantis' (built-in maps: paper, corridor, rooms",
    ),
    "missing config": (
        ["train", "--config", "{tmp}/missing.toml"],
        "config file {tmp}/missing.toml does not exist",
    ),
    "unknown key": (
        ["train", "--config", "{tmp}/unknown.toml"],
        "unknown setting(s) colour (known:",
    ),
    "rewards": (
        ["train", "--rewards", "1,2"],
        "argument --rewards: '1,2' is not three numbers MOVE,GOAL,BUMP",
    ),
    "rewards text": (["train", "--rewards=a,b,c"], "'a,b,c' is not three numbers"),
    "train out under a file": (
        ["train", "--out", "{tmp}/a_file/runs"],
        "cannot create output folder {tmp}/a_file/runs: Not a directory",
    ),
    "experiment out under a file": (
        ["experiment", "--runs", "1", "--episodes", "1", "--out", "{tmp}/a_file/exp"],
        "cannot create output folder {tmp}/a_file/exp: Not a directory",
    ),
    "experiment out is a file": (
        ["experiment", "--out", "{tmp}/a_file"],
        "output folder {tmp}/a_file is a file",
    ),
    "non-empty out": (
        ["experiment", "--runs", "1", "--out", "{tmp}/busy"],
        "output folder {tmp}/busy is not empty; pass --resume to continue the experiment in it, "
        "--force to start over",
    ),
    "resume and force": (
        ["table1", "--resume", "--force"],
        "argument --force: not allowed with argument --resume",
    ),
    "starts": (
        ["experiment", "--elimination-starts", "none,soon"],
        "'soon' is neither 'none' (the baseline) nor an episode number",
    ),
    "start 0": (
        ["experiment", "--elimination-starts", "0", "--out", "{tmp}/x"],
        "'0' is neither 'none' (the baseline) nor an episode number in [1, 1000000]",
    ),
    "start past the bound": (
        ["experiment", "--elimination-starts", "none,99999999999999999999"],
        "'99999999999999999999' is neither 'none' (the baseline) nor an episode number in "
        "[1, 1000000]",
    ),
    "algorithms": (
        ["experiment", "--algorithms", "q_lambda,ppo", "--out", "{tmp}/x"],
        "learner.algorithm='ppo'",
    ),
    "runs": (["table1", "--runs", "0"], "argument --runs: '0' is not an integer in [1, 1000000]"),
    "engine": (["experiment", "--engine", "gpu"], "argument --engine: invalid choice: 'gpu'"),
    "maps": (["maps", "atlantis"], "unknown map 'atlantis'"),
    "recording": (["inspect", "{tmp}/not.rrd"], "not.rrd"),
    "view missing": (["view", "{tmp}/missing.rrd"], "missing.rrd: no such recording"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_user_mistakes_print_one_line_and_exit_2(case, files, capsys):
    argv, message = BAD_INPUTS[case]
    status, out, err = run([arg.format(tmp=files) for arg in argv], capsys)
    assert status == 2
    assert err.startswith("ose-marl: error: ")
    assert message.format(tmp=files) in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert out == ""


@pytest.mark.slow  # a CLI run in a subprocess
def test_console_script_exits_2_without_a_traceback(tmp_path):
    script = Path(sys.executable).with_name("ose-marl")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "ose_marl"]
    result = subprocess.run(
        [*command, "train", "--alpha", "1.5", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    assert result.stderr == "ose-marl: error: --alpha 1.5 is out of range: must be in (0, 1]\n"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow  # a CLI run in a subprocess
def test_python_dash_m_runs_the_cli(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "ose_marl", "maps", "corridor"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout == "0......#\n.#####.G\n1......#\n"


# -- experiment, table1, maps -----------------------------------------------------------------


def test_experiment_writes_both_tables_and_prints_the_summary(tmp_path, capsys):
    out = tmp_path / "exp"
    argv = ["experiment", "--runs", "3", "--episodes", "5", "--elimination-starts", "none,3",
            "--workers", "1", "--out", out]  # fmt: skip
    status, stdout, err = run(argv, capsys)
    assert status == 0, err
    episodes = pl.read_parquet(out / "episodes.parquet")
    summary = pl.read_parquet(out / "summary.parquet")
    labels = ["Q(lambda)", "OSE-Q(lambda) p=3", "SARSA(lambda)", "OSE-SARSA(lambda) p=3"]
    assert summary["config"].to_list() == labels
    assert summary["runs"].to_list() == [3] * 4
    assert episodes.group_by("config", maintain_order=True).len().rows() == [
        (label, 3 * 5 * 3) for label in labels
    ]
    header = stdout.splitlines()[0].split()
    assert header[:6] == ["config", "Sr", "Sp", "walled", "off", "conv."]
    for row in summary.iter_rows(named=True):
        line = next(line for line in stdout.splitlines() if line.startswith(row["config"] + "  "))
        assert f"{row['successful_runs']}/3" in line
    assert f"written to {out}/" in stdout

    # The reference engine writes the same table.
    status, _, err = run([*argv[:-1], tmp_path / "again", "--engine", "pettingzoo"], capsys)
    assert status == 0
    again = pl.read_parquet(tmp_path / "again" / "episodes.parquet")
    assert again.equals(episodes)


def test_interrupt_prints_how_to_resume(tmp_path, capsys, monkeypatch):
    from ose_marl.running import backends

    def interrupt(task):
        raise KeyboardInterrupt

    monkeypatch.setattr(backends, "run_task", interrupt)
    status, _, err = run(
        ["experiment", "--runs", "1", "--episodes", "2", "--workers", "1", "--out", tmp_path],
        capsys,
    )
    assert status == 130
    assert err == (
        f"ose-marl: interrupted: 0 of 14 configurations saved in {tmp_path}; "
        "run the same command again with --resume to finish the rest\n"
    )


def ctrl_c_inside_an_import():
    """What a pybind11 extension raises when Ctrl-C comes while it initialises."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as interrupt:
        raise ImportError("initialization failed") from interrupt


def test_interrupt_behind_finds_the_ctrl_c_an_error_was_raised_from():
    from ose_marl.pids import interrupt_behind

    with pytest.raises(ImportError) as caught:
        ctrl_c_inside_an_import()
    assert isinstance(interrupt_behind(caught.value), KeyboardInterrupt)
    assert interrupt_behind(KeyboardInterrupt()) is not None
    try:  # an error while handling another error: no Ctrl-C in the chain
        try:
            raise TypeError("first")
        except TypeError:
            raise ValueError("second") from None
    except ValueError as error:
        assert interrupt_behind(error) is None
    # A chain that loops ends.
    first, second = ValueError("a"), ValueError("b")
    first.__context__, second.__context__ = second, first
    assert interrupt_behind(first) is None


def test_ctrl_c_turned_into_an_import_error_stops_an_experiment_as_ctrl_c(
    tmp_path, capsys, monkeypatch
):
    # As when Ctrl-C met scipy.fft's initialisation while the summary first imported
    # scipy.stats: the same line and status as any Ctrl-C, not a traceback.
    from ose_marl.running import backends

    monkeypatch.setattr(backends, "run_task", lambda task: ctrl_c_inside_an_import())
    status, _, err = run(
        ["experiment", "--runs", "1", "--episodes", "2", "--workers", "1", "--out", tmp_path],
        capsys,
    )
    assert status == 130
    assert err == (
        f"ose-marl: interrupted: 0 of 14 configurations saved in {tmp_path}; "
        "run the same command again with --resume to finish the rest\n"
    )


def test_ctrl_c_turned_into_an_import_error_stops_train_as_ctrl_c(tmp_path, capsys, monkeypatch):
    from ose_marl.learning import hooks as recording

    monkeypatch.setattr(
        recording.EpisodeCounter, "on_step", lambda self, step, cells: ctrl_c_inside_an_import()
    )
    status, out, err = run(["train", *TINY, "--out", tmp_path], capsys)
    assert (status, out, err) == (130, "", "ose-marl: interrupted\n")


def test_table1_smoke_writes_the_five_files(tmp_path, capsys):
    out = tmp_path / "t1"
    status, stdout, err = run(
        ["table1", "--runs", "2", "--episodes", "12", "--workers", "1", "--out", out], capsys
    )
    assert status == 0, err
    for name in ("episodes.parquet", "summary.parquet", "table1.md", "figure6.png", "config.json"):
        assert (out / name).stat().st_size > 0
    markdown = (out / "table1.md").read_text()
    rows = [line for line in markdown.splitlines() if line.startswith("| ") and "---" not in line][
        1:
    ]
    assert len(rows) == 14
    for paper in PAPER_TABLE1.values():
        assert f"| {paper.performance_index:.1f} |" in markdown
    assert rows[0].startswith("| Q(lambda) | ") and rows[7].startswith("| SARSA(lambda) | ")
    assert markdown in stdout
    document = json.loads((out / "config.json").read_text())
    assert len(document["configurations"]) == 14
    assert (document["runs"], document["episodes"], document["seed"]) == (2, 12, 0)
    assert (document["rel_tol"], document["abs_tol"]) == (0.05, 1.0)
    configs = configs_from(document, [item["config"] for item in document["configurations"]])
    assert [c.label for c in configs] == pl.read_parquet(out / "summary.parquet")[
        "config"
    ].to_list()
    assert set(document["versions"]) >= {
        "python",
        "numpy",
        "numba",
        "polars",
        "pettingzoo",
        "gymnasium",
        "rerun-sdk",
    }
    assert pl.read_parquet(out / "episodes.parquet").height == 14 * 2 * 12 * 3


def test_maps_lists_the_built_in_maps_and_prints_one(tmp_path, capsys):
    status, out, _ = run(["maps"], capsys)
    assert status == 0
    lines = out.splitlines()
    assert lines[2].split() == ["paper", "10", "x", "10", "3"]
    assert lines[3].split() == ["corridor", "3", "x", "8", "2"]
    assert lines[4].split() == ["rooms", "12", "x", "12", "4"]
    status, out, _ = run(["maps", "paper"], capsys)
    assert status == 0
    assert out.splitlines()[4] == "...#G#...."
    path = tmp_path / "mine.txt"
    path.write_text(out)
    assert run(["maps", path], capsys)[1] == out


def test_maps_generate_prints_what_the_name_gives(tmp_path, capsys):
    status, out, _ = run(["maps", "generate", "rooms", "--size", "12x16", "--robots", "5",
                          "--seed", "2"], capsys)  # fmt: skip
    assert status == 0
    status, by_name, _ = run(["maps", "rooms-12x16-r5-s2"], capsys)
    assert status == 0 and by_name == out
    lines = out.splitlines()
    assert len(lines) == 12 and {len(line) for line in lines} == {16}
    assert sum(line.count(str(i)) for line in lines for i in range(5)) == 5
    target = tmp_path / "rooms.map.txt"
    assert run(["maps", "generate", "rooms", "--size", "12x16", "--robots", "5", "--seed", "2",
                "--out", target], capsys)[0] == 0  # fmt: skip
    assert target.read_text() == out
    status, _, err = run(["maps", "generate", "rooms", "--out", target], capsys)
    assert status == 2 and "already exists; pass --force" in err
    status, _, err = run(["maps", "generate", "--size", "5x5"], capsys)
    assert status == 2 and "needs a KIND" in err
    status, _, err = run(["maps", "generate", "maze", "--size", "5by5"], capsys)
    assert status == 2 and "--size: must be HEIGHTxWIDTH, two whole numbers such as 21x21" in err


#: Every option of every generator kind, from the registry: a new kind or option is covered.
KIND_OPTIONS = [(kind, option) for kind, generator in GENERATORS.items() for option in generator.options]  # fmt: skip


@pytest.mark.parametrize(
    ("kind", "option"), KIND_OPTIONS, ids=[f"{k}-{o.name}" for k, o in KIND_OPTIONS]
)
def test_maps_generate_takes_every_option_of_every_kind(kind, option, capsys):
    value = option.low if option.low != option.default else option.high
    name = generated_map_name(kind, 11, 11, 2, 1, **{option.name: value})
    assert name.startswith(f"{kind}-11x11-r2-s1-{option.name}")
    assert generated_map_name(**parse_generated_name(name)) == name
    argv = ["maps", "generate", kind, "--size", "11x11", "--robots", "2", "--seed", "1"]
    status, out, err = run([*argv, f"--{option.name}", value], capsys)
    assert status == 0, err
    assert out == load_map(name).to_text()
    assert out != load_map(generated_map_name(kind, 11, 11, 2, 1)).to_text()
    status, _, err = run([*argv, f"--{option.name}", "x"], capsys)
    assert status == 2 and "is not" in err
    # The low value too (0 for openings and density): a flag equal to False is given all the same.
    for flag, flag_value in ((f"--{option.name}", value), ("--seed", 0)):
        status, _, err = run(["maps", "paper", flag, flag_value], capsys)
        assert status == 2 and flag in err and "only apply to" in err
    for other, generator in GENERATORS.items():
        if option.name not in generator.defaults:
            status, _, err = run(["maps", "generate", other, f"--{option.name}", value], capsys)
            assert status == 2 and f"--{option.name} applies to" in err and repr(other) in err


def test_maps_generate_names_the_dead_end_study_mazes(tmp_path, capsys):
    for openings, suffix in ((0, "-openings0"), (0.1, ""), (0.3, "-openings0.3")):
        target = tmp_path / f"maze{openings}.txt"
        argv = ["maps", "generate", "maze", "--size", "21x21", "--robots", "4", "--seed", "3",
                "--openings", openings, "--out", target]  # fmt: skip
        status, out, err = run(argv, capsys)
        assert status == 0, err
        name = f"maze-21x21-r4-s3{suffix}"
        assert out.startswith(f"wrote {name} ")
        assert target.read_text() == load_map(name).to_text()


def test_experiment_record_writes_an_experiment_recording(tmp_path, capsys):
    from ose_marl.viz import read_experiment

    out = tmp_path / "exp"
    argv = ["experiment", "--runs", "3", "--episodes", "6", "--algorithms", "q_lambda",
            "--elimination-starts", "none,2", "--initial-threshold", "2", "--workers", "1",
            "--out", out, "--record"]  # fmt: skip
    status, stdout, err = run(argv, capsys)
    assert status == 0, err
    assert f"wrote the experiment recording {out / 'experiment.rrd'}" in stdout
    recording = read_experiment(out / "experiment.rrd")
    assert recording.episodes == 6 and len(recording.configs) == 2


def test_live_streaming_needs_a_recording(tmp_path, capsys):
    status, _, err = run(["train", *TINY, "--out", tmp_path, "--no-record", "--spawn"], capsys)
    assert status == 2 and "drop --no-record" in err
    assert list(tmp_path.iterdir()) == []
