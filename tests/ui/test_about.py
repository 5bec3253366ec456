"""The About box names the libraries with their installed versions."""

from __future__ import annotations

import importlib.metadata

from PySide6 import QtWidgets


def test_about_lists_fast_tsp_with_its_version(window, monkeypatch):
    shown = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "about", lambda parent, title, text: shown.append((title, text)))
    window.about()
    (title, text), = shown
    assert title == "About HullPlanner"
    assert f"fast-tsp {importlib.metadata.version('fast-tsp')}" in text and "OMPL" in text
