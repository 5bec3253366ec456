"""Uncertainty on the mesh: a Gaussian Process Implicit Surface (method.md section 3).

Model. The implicit surface f is 0 on the hull, > 0 outside and < 0 inside. Every
cleaned point is an observation f(x_i) = 0 with Gaussian noise of standard deviation
``sn``. Inputs are augmented with the unit surface normal, x' = (x, y, z, nx, ny, nz),
and the squared-exponential kernel k(a, b) = sf^2 exp(-sum_d w_d (a_d - b_d)^2) has one
weight per input dimension: the spatial weight says how fast evidence fades with
distance (sparsity), the normal weight how fast it fades with a change of surface
orientation (variability). Multiplying every input by sqrt(w_d) turns the kernel into
exp(-|a' - b'|^2) in that *weighted augmented space*; neighbours are searched there.

Prior mean. The prior mean is the constant ``m0 = prior_mean`` (default ``sf``, one
prior standard deviation outside the surface), so the GP regresses the residual
0 - m0 at every point and the posterior mean is m0 + k*^T (K + sn^2 I)^-1 (0 - m0).
Far from the data the mean returns to m0 > 0 ("outside"); a constant prior mean does
not change the posterior variance, which is what the planner uses.

Three ways to predict, all returning the posterior mean and the variance of the
latent f (without the noise) at query points:

* ``exact``: the full GP over all training points (one Cholesky of N x N); a
  reference for small inputs.
* ``local``: the published approximation: for each query, a GP over its k nearest
  training points (in the weighted augmented space). Vectorised: batches of
  (k+2) x (k+2) Cholesky factorisations, in chunks of bounded memory.
* ``fast`` (the default): queries that are close in the weighted augmented space are
  grouped (``group_size`` per group, by recursive splits along the widest dimension);
  each group conditions on the *union* U of its members' k-neighbourhoods, with one
  Cholesky factorisation of U and all of the group's queries in it at once. A group
  whose union would cost more than its members' own GPs is halved, down to single
  queries, which are then exactly the per-point local GP. The members' k nearest come
  from one KD-tree search per group: the points nearest to the group's centre, kept
  for a member only where no nearer point can lie outside them (else a wider search,
  then the member's own), so the neighbourhoods are exactly the per-point ones.

Bound of the fast path. Conditioning a Gaussian on more observations never increases
its variance. U contains every member's own k-neighbourhood N(q) and is contained in
the whole training set, so for every query q

    var_exact(q) <= var_fast(q) <= var_local(q),

that is 0 <= var_local(q) - var_fast(q) <= var_local(q) - var_exact(q): the fast
path is never more uncertain than the published per-point local GP and never farther
from the exact GP than it (tests check both inequalities to round-off; the
benchmark reports the measured gap). The same inequality, var_exact <= var_local, is
the bound of the local approximation itself: it only ever over-states uncertainty.
The posterior mean has no such ordering; its measured difference is reported too.

Numerics. One Cholesky factorisation per group, of the block matrix
[[K_UU + sn^2 I, K_Uq, 1], [K_qU, K_qq + eps I, 0], [1^T, 0, c]], gives everything: the
factor's query block L22 satisfies L22 L22^T = posterior covariance + eps I (so the
variance is a sum of squares, never a cancelling subtraction), and its last row gives
k_q^T (K_UU + sn^2 I)^-1 1 for the mean. Groups are padded to one size per chunk with
identity rows, which change nothing.

Training set. On a mesh (UncertaintyModel) the GP does not condition on every point of
a dense survey: the points are merged into about ``points_per_vertex`` (default 1,
the published data sets' density) observations per mesh vertex, one per occupied bin
of a few centimetres (never across the two faces of a thin part), each at its points'
centroid with noise variance sn^2 / (its number of points), which is what averaging
them gives (``merge_observations``). A k = 100 neighbourhood then reaches as far as on
the published data and still holds the survey's evidence; the groups of the fast path
share their factorisations again (on a survey ten times denser than the mesh they do
not pay, and the fast path was the per-point local GP). Measured (bench_gpis.py) on
the presets (Nantucket 215k kept points on 21.5k vertices, Curtiss 1.09 M on 108k):
J_avg +9 % and +0.5 % against the fast path on every point, log-variance correlation
0.95 and 0.94, the median vertex variance 0.33 and 0.47 of it (each observation now
reaches ten times the evidence), at half the CPU time; on a survey patch where the
exact GP over every point is computable, the merged result is nearer to it (median
ratio 1.25) than the fast path on every point (1.40). The bound above holds for the
GP over the observations used (tests check it with and without merging);
``points_per_vertex=0`` conditions on every point.

Work runs in chunks; between chunks a ``cancel()`` callback is polled (True raises
``Cancelled``) and ``progress(fraction)`` is called. numpy's linear algebra and
ufuncs release the GIL, so the GUI runs this in a thread, and chunks (on the fast
path, blocks of 4,096 queries: their searches and factorisations) run on up to
``workers`` threads. Where the time goes on the presets (bench_gpis.py prints it;
measured on Nantucket, one thread): about 50 us of CPU per query of the fast path,
20 us the neighbour searches (the KD-tree's 316 nearest of each group's centre, about
60 us per group, a second search for the quarter of the groups whose members are
spread wider than that, and a per-member search for the rest), 25 us the
factorisations: the kernel's lower triangle (groups of 12 queries on average over a
union of about 155 points: 1,400 entries per query at 5 ns each for the exp in
double precision on contiguous memory on this AVX2 machine, 2 ns for the matmul and
the copy into the factor) and LAPACK's potrf (164 kflop per query at 16 GFLOP/s).
float32 would halve both but its round-off (1e-7 of sf^2 per kernel entry, amplified
by the ill-conditioned K) is larger than the smallest variances (1e-4) and breaks the
bound, so it is not the default. Tried and measured, not kept: group sizes 8 to 48
(16 to 24 within 3 %), more candidates per group search (2.5 to 5 x k: no faster),
one guaranteed ball search per group (radius r_c + 2 max |q - c|: balls of thousands
of points in sparse regions), halving failed groups before searching again (slower),
a numpy exact nearest face for the training normals instead of open3d's: 50-100 x
slower than open3d's BVH on a decimated mesh with large faces (open3d is imported
without its notebook viewer instead, core/base/open3d_import.py), and mixed precision
with refinement (bench_gpis.py's _mixed_rows: the float32 factor of K_UU, x0 = K^-1 k
from it, the residual r0 = k - K x0 in double precision, then var = sf^2 - k^T x0 -
x0^T r0 - |L^-1 r0|^2, whose error is second order): double precision's variances to
3e-7 (median 1e-9), but slower than double here (CPU per query, interleaved runs on
the same blocks: Nantucket 41 us against 31, Curtiss 34 against 28; single 19 and
16), because a group's
refinement costs O(M^2 g) (about 6 M^2 g flops for the solves and the residual, with
g about 12 queries over M about 170 points) against the M^3 / 6 that halving the
factorisation saves, and the residual needs the double-precision kernel (against the
float32 kernel the variances are only within 1e-3), so the exp, the largest cost,
stays in double precision.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass, fields, replace
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from hullplanner_app.core.base.errors import Cancelled, InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.open3d_import import import_open3d
from hullplanner_app.core.document import results
from hullplanner_app.core.survey.survey import MAX_COMPONENTS

METHODS = ("fast", "local", "exact")
EXACT_MAX_POINTS = 12_000  # the exact GP's N x N factor is 1.1 GB here; beyond it use "fast"
_JITTER = 1e-9  # relative to sf^2, on the query block only (duplicate queries make it singular)
_JITTER_SINGLE = 1e-5  # the same in single precision (its round-off on the query block is about 1e-6)
_EXP_BLOCKS = 12  # row blocks of the lower-triangle kernel evaluation (54 % of the entries)
_BLOCK_QUERIES = 4_096  # queries per block of the fast path (one block per worker thread at a time)
_CANDIDATE_FACTOR = 3.0  # candidates per group, in units of k (one search per group)
_NEAR_CHUNK = 100_000  # member-candidate distances per step of _member_distances (0.8 MB)
_CHUNK_DOUBLES = 400_000  # doubles per (groups, n, n) matrix stack in one chunk (3.2 MB: stays in cache)

Cancel = Callable[[], bool]
Progress = Callable[[float], None]


@dataclass(frozen=True)
class GPISettings:
    """GP hyperparameters and the approximation's knobs (published defaults).

    ``sf``: prior standard deviation of f; ``sn``: observation noise standard
    deviation (units of f, which is a signed distance-like value in metres);
    ``w_space`` (1/m^2) and ``w_normal`` (dimensionless): kernel weights of the
    spatial and normal inputs; ``weights``: optional per-dimension weights (6 with
    augmented inputs: x, y, z, nx, ny, nz; 3 without) that replace the two;
    ``k``: neighbours per query of the local GP; ``augmented``: use normals as
    inputs; ``prior_mean``: m0 (None: ``sf``); ``group_size``: queries per
    factorisation of the fast path; ``points_per_vertex``: on a mesh, the points are
    merged into about this many observations per mesh vertex (the published data
    sets had about one; see ``merge_observations``), 0 conditions on every point;
    ``precision``: the arithmetic of the fast and local paths' factorisations,
    ``double`` or ``single`` (float32: the factorisations about twice as fast, the
    whole GP 25-40 %; variances within a few per cent of double precision, median
    3e-4 to 6e-4 and at most 1.6 % and 3.1 % on the Nantucket and Curtiss presets, so
    the bound holds only to that; bench_gpis.py measures both; mixed precision with
    refinement, tried and measured there, keeps double's variances but is slower
    than double on this machine: see the module docstring).
    """

    sf: float = 1.0
    sn: float = 0.1
    w_space: float = 1.0
    w_normal: float = 1.0
    weights: tuple[float, ...] | None = None
    k: int = 100
    augmented: bool = True
    prior_mean: float | None = None
    group_size: int = 16
    points_per_vertex: float = 1.0
    precision: str = "double"

    def __post_init__(self) -> None:
        if self.weights is not None:
            object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))

    def validate(self) -> "GPISettings":
        """Self, or an InputError naming the first bad value."""
        for name in ("sf", "sn"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise InputError(f"the GP setting {name} must be a positive number, not {value}")
        for name in ("w_space", "w_normal"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise InputError(f"the GP setting {name} must be zero or a positive number, not {value}")
        if self.weights is not None:
            need = 6 if self.augmented else 3
            if len(self.weights) != need or not all(np.isfinite(w) and w >= 0 for w in self.weights):
                raise InputError(f"weights must be {need} numbers, zero or positive, one per input dimension")
        if int(self.k) != self.k or self.k < 1:
            raise InputError(f"the GP setting k must be a whole number of neighbours of at least 1, not {self.k}")
        if int(self.group_size) != self.group_size or self.group_size < 1:
            raise InputError(f"the GP setting group_size must be a whole number of at least 1, not {self.group_size}")
        if not np.isfinite(self.points_per_vertex) or self.points_per_vertex < 0:
            raise InputError("the GP setting points_per_vertex must be zero (every point) or a positive number, "
                             f"not {self.points_per_vertex}")
        if self.precision not in ("double", "single"):
            raise InputError(f"the GP setting precision must be double or single, not {self.precision!r}")
        if self.prior_mean is not None and (not np.isfinite(self.prior_mean) or self.prior_mean <= 0):
            raise InputError("the prior mean must be positive (outside the surface)")
        return self

    @property
    def m0(self) -> float:
        return float(self.sf if self.prior_mean is None else self.prior_mean)

    def dimension_weights(self) -> np.ndarray:
        """One kernel weight per input dimension (3 or 6)."""
        if self.weights is not None:
            return np.asarray(self.weights, np.float64)
        spatial = [self.w_space] * 3
        return np.asarray(spatial + [self.w_normal] * 3 if self.augmented else spatial, np.float64)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["weights"] = None if self.weights is None else list(self.weights)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "GPISettings":
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        if values.get("weights") is not None:
            values["weights"] = tuple(values["weights"])
        return cls(**values)


# -- geometry helpers --------------------------------------------------------
def vertex_normals(mesh: TriangleMesh) -> np.ndarray:
    """Area-weighted unit vertex normals (the sum of the adjacent faces' cross products)."""
    v = mesh.vertices[mesh.faces]
    cross = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # length = 2 x area
    acc = np.zeros_like(mesh.vertices)
    for corner in range(3):
        np.add.at(acc, mesh.faces[:, corner], cross)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)


