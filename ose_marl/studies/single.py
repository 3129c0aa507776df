"""``ose-marl experiment`` and ``ose-marl sweep`` as studies: configurations (with a sweep's
labels and baseline groups) and no report of their own beyond the experiment's files; the
runner (:func:`ose_marl.studies.runner.run_study`) does the rest."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ose_marl.config import TrainConfig
from ose_marl.running.experiments import ExperimentResult
from ose_marl.studies.runner import StudyContext


@dataclass(frozen=True)
class Configurations:
    """Configurations run as they are: ``experiment``'s variants, or a sweep's grid points
    (``labels`` and ``groups`` as :func:`ose_marl.running.experiments.run_experiment` takes
    them)."""

    configs: Sequence[TrainConfig]
    names: Sequence[str] | None = None
    group_numbers: Sequence[int] | None = None
    files: tuple[str, ...] = ()

    def configurations(self) -> list[TrainConfig]:
        return list(self.configs)

    def labels(self) -> list[str] | None:
        return None if self.names is None else list(self.names)

    def groups(self) -> list[int] | None:
        return None if self.group_numbers is None else list(self.group_numbers)

    def report(self, result: ExperimentResult, context: StudyContext) -> None:
        return None
