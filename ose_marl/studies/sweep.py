"""Sweeps: a base configuration and a grid of overrides, run as one experiment.

A sweep file (TOML) holds::

    runs = 200                      # optional; --runs overrides it

    [base]                          # any configuration, as in a --config file (or base = "x.toml")
    episodes = 100
    [base.elimination]
    start = 5

    [grid]                          # every combination of these values (a cartesian product)
    elimination.initial_threshold = [4, 8, 16, 32]
    elimination.threshold_warmup = [0, 5]

    [[points]]                      # and/or an explicit list of settings, each combined with
    learner.epsilon_schedule = "inverse"         # every combination of the grid
    [[points]]
    learner.epsilon_schedule = "exponential"
    learner.epsilon_decay = 0.9

    baselines = true                # optional (top level): add the baseline of every setting

A field is named as in the configuration, ``section.field`` (``learner.alpha``,
``elimination.connectivity``) or a training field by itself (``episodes``, ``map``). Every grid
point's configuration is built, and so checked, before anything runs: an unknown field or a bad
value is refused with its grid point.

A sweep has at most :data:`MAX_POINTS` grid points (checked before any is built), its ``runs``
at most :data:`ose_marl.running.choices.MAX_RUNS` (as ``--runs``), and every label must fit a file
name; a field is set either in ``[[points]]`` or in ``[grid]``, never in both.

Baselines: a grid point with ``elimination.enabled = false`` is the baseline of the grid points
that share all of its settings outside ``[elimination]`` (its *group*); each group is summarized
on its own, so a variant's acceleration is relative to its own group's baseline, and a group may
hold at most one baseline (with elimination off, the other elimination fields do not matter, so
two such points would be the same runs). ``baselines = true`` adds the missing baseline of every
group, placed before the group's first point.

A grid point's label, which names it in the tables and its file, is the configuration's own
(``OSE-Q(lambda) p=5``) followed by the point's other settings: ``OSE-Q(lambda) p=5
[initial_threshold=4, threshold_warmup=0]``.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ose_marl.config import EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.running.choices import MAX_RUNS
from ose_marl.running.experiments import Plan, run_experiment
from ose_marl.running.folders import check_label_file_name
from ose_marl.settings import flatten_settings, read_settings_file
from ose_marl.studies.runner import run_study
from ose_marl.studies.single import Configurations
from ose_marl.studies.sweep_command import DEFAULT_RUNS

#: The configuration sections a dotted name can start with.
SECTIONS = {"learner": LearnerConfig, "elimination": EliminationConfig}
#: What a sweep file may hold at its top level.
SWEEP_KEYS = ("runs", "base", "grid", "points", "baselines")
#: Settings that ``TrainConfig.label`` already shows, left out of the bracket of a label.
IN_CONFIG_LABEL = ("learner.algorithm", "elimination.enabled", "elimination.start")
#: Settings whose value is a table (a map as ``{name, text}``), kept whole in a grid.
KEEP_WHOLE = ("map",)
BASELINE_OVERRIDE = {"elimination.enabled": False}
#: The most grid points one sweep may have (points x grid combinations, before baselines),
#: checked before any is built: each is a configuration run ``runs`` times.
MAX_POINTS = 10_000


def field_names() -> list[str]:
    """Every settable field by its dotted name (``learner.alpha``, ``episodes``, ...)."""
    return TrainConfig.setting_names()


def apply_overrides(base: TrainConfig, overrides: Mapping[str, Any]) -> TrainConfig:
    """``base`` with each dotted-name field of ``overrides`` set: :meth:`TrainConfig.override`.

    >>> config = apply_overrides(TrainConfig(), {"elimination.initial_threshold": 8})
    >>> config.elimination.initial_threshold
    8
    """
    return base.override(overrides)


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return ",".join(_show(item) for item in value)
    return str(value)


def point_label(config: TrainConfig, overrides: Mapping[str, Any]) -> str:
    """``config.label`` and the point's settings it does not show, e.g. ``Q(lambda)
    [episodes=50]``. ``TrainConfig.label`` already names every non-default learner setting and,
    with elimination on, every non-default elimination setting."""

    def in_label(name: str) -> bool:
        section = name.partition(".")[0]
        return (
            name in IN_CONFIG_LABEL
            or section == "learner"
            or (section == "elimination" and config.elimination.enabled)
        )

    shown = [
        f"{name.rpartition('.')[2]}={_show(value)}"
        for name, value in overrides.items()
        if not in_label(name)
    ]
    return f"{config.label} [{', '.join(shown)}]" if shown else config.label


def _group_key(config: TrainConfig) -> str:
    """What a grid point shares with its baseline: every setting outside [elimination]."""
    data = config.to_dict()
    del data["elimination"]
    return repr(data)


@dataclass(frozen=True)
class GridPoint:
    """One configuration of a sweep."""

    overrides: dict[str, Any]
    """The point's settings over the base, by dotted name."""
    config: TrainConfig
    label: str
    group: int
    """Grid points of the same group share a baseline (see the module docstring)."""


