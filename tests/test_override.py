"""One way to vary a configuration: ``TrainConfig.override`` and every route through it (issue 18)."""

from __future__ import annotations

import pytest

from ose_marl.cli import main
from ose_marl.config import TrainConfig
from ose_marl.envs.maps import load_map
from ose_marl.evaluation.published import variant
from ose_marl.settings import flatten_settings
from ose_marl.studies.scaling import parse_reading, rung_config, rung_configs
from ose_marl.studies.sweep import read_sweep


def test_dotted_fields_of_every_section_are_set_and_checked():
    config = TrainConfig().override(
        {
            "elimination.initial_threshold": 16,
            "learner.algorithm": "sarsa_lambda",
            "episodes": 50,
            "map": "maze-21x21-r1-s0",
        }
    )
    assert config.elimination.initial_threshold == 16
    assert config.learner.algorithm == "sarsa_lambda"
    assert config.episodes == 50 and config.map.name == "maze-21x21-r1-s0"
    assert config.learner.alpha == TrainConfig().learner.alpha
    assert TrainConfig().override({}) == TrainConfig()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            {"elimination.minimun": 2},
            r"unknown field 'elimination.minimun' \(did you mean elimination.minimum\?\): "
            r"\[elimination\] has the fields enabled, start, insignificance_step,",
        ),
        (
            {"learn.alpha": 0.1},
            r"unknown field 'learn.alpha' \(did you mean learner.alpha\?\): no section 'learn'; "
            r"the sections are learner, elimination",
        ),
        (
            {"episode": 3},
            r"unknown field 'episode' \(did you mean episodes\?\): the training fields are "
            r"episodes, seed, map",
        ),
        ({"learner": {"alpha": 0.1}}, r"'learner' is a section: set its fields one by one"),
        ({"learner.alpha": 2}, r"learner.alpha=2 is out of range: must be in \(0, 1\]"),
        ({"elimination.connectivity": 5}, r"elimination.connectivity=5 is out of range"),
        ({"episodes": 0}, r"training.episodes=0 is out of range"),
        ({"elimination.start": 2.0}, r"elimination.start=2.0 has the wrong type float"),
    ],
)
def test_a_wrong_field_or_value_is_named(overrides, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig().override(overrides)


def test_nested_tables_flatten_without_recursion():
    assert flatten_settings({"learner": {"alpha": 0.1}, "episodes": 3}) == {
        "learner.alpha": 0.1,
        "episodes": 3,
    }
    deep: dict = {}
    table = deep
    for _ in range(5000):  # deeper than Python's recursion limit
        table["x"] = {}
        table = table["x"]
    table["y"] = 1
    (name,) = flatten_settings(deep)
    with pytest.raises(ValueError, match="unknown field 'x.x.x"):
        TrainConfig().override({name: 1})


def test_the_routes_keep_the_bases_other_settings():
    base = TrainConfig(episodes=7).override(
        {"elimination.insignificance_step": 2.0, "learner.alpha": 0.2}
    )
    ose = variant(base, "sarsa_lambda", 3)
    assert (ose.elimination.start, ose.elimination.insignificance_step) == (3, 2.0)
    assert ose.learner.alpha == 0.2 and ose.learner.algorithm == "sarsa_lambda"
    assert not variant(base, "q_lambda", None).elimination.enabled
    rung = rung_config(load_map("paper"), base)
    assert (rung.episodes, rung.max_cycles, rung.learner.alpha) == (100, 500, 0.2)
    configs = rung_configs(load_map("paper"), base, {"spec": {}, "v": {"counters": "visited"}})
    assert all(config.elimination.insignificance_step == 2.0 for config, _ in configs)
    assert parse_reading("minimum=non-strict")[1] == {"minimum": "non-strict"}


def test_the_ablation_runs_the_flags_it_accepts(monkeypatch, tmp_path, capsys):
    """Regression: ``ablation --mu 2 --connectivity 8 --minimum non-strict`` ran every setting
    with mu = 1, 4 neighbours and strict minima (Setting.elimination dropped the base's)."""
    seen = []

    class Stop(Exception):
        pass

    def capture(checked, out):
        seen.extend(checked.configs)
        raise Stop

    monkeypatch.setattr("ose_marl.studies.runner.run_checked", capture)
    argv = ["ablation", "--mu", "2", "--connectivity", "8", "--minimum", "non-strict",
            "--readings", "spec,visited", "--initial-thresholds", "8", "--threshold-warmups",
            "0", "--runs", "2", "--out", str(tmp_path / "a"), "--episodes", "5"]  # fmt: skip
    with pytest.raises(Stop):
        main(argv)
    ose = [config for config in seen if config.elimination.enabled]
    assert len(ose) == 4 and len(seen) == 6
    for config in ose:
        assert config.elimination.insignificance_step == 2.0
        assert config.elimination.connectivity == 8
        assert config.elimination.minimum == "non-strict"
        assert config.elimination.initial_threshold == 8.0
        assert config.episodes == 5
    assert {config.elimination.counters for config in ose} == {"all", "visited"}


def test_the_ablation_refuses_two_settings_that_are_one_configuration(tmp_path, capsys):
    argv = ["ablation", "--connectivity", "8", "--readings", "spec,8-neighbours",
            "--initial-thresholds", "8", "--threshold-warmups", "0", "--runs", "2",
            "--out", str(tmp_path / "a")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "settings spec (I0=8, h=0) and 8-neighbours (I0=8, h=0) are the same" in err


def test_a_deeply_nested_sweep_file_is_one_line_as_a_config_file(tmp_path):
    """Regression: read_sweep, a drifted copy of the config reader, ended in a RecursionError."""
    text = "a = " + "[" * 100_000 + "]" * 100_000 + "\n"
    for name in ("config.toml", "sweep.toml"):
        (tmp_path / name).write_text(text)
    with pytest.raises(ValueError) as config_error:
        TrainConfig.from_file(tmp_path / "config.toml")
    with pytest.raises(ValueError) as sweep_error:
        read_sweep(tmp_path / "sweep.toml")
    config_message, sweep_message = str(config_error.value), str(sweep_error.value)
    assert "invalid TOML" in config_message and "\n" not in config_message
    assert sweep_message == config_message.replace("config file", "sweep file").replace(
        "config.toml", "sweep.toml"
    )
