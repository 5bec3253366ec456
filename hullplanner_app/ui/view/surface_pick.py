"""Clicking a mesh layer of the 3-D view: the point and the face normal under the cursor.

While active, the view's mouse is the picker's: a click (press and release within
4 pixels; a drag does nothing) on the layer's mesh gives ``on_pick(point, normal)``,
the normal turned towards the camera; Esc stops.
The Planner's "Add by picking" uses it on the final mesh.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import vtk
from PySide6 import QtCore


class SurfacePicker(QtCore.QObject):
    """Picks on ``viewport``'s layer ``layer`` whose mesh is ``mesh_of()``;
    ``active_changed(bool)`` follows on / off."""

    active_changed = QtCore.Signal(bool)

    def __init__(self, viewport, layer: str, mesh_of: Callable, on_pick: Callable, status: Callable, parent=None):
        """``status(sentence)`` tells the operator what happens (the window's status bar)."""
        super().__init__(parent)
        self.viewport, self.layer, self.mesh_of, self.on_pick, self.status = viewport, layer, mesh_of, on_pick, status
        self.active = False
        self._press_xy = None

    def set_active(self, on: bool) -> None:
        if on == self.active:
            return
        widget = self.viewport.plotter
        self.active = on
        if on:
            widget.installEventFilter(self)
            widget.setCursor(QtCore.Qt.CrossCursor)
        else:
            widget.removeEventFilter(self)
            widget.unsetCursor()
            self._press_xy = None
        self.active_changed.emit(on)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt's name)
        t = event.type()
        if t == QtCore.QEvent.MouseButtonPress and event.button() == QtCore.Qt.LeftButton:
            self._press_xy = event.position()
            return True
        if t == QtCore.QEvent.MouseButtonRelease and event.button() == QtCore.Qt.LeftButton and self._press_xy:
            start, self._press_xy = self._press_xy, None
            p = event.position()
            if abs(p.x() - start.x()) + abs(p.y() - start.y()) <= 4:  # a click, not a drag
                self.pick(p.x(), p.y())
            return True
        if t == QtCore.QEvent.KeyPress and event.key() == QtCore.Qt.Key_Escape:
            self.set_active(False)
            return True
        return False

    def pick(self, x_px: float, y_px: float) -> bool:
        """Pick the layer's mesh under widget pixel (x, y), y down; True if a face was hit
        (and ``on_pick`` called)."""
        actor, mesh = self.viewport.actors.get(self.layer), self.mesh_of()
        if actor is None or mesh is None:
            return False
        plotter = self.viewport.plotter
        ratio = plotter.devicePixelRatioF()
        picker = vtk.vtkCellPicker()
        picker.SetTolerance(0.0005)
        picker.PickFromListOn()
        picker.AddPickList(actor)
        if not picker.Pick(x_px * ratio, (plotter.height() - y_px) * ratio, 0, plotter.renderer):
            self.status("Nothing under the cursor; click on the mesh.")
            return False
        face = picker.GetCellId()
        if not 0 <= face < mesh.n_triangles:
            return False
        point, normal = np.array(picker.GetPickPosition()), mesh.face_normals()[face]
        if np.dot(normal, np.array(plotter.camera_position[0]) - point) < 0:
            normal = -normal  # a face wound inward: the point's side is the one the operator looks at
        self.on_pick(point, normal)
        return True
