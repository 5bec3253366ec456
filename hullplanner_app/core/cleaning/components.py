"""Automatic first partition of a cleaned cloud into parts that mesh on their own.

Poisson reconstruction of the whole stern at once loses the thin parts (rudder,
propeller blades, shaft): their faces are closer than the octree cells, so they
fuse or vanish (method.md, section 2). Connectivity alone cannot separate them
either: the rudder hangs from the hull and the shaft leaves the skeg.

What marks a thin part in a sonar survey is where the sonar looked from. The hull
is seen from outside only and nothing behind its skin was ever looked through; a
thin part is seen from both sides, or at least has water right behind it that
the sonar looked through on its way to something else. So, with no assumption
about the hull's shape or the axis directions:

1. Voxels (a quarter of ``thin_m``) with normals by PCA over twice ``thin_m`` (a
   sparse survey samples a surface in sweeps up to about ``thin_m`` apart, and a
   neighbourhood holding one sweep has no normal); each voxel splits into nodes
   by the side its points were seen from (``sensor``), with normals oriented
   towards the sonar.
2. A node is thin when, within ``thin_m`` and behind it, nodes face the other way
   (the back face was seen), or when the voxels just behind it were crossed by
   sonar rays (free water). Flags are smoothed by a vote of neighbours.
3. The largest connected region of nodes that are not thin is the hull, with the
   regions that are mostly not thin within ``thin_m`` of it (pieces cut off by
   the gaps between sweeps). What is connected once the hull is taken away is a
   candidate part (a propeller hub, not thin itself, joins its blades);
   candidates that are coplanar and close are joined (the sonar sweeps a rudder
   in bands with gaps between them). Parts closer than the link fuse (on a dense
   survey a hub ends closer to the rudder than the link reaches): linked at twice
   the measured spacing of the nodes, a plate that spans several candidates is
   taken out of them (``_split_plates``).
4. Candidates big enough and mostly thin become parts. Fins (a plate or a bar
   held by the hull along its length, at both ends: a skeg, a keel bar) join the hull,
   again once the hull has grown; pieces of one part cut apart by the gaps (a
   propeller's blades) are grouped unless one is a rudder; small leftovers join
   the component of their nearest labelled node; each part is then named by its
   final shape where the shape says enough (``_shape_name``), "part N" otherwise.

Measured on simulated surveys (cleaned by the truth labels, bench_fidelity's
third of the frames, and on Nantucket with ``cleaning.auto_clean``): on the
Nantucket and Curtiss presets and the CAD-like open stern the hull is labelled
hull to the point and the only parts are the propeller and the rudder, named;
so too at the CLI's default density on Nantucket (no navigation drift) and on the
open stern (aligned as `clean` does), in 13 orientations (turned about x, y and z,
in millimetres) and at a third of the frames in the same 13, where a blade seen
from one side only under the counter (14 % of the propeller's points) is hull;
the shaft's truth is mostly its boss, which meshes with the hull and is labelled
hull, and the bare shaft joins the propeller. The operator corrects the result
by hand; this is only a first guess.
"""

from __future__ import annotations

from functools import partial

import numpy as np
from scipy.spatial import cKDTree

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.document.project import DEFAULT_COMPONENTS, UNASSIGNED

DEFAULT_NAMES = {i: name for i, (name, _) in enumerate(DEFAULT_COMPONENTS)}  # the project's default ids
HULL, SHAFT, PROPELLER, RUDDER = (next(i for i, n in DEFAULT_NAMES.items() if n == name)
                                  for name in ("hull", "shaft", "propeller", "rudder"))


def _voxels(points: np.ndarray, voxel_m: float):
    """Voxel index of every point, and voxel centroids and point counts."""
    ijk = np.floor((points - points.min(axis=0)) / voxel_m).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    code = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    _, vox = np.unique(code, return_inverse=True)
    vox = vox.ravel()
    nv = int(vox.max()) + 1
    count = np.bincount(vox, minlength=nv).astype(np.float64)
    centre = np.stack([np.bincount(vox, points[:, a], nv) for a in range(3)], 1) / count[:, None]
    return vox, centre, count


