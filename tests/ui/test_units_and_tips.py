"""Every figure and field of the Survey, Cleaning, Components, Meshing, Uncertainty and Planner panels
and of the status bar says what it is (a tooltip) and in which unit (issue 17)."""

from __future__ import annotations

import pytest
from PySide6 import QtWidgets

pytestmark = pytest.mark.gui

PANELS = ("survey", "cleaning", "components", "meshing", "uncertainty", "planner")
FIELDS = (QtWidgets.QAbstractButton, QtWidgets.QAbstractSpinBox, QtWidgets.QComboBox, QtWidgets.QSlider,
          QtWidgets.QTableWidget, QtWidgets.QListWidget)
NO_UNIT = ("Source", "Imported as", "Colour by", "Seed")  # rows that are words or a name (a seed), not figures


def _spin_of(field):
    if isinstance(field, QtWidgets.QAbstractSpinBox):
        return field
    boxes = field.findChildren(QtWidgets.QAbstractSpinBox) if isinstance(field, QtWidgets.QWidget) else []
    return boxes[0] if boxes else None


def test_every_field_and_figure_has_a_tip_and_a_unit(window):
    missing, unitless = [], []
    for key in PANELS:
        panel = getattr(window, f"{key}_panel")
        for cls in FIELDS:
            for widget in panel.findChildren(cls):
                if type(widget).__name__ == "QAbstractButton" or isinstance(widget.parent(), QtWidgets.QAbstractSpinBox):
                    continue  # a table's corner button, a spin box's own arrows
                if not widget.toolTip():
                    missing.append(f"{key}: {type(widget).__name__} {getattr(widget, 'text', lambda: '')()!r}")
        for form in panel.findChildren(QtWidgets.QFormLayout):
            for row in range(form.rowCount()):
                item = form.itemAt(row, QtWidgets.QFormLayout.LabelRole)
                if item is None or item.widget() is None:
                    continue
                label = item.widget()
                if not label.toolTip():
                    missing.append(f"{key}: the row label {label.text()!r}")
                field = form.itemAt(row, QtWidgets.QFormLayout.FieldRole)
                field = field.widget() or field.layout()
                if isinstance(field, QtWidgets.QLabel) and not field.toolTip():
                    missing.append(f"{key}: the figure of {label.text()!r}")
                spin = _spin_of(field) if isinstance(field, QtWidgets.QWidget) else None
                if spin is None and isinstance(field, QtWidgets.QLayout):
                    widgets = [field.itemAt(k).widget() for k in range(field.count())]
                    spin = next((w for w in widgets if isinstance(w, QtWidgets.QAbstractSpinBox)), None)
                figure = isinstance(field, QtWidgets.QLabel) or spin is not None
                if figure and label.text() not in NO_UNIT and "(" not in label.text() and not (
                        spin is not None and getattr(spin, "suffix", lambda: "")().strip()):
                    unitless.append(f"{key}: {label.text()!r}")
    bar = window.statusBar()
    for widget in (window.points_label, window.pick_label):
        assert widget.parent() is not None and bar.isAncestorOf(widget)
        if not widget.toolTip():
            missing.append(f"status bar: {widget.text()!r}")
    assert not missing, missing
    assert not unitless, unitless
