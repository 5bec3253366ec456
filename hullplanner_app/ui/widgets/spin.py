"""Spin boxes made in one call: value, range, step, decimals, suffix and tooltip."""

from __future__ import annotations

from PySide6 import QtWidgets


def dspin(value, lo, hi, step, decimals, suffix, tip, special=None) -> QtWidgets.QDoubleSpinBox:
    box = QtWidgets.QDoubleSpinBox()
    box.setRange(lo, hi)
    box.setDecimals(decimals)
    box.setSingleStep(step)
    box.setValue(value)
    box.setSuffix(suffix)
    box.setToolTip(tip)
    if special:
        box.setSpecialValueText(special)
    return box


def ispin(value, lo, hi, tip, suffix="") -> QtWidgets.QSpinBox:
    box = QtWidgets.QSpinBox()
    box.setRange(lo, hi)
    box.setValue(value)
    box.setSuffix(suffix)
    box.setToolTip(tip)
    return box