def _local_shape(centre: np.ndarray, count: np.ndarray, radius_m: float, k: int):
    """Per voxel, the count-weighted PCA of the voxels within ``radius_m``: eigenvalues
    (ascending) and the unit normal (least-variance axis, sign arbitrary)."""
    nv = len(centre)
    k = int(min(k, nv))
    dist, nb = cKDTree(centre).query(centre, k=k, distance_upper_bound=radius_m, workers=-1)
    dist, nb = dist.reshape(nv, k), nb.reshape(nv, k)
    ok = np.isfinite(dist)
    nb = np.where(ok, nb, np.arange(nv)[:, None])
    w = np.where(ok, count[nb], 0.0)
    nbc = centre[nb]
    mean = np.einsum("nk,nki->ni", w, nbc) / w.sum(1)[:, None]
    q = nbc - mean[:, None, :]
    cov = np.einsum("nk,nki,nkj->nij", w, q, q) / w.sum(1)[:, None, None]
    vals, vecs = np.linalg.eigh(cov)
    return np.maximum(vals, 0.0), vecs[:, :, 0]


def _side_nodes(points: np.ndarray, sensor: np.ndarray, vox: np.ndarray, normal: np.ndarray, grazing_cos: float):
    """Split each voxel by the side of its surface its points were seen from.

    Returns the node of every point, and per node: voxel, oriented normal (towards
    the sonar), centroid and point count. Points seen at grazing incidence
    (``|cos| < grazing_cos``) cannot tell the side and join their voxel's majority.
    """
    look = sensor - points
    look /= np.maximum(np.linalg.norm(look, axis=1), 1e-9)[:, None]
    c = np.einsum("ij,ij->i", look, normal[vox])
    nv = len(normal)
    front = np.bincount(vox, weights=(c > grazing_cos).astype(float), minlength=nv)
    back = np.bincount(vox, weights=(c < -grazing_cos).astype(float), minlength=nv)
    majority_back = back > front
    side = np.where(c > grazing_cos, 0, np.where(c < -grazing_cos, 1, majority_back[vox].astype(np.int64)))
    keys, node = np.unique(vox * 2 + side, return_inverse=True)
    node = node.ravel()
    nn = len(keys)
    ncount = np.bincount(node, minlength=nn).astype(np.float64)
    ncentre = np.stack([np.bincount(node, points[:, a], nn) for a in range(3)], 1) / ncount[:, None]
    nvox = keys // 2
    nnormal = normal[nvox] * np.where(keys % 2 == 0, 1.0, -1.0)[:, None]
    return node, nvox, nnormal, ncentre, ncount


def _thin_nodes(centre: np.ndarray, normal: np.ndarray, count: np.ndarray, thin_m: float, k: int,
                opposite_cos: float, min_share: float, behind_tol_m: float) -> np.ndarray:
    """Nodes with, within ``thin_m`` and not in front of them, enough points whose
    surface faces the other way: a surface seen from both sides (a thin part)."""
    nn = len(centre)
    k = int(min(k, nn))
    dist, nb = cKDTree(centre).query(centre, k=k, distance_upper_bound=thin_m, workers=-1)
    dist, nb = dist.reshape(nn, k), nb.reshape(nn, k)
    ok = np.isfinite(dist)
    nb = np.where(ok, nb, np.arange(nn)[:, None])
    facing = np.einsum("nkj,nj->nk", normal[nb], normal)
    behind = np.einsum("nkj,nj->nk", centre[nb] - centre[:, None, :], normal)
    w = np.where(ok, count[nb], 0.0)
    opposite = (w * ((facing < -opposite_cos) & (behind < behind_tol_m))).sum(1)
    same = (w * (facing > opposite_cos)).sum(1)
    return opposite >= min_share * (opposite + same)


def _free_space(points: np.ndarray, sensor: np.ndarray, cell_m: float, margin_m: float, reach_m: float,
                max_rays: int, min_rays: int, seed: int = 0):
    """Voxels the sonar looked through: the water.

    Each ray from the sonar to a point crossed water up to just before the point
    (``margin_m`` short of it, for range noise and navigation drift). Only the last
    ``reach_m`` of each ray is marked: free space matters near surfaces. Returns a
    function that tells, for query positions, whether they lie in marked water.
    """
    n = len(points)
    rng = np.random.default_rng(seed)
    sel = rng.choice(n, max_rays, replace=False) if n > max_rays else np.arange(n)
    lo, hi = _robust_bounds(points)
    lo, hi = lo - reach_m - cell_m, hi + cell_m
    dims = np.ceil((hi - lo) / cell_m).astype(np.int64) + 1
    while int(np.prod(dims)) > 40_000_000:  # a survey with far-flung points: coarser water grid
        cell_m *= 1.5
        dims = np.ceil((hi - lo) / cell_m).astype(np.int64) + 1
    size = int(np.prod(dims))
    end = ((points[sel] - lo) / cell_m).astype(np.float32)  # grid units
    ray = end - ((sensor[sel] - lo) / cell_m).astype(np.float32)
    length = np.linalg.norm(ray, axis=1)
    unit = ray / np.maximum(length, 1e-6)[:, None]
    codes = []
    for back in np.arange(margin_m, reach_m, cell_m) / cell_m:  # one sample per cell along the ray
        ok = np.flatnonzero(length > back)
        ijk = np.floor(end[ok] - unit[ok] * np.float32(back)).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < dims), axis=1)
        ijk = ijk[inside]
        codes.append((ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2])
    hits = np.bincount(np.concatenate(codes) if codes else np.zeros(0, np.int64), minlength=size)
    free = hits >= min_rays

    def is_free(query: np.ndarray) -> np.ndarray:
        ijk = np.floor((query - lo) / cell_m).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < dims), axis=1)
        ijk = np.clip(ijk, 0, dims - 1)
        return inside & free[(ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]]

    return is_free


