"""Show places in the 3-D view: frame the camera on them and mark them in a layer of their
own. The Planner's "Show in view" shows the faces no collision-free view can see (the plan's
``figures["unseeable"]``, core/planning/roadmap.py unseeable_report) this way."""

from __future__ import annotations

import numpy as np
import pyvista as pv

from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.ui.view.camera import place_camera

UNSEEABLE_LAYER = "unseeable faces"  # "Unseeable faces" in the Layers list
# violet: no other layer has it (the plan's selection is magenta, faces seen green, the tour yellow and orange,
# stations red, sectors cyan, the distance tool white)
COLOUR = "#9b4dff"
MARGIN_M = 1.0  # the framed box reaches this far past the places (a lone face is not framed at a metre's width)


def unseeable_faces(mesh: TriangleMesh | None, inspectable) -> np.ndarray | None:
    """The faces of ``mesh`` to inspect that no roadmap view sees: not ``inspectable`` (the
    plan's array, faces some view sees) and not invented by the meshing (caps, welds),
    as Roadmap.unseeable has them; None when the array is not the mesh's."""
    from hullplanner_app.core.planning.views import inspection_targets

    if mesh is None or inspectable is None or len(inspectable) != mesh.n_triangles:
        return None
    return np.flatnonzero(~np.asarray(inspectable, bool) & inspection_targets(mesh))


def show_places(viewport, places, mesh: TriangleMesh | None = None, faces=None, layer: str = UNSEEABLE_LAYER) -> bool:
    """Mark ``places`` (K, 3, metres) and the ``faces`` of ``mesh`` in ``layer`` and frame
    the camera on them, looking at the faces' outer side when their normals agree, else
    from where the camera looks now. False (and nothing drawn) when there is nothing to show."""
    places = np.asarray(places, np.float64).reshape(-1, 3)
    faces = np.asarray([] if faces is None else faces, np.int64)
    if mesh is None:
        faces = faces[:0]
    if not len(places) and not len(faces):
        viewport.remove(layer)
        return False
    plotter = viewport.plotter
    parts = []
    if len(faces):
        chosen = mesh.faces[faces]
        parts.append(pv.PolyData(mesh.vertices, np.hstack([np.full((len(chosen), 1), 3), chosen]).ravel()))
    if len(places):
        parts.append(pv.PolyData(places))
    poly = parts[0] if len(parts) == 1 else parts[0].merge(parts[1])
    actor = plotter.add_mesh(poly, color=COLOUR, point_size=14, render_points_as_spheres=True, reset_camera=False,
                             pickable=False, lighting=False)
    actor.GetMapper().SetResolveCoincidentTopologyToPolygonOffset()  # drawn over the mesh's own faces
    actor.GetMapper().SetRelativeCoincidentTopologyPolygonOffsetParameters(-3, -3)
    viewport.add_actor(layer, actor)
    viewport.set_style(layer, visible=True)  # shown even if the layer list hid it before
    points = np.vstack([places] + ([mesh.vertices[mesh.faces[faces]].reshape(-1, 3)] if len(faces) else []))
    frame_points(viewport, points, _outward(mesh, faces))
    return True


def frame_points(viewport, points, direction=None) -> None:
    """Frame the camera on ``points`` (N, 3) with MARGIN_M round them, looking from
    ``direction`` (towards the camera) or along the camera's present line of sight."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    lo, hi = points.min(axis=0) - MARGIN_M, points.max(axis=0) + MARGIN_M
    position, focal, up = (np.asarray(v, float) for v in viewport.plotter.camera_position)
    if direction is None or not np.linalg.norm(direction) > 0:
        direction = position - focal
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    if abs(float(np.dot(direction, up / max(np.linalg.norm(up), 1e-12)))) > 0.95:
        up = np.array([0.0, 1.0, 0.0]) if abs(direction[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    place_camera(viewport.plotter, (lo, hi), direction, up)
    viewport.view_name = "focus"
    viewport.plotter.render()


def _outward(mesh: TriangleMesh | None, faces: np.ndarray):
    """The faces' mean unit normal (area-weighted), or None when they face every way."""
    if mesh is None or not len(faces):
        return None
    normals = mesh.face_normals()[faces] * mesh.face_areas()[faces, None]
    mean = normals.sum(axis=0)
    total = float(np.linalg.norm(normals, axis=1).sum())
    return mean if total > 0 and np.linalg.norm(mean) > 0.3 * total else None
