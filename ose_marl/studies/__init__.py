"""The study layer: every study a short declaration over one runner (issue 18).

A study declares what it runs and what it reports (:class:`~ose_marl.studies.runner.Study`);
:func:`~ose_marl.studies.runner.run_study` owns everything else: the output folder (created and
probed before any run), one lock over the whole study, resume, the backend, the statistics and
the recording. Studies on the runner: :mod:`ose_marl.studies.paper` (``table1``).
"""

from ose_marl.studies.runner import Study, StudyContext, StudyResult, run_study

__all__ = ["Study", "StudyContext", "StudyResult", "run_study"]