def _smooth_flags(centre: np.ndarray, flag: np.ndarray, k: int) -> np.ndarray:
    """Majority vote of each node's k nearest nodes (removes isolated flags)."""
    k = int(min(k, len(centre)))
    if k < 2:
        return flag
    _, nb = cKDTree(centre).query(centre, k=k, workers=-1)
    return flag[nb.reshape(len(centre), k)].mean(axis=1) > 0.5


def _shape_name(centre: np.ndarray, weight: np.ndarray, touching: np.ndarray) -> int | None:
    """A default component id from a part's shape, or None when the shape says too little.

    The part's extents along its principal axes (standard deviations s1 >= s2 >= s3)
    and where it touches the hull decide, with no assumption about axis directions:
    a propeller is a disc of blades (s2 close to s1) or a thick-set part held at
    its middle (by the shaft, through the hub); a rudder is a plate (s3 much less
    than s2, s2 not much less than s1) hanging from the hull by one end; a shaft a
    rod (s2 and s3 much less than s1) held by one end. A thin part attached along
    its length, at both ends (a skeg, a keel bar), is a fin of the hull; a narrow
    strip gets no name. A thick-set part with touching nodes near its centre is a
    propeller held at its hub, though it also passes the hull on one side.
    """
    if len(centre) < 10 or weight.sum() <= 0:
        return None
    w, q, (s3, s2, s1), vecs = _principal_extents(centre, weight)
    centre_along = spread = 0.0
    both_ends = False
    if touching.any():  # where along its length the part touches the hull
        along = q[touching] @ vecs[:, 2]
        tw = w[touching] / w[touching].sum()
        centre_along = float(tw @ along)
        spread = float(np.sqrt(tw @ (along - centre_along) ** 2))
        # held at both ends of its length (the fifths at either end touch): a fin. A rudder hangs by
        # its top; on the open CAD stern at density 1.0 it also passed a hub node labelled hull at
        # mid-height, which spread its touching nodes as much as a fin's
        ends = np.percentile(q @ vecs[:, 2], [2.0, 98.0])
        fifth = 0.2 * (ends[1] - ends[0])
        both_ends = bool((along <= ends[0] + fifth).any() and (along >= ends[1] - fifth).any())
    held_along = spread > 0.35 * s1 and both_ends
    if held_along and s2 < 0.7 * s1:
        return HULL  # a long plate or a bar held along its length, at both ends: a fin (a skeg, a keel bar)
    if s2 > 0.7 * s1 or (s3 > 0.5 * s2 and s2 > 0.4 * s1):
        return PROPELLER  # a disc of blades, or thick-set (blades round a hub, with a stub of shaft)
    if not touching.any() or held_along:
        return None
    if abs(centre_along) < 0.5 * s1 and s3 > 0.3 * s2:
        return PROPELLER
    # held at its middle (the hub, by the shaft) though it passes the hull on one side too: a
    # thick-set part with touching nodes near its centre (the open CAD stern at density 1.0, turned
    # 20 degrees about y or 20 about x and 45 about z: s2 = 0.70 s1, s3 = 0.45 s2; its rudder 0.28)
    if s3 > 0.4 * s2 and np.min(np.linalg.norm(q[touching], axis=1)) < 0.5 * s2:
        return PROPELLER
    if abs(centre_along) > 0.8 * s1:
        if s2 < 0.3 * s1 and s3 > 0.5 * s2:
            return SHAFT
        if s2 >= 0.3 * s1 and s3 < 0.5 * s2:
            return RUDDER
    return None


def _principal_extents(centre: np.ndarray, weight: np.ndarray):
    """A part's weights (summing to 1), its nodes about their weighted mean, its rms
    extents along its principal axes (smallest first) and those axes (columns)."""
    w = weight / weight.sum()
    q = centre - w @ centre
    vals, vecs = np.linalg.eigh(np.einsum("n,ni,nj->ij", w, q, q))
    return w, q, np.sqrt(np.maximum(vals, 1e-12)), vecs