def vertex_areas(mesh: TriangleMesh) -> np.ndarray:
    """Surface area (m^2) that each vertex stands for: one third of its faces' areas."""
    areas = np.zeros(len(mesh.vertices))
    third = mesh.face_areas() / 3.0
    for corner in range(3):
        np.add.at(areas, mesh.faces[:, corner], third)
    return areas


def nearest_face_normals(mesh: TriangleMesh, points: np.ndarray) -> np.ndarray:
    """The unit normal of the mesh face nearest to each point (training normals)."""
    if len(points) == 0:
        return np.zeros((0, 3))
    o3d = import_open3d()  # open3d's geometry only (not its notebook viewer's dash and plotly)
    from hullplanner_app.core.base.mesh_quality import raycasting_scene

    scene = raycasting_scene(mesh)
    hit = scene.compute_closest_points(o3d.core.Tensor(np.asarray(points, np.float32)))
    face = hit["primitive_ids"].numpy().astype(np.int64)
    return mesh.face_normals()[face]


def normalized(variance: np.ndarray, scale: str = "linear") -> np.ndarray:
    """Variance scaled to 0..1 over the given values, for colouring.

    ``linear``: min-max (the published normalized variance). ``log``: min-max of
    log10(variance): on a surveyed hull the variance spans about four decades (1e-4
    on densely measured plating, near sf^2 on unsurveyed caps), so a linear scale
    shows the caps and little else; the log scale shows the structure on the
    measured surface too."""
    variance = np.asarray(variance, np.float64)
    if len(variance) == 0:
        return variance.copy()
    if scale == "log":
        variance = np.log10(np.maximum(variance, 1e-300))
    elif scale != "linear":
        raise InputError(f"the colour scale must be linear or log, not {scale!r}")
    lo, hi = float(variance.min()), float(variance.max())
    if hi - lo <= 1e-15 * max(abs(hi), 1.0):
        return np.zeros_like(variance)
    return (variance - lo) / (hi - lo)


