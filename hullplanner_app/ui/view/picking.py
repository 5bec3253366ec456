"""What is under a pixel of the 3-D view: the one picking mechanism of the hover readout,
the distance tool, clicks on stations and the Planner's "Add by picking".

Surfaces (meshes, the variance, the ground truth) are hit by VTK's cell picker along
the ray under the pixel, each mesh's cells in a static cell locator built once per
mesh (a pick is then a walk down a tree, not a test of every triangle). Points (the
cloud, the stations) are projected to the screen with the camera's matrix, kept until
the camera or the window moves, and the nearest to the camera within a few pixels of
the cursor is taken; a point behind a surface hit is hidden by it. Costs:
benchmarks/bench_pick.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import vtk
from vtkmodules.util.numpy_support import vtk_to_numpy

from hullplanner_app.ui.view.selection import view_projection

# the view's point layers that can be picked; every other 3-D layer with faces is a surface
POINT_LAYERS = ("cloud", "plan: stations")
# layers never picked: the plan's drawings in the water and the tools' own marks
UNPICKED_PREFIXES = ("plan: ", "measure", "unseeable faces", "removed points")  # (the removed: the noise, mostly)
POINT_RADIUS_PX = {"cloud": 4.0, "plan: stations": 9.0}  # how near the cursor a point counts as under it
# a point up to this far behind an opaque surface's hit lies on that surface (the mesh is fitted through the
# points' noise), not behind it; a translucent surface (opacity below 0.99) hides no point
DEPTH_SLACK_M = 0.05


@dataclass
class Pick:
    """``layer``: the view layer hit; ``point``: where, hull frame (m): a cloud point's or a
    station's own position, or the surface hit; ``index``: the cloud point (of the whole
    cloud), the station (visiting order) or the face of the drawn surface; ``normal``: a
    surface's unit normal turned towards the camera (None for points); ``vertices``: the
    face's vertex ids in the drawn surface; ``weights``: the hit's barycentric weights on them."""

    layer: str
    point: np.ndarray
    index: int
    normal: np.ndarray | None = None
    vertices: np.ndarray | None = None
    weights: np.ndarray | None = None


def _dataset(actor):
    mapper = actor.GetMapper() if hasattr(actor, "GetMapper") else None
    return None if mapper is None else mapper.GetInput()


def _shown(viewport, name: str, actor) -> bool:
    return bool(actor.GetVisibility()) and viewport.style_of(name).get("visible", True)


class ViewPicker:
    """Picks on ``viewport``'s shown layers; keeps the locators and the screen projection
    between picks (they are rebuilt only when a mesh, the points or the camera change)."""

    def __init__(self, viewport):
        self.viewport = viewport
        self._locators: dict[int, tuple] = {}  # id(dataset): (dataset, its MTime, locator)
        self._projected: dict[str, tuple] = {}  # layer: (dataset, key, pixels, in view)
        self._cell_picker = vtk.vtkCellPicker()
        self._cell_picker.SetTolerance(0.0005)

    # -- layers -------------------------------------------------------------
    def surface_layers(self) -> list[str]:
        out = []
        for name, actor in self.viewport.actors.items():
            if name in POINT_LAYERS or name.startswith(UNPICKED_PREFIXES) or not _shown(self.viewport, name, actor):
                continue
            data = _dataset(actor)
            if data is not None and hasattr(data, "GetNumberOfPolys") and data.GetNumberOfPolys() > 0:
                out.append(name)
        return out

    def _locator(self, data):
        known = self._locators.get(id(data))
        if known is not None and known[0] is data and known[1] == _geometry_time(data):
            return known[2]
        locator = vtk.vtkStaticCellLocator()
        locator.SetDataSet(data)
        locator.BuildLocator()
        self._locators = {k: v for k, v in self._locators.items() if v[0] in self._live()}
        self._locators[id(data)] = (data, _geometry_time(data), locator)
        return locator

    def _live(self) -> list:
        return [_dataset(a) for a in self.viewport.actors.values()]

    # -- picks --------------------------------------------------------------
    def pick(self, x_px: float, y_px: float, layers=None) -> Pick | None:
        """What is under widget pixel (x, y), y down, on the shown layers (or only those
        in ``layers``): the nearest to the camera; None when nothing is."""
        surfaces = [n for n in self.surface_layers() if layers is None or n in layers]
        hit = self.pick_surface(x_px, y_px, surfaces) if surfaces else None
        eye = np.array(self.viewport.plotter.camera_position[0])
        reach = np.inf
        if hit is not None and self._opaque(hit.layer):
            reach = float(np.linalg.norm(hit.point - eye)) + DEPTH_SLACK_M
        for name in ("plan: stations", "cloud"):  # a station before the hull's points, a point before its surface
            if layers is not None and name not in layers:
                continue
            found = self.pick_points(name, x_px, y_px)
            if found is not None and float(np.linalg.norm(found.point - eye)) <= reach:
                return found
        return hit

    def _opaque(self, layer: str) -> bool:
        actor = self.viewport.actors.get(layer)
        prop = actor.GetProperty() if actor is not None and hasattr(actor, "GetProperty") else None
        return prop is None or prop.GetOpacity() >= 0.99

    def pick_surface(self, x_px: float, y_px: float, layers) -> Pick | None:
        actors = {self.viewport.actors[n]: n for n in layers if n in self.viewport.actors}
        if not actors:
            return None
        picker = self._cell_picker
        picker.InitializePickList()
        picker.PickFromListOn()
        picker.RemoveAllLocators()
        for actor in actors:
            picker.AddPickList(actor)
            data = _dataset(actor)
            if data is not None and data.GetNumberOfCells():
                picker.AddLocator(self._locator(data))
        plotter = self.viewport.plotter
        ratio = plotter.devicePixelRatioF()
        if not picker.Pick(x_px * ratio, (plotter.height() - y_px) * ratio, 0, plotter.renderer):
            return None
        name = actors.get(picker.GetActor())
        data = picker.GetDataSet()
        face = picker.GetCellId()
        if name is None or data is None or face < 0:
            return None
        point = np.array(picker.GetPickPosition())
        cell = data.GetCell(face)
        ids = np.array([cell.GetPointId(k) for k in range(cell.GetNumberOfPoints())])
        corners = vtk_to_numpy(data.GetPoints().GetData())[ids].astype(np.float64)
        normal, weights = None, None
        if len(ids) >= 3:
            normal = np.cross(corners[1] - corners[0], corners[2] - corners[0])
            length = np.linalg.norm(normal)
            normal = normal / length if length > 0 else None
            if normal is not None and np.dot(normal, np.array(plotter.camera_position[0]) - point) < 0:
                normal = -normal  # a face wound inward: the side the operator looks at
            weights = barycentric(point, corners[:3]) if len(ids) == 3 else None
        return Pick(name, point, int(face), normal, ids, weights)

    def pick_points(self, layer: str, x_px: float, y_px: float) -> Pick | None:
        """The shown point of ``layer`` nearest the camera among those within its radius of the cursor."""
        actor = self.viewport.actors.get(layer)
        if actor is None or not _shown(self.viewport, layer, actor):
            return None
        data = _dataset(actor)
        if data is None or not data.GetNumberOfPoints():
            return None
        points = vtk_to_numpy(data.GetPoints().GetData())
        px, visible = self._project(layer, data, points)
        radius = POINT_RADIUS_PX.get(layer, 5.0) + (self.viewport.point_size / 2 if layer == "cloud" else 0.0)
        near = visible & (np.abs(px[:, 0] - x_px) <= radius) & (np.abs(px[:, 1] - y_px) <= radius)
        candidates = np.flatnonzero(near)
        if not len(candidates):
            return None
        candidates = candidates[np.hypot(px[candidates, 0] - x_px, px[candidates, 1] - y_px) <= radius]
        if not len(candidates):
            return None
        eye = np.array(self.viewport.plotter.camera_position[0])
        nearest = candidates[np.argmin(np.linalg.norm(points[candidates] - eye, axis=1))]
        index = int(nearest)
        if layer == "cloud" and self.viewport.cloud_index is not None:
            index = int(self.viewport.cloud_index[nearest])  # the drawn subset's point in the whole cloud
        return Pick(layer, np.array(points[nearest], np.float64), index)

    def _project(self, layer: str, data, points: np.ndarray):
        """The layer's points on the screen, kept while the camera's matrix, the view's size
        and the points stay (a hover over a still view projects them once)."""
        m, w, h = view_projection(self.viewport)
        key = (_geometry_time(data), m.tobytes(), w, h)
        known = self._projected.get(layer)
        # the dataset itself is kept (VTK hands out one Python object per dataset only while one lives)
        if known is not None and known[0] is data and known[1] == key:
            return known[2], known[3]
        px, visible = screen_pixels(points, m, w, h)
        self._projected[layer] = (data, key, px, visible)
        return px, visible


def _geometry_time(data) -> tuple:
    """When the dataset's points and faces last changed (not its colours: a recolour of the
    variance keeps the locator and the projection)."""
    points = data.GetPoints()
    polys = data.GetPolys() if hasattr(data, "GetPolys") else None
    return (None if points is None else points.GetMTime(), None if polys is None else polys.GetMTime(),
            data.GetNumberOfPoints(), data.GetNumberOfCells())


def screen_pixels(points: np.ndarray, view_projection: np.ndarray, width_px: float, height_px: float):
    """Widget pixels (N, 2; y down) of ``points`` (N, 3) and a mask of those in front of the
    camera and inside the view: core/cleaning's project_to_pixels in float32, without the
    depth test (a hover pick needs neither) and without a matrix product (BLAS's threads
    on two busy cores made one projection of 80k points 15-30 ms; element-wise, 4-5 ms)."""
    rows = np.asarray(view_projection, np.float64).reshape(4, 4)[[0, 1, 3]].astype(np.float32)
    x, y, z = (np.asarray(points[:, k], np.float32) for k in range(3))
    cx, cy, w = (x * r[0] + y * r[1] + z * r[2] + r[3] for r in rows)
    visible = w > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        px = (cx / w + 1.0) * np.float32(width_px / 2.0)
        py = (1.0 - cy / w) * np.float32(height_px / 2.0)
    visible &= (px >= 0) & (px <= width_px) & (py >= 0) & (py <= height_px)
    return np.stack([px, py], axis=1), visible


def barycentric(point: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """The weights (3,) of the triangle's ``corners`` (3, 3) whose sum is ``point`` (its
    projection onto the triangle's plane), each clipped to [0, 1] and summing to 1."""
    a, b, c = corners
    v0, v1, v2 = b - a, c - a, point - a
    d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
    d20, d21 = v2 @ v0, v2 @ v1
    den = d00 * d11 - d01 * d01
    if den <= 0:
        return np.full(3, 1 / 3)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    weights = np.clip([1.0 - v - w, v, w], 0.0, 1.0)
    return weights / weights.sum()
