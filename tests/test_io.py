"""Atomic writes: the destination holds the old or the complete new content, never a temp file."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from ose_marl.io import write_atomic_bytes, write_atomic_text, write_parquet_atomic


def test_text_write_replaces_the_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "table1.md"
    path.write_text("old")
    assert write_atomic_text(path, "| a |\n") == path
    assert path.read_text() == "| a |\n"
    assert [p.name for p in tmp_path.iterdir()] == ["table1.md"]


def test_written_file_has_ordinary_permissions(tmp_path: Path) -> None:
    # The same mode as open() gives under the current umask (mkstemp would give 0o600).
    (tmp_path / "plain.bin").write_bytes(b"x")
    path = write_atomic_bytes(tmp_path / "atomic.bin", b"x")
    assert path.stat().st_mode == (tmp_path / "plain.bin").stat().st_mode


def test_parquet_round_trips(tmp_path: Path) -> None:
    frame = pl.DataFrame({"episode": [1, 2], "steps": [30, 12]})
    path = write_parquet_atomic(frame, tmp_path / "episodes.parquet")
    assert pl.read_parquet(path).equals(frame)


def test_failed_write_keeps_the_old_file_and_removes_the_temporary(tmp_path: Path) -> None:
    path = tmp_path / "summary.parquet"
    path.write_bytes(b"old")

    class Broken:
        def write_parquet(self, file: Path) -> None:
            Path(file).write_bytes(b"half")
            raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_parquet_atomic(Broken(), path)  # type: ignore[arg-type]
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.parquet"]


def test_missing_folder_is_named(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="folder .*nowhere does not exist"):
        write_atomic_text(tmp_path / "nowhere" / "table1.md", "x")
