"""Small meshes and a small exact GP for the planning tests (views, roadmap,
selection, evaluation)."""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.linalg import solve_triangular

from hullplanner_app.core.base.geometry import TriangleMesh


def plate(center, normal_axis: int = 1, half_m: float = 0.5, n: int = 4) -> TriangleMesh:
    """A square plate of (2n)^2 triangles, perpendicular to ``normal_axis``, open (one layer)."""
    u, v = [a for a in range(3) if a != normal_axis]
    s = np.linspace(-half_m, half_m, n + 1)
    a, b = np.meshgrid(s, s, indexing="ij")
    verts = np.zeros((a.size, 3))
    verts[:, u], verts[:, v] = a.ravel(), b.ravel()
    verts += np.asarray(center, float)
    faces = []
    for i in range(n):
        for j in range(n):
            p = i * (n + 1) + j
            faces += [[p, p + n + 1, p + 1], [p + 1, p + n + 1, p + n + 2]]
    return TriangleMesh(verts, np.array(faces))


def from_open3d(mesh: o3d.geometry.TriangleMesh) -> TriangleMesh:
    return TriangleMesh(np.asarray(mesh.vertices), np.asarray(mesh.triangles))


def sphere(radius_m: float = 1.0, center=(0.0, 0.0, -4.0), resolution: int = 10) -> TriangleMesh:
    m = o3d.geometry.TriangleMesh.create_sphere(radius_m, resolution)
    m.translate(np.asarray(center, float))
    return from_open3d(m)


def box(size_m: float, center) -> TriangleMesh:
    m = o3d.geometry.TriangleMesh.create_box(size_m, size_m, size_m)
    m.translate(np.asarray(center, float) - size_m / 2)
    return from_open3d(m)


def exact_gp_variance(train_points, train_normals, query_points, query_normals,
                      sigma_f: float = 1.0, sigma_n: float = 0.1, w_space: float = 1.0, w_normal: float = 1.0):
    """Exact GP posterior variance with the augmented squared-exponential kernel of
    method.md section 3 (small inputs only: it solves the full system)."""
    w = np.array([w_space] * 3 + [w_normal] * 3)
    x = np.hstack([train_points, train_normals]) * np.sqrt(w)
    q = np.hstack([query_points, query_normals]) * np.sqrt(w)
    if len(x) == 0:
        return np.full(len(q), sigma_f ** 2)

    def k(a, b):
        d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None] - 2 * a @ b.T
        return sigma_f ** 2 * np.exp(-np.maximum(d2, 0))

    kxx = k(x, x) + sigma_n ** 2 * np.eye(len(x))
    kxq = k(x, q)
    chol = np.linalg.cholesky(kxx)
    v = solve_triangular(chol, kxq, lower=True)
    return np.maximum(sigma_f ** 2 - (v * v).sum(0), 0.0)


def open_stern(resolution: float = 0.35):
    """(open, closed): the Nantucket preset stern (core/survey/stern.py) at a coarse
    resolution, and the same with its deck (the hull faces in the waterline)
    and its forward cut (the hull faces at y = length) deleted, as a real
    model from CAD or MeshLab comes: open, the hull and its appendages in
    separate pieces."""
    from hullplanner_app.core.survey.stern import HULL, PRESETS, build_stern

    p = PRESETS["nantucket"].scaled(resolution=resolution)
    closed = build_stern(p)
    tri = closed.vertices[closed.faces]
    hull = closed.face_attributes["component"] == HULL
    deck = hull & np.all(np.abs(tri[:, :, 2]) < 1e-9, axis=1)
    forward = hull & np.all(np.abs(tri[:, :, 1] - p.length) < 1e-9, axis=1)
    keep = ~(deck | forward)
    opened = TriangleMesh(closed.vertices, closed.faces[keep],
                          face_attributes={"component": closed.face_attributes["component"][keep]})
    return opened, closed
