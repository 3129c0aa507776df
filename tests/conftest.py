"""Settings every test shares."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True, scope="session")
def _rerun_writes_nothing_home(tmp_path_factory: pytest.TempPathFactory):
    """rerun's SDK and CLI keep config and analytics under the home folder unless CI is set."""
    patch = pytest.MonkeyPatch()
    patch.setenv("CI", "true")
    patch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("xdg")))
    yield
    patch.undo()


@pytest.fixture(scope="session")
def recorded(tmp_path_factory: pytest.TempPathFactory):
    """``SHORT`` (tests/short_run.py) trained once and recorded: ``(path, TrainResult)``."""
    from short_run import SHORT

    from ose_marl.training import train
    from viz import RunRecorder

    path = tmp_path_factory.mktemp("run") / "short.rrd"
    return path, train(SHORT, recorder=RunRecorder(path))
