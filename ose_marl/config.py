"""Configuration: frozen, validated dataclasses shared by the library, the CLI and results files.

Every field carries a one-line ``help`` in its metadata; the command line builds its flags and
``--help`` from them, and results files store ``TrainConfig.to_dict()`` so a run can be repeated.
A field's metadata may also name the paper's symbol (``paper``), which the CLI offers as an alias
(``--h`` for ``threshold_warmup``).

Values are checked strictly, for library callers and config files alike: a number field refuses
a bool or a string, an integer field refuses ``4.0``, and every number has bounds where it stops
making sense (said in the message), so a mistake fails here with one line naming the field rather
than deep inside a compiled kernel.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ose_marl.elimination_rules import RULE_CHOICES, rules_of
from ose_marl.settings import (
    SettingError,
    changed_fields,
    check_choice,
    check_number,
    check_rewards,
    check_type,
    described_field,
    dotted_names,
    map_from_dict,
    nested_sections,
    out_of_range,
    read_settings_file,
    refuse_unread,
    reject_unknown,
    run_name,
    split_setting,
    with_nested,
)

if TYPE_CHECKING:
    from ose_marl.envs.maps import GridMap

#: A field with its help text (and the paper's symbol, and when ``to_dict`` writes it).
_field = described_field

#: Algorithm codes and their names in tables and figures (one home for both).
ALGORITHMS: dict[str, str] = {"q_lambda": "Q(lambda)", "sarsa_lambda": "SARSA(lambda)"}
EPSILON_SCHEDULES = ("inverse", "exponential", "constant")
TRACES = ("accumulating", "replacing")
#: The readings of OSE's ambiguous points (docs/semantics.md#ose); the first of each is the decision
#: of docs/semantics.md#ose-readings.
COUNTER_RULES = ("all", "visited")
MINIMUM_RULES = ("strict", "non-strict")
ELIMINATED_NEIGHBOUR_RULES = ("keep", "exclude")
THRESHOLD_SCHEDULES = ("eq17", "figure3")
#: Elimination rules (docs/semantics.md#elimination-rules): of :mod:`ose_marl.elimination_rules`.
ELIMINATION_RULES = RULE_CHOICES  # or several joined by + in the registry's order
#: When dead-end filling runs (docs/semantics.md#filling).
FILL_TIMINGS = ("episode", "step")

#: Largest seed: run i uses ``seed + i`` and every seed must fit a signed 64-bit integer.
MAX_SEED = 2**62
#: Bounds past which a value only overflows or runs forever; they are far beyond any use.
MAX_EPISODES = 1_000_000
MAX_CYCLES = 10_000_000
MAX_REWARD = 1e6
MAX_THRESHOLD = 1e9
#: exp(h / k) overflows a float64 past h = 709; far below that the threshold is already "never".
MAX_THRESHOLD_WARMUP = 100.0
#: Largest closed_after k: a move is tried at most once per step; far beyond any use.
MAX_CLOSED_AFTER = MAX_CYCLES
MAX_EXPLORATION_BONUS = MAX_REWARD  # the largest count bonus beta: beyond any reward scale


@dataclass(frozen=True)
class LearnerConfig:
    """One robot's tabular TD(lambda) learner (docs/semantics.md#learners)."""

    algorithm: str = _field("q_lambda (Watkins) or sarsa_lambda", default="q_lambda")
    alpha: float = _field("learning rate, in (0, 1]", default=0.3)
    gamma: float = _field("discount factor, in [0, 1]", default=0.95)
    trace_decay: float = _field(
        "eligibility-trace decay lambda, in [0, 1]; 0 gives one-step", paper="lambda", default=0.5
    )
    epsilon0: float = _field("exploration rate of episode 1, in [0, 1]", default=0.5)
    epsilon_schedule: str = _field(
        "epsilon decay over episodes k: inverse (eps0/k), exponential (eps0*decay^(k-1)), constant",
        default="inverse",
    )
    epsilon_decay: float = _field(
        "per-episode factor of the exponential schedule, in (0, 1]", default=0.95
    )
    traces: str = _field(
        "accumulating (e += 1) or replacing (e = 1) eligibility traces", default="accumulating"
    )
    trace_cutoff: float = _field(
        "a (state, action) pair leaves the eligibility trace once its trace decays below this, "
        "in [0, 1]; 0 keeps every pair (docs/scaling.md)",
        default=1e-6,
    )
    exploration_bonus: float = _field(
        "count bonus beta >= 0: the TD update sees reward + beta / sqrt(n(s, a)), n counting "
        "this choice (docs/semantics.md#exploration-bonus); 0 is off",
        default=0.0,
    )
    """MBIE-EB's form (Strehl and Littman 2008). The environment's rewards and every reported
    return stay the true ones: only the update sees the bonus."""

    def __post_init__(self) -> None:
        owner = "learner"
        check_choice(owner, "algorithm", self.algorithm, tuple(ALGORITHMS))
        check_number(owner, "alpha", self.alpha, low=0, high=1, open_low=True)
        check_number(owner, "gamma", self.gamma, low=0, high=1)
        check_number(owner, "trace_decay", self.trace_decay, low=0, high=1)
        check_number(owner, "epsilon0", self.epsilon0, low=0, high=1)
        check_choice(owner, "epsilon_schedule", self.epsilon_schedule, EPSILON_SCHEDULES)
        check_number(owner, "epsilon_decay", self.epsilon_decay, low=0, high=1, open_low=True)
        check_choice(owner, "traces", self.traces, TRACES)
        check_number(owner, "trace_cutoff", self.trace_cutoff, low=0, high=1)
        check_number(
            owner, "exploration_bonus", self.exploration_bonus, low=0, high=MAX_EXPLORATION_BONUS
        )

    def epsilon(self, episode: int) -> float:
        """The exploration rate of episode ``episode`` (1-based)."""
        if self.epsilon_schedule == "inverse":
            return self.epsilon0 / episode
        if self.epsilon_schedule == "exponential":
            return self.epsilon0 * self.epsilon_decay ** (episode - 1)
        return self.epsilon0


