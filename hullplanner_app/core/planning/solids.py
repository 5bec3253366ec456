"""The solid parts of a mesh: what the vehicle can never be inside, closed or not.

A hull model from CAD or MeshLab is rarely closed: the deck is left out, the
model stops at a forward cut, it comes in many pieces, some of them
non-manifold. A station inside such a hull is as unreachable as one inside a
closed hull, but a parity (occupancy) test needs a closed surface and a ray
test escapes through the holes. So each connected piece of the mesh is made
closed first:

* a piece whose every edge is shared by two faces is closed already;
* otherwise its boundary edges (used by one face) are chained into loops and
  each loop is capped by a fan from its centroid. A planar hole (a deck at the
  waterline, a forward cut) is capped exactly; a curved one by a surface the
  boundary spans, which is what the generalised winding number (Jacobson et
  al. 2013) makes of a hole too;
* a piece that is flat (a plate, a thin sheet: its smallest principal extent
  under 1 % of its largest) bounds no volume and stays a sheet.

A hull model without a deck is open at the top, in a horizontal plane (the
waterline, or wherever the model was cut), and that hole is often joined to
another one that is not in its plane (the deck and a forward cut make one
L-shaped opening, which one fan would cap badly). So a piece whose boundary
runs largely (a fifth of its length or more) in the horizontal plane of its
highest point is first joined with its mirror image in that plane (faces lying
in the plane dropped): the deck opening disappears, and what is left (the
forward cut and its mirror) is one planar loop, capped exactly. The mirror half
lies above the cut, where the real hull goes on up (or where the vehicle never
goes, above the water).

The caps are also kept clear of, like the mesh: where a model stops at a cut,
the real ship goes on, so the vehicle must not slip in through the opening.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from hullplanner_app.core.base.mesh_quality import triangle_scene

FLAT_RATIO = 0.01


def _pieces(vertices: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    """The faces of each connected piece (connected through shared vertices)."""
    nv = len(vertices)
    if not len(faces):
        return []
    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(nv, nv))
    _, vlabel = connected_components(graph, directed=False)
    flabel = vlabel[faces[:, 0]]
    order = np.argsort(flabel, kind="stable")
    cuts = np.flatnonzero(np.diff(flabel[order])) + 1
    return [faces[idx] for idx in np.split(order, cuts)]


def boundary_edges(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(m, 2) vertex pairs of the edges used by exactly one face."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1).astype(np.int64)
    key = e[:, 0] * n_vertices + e[:, 1]
    uniq, idx, counts = np.unique(key, return_index=True, return_counts=True)
    return e[idx[counts == 1]]


def boundary_loops(edges: np.ndarray) -> list[list[int]]:
    """Chain boundary edges into loops of vertex indices. Where more than two
    boundary edges meet at a vertex (a non-manifold boundary), the walk takes
    any unused edge, so every edge ends up in exactly one walk; walks that do
    not close are closed by their cap all the same."""
    adjacency: dict[int, list[int]] = {}
    for k, (a, b) in enumerate(edges):
        adjacency.setdefault(int(a), []).append(k)
        adjacency.setdefault(int(b), []).append(k)
    used = np.zeros(len(edges), bool)
    loops = []
    for start_edge in range(len(edges)):
        if used[start_edge]:
            continue
        used[start_edge] = True
        a, b = (int(v) for v in edges[start_edge])
        loop, current = [a, b], b
        while True:
            nxt = next((k for k in adjacency[current] if not used[k]), None)
            if nxt is None:
                break
            used[nxt] = True
            u, v = (int(x) for x in edges[nxt])
            current = v if u == current else u
            if current == a:
                break
            loop.append(current)
        if len(loop) >= 3:
            loops.append(loop)
    return loops


def _is_flat(points: np.ndarray) -> bool:
    if len(points) < 4:
        return True
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return bool(s[-1] <= FLAT_RATIO * max(s[0], 1e-12))


def _open_top(vertices: np.ndarray, edges: np.ndarray, top: float, tol: float) -> bool:
    """True when a fifth or more of the boundary's length lies in the plane z = top."""
    a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    flat = (np.abs(a[:, 2] - top) <= tol) & (np.abs(b[:, 2] - top) <= tol)
    return bool(length[flat].sum() >= 0.2 * max(length.sum(), 1e-300))