def _flatness(centre: np.ndarray, weight: np.ndarray) -> float:
    """s3 / s2 of a part's principal extents: 0 for a plate, larger for a thick-set part."""
    s3, s2, _ = _principal_extents(centre, weight)[2]
    return float(s3 / s2)


def _robust_bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box holding the central 99 % of the points along each axis (stray points left out)."""
    step = max(1, len(points) // 100_000)
    lo, hi = np.percentile(points[::step], [0.5, 99.5], axis=0)
    return lo, hi


def robust_size(points: np.ndarray) -> float:
    """Diagonal in metres of the box holding the central 99 % of the points along each
    of their principal axes: the same for the model in any orientation. Along the
    coordinate axes the sparse survey of the open CAD stern measured 9.7 m in the
    app's frame and 11.6 m turned 20 degrees about x and 45 about z (10.3 m both ways
    along its principal axes), and ``thin_m`` followed: turned, the propeller went to
    the hull."""
    step = max(1, len(points) // 100_000)
    sample = np.asarray(points[::step], np.float64)
    centred = sample - sample.mean(axis=0)
    _, axes = np.linalg.eigh(centred.T @ centred)
    lo, hi = _robust_bounds(centred @ axes)
    return float(np.linalg.norm(hi - lo))


def _working_voxels(points: np.ndarray, thin_m: float, min_points: float = 3.0):
    """Voxels of a quarter of ``thin_m``, larger (up to half of it) on a sparse cloud
    so that a typical voxel still holds a few points."""
    voxel_m = thin_m / 4
    voxels = _voxels(points, voxel_m)
    typical = float(np.median(voxels[2]))
    if typical < min_points:
        voxel_m *= min(2.0, np.sqrt(min_points / typical))
        voxels = _voxels(points, voxel_m)
    return voxel_m, voxels


def thin_flags(points: np.ndarray, sensor: np.ndarray, thin_m: float, voxel_m: float | None = None,
               max_rays: int = 200_000, grazing_cos: float = 0.2, opposite_cos: float = 0.5, min_share: float = 0.15,
               voxels=None):
    """Which points belong to a thin part (seen from both sides, or with water right behind).

    Returns the thin flag per point, and the nodes (point -> node index, node
    centroids, oriented normals, point counts, thin flag per node).
    """
    if voxels is not None:
        vox, centre, count = voxels
    elif voxel_m is None:
        voxel_m, (vox, centre, count) = _working_voxels(points, thin_m)
    else:
        vox, centre, count = _voxels(points, voxel_m)
    # normals over twice thin_m: a sparse survey samples a surface in sweeps up to about thin_m apart,
    # and a neighbourhood holding one sweep only has no defined normal (the sweep's line)
    _, normal = _local_shape(centre, count, 2.0 * thin_m, 128)
    node, _, nnormal, ncentre, ncount = _side_nodes(points, sensor, vox, normal, grazing_cos)
    # cue 1: the other face of the part was seen, close behind
    thin = _thin_nodes(ncentre, nnormal, ncount, thin_m, 64, opposite_cos, min_share, 0.15 * thin_m)
    # cue 2: the sonar looked through the water right behind the surface
    is_free = _free_space(points, sensor, 0.3 * thin_m, 0.4 * thin_m, 6.0 * thin_m, max_rays, 2)
    for depth in np.linspace(0.4, 1.0, 4) * thin_m:
        todo = np.flatnonzero(~thin)
        thin[todo] = is_free(ncentre[todo] - depth * nnormal[todo])
    thin = _smooth_flags(ncentre, thin, 9)
    return thin[node], (node, ncentre, nnormal, ncount, thin)


def auto_partition(points: np.ndarray | PointCloud, sensor: np.ndarray | None = None, *, thin_m: float | None = None,
                   voxel_m: float | None = None, link_m: float | None = None, min_part_points: int = 100,
                   min_part_fraction: float = 0.002, max_rays: int = 200_000,
                   name_parts: bool = True) -> tuple[np.ndarray, dict[int, str]]:
    """Component id per point (int16, -1 unassigned) and the names of the ids used.

    ``sensor`` (N, 3) is where the sonar was when each point was measured: it tells
    the faces of a thin part apart and where the water was, and is required (a
    ``PointCloud`` brings its own ``sensor`` attribute).
    ``thin_m`` is the thickness below which a part counts as thin (default 3 % of
    the cloud's size: 0.3 m on a Nantucket-size stern); ``voxel_m`` (default a
    quarter of it) the working resolution; ``link_m`` (default twice the voxel) the
    largest gap inside one component (a plate is also looked for at twice the
    measured spacing of the nodes, where that is less, and split out of the
    components it fused). Run it on a cleaned cloud: rays to ghosts
    behind the hull would show water inside it. Ids follow the project's defaults
    where the method can name a part (0 hull, 1 shaft, 2 propeller, 3 rudder);
    other parts get ids from 4 up, largest first.
    """
    if isinstance(points, PointCloud):
        sensor = points.attributes.get("sensor") if sensor is None else sensor
        points = points.points
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    if sensor is None:
        raise InputError("the cloud has no sonar positions (sensor attribute), so thin parts cannot be found "
                         "automatically; label the components by hand")
    sensor = np.asarray(sensor, dtype=np.float64).reshape(-1, 3)
    if len(sensor) != n:
        raise InputError(f"the sonar positions have {len(sensor)} rows but the cloud has {n} points")
    labels = np.full(n, UNASSIGNED, np.int16)
    if n == 0:
        return labels, {}
    if n < 50:
        labels[:] = HULL
        return labels, {HULL: DEFAULT_NAMES[HULL]}
    thin_m = float(thin_m) if thin_m else max(0.03 * robust_size(pts), 1e-3)
    if voxel_m:
        voxel_m, voxels = float(voxel_m), _voxels(pts, float(voxel_m))
    else:
        voxel_m, voxels = _working_voxels(pts, thin_m)
    link_m = float(link_m) if link_m else 2.0 * voxel_m
    _, (node, centre, normal, count, thin) = thin_flags(pts, sensor, thin_m, voxel_m, max_rays, voxels=voxels)

    # the spacing of the nodes: twice it links a densely sampled surface (the coarser link
    # bridges the gaps between sweeps, and fuses parts that come that close)
    spacing, _ = cKDTree(centre).query(centre, k=2, workers=-1)
    fine_m = 2.0 * float(np.median(spacing[:, 1]))
    node_label = _label_nodes(centre, normal, count, thin, thin_m, link_m,
                              max(min_part_points, min_part_fraction * n), name_parts, fine_m)
    labels[:] = node_label[node].astype(np.int16)
    names = _names_for(np.unique(labels))
    return labels, names


def _names_for(ids) -> dict[int, str]:
    return {int(c): DEFAULT_NAMES.get(int(c), f"part {int(c) - 3}") for c in ids if c >= 0}


def _plane(centre: np.ndarray, weight: np.ndarray):
    """Weighted mean, unit normal (least-variance axis) and spread along it."""
    w = weight / weight.sum()
    mean = w @ centre
    q = centre - mean
    vals, vecs = np.linalg.eigh(np.einsum("n,ni,nj->ij", w, q, q))
    return mean, vecs[:, 0], float(np.sqrt(max(vals[0], 0.0)))


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    cum = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cum, 0.5 * cum[-1])])


def _root(parent, i: int) -> int:
    """The root of ``i`` in a union-find forest ``parent`` (a list or dict: item -> parent),
    halving the path on the way."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def _merge_coplanar(centre: np.ndarray, normal: np.ndarray, count: np.ndarray, lab: np.ndarray,
                    candidates: np.ndarray, bridge_m: float, min_alignment: float = 0.5) -> np.ndarray:
    """Join clusters of thin nodes less than ``bridge_m`` apart that lie in one plane.

    The sonar sweeps a plate such as a rudder in bands, with unsampled gaps between
    them; the bands are one part when each lies in the plane of the other and its
    surface normals mostly agree with that plane's (a propeller blade standing in
    the rudder's plane faces another way). A cluster is tested against the plane
    of the larger group it would join, so a propeller next to a rudder stays apart.
    """
    lab = lab.copy()
    idx = np.flatnonzero(np.isin(lab, candidates))
    if len(idx) < 2:
        return lab
    pairs = cKDTree(centre[idx]).query_pairs(bridge_m, output_type="ndarray")
    la, lb = lab[idx[pairs[:, 0]]], lab[idx[pairs[:, 1]]]
    cross = la != lb
    links = np.unique(np.sort(np.column_stack([la[cross], lb[cross]]), axis=1), axis=0)
    if len(links) == 0:
        return lab
    order = np.argsort(lab[idx], kind="stable")
    sorted_lab = lab[idx][order]
    bounds = np.searchsorted(sorted_lab, np.unique(links), side="left"), np.searchsorted(
        sorted_lab, np.unique(links), side="right")
    members = {int(c): idx[order[a:b]] for c, a, b in zip(np.unique(links), *bounds)}
    weight = {c: float(count[m].sum()) for c, m in members.items()}
    # the biggest clusters first: their planes are the best defined
    links = links[np.argsort(-np.maximum([weight[int(a)] for a in links[:, 0]],
                                         [weight[int(b)] for b in links[:, 1]]))]
    group = {c: c for c in members}
    find = partial(_root, group)

    changed = True
    while changed:  # a group's plane gets better defined as bands join it: test again
        changed = False
        for a, b in links:
            ga, gb = find(int(a)), find(int(b))
            if ga == gb:
                continue
            big, small = (ga, gb) if weight[ga] >= weight[gb] else (gb, ga)
            mb, ms = members[big], members[small]
            mean, plane_normal, spread = _plane(centre[mb], count[mb])
            off = (centre[ms] - mean) @ plane_normal
            typical = _weighted_median(np.abs(off), count[ms])  # robust: a band may carry some hull
            alignment = float(np.average(np.abs(normal[ms] @ plane_normal), weights=count[ms]))
            if typical <= max(1.5 * spread, 0.15 * bridge_m) and alignment >= min_alignment:
                members[big] = np.concatenate([mb, ms])
                weight[big] += weight.pop(small)
                del members[small]
                group[small] = big
                lab[ms] = big
                changed = True
    return lab


