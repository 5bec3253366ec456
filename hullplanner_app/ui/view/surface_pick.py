"""Clicking a mesh layer of the 3-D view: the point and the face normal under the cursor.

While active, the view's mouse is the picker's: a click (press and release within
4 pixels; a drag does nothing) on the layer's mesh gives ``on_pick(point, normal)``,
the normal turned towards the camera; Esc stops.
The Planner's "Add by picking" uses it on the final mesh; the pick itself is the view's
picker's (ui/view/picking.py), as for the hover readout and the distance tool.
"""

from __future__ import annotations

from typing import Callable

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
        (and ``on_pick`` called). The view's one picker (ui/view/picking.py) does it."""
        if self.viewport.actors.get(self.layer) is None or self.mesh_of() is None:
            return False
        hit = self.viewport.picker.pick_surface(x_px, y_px, [self.layer])
        if hit is None or hit.normal is None:
            self.status("Nothing under the cursor; click on the mesh.")
            return False
        self.on_pick(hit.point, hit.normal)
        return True
