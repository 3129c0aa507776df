"""The checks of :func:`~ose_marl.running.experiments.run_experiment`'s arguments, each refusing
a bad one by name before anything runs or touches the disk: the keyword options' types, the
configurations, and the values :func:`~ose_marl.running.experiments.check_experiment` checks
(runs, workers, engine, labels, groups and the file names the labels give)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ose_marl.config import TrainConfig
from ose_marl.evaluation.intervals import Statistics
from ose_marl.running.choices import ENGINES, MAX_RUNS
from ose_marl.running.folders import check_label_file_name, label_slug


def check_options(*, statistics, labels, groups, **switches: Any) -> None:
    """The keyword options' types, each refused naming it (what the summary and the folder would
    otherwise meet deep inside); a :class:`Statistics` checks its own ranges."""
    if statistics is not None and not isinstance(statistics, Statistics):
        raise TypeError(
            f"statistics={statistics!r} must be a Statistics "
            "(ose_marl.evaluation.intervals.Statistics(window=..., confidence=..., rel_tol=..., "
            "abs_tol=...)) or None for the defaults"
        )
    for name, value in switches.items():
        if not isinstance(value, bool):
            raise TypeError(f"{name}={value!r} must be True or False")
    for name, value in (("labels", labels), ("groups", groups)):
        if value is not None and (
            isinstance(value, (str, bytes, dict, set, frozenset)) or not hasattr(value, "__len__")
        ):
            raise TypeError(f"{name}={value!r} must be a list, one item per configuration")
    if groups is not None and not all(
        isinstance(group, int) and not isinstance(group, bool) for group in groups
    ):
        raise TypeError(f"groups={groups!r}: each group number must be an integer")


def check_configs(configs: Sequence[TrainConfig]) -> list[TrainConfig]:
    if isinstance(configs, (TrainConfig, str, bytes, dict)) or not hasattr(configs, "__iter__"):
        raise TypeError(
            f"configs must be a list of TrainConfig, got {type(configs).__name__} (wrap a single "
            "configuration in a list: [config])"
        )
    configs = list(configs)
    for index, config in enumerate(configs):
        if not isinstance(config, TrainConfig):
            raise TypeError(
                f"configs[{index}] is a {type(config).__name__}, not a TrainConfig (build it "
                "with TrainConfig(...), or TrainConfig.from_dict(...) from plain data)"
            )
    return configs


def check_arguments(
    configs: list[TrainConfig],
    labels: list[str],
    groups: Sequence[int] | None,
    runs: int,
    workers: int | None,
    engine: str,
    resume: bool,
    force: bool,
) -> None:
    if not configs:
        raise ValueError("run_experiment: no configurations given")
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise ValueError(f"runs={runs!r} is out of range: must be an integer >= 1")
    if runs > MAX_RUNS:
        raise ValueError(f"runs={runs!r} is out of range: at most {MAX_RUNS} per configuration")
    if workers is not None and (
        not isinstance(workers, int) or isinstance(workers, bool) or workers < 1
    ):
        raise ValueError(f"workers={workers!r} is out of range: must be an integer >= 1")
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ValueError(f"engine={engine!r} is unknown: must be one of {', '.join(ENGINES)}")
    if resume and force:
        raise ValueError("resume and force exclude each other: resume continues, force starts over")
    if len(labels) != len(configs) or not all(isinstance(label, str) for label in labels):
        raise ValueError(f"labels: {len(configs)} strings needed, one per configuration")
    if groups is not None and len(groups) != len(configs):
        raise ValueError(f"groups: {len(configs)} group numbers needed, one per configuration")
    repeated = sorted({label for label in labels if labels.count(label) > 1})
    if repeated:
        raise ValueError(
            f"configurations must have distinct labels (TrainConfig.label names the algorithm, "
            f"the elimination start and every non-default setting); repeated: "
            f"{', '.join(repeated)}"
        )
    slugs = [label_slug(label) for label in labels]
    clashing = sorted(
        {label for label, slug in zip(labels, slugs, strict=True) if slugs.count(slug) > 1}
    )
    if clashing:
        raise ValueError(
            f"labels {', '.join(map(repr, clashing))} give the same file name; make them differ "
            "in letters or digits"
        )
    for label in labels:
        check_label_file_name(label)