@dataclass(frozen=True)
class PathBoundConfig:
    """Path-bound elimination's own settings (docs/semantics.md#path-bound): a table
    ``[elimination.path_bound]`` in a file, ``elimination.path_bound.<field>`` by dotted name,
    ``--path-bound-<field>`` on the command line. Its known-closed moves are dead-end filling's
    (docs/semantics.md#known-closed), with a k and a guard of its own."""

    closed_after: int = _field(
        "path-bound elimination: failed tries k after which a move is known closed, >= 1 "
        "(docs/semantics.md#known-closed)",
        default=3,
    )
    visited_guard: bool = _field(
        "path-bound elimination: a failed move into a cell the robot has stood on is never taken "
        "for a wall (docs/semantics.md#known-closed)",
        default=True,
    )
    slack: int = _field(
        "path-bound elimination: steps beyond the bound L that a way may take; a state goes when "
        "every walk from the start to a goal through it is longer than L + slack, >= 0",
        default=0,
    )
    timing: str = _field(
        "path-bound elimination runs after every episode (episode) or after every step as well "
        "(step)",
        default="episode",
    )

    def __post_init__(self) -> None:
        owner = "elimination.path_bound"
        check_number(
            owner, "closed_after", self.closed_after, kind=int, low=1, high=MAX_CLOSED_AFTER
        )
        check_type(owner, "visited_guard", self.visited_guard, bool)
        check_number(owner, "slack", self.slack, kind=int, low=0, high=MAX_CYCLES)
        check_choice(owner, "timing", self.timing, FILL_TIMINGS)


def _uses_path_bound_section(elimination: EliminationConfig) -> bool:
    return (
        "path_bound" in elimination.rule.split("+") or elimination.path_bound != PathBoundConfig()
    )


