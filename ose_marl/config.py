"""Configuration: frozen, validated dataclasses shared by the library, the CLI and the results files.

Every field carries a one-line ``help`` in its metadata; the command line builds its flags and
``--help`` from them, and results files store ``TrainConfig.to_dict()`` so a run can be repeated.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

ALGORITHMS = ("q_lambda", "sarsa_lambda")
EPSILON_SCHEDULES = ("inverse", "exponential", "constant")
TRACES = ("accumulating", "replacing")
ALGORITHM_LABELS = {"q_lambda": "Q(lambda)", "sarsa_lambda": "SARSA(lambda)"}


def _help(text: str, **kwargs: Any) -> Any:
    return field(metadata={"help": text}, **kwargs)


def _fail(owner: str, name: str, value: Any, allowed: str) -> None:
    raise ValueError(f"{owner}.{name}={value!r} is out of range: must be {allowed}")


def _check_unit(owner: str, name: str, value: float, *, open_low: bool = False) -> None:
    low_ok = value > 0 if open_low else value >= 0
    if not (isinstance(value, (int, float)) and low_ok and value <= 1):
        _fail(owner, name, value, "in (0, 1]" if open_low else "in [0, 1]")


def _check_choice(owner: str, name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        _fail(owner, name, value, "one of " + ", ".join(choices))


@dataclass(frozen=True)
class LearnerConfig:
    """One robot's tabular TD(lambda) learner (SPEC section 2)."""

    algorithm: str = _help("q_lambda (Watkins) or sarsa_lambda", default="q_lambda")
    alpha: float = _help("learning rate, in (0, 1]", default=0.3)
    gamma: float = _help("discount factor, in [0, 1]", default=0.95)
    lam: float = _help("eligibility-trace decay lambda, in [0, 1]; 0 gives one-step", default=0.5)
    epsilon0: float = _help("exploration rate of episode 1, in [0, 1]", default=0.5)
    epsilon_schedule: str = _help(
        "epsilon decay over episodes k: inverse (eps0/k), exponential (eps0*decay^(k-1)), constant",
        default="inverse",
    )
    epsilon_decay: float = _help(
        "per-episode factor of the exponential schedule, in (0, 1]", default=0.95
    )
    traces: str = _help(
        "accumulating (e += 1) or replacing (e = 1) eligibility traces", default="accumulating"
    )

    def __post_init__(self) -> None:
        owner = "learner"
        _check_choice(owner, "algorithm", self.algorithm, ALGORITHMS)
        _check_unit(owner, "alpha", self.alpha, open_low=True)
        _check_unit(owner, "gamma", self.gamma)
        _check_unit(owner, "lam", self.lam)
        _check_unit(owner, "epsilon0", self.epsilon0)
        _check_choice(owner, "epsilon_schedule", self.epsilon_schedule, EPSILON_SCHEDULES)
        _check_unit(owner, "epsilon_decay", self.epsilon_decay, open_low=True)
        _check_choice(owner, "traces", self.traces, TRACES)

    def epsilon(self, episode: int) -> float:
        """The exploration rate of episode ``episode`` (1-based)."""
        if self.epsilon_schedule == "inverse":
            return self.epsilon0 / episode
        if self.epsilon_schedule == "exponential":
            return self.epsilon0 * self.epsilon_decay ** (episode - 1)
        return self.epsilon0


@dataclass(frozen=True)
class EliminationConfig:
    """Online State Elimination (SPEC section 3).

    The paper gives no mu, I0, h: the defaults (and the inverse epsilon schedule) come from the
    calibration sweep in docs/reproduction.md (SPEC 3.8). Only I0 / mu matters, so mu stays 1.
    """

    enabled: bool = _help(
        "eliminate insignificant states (OSE); off gives the baseline", default=True
    )
    start: int = _help(
        "elimination start p: first episode after which states may be eliminated", default=5
    )
    mu: float = _help(
        "insignificance step mu added while a state stays a local minimum, > 0", default=1.0
    )
    initial_threshold: float = _help("I0 of the threshold I(k) = I0 exp(h / k), > 0", default=32.0)
    h: float = _help("h of the threshold I(k) = I0 exp(h / k), >= 0", default=0.0)
    connectivity: int = _help("grid neighbourhood of the local-minimum test: 4 or 8", default=4)

    def __post_init__(self) -> None:
        owner = "elimination"
        if not isinstance(self.enabled, bool):
            _fail(owner, "enabled", self.enabled, "true or false")
        if not isinstance(self.start, int) or isinstance(self.start, bool) or self.start < 1:
            _fail(owner, "start", self.start, "an integer >= 1")
        if not (isinstance(self.mu, (int, float)) and self.mu > 0 and math.isfinite(self.mu)):
            _fail(owner, "mu", self.mu, "> 0")
        if not (
            isinstance(self.initial_threshold, (int, float))
            and self.initial_threshold > 0
            and math.isfinite(self.initial_threshold)
        ):
            _fail(owner, "initial_threshold", self.initial_threshold, "> 0")
        if not (isinstance(self.h, (int, float)) and self.h >= 0 and math.isfinite(self.h)):
            _fail(owner, "h", self.h, ">= 0")
        if self.connectivity not in (4, 8):
            _fail(owner, "connectivity", self.connectivity, "4 or 8")

    def threshold(self, episode: int) -> float:
        """I(k) = I0 exp(h / k), paper eq. 17 as written (SPEC 3.3); nan when disabled."""
        if not self.enabled:
            return math.nan
        return self.initial_threshold * math.exp(self.h / episode)

    def active(self, episode: int) -> bool:
        """Whether the end of episode ``episode`` runs elimination (k >= p, SPEC 3.2)."""
        return self.enabled and episode >= self.start


