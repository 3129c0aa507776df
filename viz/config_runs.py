"""An experiment's episodes table as each configuration's runs: complete, checked numpy arrays.

:func:`config_runs` turns the table (and the cells each robot eliminated, and why) into one
:class:`ConfigRuns` per configuration, refusing with one line naming the configuration any table
that does not hold every (run, episode, robot) once; the recording is built from these arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import polars as pl

from ose_marl.elimination_rules import RULES
from ose_marl.viz import paths

REQUIRED_COLUMNS = ("config", "algorithm", "elimination_start", "run", "episode", "robot")
REQUIRED_COLUMNS += ("steps", "reached_goal")


@dataclass(frozen=True)
class ConfigRuns:
    """One configuration's runs as arrays: ``R`` runs, ``K`` episodes, ``N`` robots, ``S`` cells."""

    label: str
    algorithm: str
    elimination: bool
    steps: np.ndarray  # (R, K, N) int64
    reached: np.ndarray  # (R, K, N) bool
    eliminated_at: np.ndarray  # (R, N, S) int64, the episode after which, 0 = never
    by_reason: dict[str, np.ndarray] = field(default_factory=dict)
    """Reason layer (``paths.RULE_REASON_LAYERS``) -> ``(R, N, S)`` int64: ``eliminated_at`` of
    the cells eliminated for that reason, 0 elsewhere; empty for OSE's configurations."""

    @property
    def successful(self) -> np.ndarray:
        """``(R,)`` bool: every robot reached the goal in the final episode."""
        return self.reached[:, -1, :].all(axis=1)


def _check_columns(table: pl.DataFrame) -> None:
    missing = [name for name in REQUIRED_COLUMNS if name not in table.columns]
    if missing:
        raise ValueError(
            f"record_experiment: the table lacks column(s) {', '.join(missing)}; pass the "
            "experiment's episodes table (columns of ose_marl.tables.EXPERIMENT_SCHEMA)"
        )


def _is_grid(run: np.ndarray, episode: np.ndarray, robot: np.ndarray) -> bool:
    """Whether ``(R, K, N)`` arrays of rows sorted by (run, episode, robot) hold every
    combination exactly once."""
    return bool(
        (run == run[:, :1, :1]).all()
        and (episode == episode[:1, :, :1]).all()
        and (robot == np.arange(robot.shape[2])).all()
        and (np.diff(run[:, 0, 0]) > 0).all()
        and (np.diff(episode[0, :, 0]) > 0).all()
    )


def _sorted_columns(
    table: pl.DataFrame, labels: list[str], agents: tuple[str, ...]
) -> dict[str, np.ndarray]:
    """The columns the recording needs as numpy arrays, rows sorted by (config in ``labels``
    order, run, episode, robot in ``agents`` order); configuration and robot as their index."""
    columns = {
        "config": table["config"].cast(pl.Enum(labels)).to_physical().to_numpy(),
        "robot": table["robot"].cast(pl.Enum(list(agents))).to_physical().to_numpy(),
        "run": table["run"].to_numpy(),
        "episode": table["episode"].to_numpy(),
        "steps": table["steps"].cast(pl.Int64).to_numpy(),
        "reached": table["reached_goal"].cast(pl.Boolean).to_numpy(),
    }
    # One int64 key in sort order; the runner's tables come sorted, and then nothing moves.
    key = columns["config"].astype(np.int64)
    for name, size in (("run", None), ("episode", None), ("robot", len(agents))):
        values = columns[name].astype(np.int64)
        key = key * (size or int(values.max(initial=0)) + 1) + values
    if not (np.diff(key) > 0).all():
        order = np.argsort(key, kind="stable")
        columns = {name: values[order] for name, values in columns.items()}
    return columns


#: The ``eliminated_by`` code behind each reason layer (the rules' registry).
REASON_CODES = {rule.layer: rule.code for rule in RULES}


def by_reason(
    eliminated_at: np.ndarray, eliminated_by: np.ndarray, rule: str
) -> dict[str, np.ndarray]:
    """Reason layer -> ``(R, N, S)``: ``eliminated_at`` where ``eliminated_by`` names that reason,
    0 elsewhere (a state enters E once, for one reason, and stays), for the layers of ``rule``."""
    return {
        layer: np.where(eliminated_by == REASON_CODES[layer], eliminated_at, 0)
        for layer in paths.RULE_REASON_LAYERS[rule]
    }


