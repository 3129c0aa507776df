"""Issue 20: hardening, round 2; each defect reproduced as it was found.

The numbers in the section titles are the issue's items. Servers a test starts listen on
127.0.0.1 only, are bounded in time and are stopped in the test's teardown.
"""

from __future__ import annotations

import math

import pytest

from ose_marl.cli import main
from ose_marl.config import TrainConfig
from ose_marl.engine import run_batch
from ose_marl.envs import grid_navigation_v0
from ose_marl.experiment import run_experiment

#: A run that takes a fraction of a second.
TINY = TrainConfig(episodes=2, max_cycles=20)


def run(argv, capsys):
    """``main(argv)`` in this process: (exit status, stdout, stderr)."""
    try:
        status = main([str(arg) for arg in argv])
    except SystemExit as exit_:
        status = exit_.code
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def one_error_line(err: str) -> str:
    """The single ``ose-marl: error: ...`` line of a refused command (never a traceback)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ose-marl: error: "), err
    return lines[0]


# -- 4. Wrong values accepted silently ---------------------------------------------------------


def test_rewards_in_a_set_are_refused_not_reordered():
    with pytest.raises(ValueError) as caught:
        TrainConfig(rewards={-1.0, 10.0, -2.0})
    message = str(caught.value)
    assert "training.rewards=" in message
    assert "three numbers (move, goal, bump) in a list or tuple" in message


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_the_env_refuses_rewards_that_are_not_finite(bad):
    with pytest.raises(ValueError) as caught:
        grid_navigation_v0.parallel_env(rewards=(bad, 10, -2))
    assert str(caught.value) == (
        f"rewards: the move reward is {bad!r}; it must be a finite number "
        "(e.g. rewards=(-1.0, 10.0, -2.0))"
    )


def test_the_env_refuses_rewards_in_a_set_and_rewards_that_are_not_numbers():
    with pytest.raises(
        ValueError, match=r"rewards must be \(move, goal, bump\): three numbers in a list"
    ):
        grid_navigation_v0.parallel_env(rewards={-1.0, 10.0, -2.0})
    with pytest.raises(TypeError, match="rewards: the goal reward must be a number, got '10'"):
        grid_navigation_v0.parallel_env(rewards=(-1, "10", -2))


def test_step_with_a_list_of_actions_names_what_it_takes():
    env = grid_navigation_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(TypeError) as caught:
        env.step([0, 0, 0])
    assert str(caught.value) == (
        "actions must be a dict {agent: action}, got list [0, 0, 0] (e.g. {'robot_0': 4}; the "
        "agents are env.agents)"
    )


@pytest.mark.parametrize(
    ("seeds", "kind", "message"),
    [
        ([1.5], TypeError, "seeds[0]=1.5 is not an integer (seeds must be integers in [0, 2^63 - 1])"),
        ([0, 2.0], TypeError, "seeds[1]=2.0 is not an integer"),
        ([True], TypeError, "seeds[0]=True is not an integer"),
        ([2**63], ValueError, "seeds[0]=9223372036854775808 is out of range: must be an integer "
         "in [0, 2^63 - 1]"),
        ([-1], ValueError, "seeds[0]=-1 is out of range"),
        ("12", TypeError, "seeds must be a sequence of integers, got '12'"),
    ],
    ids=["float", "whole-float", "bool", "2**63", "negative", "string"],
)  # fmt: skip
def test_run_batch_refuses_seeds_that_are_not_integers_in_range(seeds, kind, message):
    with pytest.raises(kind) as caught:
        run_batch(TINY, seeds)
    assert message in str(caught.value)


def test_run_batch_refuses_a_config_that_is_not_a_train_config():
    with pytest.raises(TypeError, match="config must be a TrainConfig, got dict"):
        run_batch(TINY.to_dict(), [0])


def test_run_experiment_names_a_bad_backend_and_configs_given_as_dicts():
    with pytest.raises(TypeError) as caught:
        run_experiment([TINY], 1, backend="nope", progress=False)
    assert "backend='nope' is not a backend: pass None" in str(caught.value)
    assert "LocalBackend(workers)" in str(caught.value)
    with pytest.raises(TypeError) as caught:
        run_experiment([TINY.to_dict()], 1, progress=False)
    assert str(caught.value).startswith("configs[0] is a dict, not a TrainConfig")
    assert "TrainConfig.from_dict(...)" in str(caught.value)
    with pytest.raises(TypeError, match=r"wrap a single configuration in a list: \[config\]"):
        run_experiment(TINY, 1, progress=False)


def test_an_elimination_start_after_the_last_episode_is_refused(tmp_path, capsys):
    status, _, err = run(
        ["train", "--episodes", "10", "--elimination-start", "50", "--no-record",
         "--out", tmp_path / "out"], capsys,
    )  # fmt: skip
    assert status == 2
    assert one_error_line(err) == (
        "ose-marl: error: --elimination-start 50 is after the last episode (--episodes 10): "
        "the run would never eliminate, yet be labelled p=50; use a start of at most 10, more "
        "--episodes, or --no-elimination for the baseline"
    )
    assert not (tmp_path / "out").exists()


def test_experiment_refuses_given_starts_and_a_window_past_the_last_episode(tmp_path, capsys):
    common = ["experiment", "--episodes", "10", "--runs", "1", "--workers", "1"]
    status, _, err = run(
        [*common, "--elimination-starts", "none,20", "--out", tmp_path / "a"], capsys
    )
    assert status == 2
    assert "--elimination-starts 20 is after the last episode (--episodes 10)" in err
    assert "or none for the baseline" in one_error_line(err)
    status, _, err = run(
        [*common, "--elimination-starts", "none,2", "--window", "50", "--out", tmp_path / "b"],
        capsys,
    )
    assert status == 2
    assert one_error_line(err) == (
        "ose-marl: error: --window 50 is more than --episodes 10: the excess steps would "
        "average all 10 episodes, not 50; use --window 10 or less"
    )
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# -- 5. Inconsistent bounds and options --------------------------------------------------------


def test_a_generated_maps_seed_has_one_bound_and_one_message(capsys):
    huge = 2**62 + 1
    expected = f"ose-marl: error: map kind 'maze': seed must be an integer in [0, 2^62], got {huge}"
    status, _, err = run(["maps", "generate", "maze", "--size", "9x15", "--seed", huge], capsys)
    assert status == 2 and one_error_line(err) == expected
    status, _, err = run(["maps", f"maze-9x15-r3-s{huge}"], capsys)
    assert status == 2 and one_error_line(err) == expected
    status, out, _ = run(["maps", "generate", "maze", "--size", "9x15", "--seed", 2**62], capsys)
    assert status == 0 and out.count("\n") == 9


def test_generator_options_are_refused_for_a_map_that_is_not_generated(capsys):
    status, _, err = run(["maps", "paper", "--size", "5x5", "--robots", "7"], capsys)
    assert status == 2
    assert one_error_line(err) == (
        "ose-marl: error: --size, --robots only apply to 'maps generate KIND'; 'maps paper' "
        "prints a map as it is (drop them, or generate a map: maps generate KIND --size HxW "
        "--robots N --seed S)"
    )


# -- 6. Messages that mislead ------------------------------------------------------------------


def test_a_map_written_to_a_folder_says_it_is_a_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    status, _, err = run(["maps", "generate", "maze", "--out", ".", "--force"], capsys)
    assert status == 2
    assert one_error_line(err) == (
        "ose-marl: error: .: is a folder; give the name of a file (in it, or elsewhere)"
    )


@pytest.mark.parametrize("target", ["/proc/version", "/proc/new-map.txt"])
def test_a_folder_that_takes_no_files_is_named_as_such(target, capsys):
    status, _, err = run(["maps", "generate", "maze", "--out", target, "--force"], capsys)
    assert status == 2
    assert one_error_line(err) == (
        f"ose-marl: error: {target}: cannot be written: its folder /proc takes no new files "
        "(the system says: No such file or directory); choose a file in another folder"
    )


def test_compare_into_proc_names_the_folder(recorded, capsys):
    path = recorded[0]
    status, _, err = run(["compare", path, path, "-o", "/proc/c.rrd"], capsys)
    assert status == 2
    assert "/proc/c.rrd: cannot be written: its folder /proc takes no new files" in err


def test_a_refused_train_leaves_no_empty_output_folder(tmp_path, capsys):
    out = tmp_path / "new" / "runs"
    status, _, err = run(
        ["train", "--episodes", "3", "--connect", "nonsense", "--out", out], capsys
    )
    assert status == 2 and "viewer URL 'nonsense' is malformed" in one_error_line(err)
    assert list(tmp_path.iterdir()) == []
    kept = tmp_path / "mine"
    kept.mkdir()
    status, _, _ = run(["train", "--episodes", "3", "--connect", "nonsense", "--out", kept], capsys)
    assert status == 2 and kept.is_dir()  # a folder the user made stays


def test_resume_with_a_changed_grid_names_the_first_differing_point(tmp_path):
    configs = [TINY.with_seed(seed) for seed in range(4)]
    labels = ["point a", "point b", "point c", "point d"]
    options = {"out": tmp_path, "workers": 1, "progress": False}
    run_experiment(configs[:3], 1, labels=labels[:3], **options)
    changed = ["point a", "point B", "point c"]
    with pytest.raises(ValueError) as caught:
        run_experiment(configs[:3], 1, labels=changed, resume=True, **options)
    assert 'labels, item 2: "point b" there, "point B" now' in str(caught.value)
    with pytest.raises(ValueError) as caught:
        run_experiment(configs, 1, labels=labels, resume=True, **options)
    assert 'labels: 3 there, 4 now; the first 3 agree, then "point d" only now' in str(caught.value)
