"""Which rules a configuration names, as compiled code tells them apart: by the type of each
rule's settings, so that the kernels compiled for a configuration hold only the rules it names.

Each rule's ``params(elimination)`` returns its settings' ``NamedTuple``; for a configuration
whose ``rule`` names another rule alone, :func:`ose_marl.learning.rules.rule_params` passes them
on as :func:`absent` makes them, an instance of a subclass of their own (a combination of rules
keeps every rule's). numba compiles a function for each type of its arguments, so the episode
protocol and the engine's kernel are compiled once per rule named alone (``ose``, the paper's,
for ``train``, ``table1`` and the baselines alike; ``path_bound``; ``dead_end``) and once for the
combinations, and :func:`if_named` calls a rule's kernel there only when the rule is present: for
the others no call is typed, and the kernel is neither compiled nor linked in. A rule that is
present but off (elimination disabled) is a branch never taken.
"""

from __future__ import annotations

from numba.core import types
from numba.extending import overload

#: The class attribute that marks the settings of a rule the configuration does not name.
ABSENT = "absent"

#: Each rule's settings class -> the subclass that marks it not named (:func:`absent_of`).
_ABSENT_CLASSES: dict[type, type] = {}


def absent_of(params_class: type):
    """The class decorator that declares its class, a subclass of the rule settings' class
    ``params_class`` defined in the rule's module (so that numba's cache can pickle its type),
    the settings of a rule the configuration does not name."""

    def register(absent_class: type) -> type:
        if not issubclass(absent_class, params_class) or absent_class.__slots__ != ():
            raise TypeError(
                f"{absent_class.__name__} must subclass {params_class.__name__} with __slots__ = ()"
            )
        setattr(absent_class, ABSENT, True)
        _ABSENT_CLASSES[params_class] = absent_class
        return absent_class

    return register


def absent(params):
    """``params``, a rule's settings, as those of a rule the configuration does not name."""
    return _ABSENT_CLASSES[type(params)](*params)


def is_absent(params) -> bool:
    """Whether ``params`` are the settings of a rule the configuration does not name."""
    return _marks_absent(type(params))


def _marks_absent(params_class: type) -> bool:
    """Whether ``params_class`` is a class that :func:`absent_of` declared."""
    return getattr(params_class, ABSENT, False)


def if_named(kernel, params, arguments):
    """``kernel(*arguments)`` when ``params`` (a rule's settings) are those of a named rule, else
    0: in compiled code decided when it compiles, so that no call of ``kernel`` is typed for a
    rule that is not named. ``kernel`` returns how many states it eliminated.

    The arguments come as one tuple: with ``*arguments`` (numba's star arguments) the step ran
    13% slower under path-bound elimination (``benchmarks/bench_kernel_ab.py``). The choice is
    compiled as a call, not inlined by numba: with ``inline="always"`` on numba 0.68 the runs'
    results changed, also for configurations that never take the branch."""
    return 0 if is_absent(params) else kernel(*arguments)


@overload(if_named)
def _if_named(kernel, params, arguments):
    if isinstance(params, types.BaseNamedTuple) and _marks_absent(params.instance_class):
        return lambda kernel, params, arguments: 0
    return lambda kernel, params, arguments: kernel(*arguments)
