"""Shared fixtures: small simulated surveys, made once per test session."""

from __future__ import annotations

import os
from dataclasses import replace

import pytest

# GUI tests must never touch a person's settings
os.environ.setdefault("HULLPLANNER_SETTINGS_DIR", os.path.join(os.path.dirname(__file__), ".settings-unused"))


@pytest.fixture(scope="session")
def small_survey():
    """A quick Nantucket-scale survey (sparse frames) and its truth."""
    from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, simulate
    from hullplanner_app.core.survey.stern import build_stern

    pattern = replace(PRESET_PATTERNS["nantucket"], frame_spacing_m=0.6)
    return simulate(build_stern("nantucket"), pattern=pattern, seed=5)


@pytest.fixture(scope="session")
def small_survey_folder(small_survey, tmp_path_factory):
    from hullplanner_app.core.survey.simulator import save_simulation

    folder = tmp_path_factory.mktemp("survey")
    save_simulation(small_survey, folder)
    return folder


def pytest_collection_modifyitems(config, items):
    """The longest tests first (slow, then the GUI ones), so that with several workers
    (pytest-xdist, as packaging/test.sh runs the suite) none starts last and makes the tail."""
    items.sort(key=lambda item: (item.get_closest_marker("slow") is None, item.get_closest_marker("gui") is None))


def pytest_terminal_summary(terminalreporter):
    """The GUI tests' stall figures at the end of the run (tests/ui/conftest.py)."""
    from tests.ui.conftest import report_gui_stalls

    report_gui_stalls(terminalreporter)
