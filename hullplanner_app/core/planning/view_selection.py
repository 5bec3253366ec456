"""Selecting waypoints from the redundant roadmap (method.md sections 4 and 5).

Rules (already chosen views are never picked again):

* ``coverage``: the view that sees the most face area not yet seen (the prior
  state of the art). It stops when no view adds new area: it cannot go on after
  full coverage, as published.
* ``uncertainty``: the published exp(-v/alpha) shortcut. A face f of area a_f and
  initial variance s_f that v_f chosen views already see keeps
  a_f * s_f * exp(-v_f / alpha) of its value; one more view takes the fraction
  (1 - exp(-1/alpha)) of that, so the expected gain of a view is
  sum over the faces it sees of a_f * s_f * exp(-v_f / alpha) * (1 - exp(-1/alpha)).
  The objective is J_avg (area-weighted variance), so gains are in m^2 x variance.
  s_f is the variance floored at ``variance_floor`` (default the GP's noise
  variance sn^2; ``floored_variance``): the rule is the published one, only its
  variance input stops at what a measurement can resolve.
* ``random``: uniform among the views not yet chosen.
* ``cost-aware``: the expected reduction of J_avg divided by the mission seconds
  the view adds (scan time + the travel it adds by cheapest insertion into the
  current tour, straight-line at the vehicle's speed). The tour module refines the
  tour later. The expected reduction is not the shortcut's but the GP's own
  sighting model (``SightingModel``): the first sighting of a face removes what
  the GP predicts one layer of measurements removes there and around it (the
  coverage term: once seen, an uncertain face is worth less than an unseen
  well-known one, so the rule covers), and a face seen again still pays what the
  precision-additive model says a repeat removes (``sighting_variance``).
  ``coverage_weight`` (default 0.25) mixes in the new area, valued at the initial
  J_avg times its share of the mesh area: inspection also has to see every face,
  and the GP alone says the last, well-surveyed faces are barely worth a visit
  (Nantucket, real GP, 2 seeds: with weight 0 the rule has the most reduction,
  42.0 % at 150 s, but reaches 99 % coverage at 630 s; with 0.25, 40.0 % and
  320 s; with 0.5, 39.4 % and 330 s; the coverage rule 36.0 % and 334 s.
  Curtiss: 0.25 reaches 99 % at 989 s, 0.5 at 1019 s, the coverage rule at 975 s;
  these figures are without travel sharing).
  Travel sharing (``share_radius_m``, default 4 m): the travel a view adds is
  charged in proportion to its share of the unseen inspectable area near it, so the
  views that together cover a far-off patch pay for the trip once; without it the
  greedy leaves far, small patches to the end (Curtiss: 99 % coverage at 989 s,
  with it 955 s; the coverage rule 975 s).
* ``exact-gain``: greedy on the true reduction of J_avg computed by a variance
  callable (the GP), evaluated lazily: reduction of variance is submodular, so a
  view's gain from an earlier round bounds its gain now, and only views whose bound
  tops the heap are re-evaluated. ``influence_radius_m`` limits each evaluation to
  the faces near the view's faces (a local GP changes nothing farther away).

Stops: ``n_views``, a mission-time budget (``budget_s``: scan time per view + tour
length / speed, the tour estimated by cheapest insertion), or an expected-reduction
threshold (``min_gain_fraction``: the next view's expected gain as a fraction of
the initial objective, area for coverage). The published rules stop at the first
pick that would overrun the budget; the cost-aware rule picks the best view that
still fits.

A variance callable is ``variance_fn(counts, faces) -> variance``: ``counts`` (F,)
the number of chosen views that see each face, ``faces`` an index array (or None
for all faces); it returns the posterior variance at those faces.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.planning.roadmap import Roadmap, RoadmapSettings, build_roadmap
from hullplanner_app.core.planning.views import SonarViewModel

RULES = ("coverage", "uncertainty", "random", "cost-aware", "exact-gain")

# The uncertainty rule's alpha when none is given or fitted: a face seen v times keeps
# exp(-v/alpha) of its value. 0.05 is what the published fit against the GP's exact
# reductions (`--alpha fit`, fit_alpha_measured) gives on both presets with the merged
# observations (bench_planning: at the search's lower bound, r2 0.82 Nantucket, 0.81
# Curtiss): at survey density one sighting removes nearly all of a face's variance. With
# the published alpha 1 the rule left faces it had seen once to the very end and reached
# 99 % coverage 242 s after the coverage rule on Nantucket and not within 1,500 s on
# Curtiss; with 0.05, 9 and 18 s before it (bench_planning, same run).
DEFAULT_ALPHA = 0.05

VarianceFn = Callable[[np.ndarray, "np.ndarray | None"], np.ndarray]


@dataclass(frozen=True)
class MissionCost:
    """Mission time = scan_s per view + path length / speed_m_s (method.md section 5)."""

    scan_s: float = 5.0
    speed_m_s: float = 0.25

    def __post_init__(self) -> None:
        if self.scan_s < 0 or not self.speed_m_s > 0:
            raise InputError("the scan time must not be negative and the speed must be positive")

    def mission_time_s(self, n_views: int, path_m: float) -> float:
        return n_views * self.scan_s + path_m / self.speed_m_s


@dataclass
class Selection:
    """Views picked from a roadmap, in the order picked.

    ``order``: roadmap view indices; ``gains``: the rule's expected gain of each pick
    (area for coverage, m^2 x variance otherwise, the exact reduction for exact-gain;
    NaN for random); ``expected_reduction_pct``: cumulative expected reduction of
    J_avg by the shortcut (the sighting model for cost-aware, exact for exact-gain), percent of its initial value;
    ``mission_time_s``: estimated mission time after each pick; ``tour``: the
    cheapest-insertion tour over ``order`` (positions into ``order``), ``tour_length_m``
    the closed length of the whole insertion tour, which also passes the start and
    the views already chosen (``info["tour_roadmap_ids"]``: roadmap ids in tour
    order, -1 for the start).
    """

    rule: str
    order: np.ndarray
    gains: np.ndarray
    expected_reduction_pct: np.ndarray
    mission_time_s: np.ndarray
    tour: np.ndarray
    tour_length_m: float
    stop_reason: str
    alpha: float
    cost: MissionCost
    seconds: float = 0.0
    info: dict = field(default_factory=dict)

    def views(self, roadmap: Roadmap) -> np.ndarray:
        """The picked views (k, 4) in the order picked."""
        return roadmap.views[self.order]

    def summary(self) -> dict:
        return {"rule": self.rule, "views": int(len(self.order)), "stop_reason": self.stop_reason,
                "alpha": self.alpha, "tour_length_m": round(float(self.tour_length_m), 3),
                "mission_time_s": round(float(self.mission_time_s[-1]), 2) if len(self.order) else 0.0,
                "expected_reduction_pct": round(float(self.expected_reduction_pct[-1]), 3) if len(self.order) else 0.0,
                "seconds": round(self.seconds, 3), "cost": asdict(self.cost), **self.info}



def face_values(mesh: TriangleMesh, values: np.ndarray | None) -> np.ndarray:
    """Variance per face from per-face or per-vertex values (vertex values are
    averaged over each face's corners); None gives 1 everywhere (area weighting)."""
    if values is None:
        return np.ones(mesh.n_triangles)
    values = np.asarray(values, np.float64).ravel()
    if len(values) == mesh.n_triangles:
        out = values
    elif len(values) == len(mesh.vertices):
        out = values[mesh.faces].mean(axis=1)
    else:
        raise InputError(f"the variance has {len(values)} values; the mesh has {mesh.n_triangles} faces "
                         f"and {len(mesh.vertices)} vertices")
    if not np.isfinite(out).all() or (out < 0).any():
        raise InputError("the variance must be finite and not negative")
    return out


def floored_variance(variance: np.ndarray, floor: float) -> np.ndarray:
    """The variance the uncertainty rule sees: ``variance`` clamped from below at
    ``floor`` (variance units).

    A GP posterior variance below the measurement-noise variance sn^2 says nothing a
    sonar look could improve on: one more measurement there is itself that noisy, so
    faces the survey saw at 1e-4 and at 1e-2 are equally (un)interesting, while the
    raw values rank them two decades apart and leave the well-seen faces to the very
    end of the mission (on the sterns the variance spans four decades; most of the
    inspectable area is below sn^2). This changes the rule's input, not the rule:
    it is still exp(-v/alpha) on a_f x variance, and its expected reduction and
    threshold are relative to J_avg of the floored variance. 0 leaves the variance
    as it is. (The cost-aware rule takes its gains from the GP's sighting model,
    whose precision-additive repeats already stop at the GP's floor; flooring its
    variance too was measured worse: Curtiss 99 % coverage 996 s against 989 s.)"""
    if not (math.isfinite(floor) and floor >= 0):
        raise InputError(f"the variance floor must be finite and not negative, not {floor:g}")
    s = np.asarray(variance, np.float64)
    return s if floor == 0 else np.maximum(s, floor)


class _InsertionTour:
    """A closed tour grown by cheapest insertion, with every candidate's insertion
    cost kept up to date (straight-line metres)."""

    def __init__(self, positions: np.ndarray, start_xyz: np.ndarray | None):
        self.positions = positions
        self.nodes: list[np.ndarray] = []  # tour node coordinates in tour order
        self.ids: list[int] = []  # roadmap index per node, -1 for the start
        self.length = 0.0
        if start_xyz is not None:
            self.nodes.append(np.asarray(start_xyz, np.float64))
            self.ids.append(-1)

    def insertion_costs(self, cand: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Added metres and the edge (insert after tour position i) per candidate."""
        p = self.positions if cand is None else self.positions[cand]
        k = len(self.nodes)
        if k == 0:
            return np.zeros(len(p)), np.zeros(len(p), np.int64)
        nodes = np.array(self.nodes)
        d = np.linalg.norm(p[:, None, :] - nodes[None, :, :], axis=2)
        if k == 1:
            return 2 * d[:, 0], np.zeros(len(p), np.int64)
        nxt = np.roll(np.arange(k), -1)
        edge = np.linalg.norm(nodes[nxt] - nodes, axis=1)
        added = d + d[:, nxt] - edge[None, :]
        best = np.argmin(added, axis=1)
        return added[np.arange(len(p)), best], best

    def insert(self, index: int, after: int, added_m: float) -> None:
        pos = len(self.nodes) if len(self.nodes) <= 1 else after + 1
        self.nodes.insert(pos, self.positions[index])
        self.ids.insert(pos, index)
        self.length += added_m


class _FaceNeighbourhood:
    """Faces within about a radius of a set of faces: cells of that size, dilated by one."""

    def __init__(self, centroids: np.ndarray, radius_m: float):
        self.radius = radius_m
        self.origin = centroids.min(axis=0)
        key = np.floor((centroids - self.origin) / radius_m).astype(np.int64)
        self.dims = key.max(axis=0) + 3
        key += 1
        self.face_key = (key[:, 0] * self.dims[1] + key[:, 1]) * self.dims[2] + key[:, 2]
        self.order = np.argsort(self.face_key, kind="stable")
        self.cells, self.start, self.count = np.unique(self.face_key[self.order], return_index=True,
                                                       return_counts=True)
        off = np.array([(dx * self.dims[1] + dy) * self.dims[2] + dz
                        for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)])
        self.offsets = off

    def around(self, faces: np.ndarray) -> np.ndarray:
        keys = np.unique((np.unique(self.face_key[faces])[:, None] + self.offsets[None, :]).ravel())
        at = np.minimum(np.searchsorted(self.cells, keys), len(self.cells) - 1)
        at = at[self.cells[at] == keys]  # only the cells that hold faces
        lengths = self.count[at]
        idx = np.repeat(self.start[at] - np.cumsum(lengths) + lengths, lengths) + np.arange(lengths.sum())
        return np.sort(self.order[idx])


class _NearbyUnseen:
    """Unseen inspectable area near each view's station (in the station's cell of
    the radius and the 26 around it, so at least the radius in every direction),
    and the unseen area each view sees, kept up to date as faces are seen: the
    cost-aware rule's travel sharing."""

    def __init__(self, roadmap: Roadmap, radius_m: float, counts: np.ndarray):
        from scipy.sparse import csr_matrix

        self.areas = roadmap.face_areas
        inspectable = roadmap.counts > 0
        pts = np.vstack([roadmap.face_centroids, roadmap.views[:, :3]])
        key = np.floor((pts - pts.min(axis=0)) / radius_m).astype(np.int64) + 1
        dims = key.max(axis=0) + 2
        flat = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
        n_faces = len(self.areas)
        face_key, view_key = flat[:n_faces], flat[n_faces:]
        off = np.array([(dx * dims[1] + dy) * dims[2] + dz
                        for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)])
        cells, self.face_cell = np.unique(face_key, return_inverse=True)
        near = (view_key[:, None] + off[None, :]).ravel()
        at = np.minimum(np.searchsorted(cells, near), len(cells) - 1)
        hit = cells[at] == near
        rows = np.repeat(np.arange(len(view_key)), len(off))[hit]
        self.view_cells = csr_matrix((np.ones(hit.sum()), (rows, at[hit])), shape=(len(view_key), len(cells)))
        self.unseen_area = np.bincount(self.face_cell, weights=self.areas * (inspectable & (counts == 0)),
                                       minlength=len(cells))
        self.seen_new = roadmap.seen.astype(np.float64).tocsr() @ (self.areas * (counts == 0))
        self.seen_csc = roadmap.seen.astype(np.float64).tocsc()

    def seen(self, faces: np.ndarray) -> None:
        """``faces`` were seen for the first time."""
        np.subtract.at(self.unseen_area, self.face_cell[faces], self.areas[faces])
        self.seen_new -= self.seen_csc[:, faces] @ self.areas[faces]

    def share(self, views: np.ndarray) -> np.ndarray:
        """The fraction (0 to 1) of the unseen area near each view that it sees: 1 when
        it finishes what is left there (it pays its whole trip), 0 when it sees
        nothing new (no discount for a view that adds no coverage)."""
        near = self.view_cells[views] @ np.maximum(self.unseen_area, 0.0)
        own = np.maximum(self.seen_new[views], 0.0)
        return np.clip(own / np.maximum(near, 1e-12), 0.0, 1.0)