def _check_reasons(
    labels: list[str],
    rules: dict[str, str] | None,
    eliminated_by: dict[str, np.ndarray] | None,
) -> dict[str, str]:
    """label -> rule for every configuration (``ose`` unless ``rules`` says otherwise)."""
    rules = dict(rules or {})
    unknown = sorted(set(rules) - set(labels))
    if unknown:
        raise ValueError(f"record_experiment: rules names unknown configuration(s) {unknown}")
    bad = {label: rule for label, rule in rules.items() if rule not in paths.RULE_REASON_LAYERS}
    if bad:
        raise ValueError(
            f"record_experiment: rules {bad}: each must be one of "
            f"{', '.join(paths.RULE_REASON_LAYERS)}"
        )
    needed = [label for label, rule in rules.items() if paths.RULE_REASON_LAYERS[rule]]
    missing = [label for label in needed if label not in (eliminated_by or {})]
    if missing:
        raise ValueError(
            f"record_experiment: eliminated_by lacks {missing}, whose rule has reason layers; pass "
            "the experiment's eliminated_by (run it with keep_eliminations)"
        )
    return {label: rules.get(label, "ose") for label in labels}


def config_runs(
    table: pl.DataFrame,
    agents: tuple[str, ...],
    eliminated_at: dict[str, np.ndarray],
    n_cells: int,
    *,
    eliminated_by: dict[str, np.ndarray] | None = None,
    rules: dict[str, str] | None = None,
) -> list[ConfigRuns]:
    """Each configuration's rows of ``table`` (in table order) as complete arrays.

    ValueError naming the configuration when its rows are not every (run, episode, robot) once,
    when ``eliminated_at`` lacks it or has another shape than ``(runs, robots, H*W)``, or holds an
    episode outside ``0..K``; when ``rules`` (label -> ``EliminationConfig.rule``, ``ose`` for the
    ones it leaves out) names a rule that fills dead ends and ``eliminated_by`` (label -> ``(runs,
    robots, H*W)`` reason codes, ``ose_marl.learning.rules.dead_end``) lacks it or has another
    shape.
    """
    _check_columns(table)
    firsts = table.select("config", "algorithm", "elimination_start").unique(
        "config", keep="first", maintain_order=True
    )
    labels = firsts["config"].to_list()
    unknown = sorted(set(eliminated_at) - set(labels))
    missing = [label for label in labels if label not in eliminated_at]
    if missing or unknown:
        raise ValueError(
            f"record_experiment: eliminated_at must have one entry per configuration of the table; "
            f"missing {missing or 'none'}, unknown {unknown or 'none'}"
        )
    strays = set(table["robot"].unique().to_list()) - set(agents)
    if strays:
        raise ValueError(
            f"record_experiment: robots {sorted(strays)} of the table are not in agents {agents}"
        )
    rule_of = _check_reasons(labels, rules, eliminated_by)
    columns = _sorted_columns(table, labels, agents)
    bounds = np.searchsorted(columns["config"], np.arange(len(labels) + 1))
    n_robots = len(agents)
    result = []
    for index, (label, algorithm, start) in enumerate(firsts.iter_rows()):
        rows = slice(bounds[index], bounds[index + 1])
        n_rows = rows.stop - rows.start
        n_runs = int(np.count_nonzero(np.diff(columns["run"][rows]))) + 1  # sorted by run
        n_episodes = n_rows // (n_runs * n_robots)
        shape = (n_runs, n_episodes, n_robots)
        if n_rows != n_runs * n_episodes * n_robots or not _is_grid(
            *(columns[name][rows].reshape(shape) for name in ("run", "episode", "robot"))
        ):
            raise ValueError(
                f"record_experiment: configuration {label!r} does not have exactly one row per "
                f"(run, episode, robot) ({n_rows} rows for {n_runs} runs x {n_episodes} "
                f"episodes x {n_robots} robots); pass the complete episodes table"
            )
        at = np.asarray(eliminated_at[label], dtype=np.int64)
        if at.shape != (n_runs, n_robots, n_cells):
            raise ValueError(
                f"record_experiment: eliminated_at[{label!r}] has shape {at.shape}, expected "
                f"(runs, robots, H*W) = {(n_runs, n_robots, n_cells)}"
            )
        if at.size and (at.min() < 0 or at.max() > n_episodes):
            raise ValueError(
                f"record_experiment: eliminated_at[{label!r}] holds episodes outside "
                f"0..{n_episodes} (0 means never eliminated)"
            )
        reasons = {}
        if paths.RULE_REASON_LAYERS[rule_of[label]]:
            assert eliminated_by is not None  # _check_reasons
            codes = np.asarray(eliminated_by[label])
            if codes.shape != at.shape:
                raise ValueError(
                    f"record_experiment: eliminated_by[{label!r}] has shape {codes.shape}, "
                    f"expected (runs, robots, H*W) = {at.shape}"
                )
            reasons = by_reason(at, codes, rule_of[label])
        result.append(
            ConfigRuns(
                label=label,
                algorithm=algorithm,
                elimination=start is not None,
                steps=columns["steps"][rows].reshape(shape),
                reached=columns["reached"][rows].reshape(shape),
                eliminated_at=at,
                by_reason=reasons,
            )
        )
    return result
