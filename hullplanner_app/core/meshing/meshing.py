"""A closed mesh from a cleaned, component-labelled cloud (method.md section 2).

Each component (hull, shaft, propeller, rudder, ...) is meshed on its own: even
sub-sampling, normals facing the sonar that saw each point, optional duplication
of one-sided flat parts to their far side, screened Poisson, density trimming and
removal of surface far from the data. The component meshes are then sampled into
one oriented cloud and a final Poisson over the union (untrimmed) gives one
watertight, manifold piece whose vertices carry the component labels.

Two things the method leaves implicit are made explicit here. open3d's Poisson has
Neumann boundaries, so over a survey with big openings (the unseen deck, the
forward cut) it does not close but balloons out to its domain's walls: the
openings are capped on the data's bounding box first (``box_caps``). And parts
whose junction was not seen (rudder under the counter, hub on its shaft) come out
as separate pieces that "keep the largest piece" would drop: they are welded to
their nearest piece with a short capsule (gap up to 0.3 m): found from the samples
before the final Poisson, so that it usually runs once, and from its pieces before a
second run for any the samples did not show.

What is not from the points is said (issue 14): every face of the final mesh gets
``face_attributes['origin']`` (ORIGIN_*: data, cap, weld, filled hole) from the kind
of the final Poisson's nearest sample, kept through simplification; the planner
leaves the invented faces out and the quality report scores only the others. A
box cap with surveyed surface just behind it (the bounding box of a real open hull
runs beside its flat bottom and its widest side) is left out, so the closing
surface covers the openings only. The simplification reaches its triangle budget
in checked steps or says why (``simplify_to_budget``).

Every function is top level and takes plain arrays and dataclasses, so the GUI can
run ``reconstruct`` in a spawned worker process.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import asdict, dataclass, field, fields
from typing import Callable

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from hullplanner_app.core.base.errors import Cancelled, InputError
from hullplanner_app.core.base.geometry import TriangleMesh, describe_point
from hullplanner_app.core.base.mesh_quality import (ORIGIN_CAP, ORIGIN_DATA, ORIGIN_GAP, ORIGIN_HOLE, ORIGIN_WELD,
                                               face_pieces, mesh_topology, sample_barycentric, self_intersections)


def kdtree(points: np.ndarray) -> cKDTree:
    """A KD-tree for survey points (unbalanced: the balanced build is many times
    slower to query on gridded sonar data)."""
    return cKDTree(np.asarray(points, np.float64), balanced_tree=False, compact_nodes=False)


def _from_dict(cls, data: dict, what: str):
    if not isinstance(data, dict):
        raise InputError(f"{what} must be a mapping, not {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(f"{what} has unknown setting {unknown[0]!r}")
    return cls(**data)


@dataclass
class ComponentSettings:
    """How one component is meshed."""

    subsample: float = 0.1  # fraction of the points kept by even spatial sub-sampling (at their voxel means)
    depth: int = 9  # Poisson octree depth (cells = 1.1 x component extent / 2**depth)
    duplicate_far_side: bool = False  # flat part seen from one side: mirror points behind it
    offset_m: float | None = None  # far-side offset; None: three Poisson cells (or half the spacing)
    density_trim: float = 0.02  # drop Poisson vertices in this lowest density quantile
    normal_neighbours: int = 24
    samples_per_node: float = 1.5  # Poisson: more averages more noise, at the cost of detail

    def __post_init__(self) -> None:
        if not 0 < self.subsample <= 1:
            raise InputError(f"subsample must be in (0, 1], not {self.subsample}")
        if not 4 <= int(self.depth) <= 14:
            raise InputError(f"Poisson depth must be between 4 and 14, not {self.depth}")
        if not 0 <= self.density_trim < 0.5:
            raise InputError(f"density_trim must be in [0, 0.5), not {self.density_trim}")
        if int(self.normal_neighbours) < 3:
            raise InputError(f"normal_neighbours must be at least 3, not {self.normal_neighbours}")
        if self.offset_m is not None and self.offset_m <= 0:
            raise InputError(f"offset_m must be positive, not {self.offset_m}")
        self.depth = int(self.depth)
        self.normal_neighbours = int(self.normal_neighbours)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "ComponentSettings":
        return _from_dict(cls, data, "component mesh settings")


def default_per_component() -> dict[str, ComponentSettings]:
    """Settings for the usual stern parts. Thin parts have few points, so keep them
    all; the rudder is flat and smooth, so average more noise. The hull's normals
    come from 48 neighbours (24 before): its sub-sample is sparse and noisy, and it
    is smooth; measured on the CAD-like open stern (truth components), truth -> mesh
    2.16 / 5.86 -> 2.07 / 5.67 cm, mesh -> truth 1.92 / 5.44 -> 1.78 / 5.04 cm (mean /
    p95); 48 on the thin parts lost shaft and propeller."""
    return {
        "hull": ComponentSettings(normal_neighbours=48),
        "propeller": ComponentSettings(subsample=1.0, depth=9, samples_per_node=1.5),
        "shaft": ComponentSettings(subsample=1.0, depth=8, samples_per_node=3.0),
        "rudder": ComponentSettings(subsample=0.5, depth=9, samples_per_node=3.0),
    }


AUTO_PART = re.compile(r"part \d+")  # the names auto_partition gives the parts it cannot name


CLOSINGS = ("data", "box")

MIN_SUBSAMPLED = 10  # points a component must keep after sub-sampling (normals need neighbours)
MIN_EXTENT_M = 0.01  # a component's points must spread at least this far: no ship part is smaller


def check_component_sizes(labels: np.ndarray, names: dict[int, str], settings: "MeshSettings",
                          floor: int = 0, points: np.ndarray | None = None) -> None:
    """Refuse, before any work, a component with too few points to mesh (the sentence
    names the component, its point count and the minimum, and the way out) or, with
    ``points``, one whose points all lie in one spot (see _check_spread).

    The minimum is what the steps need (MeshSettings.points_needed: MIN_SUBSAMPLED
    points left after sub-sampling), and at least ``floor`` (``reconstruct`` passes
    ``min_points``)."""
    labels = np.asarray(labels).reshape(-1)
    ids, counts = np.unique(labels, return_counts=True)
    for cid, count in zip(ids.tolist(), counts.tolist()):
        if cid < 0:
            continue
        name = names.get(cid, f"component {cid}")
        need = max(int(floor), settings.points_needed(name))
        if count < need:
            sub = settings.settings_for(name).subsample
            raise InputError(f"component {name!r} has only {count:,} point{'s' if count != 1 else ''}; at least "
                             f"{need:,} are needed to mesh it (at sub-sampling {sub:g}), so label more points "
                             f"as {name} or give these to a neighbouring component")
        if points is not None:
            _check_spread(np.asarray(points, np.float64).reshape(-1, 3)[labels == cid], name)


def _check_spread(points: np.ndarray, name: str) -> None:
    """Refuse points that all lie within MIN_EXTENT_M of each other (a stuck echo, a
    wrong unit): no ship part is that small, and open3d's Poisson crashes the whole
    process (segmentation fault) on points that coincide."""
    extent = float(np.ptp(points, axis=0).max()) if len(points) else 0.0
    if not extent >= MIN_EXTENT_M:
        raise InputError(f"Poisson reconstruction of {name!r} can make no surface: its {len(points):,} points lie "
                         f"within {extent * 100:.1f} cm of {describe_point(points[0])}, so check the cloud's units "
                         f"or the component labels")


@dataclass
class MeshSettings:
    """How the whole stern is meshed: per-component settings and the final pass."""

    default: ComponentSettings = field(default_factory=ComponentSettings)
    per_component: dict[str, ComponentSettings] = field(default_factory=default_per_component)
    # at least this; raised so that final cells are <= final_cell_m. Not 9: on a sparse simulated
    # Nantucket survey (frames 0.2 m apart) depth 9 left a 55 m2 hole that the repair filled flat
    final_depth: int = 10
    subdivide_edge_m: float | None = None  # subdivide the final mesh to this mean edge length
    min_points: int = 10  # components with fewer points are refused (the sub-sampling needs more: points_needed)
    # finest final Poisson cell: about the range noise (2 cm); finer cells add no detail the points support
    # (issue 15: PoissonRecon's own log puts the Curtiss points at depth ~9.5, and depth 11 gave the faces of
    # depth 10, 30 % slower). 1 cm before, which took the Curtiss preset to depth 11; measured there at
    # depth 10 (automatic components): mean 1.84 cm, p95 4.19 cm, every part >= 97.7 % recovered. None: final_depth
    final_cell_m: float | None = 0.02
    # the fine final Poisson makes ~2 triangles per cleaned point; simplify to this many per cleaned
    # point (0.2 = the published meshes' two triangles per 10 %-sub-sampled point); None: keep all
    triangles_per_point: float | None = 0.2
    min_triangles_per_m2: float = 250.0  # but never coarser than this (published: 280 and 440 per m^2): thin
    # blades of a sparse survey would collapse
    # how the survey's openings are closed: "data" keeps a cap only where no data lies just behind it (a cap
    # on the bounding box that would double a surveyed surface is left out) and simplification retries
    # before it gives up; "box" is the earlier method (every box cap, one simplification attempt)
    closing: str = "data"
    cap_behind_m: float = 0.5  # "data": how far behind a cap sample data make it a duplicate (metres)
    data_reach_m: float | None = 0.10  # a face farther than this from every point is invented (a gap); None: off

    def __post_init__(self) -> None:
        if not 5 <= int(self.final_depth) <= 13:
            raise InputError(f"final Poisson depth must be between 5 and 13, not {self.final_depth}")
        if self.subdivide_edge_m is not None and self.subdivide_edge_m <= 0:
            raise InputError(f"subdivide_edge_m must be positive, not {self.subdivide_edge_m}")
        if int(self.min_points) < 10:
            raise InputError(f"min_points must be at least 10, not {self.min_points}")
        if self.final_cell_m is not None and self.final_cell_m <= 0:
            raise InputError(f"final_cell_m must be positive, not {self.final_cell_m}")
        if self.triangles_per_point is not None and self.triangles_per_point <= 0:
            raise InputError(f"triangles_per_point must be positive, not {self.triangles_per_point}")
        if self.closing not in CLOSINGS:
            raise InputError(f"closing must be one of {', '.join(CLOSINGS)}, not {self.closing!r}")
        if self.data_reach_m is not None and self.data_reach_m <= 0:
            raise InputError(f"data_reach_m must be positive, not {self.data_reach_m}")
        if self.cap_behind_m < 0:
            raise InputError(f"cap_behind_m must not be negative, not {self.cap_behind_m}")
        self.final_depth = int(self.final_depth)
        self.min_points = int(self.min_points)

    def settings_for(self, name: str) -> ComponentSettings:
        """The settings of component ``name``: its own, else (for "part N", a part the
        automatic partition could not name) those of "part" when given, else the default.

        No "part" entry by default: measured on the CAD-like open stern (automatic
        components, same machine), "part N" kept whole like the propeller raised the
        propeller's recovery 87.1 -> 92.2 % and the rudder's 93.3 -> 97.0 %, but
        mesh -> truth went 3.1/10.4 -> 3.4/11.2 cm and meshing 38 -> 142 s: the
        partition also calls hull patches "part N" there."""
        if name in self.per_component:
            return self.per_component[name]
        if AUTO_PART.fullmatch(name) and "part" in self.per_component:
            return self.per_component["part"]
        return self.default

    def points_needed(self, name: str) -> int:
        """The fewest points component ``name`` can be meshed from: enough that its
        sub-sample keeps MIN_SUBSAMPLED points for the normals and Poisson."""
        return math.ceil(MIN_SUBSAMPLED / self.settings_for(name).subsample - 1e-9)

    def to_dict(self) -> dict:
        return {
            "default": self.default.to_dict(),
            "per_component": {k: v.to_dict() for k, v in self.per_component.items()},
            "final_depth": self.final_depth,
            "subdivide_edge_m": self.subdivide_edge_m,
            "min_points": self.min_points,
            "final_cell_m": self.final_cell_m,
            "triangles_per_point": self.triangles_per_point,
            "min_triangles_per_m2": self.min_triangles_per_m2,
            "closing": self.closing,
            "cap_behind_m": self.cap_behind_m,
            "data_reach_m": self.data_reach_m,
        }

    @classmethod
    def from_dict(cls, data: dict) -> "MeshSettings":
        if not isinstance(data, dict):
            raise InputError(f"mesh settings must be a mapping, not {type(data).__name__}")
        data = dict(data)
        if "default" in data:
            data["default"] = ComponentSettings.from_dict(data["default"])
        if "per_component" in data:
            per = data["per_component"]
            if not isinstance(per, dict):
                raise InputError("per_component mesh settings must be a mapping of component names")
            data["per_component"] = {str(k): ComponentSettings.from_dict(v) for k, v in per.items()}
        return _from_dict(cls, data, "mesh settings")


# ---------------------------------------------------------------------------- steps


def even_subsample(points: np.ndarray, fraction: float, seed: int = 0, tolerance: float = 0.02,
                   return_means: bool = False):
    """Indices (sorted) of about ``fraction`` of the points, spread evenly in space.

    A voxel grid keeps one real point per occupied voxel (the one nearest the voxel
    centre); the voxel size is found by bisection so the count is within
    ``tolerance`` of ``fraction * N``. The grid origin is shifted at random (seeded).
    With ``return_means``, also the mean position of each kept point's voxel (same order).
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    n = len(points)
    if not 0 < fraction <= 1:
        raise InputError(f"the sub-sampling fraction must be in (0, 1], not {fraction}")
    target = max(1, int(round(fraction * n)))
    if target >= n or n < 2 or float(np.ptp(points, axis=0).max()) <= 0:
        idx = np.arange(n if target >= n or n < 2 else min(target, n))
        return (idx, points[idx]) if return_means else idx
    lo_p = points.min(axis=0)
    extent = float((points.max(axis=0) - lo_p).max())
    rng = np.random.default_rng(seed)
    shift = rng.random(3)

    def keys(size: float) -> np.ndarray:
        cells = np.floor((points - lo_p) / size + shift).astype(np.int64)
        dims = cells.max(axis=0) + 1
        return (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]

    def count(size: float) -> int:
        return len(np.unique(keys(size)))

    # bisection on log(size): small voxels keep (nearly) every point, large ones few
    lo, hi = math.log(extent / 2 ** 19), math.log(extent * 2)
    best_size, best_err = math.exp(hi), float("inf")
    for _ in range(48):
        mid = 0.5 * (lo + hi)
        c = count(math.exp(mid))
        err = abs(c - target)
        if err < best_err:
            best_size, best_err = math.exp(mid), err
        if err <= tolerance * target:
            break
        if c > target:
            lo = mid
        else:
            hi = mid
    size = best_size
    k = keys(size)
    cells = np.floor((points - lo_p) / size + shift)
    centre = (cells + 0.5 - shift) * size + lo_p
    d2 = ((points - centre) ** 2).sum(axis=1)
    order = np.lexsort((d2, k))
    first = np.ones(n, bool)
    first[1:] = k[order][1:] != k[order][:-1]
    if return_means:
        group = np.cumsum(first) - 1  # voxel of each point in `order`
        sums = np.zeros((int(group[-1]) + 1, 3))
        np.add.at(sums, group, points[order])
        means = sums / np.bincount(group)[:, None]
        kept = order[first]
        sort = np.argsort(kept)
        return kept[sort], means[sort]
    return np.sort(order[first])


