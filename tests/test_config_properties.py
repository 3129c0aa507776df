"""The config loaders on arbitrary input: a config comes out, or a ValueError whose message names
the source, and never anything else (issue 12, "beyond the list")."""

from __future__ import annotations

import json
import math
import string
import tempfile
from dataclasses import fields
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from ose_marl.config import EliminationConfig, LearnerConfig, TrainConfig

#: Every key a config may hold, beside a few it may not.
KEYS = {
    "learner": [f.name for f in fields(LearnerConfig)],
    "elimination": [f.name for f in fields(EliminationConfig)],
    "": [f.name for f in fields(TrainConfig) if f.name not in ("learner", "elimination")],
}
STRANGE_KEYS = ["colour", "", "mu", "lambda", "h", "Alpha"]

#: Values of every JSON type, the edges of numbers included, and text that may be a map.
numbers = st.one_of(
    st.integers(),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, 4, 8, 5, 0.5, 1.0, 4.0, 2**62, 2**63, 10**6, 10**7 + 1, 709.0, 710.0]),
)
texts = st.one_of(
    st.text(max_size=40),
    st.text(alphabet=".#G0123456789\n", max_size=40),
    st.sampled_from(
        [
            "paper",
            "corridor",
            "rooms",
            "q_lambda",
            "sarsa_lambda",
            "inverse",
            "replacing",
            "0.G",
            "x" * 300,
            "/",
            ".",
            "/dev/null",
        ]
    ),
)
scalars = st.one_of(st.none(), st.booleans(), numbers, texts)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(texts, inner, max_size=3)),
    max_leaves=8,
)


@st.composite
def settings_tables(draw):
    """A config's nested data: known keys with values of any type, and some strange keys."""
    data = {}
    for section, keys in KEYS.items():
        chosen = draw(st.lists(st.sampled_from(keys + STRANGE_KEYS), max_size=4, unique=True))
        table = {key: draw(values) for key in chosen}
        if section:
            data[section] = table if draw(st.booleans()) else draw(values)
        else:
            data.update(table)
    return data


@st.composite
def nearly_valid_tables(draw):
    """A valid config's data with one value replaced: many load, the rest fail on that value."""
    data = TrainConfig(map="corridor").to_dict()
    section = draw(st.sampled_from(list(KEYS)))
    key = draw(st.sampled_from(KEYS[section]))
    table = data[section] if section else data
    plausible = st.sampled_from([0.5, 1, 3, 4, 8, 0.0, True, False, "sarsa_lambda", "exponential",
                                 "replacing", "rooms", "0.G", [-1, 5, -2]])  # fmt: skip
    table[key] = draw(st.one_of(values, plausible))
    return data


configs_data = st.one_of(settings_tables(), nearly_valid_tables())


def loads_or_refuses(load, source: str) -> TrainConfig | None:
    """Run ``load``; a ValueError must name ``source`` and be one line. Anything else fails."""
    try:
        return load()
    except ValueError as error:
        message = str(error)
        assert message.startswith(source), message
        assert "\n" not in message, message
        return None


def check_loaded(config: TrainConfig | None) -> None:
    event("refused" if config is None else "loaded")  # --hypothesis-show-statistics shows both
    if config is None:
        return
    assert isinstance(config.map.n_robots, int)
    assert all(math.isfinite(reward) for reward in config.rewards)
    assert TrainConfig.from_dict(config.to_dict()) == config  # what loads, round-trips


PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROPERTY
@given(configs_data)
def test_from_dict_builds_a_config_or_raises_a_value_error(data):
    check_loaded(loads_or_refuses(lambda: TrainConfig.from_dict(data, source="cfg"), "cfg: "))


@PROPERTY
@given(configs_data)
def test_a_json_file_of_any_settings_loads_or_is_refused_naming_the_file(data):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.json"
        path.write_text(json.dumps(data))
        config = loads_or_refuses(lambda: TrainConfig.from_file(path), f"config file {path}")
    check_loaded(config)


TOML_CHARACTERS = string.ascii_letters + string.digits + " =[]{}.\"'#,-+_\n\t:"


@PROPERTY
@given(
    st.one_of(
        st.text(alphabet=TOML_CHARACTERS, max_size=80),
        st.text(max_size=80),
        st.binary(max_size=40).map(lambda data: data.decode("latin-1")),
        st.builds(
            lambda key, value: f"{key} = {value}\n",
            st.sampled_from(KEYS[""]),
            st.text(alphabet=TOML_CHARACTERS, max_size=20),
        ),
    )
)
def test_a_toml_file_of_any_text_loads_or_is_refused_naming_the_file(text):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.toml"
        path.write_text(text, encoding="utf-8", errors="surrogateescape")
        config = loads_or_refuses(lambda: TrainConfig.from_file(path), f"config file {path}")
    check_loaded(config)


@PROPERTY
@given(st.binary(max_size=60))
def test_a_file_of_any_bytes_loads_or_is_refused_naming_the_file(data):
    with tempfile.TemporaryDirectory() as folder:
        for name in ("run.toml", "run.json"):
            path = Path(folder) / name
            path.write_bytes(data)
            config = loads_or_refuses(
                lambda p=path: TrainConfig.from_file(p), f"config file {path}"
            )
            check_loaded(config)


@pytest.mark.parametrize("section", [LearnerConfig, EliminationConfig])
@PROPERTY
@given(data=st.data())
def test_every_section_field_refuses_any_wrong_value_with_a_value_error(section, data):
    name = data.draw(st.sampled_from([f.name for f in fields(section)]))
    value = data.draw(values)
    try:
        built = section(**{name: value})
    except ValueError as error:
        assert f".{name}=" in str(error)
    else:
        assert getattr(built, name) == value
