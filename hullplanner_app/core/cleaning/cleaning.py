"""Cleaning a sonar cloud: masks that say which points to keep.

Every function here computes a boolean mask over the points it is given and never
changes a cloud; the GUI and the CLI record each mask as one edit of the project's
``keep`` layer, so every step can be undone and nothing is ever deleted.

The automatic chain (``auto_clean``) runs, each step on the points still kept:

1. intensity threshold;
2. second-return filter: along each beam of each frame, the first strong echo is
   the surface; what lies well before it (speckle) or well behind it (multipath
   ghosts, speckle) is dropped;
3. radius filter: points with too few neighbours (isolated speckle, small stray
   clusters in the water column);
4. statistical filter: points whose mean distance to their neighbours is unusually
   large;
5. cluster filter: the surveyed ship is the largest connected object; objects
   separated from it by more than a gap (the seafloor, fish, bubbles) are dropped.

Measured with the defaults on full-density simulated surveys (seeds not used by
the tests): Nantucket (280 k points) noise precision 0.99, recall 0.92, 0.3 % of
the surface lost (propeller 1.5 %, rudder 0.6 %); Curtiss (1.3 M points)
precision 0.98, recall 0.90, 0.5 % lost (propeller 3.5 %, rudder 1.4 %). What
is left is speckle inside the surface's own echo (as close to the true hull as
the surface points are), which no geometric filter can tell from the surface;
of the noise farther than 0.2 m from the hull, more than 99 % is removed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud, describe_point
from hullplanner_app.core.survey.survey import SPECKLE


# -- helpers -------------------------------------------------------------------
def _keep_or_all(keep: np.ndarray | None, n: int) -> np.ndarray:
    if keep is None:
        return np.ones(n, bool)
    keep = np.asarray(keep, dtype=bool)
    if keep.shape != (n,):
        raise InputError(f"the keep mask has {keep.size} entries but the cloud has {n} points")
    return keep


def _points(points) -> np.ndarray:
    if isinstance(points, PointCloud):
        return points.points
    return np.asarray(points, dtype=np.float64).reshape(-1, 3)


# -- single filters ------------------------------------------------------------
def threshold_mask(intensity: np.ndarray, min_intensity: float) -> np.ndarray:
    """Keep points whose echo intensity is at least ``min_intensity``."""
    return np.asarray(intensity) >= min_intensity


def beam_ranges(cloud: PointCloud) -> np.ndarray:
    """Range in metres from the sonar head to every point (needs the ``sensor`` attribute)."""
    if "sensor" not in cloud.attributes:
        raise InputError("the cloud has no sonar positions (sensor attribute), so ranges cannot be measured")
    return np.linalg.norm(cloud.points - cloud.attributes["sensor"].astype(np.float64), axis=1)


def second_return_mask(cloud: PointCloud, keep: np.ndarray | None = None, strong_intensity: float = 35,
                       before_m: float = 0.3, after_m: float = 0.3, echo_support_m: float | None = 0.08) -> np.ndarray:
    """Keep, along each beam of each frame, only the points near the first strong echo.

    The first strong echo of a beam (the nearest kept point with intensity at least
    ``strong_intensity``, range = distance to the ``sensor`` position) is taken as the
    surface; kept points of that beam closer than ``before_m`` in front of it or
    farther than ``after_m`` behind it are dropped (speckle in the water, multipath
    ghosts beyond the surface). Beams without a strong echo keep their points. Only
    points already kept take part; the result is a keep mask over all points.

    A real echo spans several range bins while a speckle spike fills one, so with
    ``echo_support_m`` set a strong point counts only when another kept point of
    the same beam lies within that range of it; without this check a lone bright
    speckle in front of the hull would be taken for the surface and the hull behind
    it cut away (on simulated surveys: 30 % of beams, 3 % of the surface). ``None``
    or 0 turns the check off.
    """
    if "frame" not in cloud.attributes or "beam" not in cloud.attributes:
        raise InputError("the cloud has no frame and beam indices, so the second-return filter cannot run")
    if "sensor" not in cloud.attributes:
        raise InputError("the cloud has no sonar positions (sensor attribute), so the second-return filter cannot run")
    if "intensity" not in cloud.attributes:
        raise InputError("the cloud has no intensity attribute, so the second-return filter cannot run")
    n = len(cloud)
    keep = _keep_or_all(keep, n)
    out = keep.copy()
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        return out
    frame = cloud.attributes["frame"][idx].astype(np.int64)
    beam = cloud.attributes["beam"][idx].astype(np.int64)
    beam -= beam.min()
    key = frame * (int(beam.max()) + 1) + beam
    r = np.linalg.norm(cloud.points[idx] - cloud.attributes["sensor"][idx].astype(np.float64), axis=1)
    order = np.lexsort((r, key))
    ks, rs = key[order], r[order]
    new_group = np.empty(len(ks), bool)
    new_group[0] = True
    np.not_equal(ks[1:], ks[:-1], out=new_group[1:])
    starts = np.flatnonzero(new_group)
    group = np.cumsum(new_group) - 1
    strong = cloud.attributes["intensity"][idx][order] >= strong_intensity
    if echo_support_m:
        same = ~new_group[1:]
        close = same & (np.diff(rs) <= echo_support_m)
        supported = np.zeros(len(rs), bool)
        supported[:-1] |= close
        supported[1:] |= close
        strong &= supported
    first = np.minimum.reduceat(np.where(strong, rs, np.inf), starts)[group]
    ok = ~np.isfinite(first) | ((rs >= first - before_m) & (rs <= first + after_m))
    out[idx[order]] = ok
    return out


def _neighbour_distances(points: np.ndarray, k: int, upper: float = np.inf) -> np.ndarray:
    """Distances (N, k) to the k nearest other points (inf where fewer exist within ``upper``)."""
    tree = cKDTree(points)
    d, _ = tree.query(points, k=k + 1, distance_upper_bound=upper, workers=-1)
    d = np.asarray(d).reshape(len(points), k + 1)
    return d[:, 1:]


def statistical_outlier_mask(points, k: int = 16, std_ratio: float = 2.0) -> np.ndarray:
    """Keep points whose mean distance to their ``k`` nearest neighbours is at most the
    global mean of that distance plus ``std_ratio`` standard deviations (PCL's and
    open3d's statistical outlier removal)."""
    pts = _points(points)
    n = len(pts)
    if k < 1:
        raise InputError(f"the statistical filter needs at least one neighbour (k = {k})")
    if n <= k:
        return np.ones(n, bool)
    mean_d = _neighbour_distances(pts, k).mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def radius_outlier_mask(points, radius_m: float, min_neighbours: int) -> np.ndarray:
    """Keep points with at least ``min_neighbours`` other points within ``radius_m`` metres."""
    pts = _points(points)
    n = len(pts)
    if min_neighbours <= 0:
        return np.ones(n, bool)
    if radius_m <= 0:
        raise InputError(f"the radius filter needs a positive radius (got {radius_m} m)")
    if n <= min_neighbours:
        return np.zeros(n, bool)
    # the min_neighbours-th neighbour within the radius: bounded work per point
    d = _neighbour_distances(pts, min_neighbours, upper=radius_m * (1 + 1e-9))
    return np.isfinite(d[:, -1])


def largest_cluster_mask(points, gap_m: float, min_fraction: float = 1.0) -> np.ndarray:
    """Keep the largest connected group of points (and any other group with at least
    ``min_fraction`` of its size).

    A survey looks at one ship: what is separated from it by open water (the
    seafloor, fish, bubbles) is not part of it. Links come from a voxel grid of
    ``gap_m / 2`` cells (see ``voxel_clusters``): pieces less than ``gap_m / 2``
    from the ship always stay, pieces more than about 1.7 ``gap_m`` away always go.
    """
    pts = _points(points)
    n = len(pts)
    if n == 0:
        return np.zeros(0, bool)
    labels, sizes = voxel_clusters(pts, gap_m)
    big = sizes.max()
    return (sizes >= min_fraction * big)[labels] | (labels == int(np.argmax(sizes)))


def voxel_clusters(points: np.ndarray, link_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Connected groups of points (cluster id per point, point count per cluster).

    Two points are linked when their voxels (edge ``link_m / 2``) touch, face, edge
    or corner: points closer than ``link_m / 2`` are always linked, points farther
    apart than ``sqrt(3) * link_m`` never. Fast on millions of points.
    """
    pts = np.asarray(points, dtype=np.float64)
    cell = link_m / 2.0
    if cell <= 0:
        raise InputError(f"the cluster link distance must be positive (got {link_m} m)")
    ijk = np.floor((pts - pts.min(axis=0)) / cell).astype(np.int64) + 1  # a free cell on each side
    dims = ijk.max(axis=0) + 2
    point_code = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    sorted_code, inverse = np.unique(point_code, return_inverse=True)
    inverse = inverse.ravel()
    m = len(sorted_code)
    occupied = np.stack(np.unravel_index(sorted_code, tuple(dims)), axis=1)
    rows, cols = [np.arange(m)], [np.arange(m)]
    # half of the 26 neighbour offsets: the graph is undirected
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                if (dx, dy, dz) <= (0, 0, 0):
                    continue
                other = ((occupied[:, 0] + dx) * dims[1] + occupied[:, 1] + dy) * dims[2] + occupied[:, 2] + dz
                pos = np.minimum(np.searchsorted(sorted_code, other), m - 1)
                hit = sorted_code[pos] == other
                rows.append(np.flatnonzero(hit))
                cols.append(pos[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(m, m))
    _, voxel_label = connected_components(graph, directed=False)
    labels = voxel_label[inverse]
    sizes = np.bincount(labels)
    return labels, sizes


def frame_range_mask(cloud: PointCloud, first: int, last: int) -> np.ndarray:
    """Keep the points of frames ``first`` to ``last`` (both included)."""
    if "frame" not in cloud.attributes:
        raise InputError("the cloud has no frame indices, so it cannot be cropped by frame")
    f = cloud.attributes["frame"]
    return (f >= first) & (f <= last)


def box_mask(points, lo, hi) -> np.ndarray:
    """Points inside the axis-aligned box [lo, hi] (metres, bounds included)."""
    pts = _points(points)
    lo, hi = np.asarray(lo, float).reshape(3), np.asarray(hi, float).reshape(3)
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    return np.all((pts >= lo) & (pts <= hi), axis=1)


def check_keeps_points(old_keep: np.ndarray, new_keep: np.ndarray, step: str, points=None, path=None) -> None:
    """Refuse an edit that would remove every point still kept: a crop drawn beside
    the cloud (or a frame range past its end) is a slip, not what the operator meant,
    and an empty cloud cannot be meshed. ``step`` names the edit in the sentence;
    with ``points`` it says where the kept points lie, so the box can be moved."""
    kept = int(np.count_nonzero(old_keep))
    if kept == 0 or np.any(new_keep):
        return
    where = ""
    if points is not None:
        pts = np.asarray(points, np.float64).reshape(-1, 3)[np.asarray(old_keep, bool)]
        where = f" (they lie within {describe_point(pts.min(axis=0))} to {describe_point(pts.max(axis=0))})"
    raise InputError(f"{step} would remove every one of the {kept:,} kept points{where}, so nothing was changed",
                     path)


def project_to_pixels(points, view_projection: np.ndarray, width_px: float, height_px: float):
    """Widget pixel coordinates (N, 2; y down from the top-left) of points and a mask of
    those in view (in front of the camera and inside the view volume)."""
    pts = _points(points)
    m = np.asarray(view_projection, dtype=np.float64).reshape(4, 4)
    clip = pts @ m[:, :3].T + m[:, 3]
    w = clip[:, 3]
    visible = w > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = clip[:, :3] / np.where(visible, w, 1.0)[:, None]
    visible &= np.all(np.abs(ndc) <= 1.0, axis=1)
    px = np.empty((len(pts), 2))
    px[:, 0] = (ndc[:, 0] + 1.0) / 2.0 * width_px
    px[:, 1] = (1.0 - ndc[:, 1]) / 2.0 * height_px
    return px, visible


def points_in_polygon(xy: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: is each 2-D point (N, 2) inside the polygon (K, 2)?"""
    xy = np.asarray(xy, dtype=np.float64)
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    inside = np.zeros(len(xy), bool)
    if len(poly) < 3 or len(xy) == 0:
        return inside
    x, y = xy[:, 0], xy[:, 1]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    for ax, ay, bx, by in zip(x0, y0, x1, y1):  # loop over edges (few), vectorised over points
        if ay == by:
            continue
        crosses = (ay > y) != (by > y)
        x_cross = ax + (y - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (x < x_cross)
    return inside


def polygon_mask(points, view_projection: np.ndarray, width_px: float, height_px: float,
                 polygon_px: np.ndarray) -> np.ndarray:
    """Points whose screen projection falls inside a polygon drawn on the 3-D view.

    ``view_projection`` is the 4x4 world-to-clip matrix (VTK convention, column
    vectors: clip = M @ [x, y, z, 1]); the polygon (K, 2) is in widget pixels with y
    down from the top-left, as mouse events give them. Points behind the camera or
    outside the view volume are never inside (CloudCompare's segmentation tool).
    """
    pts = _points(points)
    px, visible = project_to_pixels(pts, view_projection, width_px, height_px)
    inside = np.zeros(len(pts), bool)
    inside[visible] = points_in_polygon(px[visible], polygon_px)
    return inside


# -- the automatic chain -----------------------------------------------------------
@dataclass(frozen=True)
class CleanSettings:
    """Settings of ``auto_clean``; the defaults were measured on simulated surveys.

    A filter whose switch is off (or whose count is 0) is skipped. The intensity
    threshold stays at the usual extraction threshold: surface echoes and noise
    share the same intensities, so raising it loses surface much faster than noise
    (at 40 already 14 % of the surface and 21 % of rudder and propeller). The
    second-return window (0.3 m) holds the echo's own spread; ghosts lie at least
    30 % of the range behind the surface. ``cluster_gap_m`` keeps parts within
    0.5 m of the ship and drops what lies more than about 1.7 m away.
    """

    min_intensity: int = 35
    second_return: bool = True
    strong_intensity: int = 35
    before_m: float = 0.3
    after_m: float = 0.3
    echo_support_m: float = 0.08
    radius_m: float = 0.1
    min_neighbours: int = 8
    statistical: bool = True
    statistical_k: int = 16
    std_ratio: float = 2.0
    cluster: bool = True
    cluster_gap_m: float = 1.0

    def __post_init__(self) -> None:
        if not 0 <= self.min_intensity <= 255:
            raise InputError(f"the intensity threshold must lie in 0-255 (got {self.min_intensity})")
        for name in ("before_m", "after_m", "echo_support_m"):
            if getattr(self, name) < 0:
                raise InputError(f"the second-return setting {name} cannot be negative")
        if self.min_neighbours < 0 or (self.min_neighbours > 0 and self.radius_m <= 0):
            raise InputError("the radius filter needs a positive radius and a neighbour count of 0 or more")
        if self.statistical and (self.statistical_k < 1 or self.std_ratio <= 0):
            raise InputError("the statistical filter needs k >= 1 and a positive standard-deviation ratio")
        if self.cluster and self.cluster_gap_m <= 0:
            raise InputError("the cluster filter needs a positive gap")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "CleanSettings":
        known = {f.name: f for f in fields(cls)}
        values = {}
        for key, value in (data or {}).items():
            if key not in known:
                continue
            default = getattr(cls, key)
            try:
                values[key] = bool(value) if isinstance(default, bool) else type(default)(value)
            except (TypeError, ValueError):
                raise InputError(f"the cleaning setting {key!r} has an unusable value {value!r}") from None
        return cls(**values)


@dataclass
class CleanStep:
    """One step of the automatic chain: ``keep`` is the keep mask over all points after it."""

    name: str
    params: dict
    keep: np.ndarray
    label: str = ""
    removed: int = 0


def _step(name: str, title: str, params: dict, before: np.ndarray, after: np.ndarray) -> CleanStep:
    removed = int(before.sum() - after.sum())
    return CleanStep(name, params, after, f"{title}: removed {removed:,} points", removed)


def on_kept(points: np.ndarray, keep: np.ndarray, mask_fn) -> np.ndarray:
    """The keep layer after a filter of the kept points: ``mask_fn(points[keep])`` says
    which of them stay (not called when none is kept)."""
    idx = np.flatnonzero(keep)
    out = np.zeros(len(keep), bool)
    if len(idx):
        out[idx] = mask_fn(points[idx])
    return out


def auto_clean(cloud: PointCloud, settings: CleanSettings = CleanSettings(),
               keep: np.ndarray | None = None) -> list[CleanStep]:
    """The automatic cleaning chain, one ``CleanStep`` per filter that ran, in order.

    Each step works on the points the previous ones kept (a removed point is no
    longer anyone's neighbour). The second-return filter runs only when the cloud
    carries frame, beam and sensor attributes; the threshold only when it has
    intensities.
    """
    s = settings
    keep = _keep_or_all(keep, len(cloud)).copy()
    steps: list[CleanStep] = []
    pts = cloud.points
    if s.min_intensity > 0 and "intensity" in cloud.attributes:
        new = keep & threshold_mask(cloud.attributes["intensity"], s.min_intensity)
        steps.append(_step("threshold", "Intensity threshold", {"min_intensity": s.min_intensity}, keep, new))
        keep = new
    if s.second_return and all(k in cloud.attributes for k in ("frame", "beam", "sensor", "intensity")):
        params = {"strong_intensity": s.strong_intensity, "before_m": s.before_m, "after_m": s.after_m,
                  "echo_support_m": s.echo_support_m}
        new = second_return_mask(cloud, keep, **params)
        steps.append(_step("second_return", "Second-return filter", params, keep, new))
        keep = new
    if s.min_neighbours > 0:
        params = {"radius_m": s.radius_m, "min_neighbours": s.min_neighbours}
        new = on_kept(pts, keep, lambda p: radius_outlier_mask(p, **params))
        steps.append(_step("radius", "Radius filter", params, keep, new))
        keep = new
    if s.statistical:
        params = {"k": s.statistical_k, "std_ratio": s.std_ratio}
        new = on_kept(pts, keep, lambda p: statistical_outlier_mask(p, **params))
        steps.append(_step("statistical", "Statistical filter", params, keep, new))
        keep = new
    if s.cluster:
        params = {"gap_m": s.cluster_gap_m}
        new = on_kept(pts, keep, lambda p: largest_cluster_mask(p, **params))
        steps.append(_step("cluster", "Cluster filter", params, keep, new))
        keep = new
    return steps


# -- figures -------------------------------------------------------------------
def noise_scores(truth: np.ndarray, keep: np.ndarray) -> dict:
    """How well a keep mask separates noise (truth >= 200) from surface points.

    ``noise_precision``: of the removed points, the share that was noise (None when
    nothing was removed); ``noise_recall``: of the noise points, the share removed
    (1.0 when there was no noise: nothing was missed); ``surface_lost``: share of the
    surface points removed (0.0 when there are none).
    """
    truth = np.asarray(truth)
    keep = np.asarray(keep, dtype=bool)
    noise = truth >= SPECKLE
    removed = ~keep
    n_noise, n_removed = int(noise.sum()), int(removed.sum())
    n_hit = int((noise & removed).sum())
    n_surface = int((~noise).sum())
    lost = int((~noise & removed).sum())
    return {
        "points": int(len(truth)),
        "noise_points": n_noise,
        "removed_points": n_removed,
        "noise_removed": n_hit,
        "surface_removed": lost,
        "noise_precision": (n_hit / n_removed) if n_removed else None,
        "noise_recall": (n_hit / n_noise) if n_noise else 1.0,
        "surface_lost": (lost / n_surface) if n_surface else 0.0,
    }


def intensity_histogram(intensity: np.ndarray, bins: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Counts and bin edges of echo intensity over 0-255, for the threshold slider."""
    counts, edges = np.histogram(np.asarray(intensity, dtype=np.float64), bins=bins, range=(0.0, 256.0))
    return counts, edges
