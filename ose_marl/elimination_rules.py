"""The elimination rules: one registry of what each rule is, for every layer that names one.

A rule's compiled kernels are one module of :mod:`ose_marl.learning.rules` (its ``module``);
what the rest of the package needs to know of it is its entry in :data:`RULES`: its name in
``EliminationConfig.rule``, the ``eliminated_by`` code of the states it puts in E, how
configuration labels and run names name it, where its own parameters are, and how the dashboard
draws and counts its cells. The rules valid in ``rule`` and their ``+`` combinations, labels and
run names (:mod:`ose_marl.config`), the modules the engine's kernel inlines
(:mod:`ose_marl.learning.kernel_cache`) and the dashboard's mask classes, reason layers and
counts (:mod:`ose_marl.viz`) all derive from it.

Plain data and a few string functions: importing it compiles and imports nothing else, so the
configuration (the layer below the learning code) can read it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import combinations
from typing import Any

RGB = tuple[int, int, int]

#: ``eliminated_by`` of a state that is not in E.
NOT_ELIMINATED = 0


@dataclass(frozen=True)
class Rule:
    """One elimination rule, as every layer outside its kernels knows it."""

    name: str
    """Its name in ``EliminationConfig.rule`` (``"dead_end"``)."""
    code: int
    """The ``eliminated_by`` code (int8) of the states it puts in E; never changes once
    recorded."""
    label: str
    """Its part of a configuration's label (``DeadEnd`` in ``OSE+DeadEnd-Q(lambda) p=5``)."""
    module: str
    """The module of its compiled kernels."""
    section: str | None
    """The ``EliminationConfig`` field that holds its own parameters as a nested section
    (``elimination.path_bound.slack``), or None when they are plain fields of
    ``EliminationConfig`` (OSE's and dead-end filling's, named so before the registry)."""
    run_name: Callable[[Any], str]
    """Its part of a run's name, from the ``EliminationConfig``."""
    label_suffix: Callable[[Any], str]
    """What follows the label's algorithm for it (OSE's `` p=5``), from the
    ``EliminationConfig``."""
    mask_class: int
    """The dashboard's class of a free cell it eliminated (``viz.style``)."""
    colour: RGB
    """That class's colour."""
    legend: str
    """That class's legend."""
    layer: str
    """Its reason layer in experiment recordings (``eliminated_frequency_<layer>``)."""
    counted: str
    """How summaries name the cells it eliminated (``"filled by dead-end filling"``)."""
    by: str
    """The same after a count of them (``"9 by dead-end filling"``)."""
    title: str
    """The same, short, for a heatmap's title."""
    cells_word: str
    """The word before its cells in ``inspect --details`` (``filled (1, 2), (1, 3)``)."""
    parameters: tuple[str, ...] = ()
    """The ``EliminationConfig`` fields it reads and no other rule does (its section, if it
    has one): a value other than the default set while it does not run is refused
    (:func:`unread_settings`). The fields every rule reads are :data:`SHARED_PARAMETERS`."""


def _ose_run_name(elimination: Any) -> str:
    return f"p{elimination.start}"


def _dead_end_run_name(elimination: Any) -> str:
    timing = "-step" if elimination.timing == "step" else ""
    guard = "" if elimination.visited_guard else "-noguard"
    return f"deadend-k{elimination.closed_after}{timing}{guard}"


def _path_bound_run_name(elimination: Any) -> str:
    bound = elimination.path_bound
    slack = f"-slack{bound.slack}" if bound.slack else ""
    timing = "-step" if bound.timing == "step" else ""
    guard = "" if bound.visited_guard else "-noguard"
    return f"pathbound-k{bound.closed_after}{slack}{timing}{guard}"


def _no_suffix(elimination: Any) -> str:
    return ""


def _ose_suffix(elimination: Any) -> str:
    return f" p={elimination.start}"