def _o3d_cloud(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    return pc


def estimate_normals(points: np.ndarray, sensor: np.ndarray | None, k: int = 24) -> np.ndarray:
    """Unit normals from the ``k`` nearest neighbours (open3d), each flipped to face
    the sonar position it was measured from: outward without global propagation.
    Without sensor positions, normals face away from the centroid."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) < 3:
        raise InputError(f"normals need at least 3 points, not {len(points)}")
    pc = _o3d_cloud(points)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(int(min(k, len(points) - 1))))
    normals = np.asarray(pc.normals).copy()
    toward = (np.asarray(sensor, np.float64) - points) if sensor is not None else points - points.mean(axis=0)
    flip = np.einsum("ij,ij->i", normals, toward) < 0
    normals[flip] *= -1
    return normals


def duplicate_far_side(points: np.ndarray, normals: np.ndarray, offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The points plus copies ``offset_m`` behind them (along -normal) with flipped
    normals, so that Poisson closes a part seen from one side into a thin solid."""
    points = np.asarray(points, np.float64)
    normals = np.asarray(normals, np.float64)
    return np.vstack([points, points - offset_m * normals]), np.vstack([normals, -normals])


def _from_o3d(mesh: o3d.geometry.TriangleMesh) -> TriangleMesh:
    return TriangleMesh(np.asarray(mesh.vertices), np.asarray(mesh.triangles))


def _to_o3d(mesh: TriangleMesh) -> o3d.geometry.TriangleMesh:
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                     o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))


def poisson_cell(points: np.ndarray, depth: int, scale: float = 1.1) -> float:
    """Finest Poisson cell size (metres) over these points at this depth."""
    extent = float(np.ptp(np.asarray(points).reshape(-1, 3), axis=0).max()) if len(points) else 0.0
    return scale * extent / 2 ** depth