def solid_pieces(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, dict]:
    """The mesh's vertices with the mirror and cap vertices appended, the faces
    of each solid piece (closed, or mirrored and capped), the cap faces alone,
    and figures: pieces, closed, capped, mirrored, sheets, holes."""
    vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    extra: list[np.ndarray] = []
    solids: list[np.ndarray] = []
    all_caps: list[np.ndarray] = []
    info = {"pieces": 0, "closed": 0, "capped": 0, "mirrored": 0, "sheets": 0, "holes": 0}
    n = len(vertices)
    scale = float(np.ptp(vertices, axis=0).max()) if len(vertices) else 1.0
    tol = 1e-6 * max(scale, 1.0)

    def add(points: np.ndarray) -> np.ndarray:
        start = n + sum(len(x) for x in extra)
        extra.append(points)
        return np.arange(start, start + len(points))

    for piece in _pieces(vertices, faces):
        info["pieces"] += 1
        edges = boundary_edges(piece, n)
        if not len(edges):
            solids.append(piece)
            info["closed"] += 1
            continue
        used = np.unique(piece)
        if _is_flat(vertices[used]):
            info["sheets"] += 1
            continue
        solid = piece
        top = float(vertices[used, 2].max())
        if _open_top(vertices, edges, top, tol):
            on_plane = np.abs(vertices[:, 2] - top) <= tol
            kept = piece[~on_plane[piece].all(axis=1)]  # faces lying in the plane fall inside the union
            off = np.unique(kept[~on_plane[kept]])
            mirror = np.arange(n)  # vertices in the plane are their own image
            image = vertices[off].copy()
            image[:, 2] = 2 * top - image[:, 2]
            mirror[off] = add(image)
            solid = np.vstack([kept, mirror[kept][:, ::-1]])
            info["mirrored"] += 1
        total = n + sum(len(x) for x in extra)
        every = np.vstack([vertices] + extra) if extra else vertices
        caps = []
        for loop in boundary_loops(boundary_edges(solid, total)):
            c = add(every[loop].mean(axis=0)[None])[0]
            ring = np.asarray(loop, np.int64)
            caps.append(np.column_stack([np.full(len(ring), c), ring, np.roll(ring, -1)]))
            info["holes"] += 1
        solids.append(np.vstack([solid] + caps))
        all_caps += caps
        info["capped"] += 1
    all_vertices = np.vstack([vertices] + extra) if extra else vertices
    cap_faces = np.vstack(all_caps) if all_caps else np.zeros((0, 3), np.int64)
    return all_vertices, solids, cap_faces, info


def _disjoint_groups(vertices: np.ndarray, solids: list[np.ndarray]) -> list[list[np.ndarray]]:
    """Solid pieces in groups whose bounding boxes do not overlap: a parity test on
    a group's union is each piece's own test, and a model in thousands of pieces
    needs a few scenes, not thousands. Overlapping pieces (a rudder buried in the
    counter) go to different groups, so each is still tested on its own."""
    groups: list[list[np.ndarray]] = []
    boxes: list[list[np.ndarray]] = []
    order = sorted(range(len(solids)), key=lambda k: -len(solids[k]))
    for k in order:
        used = vertices[np.unique(solids[k])]
        lo, hi = used.min(axis=0), used.max(axis=0)
        for group, members in zip(groups, boxes):
            los, his = np.array([b[0] for b in members]), np.array([b[1] for b in members])
            if not np.any(np.all((lo <= his) & (hi >= los), axis=1)):
                group.append(solids[k])
                members.append((lo, hi))
                break
        else:
            groups.append([solids[k]])
            boxes.append([(lo, hi)])
    return groups


class Solids:
    """Inside tests and the obstacle surface (mesh plus caps) of a mesh.

    ``obstacle``: a raycasting scene of the mesh and the caps, for distances
    (clearance) and rays; ``inside(points)``: True inside any solid piece (each
    piece on its own, or with pieces whose boxes it does not touch, so parts
    that overlap, like a rudder buried in the counter, still count; three rays
    vote)."""

    def __init__(self, vertices, faces):
        vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
        self.vertices, solids, cap_faces, self.info = solid_pieces(vertices, faces)
        self.n_cap_faces = len(cap_faces)
        self.obstacle = triangle_scene(self.vertices, np.vstack([faces, cap_faces]) if len(cap_faces) else faces)
        self._scenes = [triangle_scene(self.vertices, np.vstack(g)) for g in _disjoint_groups(self.vertices, solids)]

    def inside(self, points) -> np.ndarray:
        p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3), np.float32)
        out = np.zeros(len(p), bool)
        if len(p):
            t = o3d.core.Tensor(p)
            for scene in self._scenes:
                out |= scene.compute_occupancy(t, nsamples=3).numpy() > 0.5
        return out

    def distance(self, points) -> np.ndarray:
        p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3), np.float32)
        if not len(p):
            return np.zeros(0)
        return self.obstacle.compute_distance(o3d.core.Tensor(p)).numpy().astype(np.float64)
