"""The registry of elimination rules (ose_marl.elimination_rules): one entry per rule, from which
config validation, labels, run names, the kernel cache's module list and the dashboard's classes
and reason layers derive, and what every existing name stays."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from ose_marl.config import ELIMINATION_RULES, EliminationConfig, LearnerConfig, TrainConfig
from ose_marl.elimination_rules import BY_NAME, RULE_CHOICES, RULES, reason_layers, rules_of


def test_every_rule_has_its_own_code_class_layer_and_module():
    for attribute in ("name", "code", "label", "mask_class", "layer", "module", "colour"):
        values = [getattr(rule, attribute) for rule in RULES]
        assert len(set(values)) == len(values), attribute
    # The eliminated_by codes recorded before the registry keep their values.
    assert BY_NAME["ose"].code == 1 and BY_NAME["dead_end"].code == 2
    assert BY_NAME["path_bound"].code == 3
    assert 0 not in [rule.code for rule in RULES]  # 0 is "not eliminated"
    for rule in RULES:
        assert importlib.import_module(rule.module).__name__ == rule.module


def test_the_valid_rules_are_every_set_in_the_registrys_order():
    names = [rule.name for rule in RULES]
    assert RULE_CHOICES[:3] == ("ose", "dead_end", "ose+dead_end")
    assert ELIMINATION_RULES == RULE_CHOICES
    assert len(RULE_CHOICES) == 2 ** len(names) - 1
    for choice in RULE_CHOICES:
        parts = choice.split("+")
        assert parts == sorted(parts, key=names.index)  # the fixed order
        assert [rule.name for rule in rules_of(choice)] == parts
        assert EliminationConfig(rule=choice).rules == tuple(parts)
    with pytest.raises(ValueError, match=r"elimination.rule='dead_end\+ose' is out of range"):
        EliminationConfig(rule="dead_end+ose")  # out of order
    with pytest.raises(ValueError, match=r"elimination.rule='ose\+ose' is out of range"):
        EliminationConfig(rule="ose+ose")
    assert EliminationConfig(enabled=False, rule="dead_end").rules == ()


def test_labels_and_run_names_are_the_rules_parts_joined():
    def config(rule, **elimination):
        return TrainConfig(
            learner=LearnerConfig(algorithm="sarsa_lambda"),
            elimination=EliminationConfig(rule=rule, **elimination),
        )

    # The names every existing configuration had before the registry.
    assert config("ose").label == "OSE-SARSA(lambda) p=5"
    assert config("dead_end").label == "DeadEnd-SARSA(lambda)"
    assert config("ose+dead_end", start=3).label == "OSE+DeadEnd-SARSA(lambda) p=3"
    assert config("ose+dead_end", start=3).run_name == "paper__sarsa_lambda__p3-deadend-k3__seed0"
    for choice in RULE_CHOICES:
        rules = rules_of(choice)
        assert config(choice).label.startswith("+".join(rule.label for rule in rules) + "-")
        assert config(choice).label.endswith(" p=5") == ("ose" in choice.split("+"))


def test_reason_layers_keep_the_old_ones_and_oses_comes_last():
    assert reason_layers("ose") == ()
    assert reason_layers("dead_end") == ("filled",)
    assert reason_layers("ose+dead_end") == ("filled", "ose")
    for choice in RULE_CHOICES:
        layers = reason_layers(choice)
        if choice != "ose":
            assert len(layers) == len(rules_of(choice))
            assert ("ose" in layers) == ("ose" in choice.split("+"))
            assert "ose" not in layers[:-1]


def test_the_kernel_cache_hashes_every_rules_module():
    import importlib

    from ose_marl.learning.kernel_cache import INLINED_FILES

    for rule in RULES:
        source = Path(importlib.import_module(rule.module).__file__).resolve()
        assert source in [path.resolve() for path in INLINED_FILES]


def test_the_registry_imports_nothing_of_the_package():
    # The configuration reads the registry: it must import no learning code (no kernels).
    script = (
        "import sys; import ose_marl.elimination_rules; "
        "print(sorted(m for m in sys.modules if m.startswith('ose_marl.') or m == 'numba'))"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "['ose_marl.elimination_rules']"


def test_the_compiled_parameters_have_a_field_per_rule_in_the_registrys_order():
    from ose_marl.learning.rules import RuleParams, rule_params

    assert RuleParams._fields == (*(rule.name for rule in RULES), "shared")
    for choice in RULE_CHOICES:
        built = rule_params(EliminationConfig(rule=choice))
        assert [getattr(built, rule.name).on for rule in RULES] == [
            rule.name in choice.split("+") for rule in RULES
        ]
    off = rule_params(EliminationConfig(enabled=False, rule="ose+dead_end+path_bound"))
    assert not any(getattr(off, rule.name).on for rule in RULES)


def test_the_rules_a_configuration_does_not_name_have_settings_of_a_type_of_their_own():
    """So that compiled code leaves their kernels out (ose_marl.learning.rules.named); a rule that
    is named but off (a baseline) keeps its type: the baseline shares its variant's kernels. A
    combination keeps every rule's settings: all combinations share one compilation."""
    import numba

    from ose_marl.learning.rules import rule_params
    from ose_marl.learning.rules.named import is_absent

    for choice in RULE_CHOICES:
        for enabled in (True, False):
            built = rule_params(EliminationConfig(rule=choice, enabled=enabled))
            single = "+" not in choice
            assert [is_absent(getattr(built, rule.name)) for rule in RULES] == [
                single and rule.name != choice for rule in RULES
            ]
    paper, baseline = (rule_params(EliminationConfig(enabled=on)) for on in (True, False))
    bounded = rule_params(EliminationConfig(rule="path_bound"))
    assert numba.typeof(paper) == numba.typeof(baseline) != numba.typeof(bounded)
    combinations = {
        numba.typeof(rule_params(EliminationConfig(rule=choice)))
        for choice in RULE_CHOICES
        if "+" in choice
    }
    assert len(combinations) == 1
    assert type(paper.dead_end).__name__ == "DeadEndParamsAbsent"
    assert paper.dead_end == rule_params(EliminationConfig(rule="dead_end")).dead_end._replace(
        on=False
    )


def test_a_rules_own_section_is_a_field_of_the_elimination_config():
    from dataclasses import fields

    names = {item.name for item in fields(EliminationConfig)}
    for rule in RULES:
        assert rule.section is None or rule.section in names