def sighting_variance(variance: np.ndarray, precision: np.ndarray | float, sightings: np.ndarray) -> np.ndarray:
    """Variance of faces after ``sightings`` views saw them, by the precision-additive
    sighting model: each sighting adds ``precision`` (1 / variance) to a face, as n
    independent measurements of a Gaussian do, so s_v = s_0 / (1 + v s_0 beta).

    For a GP this is exact for repeated measurements at one place and close for a
    sonar view, which measures a patch densely: it keeps the GP's variance floor
    and, unlike exp(-v/alpha), reduces a face by what it still has to lose."""
    s0 = np.asarray(variance, np.float64)
    return s0 / (1.0 + np.asarray(sightings, np.float64) * s0 * precision)


@dataclass(frozen=True)
class SightingModel:
    """What one more sighting of a face removes from J_avg (m^2 x variance), as the
    GP predicts it: the cost-aware rule's gain.

    ``first_gain`` (F,): what the first sighting of each face removes, the face's
    own drop and its share of the drop around it (the kernel reaches ~1 m, so
    measuring plating next to an unseeable deck or gap lowers their variance too;
    on the Nantucket stern 39 % of J_avg sits on faces no view sees).
    ``precision`` (F,): 1 / variance a sighting adds to the face; a face seen
    c >= 1 times gains a_f (s_c - s_{c+1}) by ``sighting_variance``.
    evaluation.sighting_model computes both with the GP; ``from_variance`` is the
    GP-free fallback."""

    first_gain: np.ndarray
    precision: np.ndarray

    def __post_init__(self) -> None:
        for name in ("first_gain", "precision"):
            a = np.asarray(getattr(self, name), np.float64)
            if a.ndim != 1 or not np.isfinite(a).all() or (a < 0).any():
                raise InputError(f"the sighting model's {name.replace('_', ' ')} must be finite, not negative, "
                                 "one value per face")
            object.__setattr__(self, name, a)

    @classmethod
    def from_variance(cls, areas: np.ndarray, variance: np.ndarray) -> "SightingModel":
        """Without the GP: one sighting measures a face as well as the survey measured
        its best-measured faces (precision 1 / the 1st percentile of the variance),
        and the first sighting removes the face's own drop only."""
        s = np.asarray(variance, np.float64)
        positive = s[s > 0]
        floor = float(np.percentile(positive, 1.0)) if len(positive) else 1.0
        precision = np.full(len(s), 1.0 / max(floor, 1e-12))
        return cls(np.asarray(areas, np.float64) * (s - sighting_variance(s, precision, 1)), precision)

    def gains(self, areas: np.ndarray, variance: np.ndarray, sightings: np.ndarray, faces=slice(None)) -> np.ndarray:
        """What one more sighting removes (m^2 x variance) at ``faces`` (areas and
        variance of all faces, ``sightings`` of those faces so far)."""
        c = np.asarray(sightings)
        a, s, b = areas[faces], variance[faces], self.precision[faces]
        repeat = a * (sighting_variance(s, b, c) - sighting_variance(s, b, c + 1))
        return np.where(c == 0, self.first_gain[faces], repeat)