def poisson(points: np.ndarray, normals: np.ndarray, depth: int, density_trim: float = 0.0,
            name: str = "component", samples_per_node: float = 1.5, scale: float = 1.1) -> TriangleMesh:
    """Screened Poisson (open3d); vertices in the lowest ``density_trim`` quantile of
    the Poisson density (surface invented far from samples) are removed. The mesh
    keeps ``vertex_attributes['density']``."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) < 3:
        raise InputError(f"Poisson reconstruction of {name!r} produced no surface: it had only "
                         f"{len(points)} points")
    extent = float(np.ptp(points, axis=0).max())
    if not extent > 1e-6:  # open3d's Poisson crashes the process on points that all coincide
        raise InputError(f"Poisson reconstruction of {name!r} produced no surface: its {len(points):,} points "
                         f"all lie at one place, {describe_point(points[0])}")
    pc = _o3d_cloud(points, normals)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
            pc, depth=int(depth), scale=float(scale), samples_per_node=float(samples_per_node),
            n_threads=1)  # threaded Poisson differs run to run in the last bits: results must repeat
    density = np.asarray(density)
    if len(mesh.triangles) == 0:
        raise InputError(f"Poisson reconstruction of {name!r} produced no surface from its "
                         f"{len(points):,} points; their normals may be unusable (check the sensor positions)")
    if density_trim > 0:
        mask = density < np.quantile(density, density_trim)
        mesh.remove_vertices_by_mask(mask)
        density = density[~mask]
    if len(mesh.triangles) == 0:
        raise InputError(f"Poisson reconstruction of {name!r} produced no surface from its "
                         f"{len(points):,} points; their normals may be unusable (check the sensor positions)")
    out = _from_o3d(mesh)
    out.vertex_attributes["density"] = density.astype(np.float32)
    return out


def _keep_faces(mesh: TriangleMesh, keep: np.ndarray) -> TriangleMesh:
    """The mesh without the dropped faces and the vertices they alone used."""
    faces = mesh.faces[keep]
    used = np.zeros(len(mesh.vertices), bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    return TriangleMesh(mesh.vertices[used], remap[faces],
                        {k: v[used] for k, v in mesh.vertex_attributes.items()},
                        {k: v[keep] for k, v in mesh.face_attributes.items()},
                        dict(mesh.component_names))


def sample_spacing(points: np.ndarray) -> float:
    """Median distance from a point to its nearest neighbour."""
    if len(points) < 2:
        return 0.0
    d, _ = kdtree(points).query(points, k=2)
    return float(np.median(d[:, 1]))


CELLS_PER_SPACING = 3  # a component's Poisson cell: no finer than a third of its sample spacing


def component_depth(points: np.ndarray, spacing: float, depth: int) -> int:
    """The Poisson depth of a component: ``depth`` (its settings), lowered until the
    cells are no finer than a third of the sub-sampled points' spacing. Finer cells
    fit the noise and cost time without detail (method.md: "the octree depth is
    chosen to keep detail without fitting the noise"); a small part of a few dozen
    sparse points, which auto partition makes, no longer costs a full-depth solve.
    The depth is the finest whose cells are not finer than that (floor; the next finer
    one before): on the bundled sample the hull went from 9 to 8 with the same 42k
    triangles and 20 % less Poisson time, the propeller and rudder from 8 to 7, with
    the same error and recovery (bench_meshing)."""
    if spacing <= 0:
        return int(depth)
    extent = 1.1 * float(np.ptp(points, axis=0).max())
    supported = math.floor(math.log2(max(extent * CELLS_PER_SPACING / spacing, 2.0)) + 1e-9)
    return int(max(4, min(int(depth), supported)))


def mesh_component(points: np.ndarray, sensor: np.ndarray | None, settings: ComponentSettings,
                   name: str = "component", keep_within_spacings: float = 3.0, seed: int = 0,
                   neighbours: np.ndarray | None = None, junction_m: float = 0.05) -> TriangleMesh:
    """Poisson mesh of one component, kept only near its data (so it may be open).

    Sub-sample evenly (each kept point at its voxel's mean), estimate normals facing the sonar, optionally duplicate to
    the far side (by ``offset_m``, or three Poisson cells), Poisson at
    ``component_depth`` (``settings.depth`` at most), drop the lowest-density vertices away from the samples, then
    the triangles farther than ``keep_within_spacings`` sample spacings (or Poisson
    cells, whichever is larger) from every input point. With ``neighbours`` (the
    points of the other components), surface within ``junction_m`` of them and of
    this component's data is kept too: where two parts join, the data is often
    occluded, and this overlap lets the final Poisson join them into one piece.
    (0.3 m before: measured on the CAD-like open stern, that overlap is Poisson's
    guess and the final mesh followed it, truth -> mesh 2.32 / 6.51 -> 2.21 / 6.10 cm,
    mesh -> truth 2.15 / 6.33 -> 1.99 / 5.68 cm, mean / p95; parts it no longer joins
    are welded, merge_and_close.)"""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) < 3:
        raise InputError(f"component {name!r} has only {len(points)} points; at least 3 are needed to mesh it")
    _check_spread(points, name)
    # each kept point stands at the mean of its voxel's points: the average of the range noise.
    # Measured on the CAD-like open stern (truth components, bench_fidelity's survey): truth -> mesh
    # 2.21 / 6.10 -> 2.16 / 5.86 cm, mesh -> truth 1.99 / 5.68 -> 1.92 / 5.44 cm (mean / p95)
    idx, p = even_subsample(points, settings.subsample, seed=seed, return_means=True)
    s = None if sensor is None else np.asarray(sensor, np.float64).reshape(-1, 3)[idx]
    if len(p) < MIN_SUBSAMPLED:
        raise InputError(f"component {name!r} keeps only {len(p)} of its {len(points):,} points after sub-sampling "
                         f"at {settings.subsample:g}; at least {MIN_SUBSAMPLED} are needed, so raise its "
                         f"sub-sampling fraction")
    normals = estimate_normals(p, s, settings.normal_neighbours)
    spacing = sample_spacing(p)
    depth = component_depth(p, spacing, settings.depth)
    cell = poisson_cell(p, depth)
    reach = max(spacing, cell)
    if settings.duplicate_far_side:
        offset = settings.offset_m if settings.offset_m is not None else max(3.0 * cell, 0.5 * spacing)
        p, normals = duplicate_far_side(p, normals, offset)
        reach = max(reach, offset)  # the thin solid's rim rounds off about that far out
    mesh = poisson(p, normals, depth, 0.0, name, settings.samples_per_node)
    tree = kdtree(p)
    if settings.density_trim > 0:
        # low Poisson density far from the samples: bubbles. (The rims of thin parts
        # have low density too, but lie on the data.)
        density = mesh.vertex_attributes["density"]
        d_vertex, _ = tree.query(mesh.vertices, distance_upper_bound=2.0 * reach)
        drop = (density < np.quantile(density, settings.density_trim)) & ~np.isfinite(d_vertex)
        mesh = _keep_faces(mesh, ~drop[mesh.faces].any(axis=1))
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    dist, _ = tree.query(centroids, distance_upper_bound=max(keep_within_spacings * reach, 2 * junction_m))
    keep = dist <= keep_within_spacings * reach
    if neighbours is not None and len(neighbours):
        near_own = np.isfinite(dist) & ~keep
        d_other, _ = kdtree(neighbours).query(centroids[near_own], distance_upper_bound=junction_m)
        keep[np.flatnonzero(near_own)[np.isfinite(d_other)]] = True
    if not keep.any():
        raise InputError(f"Poisson reconstruction of {name!r} produced no surface from its "
                         f"{len(points):,} points; their normals may be unusable (check the sensor positions)")
    return _keep_faces(mesh, keep)


def vertex_normals(mesh: TriangleMesh) -> np.ndarray:
    """Area-weighted unit vertex normals."""
    tri = mesh.vertices[mesh.faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # twice the area, as weight
    vn = np.zeros_like(mesh.vertices)
    for k in range(3):
        np.add.at(vn, mesh.faces[:, k], fn)
    length = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.divide(vn, length, out=np.zeros_like(vn), where=length > 0)


def sample_oriented(mesh: TriangleMesh, spacing_m: float, seed: int = 0, max_points: int = 2_000_000
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Points spread uniformly over the area at about one per ``spacing_m`` squared,
    with normals interpolated from the vertex normals."""

    total = float(mesh.face_areas().sum())
    n = int(min(max_points, max(100, total / spacing_m ** 2)))
    face, w = sample_barycentric(mesh, n, seed)
    f = mesh.faces[face]
    pts = np.einsum("ij,ijk->ik", w, mesh.vertices[f])
    vn = vertex_normals(mesh)
    nrm = np.einsum("ij,ijk->ik", w, vn[f])
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    bad = length[:, 0] < 1e-9
    nrm = np.divide(nrm, length, out=np.zeros_like(nrm), where=length > 0)
    if bad.any():
        nrm[bad] = mesh.face_normals()[face[bad]]
    return pts, nrm


def _largest_piece(mesh: TriangleMesh) -> TriangleMesh:
    """The piece (faces joined across edges) with the most faces."""

    labels, n = face_pieces(mesh.faces)
    if n <= 1:
        return mesh
    return _keep_faces(mesh, labels == int(np.argmax(np.bincount(labels))))


def _clean(mesh: o3d.geometry.TriangleMesh) -> o3d.geometry.TriangleMesh:
    mesh.remove_duplicated_vertices()
    mesh.remove_degenerate_triangles()
    mesh.remove_duplicated_triangles()
    mesh.remove_unreferenced_vertices()
    return mesh


def signed_volume(mesh: TriangleMesh) -> float:
    tri = mesh.vertices[mesh.faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)


def final_depth_for(points: np.ndarray, settings: MeshSettings) -> int:
    """The final Poisson depth: ``final_depth``, raised until cells are at most
    ``final_cell_m`` (capped at 12)."""
    depth = settings.final_depth
    if settings.final_cell_m is not None and len(points):
        extent = 1.1 * float(np.ptp(points, axis=0).max())
        depth = max(depth, min(12, math.ceil(math.log2(max(extent / settings.final_cell_m, 1.0)))))
    return depth


def _subdivide(mesh: o3d.geometry.TriangleMesh, target: float, max_rounds: int = 6) -> o3d.geometry.TriangleMesh:
    for _ in range(max_rounds):
        v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
        edges = np.linalg.norm(v[t[:, [1, 2, 0]]] - v[t], axis=2)
        if edges.mean() <= target or len(t) * 4 > 20_000_000:
            break
        mesh = mesh.subdivide_midpoint(1)
    return mesh


def label_vertices(vertices: np.ndarray, labelled_points: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Component id (int16) of each vertex: that of the nearest labelled point."""
    _, nearest = kdtree(labelled_points).query(vertices, workers=-1)
    return np.asarray(labels)[nearest].astype(np.int16)


# box_caps' coarse Poisson takes one sample per cube of this many of its cells: 0.2 to 0.4 closed the open box
# of tests/core/test_fidelity.py as before, 0.5 left most of its top uncapped
PROBE_SPACING_CELLS = 0.25


def _one_per_voxel(points: np.ndarray, size: float) -> np.ndarray:
    """Indices (sorted) of one point per occupied cubic voxel of ``size`` metres: the first."""
    if not len(points) or size <= 0:
        return np.arange(len(points))
    cells = np.floor((points - points.min(axis=0)) / size).astype(np.int64)
    dims = cells.max(axis=0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    return np.sort(np.unique(keys, return_index=True)[1])


def box_caps(points: np.ndarray, normals: np.ndarray, box: tuple[np.ndarray, np.ndarray] | None = None,
             cell_m: float | None = None, max_voxels: float = 8e6, bridge_m: float = 0.3, seed: int = 0,
             behind_m: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Oriented samples that close the openings of an open survey surface.

    open3d's Poisson has Neumann boundaries: over a surface with big openings (the
    unsurveyed deck, the forward cut) the reconstruction balloons out to the walls
    of its domain and stays open there. Here a coarse Poisson over the samples
    bridges the openings; where that surface crosses the walls of a box B (the data's
    bounding ``box`` grown by two voxels, so that no data touches the walls) it
    draws closed curves on B's surface, which split the walls into regions. A wall
    region on the inner side of the coarse surface (voted with its outward normals)
    closes an opening: it gets flat samples with the wall's outward normal. Samples
    of the coarse surface inside B but away from the data (the bridges between the
    data's rim and the walls) are added. Returns those samples, their normals and
    the mask of the input samples inside B (the others must be left out).

    With ``behind_m`` > 0 a cap sample is also left out when data lie within
    ``behind_m`` behind it (inward from its wall): there the wall is not an
    opening but runs beside a surveyed surface (a flat bottom above the keel's
    lowest point, the side of a hull narrower than its widest section), and a cap
    there would add a second surface a little off the true one.
    """
    from scipy import ndimage

    lo, hi = (points.min(axis=0), points.max(axis=0)) if box is None else (np.asarray(box[0]), np.asarray(box[1]))
    extent = hi - lo
    h = max(cell_m or 0.0, float(np.prod(extent + 1e-3) / max_voxels) ** (1 / 3), float(extent.max()) / 1024, 1e-3)
    data_lo, data_hi = lo, hi
    lo, hi = lo - 2 * h, hi + 2 * h
    extent = hi - lo
    inside_b = np.all((points >= lo) & (points <= hi), axis=1)
    points, normals = points[inside_b], normals[inside_b]
    # cells within a factor sqrt(2) of h (the nearest depth, not the next finer one): on the bundled
    # sample 7 instead of 8, half the cost, the same caps
    depth = int(np.clip(round(math.log2(1.1 * float(extent.max()) / h)), 6, 10))
    # the coarse surface needs samples about its cell apart, not the component meshes' (which follow their
    # data): thinned to one per quarter cell (PROBE_SPACING_CELLS); Poisson's cost follows its sample count
    probe = _one_per_voxel(points, PROBE_SPACING_CELLS * h)
    coarse = poisson(points[probe], normals[probe], depth, 0.0, "the openings")
    dims = np.maximum(np.ceil(extent / h).astype(int), 3)
    h_axis = extent / dims
    cp, cn = sample_oriented(coarse, h / 3, seed=seed, max_points=4_000_000)
    inside_box = np.all((cp >= lo) & (cp <= hi), axis=1)
    cp, cn = cp[inside_box], cn[inside_box]
    idx = np.minimum(((cp - lo) / h_axis).astype(int), dims - 1)
    shell = np.zeros(dims, bool)
    shell[[0, -1], :, :] = True
    shell[:, [0, -1], :] = True
    shell[:, :, [0, -1]] = True
    on_shell = shell[idx[:, 0], idx[:, 1], idx[:, 2]]
    barrier = np.zeros(dims, bool)
    bi = idx[on_shell]
    barrier[bi[:, 0], bi[:, 1], bi[:, 2]] = True
    far_tree = kdtree(points)
    out_p, out_n = [], []
    if barrier.any():
        flat = np.ravel_multi_index(bi.T, dims)
        uniq, inv = np.unique(flat, return_inverse=True)
        pos = np.zeros((len(uniq), 3))
        nrm = np.zeros((len(uniq), 3))
        np.add.at(pos, inv, cp[on_shell])
        np.add.at(nrm, inv, cn[on_shell])
        pos /= np.bincount(inv, minlength=len(uniq))[:, None]
        label, n_regions = ndimage.label(shell & ~barrier, structure=ndimage.generate_binary_structure(3, 1))
        vote = np.zeros(n_regions + 1)
        b_idx = np.stack(np.unravel_index(uniq, dims), -1)
        for axis in range(3):
            for step in (-1, 1):
                r = b_idx.copy()
                r[:, axis] += step
                ok = (r[:, axis] >= 0) & (r[:, axis] < dims[axis])
                lab = label[r[ok, 0], r[ok, 1], r[ok, 2]]
                # the step's direction along the coarse normal: + on its outer side
                np.add.at(vote, lab, step * nrm[ok, axis])
        inside = np.flatnonzero(vote < 0)
        inside = inside[inside > 0]
        cap = np.isin(label, inside)
        rng = np.random.default_rng(seed)
        for axis in range(3):
            for side, wall in ((0, data_lo[axis]), (dims[axis] - 1, data_hi[axis])):
                sl = [slice(None)] * 3
                sl[axis] = side
                cells = np.argwhere(cap[tuple(sl)])
                if not len(cells):
                    continue
                others = [a for a in range(3) if a != axis]
                pts = np.empty((len(cells), 3))
                for j, a in enumerate(others):
                    pts[:, a] = lo[a] + (cells[:, j] + rng.random(len(cells))) * h_axis[a]
                pts[:, axis] = wall
                nrm_w = np.zeros((len(cells), 3))
                nrm_w[:, axis] = 1.0 if side else -1.0
                out_p.append(pts)
                out_n.append(nrm_w)
    if out_p:
        cap_p, cap_n = np.vstack(out_p), np.vstack(out_n)
        d, _ = far_tree.query(cap_p, distance_upper_bound=1.5 * h)
        cap_p, cap_n = cap_p[~np.isfinite(d)], cap_n[~np.isfinite(d)]
        if behind_m > 0 and len(cap_p):
            free = np.ones(len(cap_p), bool)
            for t in np.arange(1.5 * h, behind_m + 1e-9, 1.5 * h):
                idx = np.flatnonzero(free)
                d, _ = far_tree.query(cap_p[idx] - t * cap_n[idx], distance_upper_bound=1.5 * h)
                free[idx[np.isfinite(d)]] = False
            cap_p, cap_n = cap_p[free], cap_n[free]
    else:
        cap_p, cap_n = np.zeros((0, 3)), np.zeros((0, 3))
    # the coarse surface's bridges between the data and the walls, at about h spacing
    keep = np.random.default_rng(seed + 1).random(len(cp)) < 1 / 9
    bp, bn = cp[keep], cn[keep]
    d, _ = far_tree.query(bp, distance_upper_bound=2 * h)
    bridge = ~np.isfinite(d)
    # only near the caps: elsewhere the coarse surface would add webs (between blades)
    if len(cap_p) and bridge.any():
        d_cap, _ = kdtree(cap_p).query(bp[bridge], distance_upper_bound=bridge_m)
        bridge[np.flatnonzero(bridge)[~np.isfinite(d_cap)]] = False
    else:
        bridge[:] = False
    # caps lie on the data's box: samples beyond it are left out
    bridge &= np.all((bp >= data_lo) & (bp <= data_hi), axis=1)
    inside_data = np.zeros(len(inside_b), bool)
    inside_data[np.flatnonzero(inside_b)] = np.all((points >= data_lo) & (points <= data_hi), axis=1)
    in_data = np.all((bp >= data_lo) & (bp <= data_hi), axis=1)
    return (np.vstack([cap_p, bp[bridge]]), np.vstack([cap_n, bn[bridge]]), inside_data,
            (bp[in_data], bn[in_data]))


def _boundary_loops(faces: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Boundary loops (vertex sequences, in the direction of the faces' half-edges)
    and the vertices where the boundary is not a simple loop."""
    he = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    nv = int(faces.max()) + 1 if len(faces) else 0
    key = np.minimum(he[:, 0], he[:, 1]) * nv + np.maximum(he[:, 0], he[:, 1])
    order = np.argsort(key, kind="stable")
    ks = key[order]
    lone = np.ones(len(ks), bool)
    same = ks[1:] == ks[:-1]
    lone[1:] &= ~same
    lone[:-1] &= ~same
    border = he[order[lone]]
    if not len(border):
        return [], np.zeros(0, np.int64)
    out_deg = np.bincount(border[:, 0], minlength=nv)
    bad = np.flatnonzero(out_deg > 1)
    nxt = -np.ones(nv, np.int64)
    simple = out_deg[border[:, 0]] == 1
    nxt[border[simple, 0]] = border[simple, 1]
    seen = np.zeros(nv, bool)
    loops, bad_list = [], [bad]
    for start in border[simple, 0]:
        if seen[start]:
            continue
        loop = [start]
        seen[start] = True
        v = nxt[start]
        while v >= 0 and v != start and not seen[v] and len(loop) <= len(border):
            loop.append(v)
            seen[v] = True
            v = nxt[v]
        if v == start:
            loops.append(np.array(loop))
        else:
            bad_list.append(np.array(loop))
    return loops, np.unique(np.concatenate(bad_list))


def repair_manifold(mesh: TriangleMesh, rounds: int = 6, max_hole_edges: int = 400,
                    self_intersection: bool = True) -> TriangleMesh:
    """Make a closed mesh edge- and vertex-manifold (and free of self-intersections)
    with local surgery (see ``_repair``)."""
    return _repair(mesh, rounds, max_hole_edges, self_intersection)[0]


def _repair(mesh: TriangleMesh, rounds: int = 6, max_hole_edges: int = 400,
            self_intersection: bool = True) -> tuple[TriangleMesh, dict | None]:
    """Make a closed mesh edge- and vertex-manifold (and free of self-intersections)
    with local surgery: drop the triangles around every non-manifold edge or vertex
    and every crossing (a wider ring each round), keep the largest piece, and close
    each small hole left with a fan about its centroid (wound to match its
    neighbours). The result's ``face_attributes['filled']`` marks the fan faces
    (invented surface: see ORIGIN_HOLE). Also the topology of the result when a round
    found it clean (one piece, closed, manifold and, when checked, free of crossings:
    the caller need not check it again), else None."""

    vertices, faces = mesh.vertices, mesh.faces
    filled = np.asarray(mesh.face_attributes.get("filled", np.zeros(len(faces), bool)), bool)
    verified = None
    for k in range(rounds + 1):  # the last round only checks the last repair
        topo = mesh_topology(vertices, faces, self_intersection=False, details=True)
        bad = topo["bad_vertices"]
        if topo["boundary_edges"]:
            bad = np.concatenate([bad, _boundary_loops(faces)[1]])
        clean = not len(bad) and topo["boundary_edges"] == 0 and topo["pieces"] == 1
        if clean and self_intersection:
            # Poisson folds a little where flat caps meet coarser octree cells
            count, tris, edges = self_intersections(vertices, faces, return_where=True)
            topo["self_intersections"] = count
            if count:
                bad = np.unique(np.concatenate([faces[tris].ravel(), edges.ravel()]))
                clean = False
        if clean:
            topo.pop("bad_vertices")
            topo["watertight"] = topo["watertight"] and topo.get("self_intersections", 0) == 0
            verified = topo
            break
        if k == rounds:
            break
        if len(bad):
            ring = np.zeros(len(vertices), bool)
            ring[bad] = True
            for _ in range(k):  # widen
                touch = ring[faces].any(axis=1)
                ring[faces[touch].ravel()] = True
            drop = ring[faces].any(axis=1)
            faces, filled = faces[~drop], filled[~drop]
        if not len(faces):
            break
        clusters, _ = face_pieces(faces)
        keep = clusters == int(np.argmax(np.bincount(clusters)))
        piece = _keep_faces(TriangleMesh(vertices, faces), keep)
        vertices, faces, filled = piece.vertices, piece.faces, filled[keep]
        loops, _ = _boundary_loops(faces)
        new_v, new_f = [vertices], [faces]
        n = len(vertices)
        for loop in loops:
            if len(loop) > max_hole_edges:
                continue
            centre = vertices[loop].mean(axis=0)
            new_v.append(centre[None])
            new_f.append(np.stack([np.full(len(loop), n), np.roll(loop, -1), loop], -1))
            n += 1
        added = sum(len(f) for f in new_f[1:])
        vertices, faces = np.vstack(new_v), np.vstack(new_f)
        filled = np.concatenate([filled, np.ones(added, bool)])
    return TriangleMesh(vertices, faces, face_attributes={"filled": filled}), verified


def data_box(points: np.ndarray, quantile: float = 5e-4) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box of the data, robust to a few stray points."""
    if len(points) * quantile < 1:
        return points.min(axis=0), points.max(axis=0)
    return np.quantile(points, quantile, axis=0), np.quantile(points, 1 - quantile, axis=0)


def _pieces(mesh: TriangleMesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Piece of each face, area and signed volume (x6) of each piece."""

    clusters, n = face_pieces(mesh.faces)
    areas = np.bincount(clusters, weights=mesh.face_areas(), minlength=n)
    tri = mesh.vertices[mesh.faces]
    vol = np.bincount(clusters, weights=np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])),
                      minlength=len(areas))
    return clusters, areas, vol


def _welds(mesh: TriangleMesh, join_m: float, min_area_m2: float, cell: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Segments (a, b) joining the real pieces (area >= min_area_m2, outward) into
    one: Kruskal over the closest vertex pairs of the pieces, gaps up to join_m."""
    clusters, areas, vol = _pieces(mesh)
    real = [c for c in range(len(areas)) if areas[c] >= min_area_m2 and vol[c] > 0]
    if len(real) < 2:
        return []
    verts = {}
    for c in real:
        v = mesh.vertices[np.unique(mesh.faces[clusters == c])]
        verts[c] = v[:: max(1, len(v) // 20000)]
    return _nearest_pair_welds(real, verts, join_m, {c: float(areas[c]) for c in real})


FAR_JOIN_FACTOR = 4.0  # two big pieces are welded across up to this many times join_m ...
FAR_JOIN_AREA_M2 = 0.5  # ... when both have at least this area (real parts, not specks)
WELD_LONG_M = 0.3  # welds longer than this get a thicker capsule (_add_welds)
WELD_SPACING_R = 0.25  # a weld capsule's samples lie this many radii apart (but at least a final cell)


def _nearest_pair_welds(real: list, verts: dict, join_m: float, areas: dict | None = None
                        ) -> list[tuple[np.ndarray, np.ndarray]]:
    """The nearest points of every two pieces (``verts``: a sample of each piece's
    points) closer than ``join_m``, joined along a spanning tree (_spanning_welds).

    With ``areas`` (per piece), two pieces of at least FAR_JOIN_AREA_M2 each are
    also joined across up to FAR_JOIN_FACTOR * join_m: measured on the Nantucket
    preset (bench_fidelity, a third of the frames), the shaft and propeller came out
    0.37 m from the hull's skeg and the final mesh dropped their 5.5 m2 (propeller
    recovered 0 %); a weld, labelled invented, keeps the data instead."""
    trees = {c: kdtree(v) for c, v in verts.items()}
    pairs = []
    for i, a in enumerate(real):
        for b in real[i + 1:]:
            small, big = (a, b) if len(verts[a]) < len(verts[b]) else (b, a)
            both_big = areas is not None and min(areas[a], areas[b]) >= FAR_JOIN_AREA_M2
            d, j = trees[big].query(verts[small], distance_upper_bound=FAR_JOIN_FACTOR * join_m if both_big else join_m)
            if np.isfinite(d).any():
                k = int(np.argmin(d))
                pairs.append((float(d[k]), small, big, verts[small][k], verts[big][j[k]]))
    return _spanning_welds(real, pairs)


def _spanning_welds(real: list, pairs: list) -> list[tuple[np.ndarray, np.ndarray]]:
    """Kruskal: the shortest (distance, a, b, point on a, point on b) pairs that join the pieces."""
    parent = {c: c for c in real}

    def root(c):
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    welds = []
    for _, a, b, pa, pb in sorted(pairs, key=lambda t: t[0]):
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[ra] = rb
            welds.append((pa, pb))
    return welds


def _sample_pieces(pts: np.ndarray, spacing: np.ndarray, link: float, k: int = 12) -> np.ndarray:
    """The piece of each sample: a sample is joined to those of its ``k`` nearest
    within ``link`` times its own spacing (``spacing``: the component's or the
    cap's), so gaps wider than that part pieces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    tree = kdtree(pts)
    k = min(k, len(pts))
    rows, cols = [], []
    for g in np.unique(spacing):
        idx = np.flatnonzero(spacing == g)
        d, j = tree.query(pts[idx], k=k, distance_upper_bound=link * float(g), workers=-1)
        ok = np.isfinite(d)
        rows.append(np.repeat(idx, k)[ok.ravel()])
        cols.append(j[ok])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    n = len(pts)
    return connected_components(coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n, n)),
                                directed=False)[1]


# Samples farther apart than this many sample spacings lie on separate pieces of the final Poisson
# surface. Measured on the bundled sample (automatic components): at 2.5 the samples show the three
# detached parts the Poisson left (1.1, 1.1 and 0.9 m^2) and one more of 2.5 m^2 that Poisson joined
# (welded needlessly: a short capsule); at 1.5 many more pieces, at 3 the same as at 2.5.
LINK_SPACINGS = 2.5


def _sample_welds(pts: np.ndarray, area_m2: np.ndarray, join_m: float, min_area_m2: float
                  ) -> list[tuple[np.ndarray, np.ndarray]]:
    """The welds the final Poisson will need, found before it runs: the samples fall
    into pieces (gaps wider than LINK_SPACINGS of their spacing part them, as they
    part the Poisson surface), and pieces of at least ``min_area_m2`` (``area_m2``:
    the area each sample stands for) are joined as ``_welds`` joins the Poisson's."""
    if len(pts) < 2:
        return []
    lab = _sample_pieces(pts, np.sqrt(area_m2), LINK_SPACINGS)
    areas = np.bincount(lab, weights=area_m2)
    real = [int(c) for c in np.flatnonzero(areas >= min_area_m2)]
    if len(real) < 2:
        return []
    verts = {}
    for c in real:
        v = pts[lab == c]
        verts[c] = v[:: max(1, len(v) // 20000)]
    return _nearest_pair_welds(real, verts, join_m, {c: float(areas[c]) for c in real})


def _add_welds(mesh: TriangleMesh | None, pts: np.ndarray, nrm: np.ndarray, welds, cell: float, seed: int,
               kinds: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples with a capsule over each weld: samples inside a capsule are
    removed, capsule samples inside the (closed) mesh are not added; without a
    mesh (welds found before the final Poisson), those behind the nearest oriented
    sample are not. Also the kind (ORIGIN_*) of each sample: ``kinds`` of the kept
    ones, ORIGIN_WELD for the new."""
    kinds = np.zeros(len(pts), np.int8) if kinds is None else np.asarray(kinds, np.int8)
    rng = np.random.default_rng(seed + 7)
    add_p, add_n = [], []
    keep = np.ones(len(pts), bool)
    for a, b in welds:
        axis = b - a
        length = float(np.linalg.norm(axis))
        u = axis / length if length > 0 else np.array([0.0, 0.0, 1.0])
        # a weld across a long gap (a far weld, _nearest_pair_welds) gets a thicker capsule: at 6 cm
        # the simplification cut its 0.37 m tube on the Nantucket preset and could not reach the budget
        r = float(np.clip(0.3 * length, 3 * cell, 0.06 if length <= WELD_LONG_M else 0.12))
        a0, b0 = a - r * u, b + r * u  # reach into both pieces
        seg = b0 - a0
        t = np.clip(((pts - a0) @ seg) / (seg @ seg), 0, 1)
        keep &= np.linalg.norm(pts - (a0 + t[:, None] * seg), axis=1) > r
        # samples a quarter of the radius apart (25 around), no closer than a final cell: at one per
        # cell the welds were 20k of the bundled sample's 73k final samples (WELD_SPACING_R)
        spacing = max(cell, WELD_SPACING_R * r)
        n = int(4 * np.pi * r * (np.linalg.norm(seg) + r) / spacing ** 2) + 50
        d = rng.normal(size=(n, 3))
        d -= np.outer(d @ u, u)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        along = rng.random(n)
        p = a0 + along[:, None] * seg + r * d
        # round ends
        m = max(20, n // 8)
        for end, sign in ((a0, -1.0), (b0, 1.0)):
            e = rng.normal(size=(m, 3))
            e /= np.linalg.norm(e, axis=1, keepdims=True)
            e[(e @ u) * sign < 0] *= -1
            p = np.vstack([p, end + r * e])
            d = np.vstack([d, e])
        add_p.append(p)
        add_n.append(d)
    add_p, add_n = np.vstack(add_p), np.vstack(add_n)
    if mesh is not None:
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                            o3d.core.Tensor(mesh.faces.astype(np.uint32)))
        outside = scene.compute_signed_distance(o3d.core.Tensor(add_p.astype(np.float32))).numpy() > 0
    else:
        _, j = kdtree(pts[keep]).query(add_p, workers=-1)
        outside = np.einsum("ij,ij->i", add_p - pts[keep][j], nrm[keep][j]) > 0
    return (np.vstack([pts[keep], add_p[outside]]), np.vstack([nrm[keep], add_n[outside]]),
            np.concatenate([kinds[keep], np.full(int(outside.sum()), ORIGIN_WELD, np.int8)]))


def _decimate_closed(mesh: TriangleMesh, target_triangles: int) -> tuple[TriangleMesh, dict]:
    """One quadric decimation and repair; the result and its topology (the repair's
    own check when it found the result clean, so it is not checked twice)."""

    simple, topo = _repair(_from_o3d(_clean(_to_o3d(mesh).simplify_quadric_decimation(int(target_triangles)))))
    return simple, topo if topo is not None else mesh_topology(simple.vertices, simple.faces)


def _why_not_closed(topo: dict) -> str:
    problems = [f"{topo['pieces']} pieces" if topo["pieces"] != 1 else "",
                f"{topo['boundary_edges']} boundary edges" if topo["boundary_edges"] else "",
                f"{topo['nonmanifold_edges'] + topo['nonmanifold_vertices']} non-manifold places"
                if topo["nonmanifold_edges"] + topo["nonmanifold_vertices"] else "",
                f"{topo.get('self_intersections', 0)} self-intersections" if topo.get("self_intersections") else "",
                f"{topo['misoriented_edges']} misoriented edges" if topo["misoriented_edges"] else ""]
    return ", ".join(p for p in problems if p) or "not watertight"


# One decimation reduces a mesh at most this many times when the budget is approached in steps: a
# single step from the final Poisson's ~2 triangles per point to the budget (10 times fewer) leaves
# crossings between the two sides of thin blades that the repair cannot mend. Measured on the Curtiss
# preset with automatic components (1.90 M triangles, budget 212,530, busy machine): one step 35 s and
# 9 crossings left after the repair, then halving retries from the full mesh (5 attempts) 140 s; steps of
# at most 4 then the rest (1.90 M -> 475k -> 212k) pass the checks first time: the first, costly
# decimation is made once, the later ones are of a mesh a few times the budget.
STEP_RATIO = 4.0


def simplify_to_budget(mesh: TriangleMesh, target_triangles: int, retry: bool = True) -> tuple[TriangleMesh, dict]:
    """Quadric decimation to about ``target_triangles``, kept closed, and what happened.

    Each attempt decimates, then repairs as the final mesh is repaired (decimation
    leaves a few crossing triangles where thin parts meet) and is kept only if the
    result is one watertight, manifold piece that lost no part. With ``retry`` the
    budget is approached in steps of at most STEP_RATIO, each from the last closed
    mesh; a step that fails is retried as two (half the ratio, in logarithm) from
    the last closed mesh, until the budget is reached, a step of less than 1.2 fails
    or 8 attempts are made. Without ``retry`` one attempt goes straight to the
    budget. The dict holds ``target_triangles``, ``triangles``, ``reached`` (within
    10 % of the budget), ``attempts``, ``steps`` (the triangle counts tried, and
    whether each was kept) and, when not reached, ``reason``: the sentence the
    report shows."""
    target = int(target_triangles)
    info = {"target_triangles": target, "triangles": int(mesh.n_triangles), "reached": True, "attempts": 0,
            "steps": []}
    best, why = mesh, None
    best_area = float(best.face_areas().sum())
    ratio = STEP_RATIO if retry else math.inf
    while best.n_triangles > 1.1 * target and info["attempts"] < (8 if retry else 1):
        goal = max(target, int(best.n_triangles / ratio))
        simple, topo = _decimate_closed(best, goal)
        info["attempts"] += 1
        closed = topo["watertight"] and topo["pieces"] == 1
        # the repair keeps the largest piece: a part that came off (a thin blade) must not vanish
        simple_area = float(simple.face_areas().sum())
        lost = best_area - simple_area
        whole = lost <= 0.02 * best_area
        ok = closed and whole and simple.n_triangles < best.n_triangles
        info["steps"].append([int(goal), int(simple.n_triangles), bool(ok)])
        if ok:
            best, best_area = simple, simple_area  # closer: go on from here (decimation may stop short of its goal)
            continue
        why = (f"{_why_not_closed(topo)} that the repair could not mend" if not closed else
               f"pieces of {lost:.2f} m² split off" if not whole else f"no fewer triangles ({simple.n_triangles:,})")
        step = best.n_triangles / max(goal, 1)
        if simple.n_triangles >= best.n_triangles or step < 1.2:
            break
        ratio = math.sqrt(step)  # a smaller step from the last closed mesh
    if best is not mesh and signed_volume(best) < 0:
        best.faces = best.faces[:, ::-1].copy()
    info["triangles"] = int(best.n_triangles)
    info["reached"] = bool(best.n_triangles <= 1.1 * target)
    if not info["reached"]:
        info["reason"] = (f"the final mesh keeps {best.n_triangles:,} triangles, not the budget of {target:,}: "
                          f"quadric decimation further than that left {why or 'a mesh no smaller'}")
    return best, info


def simplify_closed(mesh: TriangleMesh, target_triangles: int) -> TriangleMesh:
    """Quadric decimation to about ``target_triangles`` in one step, kept only if
    the result is one watertight, manifold piece, otherwise the mesh is returned as
    it was (``simplify_to_budget`` without retries). Flat plating loses triangles,
    thin blades and edges keep theirs (the quadric error follows the shape)."""
    return simplify_to_budget(mesh, target_triangles, retry=False)[0]


def face_origin(mesh: TriangleMesh, samples: np.ndarray, kinds: np.ndarray, far_m: float,
                points: np.ndarray | None = None, reach_m: float | None = None) -> np.ndarray:
    """ORIGIN_* of each face: the kind of the final Poisson's sample nearest its
    centroid (component samples are the data; caps and welds were added), a face
    farther than ``far_m`` from every sample is closing surface Poisson made up
    (ORIGIN_CAP), a data face farther than ``reach_m`` from every measured point
    (``points``) spans a gap in the data (ORIGIN_GAP), and the repair's fans
    (``face_attributes['filled']``) are holes."""
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    d, nearest = kdtree(samples).query(centroids, workers=-1)
    origin = np.asarray(kinds, np.int8)[nearest].copy()
    origin[d > far_m] = ORIGIN_CAP
    if points is not None and reach_m is not None and len(points):
        data = np.flatnonzero(origin == ORIGIN_DATA)
        d_pts, _ = kdtree(points).query(centroids[data], distance_upper_bound=reach_m, workers=-1)
        origin[data[~np.isfinite(d_pts)]] = ORIGIN_GAP
    filled = mesh.face_attributes.get("filled")
    if filled is not None and len(filled) == mesh.n_triangles:
        origin[np.asarray(filled, bool)] = ORIGIN_HOLE
    return origin


def _transfer_origin(mesh: TriangleMesh, before: TriangleMesh, origin: np.ndarray) -> np.ndarray:
    """Origins of a simplified or subdivided mesh: that of the nearest face of the
    mesh it came from; its own repair's fans are holes."""
    _, nearest = kdtree(before.vertices[before.faces].mean(axis=1)).query(
        mesh.vertices[mesh.faces].mean(axis=1), workers=-1)
    out = np.asarray(origin, np.int8)[nearest].copy()
    filled = mesh.face_attributes.get("filled")
    if filled is not None and len(filled) == mesh.n_triangles:
        out[np.asarray(filled, bool)] = ORIGIN_HOLE
    return out


# The box caps (and the coarse Poisson that finds the openings) are sampled on a grid of this many
# final cells (8 x 7 mm = 5.6 cm on a 7 m stern), but no coarser than 1 % of the data's extent (a small
# part keeps the earlier 2 cells): a flat cap needs no finer samples, and its samples were two thirds
# of the final Poisson's. Measured against 2 cells (the earlier grid), CAD-like open
# stern, truth components: final samples 122k -> 38k, meshing 136 -> 64 s on a busy machine, truth->mesh
# 2.62/7.40 -> 2.33/6.52 cm, mesh->truth 2.15/6.25 -> 2.16/6.36 cm, shaft recovered 80 -> 90 %.
CAP_CELLS = 8


# The final Poisson: samples 0.8 of a component mesh's median edge apart (1.0 before), and at
# least 3 per octree node (1.5 before: the octree then stays coarse between samples, which is
# faster and as accurate). Measured on the CAD-like open stern (truth components, bench_fidelity's
# survey): truth -> mesh 2.07 / 5.67 -> 1.94 / 5.40 cm, mesh -> truth 1.78 / 5.04 -> 1.77 / 4.99
# cm (mean / p95); the bundled sample's `hullplanner mesh` used the same CPU time (14.1 s and
# 14.2 s, two runs each, a loaded machine) and its truth -> mesh mean went 3.71 -> 3.58 cm.
FINAL_SAMPLES_PER_NODE = 3.0


def merge_and_close(component_meshes: dict[str, TriangleMesh], settings: MeshSettings,
                    labelled_points: np.ndarray | None = None, labels: np.ndarray | None = None,
                    names: dict[int, str] | None = None, seed: int = 0,
                    timings: dict | None = None, progress: Callable[[float, str], None] | None = None,
                    cancel: Callable[[], bool] | None = None, sample_edges: float = 0.8,
                    join_m: float = 0.3, join_min_area_m2: float = 0.05) -> TriangleMesh:
    """One watertight, edge- and vertex-manifold piece over the union of the components.

    Oriented points are sampled over each component mesh (spacing: ``sample_edges``
    times its median edge, but no finer than the final Poisson cell); the openings
    of the survey (deck, forward cut) are capped by ``box_caps`` on the data's
    bounding box (``labelled_points``, or the meshes' vertices); the final Poisson
    then runs untrimmed at a depth whose cells are at most ``final_cell_m``; parts
    apart in the samples are welded to their nearest piece first (``join_m``), any
    the Poisson still leaves detached are welded and the Poisson re-run; the largest
    piece is kept, simplified to its budget in checked steps (``simplify_to_budget``)
    or repaired if needed (``repair_manifold``).
    ``timings`` gets seconds per stage, the welds made, the final Poisson's runs and
    the area of outward pieces still dropped. With ``labelled_points`` and ``labels`` the vertices get
    ``vertex_attributes['component']`` from the nearest labelled point and
    ``component_names`` = ``names``.
    """

    def step(fraction: float, message: str) -> None:
        if cancel is not None and cancel():
            raise Cancelled("meshing cancelled")
        if progress is not None:
            progress(fraction, message)

    clock = time.perf_counter()
    timings = {} if timings is None else timings
    meshes = {k: m for k, m in component_meshes.items() if m.n_triangles}
    if not meshes:
        raise InputError("there is no component mesh to merge")
    all_v = np.vstack([m.vertices for m in meshes.values()])
    box = data_box(np.asarray(labelled_points, np.float64) if labelled_points is not None and len(labelled_points)
                   else all_v)
    depth = final_depth_for(np.vstack(box), settings)
    cell = poisson_cell(np.vstack(box), depth)
    pts, nrm, weight = [], [], []
    for i, m in enumerate(meshes.values()):
        v = m.vertices[m.faces]
        edge = float(np.median(np.linalg.norm(v[:, [1, 2, 0]] - v, axis=2)))
        p, n = sample_oriented(m, max(cell, sample_edges * edge), seed=seed + i)
        pts.append(p)
        nrm.append(n)
        weight.append(np.full(len(p), float(m.face_areas().sum()) / max(len(p), 1)))
    pts, nrm, weight = np.vstack(pts), np.vstack(nrm), np.concatenate(weight)
    step(0.05, "closing the survey's openings")
    behind = settings.cap_behind_m if settings.closing == "data" else 0.0
    cap_cell = max(2 * cell, min(CAP_CELLS * cell, 0.01 * float(np.max(box[1] - box[0]))))
    cap_p, cap_n, inside, _ = box_caps(pts, nrm, box, cell_m=cap_cell, seed=seed, behind_m=behind)
    n_data = int(inside.sum())
    pts, nrm = np.vstack([pts[inside], cap_p]), np.vstack([nrm[inside], cap_n])
    kinds = np.r_[np.full(n_data, ORIGIN_DATA, np.int8), np.full(len(cap_p), ORIGIN_CAP, np.int8)]
    timings["close_openings_s"] = time.perf_counter() - clock
    # Parts whose junction with the rest was not seen (a rudder under the counter, a
    # hub on its shaft, bands of a part between survey passes) come out as separate
    # pieces and would be lost. Weld each to its nearest piece with a short capsule
    # (a spanning tree over the pieces, gaps up to join_m): found first from the
    # samples, so that the usual case runs the final Poisson once, then from the
    # Poisson's own pieces (and run again) for any the samples did not show.
    clock = time.perf_counter()
    weight = np.r_[weight[inside], np.full(len(cap_p), cap_cell ** 2)]
    welds = _sample_welds(pts, weight, join_m, join_min_area_m2)
    timings["welds"] = len(welds)
    if welds:
        pts, nrm, kinds = _add_welds(None, pts, nrm, welds, cell, seed, kinds)
    timings["welds_from_samples_s"] = time.perf_counter() - clock
    step(0.25, f"final Poisson reconstruction (depth {depth})")
    clock = time.perf_counter()
    mesh = poisson(pts, nrm, depth, 0.0, "the merged components", FINAL_SAMPLES_PER_NODE)
    timings["final_poisson_runs"] = 1
    for _ in range(2):
        welds = _welds(mesh, join_m, join_min_area_m2, cell)
        if not welds:
            break
        step(0.5, "joining detached parts")
        timings["welds"] += len(welds)
        pts, nrm, kinds = _add_welds(mesh, pts, nrm, welds, cell, seed, kinds)
        mesh = poisson(pts, nrm, depth, 0.0, "the merged components", FINAL_SAMPLES_PER_NODE)
        timings["final_poisson_runs"] += 1
    timings["final_poisson_s"] = time.perf_counter() - clock
    step(0.8, "keeping one closed manifold piece")
    clock = time.perf_counter()
    _, areas, vol = _pieces(mesh)
    lost = (np.arange(len(areas)) != np.argmax(areas)) & (vol > 0)  # inward pieces are bubbles inside
    timings["dropped_area_m2"] = round(float(areas[lost].sum()), 4)
    piece = _largest_piece(_from_o3d(_clean(_to_o3d(mesh))))
    origin = face_origin(piece, pts, kinds, far_m=max(0.05, 4 * cell), points=labelled_points,
                         reach_m=settings.data_reach_m)
    final = None
    if settings.triangles_per_point is not None and labelled_points is not None:
        # decimate first, then repair the small mesh (each attempt is repaired and checked): the
        # repair of the full Poisson mesh (~2 triangles per point) costs seconds for the same result
        step(0.85, "simplifying the final mesh")
        area = float(piece.face_areas().sum())
        target = max(settings.triangles_per_point * len(labelled_points), settings.min_triangles_per_m2 * area, 1000)
        simple, timings["simplification"] = simplify_to_budget(piece, int(target), retry=settings.closing == "data")
        if simple is not piece:
            final, origin = simple, _transfer_origin(simple, piece, origin)
    if final is None:  # no budget, or no simplification stayed closed: repair the full mesh
        final = repair_manifold(piece)
        origin = _transfer_origin(final, piece, origin)
    timings["repair_and_simplify_s"] = time.perf_counter() - clock
    clock = time.perf_counter()
    if settings.subdivide_edge_m is not None:
        before = final
        final = _from_o3d(_subdivide(_to_o3d(final), settings.subdivide_edge_m))
        origin = _transfer_origin(final, before, origin)
    if signed_volume(final) < 0:
        final.faces = final.faces[:, ::-1].copy()
    final.face_attributes = {"origin": origin.astype(np.int8)}
    if labelled_points is not None and labels is not None:
        final.vertex_attributes["component"] = label_vertices(final.vertices, labelled_points, labels)
        final.component_names = dict(names or {})
    timings["subdivide_and_label_s"] = time.perf_counter() - clock
    timings["final_depth"] = depth
    timings["final_samples"] = len(pts)
    return final


def reconstruct(points: np.ndarray, sensor: np.ndarray | None, labels: np.ndarray, names: dict[int, str],
                settings: MeshSettings | None = None,
                progress: Callable[[float, str], None] | None = None,
                cancel: Callable[[], bool] | None = None,
                timings: dict | None = None,
                on_component: Callable[[str, TriangleMesh], None] | None = None,
                ) -> tuple[TriangleMesh, dict[str, TriangleMesh]]:
    """The final closed mesh and the mesh of each component (the one meshing path
    of the GUI, the CLI, the tests and the benchmarks).

    ``labels`` gives each point's component id (-1: ignored); ``names`` maps ids to
    names (settings are looked up by name). ``progress(fraction, message)`` is told
    what runs; ``cancel()`` is asked between steps and a True raises ``Cancelled``.
    ``timings``, when given, is filled with seconds per stage. ``on_component(name,
    mesh)`` gets each component mesh as soon as it is made (the GUI draws it).
    """
    timings = {} if timings is None else timings
    settings = settings or MeshSettings()
    points = np.asarray(points, np.float64).reshape(-1, 3)
    labels = np.asarray(labels).reshape(-1)
    if len(labels) != len(points):
        raise InputError(f"there are {len(labels)} labels for {len(points)} points")
    if sensor is not None:
        sensor = np.asarray(sensor, np.float64).reshape(-1, 3)
        if len(sensor) != len(points):
            raise InputError(f"there are {len(sensor)} sensor positions for {len(points)} points")
    ids = [int(c) for c in np.unique(labels) if c != -1]
    if not ids:
        raise InputError("no point belongs to a component, so there is nothing to mesh")

    def name_of(cid: int) -> str:
        return names.get(cid, f"component {cid}")

    counts = {cid: int((labels == cid).sum()) for cid in ids}
    check_component_sizes(labels, names, settings, floor=settings.min_points, points=points)

    def step(fraction: float, message: str) -> None:
        if cancel is not None and cancel():
            raise Cancelled("meshing cancelled")
        if progress is not None:
            progress(float(fraction), message)

    # components take about half the time, in proportion to their kept points
    work = {cid: counts[cid] * settings.settings_for(name_of(cid)).subsample for cid in ids}
    total = sum(work.values())
    done = 0.0
    component_meshes: dict[str, TriangleMesh] = {}
    clock = time.perf_counter()
    for cid in ids:
        name = name_of(cid)
        step(0.5 * done / total, f"meshing {name}")
        started = time.perf_counter()
        sel = labels == cid
        mesh = mesh_component(points[sel], None if sensor is None else sensor[sel], settings.settings_for(name), name,
                              neighbours=points[(labels != cid) & (labels != -1)])
        mesh.face_attributes["component"] = np.full(mesh.n_triangles, cid, np.int16)
        mesh.component_names = {cid: name}
        component_meshes[name] = mesh
        timings[f"component_{name}_s"] = time.perf_counter() - started
        done += work[cid]
        if on_component is not None:
            on_component(name, mesh)
    timings["components_s"] = time.perf_counter() - clock
    step(0.5, "merging the components into one closed mesh")
    keep = labels != -1
    final = merge_and_close(component_meshes, settings, points[keep], labels[keep],
                            {cid: name_of(cid) for cid in ids}, timings=timings,
                            progress=None if progress is None else (lambda f, m: step(0.5 + 0.5 * f, m)),
                            cancel=cancel)
    if progress is not None:
        progress(1.0, "meshed")
    return final, component_meshes