@dataclass(frozen=True)
class Sweep:
    """A base configuration, its grid points (built and checked) and the default run count."""

    base: TrainConfig
    points: tuple[GridPoint, ...]
    runs: int | None = None

    @property
    def configs(self) -> list[TrainConfig]:
        return [point.config for point in self.points]

    @property
    def labels(self) -> list[str]:
        return [point.label for point in self.points]

    @property
    def groups(self) -> list[int]:
        return [point.group for point in self.points]

    def study(self) -> Configurations:
        """The sweep as a study: its grid points, labels and groups, no report of its own."""
        return Configurations(self.configs, self.labels, self.groups)


def make_sweep(
    base: TrainConfig,
    *,
    grid: Mapping[str, Sequence[Any]] | None = None,
    points: Sequence[Mapping[str, Any]] | None = None,
    baselines: bool = False,
    runs: int | None = None,
    source: str = "sweep",
) -> Sweep:
    """Every combination of ``points`` (default: one empty point) and the ``grid``'s values.

    Raises
    ------
    ValueError
        A malformed grid, an unknown field or a bad value (naming the field and the grid point),
        two grid points with the same configuration or label, or two baselines in one group.
    """
    grid = dict(grid or {})
    for name, values in grid.items():
        if not isinstance(values, (list, tuple)) or not values:
            raise ValueError(
                f"{source}: grid field {name!r} must be a non-empty list of values, got {values!r}"
            )
    points = [dict(point) for point in points] if points else [{}]
    size = len(points) * math.prod(len(values) for values in grid.values())
    if size > MAX_POINTS:
        counts = " x ".join(str(len(values)) for values in grid.values())
        raise ValueError(
            f"{source}: {size} grid points ({len(points)} point(s) x {counts or 1} grid values) "
            f"is more than the {MAX_POINTS} a sweep may have: split it into several sweeps"
        )
    for number, point in enumerate(points, start=1):
        both = [name for name in point if name in grid]
        if both:
            raise ValueError(
                f"{source}: {', '.join(both)} is set both in [[points]] (point {number}) and in "
                "[grid]: set each field in one of them"
            )
    combos = [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())]
    expanded: list[tuple[dict[str, Any], TrainConfig]] = []
    for number, overrides in enumerate(({**p, **c} for p in points for c in combos), start=1):
        try:
            config = apply_overrides(base, overrides)
        except ValueError as error:
            where = ", ".join(f"{k}={_show(v)}" for k, v in overrides.items()) or "the base"
            raise ValueError(f"{source}: grid point {number} ({where}): {error}") from None
        expanded.append((overrides, config))
    if baselines:
        expanded = _with_baselines(base, expanded)
    return Sweep(base, _grid_points(expanded, source), runs)


def _with_baselines(
    base: TrainConfig, expanded: list[tuple[dict[str, Any], TrainConfig]]
) -> list[tuple[dict[str, Any], TrainConfig]]:
    """Each group's baseline (elimination off, the base's other elimination fields) first."""
    having = {_group_key(config) for _, config in expanded if not config.elimination.enabled}
    result = []
    for overrides, config in expanded:
        key = _group_key(config)
        if key not in having:
            having.add(key)
            kept = {k: v for k, v in overrides.items() if not k.startswith("elimination.")}
            baseline = {**kept, **BASELINE_OVERRIDE}
            result.append((baseline, apply_overrides(base, baseline)))
        result.append((overrides, config))
    return result


