"""How good a reconstructed mesh is: topology, and distances to the true surface.

Topology (watertight, manifold, connected pieces) needs only the mesh. With the
ground truth of a simulated survey and the measured points, the distances are
scored where they mean something: truth -> reconstruction over the part of the
true surface the survey saw (truth within ``seen_radius_m`` of a measured point and,
when the sonar positions are given, in sight of the sonar that measured one of those
points: a part's surface buried in another part, a shaft's boss in the skeg or a
blade's root in the hub, lies near measured points but no sonar saw it),
reconstruction -> truth over the reconstruction near the data (within
``scored_radius_m`` of a measured point; the rest, caps that close unsurveyed
openings such as the deck or the forward cut, is reported as unscored area).

A mesh from ``meshing.reconstruct`` says where each face comes from
(``face_attributes['origin']``): then only the faces reconstructed from the points
are scored, in both directions (truth -> those faces, those faces -> truth), the
invented ones (caps, welds, filled holes) are reported as ``invented_area_m2`` by
kind, and ``mean_error_m`` / ``p95_error_m`` are the worse direction's.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from hullplanner_app.core.base.geometry import TriangleMesh


# Where each face of the final mesh comes from (face_attributes["origin"]): the points (through the
# component meshes), a cap over an opening of the survey, a weld between detached parts, a hole
# filled by the manifold repair, or a gap: surface Poisson spanned farther than MeshSettings.data_reach_m
# from every measured point. Only ORIGIN_DATA faces are reconstructed; the others are invented.
ORIGIN_DATA, ORIGIN_CAP, ORIGIN_WELD, ORIGIN_HOLE, ORIGIN_GAP = 0, 1, 2, 3, 4
ORIGIN_NAMES = {ORIGIN_DATA: "data", ORIGIN_CAP: "cap", ORIGIN_WELD: "weld", ORIGIN_HOLE: "hole", ORIGIN_GAP: "gap"}


def invented_mask(mesh: TriangleMesh) -> np.ndarray:
    """Faces not reconstructed from the points (caps, welds, filled holes); none
    when the mesh carries no ``origin``."""
    origin = mesh.face_attributes.get("origin")
    if origin is None or len(origin) != mesh.n_triangles:
        return np.zeros(mesh.n_triangles, bool)
    return np.asarray(origin) != ORIGIN_DATA


def invented_area(mesh: TriangleMesh) -> dict | None:
    """Area (m^2) of the invented faces by kind, and their total; None without ``origin``."""
    origin = mesh.face_attributes.get("origin")
    if origin is None or len(origin) != mesh.n_triangles:
        return None
    areas = np.bincount(np.asarray(origin, np.int64), weights=mesh.face_areas(), minlength=len(ORIGIN_NAMES))
    out = {ORIGIN_NAMES[k]: round(float(areas[k]), 3) for k in ORIGIN_NAMES if k != ORIGIN_DATA}
    out["total"] = round(float(areas[1:].sum()), 3)
    return out


def to_open3d(mesh: TriangleMesh) -> o3d.geometry.TriangleMesh:
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                     o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))


def triangle_scene(vertices: np.ndarray, faces: np.ndarray) -> o3d.t.geometry.RaycastingScene:
    """open3d's ray casting and distance scene over these triangles (e.g. some faces of a mesh)."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32)))
    return scene


def raycasting_scene(mesh: TriangleMesh) -> o3d.t.geometry.RaycastingScene:
    return triangle_scene(mesh.vertices, mesh.faces)


def distance_to(mesh: TriangleMesh, points: np.ndarray, scene=None) -> np.ndarray:
    """Unsigned distance from each point to the mesh surface (metres)."""
    if len(points) == 0:
        return np.zeros(0)
    scene = raycasting_scene(mesh) if scene is None else scene
    return scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy().astype(np.float64)


