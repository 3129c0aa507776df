"""The multi-robot grid world of the OSE-ARL paper as PettingZoo environments.

Importing this package registers the environment with PettingZoo's registry::

    from ose_marl import envs
    import pettingzoo

    par_env = pettingzoo.make("parallel", "ose/GridNavigation-v0", map="paper")
    aec_env = pettingzoo.make("aec", "ose/GridNavigation-v0", max_cycles=100)
    vec_ready = pettingzoo.make(
        "parallel", "ose/GridNavigation-v0", obs_type="one_hot", finished="absorb"
    )

The names below, and PettingZoo itself, load on first use: importing a light module of the
package (``ose_marl.envs.generator_options``, which ``ose-marl --help`` reads) loads neither numpy
nor PettingZoo. The registration happens at once if PettingZoo is already imported, else as soon
as anything imports it.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ose_marl.envs import grid_navigation_v0
    from ose_marl.envs.arguments import FINISHED_MODES, OBS_TYPES
    from ose_marl.envs.core import ACTION_DELTAS, N_ACTIONS, Action, action_targets, neighbours
    from ose_marl.envs.maps import (
        GENERATOR_KINDS,
        GENERATORS,
        MAPS,
        GridMap,
        generate_map,
        generated_map_name,
        load_map,
        parse_map,
        shortest_paths,
    )

ENV_ID = "ose/GridNavigation-v0"

#: Where each name of the package comes from, imported on first use.
_LAZY = {
    "FINISHED_MODES": "ose_marl.envs.arguments",
    "OBS_TYPES": "ose_marl.envs.arguments",
    "ACTION_DELTAS": "ose_marl.envs.core",
    "N_ACTIONS": "ose_marl.envs.core",
    "Action": "ose_marl.envs.core",
    "action_targets": "ose_marl.envs.core",
    "neighbours": "ose_marl.envs.core",
    **dict.fromkeys(
        (
            "GENERATOR_KINDS",
            "GENERATORS",
            "MAPS",
            "GridMap",
            "generate_map",
            "generated_map_name",
            "load_map",
            "parse_map",
            "shortest_paths",
        ),
        "ose_marl.envs.maps",
    ),
}

__all__ = [
    "ACTION_DELTAS",
    "ENV_ID",
    "FINISHED_MODES",
    "GENERATORS",
    "GENERATOR_KINDS",
    "MAPS",
    "N_ACTIONS",
    "OBS_TYPES",
    "Action",
    "GridMap",
    "action_targets",
    "generate_map",
    "generated_map_name",
    "grid_navigation_v0",
    "load_map",
    "neighbours",
    "parse_map",
    "shortest_paths",
]


def __getattr__(name: str) -> Any:
    if name == "grid_navigation_v0":
        return importlib.import_module("ose_marl.envs.grid_navigation_v0")
    if name not in _LAZY:
        raise AttributeError(f"module 'ose_marl.envs' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY, "grid_navigation_v0"])


def _register(pettingzoo: Any) -> None:
    # pettingzoo.register warns when an id is registered twice (e.g. after importlib.reload).
    if ENV_ID not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", ENV_ID, "ose_marl.envs.grid_navigation_v0:parallel_env")
    if ENV_ID not in pettingzoo.aec_registry:
        pettingzoo.register("aec", ENV_ID, "ose_marl.envs.grid_navigation_v0:env")


class _RegisterOnImport(importlib.abc.MetaPathFinder):
    """Registers the environment right after PettingZoo's own module has run, whoever imports
    it; then leaves the import system as it was."""

    def find_spec(self, name, path=None, target=None):
        if name != "pettingzoo":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        run = spec.loader.exec_module

        def run_then_register(module) -> None:
            run(module)
            _register(module)

        spec.loader.exec_module = run_then_register  # this spec's loader only
        return spec


if "pettingzoo" in sys.modules:
    _register(sys.modules["pettingzoo"])
elif not any(isinstance(finder, _RegisterOnImport) for finder in sys.meta_path):
    sys.meta_path.insert(0, _RegisterOnImport())
