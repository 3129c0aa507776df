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