@dataclass(frozen=True)
class EliminationConfig:
    """Online State Elimination (docs/semantics.md#ose).

    The paper gives no mu, I0, h: the defaults (and the inverse epsilon schedule) come from the
    calibration sweep in docs/reproduction.md (docs/semantics.md#ose-parameters). Only I0 / mu
    matters, so mu stays 1.
    """

    enabled: bool = _field(
        "eliminate insignificant states (OSE); off gives the baseline", default=True
    )
    start: int = _field(
        "elimination start p: first episode after which states may be eliminated, >= 1",
        paper="p",
        default=5,
    )
    insignificance_step: float = _field(
        "insignificance step mu added while a state stays a local minimum, > 0",
        paper="mu",
        default=1.0,
    )
    initial_threshold: float = _field(
        "I0 of the threshold I(k) = I0 exp(h / k), > 0", paper="I0", default=32.0
    )
    threshold_warmup: float = _field(
        "h of the threshold I(k) = I0 exp(h / k): how much higher it is in early episodes, >= 0",
        paper="h",
        default=0.0,
    )
    connectivity: int = _field("grid neighbourhood of the local-minimum test: 4 or 8", default=4)
    counters: str = _field(
        "which counters a sweep advances: all (every non-eliminated local minimum, "
        "docs/semantics.md#ose-sweep) or "
        "visited (only states visited in the episode; the others reset to 0)",
        default="all",
    )
    """The paper: "insignificance factor iota(s) is also updated ... every time it visits a state"
    (section 4, before eq. 15). ``all`` reads eq. 15 as a sweep over S; ``visited`` reads the
    sentence literally."""
    minimum: str = _field(
        "local-minimum test: strict (V(s) < V(n) for every neighbour, "
        "docs/semantics.md#ose-sweep) or non-strict "
        "(V(s) <= V(n), Definition 2)",
        default="strict",
    )
    """The paper, Definition 2: "the function has a local minimum point at x* if f(x*) <= f(x)
    for all x in X within distance epsilon of x*". ``strict`` keeps flat unvisited regions
    (all V = 0) from being minima."""
    eliminated_neighbours: str = _field(
        "eliminated states in the minimum test: keep (compared with their frozen value, "
        "docs/semantics.md#eliminated-neighbours) "
        "or exclude (left out; known to cascade)",
        default="keep",
    )
    """The paper, eq. 16: "S_{k+1} <- S_k ∩ S_min^k ... agent reduce its Q table to only the new
    state space": ``exclude`` reads a reduced table as one whose eliminated states no longer
    take part in any comparison."""
    threshold_schedule: str = _field(
        "I(k): eq17 (I0 exp(h / k), docs/semantics.md#threshold) or figure3 (the pseudo-code's I "
        "<- I exp(h / k), "
        "compounded once per sweep)",
        default="eq17",
    )
    """The paper, eq. 17: "I(t) = I0 e^{h/k}"; Figure 3: "I <- I e^{h/k}" inside the sweep. With
    ``figure3`` I(k) = I0 exp(h (1/p + ... + 1/k)), compounded at each sweep from p on."""
    protect_starts: bool = _field("never eliminate a robot's own start cell", default=False)
    """Not in the paper, which protects nothing: the paper's failures ("some important states
    were also eliminated", section 6) include robots whose start is walled in; protecting the
    start tests that reading of "important"."""
    rule: str = _field(
        "why a state is eliminated: ose (values, docs/semantics.md#ose, the paper's), dead_end "
        "(the robot's "
        "own failed moves, docs/semantics.md#dead-end-filling), path_bound (its shortest "
        "successful walk, docs/semantics.md#path-bound), or several joined by + in that order "
        "(ose+dead_end: either)",
        default="ose",
    )
    """``dead_end`` and ``path_bound`` ignore OSE's start p, counters and threshold: they run
    from episode 1 on (path-bound elimination once the robot has reached a goal)."""
    closed_after: int = _field(
        "dead-end filling: failed tries k after which a move is known closed, >= 1 "
        "(docs/semantics.md#known-closed)",
        default=3,
    )
    timing: str = _field(
        "dead-end filling runs after every episode (episode) or after every step as well (step)",
        default="episode",
    )
    """With ``step`` the cell the robot stands on is protected (docs/semantics.md#dead-end); the
    fill runs once
    more after the episode, when the robot has left the grid and its last cell is no longer."""
    visited_guard: bool = _field(
        "dead-end filling: a failed move into a cell the robot has stood on is never taken for a "
        "wall (another robot was there, docs/semantics.md#known-closed)",
        default=True,
    )
    protect_best_walk: bool = _field(
        "no rule eliminates a cell of the robot's best walk, the first walk of its fewest steps "
        "from its start to a goal (docs/semantics.md#best-walk)",
        default=False,
        written=lambda elimination: elimination.protect_best_walk,
    )
    path_bound: PathBoundConfig = _field(
        "path-bound elimination's own settings (docs/semantics.md#path-bound), "
        "elimination.path_bound.<field>",
        default_factory=PathBoundConfig,
        written=_uses_path_bound_section,
    )

    def __post_init__(self) -> None:
        owner = "elimination"
        check_type(owner, "enabled", self.enabled, bool)
        check_number(owner, "start", self.start, kind=int, low=1, high=MAX_EPISODES)
        check_number(
            owner, "insignificance_step", self.insignificance_step, low=0, high=1e9, open_low=True
        )
        check_number(
            owner,
            "initial_threshold",
            self.initial_threshold,
            low=0,
            high=MAX_THRESHOLD,
            open_low=True,
        )
        check_number(
            owner, "threshold_warmup", self.threshold_warmup, low=0, high=MAX_THRESHOLD_WARMUP
        )
        check_type(owner, "connectivity", self.connectivity, int)
        if self.connectivity not in (4, 8):
            out_of_range(owner, "connectivity", self.connectivity, "4 or 8")
        check_choice(owner, "counters", self.counters, COUNTER_RULES)
        check_choice(owner, "minimum", self.minimum, MINIMUM_RULES)
        check_choice(
            owner, "eliminated_neighbours", self.eliminated_neighbours, ELIMINATED_NEIGHBOUR_RULES
        )
        check_choice(owner, "threshold_schedule", self.threshold_schedule, THRESHOLD_SCHEDULES)
        check_type(owner, "protect_starts", self.protect_starts, bool)
        check_choice(owner, "rule", self.rule, ELIMINATION_RULES)
        check_number(
            owner, "closed_after", self.closed_after, kind=int, low=1, high=MAX_CLOSED_AFTER
        )
        check_choice(owner, "timing", self.timing, FILL_TIMINGS)
        check_type(owner, "visited_guard", self.visited_guard, bool)
        check_type(owner, "protect_best_walk", self.protect_best_walk, bool)
        if not isinstance(self.path_bound, PathBoundConfig):
            raise ValueError(
                f"{owner}.path_bound={self.path_bound!r} has the wrong type "
                f"{type(self.path_bound).__name__}: must be a PathBoundConfig (in a file, a table "
                "[elimination.path_bound])"
            )
        if self.enabled:  # a baseline keeps its variant's settings: it runs no rule
            refuse_unread(self)

    @property
    def rules(self) -> tuple[str, ...]:
        """The names of the rules that run, in the registry's order; none when elimination is
        off."""
        return tuple(rule.name for rule in rules_of(self.rule)) if self.enabled else ()

    @property
    def uses_ose(self) -> bool:
        """Whether OSE's value-based sweep (docs/semantics.md#ose) runs at all."""
        return "ose" in self.rules

    @property
    def fills_dead_ends(self) -> bool:
        """Whether dead-end filling (docs/semantics.md#dead-end-filling) runs."""
        return "dead_end" in self.rules

    @property
    def bounds_paths(self) -> bool:
        """Whether path-bound elimination (docs/semantics.md#path-bound) runs."""
        return "path_bound" in self.rules

    @property
    def tracks_walk(self) -> bool:
        """Whether each robot keeps its walks and its best walk (docs/semantics.md#best-walk):
        for path-bound elimination, or to protect the best walk from the rules that run."""
        return self.bounds_paths or (self.enabled and self.protect_best_walk)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data, a nested section as a table; a field with a ``written`` test in
        its metadata only when it passes (see :func:`ose_marl.settings.described_field`)."""
        data: dict[str, Any] = {}
        for item in fields(self):
            written = item.metadata.get("written")
            if written is not None and not written(self):
                continue
            value = getattr(self, item.name)
            data[item.name] = asdict(value) if is_dataclass(value) else value
        return data

    def threshold(self, episode: int) -> float:
        """I(k): eq. 17 as written, I0 exp(h / k) (docs/semantics.md#threshold), or with
        ``threshold_schedule =
        "figure3"`` I0 exp(h (1/p + ... + 1/k)) (before the first sweep, I0); nan without OSE's
        sweep (disabled, or ``rule = "dead_end"``)."""
        if not self.uses_ose:
            return math.nan
        if self.threshold_schedule == "eq17":
            exponent = self.threshold_warmup / episode
        else:
            exponent = self.threshold_warmup * math.fsum(
                1.0 / k for k in range(self.start, episode + 1)
            )
        return self.initial_threshold * math.exp(exponent)

    def active(self, episode: int) -> bool:
        """Whether the end of episode ``episode`` runs OSE's sweep (k >= p,
        docs/semantics.md#ose-sweep); dead-end
        filling does not wait for p (docs/semantics.md#filling)."""
        return self.uses_ose and episode >= self.start


@dataclass(frozen=True)
class TrainConfig:
    """One training run: K episodes of every robot on one map.

    ``map`` is given as a built-in name, a map file path, map text or a ``GridMap`` and is
    resolved here, once: every later use (the env, the engine, names, results files) takes this
    ``GridMap``. The map's content, not where it came from, is part of the run's identity.
    """

    learner: LearnerConfig = field(default_factory=LearnerConfig)
    elimination: EliminationConfig = field(default_factory=EliminationConfig)
    episodes: int = _field("episodes K per run, >= 1", default=100)
    seed: int = _field("seed of the run; every robot's generator derives from it", default=0)
    map: GridMap = _field(
        "built-in map name, generated map name, map file path, or map text", default="paper"
    )
    max_cycles: int = _field("steps after which every live robot is truncated, >= 1", default=500)
    rewards: tuple[float, float, float] = _field(
        "rewards (move, goal, bump), paper eq. 19", default=(-1.0, 10.0, -2.0)
    )

    def __post_init__(self) -> None:
        # Imported here, not at the top: the command line reads the fields and their defaults
        # (its --help) without loading the world's numpy and PettingZoo.
        from ose_marl.envs.maps import GridMap, load_map

        owner = "training"
        for name, section in (("learner", LearnerConfig), ("elimination", EliminationConfig)):
            if not isinstance(getattr(self, name), section):
                raise ValueError(f"training.{name} must be a {section.__name__}")
        check_number(owner, "episodes", self.episodes, kind=int, low=1, high=MAX_EPISODES)
        check_number(owner, "seed", self.seed, kind=int, low=0, high=MAX_SEED)
        check_number(owner, "max_cycles", self.max_cycles, kind=int, low=1, high=MAX_CYCLES)
        if not isinstance(self.map, GridMap):
            if not isinstance(self.map, (str, os.PathLike)) or not str(self.map).strip():
                out_of_range(owner, "map", self.map, "a map name, a map file path or map text")
            try:
                object.__setattr__(self, "map", load_map(self.map))
            except OSError as error:  # a path the system refuses to look at (too long, say)
                out_of_range(owner, "map", self.map, f"a readable map file ({error.strerror})")
        object.__setattr__(self, "rewards", check_rewards(owner, self.rewards, MAX_REWARD))

    @property
    def run_name(self) -> str:
        """``<map>__<algorithm>__p<start>__seed<seed>``, the stem of the run's output files; the
        other rules (each rule's part from the registry, :mod:`ose_marl.elimination_rules`),
        the protection of the best walk and a count bonus are named too, e.g.
        ``..__deadend-k3-step__bonus1__..``, ``..__pathbound-k3-slack2-bestwalk__..``, and so is
        every other setting that differs from the defaults, by its field name, before the seed:
        ``paper__q_lambda__p5__episodes=40__alpha=0.2__seed3``. Distinct runs get distinct names.
        In a name longer than :data:`ose_marl.settings.MAX_RUN_NAME` bytes a map name too long to
        leave room for the settings is cut and followed by 12 hex digits of the map's digest, and if
        it is still too long those settings are named by 12 hex digits of a digest of them
        (``settings-<digest>``)."""
        return run_name(self)

    @property
    def label(self) -> str:
        """The paper's name of the configuration, e.g. ``OSE-Q(lambda) p=5``, followed by every
        learner or OSE setting that differs from the defaults, e.g. ``OSE-Q(lambda) p=5 [I0=8,
        counters=visited]``: distinct configurations get distinct labels. The other rules are
        named by their label in the registry, joined by ``+``: ``DeadEnd-Q(lambda)`` (no p: it
        does not wait for one), ``OSE+DeadEnd-Q(lambda) p=5``, ``PathBound-Q(lambda)
        [path_bound.slack=2]``."""
        name = ALGORITHMS[self.learner.algorithm]
        changed = changed_fields(self.learner, LearnerConfig(), skip=("algorithm",))
        elimination = self.elimination
        if elimination.enabled:
            skip = ("enabled", "start", "rule")
            rules = rules_of(elimination.rule)
            suffix = "".join(rule.label_suffix(elimination) for rule in rules)
            name = f"{'+'.join(rule.label for rule in rules)}-{name}{suffix}"
            changed += changed_fields(elimination, EliminationConfig(), skip=skip)
        return f"{name} [{', '.join(changed)}]" if changed else name

    @property
    def baseline_label(self) -> str:
        """The label of this configuration's baseline: the same learner without elimination."""
        return replace(self, elimination=replace(self.elimination, enabled=False)).label

    def with_seed(self, seed: int) -> TrainConfig:
        return replace(self, seed=seed)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data; the map as its name and full text, so it is its content."""
        return {
            "learner": asdict(self.learner),
            "elimination": self.elimination.to_dict(),
            "episodes": self.episodes,
            "seed": self.seed,
            "map": {"name": self.map.name, "text": self.map.to_text()},
            "max_cycles": self.max_cycles,
            "rewards": list(self.rewards),
        }

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], *, source: str = "config", within: str = ""
    ) -> TrainConfig:
        """Build from nested plain data (a TOML or JSON config); unknown keys are errors.

        ``map`` is a string (name, path or text) or ``{"name": ..., "text": ...}`` as
        :meth:`to_dict` writes it. A value refused is named by its key as the data spells it
        (``episodes``, ``learner.alpha``), after ``within`` (where the data sits in its file:
        ``config.`` in a run's JSON).
        """
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a table of settings, got {type(data).__name__}")
        data = dict(data)
        sections = {"learner": LearnerConfig, "elimination": EliminationConfig}
        kwargs: dict[str, Any] = {}
        try:
            for name, section_cls in sections.items():
                section = data.pop(name, {})
                if not isinstance(section, dict):
                    raise ValueError(f"[{name}] must be a table of settings")
                reject_unknown(section, section_cls, f"[{name}]")
                built = nested_sections(section, section_cls, name, NESTED_SECTIONS)
                kwargs[name] = section_cls(**built)
            reject_unknown(data, cls, "", exclude=tuple(sections))
            if isinstance(data.get("map"), dict):
                data["map"] = map_from_dict(data["map"])
            if isinstance(data.get("rewards"), list):
                data["rewards"] = tuple(data["rewards"])
            return cls(**kwargs, **data)
        except SettingError as error:
            raise ValueError(f"{source}: {error.named(within + error.setting)}") from None
        except ValueError as error:
            raise ValueError(f"{source}: {error}") from None

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> TrainConfig:
        """A configuration from a TOML file, or a JSON file (a run's ``.json`` included).

        A run's JSON, as ``ose-marl train`` writes it, holds the config under ``"config"``
        beside versions and paths; that part is taken.
        """
        source = f"config file {Path(path)}"
        data = read_settings_file(path, source=source)
        if isinstance(data, dict) and isinstance(data.get("config"), dict):
            return cls.from_dict(data["config"], source=source, within="config.")
        return cls.from_dict(data, source=source)

    @staticmethod
    def setting_names() -> list[str]:
        """Every field :meth:`override` takes, by its dotted name (``learner.alpha``, ...,
        ``episodes``, ``map``)."""
        training = [item.name for item in fields(TrainConfig) if item.name not in _SECTIONS]
        return dotted_names(_SECTIONS, NESTED_SECTIONS, training)

    def override(self, overrides: Mapping[str, Any]) -> TrainConfig:
        """This configuration with each field of ``overrides`` set, by its dotted name
        (``"learner.algorithm"``, ``"elimination.initial_threshold"``, or a training field by
        itself: ``"episodes"``, ``"map"``), every value checked by its section's own checks.

        The one way to vary a configuration: the command line's flags, sweep grids, the
        studies' readings and variants all go through it.

        >>> config = TrainConfig().override({"elimination.initial_threshold": 16, "episodes": 50})
        >>> config.elimination.initial_threshold, config.episodes
        (16, 50)

        Raises
        ------
        ValueError
            An unknown field (naming its section and listing the section's fields) or a value
            its field refuses (naming the dotted field).
        """
        if not isinstance(overrides, Mapping):
            raise ValueError(
                f"overrides must be a mapping of dotted field names to values, got "
                f"{type(overrides).__name__}"
            )
        given: dict[str, dict[str, Any]] = {name: {} for name in _SECTIONS}
        training: dict[str, Any] = {}
        for name, value in overrides.items():
            section, field_name = _split_setting(name)
            if section is None:
                if field_name == "map" and isinstance(value, dict):
                    value = map_from_dict(value)
                training[field_name] = value
            else:
                given[section][field_name] = value
        sections = {
            name: replace(getattr(self, name), **with_nested(getattr(self, name), values))
            if values
            else getattr(self, name)
            for name, values in given.items()
        }
        if not training and all(sections[name] is getattr(self, name) for name in sections):
            return self
        return replace(self, **sections, **training)


#: The sections of a configuration, by the first part of a dotted field name.
_SECTIONS: dict[str, type] = {"learner": LearnerConfig, "elimination": EliminationConfig}
#: The sections nested in a section, by (section, field): a rule's own settings, named
#: ``elimination.path_bound.slack`` (the command line's flags, ``--path-bound-slack``, too).
NESTED_SECTIONS: dict[tuple[str, str], type] = {("elimination", "path_bound"): PathBoundConfig}


def _split_setting(name: Any) -> tuple[str | None, str]:
    """A dotted setting's (section, field) (:func:`ose_marl.settings.split_setting`)."""
    training = [item.name for item in fields(TrainConfig) if item.name not in _SECTIONS]
    return split_setting(name, _SECTIONS, NESTED_SECTIONS, training, TrainConfig.setting_names())
