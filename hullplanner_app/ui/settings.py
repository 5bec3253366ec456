"""Settings that persist between runs (window layout, last folders, recent files)."""

from __future__ import annotations

import os

from PySide6 import QtCore


def app_settings() -> QtCore.QSettings:
    """QSettings for HullPlanner; ``HULLPLANNER_SETTINGS_DIR`` keeps them in a folder
    of its own (the tests use it so they never touch a person's settings)."""
    folder = os.environ.get("HULLPLANNER_SETTINGS_DIR")
    if folder:
        return QtCore.QSettings(os.path.join(folder, "hullplanner.ini"), QtCore.QSettings.IniFormat)
    return QtCore.QSettings("HullPlanner", "HullPlanner")
