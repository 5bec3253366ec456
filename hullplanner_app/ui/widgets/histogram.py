"""A histogram drawn with Qt's own painter: counts per bin on a log axis and one marked
value (the Cleaning panel's echo intensities and threshold).

Painting 64 bars with QPainter takes well under a millisecond; the matplotlib canvas it
replaces took 30-50 ms of the GUI thread at every edit (its transforms and text).
"""

from __future__ import annotations

import math

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

BAR = QtGui.QColor("#4a7ab0")
MARK = QtGui.QColor("#d04020")


class Histogram(QtWidgets.QWidget):
    """``set_data(counts, edges)`` (None: empty), ``set_marker(x)``; x from ``x_range``."""

    def __init__(self, x_range: tuple[float, float] = (0.0, 255.0), x_ticks=(0, 50, 100, 150, 200, 250),
                 parent=None):
        super().__init__(parent)
        self.x_range, self.x_ticks = x_range, x_ticks
        self.counts: np.ndarray | None = None
        self.edges: np.ndarray | None = None
        self.marker: float | None = None
        self.setMinimumHeight(110)
        self.setSizePolicy(QtWidgets.QSizePolicy.Expanding, QtWidgets.QSizePolicy.Preferred)

    def set_data(self, counts: np.ndarray | None, edges: np.ndarray | None) -> None:
        self.counts = None if counts is None else np.asarray(counts, np.float64)
        self.edges = None if edges is None else np.asarray(edges, np.float64)
        self.update()

    def set_marker(self, x: float | None) -> None:
        self.marker = x
        self.update()

    def sizeHint(self) -> QtCore.QSize:  # noqa: N802 (Qt's name)
        return QtCore.QSize(270, 126)

    def _plot_rect(self, metrics: QtGui.QFontMetrics) -> QtCore.QRectF:
        left = metrics.horizontalAdvance("100000") + 6
        return QtCore.QRectF(left, 4, max(10, self.width() - left - 6), max(10, self.height() - metrics.height() - 10))

    def paintEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        painter = QtGui.QPainter(self)
        font = painter.font()
        font.setPointSizeF(max(6.0, font.pointSizeF() * 0.8))
        painter.setFont(font)
        metrics = QtGui.QFontMetrics(font)
        plot = self._plot_rect(metrics)
        painter.fillRect(self.rect(), self.palette().base())
        lo, hi = self.x_range

        def x_of(value: float) -> float:
            return plot.left() + (value - lo) / (hi - lo) * plot.width()

        top = 1.0
        if self.counts is not None and np.any(self.counts > 0):
            top = 10 ** math.ceil(math.log10(float(self.counts.max())))
        decades = max(1, int(round(math.log10(top))))

        def y_of(count: float) -> float:  # log axis from 1 (bottom) to ``top``
            return plot.bottom() - (math.log10(max(count, 1.0)) / decades) * plot.height()

        text = self.palette().color(QtGui.QPalette.Text)
        painter.setPen(QtGui.QPen(text.lighter(180) if text.lightness() < 128 else text.darker(180), 0))
        for d in range(decades + 1):  # decade grid lines with plain labels (1, 10, 100...)
            y = y_of(10 ** d)
            painter.drawLine(QtCore.QPointF(plot.left(), y), QtCore.QPointF(plot.right(), y))
        painter.setPen(text)
        for d in range(decades + 1):
            y = y_of(10 ** d)
            label = f"{10 ** d:g}"
            painter.drawText(QtCore.QRectF(0, y - metrics.height() / 2, plot.left() - 4, metrics.height()),
                             QtCore.Qt.AlignRight | QtCore.Qt.AlignVCenter, label)
        for tick in self.x_ticks:
            x = x_of(tick)
            painter.drawLine(QtCore.QPointF(x, plot.bottom()), QtCore.QPointF(x, plot.bottom() + 3))
            painter.drawText(QtCore.QRectF(x - 20, plot.bottom() + 3, 40, metrics.height()),
                             QtCore.Qt.AlignHCenter | QtCore.Qt.AlignTop, f"{tick:g}")
        if self.counts is not None and self.edges is not None:
            painter.setPen(QtCore.Qt.NoPen)
            painter.setBrush(BAR)
            for count, a, b in zip(self.counts, self.edges[:-1], self.edges[1:]):
                if count > 0:
                    y = y_of(count)
                    painter.drawRect(QtCore.QRectF(x_of(a), y, max(1.0, x_of(b) - x_of(a)), plot.bottom() - y))
        if self.marker is not None:
            painter.setPen(QtGui.QPen(MARK, 2))
            x = x_of(self.marker)
            painter.drawLine(QtCore.QPointF(x, plot.top()), QtCore.QPointF(x, plot.bottom()))
        painter.setPen(text)
        painter.setBrush(QtCore.Qt.NoBrush)
        painter.drawRect(plot)
        painter.end()