def _check_stops(n_views, budget_s, min_gain_fraction, n_candidates):
    if n_views is not None and n_views < 0:
        raise InputError(f"the number of views must not be negative, not {n_views}")
    if budget_s is not None and budget_s < 0:
        raise InputError(f"the mission-time budget must not be negative, not {budget_s:g} s")
    if min_gain_fraction is not None and not 0 <= min_gain_fraction <= 1:
        raise InputError("the expected-reduction threshold must be a fraction within 0 to 1")
    if n_candidates == 0:
        raise InputError("the roadmap has no views to select from")


def select_views(roadmap: Roadmap, rule: str, variance: np.ndarray | None = None, *,
                 n_views: int | None = None, budget_s: float | None = None,
                 min_gain_fraction: float | None = None, alpha: float = DEFAULT_ALPHA,
                 cost: MissionCost = MissionCost(), start_xyz=None, chosen=(), exclude=(),
                 seed: int = 0, variance_fn: VarianceFn | None = None,
                 influence_radius_m: float | None = None, lazy: bool = True,
                 coverage_weight: float = 0.25,
                 sighting: "SightingModel | None" = None,
                 variance_floor: float = 0.01,
                 share_radius_m: float | None = 4.0) -> Selection:
    """Pick views from ``roadmap`` by ``rule`` (one of RULES) until a stop is met.

    ``variance``: initial variance per face (or per vertex; None: 1 everywhere) for
    the shortcut rules. ``chosen``: views already in the mission (they count as
    seen and are in the tour, never picked again); ``exclude``: views never to pick.
    ``exact-gain`` needs ``variance_fn`` (see the module docstring).
    ``sighting`` (cost-aware only): the GP's SightingModel (evaluation.sighting_model);
    None: ``SightingModel.from_variance``. ``coverage_weight`` (cost-aware only, 0
    to 1): mix the new area into the gain, (1 - w) x the model's gain +
    w x J0 x new area / mesh area.
    ``variance_floor`` (uncertainty only; variance units): the variance the rule
    sees is clamped from below at it (``floored_variance``); default 0.01, the
    measurement-noise variance sn^2 of the app's GP (core/uncertainty/gpis.py GPISettings: sn
    0.1, variance in units of sf^2 = 1); 0 leaves it as given.
    ``share_radius_m`` (cost-aware only; default 4 m, the sonar's maximum range,
    None: off): the travel a view adds is
    charged to it in proportion to the share of the unseen inspectable area within
    about this radius of its station that the view itself sees (``_NearbyUnseen``):
    a trip to a far-off patch is paid once by the views that cover the patch
    together, not in full by each of them, so the patch is not left to the end."""
    started = time.perf_counter()
    if rule not in RULES:
        raise InputError(f"unknown selection rule {rule!r}; choose one of {', '.join(RULES)}")
    if not 0 <= coverage_weight <= 1:
        raise InputError(f"the coverage weight must be within 0 to 1, not {coverage_weight:g}")
    if not alpha > 0:
        raise InputError(f"alpha must be positive, not {alpha:g}")
    m = roadmap.n_views
    _check_stops(n_views, budget_s, min_gain_fraction, m)
    if rule == "exact-gain" and variance_fn is None:
        raise InputError("the exact-gain rule needs a variance function (the GP)")
    areas = roadmap.face_areas
    n_faces = len(areas)
    s = np.ones(n_faces) if variance is None else np.asarray(variance, np.float64)
    if len(s) != n_faces:
        raise InputError(f"the variance has {len(s)} values for {n_faces} faces")
    seen = roadmap.seen.astype(np.float64).tocsr()
    seen_csc = seen.tocsc()
    rng = np.random.default_rng(seed)
    positions = roadmap.views[:, :3]
    tour = _InsertionTour(positions, None if start_xyz is None else np.asarray(start_xyz, np.float64))
    available = np.ones(m, bool)
    available[np.asarray(list(exclude), np.int64)] = False
    counts = np.zeros(n_faces, np.int64)
    shrink = math.exp(-1.0 / alpha)
    # J_avg contribution per face; the uncertainty rule sees the floored variance
    value0 = areas * (floored_variance(s, variance_floor) if rule == "uncertainty" else s)
    j0 = float(value0.sum())

    total_area = float(areas.sum())
    if rule == "cost-aware":
        model = SightingModel.from_variance(areas, s) if sighting is None else sighting
        if len(model.first_gain) != n_faces or len(model.precision) != n_faces:
            raise InputError(f"the sighting model has {len(model.first_gain)} faces, the roadmap {n_faces}")

    def weights(c: np.ndarray, faces=slice(None)) -> np.ndarray:
        if rule == "coverage":
            return areas[faces] * (c == 0)
        if rule == "cost-aware":
            w = model.gains(areas, s, c, faces)
        else:
            w = value0[faces] * np.exp(-c / alpha) * (1 - shrink)
        if rule == "cost-aware" and coverage_weight > 0:
            # new area valued at J0 per mesh area
            w = (1 - coverage_weight) * w + coverage_weight * j0 * areas[faces] * (c == 0) / total_area
        return w

    for v in chosen:
        v = int(v)
        added, after = tour.insertion_costs(np.array([v]))
        tour.insert(v, int(after[0]), float(added[0]))
        counts[seen.indices[seen.indptr[v]:seen.indptr[v + 1]]] += 1
        available[v] = False

    gains = seen @ weights(counts)
    nearby = None
    if rule == "cost-aware" and share_radius_m is not None:
        if not (math.isfinite(share_radius_m) and share_radius_m > 0):
            raise InputError(f"the travel-sharing radius must be positive, not {share_radius_m:g} m")
        nearby = _NearbyUnseen(roadmap, share_radius_m, counts)
    order: list[int] = []
    picked_gain: list[float] = []
    reduction: list[float] = []
    times: list[float] = []
    stop = "no views left"
    base_count = len(chosen)
    total_reduction = 0.0
    # exact-gain state
    if rule == "exact-gain":
        var_cur = np.asarray(variance_fn(counts, None), np.float64)
        j_exact0 = float((areas * var_cur).sum())
        hood = None if influence_radius_m is None else _FaceNeighbourhood(roadmap.face_centroids, influence_radius_m)
        stamp = np.full(m, -1)
        heap = [(-np.inf, v) for v in np.flatnonzero(available)]
        heapq.heapify(heap)
        evaluations = 0

        def affected(v: int) -> np.ndarray | None:
            faces = seen.indices[seen.indptr[v]:seen.indptr[v + 1]]
            return None if hood is None else hood.around(faces)

        def exact_gain(v: int) -> float:
            nonlocal evaluations
            evaluations += 1
            c2 = counts.copy()
            c2[seen.indices[seen.indptr[v]:seen.indptr[v + 1]]] += 1
            faces = affected(v)
            new = np.asarray(variance_fn(c2, faces), np.float64)
            cur = var_cur if faces is None else var_cur[faces]
            a = areas if faces is None else areas[faces]
            return float((a * (cur - new)).sum())

    while True:
        k = len(order)
        if n_views is not None and k >= n_views:
            stop = "number of views"
            break
        if not available.any():
            stop = "no views left"
            break
        if rule == "exact-gain":
            pick, gain = None, 0.0
            if lazy:
                while heap:
                    neg, v = heapq.heappop(heap)
                    if not available[v]:
                        continue
                    if stamp[v] == k:
                        pick, gain = v, -neg
                        break
                    g = exact_gain(v)
                    stamp[v] = k
                    heapq.heappush(heap, (-g, v))
            else:
                cand = np.flatnonzero(available)
                g = np.array([exact_gain(v) for v in cand])
                best = int(np.argmax(g))
                pick, gain = int(cand[best]), float(g[best])
            if pick is None:
                stop = "no views left"
                break
            threshold = (min_gain_fraction or 0.0) * j_exact0
            if gain <= threshold:
                stop = "expected reduction below threshold"
                break
            added, after = tour.insertion_costs(np.array([pick]))
            added_m, after_i = float(added[0]), int(after[0])
        elif rule == "random":
            pick = int(rng.choice(np.flatnonzero(available)))
            gain = float("nan")
            added, after = tour.insertion_costs(np.array([pick]))
            added_m, after_i = float(added[0]), int(after[0])
        elif rule == "cost-aware":
            cand = np.flatnonzero(available)
            added, after = tour.insertion_costs(cand)
            seconds = cost.scan_s + added / cost.speed_m_s
            if nearby is not None:
                seconds = cost.scan_s + added * nearby.share(cand) / cost.speed_m_s
            score = gains[cand] / np.maximum(seconds, 1e-9)
            if budget_s is not None:
                fits = cost.mission_time_s(base_count + k + 1, tour.length + added) <= budget_s + 1e-9
                score = np.where(fits, score, -np.inf)
            best = int(np.argmax(score))
            if not np.isfinite(score[best]):
                stop = "mission-time budget"
                break
            pick, gain, added_m, after_i = int(cand[best]), float(gains[cand[best]]), float(added[best]), int(after[best])
            if gain <= (min_gain_fraction or 0.0) * j0:
                stop = "expected reduction below threshold"
                break
        else:
            masked = np.where(available, gains, -np.inf)
            pick = int(np.argmax(masked))
            gain = float(masked[pick])
            total = float(areas.sum()) if rule == "coverage" else j0
            if gain <= (min_gain_fraction or 0.0) * total:
                stop = "no new area" if rule == "coverage" and not min_gain_fraction else "expected reduction below threshold"
                break
            added, after = tour.insertion_costs(np.array([pick]))
            added_m, after_i = float(added[0]), int(after[0])
        t_new = cost.mission_time_s(base_count + k + 1, tour.length + added_m)
        if budget_s is not None and t_new > budget_s + 1e-9:
            stop = "mission-time budget"
            break
        # commit the pick
        faces = seen.indices[seen.indptr[pick]:seen.indptr[pick + 1]]
        old_w = weights(counts[faces], faces)
        if rule == "cost-aware":  # the sighting model's reduction
            shortcut = float(model.gains(areas, s, counts[faces], faces).sum())
        else:
            shortcut = float((value0[faces] * np.exp(-counts[faces] / alpha) * (1 - shrink)).sum())
        if nearby is not None:
            nearby.seen(faces[counts[faces] == 0])
        counts[faces] += 1
        gains += seen_csc[:, faces] @ (weights(counts[faces], faces) - old_w)
        available[pick] = False
        tour.insert(pick, after_i, added_m)
        if rule == "exact-gain":
            aff = affected(pick)
            if aff is None:
                var_cur = np.asarray(variance_fn(counts, None), np.float64)
            else:
                var_cur[aff] = variance_fn(counts, aff)
            total_reduction = 100.0 * (1 - float((areas * var_cur).sum()) / j_exact0) if j_exact0 > 0 else 0.0
        else:
            total_reduction += 100.0 * shortcut / j0 if j0 > 0 else 0.0
        order.append(pick)
        picked_gain.append(gain)
        reduction.append(total_reduction)
        times.append(t_new)

    ids = [i for i in tour.ids]
    position_of = {v: i for i, v in enumerate(order)}
    tour_order = np.array([position_of[v] for v in ids if v in position_of], np.int64)
    info = {"stop_views": n_views, "stop_budget_s": budget_s, "stop_min_gain_fraction": min_gain_fraction,
            "tour_roadmap_ids": [int(v) for v in ids]}
    if rule == "uncertainty":
        info["variance_floor"] = float(variance_floor)
    if rule == "cost-aware":
        info["share_radius_m"] = share_radius_m
    if rule == "exact-gain":
        info["gain_evaluations"] = int(evaluations) if lazy else None
    return Selection(rule, np.array(order, np.int64), np.array(picked_gain), np.array(reduction), np.array(times),
                     tour_order, tour.length, stop, float(alpha), cost, time.perf_counter() - started, info)


