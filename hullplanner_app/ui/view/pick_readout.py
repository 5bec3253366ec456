"""The status bar's readout of what is under the cursor in the 3-D view, as CloudCompare's
point picking and QGroundControl's hover give it: the position (hull frame, metres, and
the depth below the water surface), and whichever apply: a point's intensity, kept or
removed and component; a face's variance and component; a station's number, heading and
arrival.

The mouse's moves only note the cursor: a timer picks (ui/view/picking.py) at most once
per ``PERIOD_MS``, never while a button is held (the camera turns), so the GUI thread is
never held by the moves themselves. A click on a station emits ``station_clicked``.
"""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document.project import UNASSIGNED
from hullplanner_app.core.document.results import FINAL_MESH, site_of, variance
from hullplanner_app.core.survey.site import Site, bow_heading_deg
from hullplanner_app.ui.view.layer_list import layer_title
from hullplanner_app.ui.view.picking import Pick

PERIOD_MS = 50  # at most one pick per 50 ms of hovering (20 a second)
CLICK_PX = 4  # a press and release this near each other is a click, not a drag


class HoverReadout(QtCore.QObject):
    """Follows the cursor over ``window.viewport`` and emits ``changed(text)`` (empty when the
    cursor is over nothing or leaves the view) and ``station_clicked(index)``, 0 first."""

    changed = QtCore.Signal(str)
    station_clicked = QtCore.Signal(int)

    def __init__(self, window, parent=None):
        super().__init__(parent or window)
        self.window = window
        self.viewport = window.viewport
        self.picks = 0  # picks made (the throttle's count, for checks)
        self.last: Pick | None = None
        self.text = ""
        self._xy: tuple[float, float] | None = None
        self._press: tuple[float, float] | None = None
        self._timer = QtCore.QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(PERIOD_MS)
        self._timer.timeout.connect(self._pick_now)
        widget = self.viewport.plotter
        widget.setMouseTracking(True)  # moves without a button held reach the filter
        widget.installEventFilter(self)
        window.project_changed.connect(self._again)  # an edit, a new plan: what is under the cursor may differ

    def _again(self) -> None:
        if self._xy is not None and not self._timer.isActive():
            self._timer.start()  # after the view's refresh of this turn

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt's name)
        t = event.type()
        if t == QtCore.QEvent.MouseMove:
            if event.buttons() == QtCore.Qt.NoButton:
                p = event.position()
                self._xy = (p.x(), p.y())
                if not self._timer.isActive():
                    self._timer.start()
        elif t == QtCore.QEvent.Leave:
            self._xy = None
            self._timer.stop()
            self._set(None)
        elif t == QtCore.QEvent.MouseButtonPress and event.button() == QtCore.Qt.LeftButton:
            p = event.position()
            self._press = (p.x(), p.y())
        elif t == QtCore.QEvent.MouseButtonRelease and event.button() == QtCore.Qt.LeftButton and self._press:
            p, start = event.position(), self._press
            self._press = None
            if abs(p.x() - start[0]) + abs(p.y() - start[1]) <= CLICK_PX:
                found = self.viewport.picker.pick(p.x(), p.y())  # a station the hull hides is not clicked
                if found is not None and found.layer == "plan: stations":
                    self.station_clicked.emit(found.index)
        return False  # the view still gets every event (turning, zooming)

    def _pick_now(self) -> None:
        if self._xy is None or getattr(self.viewport.plotter, "_closed", False):
            return  # the cursor left, or the window closes
        self.picks += 1
        self._set(self.viewport.picker.pick(*self._xy))

    def _set(self, pick: Pick | None) -> None:
        self.last = pick
        text = "" if pick is None else describe(pick, self.window)
        if text != self.text:
            self.text = text
            self.changed.emit(text)


def _site(project) -> Site:
    try:
        return site_of(project)
    except InputError:
        return Site()


def position_text(point, site: Site) -> str:
    x, y, z = (float(v) for v in point)
    return f"x {x:.2f} m, y {y:.2f} m, z {z:.2f} m, depth {float(site.depth_m(z)):.2f} m"


def _component_name(project, cid: int) -> str:
    if cid == UNASSIGNED:
        return "unassigned"
    return next((c.name for c in project.components if c.id == cid), f"#{cid}")


def describe(pick: Pick, window) -> str:
    """One line for the status bar: what ``pick`` hit, where, and its figures."""
    project = window.project
    where = position_text(pick.point, _site(project))
    if pick.layer == "cloud" and project.cloud is not None and 0 <= pick.index < len(project.cloud):
        i = pick.index
        kept = bool(project.layers["keep"][i]) if "keep" in project.layers else True
        parts = [f"Point {i:,} ({'kept' if kept else 'removed'}): {where}"]
        intensity = project.cloud.attributes.get("intensity")
        if intensity is not None:
            parts.append(f"intensity {float(intensity[i]):.0f}")
        if "component" in project.layers:
            parts.append(f"component {_component_name(project, int(project.layers['component'][i]))}")
        return " · ".join(parts)
    if pick.layer == "plan: stations":
        return _station_text(pick, window, where)
    parts = [f"{layer_title(pick.layer)}, face {pick.index:,}: {where}"]
    mesh = _mesh_of(pick.layer, window)
    if pick.layer.startswith("component: "):
        parts.append(f"component {pick.layer[len('component: '):]}")
    elif mesh is not None and pick.vertices is not None and "component" in mesh.vertex_attributes:
        comp = np.asarray(mesh.vertex_attributes["component"])[pick.vertices]
        values, counts = np.unique(comp, return_counts=True)
        parts.append(f"component {_component_name(project, int(values[np.argmax(counts)]))}")
    if pick.layer == "uncertainty":
        shown = getattr(window.uncertainty_panel, "result", None)
        var = shown.variance if shown is not None else variance(project)
        if var is not None and pick.vertices is not None and np.all(pick.vertices < len(var)):
            w = pick.weights if pick.weights is not None else np.full(len(pick.vertices), 1 / len(pick.vertices))
            parts.append(f"variance {float(np.dot(w, np.asarray(var)[pick.vertices])):.3g} m²")
    return " · ".join(parts)


def _mesh_of(layer: str, window):
    if layer in window.viewport.meshes:
        return window.viewport.meshes[layer]
    if layer == "uncertainty":  # drawn over the whole final mesh (ui/panels/uncertainty_panel.py)
        return window.uncertainty_panel._mesh() if window.project is not None else None
    return window.project.meshes.get(FINAL_MESH) if layer == FINAL_MESH else None


def _station_text(pick: Pick, window, where: str) -> str:
    try:
        mission = window.planner_panel.mission()
    except InputError:
        mission = None
    if mission is None or not 0 <= pick.index < len(mission.stations):
        return f"Station {pick.index + 1}: {where}"
    station = mission.stations[pick.index]
    # as the waypoint table reads it: compass degrees true with a georeference, else clockwise from the bow
    origin = _site(window.project).origin()
    if origin is not None:
        heading = f"heading {float(origin.compass_heading_deg([station.heading_rad])[0]) % 360:.1f}° true"
    else:
        heading = f"heading {float(bow_heading_deg(np.array([station.heading_rad]))[0]) % 360:.1f}° from the bow, clockwise"
    return (f"Station {pick.index + 1} of {len(mission.stations)}: {where} · {heading} · "
            f"arrival {station.arrival_s:.0f} s ({station.arrival_s / 60:.1f} min) · dwell {station.dwell_s:.0f} s")
