"""Settings on their way into a configuration: each value checked, files read, tables flattened.

The strict checks every field of :mod:`ose_marl.config` runs (a type, bounds, a choice: one line
naming the field), the reading of TOML and JSON settings files, nested tables turned into the
dotted names of :meth:`~ose_marl.config.TrainConfig.override` (and those names split, applied to
nested sections, and listed), the refusal of unknown keys and of settings no elimination rule
that runs reads, and a run's name. Kept apart from the dataclasses so that the config module
holds what a configuration is.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
import sys
import tomllib
from collections.abc import Mapping
from dataclasses import MISSING, field, fields, is_dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ose_marl.elimination_rules import rules_of, unread_remedy, unread_settings

if TYPE_CHECKING:
    from ose_marl.envs.maps import GridMap


class SettingError(ValueError):
    """A value a field refuses: ``owner.name=value`` and ``problem`` (``is out of range: must
    be ...``), kept apart so that a caller can name the setting as its user wrote it (a flag,
    a key of a file) with :meth:`named`."""

    def __init__(self, owner: str, name: str, value: Any, problem: str) -> None:
        super().__init__(f"{owner}.{name}={value!r} {problem}")
        self.owner, self.name, self.value, self.problem = owner, name, value, problem

    @property
    def setting(self) -> str:
        """The dotted name of :meth:`~ose_marl.config.TrainConfig.override`: ``learner.alpha``,
        or a training field by itself (``seed``)."""
        return self.name if self.owner == "training" else f"{self.owner}.{self.name}"

    def named(self, where: str, shown: str | None = None) -> str:
        """The message with the setting called ``where``, its value ``shown`` (default: its
        repr after ``=``): ``named("--seed", "5")`` gives ``--seed 5 is out of range: ...``."""
        value = f"={self.value!r}" if shown is None else f" {shown}"
        return f"{where}{value} {self.problem}"


class UnreadSetting(SettingError):
    """A setting that no elimination rule that runs reads (``elimination.timing`` under
    ``rule = "ose"``): ``owners``, the rules that read it, and ``remedy``, the ``rule`` value
    that runs them too, so that the command line can name its own flags."""

    def __init__(self, name: str, value: Any, rule: str, owners: str, remedy: str) -> None:
        problem = (
            f"is read only by the {owners} rule, which rule={rule!r} does not run, so it would "
            f"change nothing: leave it at its default, or run that rule too (rule={remedy!r})"
        )
        super().__init__("elimination", name, value, problem)
        self.rule, self.owners, self.remedy = rule, owners, remedy


def out_of_range(owner: str, name: str, value: Any, allowed: str) -> None:
    raise SettingError(owner, name, value, f"is out of range: must be {allowed}")


def check_type(owner: str, name: str, value: Any, kind: type) -> None:
    """Strict types: no bool for a number, no float for an int, no number for a string."""
    if kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        wanted = "a number"
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
        wanted = "an integer"
    elif kind is bool:
        ok = isinstance(value, bool)
        wanted = "true or false"
    else:
        ok = isinstance(value, str)
        wanted = "a string"
    if not ok:
        raise SettingError(
            owner, name, value, f"has the wrong type {type(value).__name__}: must be {wanted}"
        )


def check_number(
    owner: str,
    name: str,
    value: Any,
    *,
    kind: type = float,
    low: float,
    high: float,
    open_low: bool = False,
) -> None:
    check_type(owner, name, value, kind)
    low_ok = value > low if open_low else value >= low
    # Not math.isfinite on an int: a JSON integer of any size would overflow a float.
    finite = not isinstance(value, float) or math.isfinite(value)
    if not (finite and low_ok and value <= high):
        bracket = "(" if open_low else "["
        what = "an integer in" if kind is int else "in"
        out_of_range(owner, name, value, f"{what} {bracket}{_bound(low)}, {_bound(high)}]")


def _bound(value: float) -> str:
    return str(int(value)) if value == int(value) else f"{value:g}"


def check_choice(owner: str, name: str, value: Any, choices: tuple[str, ...]) -> None:
    check_type(owner, name, value, str)
    if value not in choices:
        out_of_range(owner, name, value, "one of " + ", ".join(choices))


def flatten_settings(data: Mapping[str, Any], *, keep: tuple[str, ...] = ()) -> dict[str, Any]:
    """Nested tables as dotted names, in the order written: ``{"learner": {"alpha": 0.1}}`` ->
    ``{"learner.alpha": 0.1}`` (TOML's dotted keys are nested tables). A table under a name of
    ``keep`` (``map``'s ``{name, text}``) stays whole. Iterative, so any depth of nesting ends
    in a named error of :meth:`TrainConfig.override`, never in a ``RecursionError``."""
    flat: dict[str, Any] = {}
    pending = [iter(data.items())]
    prefixes = [""]
    while pending:
        try:
            key, value = next(pending[-1])
        except StopIteration:
            pending.pop()
            prefixes.pop()
            continue
        name = f"{prefixes[-1]}{key}"
        if isinstance(value, Mapping) and name not in keep:
            pending.append(iter(value.items()))
            prefixes.append(f"{name}.")
        else:
            flat[name] = value
    return flat


def read_settings_file(path: str | os.PathLike[str], *, source: str) -> Any:
    """The data of a TOML file, or of a JSON file (by its suffix), every way of failing one
    line naming ``source``: a missing file, a folder, not UTF-8, invalid syntax, nesting deeper
    than the decoder's recursion."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ValueError(f"{source} does not exist (check the path)") from None
    except IsADirectoryError:
        raise ValueError(f"{source} is a directory (pass a .toml or .json file)") from None
    except UnicodeDecodeError:
        raise ValueError(f"{source} is not a UTF-8 text file") from None
    # ValueError beyond the decoders' own: an integer of more digits than Python converts;
    # RecursionError: nesting deeper than the decoder's recursion.
    if path.suffix == ".json":
        try:
            return json.loads(text)
        except (ValueError, RecursionError) as error:
            raise ValueError(f"{source}: invalid JSON: {error}") from None
    try:
        return tomllib.loads(text)
    except (ValueError, RecursionError) as error:
        raise ValueError(f"{source}: invalid TOML: {error}") from None


def map_from_dict(data: dict[str, Any]) -> GridMap:
    from ose_marl.envs.maps import parse_map

    if set(data) != {"name", "text"} or not all(isinstance(v, str) for v in data.values()):
        raise ValueError("map must be a name, a path, map text or {name = ..., text = ...}")
    return parse_map(data["text"], name=data["name"])


def reject_unknown(
    data: dict[str, Any], cls: type, where: str, exclude: tuple[str, ...] = ()
) -> None:
    known = {f.name for f in fields(cls)} - set(exclude)
    # A key that is not a plain name (empty, spaces, newlines) is shown quoted, on one line.
    unknown = sorted(
        key if isinstance(key, str) and key.isidentifier() else repr(key)
        for key in set(data) - known
    )
    if unknown:
        prefix = f"{where} " if where else ""
        raise ValueError(
            f"{prefix}unknown setting(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
        )


#: Longest run name, in bytes: a run's files add a suffix to it (at most
#: ``.interrupted-<n>-episodes-<copy>.parquet``) and an atomic write's temporary name more
#: (``.<file>.<pid>.<8 hex digits>.tmp``), and a file name has at most 255 bytes on common file
#: systems. A longer name gives way to a digest (:func:`run_name`).
MAX_RUN_NAME = 160
#: Hex digits of a digest in a run name (of its settings, or of its map when the map's name is cut).
DIGEST_CHARACTERS = 12
#: A run name's parts for the settings other than the map and seed that it names by their own
#: parts (the algorithm, the elimination rule and its start, dead-end filling, the count bonus).
NAMED_APART = {
    "learner": ("algorithm", "exploration_bonus"),
    "elimination": (
        "enabled",
        "start",
        "rule",
        "closed_after",
        "timing",
        "visited_guard",
        "path_bound",
        "protect_best_walk",
    ),
}


def run_name(config) -> str:
    """The stem of a run's output files (:attr:`ose_marl.config.TrainConfig.run_name` says what
    it names)."""
    elimination = config.elimination
    head = [config.map.slug, config.learner.algorithm]
    if not elimination.enabled:
        head.append("pnone")
    else:
        rule = "-".join(rule.run_name(elimination) for rule in rules_of(elimination.rule))
        head.append(rule + ("-bestwalk" if elimination.protect_best_walk else ""))
    if config.learner.exploration_bonus > 0:
        head.append(f"bonus{name_part(config.learner.exploration_bonus)}")
    settings = [f"{name}={name_part(value)}" for name, value in settings_named(config)]
    seed = f"seed{config.seed}"
    name = "__".join([*head, *settings, seed])
    if len(name.encode()) <= MAX_RUN_NAME:
        return name
    # Room is left for a digest of the settings: the map's name alone must not fill it.
    room = MAX_RUN_NAME - len("__settings-") - DIGEST_CHARACTERS
    excess = len("__".join([*head, seed]).encode()) - room
    if excess > 0:
        slug = config.map.slug.encode()[: -(excess + 1 + DIGEST_CHARACTERS)]
        head[0] = f"{slug.decode()}-{config.map.digest[:DIGEST_CHARACTERS]}"
        name = "__".join([*head, *settings, seed])
    if len(name.encode()) > MAX_RUN_NAME:
        digest = hashlib.sha256(json.dumps(settings).encode()).hexdigest()
        name = "__".join([*head, f"settings-{digest[:DIGEST_CHARACTERS]}", seed])
    return name


def settings_named(config) -> list[tuple[str, Any]]:
    """The settings that differ from the defaults and change the run, other than those the
    run name has parts of its own for: the training fields, then the learner's, then
    elimination's (none without elimination), each in its dataclass's order."""
    changed = [
        (item.name, getattr(config, item.name))
        for item in fields(config)
        if item.name in ("episodes", "max_cycles", "rewards")
        and getattr(config, item.name) != item.default
    ]
    sections = [("learner", config.learner, type(config.learner)())]
    if config.elimination.enabled:
        sections.append(("elimination", config.elimination, type(config.elimination)()))
    for section, values, defaults in sections:
        changed += [
            (item.name, getattr(values, item.name))
            for item in fields(values)
            if item.name not in NAMED_APART[section]
            and getattr(values, item.name) != getattr(defaults, item.name)
        ]
    return changed


def name_part(value: Any) -> str:
    """A setting's value in a run name: numbers as ``%g`` where that is exact (else in full:
    ``0.1234567``, never ``0.123457``, which another value shares), switches as true or false,
    the rewards as ``-1,10,-2``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        short = f"{value:g}"
        return short if float(short) == value else repr(value)
    if isinstance(value, tuple):
        return ",".join(name_part(item) for item in value)
    return str(value)


# -- the configuration's fields: help, dotted names, nested sections, unread settings ----------


def described_field(
    text: str, *, paper: str | None = None, written: Any = None, **kwargs: Any
) -> Any:
    """A configuration field with its help text (the command line's flags and ``--help``
    come from it); ``paper``: the paper's symbol for it; ``written``: for a
    field added after results files held the others, a function of its section saying whether
    ``to_dict`` writes it (when it matters), so that every file written before it existed is
    written byte for byte as before (resumed experiments compare them)."""
    metadata: dict[str, Any] = {"help": text}
    if paper is not None:
        metadata["paper"] = paper
    if written is not None:
        metadata["written"] = written
    return field(metadata=metadata, **kwargs)


def refuse_unread(section: Any) -> None:
    """An ``EliminationConfig``'s setting other than its default that no rule of its ``rule``
    reads is refused, named (a nested section's by its first field changed:
    ``path_bound.slack``): it would be accepted and change nothing (the registry,
    :mod:`ose_marl.elimination_rules`, says which rule reads what)."""
    changed: dict[str, Any] = {}
    for item in fields(section):
        value = getattr(section, item.name)
        default = item.default_factory() if item.default is MISSING else item.default
        if is_dataclass(value):
            for sub in fields(value):
                if getattr(value, sub.name) != getattr(default, sub.name):
                    changed.setdefault(item.name, (sub.name, getattr(value, sub.name)))
        elif value != default:
            changed[item.name] = (None, value)
    unread = unread_settings(section.rule, tuple(changed))
    if unread:
        sub, value = changed[unread[0]]
        name = unread[0] if sub is None else f"{unread[0]}.{sub}"
        raise UnreadSetting(name, value, section.rule, *unread_remedy(unread[0], section.rule))


def nested_sections(
    data: dict[str, Any], cls: type, where: str, nested_sections: dict[tuple[str, str], type]
) -> dict[str, Any]:
    """``data`` (a section's table) with each nested section's table built into its dataclass,
    its unknown keys refused; any other value is left for the section's own check."""
    data = dict(data)
    for (section, name), nested in nested_sections.items():
        if section == where and isinstance(data.get(name), dict):
            reject_unknown(data[name], nested, f"[{where}.{name}]")
            data[name] = nested(**data[name])
    return data


def with_nested(current: Any, values: dict[str, Any]) -> dict[str, Any]:
    """A section's overrides with the dotted ones of its nested sections (``path_bound.slack``)
    applied to the nested section they name (as given whole in ``values``, else as it is)."""
    plain = {name: value for name, value in values.items() if "." not in name}
    for name, value in values.items():
        if "." in name:
            head, _, tail = name.partition(".")
            base = plain.get(head, getattr(current, head))
            if not is_dataclass(base):  # a wrong value given whole: its section refuses it
                continue
            plain[head] = replace(base, **{tail: value})
    return plain


def split_setting(
    name: Any,
    sections: dict[str, type],
    nested_sections: dict[tuple[str, str], type],
    training: list[str],
    every: list[str],
) -> tuple[str | None, str]:
    """``"learner.alpha"`` -> ``("learner", "alpha")``, ``"episodes"`` -> ``(None, "episodes")``,
    given the configuration's ``sections`` (by name), the sections nested in them, its
    ``training`` fields and ``every`` dotted name; an unknown name is refused naming its
    section and listing that section's fields (and the closest name, if one is close)."""
    if not isinstance(name, str):
        raise ValueError(f"unknown field {name!r}: field names are strings such as learner.alpha")
    section, dot, field_name = name.partition(".")
    if dot:
        cls = sections.get(section)
        known = [] if cls is None else [item.name for item in fields(cls)]
        if field_name in known:
            return section, field_name
        head, _, tail = field_name.partition(".")
        nested = nested_sections.get((section, head))
        if nested is not None and tail in [item.name for item in fields(nested)]:
            return section, field_name
        if nested is not None:
            section, known = f"{section}.{head}", [item.name for item in fields(nested)]
        where = (
            f"[{section}] has the fields {', '.join(known)}"
            if cls is not None
            else f"no section {section!r}; the sections are {', '.join(sections)}"
        )
    else:
        known = training
        if name in known:
            return None, name
        if name in sections:
            raise ValueError(f"{name!r} is a section: set its fields one by one, as {name}.<field>")
        where = (
            f"the training fields are {', '.join(known)}; the others are "
            f"{' or '.join(f'{s}.<field>' for s in sections)}"
        )
    close = difflib.get_close_matches(name, every, n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    raise ValueError(f"unknown field {name!r}{hint}: {where}")


def changed_fields(section: Any, defaults: Any, *, skip: tuple[str, ...]) -> list[str]:
    """``symbol=value`` of every field of ``section`` that differs from ``defaults``."""
    items = []
    for item in fields(section):
        value = getattr(section, item.name)
        if item.name in skip or value == getattr(defaults, item.name):
            continue
        if is_dataclass(value):  # a nested section: its fields as path_bound.slack=2
            nested = changed_fields(value, getattr(defaults, item.name), skip=())
            items += [f"{item.name}.{change}" for change in nested]
            continue
        symbol = item.metadata.get("paper", item.name)
        items.append(f"{symbol}={value:g}" if isinstance(value, float) else f"{symbol}={value}")
    return items


def dotted_names(
    sections: dict[str, type], nested_sections: dict[tuple[str, str], type], training: list[str]
) -> list[str]:
    """Every dotted setting name of a configuration of ``sections`` (``learner.alpha``, a
    nested section's ``elimination.path_bound.slack``), then its ``training`` fields."""
    names = []
    for name, cls in sections.items():
        for item in fields(cls):
            nested = nested_sections.get((name, item.name))
            if nested is None:
                names.append(f"{name}.{item.name}")
            else:
                names += [f"{name}.{item.name}.{sub.name}" for sub in fields(nested)]
    return names + training


def check_rewards(owner: str, rewards: Any, bound: float) -> tuple[float, ...]:
    """The rewards (move, goal, bump) as three floats in [-bound, bound], or refused; a numpy
    array is accepted without importing numpy (if numpy is not loaded, no value is one)."""
    numpy = sys.modules.get("numpy")
    array = numpy is not None and isinstance(rewards, numpy.ndarray)
    # A set (or a dict, a string) has no order of (move, goal, bump): refused, not shuffled.
    if not isinstance(rewards, (list, tuple)) and not array:
        out_of_range(
            owner, "rewards", rewards, "three numbers (move, goal, bump) in a list or tuple"
        )
    if len(rewards) != 3:
        out_of_range(owner, "rewards", rewards, "three numbers (move, goal, bump)")
    for reward in rewards:
        check_number(owner, "rewards", reward, low=-bound, high=bound)
    return tuple(float(r) for r in rewards)
