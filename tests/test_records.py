"""Records hold each map by name and digest and its text once (ose_marl/running/records.py), and
a folder written when every configuration held its map's text whole still resumes to the same
files."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from cli_run import run

from ose_marl.envs.maps import load_map
from ose_marl.running.records import configs_from, current_form

WORLD = "maze-9x9-r1-s0"
EXPERIMENT = ["experiment", "--runs", "2", "--episodes", "4", "--map", WORLD, "--algorithms",
              "q_lambda,sarsa_lambda", "--elimination-starts", "none,1,2", "--workers", "1"]  # fmt: skip


def files_of(folder: Path) -> dict[str, bytes]:
    return {
        str(path.relative_to(folder)): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file() and path.name != ".lock"
    }


def test_an_experiments_record_holds_its_map_once(tmp_path, capsys):
    out = tmp_path / "e"
    status, _, err = run([*EXPERIMENT, "--out", out], capsys)
    assert status == 0, err
    world = load_map(WORLD)
    raw = (out / "experiment.json").read_text()
    record = json.loads(raw)
    assert record["maps"] == {world.digest: world.to_text()}
    # Six configurations, one map: its text once in the file, its digest in each.
    assert raw.count(json.dumps(world.to_text())) == 1
    assert [c["map"] for c in record["configs"]] == [{"name": WORLD, "digest": world.digest}] * 6
    assert [c.map for c in configs_from(record)] == [world] * 6


def test_table1s_config_json_holds_its_map_once(tmp_path, capsys):
    out = tmp_path / "t"
    argv = ["table1", "--runs", "2", "--episodes", "11", "--map", "corridor", "--workers", "1"]
    status, _, err = run([*argv, "--out", out], capsys)
    assert status == 0, err
    world = load_map("corridor")
    for name in ("config.json", "experiment.json"):
        raw = (out / name).read_text()
        assert raw.count(json.dumps(world.to_text())) == 1, name
        assert json.loads(raw)["maps"] == {world.digest: world.to_text()}
    document = json.loads((out / "config.json").read_text())
    configs = configs_from(document, [entry["config"] for entry in document["configurations"]])
    assert len(configs) == 14 and {config.map for config in configs} == {world}


def earlier_form(record: dict) -> dict:
    """``record`` as ose-marl wrote it before maps were held once: every configuration with its
    map's name and text, no ``maps``."""
    maps = record["maps"]
    configs = [
        {**c, "map": {"name": c["map"]["name"], "text": maps[c["map"]["digest"]]}}
        for c in record["configs"]
    ]
    earlier = {key: value for key, value in record.items() if key != "maps"}
    return {**earlier, "configs": configs}


def test_the_earlier_form_reads_as_todays():
    world = load_map(WORLD)
    today = {
        "configs": [{"seed": 0, "map": {"name": WORLD, "digest": world.digest}}] * 2,
        "runs": 2,
        "maps": {world.digest: world.to_text()},
    }
    assert current_form(earlier_form(today)) == today
    assert current_form(today) is today
    # Not a record of configurations ose-marl wrote: left as it is (and then found different).
    odd = {"configs": [{"map": "paper"}]}
    assert current_form(odd) is odd


def test_a_folder_of_the_earlier_form_resumes_to_the_same_files(tmp_path, capsys):
    whole = tmp_path / "whole"
    status, _, err = run([*EXPERIMENT, "--out", whole], capsys)
    assert status == 0, err
    # A killed run of the earlier form: its record with each map whole, one configuration and
    # the tables missing.
    killed = tmp_path / "killed"
    shutil.copytree(whole, killed)
    record = json.loads((killed / "experiment.json").read_text())
    (killed / "experiment.json").write_text(json.dumps(earlier_form(record), indent=2) + "\n")
    first = sorted((killed / "configs").glob("*.parquet"))[0]
    for path in (first, killed / "episodes.parquet", killed / "summary.parquet"):
        path.unlink()
    status, _, err = run([*EXPERIMENT, "--out", killed, "--resume"], capsys)
    assert status == 0, err
    assert files_of(killed) == files_of(whole)
    # The earlier form of another map is a different experiment, named so.
    (killed / "experiment.json").write_text(json.dumps(earlier_form(record), indent=2) + "\n")
    other = [word if word != WORLD else "maze-9x9-r1-s1" for word in EXPERIMENT]
    status, _, err = run([*other, "--out", killed, "--resume"], capsys)
    assert status == 2 and "configuration 1: map content differs" in err
