"""The tour from above, as QGroundControl's plan map: the hull's outline seen from
above, the legs with an arrow the way each is flown, the stations numbered (station
1, the launch, in green) with a tick along the sonar's heading, the selected ones
ringed in magenta (as in the 3-D view). Axes are east and north metres from the hull
frame's origin, north up, when the project is georeferenced (core/survey/site.py: the origin and the ship heading),
with the latitude and longitude under the cursor; else the hull frame's x
(starboard) and y (forward), bow up. A click on a station selects it.

Painted with QPainter from a few hundred numbers; the hull's outline is a raster
footprint of the mesh's triangles (numpy and scipy.ndimage), worked out at the first
paint once per mesh and heading (under half a second on the full Curtiss stern, see
benchmarks/bench_plan_edit.py; nothing while the map is hidden), so repainting costs
next to nothing on the GUI thread.
"""

from __future__ import annotations

import math

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app.core.survey.site import Site

FOOTPRINT_CELLS = 320  # the footprint raster's cells along its longer side
START_COLOUR, STATION_COLOUR, SELECTED_COLOUR = "#2fb96f", "#ff5a5f", "#ff3df2"  # selected: as in the 3-D view
TOUR_COLOUR, HULL_FILL, HULL_EDGE = "#d9a400", "#b8c4d2", "#4f5d6e"


