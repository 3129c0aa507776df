"""How a record (``experiment.json``, ``table1``'s ``config.json``) holds its configurations: each
as :meth:`~ose_marl.config.TrainConfig.to_dict` with its map named by name and digest
(``{"name": "maze-21x21-r1-s0", "digest": "..."}``), and each map's text once, in the record's
``maps`` (digest -> text), however many configurations run on it.

Records written before held each configuration's map whole (``{"name": ..., "text": ...}``);
:func:`current_form` reads them into today's form, so that resume compares the two alike.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from typing import Any

from ose_marl.config import TrainConfig


def configs_record(configs: Sequence[TrainConfig]) -> dict[str, Any]:
    """``{"configs": [...], "maps": {digest: text}}`` of ``configs`` (module docstring), the
    maps in the order their first configuration has them."""
    maps: dict[str, str] = {}
    records = []
    for config in configs:
        data = config.to_dict()
        world = config.map
        maps.setdefault(world.digest, data["map"]["text"])
        data["map"] = {"name": world.name, "digest": world.digest}
        records.append(data)
    return {"configs": records, "maps": maps}


def current_form(stored: dict[str, Any]) -> dict[str, Any]:
    """A stored record with its configurations in today's form: a configuration holding its
    map's text (a record written before maps were held once) has it moved into ``maps``;
    anything else is left as it is (a record that is not a list of configurations, or one
    already in today's form)."""
    configs = stored.get("configs")
    if not isinstance(configs, list) or "maps" in stored:
        return stored
    maps: dict[str, str] = {}
    converted = []
    for data in configs:
        world = data.get("map") if isinstance(data, dict) else None
        if not (isinstance(world, dict) and set(world) == {"name", "text"}):
            return stored  # not a configuration ose-marl wrote: compared as it is
        if not all(isinstance(value, str) for value in world.values()):
            return stored
        # The digest of a map is the SHA-256 of its text (GridMap.digest), as written.
        digest = hashlib.sha256(world["text"].encode("utf-8")).hexdigest()
        maps.setdefault(digest, world["text"])
        converted.append({**data, "map": {"name": world["name"], "digest": digest}})
    return {**stored, "configs": converted, "maps": maps}


def configs_from(
    record: dict[str, Any], configs: Sequence[dict[str, Any]] | None = None
) -> list[TrainConfig]:
    """The configurations of a record (its ``configs``, or ``configs`` given: ``table1``'s
    ``config.json`` holds each under its entry's ``"config"``), their maps from the record's
    ``maps``; a record of either form (module docstring)."""
    maps = record.get("maps", {})
    found = []
    for data in record["configs"] if configs is None else configs:
        world = data["map"]
        if isinstance(world, dict) and "digest" in world:
            world = {"name": world["name"], "text": maps[world["digest"]]}
        found.append(TrainConfig.from_dict({**data, "map": world}))
    return found
