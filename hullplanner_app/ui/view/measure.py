"""The distance tool (View > Measure Distance): two clicks on anything shown in the 3-D view
give a line between them and its length in metres, in the view and in the status bar.

Each end snaps to what the view's picker (ui/view/picking.py) hits under the cursor: a
point's or a station's own position, or the point of the surface under it. A third click
starts a new measurement; Esc (or the action again) ends the tool and clears its marks.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from PySide6 import QtCore

from hullplanner_app.ui.view.layer_list import layer_title
from hullplanner_app.ui.view.pick_readout import CLICK_PX

LINE_LAYER, LABEL_LAYER = "measure", "measure: distance"
COLOUR = "#f2f2f2"  # white: the plan has yellow, red, cyan and green, the unseeable faces violet


class MeasureTool(QtCore.QObject):
    """``measured(distance_m, text)`` after each second click; ``active_changed(bool)``."""

    measured = QtCore.Signal(float, str)
    active_changed = QtCore.Signal(bool)

    def __init__(self, viewport, status, parent=None):
        """``status(sentence)`` shows the tool's word to the operator (the window's status bar)."""
        super().__init__(parent or viewport)
        self.viewport, self.status = viewport, status
        self.active = False
        self.ends: list[tuple[np.ndarray, str]] = []  # (point, what it is on)
        self.distance_m: float | None = None
        self._press = None

    def set_active(self, on: bool) -> None:
        if on == self.active:
            return
        self.active = on
        widget = self.viewport.plotter
        if on:
            widget.installEventFilter(self)
            widget.setCursor(QtCore.Qt.CrossCursor)
            widget.setFocus()
            self.status("Measure: click two places on the points or a surface; Esc to stop.")
        else:
            widget.removeEventFilter(self)
            widget.unsetCursor()
            self.ends, self.distance_m = [], None
            self._draw()
            self.status("")
        self.active_changed.emit(on)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt's name)
        t = event.type()
        if t == QtCore.QEvent.MouseButtonPress and event.button() == QtCore.Qt.LeftButton:
            self._press = event.position()
            return True
        if t == QtCore.QEvent.MouseButtonRelease and event.button() == QtCore.Qt.LeftButton and self._press:
            start, self._press = self._press, None
            p = event.position()
            if abs(p.x() - start.x()) + abs(p.y() - start.y()) <= CLICK_PX:
                self.click(p.x(), p.y())
            return True
        if t == QtCore.QEvent.KeyPress and event.key() == QtCore.Qt.Key_Escape:
            self.set_active(False)
            return True
        return False

    def click(self, x_px: float, y_px: float) -> bool:
        """One end at widget pixel (x, y), y down; False when nothing is under it."""
        pick = self.viewport.picker.pick(x_px, y_px)
        if pick is None:
            self.status("Measure: nothing under the cursor; click on the points or a surface.")
            return False
        if len(self.ends) == 2:
            self.ends, self.distance_m = [], None  # a third click starts again
        what = "station" if pick.layer == "plan: stations" else \
            "point" if pick.layer == "cloud" else layer_title(pick.layer).lower()
        self.ends.append((np.asarray(pick.point, np.float64), what))
        if len(self.ends) == 1:
            self.status(f"Measure: from the {what} at {_xyz(pick.point)}; click the other end (Esc to stop).")
        else:
            (a, wa), (b, wb) = self.ends
            d = b - a
            self.distance_m = float(np.linalg.norm(d))
            text = (f"Distance {self.distance_m:.3f} m (horizontal {float(np.hypot(d[0], d[1])):.3f} m, "
                    f"vertical {abs(float(d[2])):.3f} m), {wa} to {wb}; Esc ends")
            self.status(text)
            self.measured.emit(self.distance_m, text)
        self._draw()
        return True

    def _draw(self) -> None:
        viewport, plotter = self.viewport, self.viewport.plotter
        viewport.remove(LINE_LAYER)
        viewport.remove(LABEL_LAYER)
        if self.ends:
            points = np.array([p for p, _ in self.ends])
            poly = pv.PolyData(points)
            if len(points) == 2:
                poly.lines = np.array([2, 0, 1])
            actor = plotter.add_mesh(poly, color=COLOUR, line_width=3, point_size=12, render_points_as_spheres=True,
                                     reset_camera=False, pickable=False)
            viewport.add_actor(LINE_LAYER, actor)
        if self.distance_m is not None:
            middle = points.mean(axis=0, keepdims=True)
            viewport.add_actor(LABEL_LAYER, plotter.add_point_labels(
                middle, [f"{self.distance_m:.2f} m"], font_size=16, text_color="black", shape_color=COLOUR,
                shape_opacity=0.8, point_size=1, always_visible=True, reset_camera=False, pickable=False))
        plotter.render()


def _xyz(point) -> str:
    return "(" + ", ".join(f"{float(v):.2f}" for v in point) + ") m"
