"""Labels that say what a figure or field is: the unit in the text, the meaning in the tooltip."""

from __future__ import annotations

from PySide6 import QtWidgets


def label(text: str, tip: str) -> QtWidgets.QLabel:
    """A QLabel reading ``text`` (with its unit) whose tooltip is ``tip``."""
    widget = QtWidgets.QLabel(text)
    widget.setToolTip(tip)
    return widget


def explain(form: QtWidgets.QFormLayout, field: QtWidgets.QWidget, tip: str) -> None:
    """``tip`` on a form row's field and on its label, so hovering either explains it."""
    field.setToolTip(tip)
    row_label = form.labelForField(field)
    if row_label is not None:
        row_label.setToolTip(tip)