#: Every rule, in the fixed order of ``rule``'s combinations (``ose+dead_end+path_bound``).
RULES: tuple[Rule, ...] = (
    Rule(
        name="ose",
        code=1,
        label="OSE",
        module="ose_marl.learning.rules.ose",
        section=None,
        run_name=_ose_run_name,
        label_suffix=_ose_suffix,
        mask_class=3,
        colour=(220, 40, 40),
        legend="eliminated",
        layer="ose",
        counted="by OSE",
        by="by OSE",
        title="by OSE",
        cells_word="free",
        parameters=(
            "start",
            "insignificance_step",
            "initial_threshold",
            "threshold_warmup",
            "counters",
            "minimum",
            "eliminated_neighbours",
            "threshold_schedule",
        ),
    ),
    Rule(
        name="dead_end",
        code=2,
        label="DeadEnd",
        module="ose_marl.learning.rules.dead_end",
        section=None,
        run_name=_dead_end_run_name,
        label_suffix=_no_suffix,
        mask_class=5,
        # Blue against OSE's red: the two differ in lightness and along the blue-yellow axis,
        # which the common red-green deficiencies keep.
        colour=(30, 100, 200),
        legend="eliminated by dead-end filling",
        layer="filled",
        counted="filled by dead-end filling",
        by="by dead-end filling",
        title="filled",
        cells_word="filled",
        parameters=("closed_after", "timing", "visited_guard"),
    ),
    Rule(
        name="path_bound",
        code=3,
        label="PathBound",
        module="ose_marl.learning.rules.path_bound",
        section="path_bound",
        run_name=_path_bound_run_name,
        label_suffix=_no_suffix,
        mask_class=6,
        # Amber: lighter than OSE's red and dead-end filling's blue, and apart from both along
        # the blue-yellow axis that the common red-green deficiencies keep.
        colour=(245, 185, 40),
        legend="eliminated by the path bound",
        layer="bounded",
        counted="cut by the path bound",
        by="by the path bound",
        title="bounded",
        cells_word="bounded",
        parameters=("path_bound",),
    ),
)

#: The ``EliminationConfig`` fields read whatever rules run: the switch, the rules themselves, the
#: neighbourhood (OSE's minimum test, the fills' enclosure test) and the protections.
SHARED_PARAMETERS: tuple[str, ...] = (
    "enabled",
    "rule",
    "connectivity",
    "protect_starts",
    "protect_best_walk",
)

#: The rules by name.
BY_NAME: dict[str, Rule] = {rule.name: rule for rule in RULES}
#: The rules by ``eliminated_by`` code.
BY_CODE: dict[int, Rule] = {rule.code: rule for rule in RULES}


def combinations_in_order() -> tuple[str, ...]:
    """Every valid value of ``rule``: each non-empty set of rules, their names joined by ``+``
    in :data:`RULES`' order, the sets ordered as the binary numbers whose bit i is rule i
    (``ose``, ``dead_end``, ``ose+dead_end``, ``path_bound``, ``ose+path_bound``, ...)."""
    names = [rule.name for rule in RULES]
    found = [
        combo
        for size in range(1, len(names) + 1)
        for combo in combinations(range(len(names)), size)
    ]
    found.sort(key=lambda combo: sum(1 << index for index in combo))
    return tuple("+".join(names[index] for index in combo) for combo in found)


#: Every valid value of ``EliminationConfig.rule``.
RULE_CHOICES: tuple[str, ...] = combinations_in_order()


def rules_of(rule: str) -> tuple[Rule, ...]:
    """The rules of a valid ``rule`` value, in :data:`RULES`' order (``KeyError`` otherwise)."""
    names = rule.split("+")
    return tuple(BY_NAME[name] for name in names)


def reason_layers(rule: str) -> tuple[str, ...]:
    """The reason layers of an experiment recording for a ``rule`` value: none for OSE alone
    (every cell in E is OSE's); otherwise each other rule's layer in :data:`RULES`' order, then
    OSE's when it shares E with them."""
    rules = rules_of(rule)
    if [r.name for r in rules] == ["ose"]:
        return ()
    others = tuple(r.layer for r in rules if r.name != "ose")
    return others + ((BY_NAME["ose"].layer,) if "ose" in rule.split("+") else ())


def readers(parameter: str) -> tuple[Rule, ...]:
    """The rules that read the ``EliminationConfig`` field ``parameter`` (every rule for one of
    :data:`SHARED_PARAMETERS`)."""
    if parameter in SHARED_PARAMETERS:
        return RULES
    return tuple(rule for rule in RULES if parameter in rule.parameters)


def unread_settings(rule: str, changed: tuple[str, ...]) -> list[str]:
    """The fields among ``changed`` (an ``EliminationConfig``'s fields set to other than their
    defaults) that no rule of ``rule`` reads, in ``changed``'s order."""
    running = set(rule.split("+"))
    return [name for name in changed if not running & {r.name for r in readers(name)}]


def unread_remedy(name: str, rule: str) -> tuple[str, str]:
    """For the field ``name`` set under ``rule``, which does not read it: the rules that do
    (``dead_end``) and the ``rule`` value that runs them too (``ose+dead_end``)."""
    owners = readers(name)
    running = rule.split("+")
    with_it = "+".join(r.name for r in RULES if r in owners or r.name in running)
    return " or ".join(r.name for r in owners), with_it
