"""A refused command leaves the folder it refused as it was, byte for byte; ``--force`` replaces
only what a record of ose-marl's says it wrote.

Every pair of study kinds: a finished study's folder given to another study's command, without
flags and with ``--resume``, is refused (exit 2, one line) and not touched (its ``study.json``
included). A folder of the user's own files is refused, with and without ``--force``, and its
files are kept.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest
from cli_run import run

from ose_marl.cli import main

TINY = ["--episodes", "3", "--map", "corridor", "--workers", "1"]
GRID_FILE = 'runs = 2\n[base]\nepisodes = 3\nmap = "corridor"\n[grid]\nelimination.start = [1, 2]\n'
#: Each study command, small, without its --out.
KINDS = {
    "experiment": ["experiment", "--runs", "2", "--algorithms", "q_lambda",
                   "--elimination-starts", "none,2", *TINY],
    "table1": ["table1", "--runs", "2", "--episodes", "11", "--map", "corridor", "--workers", "1"],
    "ablation": ["ablation", "--runs", "2", "--readings", "spec", "--initial-thresholds", "8",
                 "--threshold-warmups", "0", "--algorithms", "q_lambda", "--start", "2", *TINY],
    "sweep": ["sweep", "{grid}", "--workers", "1"],
    "scaling": ["scaling", "--ladder", "corridor", "--runs", "2", "--reading", "spec",
                "--workers", "1"],
    "deadends": ["deadends", "--ladder", "corridor", "--runs", "2", "--workers", "1"],
    "rules": ["rules", "--ladder", "corridor", "--runs", "2", "--workers", "1"],
}  # fmt: skip


def command(kind: str, out: Path, grid: Path, *extra: str) -> list[str]:
    return [word.replace("{grid}", str(grid)) for word in KINDS[kind]] + ["--out", str(out), *extra]


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (the lock file aside) -> the SHA-256 of its bytes."""
    return {
        str(path.relative_to(folder)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(folder.rglob("*"))
        if path.is_file() and path.name != ".ose-marl.lock"
    }


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """kind -> the folder of a finished study of that kind, and the sweep file."""
    root = tmp_path_factory.mktemp("finished")
    grid = root / "grid.toml"
    grid.write_text(GRID_FILE)
    folders = {}
    for kind in KINDS:
        folders[kind] = root / kind
        assert main(command(kind, folders[kind], grid)) == 0, kind
    return folders, grid


@pytest.mark.slow
@pytest.mark.parametrize("resume", [False, True], ids=["plain", "resume"])
def test_another_studys_folder_is_refused_and_left_byte_identical(finished, tmp_path, resume,
                                                                  capsys):  # fmt: skip
    folders, grid = finished
    for there, source in folders.items():
        before = snapshot(source)
        assert "study.json" in before, there
        for kind in KINDS:
            if kind == there:
                continue
            target = tmp_path / f"{there}-{kind}-{resume}"
            shutil.copytree(source, target)
            extra = ["--resume"] if resume else []
            status, _, err = run(command(kind, target, grid, *extra), capsys)
            assert status == 2, (there, kind, err)
            assert err.count("\n") == 1 and err.startswith("ose-marl: error: "), err
            assert snapshot(target) == before, f"{kind} into a {there} folder changed it"


@pytest.mark.parametrize("kind", ["experiment", "table1"])
def test_the_users_own_files_are_refused_with_and_without_force(kind, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes\n")
    (out / "episodes.parquet").write_bytes(b"my own table, not ose-marl's")
    before = snapshot(out)
    status, _, err = run(command(kind, out, tmp_path / "unused.toml"), capsys)
    assert status == 2
    assert "episodes.parquet" in err and "--force" not in err.replace("\n", " ").split(":")[-1]
    assert snapshot(out) == before
    status, _, err = run(command(kind, out, tmp_path / "unused.toml", "--force"), capsys)
    assert status == 2
    assert "episodes.parquet" in err and "no experiment.json that says ose-marl wrote it" in err
    assert snapshot(out) == before


def test_force_beside_the_users_unrelated_files_keeps_them(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes\n")
    status, _, err = run(command("experiment", out, tmp_path / "unused.toml", "--force"), capsys)
    assert status == 0, err
    assert (out / "notes.txt").read_text() == "my notes\n"
    assert (out / "episodes.parquet").exists()


def test_a_killed_studys_folder_is_refused_naming_what_it_holds(tmp_path, capsys):
    """A study killed before its report leaves study.json and its experiment's files in the
    folder itself: the refusal names the record (it named nothing: 'a study ()')."""
    out = tmp_path / "killed"
    out.mkdir()
    (out / "study.json").write_text(
        '{"phases": [""], "declared": [""], "files": ["deadends.parquet"], "recording": null}\n'
    )
    (out / "experiment.json").write_text("{}\n")
    status, _, err = run(command("deadends", out, tmp_path / "unused.toml"), capsys)
    assert status == 2
    assert f"output folder {out} already holds a study (study.json); pass --resume" in err
