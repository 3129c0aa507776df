"""An experiment's output folder: what it holds, and how it is started, resumed and forced.

::

    out/experiment.json          what is being run: configurations (maps as content), runs,
                                 engine, the files the experiment writes, versions
    out/configs/<slug>.parquet   one configuration's rows, written as soon as it is complete
    out/episodes.parquet         every configuration's rows (tables.EXPERIMENT_SCHEMA)
    out/summary.parquet          one row per configuration (tables.SUMMARY_SCHEMA)

Every file is written atomically. A folder that already holds files is refused unless
``resume`` (finished configurations are read back instead of run again; the folder must hold
the same experiment, compared field by field, maps by content) or ``force`` (the files this
experiment's ``experiment.json`` lists are removed first, and nothing else). This module knows
nothing of how the runs are scheduled (:mod:`ose_marl.backends`).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import polars as pl

from ose_marl.config import TrainConfig
from ose_marl.io import ensure_folder, write_atomic_text, write_parquet_atomic

EXPERIMENT_FILE = "experiment.json"
EPISODES_FILE = "episodes.parquet"
SUMMARY_FILE = "summary.parquet"
CONFIGS_DIR = "configs"


def config_slug(config: TrainConfig) -> str:
    """A configuration's file stem, from its label: ``OSE-Q(lambda) p=5`` -> ``ose-q-lambda-p5``."""
    return re.sub(r"[^a-z0-9]+", "-", config.label.lower().replace("p=", "p")).strip("-")


class ExperimentFolder:
    """The output folder of one experiment (see the module docstring).

    ``settings`` is what identifies the experiment (configurations, runs, ...): it is stored in
    ``experiment.json`` and compared on resume. ``notes`` collects what a user should be told
    (a corrupt file that will be re-run).
    """

    def __init__(self, path: str | os.PathLike[str], configs: list[TrainConfig]) -> None:
        self.path = Path(path)
        self.configs = configs
        self.notes: list[str] = []

    def config_path(self, config: TrainConfig) -> Path:
        return self.path / CONFIGS_DIR / f"{config_slug(config)}.parquet"

    @property
    def own_files(self) -> list[str]:
        """Every file (relative to the folder) this experiment writes."""
        configs = [f"{CONFIGS_DIR}/{config_slug(config)}.parquet" for config in self.configs]
        return [EXPERIMENT_FILE, EPISODES_FILE, SUMMARY_FILE, *configs]

    def prepare(self, settings: dict[str, Any], *, resume: bool, force: bool) -> None:
        """Create the folder, or check it may be used (see the module docstring)."""
        folder = self.path
        if folder.exists() and not folder.is_dir():
            raise NotADirectoryError(f"output folder {folder} is a file; choose another --out")
        if folder.is_dir() and any(folder.iterdir()):
            if force:
                self._remove_own_files()
            elif resume:
                self._check_same_experiment(settings)
            else:
                raise FileExistsError(
                    f"output folder {folder} is not empty; pass --resume to continue the "
                    "experiment in it, --force to start over, or choose another --out"
                )
        ensure_folder(folder)
        ensure_folder(folder / CONFIGS_DIR)
        document = {**settings, "files": self.own_files}
        write_atomic_text(folder / EXPERIMENT_FILE, json.dumps(document, indent=2) + "\n")

    def finished(self, runs: int) -> dict[int, pl.DataFrame]:
        """The configurations already on disk, by index; a corrupt file is noted and re-run."""
        done = {}
        for index, config in enumerate(self.configs):
            path = self.config_path(config)
            if not path.is_file():
                continue
            expected = runs * config.episodes * config.map.n_robots
            try:
                frame = pl.read_parquet(path)
                complete = frame.height == expected and frame["config"].unique().to_list() == [
                    config.label
                ]
            except Exception as error:
                complete, reason = False, f"unreadable ({type(error).__name__})"
            else:
                reason = f"{frame.height} rows where {runs} runs have {expected}"
            if complete:
                done[index] = frame
            else:
                self.notes.append(f"{path} is {reason}: re-running {config.label!r}")
        return done

    def save_config(self, config: TrainConfig, frame: pl.DataFrame) -> Path:
        return write_parquet_atomic(frame, self.config_path(config))

    def save_tables(self, table: pl.DataFrame, summary: pl.DataFrame) -> None:
        write_parquet_atomic(table, self.path / EPISODES_FILE)
        write_parquet_atomic(summary, self.path / SUMMARY_FILE)

    def _stored_settings(self) -> dict[str, Any]:
        path = self.path / EXPERIMENT_FILE
        try:
            stored = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(
                f"cannot resume in {self.path}: it holds no {EXPERIMENT_FILE}; choose another "
                "--out, or pass --force to start over there"
            ) from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ValueError(
                f"cannot resume in {self.path}: {path} is unreadable ({error}); pass --force to "
                "start over"
            ) from None
        if not isinstance(stored, dict):
            raise ValueError(
                f"cannot resume in {self.path}: {path} holds {type(stored).__name__}, not an "
                "experiment's settings; pass --force to start over"
            )
        return stored

    def _check_same_experiment(self, settings: dict[str, Any]) -> None:
        stored = self._stored_settings()
        # The most telling difference first: runs, then which configurations, then their fields.
        keys = ["runs", "labels", "configs", *(k for k in settings if k not in ("runs", "labels"))]
        for key in dict.fromkeys(keys):
            value = settings.get(key)
            if key == "versions" or key not in settings:
                continue
            if stored.get(key) != value:
                raise ValueError(
                    f"cannot resume in {self.path}: it holds a different experiment "
                    f"({_difference(key, stored.get(key), value)}); repeat the original command "
                    "with --resume, or pass --force to start over"
                )

    def _remove_own_files(self) -> None:
        """Remove what an experiment wrote into the folder (its listed files, nothing else)."""
        listed = set(self.own_files)
        try:
            stored = self._stored_settings()
        except ValueError:
            stored = {}
        files = stored.get("files")
        if isinstance(files, list):
            listed |= {name for name in files if isinstance(name, str)}
        for name in sorted(listed):
            path = (self.path / name).resolve()
            if path.parent in (self.path.resolve(), (self.path / CONFIGS_DIR).resolve()):
                path.unlink(missing_ok=True)


def _difference(key: str, there: Any, here: Any) -> str:
    if key == "configs" and isinstance(there, list) and len(there) == len(here):
        for index, (old, new) in enumerate(zip(there, here, strict=True)):
            for field, value in _flatten(new).items():
                if _flatten(old).get(field) != value:
                    name = "map content" if field.startswith("map.") else field
                    return f"configuration {index + 1}: {name} differs"
    return f"{key}: {_short(there)} there, {_short(here)} now"


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(data, dict):
        return {prefix.rstrip("."): data}
    flat: dict[str, Any] = {}
    for key, value in data.items():
        flat.update(_flatten(value, f"{prefix}{key}."))
    return flat


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 80 else text[:77] + "..."