def _grid_points(
    expanded: list[tuple[dict[str, Any], TrainConfig]], source: str
) -> tuple[GridPoint, ...]:
    groups: dict[str, int] = {}
    baselines: dict[int, int] = {}
    seen: dict[str, int] = {}
    points = []
    for number, (overrides, config) in enumerate(expanded, start=1):
        identity = repr(config.to_dict())
        if identity in seen:
            raise ValueError(
                f"{source}: grid points {seen[identity]} and {number} are the same configuration"
            )
        seen[identity] = number
        group = groups.setdefault(_group_key(config), len(groups))
        if not config.elimination.enabled:
            if group in baselines:
                raise ValueError(
                    f"{source}: grid points {baselines[group]} and {number} are both baselines "
                    "(elimination.enabled = false) of the same settings; with elimination off "
                    "the other elimination fields do not matter: sweep them on the variants only "
                    "and set baselines = true"
                )
            baselines[group] = number
        points.append(GridPoint(overrides, config, point_label(config, overrides), group))
    numbers: dict[str, int] = {}
    for number, point in enumerate(points, start=1):
        if point.label in numbers:
            raise ValueError(
                f"{source}: grid points {numbers[point.label]} and {number} have the same label "
                f"{point.label!r}"
            )
        numbers[point.label] = number
        try:
            check_label_file_name(point.label, what=f"grid point {number}'s")
        except ValueError as error:
            raise ValueError(f"{source}: {error}") from None
    return tuple(points)


def sweep_from_dict(
    data: Mapping[str, Any], *, source: str = "sweep", root: Path | None = None
) -> Sweep:
    """A sweep from a sweep file's data (see the module docstring); ``root`` resolves a
    ``base = "file.toml"`` path."""
    unknown = sorted(set(data) - set(SWEEP_KEYS))
    if unknown:
        raise ValueError(
            f"{source}: unknown key(s) {', '.join(map(repr, unknown))} (a sweep file holds "
            f"{', '.join(SWEEP_KEYS)})"
        )
    base_data = data.get("base", {})
    if isinstance(base_data, str):
        base = TrainConfig.from_file((root or Path()) / base_data)
    elif isinstance(base_data, dict):
        base = TrainConfig.from_dict(base_data, source=f"{source}: [base]")
    else:
        raise ValueError(f"{source}: base must be a table of settings or a config file's path")
    grid = data.get("grid", {})
    points = data.get("points", [])
    if not isinstance(grid, dict):
        raise ValueError(f"{source}: grid must be a table: [grid] with field = [values]")
    if not isinstance(points, list) or not all(isinstance(p, dict) for p in points):
        raise ValueError(
            f"{source}: points must be a list of tables: [[points]] with field = value"
        )
    baselines = data.get("baselines", False)
    if not isinstance(baselines, bool):
        raise ValueError(f"{source}: baselines must be true or false, got {baselines!r}")
    runs = data.get("runs")
    if runs is not None and (
        not isinstance(runs, int) or isinstance(runs, bool) or not 1 <= runs <= MAX_RUNS
    ):
        raise ValueError(
            f"{source}: runs={runs!r} is out of range: must be an integer in [1, {MAX_RUNS}] "
            "(as --runs)"
        )
    return make_sweep(
        base,
        grid=flatten_settings(grid, keep=KEEP_WHOLE),
        points=[flatten_settings(point, keep=KEEP_WHOLE) for point in points],
        baselines=baselines,
        runs=runs,
        source=source,
    )


def read_sweep(path: str | os.PathLike[str]) -> Sweep:
    """A sweep file (TOML), every grid point built and checked."""
    path = Path(path)
    source = f"sweep file {path}"
    data = read_settings_file(path, source=source)
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a table of settings, got {type(data).__name__}")
    return sweep_from_dict(data, source=source, root=path.parent)


def run_sweep(sweep: Sweep, runs: int | None = None, **options: Any):
    """Every grid point ``runs`` times (default: the sweep's, else 20), each group summarized
    with its own baseline, through the study runner
    (:func:`ose_marl.studies.runner.run_study`); ``options`` go to it (``out``, ``backend``,
    ``resume``, ``statistics``, ``record``, ...). Without ``out``, in memory only
    (:func:`ose_marl.running.experiments.run_experiment`). Returns the experiment's result."""
    runs = runs if runs is not None else (sweep.runs or DEFAULT_RUNS)
    if options.get("out") is None:
        if options.pop("record", None) is not None:
            raise ValueError("record needs an output folder (out)")
        options.pop("out", None)
        return run_experiment(Plan(sweep.configs, sweep.labels, sweep.groups), runs, **options)
    return run_study(sweep.study(), runs, **options).experiment
