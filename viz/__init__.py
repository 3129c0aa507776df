"""The rerun dashboard of ose-marl: record training runs, read recordings back, view them.

>>> from viz import RunRecorder                     # doctest: +SKIP
>>> train(config, recorder=RunRecorder())           # doctest: +SKIP
>>> read_metrics("recordings/paper__q_lambda__p5__seed0.rrd")   # doctest: +SKIP

The entity paths of a recording are a stable contract, documented in ``docs/dashboard.md``.
"""

from viz.blueprint import dashboard_blueprint
from viz.reader import (
    Recording,
    RecordingError,
    load_recording,
    read_masks,
    read_metrics,
    read_run_config,
    read_values,
)
from viz.recorder import RunRecorder

__all__ = [
    "Recording",
    "RecordingError",
    "RunRecorder",
    "dashboard_blueprint",
    "load_recording",
    "read_masks",
    "read_metrics",
    "read_run_config",
    "read_values",
]