@dataclass(frozen=True)
class TrainConfig:
    """One training run: K episodes of every robot on one map."""

    learner: LearnerConfig = field(default_factory=LearnerConfig)
    elimination: EliminationConfig = field(default_factory=EliminationConfig)
    episodes: int = _help("episodes K per run, >= 1", default=100)
    seed: int = _help("seed of the run; every robot's generator derives from it", default=0)
    map: str = _help("built-in map name, map file path, or map text", default="paper")
    max_cycles: int = _help("steps after which every live robot is truncated, >= 1", default=500)
    rewards: tuple[float, float, float] = _help(
        "rewards (move, goal, bump), paper eq. 19", default=(-1.0, 10.0, -2.0)
    )

    def __post_init__(self) -> None:
        owner = "training"
        if (
            not isinstance(self.episodes, int)
            or isinstance(self.episodes, bool)
            or self.episodes < 1
        ):
            _fail(owner, "episodes", self.episodes, "an integer >= 1")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            _fail(owner, "seed", self.seed, "an integer >= 0")
        if not isinstance(self.map, str) or not self.map.strip():
            _fail(owner, "map", self.map, "a built-in map name, a map file path or map text")
        if (
            not isinstance(self.max_cycles, int)
            or isinstance(self.max_cycles, bool)
            or self.max_cycles < 1
        ):
            _fail(owner, "max_cycles", self.max_cycles, "an integer >= 1")
        rewards = tuple(self.rewards)
        if len(rewards) != 3 or not all(
            isinstance(r, (int, float)) and math.isfinite(r) for r in rewards
        ):
            _fail(owner, "rewards", self.rewards, "three finite numbers (move, goal, bump)")
        object.__setattr__(self, "rewards", tuple(float(r) for r in rewards))

    @property
    def map_name(self) -> str:
        """A short name for the map: the built-in name, a file's stem, or ``custom``."""
        if "\n" in self.map:
            return "custom"
        return Path(self.map).stem if ("/" in self.map or self.map.endswith(".txt")) else self.map

    @property
    def run_name(self) -> str:
        """``<map>__<algorithm>__p<start>__seed<seed>``, the stem of the run's output files."""
        start = self.elimination.start if self.elimination.enabled else "none"
        return f"{self.map_name}__{self.learner.algorithm}__p{start}__seed{self.seed}"

    @property
    def label(self) -> str:
        """The paper's name of the configuration, e.g. ``OSE-Q(lambda) p=5``."""
        name = ALGORITHM_LABELS[self.learner.algorithm]
        if self.elimination.enabled:
            return f"OSE-{name} p={self.elimination.start}"
        return name

    def with_seed(self, seed: int) -> TrainConfig:
        return replace(self, seed=seed)

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["rewards"] = list(self.rewards)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "config") -> TrainConfig:
        """Build from nested plain data (a TOML or JSON config); unknown keys are errors."""
        data = dict(data)
        sections = {"learner": LearnerConfig, "elimination": EliminationConfig}
        kwargs: dict[str, Any] = {}
        for name, section_cls in sections.items():
            section = data.pop(name, {})
            if not isinstance(section, dict):
                raise ValueError(f"{source}: [{name}] must be a table of settings")
            _reject_unknown(section, section_cls, f"{source} [{name}]")
            kwargs[name] = section_cls(**section)
        _reject_unknown(data, cls, source, exclude=tuple(sections))
        if "rewards" in data:
            data["rewards"] = tuple(data["rewards"])
        return cls(**kwargs, **data)

    @classmethod
    def from_toml(cls, path: str | Path) -> TrainConfig:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(f"config file {path} does not exist") from None
        except tomllib.TOMLDecodeError as error:
            raise ValueError(f"config file {path}: invalid TOML: {error}") from None
        return cls.from_dict(data, source=f"config file {path}")


def _reject_unknown(
    data: dict[str, Any], cls: type, source: str, exclude: tuple[str, ...] = ()
) -> None:
    known = {f.name for f in fields(cls)} - set(exclude)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(
            f"{source}: unknown setting(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
        )