def footprint(xy: np.ndarray, faces: np.ndarray, cells: int = FOOTPRINT_CELLS):
    """The area a mesh covers seen from above: (mask (rows, cols) bool, row 0 at the
    lowest y; (x0, y0) of the lower-left corner; the cell size in metres), from its
    vertices' plan positions ``xy`` (n, 2) and its triangles. Triangles are sampled on a
    barycentric grid finer than a cell (the few more than 16 cells across: every cell
    centre they cover), gaps of a cell closed and holes filled (a hull seen from above
    has none)."""
    from scipy import ndimage

    xy = np.asarray(xy, np.float64)
    faces = np.asarray(faces, np.int64)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    span = float(max(hi - lo))
    cell = span / cells if span > 0 else 1.0
    lo = lo - 2 * cell
    shape = (int(math.ceil((hi[1] - lo[1]) / cell)) + 3, int(math.ceil((hi[0] - lo[0]) / cell)) + 3)
    mask = np.zeros(shape, bool)
    tri = xy[faces]  # (f, 3, 2)

    def mark(points: np.ndarray) -> None:
        col = np.clip(((points[:, 0] - lo[0]) / cell).astype(int), 0, shape[1] - 1)
        row = np.clip(((points[:, 1] - lo[1]) / cell).astype(int), 0, shape[0] - 1)
        mask[row, col] = True

    edges = np.ptp(tri, axis=1).max(axis=1) / cell  # each triangle's extent in cells
    levels = np.ceil(edges).astype(int)
    # triangles up to 16 cells across: points on a barycentric grid finer than a cell, in one go per level
    for level in np.unique(np.clip(levels, 1, 16)):
        pick = np.clip(levels, 1, 16) == level
        pick &= levels <= 16
        if not pick.any():
            continue
        i, j = np.meshgrid(np.arange(level + 1), np.arange(level + 1), indexing="ij")
        keep = i + j <= level
        w = np.stack([i[keep], j[keep], level - i[keep] - j[keep]], axis=1) / level  # (k, 3)
        mark(np.einsum("kc,fcd->fkd", w, tri[pick]).reshape(-1, 2))
    for t in tri[levels > 16]:  # the few big ones (a flat deck's, a cap's): the cells their area covers
        c0 = np.floor((t.min(axis=0) - lo) / cell).astype(int)
        c1 = np.ceil((t.max(axis=0) - lo) / cell).astype(int)
        cx = lo[0] + (np.arange(c0[0], c1[0] + 1) + 0.5) * cell
        cy = lo[1] + (np.arange(c0[1], c1[1] + 1) + 0.5) * cell
        px, py = np.meshgrid(cx, cy)
        a, b, c = t
        d1 = (px - b[0]) * (a[1] - b[1]) - (a[0] - b[0]) * (py - b[1])
        d2 = (px - c[0]) * (b[1] - c[1]) - (b[0] - c[0]) * (py - c[1])
        d3 = (px - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (py - a[1])
        inside = ~(((d1 < 0) | (d2 < 0) | (d3 < 0)) & ((d1 > 0) | (d2 > 0) | (d3 > 0)))
        rows, cols = np.nonzero(inside)
        mask[np.clip(rows + c0[1], 0, shape[0] - 1), np.clip(cols + c0[0], 0, shape[1] - 1)] = True
    mask = ndimage.binary_fill_holes(ndimage.binary_closing(mask, iterations=1))
    return mask, (float(lo[0]), float(lo[1])), cell


def _footprint_image(mask: np.ndarray) -> QtGui.QImage:
    """The footprint filled, its edge darker, transparent around (row 0 at the bottom)."""
    from scipy import ndimage

    edge = mask & ~ndimage.binary_erosion(mask)
    rgba = np.zeros(mask.shape + (4,), np.uint8)
    fill, line = QtGui.QColor(HULL_FILL), QtGui.QColor(HULL_EDGE)
    rgba[mask] = (fill.red(), fill.green(), fill.blue(), 200)
    rgba[edge] = (line.red(), line.green(), line.blue(), 255)
    rgba = np.ascontiguousarray(rgba[::-1])  # image rows run downward
    h, w = mask.shape
    return QtGui.QImage(rgba.data, w, h, 4 * w, QtGui.QImage.Format_RGBA8888).copy()


def nice_step(span: float, ticks: int = 6) -> float:
    """A round tick step (1, 2 or 5 times a power of ten) giving about ``ticks`` ticks."""
    raw = max(span, 1e-9) / ticks
    power = 10 ** math.floor(math.log10(raw))
    return next(m * power for m in (1, 2, 5, 10) if m * power >= raw)


class TourMap(QtWidgets.QWidget):
    """``station_clicked(index)``: the operator clicked station ``index`` (visiting order)."""

    station_clicked = QtCore.Signal(int)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumSize(260, 220)
        self.setMouseTracking(True)
        self.setToolTip("The tour from above: click a station to select it; the status line under the map gives "
                        "the position under the cursor")
        self.mission, self.site, self.rows = None, Site(), set()
        self._mesh = None
        self._footprint_key, self._footprint = None, None  # (image, (x0, y0), cell, shape) in the map's frame
        self.cursor_text = ""
        self._transform = None

    # -- data ----------------------------------------------------------------------
    def show_plan(self, mission, mesh, site: Site, rows=()) -> None:
        """Show ``mission`` over ``mesh``'s outline as ``site`` places it, ``rows`` selected.
        The outline is worked out at the first paint (so a hidden map costs nothing)."""
        self.mission, self.site, self.rows, self._mesh = mission, site, set(rows), mesh
        self._transform = None
        self.update()

    def _outline(self):
        """The footprint of the mesh shown, made once per mesh and ship heading."""
        mesh, origin = getattr(self, "_mesh", None), self.site.origin()
        key = None if mesh is None else (id(mesh), None if origin is None else origin.ship_heading_deg)
        if key != self._footprint_key:
            self._footprint_key = key
            self._footprint = None
            if mesh is not None and len(mesh.faces):
                mask, corner, cell = footprint(self.plan_xy(mesh.vertices[:, :2]), np.asarray(mesh.faces))
                self._footprint = (_footprint_image(mask), corner, cell, mask.shape)
        return self._footprint

    def set_selection(self, rows) -> None:
        self.rows = set(rows)
        self.update()

    @property
    def georeferenced(self) -> bool:
        return self.site.origin() is not None

    def plan_xy(self, hull_xy) -> np.ndarray:
        """Hull-frame x, y (n, 2) in the map's frame: east, north metres when georeferenced."""
        xy = np.atleast_2d(np.asarray(hull_xy, np.float64))
        origin = self.site.origin()
        return origin.hull_to_east_north(xy) if origin is not None else xy

    def axis_names(self) -> tuple[str, str]:
        return ("East (m)", "North (m)") if self.georeferenced else ("x, starboard (m)", "y, forward (m)")

    def station_xy(self) -> np.ndarray:
        if self.mission is None or not self.mission.stations:
            return np.zeros((0, 2))
        return self.plan_xy(np.array([s.position_m[:2] for s in self.mission.stations]))

    def _bounds(self):
        boxes = []
        xy = self.station_xy()
        if len(xy):
            boxes += [xy.min(axis=0), xy.max(axis=0)]
        if self.mission is not None:
            for leg in self.mission.legs:
                p = self.plan_xy(np.asarray(leg.waypoints_m)[:, :2])
                boxes += [p.min(axis=0), p.max(axis=0)]
        if self._outline() is not None:
            _, (x0, y0), cell, (rows, cols) = self._footprint
            boxes += [np.array([x0, y0]), np.array([x0 + cols * cell, y0 + rows * cell])]
        if not boxes:
            return None
        pts = np.array(boxes)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.05 * max(float(max(hi - lo)), 1.0)
        return lo - pad, hi + pad

    def to_pixels(self, xy) -> np.ndarray:
        """Map-frame metres (n, 2) to widget pixels (n, 2)."""
        if self._transform is None:
            self._layout()
        s, ox, oy = self._transform
        xy = np.atleast_2d(np.asarray(xy, np.float64))
        return np.column_stack([ox + s * xy[:, 0], oy - s * xy[:, 1]])

    def to_metres(self, px: float, py: float) -> tuple[float, float]:
        s, ox, oy = self._transform
        return (px - ox) / s, (oy - py) / s

    def _layout(self) -> None:
        """Equal scale on both axes, the whole plan in the area left of the axes' labels."""
        bounds = self._bounds()
        left, bottom, right, top = 46, 34, 10, 10
        w, h = max(self.width() - left - right, 10), max(self.height() - top - bottom, 10)
        if bounds is None:
            self._transform = (1.0, float(left), float(top + h))
            return
        lo, hi = bounds
        span = np.maximum(hi - lo, 1e-6)
        s = min(w / span[0], h / span[1])
        ox = left + (w - s * span[0]) / 2 - s * lo[0]
        oy = top + h - (h - s * span[1]) / 2 + s * lo[1]
        self._transform = (float(s), float(ox), float(oy))

    def resizeEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        self._transform = None
        super().resizeEvent(event)

    # -- painting ------------------------------------------------------------------
    def paintEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        self._layout()
        p = QtGui.QPainter(self)
        p.setRenderHint(QtGui.QPainter.Antialiasing)
        p.fillRect(self.rect(), QtGui.QColor("#f4f6f9"))
        if self.mission is None and self._outline() is None:
            p.setPen(QtGui.QColor("#50596a"))
            p.drawText(self.rect(), QtCore.Qt.AlignCenter, "No plan yet")
            return
        self._paint_axes(p)
        if self._footprint is not None:
            image, (x0, y0), cell, (rows, cols) = self._footprint
            (ax, ay), (bx, by) = self.to_pixels([[x0, y0 + rows * cell], [x0 + cols * cell, y0]])
            p.drawImage(QtCore.QRectF(ax, ay, bx - ax, by - ay), image)
        if self.mission is not None:
            self._paint_tour(p)
        self._paint_north(p)
        p.end()

    def _paint_axes(self, p: QtGui.QPainter) -> None:
        s, ox, oy = self._transform
        x_lo, y_hi = self.to_metres(46, 10)
        x_hi, y_lo = self.to_metres(self.width() - 10, self.height() - 34)
        step = nice_step(min(x_hi - x_lo, y_hi - y_lo), 4)  # ticks on the shorter side too
        grid, text = QtGui.QPen(QtGui.QColor("#dde2ea")), QtGui.QColor("#50596a")
        font = p.font()
        font.setPointSizeF(max(font.pointSizeF() * 0.85, 6.0))
        p.setFont(font)
        for v in np.arange(math.ceil(x_lo / step) * step, x_hi + 1e-9, step):
            px = ox + s * v
            p.setPen(grid)
            p.drawLine(QtCore.QPointF(px, 10), QtCore.QPointF(px, self.height() - 34))
            p.setPen(text)
            p.drawText(QtCore.QRectF(px - 30, self.height() - 33, 60, 14), QtCore.Qt.AlignCenter, f"{v:g}")
        for v in np.arange(math.ceil(y_lo / step) * step, y_hi + 1e-9, step):
            py = oy - s * v
            p.setPen(grid)
            p.drawLine(QtCore.QPointF(46, py), QtCore.QPointF(self.width() - 10, py))
            p.setPen(text)
            p.drawText(QtCore.QRectF(0, py - 7, 43, 14), QtCore.Qt.AlignRight | QtCore.Qt.AlignVCenter, f"{v:g}")
        x_name, y_name = self.axis_names()
        p.drawText(QtCore.QRectF(46, self.height() - 18, self.width() - 56, 16), QtCore.Qt.AlignCenter, x_name)
        p.save()
        p.translate(10, (self.height() - 24) / 2)
        p.rotate(-90)
        p.drawText(QtCore.QRectF(-80, -10, 160, 14), QtCore.Qt.AlignCenter, y_name)
        p.restore()

    def _paint_north(self, p: QtGui.QPainter) -> None:
        """North (or the bow) up, and the origin's place on the Earth."""
        p.setPen(QtGui.QColor("#28323f"))
        x, y = self.width() - 24, 18
        p.drawLine(QtCore.QPointF(x, y + 22), QtCore.QPointF(x, y + 4))
        p.drawPolygon(QtGui.QPolygonF([QtCore.QPointF(x, y), QtCore.QPointF(x - 4, y + 8),
                                       QtCore.QPointF(x + 4, y + 8)]))
        p.drawText(QtCore.QRectF(x - 30, y + 22, 60, 14), QtCore.Qt.AlignCenter, "N" if self.georeferenced else "bow")
        origin = self.site.origin()
        if origin is not None:
            p.drawText(QtCore.QRectF(52, 12, self.width() - 110, 14), QtCore.Qt.AlignLeft,
                       f"origin {origin.lat_deg:.6f}, {origin.lon_deg:.6f}")

    def _paint_tour(self, p: QtGui.QPainter) -> None:
        mission = self.mission
        pen = QtGui.QPen(QtGui.QColor(TOUR_COLOUR), 2)
        p.setPen(pen)
        p.setBrush(QtGui.QColor(TOUR_COLOUR))
        for leg in mission.legs:
            px = self.to_pixels(self.plan_xy(np.asarray(leg.waypoints_m)[:, :2]))
            p.drawPolyline(QtGui.QPolygonF([QtCore.QPointF(*q) for q in px]))
            seg = np.diff(px, axis=0)
            lengths = np.linalg.norm(seg, axis=1)
            total = float(lengths.sum())
            if total < 14:
                continue
            run = np.concatenate([[0.0], np.cumsum(lengths)])
            k = int(np.clip(np.searchsorted(run, total / 2, side="right") - 1, 0, len(seg) - 1))
            d = seg[k] / max(lengths[k], 1e-9)
            c = px[k] + (total / 2 - run[k]) * d
            n = np.array([-d[1], d[0]])
            tip, a, b = c + 6 * d, c - 5 * d + 4 * n, c - 5 * d - 4 * n
            p.drawPolygon(QtGui.QPolygonF([QtCore.QPointF(*q) for q in (tip, a, b)]))
        xy = self.to_pixels(self.station_xy())
        origin = self.site.origin()
        for k, (s, q) in enumerate(zip(mission.stations, xy)):
            h = np.array([[math.cos(s.heading_rad), math.sin(s.heading_rad)]])
            d = (origin.hull_to_east_north(h) if origin is not None else h)[0]
            p.setPen(QtGui.QPen(QtGui.QColor("#177e89"), 2))
            p.drawLine(QtCore.QPointF(*q), QtCore.QPointF(q[0] + 14 * d[0], q[1] - 14 * d[1]))
            selected = k in self.rows
            p.setPen(QtGui.QPen(QtGui.QColor(SELECTED_COLOUR if selected else "#ffffff"), 3.5 if selected else 1))
            p.setBrush(QtGui.QColor(START_COLOUR if k == 0 else STATION_COLOUR))
            radius = 8 if selected else 6
            p.drawEllipse(QtCore.QPointF(*q), radius, radius)
            p.setPen(QtGui.QColor("#1b1f27"))
            label = "1 start" if k == 0 else str(k + 1)
            width = p.fontMetrics().horizontalAdvance(label) + 2
            x = q[0] + 7 if q[0] + 7 + width <= self.width() - 2 else q[0] - 7 - width  # kept inside the map
            p.drawText(QtCore.QRectF(x, q[1] - 18, width, 14), QtCore.Qt.AlignLeft, label)

    # -- the mouse -------------------------------------------------------------------
    def station_at(self, px: float, py: float, reach_px: float = 10.0) -> int | None:
        """The station under widget pixel (px, py), nearest first, or None."""
        xy = self.station_xy()
        if not len(xy):
            return None
        d = np.linalg.norm(self.to_pixels(xy) - [px, py], axis=1)
        k = int(np.argmin(d))
        return k if d[k] <= reach_px else None

    def describe(self, px: float, py: float) -> str:
        """The position under widget pixel (px, py) in the map's terms."""
        if self._transform is None:
            self._layout()
        x, y = self.to_metres(px, py)
        origin = self.site.origin()
        if origin is None:
            return f"x {x:.2f} m, y {y:.2f} m"
        lat, lon = origin.east_north_to_lat_lon(np.array([[x, y]]))[0]
        return f"E {x:.2f} m, N {y:.2f} m ({lat:.7f}, {lon:.7f})"

    def mouseMoveEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        self.cursor_text = self.describe(event.position().x(), event.position().y())
        self.setStatusTip(self.cursor_text)
        parent = self.parent()
        label = getattr(parent, "cursor_label", None)
        if label is not None:
            label.setText(self.cursor_text)
        super().mouseMoveEvent(event)

    def mousePressEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        if event.button() == QtCore.Qt.LeftButton:
            k = self.station_at(event.position().x(), event.position().y())
            if k is not None:
                self.station_clicked.emit(k)
                return
        super().mousePressEvent(event)