def shortcut_reduction(roadmap: Roadmap, variance: np.ndarray, counts: np.ndarray, view: int, alpha: float) -> float:
    """Expected reduction of J_avg (m^2 x variance) by one more view, by the shortcut."""
    seen = roadmap.seen
    faces = seen.indices[seen.indptr[view]:seen.indptr[view + 1]]
    a = roadmap.face_areas[faces] * variance[faces]
    return float((a * np.exp(-counts[faces] / alpha) * (1 - math.exp(-1 / alpha))).sum())


def fit_alpha(roadmap: Roadmap, variance_fn: VarianceFn, *, runs: int = 3, steps: int = 15, seed: int = 0,
              alpha0: float = 1.0, influence_radius_m: float | None = None,
              bounds: tuple[float, float] = (0.05, 50.0), rounds: int = 2) -> tuple[float, dict]:
    """Fit the shortcut's alpha against exact reductions, as published.

    Each run starts at a random view (seeded) and goes on greedily by the
    uncertainty rule with the current alpha for ``steps`` views; at each step the
    exact reduction of J_avg (from ``variance_fn``) is recorded with the state the
    view was picked in. alpha minimises the squared difference between the
    shortcut's predicted reduction and the exact one over all steps; with the new
    alpha the runs are repeated (``rounds`` times in all). Returns alpha and
    {"alpha", "samples", "rmse", "r2", "at_bound", "history"}; ``at_bound`` says
    alpha hit a bound (e.g. the first sighting removes nearly all the variance, as
    dense measurements do: the shortcut then acts as coverage)."""
    if runs < 1 or steps < 1 or rounds < 1:
        raise InputError("fitting alpha needs at least one run, one step and one round")
    seen = roadmap.seen
    areas = roadmap.face_areas
    n_faces = len(areas)
    counts0 = np.zeros(n_faces, np.int64)
    var0 = np.asarray(variance_fn(counts0, None), np.float64)
    hood = None if influence_radius_m is None else _FaceNeighbourhood(roadmap.face_centroids, influence_radius_m)
    rng = np.random.default_rng(seed)
    starts = rng.choice(roadmap.n_views, size=min(runs, roadmap.n_views), replace=False)
    alpha = float(alpha0)
    history = []
    for _ in range(rounds):
        records: list[tuple[np.ndarray, np.ndarray, float]] = []  # (faces, counts at faces, exact reduction)
        for start in starts:
            sel = select_views(roadmap, "uncertainty", var0, n_views=steps - 1, alpha=alpha, chosen=[int(start)],
                               variance_floor=0.0)  # the published shortcut on the GP's own variance
            sequence = [int(start)] + [int(v) for v in sel.order]
            counts = counts0.copy()
            var_cur = var0.copy()
            for v in sequence:
                faces = seen.indices[seen.indptr[v]:seen.indptr[v + 1]]
                before = counts[faces].copy()
                counts[faces] += 1
                if hood is None:
                    new = np.asarray(variance_fn(counts, None), np.float64)
                    exact = float((areas * (var_cur - new)).sum())
                    var_cur = new
                else:
                    aff = hood.around(faces)
                    new = np.asarray(variance_fn(counts, aff), np.float64)
                    exact = float((areas[aff] * (var_cur[aff] - new)).sum())
                    var_cur[aff] = new
                records.append((faces, before, exact))
        exact = np.array([r[2] for r in records])
        value = [areas[f] * var0[f] for f, _, _ in records]

        def predicted(a: float) -> np.ndarray:
            return np.array([(val * np.exp(-b / a)).sum() * (1 - math.exp(-1 / a))
                             for val, (_, b, _) in zip(value, records)])

        res = minimize_scalar(lambda la: float(((predicted(math.exp(la)) - exact) ** 2).sum()),
                              bounds=(math.log(bounds[0]), math.log(bounds[1])), method="bounded")
        alpha = float(math.exp(res.x))
        pred = predicted(alpha)
        rmse = float(np.sqrt(np.mean((pred - exact) ** 2)))
        ss = float(((exact - exact.mean()) ** 2).sum())
        r2 = 1 - float(((pred - exact) ** 2).sum()) / ss if ss > 0 else float("nan")
        at_bound = alpha <= bounds[0] * 1.01 or alpha >= bounds[1] / 1.01
        history.append({"alpha": alpha, "rmse": rmse, "r2": r2, "samples": len(records), "at_bound": at_bound})
    return alpha, {**history[-1], "history": history}


def plan_views(mesh: TriangleMesh, rule: str, variance: np.ndarray | None = None, *,
               model=None, roadmap_settings=None, roadmap: Roadmap | None = None,
               **select_kwargs) -> tuple[Roadmap, Selection]:
    """Roadmap (built unless given) and selection in one call: what ``hullplanner
    plan`` needs before the tour. ``variance`` per face or per vertex;
    ``select_kwargs`` go to select_views (n_views, budget_s, min_gain_fraction,
    alpha, cost, start_xyz, chosen, exclude, seed, variance_fn, influence_radius_m)."""
    if roadmap is None:
        roadmap = build_roadmap(mesh, model or SonarViewModel(), roadmap_settings or RoadmapSettings())
    elif roadmap.seen.shape[1] != mesh.n_triangles:
        raise InputError(f"the roadmap was built for {roadmap.seen.shape[1]} faces, the mesh has {mesh.n_triangles}")
    values = face_values(mesh, variance) if variance is not None else None
    return roadmap, select_views(roadmap, rule, values, **select_kwargs)
