"""Redundant roadmap (method.md section 5): many feasible views, every face seen r times.

Views are sampled until every face is seen by at least ``redundancy`` of them, so
that the selection rules have alternatives to choose among; faces that no feasible
view can see are reported (how many, how much area, where), not raised.

A view is feasible when the vehicle can hover there: at least ``clearance_m`` from
the mesh, inside the workspace box (the mesh's box grown by the maximum range),
below the water surface by a margin, above an optional seafloor, and not enclosed
by the mesh (a station from which every one of 14 rays hits the mesh is inside a
closed part or a cavity the vehicle cannot reach; a station inside a solid piece,
closed or with its holes capped, core/planning/solids.py, is refused too: an open model
without a deck or with a forward cut lets the rays escape). Nothing assumes a
hull shape: open, non-manifold or inconsistently oriented meshes and thin blades
work, since stations are placed on either side of a face (more often on its
normal's side).

Sampling, seeded: most samples pick a face still seen fewer than r times and place
a station at a random range along a jittered normal, heading towards the face;
the rest are uniform in the workspace with a uniform heading. A sampled view joins
the roadmap only when it sees a face still short of r views. A face that stays
short after ``attempts_per_face`` samples aimed at it is given up on, and sampling
stops once ``stall_batches`` batches in a row added no view.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
import open3d as o3d
from scipy import sparse

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh, describe_point
from hullplanner_app.core.planning.solids import Solids
from hullplanner_app.core.planning.views import SonarViewModel, VisibilityEngine, seen_lists_to_matrix


@dataclass(frozen=True)
class RoadmapSettings:
    """How views are sampled. Lengths in metres.

    ``water_surface_z_m`` None: no surface (an object in open water);
    ``seafloor_z_m`` None: no seafloor. ``max_samples`` bounds the sampled stations
    (feasible or not), ``max_views`` the roadmap's size.
    """

    redundancy: int = 3
    clearance_m: float = 1.0
    water_surface_z_m: float | None = 0.0
    surface_margin_m: float = 0.5
    seafloor_z_m: float | None = None
    seafloor_margin_m: float = 0.5
    uniform_fraction: float = 0.1
    normal_side_probability: float = 0.75
    attempts_per_face: int = 25
    stall_batches: int = 8
    max_samples: int = 200_000
    max_views: int = 20_000
    batch: int = 512
    seed: int = 0

    def __post_init__(self) -> None:
        if self.redundancy < 1:
            raise InputError(f"the redundancy must be at least 1 view per face, not {self.redundancy}")
        if self.clearance_m < 0:
            raise InputError(f"the clearance must not be negative, not {self.clearance_m:g} m")
        if not 0 <= self.uniform_fraction <= 1 or not 0 <= self.normal_side_probability <= 1:
            raise InputError("the uniform fraction and the normal-side probability must be within 0 to 1")
        if min(self.max_samples, self.max_views, self.batch, self.attempts_per_face, self.stall_batches) < 1:
            raise InputError("the sample and view budgets, batch, attempts per face and stall batches must be positive")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Roadmap:
    """Feasible views (m, 4: x, y, z metres, heading radians) and what they see.

    ``seen`` is a (m x faces) sparse boolean CSR matrix; ``counts`` the number of
    roadmap views seeing each face. ``unseeable`` holds the faces no sampled feasible
    view sees, ``short`` the faces seen but by fewer than ``redundancy`` views.
    """

    views: np.ndarray
    seen: sparse.csr_matrix
    counts: np.ndarray
    redundancy: int
    model: SonarViewModel
    settings: RoadmapSettings
    face_areas: np.ndarray
    face_centroids: np.ndarray
    samples: int = 0
    seconds: float = 0.0
    info: dict = field(default_factory=dict)
    targets: np.ndarray | None = None  # faces to inspect (views.inspection_targets); None: all

    @property
    def n_views(self) -> int:
        return len(self.views)

    def _targets(self) -> np.ndarray:
        return np.ones(len(self.counts), bool) if self.targets is None else self.targets

    @property
    def unseeable(self) -> np.ndarray:
        """Faces to inspect that no view sees (invented faces are not to inspect)."""
        return np.flatnonzero((self.counts == 0) & self._targets())

    @property
    def short(self) -> np.ndarray:
        return np.flatnonzero((self.counts > 0) & (self.counts < self.redundancy))

    def unseeable_report(self, max_places: int = 20) -> dict:
        """How many faces no feasible view sees, their area, and where they are:
        bounding box and up to ``max_places`` centres of 0.5 m cells holding most of
        that area (largest first). JSON-able."""
        idx = self.unseeable
        total = float(self.face_areas[self._targets()].sum())
        area = float(self.face_areas[idx].sum())
        report = {"faces": int(len(idx)), "area_m2": round(area, 4),
                  "area_pct": round(100 * area / total, 3) if total > 0 else 0.0,
                  "short_faces": int(len(self.short)), "bbox_min_m": None, "bbox_max_m": None, "places_m": []}
        if len(idx):
            c = self.face_centroids[idx]
            report["bbox_min_m"] = [round(float(v), 3) for v in c.min(axis=0)]
            report["bbox_max_m"] = [round(float(v), 3) for v in c.max(axis=0)]
            key = np.floor(c / 0.5).astype(np.int64)
            _, inverse = np.unique(key, axis=0, return_inverse=True)
            inverse = inverse.ravel()
            a = self.face_areas[idx]
            cell_area = np.bincount(inverse, weights=a)
            weights = np.maximum(a, 1e-30)
            centre = np.stack([np.bincount(inverse, weights=weights * c[:, k]) for k in range(3)], axis=1)
            centre /= np.bincount(inverse, weights=weights)[:, None]
            for cell in np.argsort(-cell_area)[:max_places]:
                report["places_m"].append([round(float(v), 3) for v in centre[cell]])
        return report

    def summary(self) -> dict:
        targets = self._targets()
        return {"views": int(self.n_views), "faces": int(len(self.counts)), "redundancy": int(self.redundancy),
                "samples": int(self.samples), "seconds": round(self.seconds, 3),
                "faces_redundant_pct": round(100 * float(np.mean(self.counts[targets] >= self.redundancy)), 3),
                "invented_faces_left_out": int((~targets).sum()),
                "unseeable": self.unseeable_report(), **self.info}



# 6 axis and 8 diagonal directions for the enclosure test
_DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
                       + [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)


def workspace_box(mesh: TriangleMesh, model: SonarViewModel, settings: RoadmapSettings) -> tuple[np.ndarray, np.ndarray]:
    """Where stations may be: the mesh's box grown by the maximum range, cut by the
    water surface (less its margin) and the seafloor (plus its margin)."""
    lo, hi = mesh.bounds()
    lo, hi = lo - model.max_range_m, hi + model.max_range_m
    if settings.water_surface_z_m is not None:
        hi[2] = min(hi[2], settings.water_surface_z_m - settings.surface_margin_m)
    if settings.seafloor_z_m is not None:
        lo[2] = max(lo[2], settings.seafloor_z_m + settings.seafloor_margin_m)
    return lo, hi


def feasible(points: np.ndarray, scene, lo: np.ndarray, hi: np.ndarray, clearance_m: float,
             solids=None) -> np.ndarray:
    """Mask of stations inside the box, with the clearance, and not enclosed by the mesh.

    ``solids`` (core/solids.Solids): when given, its obstacle (the mesh and the
    caps of its holes) replaces ``scene``, and stations inside a solid piece,
    closed or capped, are refused too: the rays alone escape through the
    missing deck or the forward cut of an open model."""
    if solids is not None:
        scene = solids.obstacle
    ok = np.all((points >= lo) & (points <= hi), axis=1)
    if not ok.any():
        return ok
    idx = np.flatnonzero(ok)
    dist = scene.compute_distance(o3d.core.Tensor(points[idx].astype(np.float32))).numpy()
    idx = idx[dist >= clearance_m]
    ok[:] = False
    if len(idx) == 0:
        return ok
    origins = np.repeat(points[idx], len(_DIRECTIONS), axis=0)
    dirs = np.tile(_DIRECTIONS, (len(idx), 1))
    t_hit = scene.cast_rays(o3d.core.Tensor(np.hstack([origins, dirs]).astype(np.float32)))["t_hit"].numpy()
    enclosed = np.isfinite(t_hit).reshape(len(idx), len(_DIRECTIONS)).all(axis=1)
    idx = idx[~enclosed]
    if solids is not None and len(idx):
        idx = idx[~solids.inside(points[idx])]
    ok[idx] = True
    return ok


def build_roadmap(mesh: TriangleMesh, model: SonarViewModel = SonarViewModel(),
                  settings: RoadmapSettings = RoadmapSettings(), engine: VisibilityEngine | None = None,
                  progress=None) -> Roadmap:
    """Sample feasible views until every face is seen ``settings.redundancy`` times
    or the budgets run out. ``progress(fraction_redundant)`` is called after each
    batch and may return True to stop early (a cancel). Same settings, same roadmap."""
    started = time.perf_counter()
    engine = VisibilityEngine(mesh, model) if engine is None else engine
    scene = engine.scene
    solids = Solids(mesh.vertices, mesh.faces)
    rng = np.random.default_rng(settings.seed)
    n_faces = mesh.n_triangles
    centroids, normals = engine.centroids, engine.normals
    areas = mesh.face_areas()
    lo, hi = workspace_box(mesh, model, settings)
    r = settings.redundancy
    counts = np.zeros(n_faces, np.int64)
    tries = np.zeros(n_faces, np.int64)
    tries[~engine.targets] = settings.attempts_per_face  # invented faces: never aimed at
    views: list[np.ndarray] = []
    seen: list[np.ndarray] = []
    samples = 0
    feasible_samples = 0
    min_d = max(model.min_range_m, settings.clearance_m)
    max_d = model.max_range_m
    if min_d >= max_d:
        min_d = model.min_range_m  # clearance beyond the range window: rely on the clearance check
    empty_box = bool(np.any(lo > hi))
    stalled = 0
    while stalled < settings.stall_batches and not empty_box and samples < settings.max_samples and len(views) < settings.max_views:
        need = np.flatnonzero((counts < r) & (tries < settings.attempts_per_face))
        if len(need) == 0:
            break
        n = min(settings.batch, settings.max_samples - samples)
        n_uniform = int(rng.binomial(n, settings.uniform_fraction))
        n_target = n - n_uniform
        target = need[rng.integers(0, len(need), n_target)]
        np.add.at(tries, target, 1)
        # jittered normal on either side of the face, a random range in the window
        side = np.where(rng.random(n_target) < settings.normal_side_probability, 1.0, -1.0)
        nrm = normals[target] * side[:, None]
        degenerate = np.linalg.norm(nrm, axis=1) < 0.5
        nrm[degenerate] = rng.normal(size=(int(degenerate.sum()), 3))
        jitter = rng.normal(size=(n_target, 3)) * 0.35
        direction = nrm / np.linalg.norm(nrm, axis=1, keepdims=True) + jitter
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
        d = rng.uniform(min_d, max_d, n_target)
        pts_t = centroids[target] + direction * d[:, None]
        to_face = centroids[target] - pts_t
        heading_t = np.arctan2(to_face[:, 1], to_face[:, 0]) + rng.uniform(-0.5, 0.5, n_target) * model.heading_span_rad / 2
        pts_u = rng.uniform(lo, hi, size=(n_uniform, 3))
        heading_u = rng.uniform(-np.pi, np.pi, n_uniform)
        pts = np.vstack([pts_t, pts_u])
        heading = np.concatenate([heading_t, heading_u])
        samples += n
        ok = feasible(pts, scene, lo, hi, settings.clearance_m, solids)
        stalled += 1
        if not ok.any():
            continue
        feasible_samples += int(ok.sum())
        cand = np.column_stack([pts[ok], np.mod(heading[ok] + np.pi, 2 * np.pi) - np.pi])
        # first only among the faces still short of r views: most samples late in
        # the run see none of them and cost no full visibility computation
        needy = (counts < r) & engine.targets
        if needy.mean() < 0.5:
            useful = [len(f) > 0 for f in engine.visible(cand, face_mask=needy)]
            cand = cand[np.array(useful, bool)]
        for view, faces in zip(cand, engine.visible(cand)):
            if len(faces) and np.any(counts[faces] < r):
                views.append(view)
                stalled = 0
                seen.append(faces.astype(np.int32))
                counts[faces] += 1
                if len(views) >= settings.max_views:
                    break
        if progress is not None and progress(float(np.mean(counts[engine.targets] >= r))):
            break
    view_arr = np.array(views, np.float64).reshape(-1, 4)
    matrix = seen_lists_to_matrix(seen, n_faces)
    return Roadmap(view_arr, matrix, counts, r, model, settings, areas, centroids, samples,
                   time.perf_counter() - started,
                   {"feasible_samples": int(feasible_samples), "mesh_pieces": dict(solids.info),
                    "workspace_min_m": [float(v) for v in lo],
                    "workspace_max_m": [float(v) for v in hi]}, targets=engine.targets.copy())


def unseeable_sentence(report: dict | None, max_places: int = 3) -> str | None:
    """The warning for faces no collision-free view can see (``Roadmap.unseeable_report``):
    how many, how much area, the box they lie in and the largest places; None when
    every face can be seen. Planning goes on without them: the operator decides
    whether to inspect them another way (a diver, a closer vehicle)."""
    if not report or not report.get("faces"):
        return None
    n = int(report["faces"])
    places = ", ".join(describe_point(p) for p in report.get("places_m", [])[:max_places])
    return (f"{n:,} face{'s' if n != 1 else ''} ({report['area_m2']:.2f} m², {report['area_pct']:.1f} % of the "
            f"area) cannot be seen from any collision-free view; they lie within "
            f"{describe_point(report['bbox_min_m'])} to {describe_point(report['bbox_max_m'])}, most at {places}")
