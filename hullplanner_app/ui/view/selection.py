"""Screen-space selection in the 3-D view, as CloudCompare's segmentation tool does it.

The lasso is a free-hand polygon drawn with the left mouse button over the view
(the camera does not move while it is on); the points are tested against it
after projecting them with the current camera. The box is an axis-aligned VTK box
widget that the operator drags into place.
"""

from __future__ import annotations

import numpy as np
import vtk
from PySide6 import QtCore

from hullplanner_app.core.cleaning.cleaning import box_mask, polygon_mask


class LassoTool(QtCore.QObject):
    """Draws a polygon over the viewport; emits ``finished`` with its pixel vertices (K, 2), y down."""

    finished = QtCore.Signal(object)
    active_changed = QtCore.Signal(bool)

    def __init__(self, viewport):
        super().__init__(viewport)
        self.viewport = viewport
        self.widget = viewport.plotter
        self.active = False
        self._points: list[tuple[float, float]] = []
        self._drawing = False
        self._poly = vtk.vtkPolyData()
        mapper = vtk.vtkPolyDataMapper2D()
        mapper.SetInputData(self._poly)
        self._actor = vtk.vtkActor2D()
        self._actor.SetMapper(mapper)
        self._actor.GetProperty().SetColor(1.0, 0.85, 0.1)
        self._actor.GetProperty().SetLineWidth(2)
        self._actor.VisibilityOff()
        self.widget.renderer.AddViewProp(self._actor)

    def set_active(self, on: bool) -> None:
        if on == self.active:
            return
        self.active = on
        if on:
            self.widget.installEventFilter(self)
            self.widget.setCursor(QtCore.Qt.CrossCursor)
        else:
            self.widget.removeEventFilter(self)
            self.widget.unsetCursor()
            self._clear()
        self.active_changed.emit(on)

    def eventFilter(self, obj, event) -> bool:
        t = event.type()
        if t == QtCore.QEvent.MouseButtonPress and event.button() == QtCore.Qt.LeftButton:
            self._drawing = True
            self._points = [self._xy(event)]
            return True
        if t == QtCore.QEvent.MouseMove and self._drawing:
            x, y = self._xy(event)
            px, py = self._points[-1]
            if abs(x - px) + abs(y - py) >= 2:
                self._points.append((x, y))
                self._draw()
            return True
        if t == QtCore.QEvent.MouseButtonRelease and self._drawing and event.button() == QtCore.Qt.LeftButton:
            self._drawing = False
            self._points.append(self._xy(event))
            polygon = np.array(self._points, dtype=float)
            self._clear()
            if len(np.unique(polygon, axis=0)) >= 3:
                self.finished.emit(polygon)
            return True
        if t == QtCore.QEvent.KeyPress and event.key() == QtCore.Qt.Key_Escape:
            self.set_active(False)
            return True
        return t in (QtCore.QEvent.MouseButtonPress, QtCore.QEvent.MouseButtonRelease, QtCore.QEvent.MouseButtonDblClick,
                     QtCore.QEvent.Wheel) or (t == QtCore.QEvent.MouseMove and self._drawing)

    @staticmethod
    def _xy(event) -> tuple[float, float]:
        p = event.position()
        return float(p.x()), float(p.y())

    def _draw(self) -> None:
        h = self.widget.height()
        ratio = self.widget.devicePixelRatioF()
        pts = vtk.vtkPoints()
        for x, y in self._points:
            pts.InsertNextPoint(x * ratio, (h - y) * ratio, 0.0)
        lines = vtk.vtkCellArray()
        lines.InsertNextCell(len(self._points) + 1)
        for i in range(len(self._points)):
            lines.InsertCellPoint(i)
        lines.InsertCellPoint(0)
        self._poly.SetPoints(pts)
        self._poly.SetLines(lines)
        self._poly.Modified()
        self._actor.VisibilityOn()
        self.widget.render()

    def _clear(self) -> None:
        self._points = []
        self._drawing = False
        self._actor.VisibilityOff()
        self.widget.render()


def view_projection(viewport) -> tuple[np.ndarray, int, int]:
    """The current camera's world-to-clip matrix and the view size in widget pixels."""
    plotter = viewport.plotter
    w, h = plotter.width(), plotter.height()
    camera = plotter.renderer.GetActiveCamera()
    matrix = camera.GetCompositeProjectionTransformMatrix(w / max(h, 1), -1, 1)
    return np.array([[matrix.GetElement(i, j) for j in range(4)] for i in range(4)]), w, h


def points_in_lasso(viewport, points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    m, w, h = view_projection(viewport)
    return polygon_mask(points, m, w, h, polygon)


class BoxTool(QtCore.QObject):
    """An axis-aligned box widget; ``bounds`` follows the operator's drags."""

    def __init__(self, viewport):
        super().__init__(viewport)
        self.viewport = viewport
        self.bounds: np.ndarray | None = None

    @property
    def active(self) -> bool:
        return self.bounds is not None

    def show(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self.hide()
        self.bounds = np.array([lo, hi], dtype=float)
        plotter = self.viewport.plotter
        plotter.add_box_widget(self._moved, bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]),
                               rotation_enabled=False, color="orange", outline_translation=True, pass_widget=False)

    def _moved(self, box) -> None:
        b = box.bounds
        self.bounds = np.array([[b[0], b[2], b[4]], [b[1], b[3], b[5]]])

    def inside(self, points: np.ndarray) -> np.ndarray:
        return box_mask(points, self.bounds[0], self.bounds[1])

    def hide(self) -> None:
        if self.bounds is not None:
            self.viewport.plotter.clear_box_widgets()
        self.bounds = None
