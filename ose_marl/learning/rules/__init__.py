"""The elimination rules, one module each, as compiled kernels that both engines call.

Each rule's module (named by its entry in :mod:`ose_marl.elimination_rules`) holds its kernels,
its settings as compiled code takes them (a ``NamedTuple``) and ``params(elimination)``, which
builds them from an :class:`ose_marl.config.EliminationConfig`. :class:`RuleParams` gathers every
rule's settings and what the rules share (which records the protocol keeps, what is protected)
into the one argument the episode protocol (:mod:`ose_marl.learning.episode`) takes.

Compiled code specialises on the types of these tuples, not on their values. When ``rule``
names one rule, the others have settings of a type of their own
(:mod:`ose_marl.learning.rules.named`): the kernels compiled for that rule hold no call of the
others' kernels; every combination of rules shares the kernels with all of them. A rule that is
present but off (elimination disabled: a baseline) costs a branch that is never taken, its
records are not kept, and its arrays are empty.
"""

from __future__ import annotations

from typing import NamedTuple

from ose_marl.elimination_rules import RULES, rules_of
from ose_marl.learning.rules import dead_end, ose, path_bound
from ose_marl.learning.rules.dead_end import DeadEndParams
from ose_marl.learning.rules.named import absent
from ose_marl.learning.rules.ose import OSEParams
from ose_marl.learning.rules.path_bound import PathBoundParams


class SharedParams(NamedTuple):
    """What the rules share, as compiled code takes it."""

    protect_starts: bool
    """The robot's start cell is never eliminated (docs/semantics.md#protected-states)."""
    protect_best_walk: bool
    """No rule eliminates a cell of the robot's best walk (docs/semantics.md#best-walk)."""
    records_visits: bool
    """Some rule reads ``last_visit`` (OSE with ``counters = "visited"``, dead-end filling,
    path-bound elimination), so the protocol keeps it; without one it writes nothing there: one
    store less per step, into an array of the grid's size (docs/performance.md)."""
    records_moves: bool
    """Some rule reads n(s, a) and left(s, a) (dead-end filling, path-bound elimination), so the
    protocol keeps them (the count bonus reads n(s, a) too, and keeps them for itself)."""
    tracks_walk: bool
    """The robot's walks and best walk are kept (path-bound elimination, ``protect_best_walk``:
    :class:`ose_marl.learning.rules.path_bound.Walks`)."""


class RuleParams(NamedTuple):
    """Every rule's settings (a field per rule of the registry, in its order) and the shared
    ones, as the episode protocol takes them (built by :func:`rule_params`)."""

    ose: OSEParams
    dead_end: DeadEndParams
    path_bound: PathBoundParams
    shared: SharedParams


def rule_params(config) -> RuleParams:
    """The :class:`RuleParams` of a :class:`ose_marl.config.EliminationConfig`: when its
    ``rule`` names one rule, the others' settings are
    :func:`~ose_marl.learning.rules.named.absent`, whether elimination is enabled or not (a
    baseline compiles with the rules of its variant). A combination of rules keeps every rule's:
    the combinations share one compilation with every rule in it, instead of one each."""
    named = {rule.name for rule in rules_of(config.rule)}
    if len(named) > 1:
        named = {rule.name for rule in RULES}

    def settings(module, name):
        built = module.params(config)
        return built if name in named else absent(built)

    ose_settings, dead_end_settings = settings(ose, "ose"), settings(dead_end, "dead_end")
    path_bound_settings = settings(path_bound, "path_bound")
    shared = SharedParams(
        bool(config.protect_starts),
        bool(config.enabled and config.protect_best_walk),
        (ose_settings.on and ose_settings.visited_only)
        or dead_end_settings.on
        or path_bound_settings.on,
        dead_end_settings.on or path_bound_settings.on,
        config.tracks_walk,
    )
    return RuleParams(ose_settings, dead_end_settings, path_bound_settings, shared)