def _linked(centre: np.ndarray, link_m: float) -> np.ndarray:
    """Connected groups of nodes closer than ``link_m`` (group id per node). Measured by
    distance, not on a grid (cleaning.voxel_clusters, used before, links from half to 1.7 times its
    distance by where the grid falls): on the open CAD stern turned x forward, the
    grid joined the skeg to the propeller through the boss."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(centre)
    if n == 0:
        return np.zeros(0, np.int64)
    pairs = cKDTree(centre).query_pairs(link_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def _split_plates(centre: np.ndarray, normal: np.ndarray, count: np.ndarray, thin: np.ndarray, lab: np.ndarray,
                  fine_m: float, bridge_m: float, min_points: float) -> np.ndarray:
    """Take a plate out of the clusters it was linked into.

    Where two parts come closer than the link distance they fuse: on the open CAD
    stern surveyed at the CLI's default density the propeller's hub ends 11 cm from
    the rudder's leading edge, the link was 15 cm, and half the rudder went into one
    cluster with the propeller (the other half, cut off by a gap between sweeps,
    apart). Linked at ``fine_m`` (twice the measured spacing of the nodes) the parts
    come apart, and the coplanar bands of a plate join again (``_merge_coplanar``):
    a plate so found that spans several clusters, with at least ``min_points`` in
    two of them, becomes a cluster of its own. ``lab`` is the cluster per node;
    returns it with such plates split off."""
    fine = _linked(centre, fine_m)
    pts_per = np.bincount(fine, weights=count)
    thin_per = np.bincount(fine, weights=count * thin)
    plates = np.flatnonzero((thin_per >= 0.3 * pts_per) & (pts_per >= min_points))
    if len(plates) < 2:
        return lab
    fine = _merge_coplanar(centre, normal, count, fine, plates, bridge_m)
    lab = lab.copy()
    next_id = int(lab.max()) + 1
    for g in np.unique(fine[np.isin(fine, plates)]):
        members = np.flatnonzero(fine == g)
        w = count[members]
        if np.average(thin[members], weights=w) < 0.5:
            continue
        spans = np.bincount(np.unique(lab[members], return_inverse=True)[1].ravel(), weights=w)
        if (spans >= min_points).sum() >= 2:
            lab[members] = next_id
            next_id += 1
    return lab


def _hull_pieces(centre: np.ndarray, lab: np.ndarray, mostly_thick: np.ndarray, hull: np.ndarray,
                 reach_m: float) -> np.ndarray:
    """Which clusters are pieces of the hull: mostly not thin, and within ``reach_m`` of
    the hull or of another such piece (the gap between two sweeps of the sonar). A
    propeller's hub, not thin either, sits out on its shaft, away from the hull.

    ``lab`` is the cluster of each node, ``mostly_thick`` a flag per cluster; returns
    a flag per cluster."""
    piece = np.zeros(len(mostly_thick), bool)
    if not len(hull) or not mostly_thick.any():
        return piece
    todo = np.flatnonzero(mostly_thick[lab])
    grown = hull
    while len(todo):
        d, _ = cKDTree(grown).query(centre[todo], k=1, distance_upper_bound=reach_m, workers=-1)
        new = np.unique(lab[todo[np.isfinite(d)]])
        if not len(new):
            break
        piece[new] = True
        joined = np.isin(lab[todo], new)
        grown = centre[todo[joined]]
        todo = todo[~joined]
    return piece


def _absorb_fins(centre: np.ndarray, count: np.ndarray, parts: list, node_label: np.ndarray, touch_m: float) -> list:
    """Give the hull (in ``node_label``) the parts that are fins by their shape, and
    again those that then touch the hull along their length (the bar along a
    keel's bottom edge hangs from the keel's fin, not from the hull's skin).
    A part touches the hull where it comes within ``touch_m`` of it (thin_m: the
    sweeps of a sparse survey lie up to about that far apart, so a fin's root may be
    that far from the nearest hull node). Returns the other parts, with their
    touching flags measured anew."""
    while parts:
        hull = node_label == HULL
        tree = cKDTree(centre[hull]) if hull.any() else None
        kept, absorbed = [], False
        for weight, members, _ in parts:
            touching = np.zeros(len(members), bool)
            if tree is not None:
                d, _ = tree.query(centre[members], k=1, distance_upper_bound=touch_m, workers=-1)
                touching = np.isfinite(d)
            if _shape_name(centre[members], count[members], touching) == HULL:
                node_label[members] = HULL
                absorbed = True
            else:
                kept.append((weight, members, touching))
        parts = kept
        if not absorbed:
            break
    return parts


def _group_pieces(centre: np.ndarray, count: np.ndarray, parts: list, bridge_m: float, name_parts: bool) -> list:
    """Join the pieces of one part that the survey's gaps cut apart: a propeller's
    blades, swept in separate bands, come out as separate clusters.

    Two parts less than ``bridge_m`` apart are one when neither is a rudder or a fin
    by its shape (a rudder hangs just behind the propeller and stays apart) and,
    without names, always. Each part is (points, node indices, touching flags)."""
    if len(parts) < 2:
        return parts
    kind = [_shape_name(centre[m], count[m], t) if name_parts else None for _, m, t in parts]
    trees = [cKDTree(centre[m]) for _, m, _ in parts]
    group = list(range(len(parts)))
    find = partial(_root, group)

    members = {i: [i] for i in range(len(parts))}
    for i in range(len(parts)):
        for j in range(i + 1, len(parts)):
            if RUDDER in (kind[i], kind[j]) or HULL in (kind[i], kind[j]):
                continue
            gi, gj = find(i), find(j)
            if gi == gj or not trees[i].sparse_distance_matrix(trees[j], bridge_m).nnz:
                continue
            if name_parts:  # not when the union would be a fin along the hull (a propeller by a skeg)
                union = members[gi] + members[gj]
                nodes = np.concatenate([parts[k][1] for k in union])
                touching = np.concatenate([parts[k][2] for k in union])
                if _shape_name(centre[nodes], count[nodes], touching) == HULL:
                    continue
            group[gj] = gi
            members[gi] += members.pop(gj)
    out: dict[int, list] = {}
    for i, item in enumerate(parts):
        out.setdefault(find(i), []).append(item)
    return [(sum(p[0] for p in items), np.concatenate([p[1] for p in items]), np.concatenate([p[2] for p in items]))
            for items in out.values()]


def _label_nodes(centre, normal, count, thin, thin_m, link_m, min_points, name_parts,
                 fine_m: float = np.inf) -> np.ndarray:
    m = len(centre)
    node_label = np.full(m, UNASSIGNED, np.int64)
    # the hull: the largest connected region of nodes that are not thin
    thick = np.flatnonzero(~thin)
    if len(thick):
        lab = _linked(centre[thick], link_m)
        pts_per = np.bincount(lab, weights=count[thick])
        node_label[thick[lab == int(np.argmax(pts_per))]] = HULL
    hull = node_label == HULL
    # parts: what is connected once the hull is taken away, thin or not (a hub joins its blades)
    rest = np.flatnonzero(~hull)
    parts: list[tuple[float, np.ndarray, np.ndarray]] = []
    if len(rest):
        lab = _linked(centre[rest], link_m)
        pts_per = np.bincount(lab, weights=count[rest])
        thin_per = np.bincount(lab, weights=count[rest] * thin[rest])
        plates = np.flatnonzero((thin_per >= 0.3 * pts_per) & (pts_per >= 0.25 * min_points))
        lab = _merge_coplanar(centre[rest], normal[rest], count[rest], lab, plates, 1.5 * thin_m)
        if fine_m < link_m:
            lab = _split_plates(centre[rest], normal[rest], count[rest], thin[rest], lab, fine_m, 1.5 * thin_m,
                                0.25 * min_points)
        pts_per = np.bincount(lab, weights=count[rest])
        thin_per = np.bincount(lab, weights=count[rest] * thin[rest])
        # mostly not thin: a piece of hull cut off by a thin strip or by the gaps between the sonar's
        # sweeps (a sparse survey samples the hull in lines farther apart than link_m). The hull's
        # pieces on the open CAD stern are 0 to 1 % thin; a blade's tip seen from one side only is
        # 23 to 34 % thin by how the grid falls (the model turned or tilted), and at 30 % it went
        # to the hull in some orientations
        thick_cluster = thin_per < 0.15 * pts_per
        cut_off = _hull_pieces(centre[rest], lab, thick_cluster, centre[hull], thin_m)
        node_label[rest[cut_off[lab]]] = HULL
        hull = node_label == HULL
        near_hull = np.zeros(len(rest), bool)
        if hull.any():
            d, _ = cKDTree(centre[hull]).query(centre[rest], k=1, distance_upper_bound=link_m, workers=-1)
            near_hull = np.isfinite(d) & ~cut_off[lab]
        touch_per = np.bincount(lab, weights=count[rest] * near_hull)
        for c in np.flatnonzero(pts_per >= min_points):
            if thick_cluster[c]:
                continue  # a piece of hull (or a hub far from its blades: it joins its nearest part below)
            if touch_per[c] > 0.5 * pts_per[c]:
                continue  # a fin along the hull (a keel bar): meshes with the hull
            parts.append((float(pts_per[c]), rest[lab == c], near_hull[lab == c]))
    if name_parts:
        parts = _absorb_fins(centre, count, parts, node_label, thin_m)
    parts = _group_pieces(centre, count, parts, 1.5 * thin_m, name_parts)
    parts.sort(key=lambda item: -item[0])
    part_ids, own_touch = [], []
    for k, (_, members, touching) in enumerate(parts):
        if name_parts and _shape_name(centre[members], count[members], touching) == HULL:
            node_label[members] = HULL  # a fin along the hull
        else:
            node_label[members] = 1000 + k  # provisional, named below
            part_ids.append(1000 + k)
            own_touch.append(members[touching])
    # leftovers join the component of their nearest labelled node (a hub joins its blades)
    done = node_label >= 0
    if done.any() and not done.all():
        _, nearest = cKDTree(centre[done]).query(centre[~done], k=1, workers=-1)
        node_label[~done] = node_label[done][nearest]
    elif not done.any():
        node_label[:] = HULL
    # names from the parts' final shapes (a hub joins its blades), and where their own thin nodes
    # touch the hull (leftovers near the hull, at a rudder's top, would make it look attached along
    # its length: the sample survey's rudder came out "part 1" so)
    claims = []
    for pid, touched in zip(part_ids, own_touch):
        members = np.flatnonzero(node_label == pid)
        touching = np.isin(members, touched)
        cid = _shape_name(centre[members], count[members], touching) if name_parts else None
        claims.append([members, cid, _flatness(centre[members], count[members])])
    # a stern has one rudder: of the parts that look like one the flattest is it, and another, thicker,
    # is the propeller when no part looks like that (the open CAD stern at density 1.0 turned 20 degrees
    # about y: its propeller, held by its top blade's tip near the counter, looked like a rudder, s3 =
    # 0.44 s2 against the rudder's 0.30, and being larger took the name)
    rudders = sorted((c for c in claims if c[1] == RUDDER), key=lambda c: c[2])
    for c in rudders[1:]:
        c[1] = PROPELLER if all(d[1] != PROPELLER for d in claims) and c[2] > 0.3 else None
    next_id = 4
    taken: set[int] = set()
    final = node_label.copy()
    for members, cid, _ in claims:
        if cid is None or cid == HULL or cid in taken:
            cid = next_id
            next_id += 1
        taken.add(cid)
        final[members] = cid
    return final


def partition_agreement(truth: np.ndarray, labels: np.ndarray) -> dict:
    """How well a partition matches the true parts (simulated clouds).

    For each true part: the share of its points whose assigned component is
    dominated by that true part (more of the component's points belong to it than
    to any other). Returns {truth id: share} plus ``overall`` (share of all points
    in components dominated by their own true part).
    """
    truth = np.asarray(truth).astype(np.int64)
    labels = np.asarray(labels).astype(np.int64)
    out: dict = {}
    if len(truth) == 0:
        return {"overall": None}
    comps, comp_of = np.unique(labels, return_inverse=True)
    ids, truth_of = np.unique(truth, return_inverse=True)
    table = np.zeros((len(comps), len(ids)), np.int64)
    np.add.at(table, (comp_of.ravel(), truth_of.ravel()), 1)
    good = table.argmax(axis=1)[comp_of.ravel()] == truth_of.ravel()
    for j, t in enumerate(ids):
        out[int(t)] = float(good[truth_of.ravel() == j].mean())
    out["overall"] = float(good.mean())
    return out