def sample_barycentric(mesh: TriangleMesh, n: int, seed: int = 0, face_mask: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` places spread uniformly over the area (optionally of the masked faces):
    the face of each and its barycentric weights (n, 3)."""
    areas = mesh.face_areas()
    if face_mask is not None:
        areas = np.where(face_mask, areas, 0.0)
    if n <= 0 or areas.sum() <= 0:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(areas)
    face = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(areas) - 1)
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    return face, np.stack([1 - u - v, u, v], -1)


def sample_surface(mesh: TriangleMesh, n: int, seed: int = 0, face_mask: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points spread uniformly over the area (optionally of the masked faces):
    returns the points and the index of the face each lies on."""
    face, w = sample_barycentric(mesh, n, seed, face_mask)
    if len(face) == 0:
        return np.zeros((0, 3)), face
    return np.einsum("ij,ijk->ik", w, mesh.vertices[mesh.faces[face]]), face


def self_intersections(vertices: np.ndarray, faces: np.ndarray, eps: float = 1e-5, return_where: bool = False):
    """How many (edge, triangle) crossings there are between triangles that share
    no vertex: every edge is cast as a ray against the mesh (open3d's
    list_intersections), hits strictly inside the edge count. With
    ``return_where``: also the crossed triangles and the crossing edges (V pairs)."""
    v = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    empty = (0, np.zeros(0, np.int64), np.zeros((0, 2), np.int64))
    if not len(faces):
        return empty if return_where else 0
    nv = len(v)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = np.unique(e[:, 0] * nv + e[:, 1])
    e = np.stack([e // nv, e % nv], -1)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    count, tris, edges = 0, [], []
    for s in range(0, len(e), 1_000_000):
        chunk = e[s:s + 1_000_000]
        rays = np.hstack([v[chunk[:, 0]], v[chunk[:, 1]] - v[chunk[:, 0]]]).astype(np.float32)
        hits = scene.list_intersections(o3d.core.Tensor(rays))
        splits = hits["ray_splits"].numpy()
        t = hits["t_hit"].numpy()
        prim = hits["primitive_ids"].numpy().astype(np.int64)
        ray = np.repeat(np.arange(len(chunk)), np.diff(splits))
        inside = (t > eps) & (t < 1 - eps)
        ray, prim = ray[inside], prim[inside]
        tri = faces[prim]
        crossing = ~((tri == chunk[ray, 0:1]).any(axis=1) | (tri == chunk[ray, 1:2]).any(axis=1))
        count += int(crossing.sum())
        tris.append(prim[crossing])
        edges.append(chunk[ray[crossing]])
    if return_where:
        return count, np.concatenate(tris), np.concatenate(edges)
    return count


def _edge_groups(faces: np.ndarray, nv: int):
    """The faces' half-edges (a -> b, three per face, face f's k-th at 3 f + k) sorted
    so that those of one undirected edge are together: (a, b, order, start, count)."""
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * nv + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    start = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    count = np.diff(np.r_[start, len(ks)])
    return a, b, order, start, count


def _pieces_of(nf: int, order: np.ndarray, start: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, int]:
    """Piece of each face from the edge groups (all the faces of an edge are joined)."""
    fo = order // 3
    first = fo[start][np.repeat(np.arange(len(start)), count)]
    n, labels = connected_components(coo_matrix((np.ones(len(fo), np.int8), (first, fo)), shape=(nf, nf)),
                                     directed=False)
    return labels.astype(np.int64), int(n)


def face_pieces(faces: np.ndarray) -> tuple[np.ndarray, int]:
    """The piece of each face (faces joined across shared edges, as open3d's
    cluster_connected_triangles joins them, but vectorised: 0.1 s instead of 2 s at
    300k faces) and the number of pieces."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if not len(faces):
        return np.zeros(0, np.int64), 0
    _, _, order, start, count = _edge_groups(faces, int(faces.max()) + 1)
    return _pieces_of(len(faces), order, start, count)


def mesh_topology(vertices: np.ndarray, faces: np.ndarray, self_intersection: bool = True,
                  details: bool = False) -> dict:
    """Edge and vertex manifoldness, boundary, orientation and pieces, vectorised
    (open3d's is_watertight is quadratic: minutes for a few 100k triangles).

    ``watertight`` means what open3d means: no boundary, edge- and vertex-manifold
    and (when checked) not self-intersecting; here it also needs consistently
    oriented faces. ``details`` adds ``bad_vertices`` (on non-manifold edges, or
    non-manifold themselves)."""
    faces = np.asarray(faces, np.int64)
    nv, nf = len(vertices), len(faces)
    if nf == 0:
        out = {"boundary_edges": 0, "nonmanifold_edges": 0, "misoriented_edges": 0, "nonmanifold_vertices": 0,
               "pieces": 0, "edge_manifold": False, "vertex_manifold": False, "closed": False, "watertight": False}
        if details:
            out["bad_vertices"] = np.zeros(0, np.int64)
        return out
    k = np.tile(np.arange(3), nf)
    f = np.repeat(np.arange(nf), 3)
    ca = 3 * f + k
    cb = 3 * f + (k + 1) % 3
    a, b, order, start, count = _edge_groups(faces, nv)
    boundary = int((count == 1).sum())
    nm_edge_groups = np.flatnonzero(count > 2)
    two = start[count == 2]
    h1, h2 = order[two], order[two + 1]
    same_dir = a[h1] == a[h2]
    # corners around a vertex are joined across the edges they share: one fan each
    c1 = np.concatenate([ca[h1], cb[h1]])
    c2 = np.concatenate([np.where(same_dir, ca[h2], cb[h2]), np.where(same_dir, cb[h2], ca[h2])])
    graph = coo_matrix((np.ones(len(c1), np.int8), (c1, c2)), shape=(3 * nf, 3 * nf))
    _, fan = connected_components(graph, directed=False)
    corner_vertex = faces.ravel()
    pair = np.unique(corner_vertex * np.int64(3 * nf) + fan)
    fans_per_vertex = np.bincount(pair // (3 * nf), minlength=nv)
    nm_vertices = np.flatnonzero(fans_per_vertex > 1)
    _, pieces = _pieces_of(nf, order, start, count)
    edge_manifold = len(nm_edge_groups) == 0
    out = {
        "boundary_edges": boundary,
        "nonmanifold_edges": int(len(nm_edge_groups)),
        "misoriented_edges": int(same_dir.sum()),
        "nonmanifold_vertices": int(len(nm_vertices)),
        "pieces": int(pieces),
        "edge_manifold": edge_manifold,
        "vertex_manifold": len(nm_vertices) == 0,
        "closed": boundary == 0 and edge_manifold,
    }
    out["watertight"] = out["closed"] and out["vertex_manifold"] and out["misoriented_edges"] == 0
    if self_intersection:
        out["self_intersections"] = self_intersections(vertices, faces)
        out["watertight"] = out["watertight"] and out["self_intersections"] == 0
    if details:
        nm_vs = [nm_vertices]
        for g in nm_edge_groups:
            h = order[start[g]]
            nm_vs.append(np.array([a[h], b[h]]))
        out["bad_vertices"] = np.unique(np.concatenate(nm_vs)).astype(np.int64)
    return out


def topology(mesh: TriangleMesh, self_intersection: bool = True) -> dict:
    """Triangles, watertight, manifold (edge and vertex), connected pieces, area, volume."""
    t = mesh_topology(mesh.vertices, mesh.faces, self_intersection=self_intersection)
    tri = mesh.vertices[mesh.faces]
    volume = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6) if len(tri) else 0.0
    out = {"triangles": int(mesh.n_triangles), "vertices": int(len(mesh.vertices)),
           "watertight": bool(t["watertight"]), "manifold": bool(t["edge_manifold"] and t["vertex_manifold"]),
           "pieces": int(t["pieces"]), "area_m2": round(float(mesh.face_areas().sum()), 4),
           "volume_m3": round(volume, 4)}
    out.update({k: v for k, v in t.items() if k not in out})
    return out


def in_sight(truth: TriangleMesh, samples: np.ndarray, tree: cKDTree, sensor: np.ndarray, radius_m: float,
             k: int = 16, tolerance_m: float = 0.004, chunk: int = 200_000) -> np.ndarray:
    """Which ``samples`` on ``truth`` the sonar saw: within ``radius_m`` of a measured point
    (``tree`` over the measured points, ``sensor`` where the sonar was for each), and
    reached unobstructed by the ray from the sonar position of one of their ``k``
    nearest measured points (the ray's first hit on ``truth`` is the sample itself,
    within ``tolerance_m``).

    Being near a measured point is not enough: where parts overlap (a boss sunk into
    the skeg, a shaft running into the hub, blades cut into it) the buried surface lies
    a few cm from the visible one, so it is near points, but no sonar can see it and
    no reconstruction of the visible surface comes near it."""
    samples = np.asarray(samples, np.float64)
    sensor = np.asarray(sensor, np.float64)
    dist, nb = tree.query(samples, k=k, distance_upper_bound=radius_m, workers=-1)
    dist, nb = dist.reshape(len(samples), -1), nb.reshape(len(samples), -1)
    near = np.isfinite(dist)
    seen = np.zeros(len(samples), bool)
    if not near.any():
        return seen
    scene = raycasting_scene(truth)
    for c in range(nb.shape[1]):  # nearest point's sonar first; only the samples not yet seen try the next
        todo = np.flatnonzero(near[:, c] & ~seen)
        for a in range(0, len(todo), chunk):
            r = todo[a:a + chunk]
            origin = sensor[nb[r, c]]
            ray = samples[r] - origin
            length = np.linalg.norm(ray, axis=1)
            unit = ray / np.maximum(length, 1e-9)[:, None]
            hit = scene.cast_rays(o3d.core.Tensor(np.hstack([origin, unit]).astype(np.float32)))["t_hit"].numpy()
            seen[r[hit >= length - tolerance_m]] = True
    return seen


def _keep(mesh: TriangleMesh, faces: np.ndarray) -> TriangleMesh:
    return TriangleMesh(mesh.vertices, mesh.faces[faces])


def _sample_count(area: float, per_m2: float, cap: int, floor: int = 2000) -> int:
    return int(min(cap, max(floor, area * per_m2)))


def mesh_quality(mesh: TriangleMesh, truth: TriangleMesh | None = None, measured_points: np.ndarray | None = None,
                 truth_labels_names: dict[int, str] | None = None, seen_radius_m: float = 0.10,
                 scored_radius_m: float = 0.5, recovered_within_m: float = 0.10, samples_per_m2: float = 10000.0,
                 max_samples: int = 300_000, seed: int = 0, self_intersection: bool = True,
                 measured_sensor: np.ndarray | None = None) -> dict:
    """Quality figures of ``mesh``; distances when ``truth`` and ``measured_points`` are given.

    ``truth`` carries ``face_attributes['component']`` and ``component_names``
    (``truth_labels_names`` overrides those names). ``recovered_fraction`` holds, for
    the whole truth and each component, the fraction of its seen area lying within
    ``recovered_within_m`` of the reconstruction. ``measured_sensor`` (where the sonar
    was for each measured point) makes "seen" mean in sight of the sonar too (``in_sight``).
    """

    out = topology(mesh, self_intersection)
    invented = invented_area(mesh)
    if invented is not None:
        out["invented_area_m2"] = invented
    if truth is None or measured_points is None or mesh.n_triangles == 0:
        return out
    reconstructed = ~invented_mask(mesh)
    labelled = invented is not None and reconstructed.any()
    measured = np.asarray(measured_points, np.float64).reshape(-1, 3)
    tree = cKDTree(measured, balanced_tree=False, compact_nodes=False)
    # truth -> reconstruction, over the seen part of the truth
    t_area = float(truth.face_areas().sum())
    t_pts, t_face = sample_surface(truth, _sample_count(t_area, samples_per_m2, max_samples), seed)
    if measured_sensor is not None and len(measured_sensor) == len(measured):
        t_seen = in_sight(truth, t_pts, tree, measured_sensor, seen_radius_m)
    else:
        t_seen = np.isfinite(tree.query(t_pts, distance_upper_bound=seen_radius_m)[0])
    scored_mesh = _keep(mesh, reconstructed) if labelled else mesh
    d_truth = distance_to(scored_mesh, t_pts[t_seen])
    # reconstruction -> truth, over the reconstructed faces (or, unlabelled, the reconstruction near the data)
    r_area = float(mesh.face_areas().sum())
    r_pts, _ = sample_surface(mesh, _sample_count(r_area, samples_per_m2, max_samples), seed + 1,
                              face_mask=reconstructed if labelled else None)
    if labelled:
        r_scored = np.ones(len(r_pts), bool)
        unscored = float(mesh.face_areas()[~reconstructed].sum())
    else:
        r_scored = np.isfinite(tree.query(r_pts, distance_upper_bound=scored_radius_m)[0])
        unscored = r_area * float(1 - r_scored.mean())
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
    if labelled and len(d_truth) and len(d_rec):  # the worse direction
        mean = max(float(d_truth.mean()), float(d_rec.mean()))
        p95 = max(float(np.quantile(d_truth, 0.95)), float(np.quantile(d_rec, 0.95)))
    else:  # pooled over both directions
        mean = float(pooled.mean()) if len(pooled) else None
        p95 = float(np.quantile(pooled, 0.95)) if len(pooled) else None
    out.update({
        "mean_error_m": round(mean, 4) if mean is not None else None,
        "p95_error_m": round(p95, 4) if p95 is not None else None,
        "error_scored_on": "reconstructed faces, worse direction" if labelled else "faces near the data, both directions pooled",
        "truth_to_mesh_mean_m": round(float(d_truth.mean()), 4) if len(d_truth) else None,
        "truth_to_mesh_p95_m": round(float(np.quantile(d_truth, 0.95)), 4) if len(d_truth) else None,
        "mesh_to_truth_mean_m": round(float(d_rec.mean()), 4) if len(d_rec) else None,
        "mesh_to_truth_p95_m": round(float(np.quantile(d_rec, 0.95)), 4) if len(d_rec) else None,
        "seen_area_m2": seen_area,
        "unscored_area_m2": round(unscored, 3),
        "recovered_fraction": recovered,
    })
    return out
