"""How good a reconstructed mesh is: topology, and distances to the true surface.

Topology (watertight, manifold, connected pieces) needs only the mesh. With the
ground truth of a simulated survey and the measured points, the distances are
scored where they mean something: truth -> reconstruction over the part of the
true surface the survey saw (truth within ``seen_radius_m`` of a measured point),
reconstruction -> truth over the reconstruction near the data (within
``scored_radius_m`` of a measured point; the rest, caps that close unsurveyed
openings such as the deck or the forward cut, is reported as unscored area).
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from hullplanner_app.core.geometry import TriangleMesh


def to_open3d(mesh: TriangleMesh) -> o3d.geometry.TriangleMesh:
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                     o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))


def raycasting_scene(mesh: TriangleMesh) -> o3d.t.geometry.RaycastingScene:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene


def distance_to(mesh: TriangleMesh, points: np.ndarray, scene=None) -> np.ndarray:
    """Unsigned distance from each point to the mesh surface (metres)."""
    if len(points) == 0:
        return np.zeros(0)
    scene = raycasting_scene(mesh) if scene is None else scene
    return scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy().astype(np.float64)


def sample_surface(mesh: TriangleMesh, n: int, seed: int = 0, face_mask: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points spread uniformly over the area (optionally of the masked faces):
    returns the points and the index of the face each lies on."""
    areas = mesh.face_areas()
    if face_mask is not None:
        areas = np.where(face_mask, areas, 0.0)
    total = areas.sum()
    if n <= 0 or total <= 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(areas)
    face = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(areas) - 1)
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    tri = mesh.vertices[mesh.faces[face]]
    pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return pts, face


def topology(mesh: TriangleMesh) -> dict:
    """Triangles, watertight, edge/vertex manifold, connected pieces, area, volume."""
    if mesh.n_triangles == 0:
        return {"triangles": 0, "vertices": int(len(mesh.vertices)), "watertight": False, "edge_manifold": False,
                "vertex_manifold": False, "manifold": False, "pieces": 0, "area_m2": 0.0, "volume_m3": 0.0}
    m = to_open3d(mesh)
    edge = bool(m.is_edge_manifold(allow_boundary_edges=False))
    edge_b = bool(m.is_edge_manifold(allow_boundary_edges=True))
    vertex = bool(m.is_vertex_manifold())
    clusters, _, _ = m.cluster_connected_triangles()
    tri = mesh.vertices[mesh.faces]
    volume = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)
    return {
        "triangles": int(mesh.n_triangles),
        "vertices": int(len(mesh.vertices)),
        "watertight": bool(m.is_watertight()),
        "edge_manifold": edge_b,
        "vertex_manifold": vertex,
        "manifold": edge_b and vertex,
        "closed": edge,
        "pieces": int(len(np.unique(np.asarray(clusters)))),
        "area_m2": round(float(mesh.face_areas().sum()), 4),
        "volume_m3": round(volume, 4),
    }


def _sample_count(area: float, per_m2: float, cap: int, floor: int = 2000) -> int:
    return int(min(cap, max(floor, area * per_m2)))


def mesh_quality(mesh: TriangleMesh, truth: TriangleMesh | None = None, measured_points: np.ndarray | None = None,
                 truth_labels_names: dict[int, str] | None = None, seen_radius_m: float = 0.10,
                 scored_radius_m: float = 0.5, recovered_within_m: float = 0.10, samples_per_m2: float = 10000.0,
                 max_samples: int = 300_000, seed: int = 0) -> dict:
    """Quality figures of ``mesh``; distances when ``truth`` and ``measured_points`` are given.

    ``truth`` carries ``face_attributes['component']`` and ``component_names``
    (``truth_labels_names`` overrides those names). ``recovered_fraction`` holds, for
    the whole truth and each component, the fraction of its seen area lying within
    ``recovered_within_m`` of the reconstruction.
    """
    out = topology(mesh)
    if truth is None or measured_points is None or mesh.n_triangles == 0:
        return out
    measured = np.asarray(measured_points, np.float64).reshape(-1, 3)
    tree = cKDTree(measured)
    # truth -> reconstruction, over the seen part of the truth
    t_area = float(truth.face_areas().sum())
    t_pts, t_face = sample_surface(truth, _sample_count(t_area, samples_per_m2, max_samples), seed)
    t_seen = np.isfinite(tree.query(t_pts, distance_upper_bound=seen_radius_m)[0])
    d_truth = distance_to(mesh, t_pts[t_seen])
    # reconstruction -> truth, over the reconstruction near the data
    r_area = float(mesh.face_areas().sum())
    r_pts, _ = sample_surface(mesh, _sample_count(r_area, samples_per_m2, max_samples), seed + 1)
    r_scored = np.isfinite(tree.query(r_pts, distance_upper_bound=scored_radius_m)[0])
    d_rec = distance_to(truth, r_pts[r_scored])
    pooled = np.concatenate([d_truth, d_rec])
    names = dict(truth.component_names) if truth_labels_names is None else dict(truth_labels_names)
    comp = truth.face_attributes.get("component")
    recovered = {"overall": round(float((d_truth <= recovered_within_m).mean()) if len(d_truth) else 0.0, 4)}
    seen_area = {"overall": round(t_area * float(t_seen.mean()), 3)}
    if comp is not None:
        seen_comp = comp[t_face[t_seen]]
        all_comp = comp[t_face]
        for cid in np.unique(comp):
            name = names.get(int(cid), f"component {int(cid)}")
            sel = seen_comp == cid
            recovered[name] = round(float((d_truth[sel] <= recovered_within_m).mean()), 4) if sel.any() else None
            comp_area = float(truth.face_areas()[comp == cid].sum())
            in_comp = all_comp == cid
            seen_area[name] = round(comp_area * float(t_seen[in_comp].mean()) if in_comp.any() else 0.0, 3)
    out.update({
        "mean_error_m": round(float(pooled.mean()), 4) if len(pooled) else None,
        "p95_error_m": round(float(np.quantile(pooled, 0.95)), 4) if len(pooled) else None,
        "truth_to_mesh_mean_m": round(float(d_truth.mean()), 4) if len(d_truth) else None,
        "truth_to_mesh_p95_m": round(float(np.quantile(d_truth, 0.95)), 4) if len(d_truth) else None,
        "mesh_to_truth_mean_m": round(float(d_rec.mean()), 4) if len(d_rec) else None,
        "mesh_to_truth_p95_m": round(float(np.quantile(d_rec, 0.95)), 4) if len(d_rec) else None,
        "seen_area_m2": seen_area,
        "unscored_area_m2": round(r_area * float(1 - r_scored.mean()), 3),
        "recovered_fraction": recovered,
    })
    return out
