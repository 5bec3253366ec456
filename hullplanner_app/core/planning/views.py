"""Sonar view model (method.md section 5): which mesh faces a hovering vehicle sees.

A view is a station (x, y, z) in metres and a heading in radians. At a station the
vehicle hovers and sweeps its profiling sonar in pitch; one frame is a fan about
30 degrees wide in vehicle-relative heading. The fan is tilted about the vehicle's
lateral axis, so its width stays 30 degrees at every pitch. Precisely, a ray from
the sonar with unit direction d is in the swept volume when

* its angle to the vertical plane through the heading is at most half the frame
  width: ``|d . lateral| <= sin(heading_span / 2)``, and
* its pitch, the angle of its projection on that vertical plane measured from the
  horizontal forward direction, lies within ``+-pitch_sweep / 2`` (the default 180
  degrees: anything from straight down to straight up in front of the vehicle).

(A wedge in horizontal azimuth would instead shrink to nothing under the vehicle,
which a tilted fan does not do.) A face is seen when its centroid is in the range
window, in that volume, optionally at an incidence angle below a maximum, and not
occluded: a ray cast from the station to the centroid first hits the mesh no
nearer than the centroid's distance minus a small tolerance.

Headings follow the mathematical convention in the hull frame (x starboard, y
forward, z up): heading 0 looks along +x, pi/2 along +y (forward).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import open3d as o3d
from scipy import sparse

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.mesh_quality import invented_mask, raycasting_scene


@dataclass(frozen=True)
class SonarViewModel:
    """What one hover-and-sweep station covers. Defaults are the published ones.

    ``max_incidence_rad``: faces seen more obliquely than this (angle between the ray
    and the face normal, either side of the face) are not counted; None: no limit.
    ``occlusion_tolerance_m``: how much nearer than a centroid the first hit along
    the ray may be and still count as that face (ray casting is in float32).
    """

    heading_span_rad: float = math.radians(30.0)
    pitch_sweep_rad: float = math.radians(180.0)
    min_range_m: float = 1.0
    max_range_m: float = 4.0
    max_incidence_rad: float | None = None
    occlusion_tolerance_m: float = 1e-3

    def __post_init__(self) -> None:
        if not 0 < self.heading_span_rad <= 2 * math.pi:
            raise InputError(f"the frame width in heading must be within (0, 360] degrees, not "
                             f"{math.degrees(self.heading_span_rad):g}")
        if not 0 < self.pitch_sweep_rad <= 2 * math.pi:
            raise InputError(f"the pitch sweep must be within (0, 360] degrees, not {math.degrees(self.pitch_sweep_rad):g}")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise InputError(f"the range window must satisfy 0 <= minimum < maximum, not "
                             f"{self.min_range_m:g} to {self.max_range_m:g} m")
        if self.max_incidence_rad is not None and not 0 < self.max_incidence_rad <= math.pi / 2:
            raise InputError("the maximum incidence angle must be within (0, 90] degrees")
        if self.occlusion_tolerance_m < 0:
            raise InputError("the occlusion tolerance must not be negative")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Viewpoint:
    """A station in metres (hull frame) and the heading in radians (0 = +x, pi/2 = +y)."""

    x: float
    y: float
    z: float
    heading_rad: float

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z, self.heading_rad], dtype=np.float64)


def as_view_array(views) -> np.ndarray:
    """Views as an (m, 4) float array of x, y, z, heading: accepts Viewpoints or rows."""
    if isinstance(views, Viewpoint):
        return views.as_array()[None]
    if len(views) and isinstance(views[0], Viewpoint):
        return np.array([v.as_array() for v in views])
    arr = np.asarray(views, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise InputError(f"views must be rows of x, y, z, heading, not an array of shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError("views must have finite coordinates and headings")
    return arr


class FaceGrid:
    """Face centroids bucketed in cubic cells, so a station only tests the faces of
    the cells its range window and sector can reach (instead of every face)."""

    def __init__(self, centroids: np.ndarray, cell_m: float):
        self.cell_m = float(cell_m)
        self.origin = centroids.min(axis=0) if len(centroids) else np.zeros(3)
        key = np.floor((centroids - self.origin) / self.cell_m).astype(np.int64)
        dims = key.max(axis=0) + 1 if len(key) else np.ones(3, np.int64)
        flat = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
        self.order = np.argsort(flat, kind="stable")
        cells, start, count = np.unique(flat[self.order], return_index=True, return_counts=True)
        self.start, self.count = start, count
        ck = np.stack([cells // (dims[1] * dims[2]), (cells // dims[2]) % dims[1], cells % dims[2]], axis=1)
        self.centers = self.origin + (ck + 0.5) * self.cell_m
        self.radius = 0.5 * math.sqrt(3.0) * self.cell_m

    def faces_near(self, position: np.ndarray, forward: np.ndarray, lateral: np.ndarray,
                   model: SonarViewModel) -> np.ndarray:
        """Faces of every cell that may hold a seen centroid (a superset)."""
        r = self.centers - position
        dist = np.linalg.norm(r, axis=1)
        ok = (dist <= model.max_range_m + self.radius) & (dist >= model.min_range_m - self.radius)
        # loosen the angular tests by the angle the cell subtends
        near = dist <= self.radius * 1.01
        slack = np.where(near, np.pi, np.arcsin(np.clip(self.radius / np.maximum(dist, 1e-12), 0, 1)))
        half = model.heading_span_rad / 2
        if half < math.pi / 2:
            lat_angle = np.arcsin(np.clip(np.abs(r @ lateral) / np.maximum(dist, 1e-12), 0, 1))
            ok &= lat_angle <= half + slack
        if model.pitch_sweep_rad < 2 * math.pi:
            pitch = np.arctan2(r[:, 2], r @ forward)
            ok &= np.abs(pitch) <= model.pitch_sweep_rad / 2 + slack
        cells = np.flatnonzero(ok)
        if len(cells) == 0:
            return np.zeros(0, np.int64)
        lengths = self.count[cells]
        idx = np.repeat(self.start[cells] - np.cumsum(lengths) + lengths, lengths) + np.arange(lengths.sum())
        return self.order[idx]


def inspection_targets(mesh: TriangleMesh) -> np.ndarray:
    """Faces worth inspecting: all but those the meshing invented (caps over the
    survey's openings, welds, filled holes: ``face_attributes['origin']``), which
    stand for no hull plating. No view sees the others, so they are in no roadmap,
    coverage or uncertainty figure, as a deck above the water is in none."""

    return ~invented_mask(mesh)


class VisibilityEngine:
    """Visibility of one mesh's faces from many stations, with the ray-casting scene,
    centroids, normals and the cell grid built once. Only ``targets`` (default:
    ``inspection_targets``) are ever seen; every face occludes."""

    def __init__(self, mesh: TriangleMesh, model: SonarViewModel = SonarViewModel(), scene=None,
                 targets: np.ndarray | None = None):
        if mesh.n_triangles == 0:
            raise InputError("the mesh has no faces to plan views of")
        self.mesh = mesh
        self.targets = inspection_targets(mesh) if targets is None else np.asarray(targets, bool)
        if not self.targets.any():
            raise InputError("every face of the mesh was invented by the meshing (caps, welds, filled holes), "
                             "so there is nothing to plan views of")
        self.model = model
        self.centroids = mesh.vertices[mesh.faces].mean(axis=1)
        self.normals = mesh.face_normals()
        self.scene = raycasting_scene(mesh) if scene is None else scene
        extent = float(np.max(np.ptp(self.centroids, axis=0))) if len(self.centroids) > 1 else 1.0
        # cells of an eighth of the maximum range (a narrow sector wastes little of a
        # cell), but never more than ~128 per axis
        self.grid = FaceGrid(self.centroids, max(model.max_range_m / 8, extent / 128, 1e-6))

    def _candidates(self, view: np.ndarray, face_mask: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Faces passing the range, sector, pitch and incidence tests for one view:
        (face indices, unit ray directions, distances). ``face_mask`` limits the faces."""
        m = self.model
        p = view[:3]
        h = view[3]
        forward = np.array([math.cos(h), math.sin(h), 0.0])
        lateral = np.array([-math.sin(h), math.cos(h), 0.0])
        faces = self.grid.faces_near(p, forward, lateral, m)
        faces = faces[self.targets[faces]]
        if face_mask is not None:
            faces = faces[face_mask[faces]]
        r = self.centroids[faces] - p
        dist = np.sqrt(np.einsum("ij,ij->i", r, r))
        ok = (dist >= m.min_range_m) & (dist <= m.max_range_m) & (dist > 0)
        faces, r, dist = faces[ok], r[ok], dist[ok]
        d = r / dist[:, None]
        ok = np.ones(len(faces), bool)
        if m.heading_span_rad / 2 < math.pi / 2:
            ok &= np.abs(d @ lateral) <= math.sin(m.heading_span_rad / 2) + 1e-12
        elif m.heading_span_rad < 2 * math.pi:
            # a fan wider than 180 degrees: test the horizontal azimuth instead
            az = np.arctan2(d @ lateral, d @ forward)
            ok &= np.abs(az) <= m.heading_span_rad / 2
        if m.pitch_sweep_rad < 2 * math.pi:
            half = m.pitch_sweep_rad / 2
            if abs(half - math.pi / 2) < 1e-12:
                ok &= d @ forward >= -1e-12  # the default: the whole half-space in front
            else:
                ok &= np.abs(np.arctan2(d[:, 2], d @ forward)) <= half + 1e-12
        if m.max_incidence_rad is not None:
            cos_inc = np.abs(np.einsum("ij,ij->i", self.normals[faces], d))
            ok &= cos_inc >= math.cos(m.max_incidence_rad) - 1e-12
        return faces[ok], d[ok], dist[ok]

    def visible(self, views, face_mask: np.ndarray | None = None, chunk_rays: int = 2_000_000) -> list[np.ndarray]:
        """For each view, the sorted indices of the faces it sees (only among
        ``face_mask`` when given: cheaper when few faces matter)."""
        views = as_view_array(views)
        out: list[np.ndarray] = []
        pending: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        n_pending = 0

        def flush():
            nonlocal pending, n_pending
            if not pending:
                return
            rays = np.empty((n_pending, 6), np.float32)
            at = 0
            for p, faces, d, _ in pending:
                rays[at:at + len(faces), :3] = p
                rays[at:at + len(faces), 3:] = d
                at += len(faces)
            t_hit = self.scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
            at = 0
            for _, faces, _, dist in pending:
                t = t_hit[at:at + len(faces)]
                at += len(faces)
                out.append(np.sort(faces[t >= dist - self.model.occlusion_tolerance_m]))
            pending, n_pending = [], 0

        for view in views:
            faces, d, dist = self._candidates(view, face_mask)
            pending.append((view[:3], faces, d, dist))
            n_pending += len(faces)
            if n_pending >= chunk_rays:
                flush()
        flush()
        return out

    def visibility_matrix(self, views) -> sparse.csr_matrix:
        """(views x faces) boolean matrix: entry (i, f) is True when view i sees face f."""
        seen = self.visible(views)
        return seen_lists_to_matrix(seen, self.mesh.n_triangles)


def seen_lists_to_matrix(seen: list[np.ndarray], n_faces: int) -> sparse.csr_matrix:
    indptr = np.concatenate([[0], np.cumsum([len(s) for s in seen])]).astype(np.int64)
    indices = np.concatenate(seen).astype(np.int32) if seen else np.zeros(0, np.int32)
    data = np.ones(len(indices), dtype=bool)
    return sparse.csr_matrix((data, indices, indptr), shape=(len(seen), n_faces))


def visible_faces(view, mesh: TriangleMesh, model: SonarViewModel = SonarViewModel(),
                  scene=None) -> np.ndarray:
    """Sorted indices of the faces of ``mesh`` seen from one view (Viewpoint or x, y, z, heading)."""
    return VisibilityEngine(mesh, model, scene).visible(as_view_array(view))[0]


def visibility_matrix(views, mesh: TriangleMesh, model: SonarViewModel = SonarViewModel(),
                      scene=None) -> sparse.csr_matrix:
    """(views x faces) sparse boolean matrix of which view sees which face."""
    return VisibilityEngine(mesh, model, scene).visibility_matrix(views)
