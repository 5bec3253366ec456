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


def label_rows(form: QtWidgets.QFormLayout) -> None:
    """Every row label of ``form`` without a tooltip takes its field's (the field's own
    widget, or the first widget of a row that is a layout), so hovering the label explains it."""
    for row in range(form.rowCount()):
        label_item = form.itemAt(row, QtWidgets.QFormLayout.LabelRole)
        field_item = form.itemAt(row, QtWidgets.QFormLayout.FieldRole)
        if label_item is None or label_item.widget() is None or field_item is None:
            continue
        field = field_item.widget()
        if field is None and field_item.layout() is not None:
            inner = field_item.layout()
            field = next((inner.itemAt(k).widget() for k in range(inner.count()) if inner.itemAt(k).widget()), None)
        if field is not None and field.toolTip() and not label_item.widget().toolTip():
            label_item.widget().setToolTip(field.toolTip())