def weighted_inputs(points: np.ndarray, normals: np.ndarray | None, settings: GPISettings) -> np.ndarray:
    """Inputs in the weighted augmented space: each dimension times sqrt(w_d)."""
    x = np.asarray(points, np.float64)
    if settings.augmented:
        if normals is None:
            raise InputError("augmented inputs need a normal per point")
        x = np.hstack([x, np.asarray(normals, np.float64)])
    return x * np.sqrt(settings.dimension_weights())


def merge_observations(points: np.ndarray, count: int, area_m2: float | None = None,
                       sides: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """About ``count`` observations that stand for the points: (centres, counts).

    The points are binned in cubes (and by ``sides``, a small integer per point, so
    that the two faces of a thin blade or rudder never share a bin); each occupied bin
    becomes one observation at the centroid of its points, counting as ``counts``
    measurements: its noise variance is sn^2 / counts, which is what averaging that
    many measurements at one place gives. Bins are a few centimetres across against a
    kernel length of tens of centimetres or more, so the merged observation carries
    nearly all of its points' information, and the local GP's k neighbours then reach
    as far as on the published data sets (about one point per mesh vertex) while
    keeping the full survey's evidence. The cube size is chosen so that about
    ``count`` bins (within 10 %) are occupied, starting from ``area_m2`` (a sample
    on a surface of area A occupies about A / h^2 cubes of side h). Where the survey
    is sparse every point keeps its own bin, so holes stay holes."""
    points = np.asarray(points, np.float64)
    n = len(points)
    count = int(count)
    if count < 1:
        raise InputError("merging the points needs at least one observation")
    if count >= n:
        return points.copy(), np.ones(n)
    side = np.zeros(n, np.int64) if sides is None else np.asarray(sides, np.int64)
    lo = points.min(0)
    span = np.maximum(points.max(0) - lo, 1e-9)
    if area_m2 is None or area_m2 <= 0:
        area_m2 = float(np.prod(np.sort(span)[1:]))  # the two largest extents: a surface
    h = float(np.sqrt(area_m2 / count))
    best = None
    for _ in range(8):
        cells = np.floor((points - lo) / h).astype(np.int64)
        dims = cells.max(0) + 1
        key = ((cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]) * (int(side.max()) + 1) + side
        uniq, inverse = np.unique(key, return_inverse=True)
        occupied = len(uniq)
        if occupied <= 1.1 * count and (best is None or occupied > best[0]):
            best = (occupied, inverse)
        if 0.9 * count <= occupied <= 1.1 * count:
            break
        h *= float(np.sqrt(occupied / count))  # occupied cubes go as 1 / h^2 on a surface
    if best is None:  # always too many bins (many sides at one place): the coarsest grid tried
        best = (occupied, inverse)
    occupied, inverse = best
    inverse = inverse.ravel()
    counts = np.bincount(inverse, minlength=occupied).astype(np.float64)
    centres = np.stack([np.bincount(inverse, points[:, d], occupied) for d in range(3)], 1) / counts[:, None]
    return centres, counts


# -- the three predictors on weighted inputs ----------------------------------
def exact_gp(train: np.ndarray, query: np.ndarray, settings: GPISettings,
             cancel: Cancel | None = None, counts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and latent variance of the full GP (inputs already weighted;
    ``counts``: measurements each training point stands for, noise sn^2 / count)."""
    from scipy.linalg import cho_factor, cho_solve, solve_triangular

    n = len(train)
    if n > EXACT_MAX_POINTS:
        raise InputError(f"the exact GP is for at most {EXACT_MAX_POINTS:,} points, not {n:,}; use the fast method")
    sf2, sn2, m0 = settings.sf ** 2, settings.sn ** 2, settings.m0
    K = _kernel(train, train, sf2)
    K[np.diag_indices(n)] += sn2 if counts is None else sn2 / np.asarray(counts, np.float64)
    factor = cho_factor(K, lower=True, overwrite_a=True)
    alpha = cho_solve(factor, np.full(n, -m0))
    mean = np.empty(len(query))
    var = np.empty(len(query))
    step = max(1, 4_000_000 // max(n, 1))
    for start in range(0, len(query), step):
        _check(cancel)
        ks = _kernel(train, query[start:start + step], sf2)
        mean[start:start + step] = m0 + ks.T @ alpha
        v = solve_triangular(factor[0], ks, lower=True, check_finite=False)
        var[start:start + step] = np.maximum(sf2 - np.einsum("ij,ij->j", v, v), 0.0)
    return mean, var


def local_gp(train: np.ndarray, query: np.ndarray, settings: GPISettings, cancel: Cancel | None = None,
             progress: Progress | None = None, workers: int | None = None,
             tree: cKDTree | None = None, counts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The per-point local GP: one GP over each query's k nearest training points."""
    k = min(int(settings.k), len(train))
    tree = cKDTree(train) if tree is None else tree
    _, nbr = _knn(tree, query, k, workers)
    groups = np.arange(len(query))[:, None]
    return _condition(train, query, [(nbr, groups)], settings, cancel, progress, workers, counts)


def fast_gp(train: np.ndarray, query: np.ndarray, settings: GPISettings, cancel: Cancel | None = None,
            progress: Progress | None = None, workers: int | None = None,
            tree: cKDTree | None = None, counts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Grouped local GP: one factorisation per group of nearby queries, over the union
    of their k-neighbourhoods (see the module docstring for its bound).

    The queries run in blocks of spatially compact groups (bounded memory, a cancel
    check between blocks), one block per worker thread at a time: the neighbour
    search, the grouping and the factorisations of a block all release the GIL for
    most of their time. A block's neighbourhoods come from one search per group
    (``_group_neighbours``)."""
    k = min(int(settings.k), len(train))
    tree = cKDTree(train) if tree is None else tree
    all_groups = query_groups(query, int(settings.group_size))
    mean = np.full(len(query), np.nan)
    var = np.full(len(query), np.nan)
    if not len(all_groups):
        return mean, var
    step = max(1, _BLOCK_QUERIES // all_groups.shape[1])
    blocks = [all_groups[start:start + step] for start in range(0, len(all_groups), step)]
    total = float(len(query))

    def run(block: np.ndarray) -> int:
        members = block[block >= 0]
        parts = _block_parts(tree, train, query, block, k, 1)
        mean[members], var[members] = _condition(train, query[members], parts, settings, cancel, None, 1, counts)
        return len(members)

    _run_pieces(blocks, run, min(_workers(workers), len(blocks)), cancel, progress, total)
    return mean, var


def _run_pieces(pieces: list, run: Callable, nworkers: int, cancel: Cancel | None, progress: Progress | None,
                total: float) -> None:
    """``run(piece)`` (it returns the queries it did) for every piece, on up to
    ``nworkers`` threads with at most that many pieces in flight (bounded memory), a
    cancel check before each piece and ``progress(done / total)`` after each."""
    done = 0

    def report(count: int) -> None:
        nonlocal done
        done += count
        if progress is not None:
            progress(done / total)

    if nworkers <= 1 or len(pieces) <= 1:
        for piece in pieces:
            _check(cancel)
            report(run(piece))
        return
    with ThreadPoolExecutor(max_workers=nworkers) as pool:
        pending: set = set()
        try:
            for piece in pieces:
                _check(cancel)
                pending.add(pool.submit(run, piece))
                if len(pending) >= nworkers:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    report(sum(f.result() for f in finished))
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                report(sum(f.result() for f in finished))
        finally:
            for f in pending:
                f.cancel()


def _block_parts(tree: cKDTree, train: np.ndarray, query: np.ndarray, block: np.ndarray, k: int,
                 workers: int | None) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (sets, groups) to condition on for one block of groups (query indices
    renumbered 0..members-1 in block order): each group over the union of its members'
    k-neighbourhoods, halved while that costs more than its members' own GPs."""
    members = block[block >= 0]
    local = np.full(block.shape, -1, np.int64)
    local[block >= 0] = np.arange(len(members))
    parts = []
    for rows, cand, near in _group_neighbours(tree, train, query, block, k, workers):
        groups = local[rows]
        pos = np.full(len(members), -1, np.int64)  # member -> its row of near
        pos[groups[groups >= 0]] = np.arange(len(near))
        owner = np.repeat(np.arange(len(rows)), (groups >= 0).sum(1))  # near row -> row of cand
        while len(groups):
            at = pos[np.maximum(groups, 0)]
            hit = (near[at] & (groups >= 0)[:, :, None]).any(1)  # (groups, candidates)
            union = _packed(cand[owner[at[:, 0]]], hit)
            count = (groups >= 0).sum(1)
            width = (union >= 0).sum(1) + groups.shape[1] + 1
            # a group pays off while its factorisation and kernel cost no more than its members' own
            ok = (_cost(width) <= count * _cost(k + 2)) | (groups.shape[1] == 1)
            if ok.any():
                parts.append((union[ok], groups[ok]))
            bad = groups[~ok]
            if not len(bad):
                break
            # halve the groups that did not: rows are ordered along their last split
            half = (bad.shape[1] + 1) // 2
            second = np.full((len(bad), half), -1, np.int64)
            second[:, :bad.shape[1] - half] = bad[:, half:]
            groups = np.vstack([bad[:, :half], second])
            groups = groups[(groups >= 0).any(1)]
    return parts


def _group_neighbours(tree: cKDTree, train: np.ndarray, query: np.ndarray, block: np.ndarray, k: int,
                      workers: int | None) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Every member's k nearest training points, mostly from one search per group.

    For each group (a row of ``block``, -1 pad) the ``kc`` training points nearest to
    its centre c are found (all points closer to c than R, the kc-th distance, are
    among them); for a member q, if r (its k-th nearest distance among the candidates)
    plus |q - c| is below R, no point outside can be nearer than r, so the candidates
    hold q's true k nearest. Groups with a member that fails the check search again
    with twice the candidates; those that fail again (members far apart, e.g. on the
    two faces of a thin part) search per member. Returns a list of (rows of ``block``,
    cand: (rows, width) training indices, -1 pad, near: (their members, width), True
    at the member's neighbours); the candidate check keeps every candidate within r
    of the member, with a relative 1e-9 allowance, so a tie at the k-th place is in."""
    valid = block >= 0
    sizes = valid.sum(1)
    owner = np.repeat(np.arange(len(block)), sizes)
    centre = np.zeros((len(block), query.shape[1]))
    np.add.at(centre, owner, query[block[valid]])
    centre /= sizes[:, None]
    n = len(train)
    kc = min(n, int(np.ceil(_CANDIDATE_FACTOR * k)) + block.shape[1])
    todo = np.arange(len(block))
    out = []
    for _ in range(2):
        sub = block[todo]
        sub_valid = sub >= 0
        sub_owner = np.repeat(np.arange(len(sub)), sub_valid.sum(1))
        c = centre[todo]
        dc, cand = _knn(tree, c, kc, workers)
        reach = dc[:, -1] if kc < n else np.full(len(sub), np.inf)
        y = np.zeros(sub.shape + (query.shape[1],))
        y[sub_valid] = query[sub[sub_valid]] - c[sub_owner]
        d2, kth = _member_distances(train, cand, c, y, sub_valid, k)
        off = np.linalg.norm(y[sub_valid], axis=1)
        fail = np.zeros(len(sub), bool)
        fail[sub_owner[(np.sqrt(kth) + off) * (1.0 + 1e-9) + 1e-12 >= reach[sub_owner]]] = True
        ok_m = ~fail[sub_owner]
        if (~fail).any():
            out.append((todo[~fail], cand[~fail], d2[ok_m] <= kth[ok_m, None] * (1.0 + 1e-9) + 1e-15))
        todo = todo[fail]
        if not len(todo):
            return out
        kc = min(n, 2 * kc)
    # the rest: each member's own search; a row's candidates are its members' lists
    sub = block[todo]
    sub_valid = sub >= 0
    _, own = _knn(tree, query[sub[sub_valid]], k, workers)
    lists = np.full(sub.shape + (k,), -1, np.int64)
    lists[sub_valid] = own
    cand = _unions(lists.reshape(len(sub), -1))
    rows_of = np.repeat(np.arange(len(sub)), sub_valid.sum(1))
    mine = cand[rows_of]  # (members, width): is each candidate in the member's own list?
    out.append((todo, cand, _in_rows(mine, own)))
    return out


def _in_rows(values: np.ndarray, lists: np.ndarray) -> np.ndarray:
    """values[i, j] in lists[i] (non-negative values; -1 is never in)."""
    srt = np.sort(lists, axis=1)
    span = int(max(srt.max(initial=0), values.max(initial=0))) + 2
    offset = (np.arange(len(lists), dtype=np.int64) * span)[:, None]
    flat = (srt + offset).ravel()
    at = np.searchsorted(flat, (values + offset).ravel()).reshape(values.shape)
    found = flat[np.minimum(at, len(flat) - 1)].reshape(values.shape) == values + offset
    return found & (values >= 0)


def _member_distances(train: np.ndarray, cand: np.ndarray, centre: np.ndarray, y: np.ndarray, valid: np.ndarray,
                      k: int) -> tuple[np.ndarray, np.ndarray]:
    """Squared distances (members, candidates) from each group's members (``y``: their
    offsets from the group's ``centre``, ``valid`` where a member is) to the group's
    candidates, centred on the group (no cancellation), and each member's k-th smallest.
    Computed a few groups at a time so that the temporaries stay in cache (on the whole
    block they were memory-bound: 13 ns per entry on a busy machine, 3x the arithmetic)."""
    rows_per = max(1, _NEAR_CHUNK // max(1, cand.shape[1] * y.shape[1]))
    starts = np.concatenate([[0], np.cumsum(valid.sum(1))])
    d2 = np.empty((int(starts[-1]), cand.shape[1]))
    for a in range(0, len(cand), rows_per):
        b = min(len(cand), a + rows_per)
        z = train[cand[a:b]]
        z -= centre[a:b, None, :]  # (groups, kc, d)
        yy = y[a:b]
        part = np.matmul(yy, z.transpose(0, 2, 1))
        part *= -2.0
        part += np.einsum("gcd,gcd->gc", z, z)[:, None, :]
        part += np.einsum("gmd,gmd->gm", yy, yy)[:, :, None]
        np.maximum(part, 0.0, out=part)
        d2[starts[a]:starts[b]] = part[valid[a:b]]
    return d2, np.partition(d2, k - 1, axis=1)[:, k - 1]


def _packed(cand: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """Per row, the candidates where ``hit`` (in candidate order), then -1."""
    width = int(hit.sum(1).max()) if len(hit) else 0
    order = np.argsort(~hit, axis=1, kind="stable")[:, :width]
    out = np.take_along_axis(cand, order, 1)
    out[~np.take_along_axis(hit, order, 1)] = -1
    return out


def _unions(nbr: np.ndarray) -> np.ndarray:
    """Per row, the distinct non-negative indices first (sorted), then -1."""
    if nbr.shape[1] == 0:
        return nbr
    s = np.sort(nbr, axis=1)
    dup = np.zeros_like(s, dtype=bool)
    dup[:, 1:] = s[:, 1:] == s[:, :-1]
    dup |= s < 0
    big = np.iinfo(np.int64).max
    s = np.sort(np.where(dup, big, s), axis=1)
    width = int((s != big).sum(axis=1).max())
    s = s[:, :width]
    s[s == big] = -1
    return s


def query_groups(query: np.ndarray, size: int) -> np.ndarray:
    """Queries split into compact groups of at most ``size`` (rows of indices, -1 pad).

    Recursive splits along the widest dimension (a KD-tree's leaves), done level by
    level for all segments at once; each split is placed so that the leaves come out
    as full as possible (a half-empty group wastes its factorisation)."""
    n = len(query)
    if n == 0:
        return np.zeros((0, size), np.int64)
    perm = np.arange(n)
    starts, lengths = np.array([0]), np.array([n])
    while lengths.max() > size:
        split = lengths > size
        seg = np.repeat(np.arange(len(starts)), lengths)
        zp = query[perm]
        lo = np.minimum.reduceat(zp, starts, axis=0)
        hi = np.maximum.reduceat(zp, starts, axis=0)
        dim = np.argmax(hi - lo, axis=1)
        key = np.where(split[seg], zp[np.arange(n), dim[seg]], 0.0)
        perm = perm[np.lexsort((key, seg))]
        # split where the leaves come out full: ceil(L / size) leaves, as even as can be
        leaves = -(-lengths // size)
        half = (lengths * (leaves // 2)) // np.maximum(leaves, 1)
        new_lengths = np.where(split[:, None], np.stack([half, lengths - half], 1), np.stack([lengths, 0 * lengths], 1))
        new_lengths = new_lengths.ravel()
        new_lengths = new_lengths[new_lengths > 0]
        lengths = new_lengths
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    out = np.full((len(starts), size), -1, np.int64)
    col = np.arange(n) - np.repeat(starts, lengths)
    out[np.repeat(np.arange(len(starts)), lengths), col] = perm
    return out


def _cost(n):
    """Relative cost of one block of size n: LAPACK flops (n^3 / 3 at ~0.25 ns) plus
    building the kernel (~8 ns per entry), measured on this machine."""
    n = np.asarray(n, np.float64)
    return n ** 3 + 96.0 * n ** 2


def _knn(tree: cKDTree, query: np.ndarray, k: int, workers: int | None) -> tuple[np.ndarray, np.ndarray]:
    d, i = tree.query(query, k=k, workers=_workers(workers))
    if k == 1:
        d, i = d[:, None], i[:, None]
    return d, i.astype(np.int64)


def _kernel(a: np.ndarray, b: np.ndarray, sf2: float) -> np.ndarray:
    d = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return sf2 * np.exp(-np.maximum(d, 0.0))


def _quick_tree(points: np.ndarray) -> cKDTree:
    """A KD-tree built for one batch of nearest-point queries: sliding-midpoint splits
    without shrinking the boxes (2.4x faster to build on a million points, and its
    queries are no slower there); the answers are the same exact nearest points."""
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def _edge_scale(mesh: TriangleMesh) -> float:
    """The median edge length of a mesh (m), from its first edges of at most 20,000 faces."""
    f = mesh.faces[:20_000]
    v = mesh.vertices
    return float(np.median(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1))) if len(f) else 1.0


def nearest_indices(targets: np.ndarray, points: np.ndarray, scale: float) -> np.ndarray:
    """Index of the nearest target to each point (exact). The search is first bounded
    to 2 x ``scale`` (e.g. the mesh's median edge: survey points lie that close to a
    vertex), which cuts its time by a third on a million points; the few beyond that
    search again without a bound."""
    tree = _quick_tree(targets)
    _, idx = tree.query(points, distance_upper_bound=2.0 * max(scale, 1e-9), workers=_workers(None))
    miss = np.flatnonzero(idx >= len(targets))
    if len(miss):
        idx[miss] = tree.query(points[miss], workers=_workers(None))[1]
    return idx


def _workers(workers: int | None) -> int:
    return max(1, min(2, os.cpu_count() or 1)) if workers is None else max(1, int(workers))


_BLAS = None


def _one_blas_thread():
    """A context that keeps BLAS/LAPACK to one thread per caller.

    The batched factorisations are small (about 100 x 100): OpenBLAS's own threads
    only contend with our chunk threads and with the GUI (measured: the exact GP on
    2,000 points took 6 s with OpenBLAS threads on a busy 2-core machine, 0.3 s
    without), so the parallelism is ours, one chunk per worker thread."""
    global _BLAS
    if _BLAS is None:
        import scipy.linalg  # noqa: F401  (loads scipy's own OpenBLAS, so it is limited too)
        from threadpoolctl import ThreadpoolController

        _BLAS = ThreadpoolController()
    return _BLAS.limit(limits=1, user_api="blas")


def warm_up() -> None:
    """Load now, on the calling thread, what the first prediction would load (scipy's
    LAPACK, the BLAS thread controller). The GUI calls it at start: loading shared
    libraries holds the GIL, and on a worker thread it stalled the window for up to a
    second at the first computation."""
    with _one_blas_thread():
        pass


def _check(cancel: Cancel | None) -> None:
    """Between chunks: stop if asked, and hand the GIL over (a GUI thread waiting for
    it gets it now rather than at the next switch interval)."""
    if cancel is not None and cancel():
        raise Cancelled()
    time.sleep(0)


def _condition(train: np.ndarray, query: np.ndarray, parts: list[tuple[np.ndarray, np.ndarray]],
               settings: GPISettings, cancel: Cancel | None, progress: Progress | None,
               workers: int | None, counts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """For each part (sets, groups) and row r: condition on training points ``sets[r]``
    (-1 pad) and predict at queries ``groups[r]`` (-1 pad). Rows are sorted by set size
    and run in chunks of bounded memory, on up to ``workers`` threads, polling
    ``cancel`` between chunks."""
    mean = np.full(len(query), np.nan)
    var = np.full(len(query), np.nan)
    chunks = []
    for sets, groups in parts:
        sizes = (sets >= 0).sum(1)
        order = np.argsort(sizes, kind="stable")
        g = groups.shape[1]
        start = 0
        while start < len(order):
            # rows are sorted by set size, so the last row of a chunk sets its matrix size
            count = max(1, _CHUNK_DOUBLES // (int(sizes[order[start]]) + g + 1) ** 2)
            while True:
                stop = min(len(order), start + count)
                width = int(sizes[order[stop - 1]]) + g + 1
                fits = max(1, _CHUNK_DOUBLES // width ** 2)
                if fits >= stop - start:
                    break
                count = fits
            rows = order[start:stop]
            m = int(sizes[rows].max())
            q = int((groups[rows] >= 0).sum(1).max())  # groups are left-packed: drop empty columns
            chunks.append((sets[rows, :m], groups[rows, :q]))
            start = stop

    def run(chunk) -> int:
        sets, q = chunk
        mu, v = _condition_rows(train, query, sets, q, settings, counts)
        ok = q >= 0
        mean[q[ok]] = mu[ok]
        var[q[ok]] = v[ok]
        return int(ok.sum())

    _run_pieces(chunks, run, _workers(workers), cancel, progress, float(max(1, len(query))))
    return mean, var


def _condition_rows(train: np.ndarray, query: np.ndarray, sets: np.ndarray, groups: np.ndarray,
                    settings: GPISettings, counts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One chunk: a batched Cholesky of the block matrix in the module docstring.

    The kernel comes from one batched matmul of inputs extended by two columns
    (see below) and one exp: two passes over memory instead of a distance matrix."""
    sf2, sn2, m0 = settings.sf ** 2, settings.sn ** 2, settings.m0
    single = settings.precision == "single"
    dt = np.float32 if single else np.float64
    eps = (_JITTER_SINGLE if single else _JITTER) * sf2
    G, M = sets.shape
    g = groups.shape[1]
    n = M + g + 1
    valid_u, valid_q = sets >= 0, groups >= 0
    valid = np.concatenate([valid_u, valid_q, np.zeros((G, 1), bool)], axis=1)
    A = _group_kernel(train, query, sets, groups, valid, sf2, dt)
    last = n - 1
    A[:, last, :M] = valid_u
    A[:, :M, last] = valid_u
    A[:, last, M:last] = 0.0
    A[:, M:last, last] = 0.0
    if counts is None:
        noise, most = sn2, 1.0
    else:  # a merged observation of c measurements has noise variance sn^2 / c
        noise = sn2 / counts[np.where(valid_u, sets, 0)]
        most = float(counts.max())
    diag = np.concatenate([np.where(valid_u, sf2 + noise, 1.0), np.where(valid_q, sf2 + eps, 1.0)], axis=1)
    A[:, np.arange(last), np.arange(last)] = diag
    # c must exceed 1^T K^-1 1 + |L32|^2 (<= M / sn^2 + g |s|^2 / eps); be generous
    A[:, last, last] = 1e6 * (M * most / sn2 + g * 4.0 / eps) + 1.0
    # LAPACK's potrf on each matrix in place (its Fortran upper is our C lower): no
    # copies, unlike np.linalg.cholesky (measured 28 % faster at n = 192); the upper
    # triangle keeps the exponents, so the query block is masked to its lower part
    from scipy.linalg.lapack import dpotrf, spotrf

    potrf = spotrf if single else dpotrf
    for i in range(G):
        _, info = potrf(A[i].T, lower=0, overwrite_a=1, clean=0)
        if info:
            if single:  # round-off made it indefinite: this chunk again in double precision
                return _condition_rows(train, query, sets, groups, replace(settings, precision="double"), counts)
            raise np.linalg.LinAlgError(f"the GP's covariance is not positive definite (LAPACK info {info})")
    L22 = np.where(np.tri(g, dtype=bool), A[:, M:last, M:last], 0.0).astype(np.float64)  # the upper is unset
    var = np.einsum("gij,gij->gi", L22, L22) - eps
    s = -np.einsum("gij,gj->gi", L22, A[:, last, M:last].astype(np.float64))
    mean = m0 * (1.0 - s)
    return mean, np.maximum(var, 0.0)


def _group_kernel(train: np.ndarray, query: np.ndarray, sets: np.ndarray, groups: np.ndarray, valid: np.ndarray,
                  sf2: float, dt=np.float64) -> np.ndarray:
    """The lower triangle of each group's kernel matrix, (G, n, n) in ``dt``, its rows the
    group's training points (``sets``), then its queries (``groups``), then padding up to
    n = ``valid``.shape[1]; rows not ``valid`` are padding (their kernel is 0). The upper
    triangle is left unset: the Cholesky reads the lower one only."""
    G, M = sets.shape
    g = groups.shape[1]
    n = valid.shape[1]
    d = train.shape[1]
    valid_u, valid_q = sets >= 0, groups >= 0
    # a' = (2a, -|a|^2, ln sf^2, 1) and b' = (b, 1, 1, -|b|^2): a'.b' = ln sf^2 - |a - b|^2,
    # so one batched matmul and one exp give the kernel; padding rows get -1e4 (exp: 0)
    left = np.zeros((G, n, d + 3), dt)
    right = np.zeros((G, n, d + 3), dt)
    z = np.zeros((G, n, d))  # centred in double precision whatever the arithmetic after
    z[:, :M] = train[np.where(valid_u, sets, 0)]
    z[:, M:M + g] = query[np.where(valid_q, groups, 0)]
    z -= z[:, M:M + 1].copy()  # centre on the first query of each group (distances do not change)
    z[~valid] = 0.0
    right[:, :, :d] = z
    z = right[:, :, :d]
    sq = np.einsum("gid,gid->gi", z, z)
    left[:, :, :d] = 2.0 * z
    left[:, :, d] = np.where(valid, -sq, -1e4)
    left[:, :, d + 1] = np.log(sf2)
    left[:, :, d + 2] = 1.0
    right[:, :, d] = 1.0
    right[:, :, d + 1] = 1.0
    right[:, :, d + 2] = np.where(valid, -sq, -1e4)
    # the Cholesky reads the lower triangle only: build and exponentiate that, in row
    # blocks (54 % of the entries), the upper triangle is never written nor read. Each
    # block is built contiguous, exponentiated there and copied in: exp is most of this
    # function's time, about 5 ns per entry in double precision on a CPU without AVX-512
    # on contiguous memory and 8 ns on a strided view (28 % less than in place).
    A = np.empty((G, n, n), dt)
    edges = np.unique(np.linspace(0, n, _EXP_BLOCKS + 1).astype(int))
    right_t = right.transpose(0, 2, 1)
    for a, b in zip(edges[:-1], edges[1:]):
        block = np.matmul(left[:, a:b], right_t[:, :, :b])
        np.minimum(block, np.log(sf2), out=block)  # round-off could put a'.b' a hair above ln sf^2
        np.exp(block, out=block)
        A[:, a:b, :b] = block
    return A


# -- on a mesh -----------------------------------------------------------------
@dataclass
class UncertaintyResult:
    """Posterior mean and variance at the mesh vertices, with the objective figures.

    ``variance`` is the latent posterior variance (units of sf^2); ``j_avg`` is its
    area-weighted integral over the mesh (sum of vertex variance x vertex area, m^2 x
    units of sf^2; method.md section 4's J_avg); ``mean_variance`` is j_avg divided by
    the mesh area; ``j_max`` the largest vertex variance.
    """

    mean: np.ndarray
    variance: np.ndarray
    variance_normalized: np.ndarray
    j_avg: float
    j_max: float
    area_m2: float
    settings: GPISettings
    method: str
    coarse: bool
    seconds: float
    points: int
    warning: str | None = None  # a sentence for the operator (k larger than the cloud)
    points_used: int | None = None  # observations the GP conditioned on after merging (None: not recorded)

    @property
    def mean_variance(self) -> float:
        return self.j_avg / self.area_m2 if self.area_m2 > 0 else 0.0

    def figures(self) -> dict:
        return {"vertices": int(len(self.variance)), "points": self.points, "method": self.method,
                "points_used": self.points if self.points_used is None else self.points_used,
                "coarse": self.coarse, "seconds": round(self.seconds, 3), "j_avg": self.j_avg,
                "j_max": self.j_max, "mean_variance": self.mean_variance, "area_m2": round(self.area_m2, 4),
                "settings": self.settings.to_dict(), **({"warning": self.warning} if self.warning else {})}


@dataclass
class CoarseSettings:
    """The live preview: GP at a subset of about ``fraction`` of the vertices (and at
    most ``max_vertices``, so its cost does not grow with the mesh) with at most ``k``
    neighbours among the points merged into at most ``max_points`` observations,
    interpolated back to all vertices (inverse distance over the ``spread`` nearest
    computed vertices, on log variance: it spans decades). Everything but the GP at
    the computed vertices is prepared once (``UncertaintyModel.prepare_preview``), so a
    slider move costs the same on a 20k- and a 1M-vertex mesh."""

    fraction: float = 0.125
    max_vertices: int = 2000
    k: int = 20
    spread: int = 4
    max_points: int = 10_000  # with k 20 and 2,000 vertices: 0.1 s on a busy 2-core machine, log-variance
    # correlation with the full result 0.87 on Nantucket (3,000 vertices, k 30, 20k points: 0.17 s, 0.87)


def few_points_warning(n_points: int, settings: GPISettings, method: str) -> str | None:
    """The sentence when the local GP asks for more neighbours (k) than there are points.

    k is clamped to the number of points rather than refused: each vertex's local GP
    then conditions on every measured point, which is the exact GP over the data, the
    best answer the data can give. Refusing would only make the operator lower k
    and get the same variance; a sparse cloud is still worth a warning, because the
    variance will be high almost everywhere."""
    if method == "exact" or n_points >= settings.k:
        return None
    return (f"the GP setting k is {int(settings.k)} but the cloud has only {n_points:,} measured "
            f"point{'s' if n_points != 1 else ''}, so each vertex uses all of them (the exact GP over the data)")


class UncertaintyModel:
    """A mesh and its measured points, ready for repeated predictions (slider drags).

    What does not depend on the GP settings is computed once: the vertex normals (area
    weighted) and areas; per training set (the merged observations that
    ``settings.points_per_vertex`` asks for, or every point) the observations, their
    training normals (normal of the nearest mesh face) and counts, on first use.
    ``predict`` then takes a GPISettings.
    """

    def __init__(self, mesh: TriangleMesh, points: np.ndarray, point_normals: np.ndarray | None = None):
        points = np.asarray(points, np.float64).reshape(-1, 3)
        if len(points) == 0:
            raise InputError("the GP needs at least one measured point, and the cloud has none")
        if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
            raise InputError("the mesh has no triangles to put the uncertainty on")
        if not np.isfinite(points).all():
            raise InputError("the cloud has points that are not finite numbers")
        self.mesh = mesh
        self.points = points
        self._given_normals = None if point_normals is None else np.asarray(point_normals, np.float64)
        self.vertex_normals = vertex_normals(mesh)
        self.vertex_areas = vertex_areas(mesh)
        self._training_cache: dict = {}
        self._side_cache: np.ndarray | None = None
        self._coarse_cache: dict = {}

    @property
    def point_normals(self) -> np.ndarray:
        """The training normal of every point (computed on first use)."""
        return self.training(0)[1]

    def training_count(self, points_per_vertex: float) -> int:
        """How many observations ``points_per_vertex`` asks for (every point for 0)."""
        if points_per_vertex <= 0:
            return len(self.points)
        return int(min(len(self.points), max(1, round(points_per_vertex * len(self.mesh.vertices)))))

    def training(self, points_per_vertex: float = 0.0, count: int | None = None):
        """(observations, their normals, measurements each stands for): every point, or
        the points merged into about ``count`` observations (default:
        ``training_count(points_per_vertex)``; see ``merge_observations``), cached."""
        n = len(self.points)
        count = self.training_count(points_per_vertex) if count is None else int(min(max(count, 1), n))
        if count not in self._training_cache:
            if count >= n:
                normals = self._given_normals if self._given_normals is not None else \
                    nearest_face_normals(self.mesh, self.points)
                self._training_cache[count] = (self.points, normals, None)
            else:
                centres, counts = merge_observations(self.points, count, float(self.vertex_areas.sum()),
                                                     self._sides())
                if self._given_normals is not None:  # the given normal nearest to each centre
                    normals = self._given_normals[cKDTree(self.points).query(centres, workers=_workers(None))[1]]
                else:
                    normals = nearest_face_normals(self.mesh, centres)
                self._training_cache[count] = (centres, normals, counts)
        return self._training_cache[count]

    def _sides(self) -> np.ndarray:
        """Per point, which way the surface under it faces (the signed axis nearest to
        the normal of its nearest vertex, 0..5): merged bins never mix the two faces
        of a thin part."""
        if self._side_cache is None:
            if self._given_normals is not None:
                normal = self._given_normals
            else:
                nearest = nearest_indices(self.mesh.vertices, self.points, _edge_scale(self.mesh))
                normal = self.vertex_normals[nearest]
            axis = np.argmax(np.abs(normal), axis=1)
            self._side_cache = 2 * axis + (normal[np.arange(len(normal)), axis] < 0)
        return self._side_cache

    def predict(self, settings: GPISettings = GPISettings(), method: str = "fast", coarse: bool | CoarseSettings = False,
                cancel: Cancel | None = None, progress: Progress | None = None,
                workers: int | None = None) -> UncertaintyResult:
        """Mean and variance at the mesh vertices with ``method`` (fast, local, exact),
        from the training set ``settings.points_per_vertex`` asks for.

        ``coarse`` (True or a CoarseSettings): the quick preview for live sliders."""
        started = time.perf_counter()
        settings.validate()
        if method not in METHODS:
            raise InputError(f"the GP method must be one of {', '.join(METHODS)}, not {method!r}")
        with _one_blas_thread():
            if coarse:
                cs = CoarseSettings() if coarse is True else coarse
                mean, var, used = self._coarse(settings, cs, cancel, progress, workers)
            else:
                pts, normals, counts = self.training(settings.points_per_vertex)
                used = len(pts)
                train = weighted_inputs(pts, normals, settings)
                query = weighted_inputs(self.mesh.vertices, self.vertex_normals, settings)
                mean, var = _predict(train, query, settings, method, cancel, progress, workers, counts)
        area = float(self.vertex_areas.sum())
        return UncertaintyResult(mean, var, normalized(var), float(var @ self.vertex_areas), float(var.max()),
                                 area, settings, method, bool(coarse), time.perf_counter() - started,
                                 len(self.points), few_points_warning(used, settings, method), used)

    def prepare_preview(self, cs: CoarseSettings = CoarseSettings(), settings: GPISettings = GPISettings()) -> None:
        """Do the settings-independent work of the preview now (which vertices it
        computes, how they are interpolated, its training points and their normals),
        so the first slider move is quick."""
        with _one_blas_thread():
            self._preview_layout(cs)
            self.training(count=self._preview_count(settings, cs))

    def _preview_count(self, settings: GPISettings, cs: CoarseSettings) -> int:
        return min(self.training_count(settings.points_per_vertex), int(cs.max_points))

    def _preview_layout(self, cs: CoarseSettings, workers: int | None = None):
        key = (cs.fraction, cs.max_vertices, cs.spread)
        if key not in self._coarse_cache:
            from scipy.sparse import csr_matrix

            # representatives: one vertex per group of about 1/fraction (spatial groups)
            size = max(1, int(round(1.0 / max(cs.fraction, 1e-6))),
                       int(np.ceil(len(self.mesh.vertices) / max(cs.max_vertices, 1))))
            groups = query_groups(self.mesh.vertices, size)
            reps = groups[:, 0]
            tree = cKDTree(self.mesh.vertices[reps])
            d, i = tree.query(self.mesh.vertices, k=min(cs.spread, len(reps)), workers=_workers(workers))
            if d.ndim == 1:
                d, i = d[:, None], i[:, None]
            w = 1.0 / np.maximum(d, 1e-6) ** 2
            w /= w.sum(1, keepdims=True)
            # the interpolation as a sparse (vertices x representatives) matrix: one
            # sparse product per slider move instead of gathers over every vertex
            rows = np.repeat(np.arange(len(self.mesh.vertices)), i.shape[1])
            interp = csr_matrix((w.ravel(), (rows, i.ravel())), shape=(len(self.mesh.vertices), len(reps)))
            self._coarse_cache[key] = (reps, interp)
        return self._coarse_cache[key]

    def _coarse(self, settings, cs: CoarseSettings, cancel, progress, workers):
        reps, interp = self._preview_layout(cs, workers)
        pts, normals, counts = self.training(count=self._preview_count(settings, cs))
        quick = replace(settings, k=min(settings.k, cs.k))
        train = weighted_inputs(pts, normals, settings)
        query = weighted_inputs(self.mesh.vertices[reps], self.vertex_normals[reps], settings)
        mean_r, var_r = _predict(train, query, quick, "fast", cancel, progress, workers, counts)
        log_var = np.log(np.maximum(var_r, 1e-300))
        return interp @ mean_r, np.exp(interp @ log_var), len(pts)


def predict_points(train_points: np.ndarray, train_normals: np.ndarray | None, query_points: np.ndarray,
                   query_normals: np.ndarray | None, settings: GPISettings = GPISettings(), method: str = "fast",
                   cancel: Cancel | None = None, progress: Progress | None = None,
                   workers: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and latent variance at any query points (normals needed when
    ``settings.augmented``). The mesh-free entry point; UncertaintyModel wraps it."""
    settings.validate()
    if method not in METHODS:
        raise InputError(f"the GP method must be one of {', '.join(METHODS)}, not {method!r}")
    if len(train_points) == 0:
        raise InputError("the GP needs at least one measured point, and the cloud has none")
    train = weighted_inputs(train_points, train_normals, settings)
    query = weighted_inputs(query_points, query_normals, settings)
    with _one_blas_thread():
        return _predict(train, query, settings, method, cancel, progress, workers)


def _predict(train, query, settings, method, cancel, progress, workers, counts=None):
    if method == "exact":
        return exact_gp(train, query, settings, cancel, counts)
    if method == "local":
        return local_gp(train, query, settings, cancel, progress, workers, counts=counts)
    return fast_gp(train, query, settings, cancel, progress, workers, counts=counts)


def per_component_variance(vertices: np.ndarray, variance_normalized: np.ndarray, cloud_points: np.ndarray,
                           labels: np.ndarray, names: dict[int, str], near_m: float = 0.25) -> dict[str, float]:
    """Mean normalized variance on the mesh near each true component, keyed by name.

    A vertex belongs to the component of its nearest labelled cloud point (labels
    0..199 are component ids; noise kinds, >= 200, are ignored) when that point is
    within ``near_m`` metres; vertices farther from every labelled point (caps over
    unsurveyed openings) count for none. Components without vertices are left out."""
    labels = np.asarray(labels).astype(np.int64)
    surface = (labels >= 0) & (labels < MAX_COMPONENTS)
    if not surface.any() or len(vertices) == 0:
        return {}
    # vertices farther than near_m from every labelled point count for none: the search stops there
    d, j = _quick_tree(np.asarray(cloud_points)[surface]).query(
        vertices, distance_upper_bound=float(np.nextafter(near_m, np.inf)), workers=_workers(None))
    j = np.minimum(j, int(surface.sum()) - 1)  # misses (d = inf) index one past the end
    comp = np.where(d <= near_m, labels[surface][j], -1)
    out = {}
    for c in sorted(int(c) for c in np.unique(comp) if c >= 0):
        out[names.get(c, f"component {c}")] = float(np.mean(variance_normalized[comp == c]))
    return out


# -- the project document ---------------------------------------------------------
def store_result(project, result: UncertaintyResult, mesh_name: str = "final mesh", inputs: str | None = None) -> None:
    """Save the variance and its settings as the project's uncertainty (core/document/results.py).

    ``meta`` holds the settings, the figures and which mesh the values belong to
    (one value per vertex of ``project.meshes[mesh_name]``), stamped with the
    fingerprint of the inputs (taken now when ``inputs`` is None, pass the one
    taken when the computation started otherwise); ``arrays`` the variance,
    its normalized form and the posterior mean."""
    figures = result.figures()
    figures.pop("settings")
    results.store_uncertainty(
        project, {"settings": result.settings.to_dict(), "figures": figures, "mesh": mesh_name},
        {"variance": np.asarray(result.variance, np.float64),
         "variance_normalized": np.asarray(result.variance_normalized, np.float64),
         "mean": np.asarray(result.mean, np.float64)}, inputs)


def load_result(project) -> tuple[UncertaintyResult, str] | None:
    """The stored uncertainty and the name of its mesh, or None if there is none.

    Raises InputError when the stored values do not fit the mesh they name."""
    entry = results.uncertainty(project)
    if entry is None:
        return None
    meta, arrays = entry
    try:
        settings = GPISettings.from_dict(meta["settings"])
        fig = meta["figures"]
        variance = np.asarray(arrays["variance"], np.float64)
        mean = np.asarray(arrays.get("mean", np.full(len(variance), np.nan)), np.float64)
        mesh_name = str(meta.get("mesh", "final mesh"))
        result = UncertaintyResult(mean, variance, normalized(variance), float(fig["j_avg"]), float(fig["j_max"]),
                                   float(fig.get("area_m2", 0.0)), settings, str(fig.get("method", "fast")), False,
                                   float(fig.get("seconds", 0.0)), int(fig.get("points", 0)),
                                   points_used=fig.get("points_used"))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"the project's stored uncertainty is damaged ({exc.__class__.__name__}: {exc})") from None
    mesh = project.meshes.get(mesh_name)
    if mesh is not None and len(mesh.vertices) != len(variance):
        raise InputError(f"the project's stored uncertainty has {len(variance):,} values but the mesh "
                         f"{mesh_name!r} has {len(mesh.vertices):,} vertices")
    return result, mesh_name
