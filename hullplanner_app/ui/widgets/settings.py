"""Settings that persist between runs (window layout, last folders, recent files, autosave)."""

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


def autosave_folder() -> str:
    """Where autosaved versions live: beside the settings file when
    ``HULLPLANNER_SETTINGS_DIR`` is set, else in the user's application data folder."""
    folder = os.environ.get("HULLPLANNER_SETTINGS_DIR")
    if not folder:
        folder = QtCore.QStandardPaths.writableLocation(QtCore.QStandardPaths.AppDataLocation) or os.path.expanduser(
            "~/.local/share/HullPlanner")
    return os.path.join(folder, "autosave")


def setting(key: str, default, kind=int):
    """A typed value from the settings (QSettings hands back strings from INI files)."""
    try:
        return kind(app_settings().value(key, default))
    except (TypeError, ValueError):
        return default
