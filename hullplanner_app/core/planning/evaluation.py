"""Evaluating selection rules (method.md section 6): coverage and reduction against mission time.

For each rule and seed: a roadmap (seeded), a selection up to a mission-time
budget, and at checkpoints along it the simulated measurements of what the views
chosen so far see (points on the seen faces at a density, normals from the mesh),
the GP re-run with them, and

* coverage: percent of the inspectable area (faces that some roadmap view sees:
  a deck above the water or faces inside the hull cannot be seen by any feasible
  view and would cap every rule below 100 %) seen at least once; the percent of
  the whole mesh area is kept too;
* expected reduction: the drop of the summed GP variance at the query points in
  percent of its value before the new measurements. By default the query points
  are the mesh the variance was computed and shown on (face centroids with face
  normals, sampled on large meshes), not the survey points themselves: at its own
  training points the GP variance is already at its noise floor, and with the
  k-nearest local approximation the drop there is within the approximation's noise
  (measured on Nantucket: 40 % of the survey points *rise* when every face gets
  new points). Pass ``query_points`` to measure elsewhere.

Mission time at a checkpoint = scan time x views + tour length / speed, the tour
from ``tour_fn(points) -> (order, length_m)`` (default: core/planning/tsp.py with a
short time limit). Independent runs (rule, seed) are tasks on a
concurrent.futures Executor (a spawn process pool by default; any Executor works, e.g.
``scheduler_executor(ADDRESS)``'s on a dask.distributed cluster, the CLI's --scheduler). Results go to CSV and PNG plots.

A GP predictor is ``predict(train_points, train_normals, query_points,
query_normals) -> variance at the query points`` (a picklable callable for a
process pool).
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from hullplanner_app.core.base.atomic import atomic_write, make_folder
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.mesh_quality import sample_surface
from hullplanner_app.core.planning.roadmap import Roadmap, RoadmapSettings, build_roadmap
from hullplanner_app.core.planning.tsp import solve_tsp
from hullplanner_app.core.planning.view_selection import (DEFAULT_ALPHA, RULES, MissionCost, SightingModel,
                                                          face_values, fit_alpha, select_views)
from hullplanner_app.core.planning.views import SonarViewModel

Predict = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
TourFn = Callable[[np.ndarray], "tuple[np.ndarray, float]"]


# --- measurements, coverage, reduction ---------------------------------------------

class MeasurementPool:
    """Simulated sonar points, drawn (seeded) in layers over the whole mesh at a
    density: a face that k chosen views see contributes its points of the first k
    layers, since every view takes its own measurements of what it sees. The same
    counts give the same points in every checkpoint and rule of a seed."""

    def __init__(self, mesh: TriangleMesh, points_per_m2: float, seed: int = 0):
        if not points_per_m2 > 0:
            raise InputError(f"the measurement density must be positive, not {points_per_m2:g} points/m2")
        self.mesh = mesh
        self.n = int(round(points_per_m2 * float(mesh.face_areas().sum())))
        self.seed = int(seed)
        self.face_normals = mesh.face_normals()
        self.n_faces = mesh.n_triangles
        self.layers: list[tuple[np.ndarray, np.ndarray]] = []

    def _layer(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        while len(self.layers) <= j:
            rng_seed = np.random.SeedSequence([self.seed, len(self.layers)]).generate_state(1)[0]
            self.layers.append(sample_surface(self.mesh, self.n, seed=int(rng_seed)))
        return self.layers[j]

    def measured(self, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points and normals for per-face sighting counts (or a boolean mask: once)."""
        counts = np.asarray(seen).astype(np.int64).ravel()
        if len(counts) != self.n_faces:
            raise InputError(f"the sighting counts have {len(counts)} values for {self.n_faces} faces")
        pts, nrm = [], []
        for j in range(int(counts.max(initial=0))):
            p, f = self._layer(j)
            keep = counts[f] > j
            pts.append(p[keep])
            nrm.append(self.face_normals[f[keep]])
        if not pts:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.vstack(pts), np.vstack(nrm)


def simulate_measurements(mesh: TriangleMesh, seen_faces: np.ndarray, points_per_m2: float,
                          seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points on the seen faces, ``points_per_m2`` per sighting, and their mesh
    normals; ``seen_faces`` is a per-face count or boolean mask."""
    return MeasurementPool(mesh, points_per_m2, seed).measured(seen_faces)


def coverage_pct(face_areas: np.ndarray, seen_faces: np.ndarray, inspectable: np.ndarray | None = None) -> float:
    """Percent of the (inspectable) area seen at least once; masks are per face."""
    area = face_areas if inspectable is None else face_areas * inspectable
    total = float(area.sum())
    return 100.0 * float(area[np.asarray(seen_faces, bool)].sum()) / total if total > 0 else 0.0


def reduction_pct(predict: Predict, prior_points, prior_normals, query_points, query_normals,
                  new_points, new_normals, variance_before: np.ndarray | None = None) -> float:
    """Drop of the summed GP variance at the query points when the new measurements
    join the prior ones, in percent of the variance before."""
    if variance_before is None:
        variance_before = predict(prior_points, prior_normals, query_points, query_normals)
    before = float(np.sum(variance_before))
    if before <= 0:
        return 0.0
    if len(new_points) == 0:
        return 0.0
    after = predict(np.vstack([prior_points, new_points]), np.vstack([prior_normals, new_normals]),
                    query_points, query_normals)
    return 100.0 * (before - float(np.sum(after))) / before


class MeasuredVariance:
    """A variance callable for the exact-gain rule built from a GP predictor: each
    sighting of a face contributes that face's points of one measurement layer, and
    the variance is predicted at the face centroids (with face normals)."""

    def __init__(self, mesh: TriangleMesh, predict: Predict, prior_points, prior_normals,
                 points_per_m2: float, seed: int = 0):
        self.pool = MeasurementPool(mesh, points_per_m2, seed)
        self.predict = predict
        self.prior_points = np.asarray(prior_points, np.float64)
        self.prior_normals = np.asarray(prior_normals, np.float64)
        self.centroids = mesh.vertices[mesh.faces].mean(axis=1)
        self.normals = mesh.face_normals()

    def __call__(self, counts: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        pts, nrm = self.pool.measured(counts)
        q = slice(None) if faces is None else faces
        return np.asarray(self.predict(np.vstack([self.prior_points, pts]), np.vstack([self.prior_normals, nrm]),
                                       self.centroids[q], self.normals[q]), np.float64)


def sighting_model(mesh: TriangleMesh, predict: Predict, prior_points, prior_normals, points_per_m2: float,
                   inspectable: np.ndarray | None = None, seed: int = 0, max_faces: int = 20_000,
                   share_k: int = 16, w_space: float = 1.0) -> SightingModel:
    """The cost-aware rule's gains as the GP predicts them (view_selection.SightingModel).

    The GP runs twice at face centroids: on the prior points, and on the prior
    points plus one layer of simulated measurements (``points_per_m2``) on every
    ``inspectable`` face (default all), which is what seeing everything once adds.
    From the two variances s_0 and s_1:

    * precision per face: 1/s_1 - 1/s_0, what a sighting adds there;
    * first-sighting gain: the drop a_g (s_0 - s_1) at every face g, inspectable or
      not, shared among the ``share_k`` nearest inspectable faces with the GP's own
      spatial kernel exp(-w_space d^2) as weights: the measurements on those faces
      are what lowers g.

    On large meshes the GP runs at a seeded sample of ``max_faces`` faces and every
    face takes the values of its nearest sampled face. The layer is drawn apart
    from the evaluation's measurements (another seed), so the model does not know
    the points it is judged with."""
    from scipy.spatial import cKDTree

    prior_points = np.asarray(prior_points, np.float64).reshape(-1, 3)
    prior_normals = np.asarray(prior_normals, np.float64).reshape(-1, 3)
    n_faces = mesh.n_triangles
    inspectable = np.ones(n_faces, bool) if inspectable is None else np.asarray(inspectable, bool)
    if len(inspectable) != n_faces or not inspectable.any():
        raise InputError("the sighting model needs an inspectable-face mask with at least one face")
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    normals = mesh.face_normals()
    areas = mesh.face_areas()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7919]))
    sample = (np.arange(n_faces) if n_faces <= max_faces
              else np.sort(rng.choice(n_faces, size=max_faces, replace=False)))
    layer_points, layer_faces = sample_surface(mesh, int(round(points_per_m2 * float(areas.sum()))),
                                               seed=int(rng.integers(2 ** 31)))
    keep = inspectable[layer_faces]
    s0 = np.asarray(predict(prior_points, prior_normals, centroids[sample], normals[sample]), np.float64)
    s1 = np.asarray(predict(np.vstack([prior_points, layer_points[keep]]),
                            np.vstack([prior_normals, normals[layer_faces[keep]]]),
                            centroids[sample], normals[sample]), np.float64)
    s1 = np.minimum(s1, s0)  # more data never raises the variance (to round-off)
    tiny = 1e-12
    precision = 1.0 / np.maximum(s1, tiny) - 1.0 / np.maximum(s0, tiny)
    drop = s0 - s1
    if len(sample) < n_faces:
        _, nearest = cKDTree(centroids[sample]).query(centroids)
        precision, drop = precision[nearest], drop[nearest]
    targets = np.flatnonzero(inspectable)
    k = min(share_k, len(targets))
    d, j = cKDTree(centroids[targets]).query(centroids, k=k)
    d, j = d.reshape(n_faces, k), j.reshape(n_faces, k)
    w = np.exp(-w_space * d ** 2)
    w /= w.sum(axis=1, keepdims=True)
    first = np.bincount(targets[j].ravel(), weights=((areas * drop)[:, None] * w).ravel(), minlength=n_faces)
    return SightingModel(first, np.where(inspectable, precision, 0.0))


def fit_alpha_measured(mesh: TriangleMesh, roadmap: Roadmap, predict: Predict, prior_points, prior_normals,
                       points_per_m2: float = 150.0, seed: int = 0, runs: int = 3, steps: int = 12,
                       influence_radius_m: float | None = 2.0) -> tuple[float, dict]:
    """The published fit of the shortcut's alpha (view_selection.fit_alpha) against
    the exact reductions of the GP ``predict`` with simulated measurements
    (MeasuredVariance), each step re-predicting only the faces within
    ``influence_radius_m`` of the view's faces."""
    variance_fn = MeasuredVariance(mesh, predict, prior_points, prior_normals, points_per_m2, seed)
    return fit_alpha(roadmap, variance_fn, runs=runs, steps=steps, seed=seed, influence_radius_m=influence_radius_m)


# --- a simple tour ---------------------------------------------------------------

def tsp_tour(points: np.ndarray, time_limit_s: float = 0.2) -> tuple[np.ndarray, float]:
    """A closed tour through the points by the app's TSP solver (core/planning/tsp.py: fast-tsp
    for ``time_limit_s``; like any time-limited search, not bit-for-bit repeatable).
    Returns (order, length in the points' units)."""
    p = np.asarray(points, np.float64)
    if len(p) <= 1:
        return np.arange(len(p)), 0.0
    tour = solve_tsp(np.linalg.norm(p[:, None] - p[None], axis=2), time_limit_s=time_limit_s)
    return np.asarray(tour.order), float(tour.length)


@dataclass(frozen=True)
class EvaluationSettings:
    """What to evaluate. ``max_mission_s``: each rule's selection budget (the curves'
    time span); ``checkpoints``: points per curve where the GP is re-run;
    ``report_times_s``: mission times for ``reduction_pct_at`` (default: 6 evenly
    spaced up to the budget); ``points_per_m2``: measurement density;
    ``fit_alpha``: fit the uncertainty rule's alpha on the first seed's roadmap
    against the GP's exact reductions first (fit_alpha_measured) and use it instead
    of ``alpha``; ``variance_floor`` and ``share_radius_m``: view_selection.select_views."""

    rules: tuple[str, ...] = RULES
    seeds: tuple[int, ...] = (0, 1, 2)
    max_mission_s: float = 1800.0
    checkpoints: int = 12
    points_per_m2: float = 150.0
    alpha: float = DEFAULT_ALPHA
    fit_alpha: bool = False
    coverage_weight: float = 0.25
    variance_floor: float = 0.01
    share_radius_m: float | None = 4.0
    cost: MissionCost = MissionCost()
    model: SonarViewModel = SonarViewModel()
    roadmap: RoadmapSettings = RoadmapSettings()
    report_times_s: tuple[float, ...] | None = None
    max_query_points: int = 20_000
    influence_radius_m: float | None = None
    start_xyz: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        bad = [r for r in self.rules if r not in RULES]
        if bad:
            raise InputError(f"unknown selection rule {bad[0]!r}; choose among {', '.join(RULES)}")
        if not self.seeds:
            raise InputError("the evaluation needs at least one seed")
        if not self.max_mission_s > 0 or self.checkpoints < 1:
            raise InputError("the mission budget must be positive and there must be at least one checkpoint")

    def times(self) -> list[float]:
        if self.report_times_s is not None:
            return [float(t) for t in self.report_times_s]
        return [round(self.max_mission_s * k / 6, 1) for k in range(1, 7)]


def _tour_time(views: np.ndarray, tour_fn: TourFn, cost: MissionCost, start_xyz) -> float:
    pts = views[:, :3]
    if start_xyz is not None:
        pts = np.vstack([np.asarray(start_xyz, np.float64)[None], pts])
    _, length = tour_fn(pts)
    return cost.mission_time_s(len(views), float(length))


def run_rule(task: dict) -> dict:
    """One (rule, seed) run: a process-pool task (top-level, picklable arguments).

    ``task`` holds mesh, roadmap, rule, seed, variance (per face), predict, prior
    and query points/normals, their variance before, settings and tour_fn."""
    started = time.perf_counter()
    mesh: TriangleMesh = task["mesh"]
    roadmap: Roadmap = task["roadmap"]
    st: EvaluationSettings = task["settings"]
    rule, seed = task["rule"], task["seed"]
    predict = task["predict"]
    tour_fn = task.get("tour_fn") or tsp_tour
    variance_fn = None
    if rule == "exact-gain":
        variance_fn = MeasuredVariance(mesh, predict, task["prior_points"], task["prior_normals"],
                                       st.points_per_m2, seed)
    sel = select_views(roadmap, rule, task["variance"], budget_s=st.max_mission_s, alpha=st.alpha, cost=st.cost,
                       start_xyz=st.start_xyz, seed=seed, variance_fn=variance_fn,
                       influence_radius_m=st.influence_radius_m, coverage_weight=st.coverage_weight,
                       sighting=task.get("sighting"), variance_floor=st.variance_floor,
                       share_radius_m=st.share_radius_m)
    pool = MeasurementPool(mesh, st.points_per_m2, seed)
    areas = mesh.face_areas()
    inspectable = roadmap.counts > 0
    seen = roadmap.seen
    n = len(sel.order)
    # coverage after every pick (cheap), GP at the checkpoints
    seen_mask = np.zeros(mesh.n_triangles, bool)
    cover, cover_total = [], []
    for v in sel.order:
        seen_mask[seen.indices[seen.indptr[v]:seen.indptr[v + 1]]] = True
        cover.append(coverage_pct(areas, seen_mask, inspectable))
        cover_total.append(coverage_pct(areas, seen_mask))
    cover = np.array(cover)
    checks = sorted(set(int(round(x)) for x in np.linspace(1, n, min(st.checkpoints, n)))) if n else []
    rows = [{"rule": rule, "seed": seed, "views": 0, "mission_time_s": 0.0, "coverage_pct": 0.0,
             "coverage_total_pct": 0.0, "reduction_pct": 0.0}]
    for k in checks:
        counts = np.zeros(mesh.n_triangles, np.int64)
        for v in sel.order[:k]:
            counts[seen.indices[seen.indptr[v]:seen.indptr[v + 1]]] += 1
        pts, nrm = pool.measured(counts)
        red = reduction_pct(predict, task["prior_points"], task["prior_normals"], task["query_points"],
                            task["query_normals"], pts, nrm, task["variance_before"])
        rows.append({"rule": rule, "seed": seed, "views": k,
                     "mission_time_s": _tour_time(roadmap.views[sel.order[:k]], tour_fn, st.cost, st.start_xyz),
                     "coverage_pct": float(cover[k - 1]), "coverage_total_pct": float(cover_total[k - 1]),
                     "reduction_pct": red})
    reach = np.flatnonzero(cover >= 99.0)
    t99 = None
    if len(reach):
        k99 = int(reach[0]) + 1
        t99 = _tour_time(roadmap.views[sel.order[:k99]], tour_fn, st.cost, st.start_xyz)
    return {"rule": rule, "seed": seed, "alpha": sel.alpha, "rows": rows, "t99_coverage_s": t99, "views": n,
            "stop_reason": sel.stop_reason, "selection_s": sel.seconds, "seconds": time.perf_counter() - started}


def _build_roadmap_task(task: dict) -> Roadmap:
    return build_roadmap(task["mesh"], task["model"], task["settings"])


def default_executor(max_workers: int | None = None) -> Executor:
    """A process pool with the spawn start method (safe with open3d and a GUI)."""
    workers = max_workers or max(1, min(2, os.cpu_count() or 1))
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


def scheduler_executor(address: str, timeout_s: float = 10.0) -> Executor:
    """A concurrent.futures Executor on a running dask.distributed scheduler at ``address``
    (e.g. ``tcp://10.0.0.5:8786``): ``evaluate``'s tasks (one roadmap per seed, one run
    per rule and seed) then run on that cluster's workers, which need HullPlanner and its
    dependencies installed. Its ``shutdown`` also closes the connection. Raises
    InputError naming the address when the scheduler cannot be reached."""
    try:
        from distributed import Client
        from distributed.cfexecutor import ClientExecutor
    except ImportError:
        raise InputError("--scheduler needs dask.distributed (pip install 'dask[distributed]')") from None

    class _ClusterExecutor(ClientExecutor):
        def shutdown(self, wait=True, **kwargs):
            try:
                super().shutdown(wait=wait, **kwargs)
            finally:
                self._client.close()

    try:
        client = Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise InputError(f"cannot reach the dask scheduler at {address} ({exc})") from None
    # pure=False: every run is its own task (dask would otherwise hash the big arguments to dedupe them)
    return _ClusterExecutor(client, pure=False)


def _interp(rows: list[dict], key: str, t: float) -> float:
    times = np.array([r["mission_time_s"] for r in rows])
    vals = np.array([r[key] for r in rows])
    order = np.argsort(times, kind="stable")
    times, vals = times[order], np.maximum.accumulate(vals[order]) if key.startswith("coverage") else vals[order]
    if t >= times[-1]:
        return float(vals[-1])  # a rule that stopped keeps what it reached
    return float(np.interp(t, times, vals))


def summarise(runs: list[dict], settings: EvaluationSettings) -> dict:
    """Per rule: ``t99_coverage_s`` (mean over seeds; None when a seed never gets
    there), its spread, and ``reduction_pct_at`` {seconds: mean percent} (with
    min and max over seeds)."""
    out: dict = {}
    for rule in settings.rules:
        mine = [r for r in runs if r["rule"] == rule]
        if not mine:
            continue
        t99 = [r["t99_coverage_s"] for r in mine]
        reached = [t for t in t99 if t is not None]
        at = {}
        spread = {}
        for t in settings.times():
            vals = [_interp(r["rows"], "reduction_pct", t) for r in mine]
            at[f"{t:g}"] = round(float(np.mean(vals)), 3)
            spread[f"{t:g}"] = [round(float(np.min(vals)), 3), round(float(np.max(vals)), 3)]
        out[rule] = {
            "t99_coverage_s": round(float(np.mean(reached)), 1) if len(reached) == len(t99) else None,
            "t99_coverage_s_per_seed": [None if t is None else round(float(t), 1) for t in t99],
            "reduction_pct_at": at, "reduction_pct_range_at": spread,
            "final_coverage_pct": round(float(np.mean([r["rows"][-1]["coverage_pct"] for r in mine])), 3),
            "views": [r["views"] for r in mine], "stop_reasons": sorted({r["stop_reason"] for r in mine}),
            "seconds": round(float(sum(r["seconds"] for r in mine)), 2),
        }
    return out


def write_csv(runs: list[dict], path: str | os.PathLike) -> Path:
    fields = ["rule", "seed", "views", "mission_time_s", "coverage_pct", "coverage_total_pct", "reduction_pct"]
    path = Path(path)
    with atomic_write(path, "w") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields, lineterminator="\n")
        writer.writeheader()
        for run in runs:
            for row in run["rows"]:
                writer.writerow({k: (round(row[k], 4) if isinstance(row[k], float) else row[k]) for k in fields})
    return path


def plot_curves(runs: list[dict], settings: EvaluationSettings, folder: str | os.PathLike) -> list[Path]:
    """reduction.png (published Fig. 5) and coverage.png (Fig. 7): mean over seeds
    against mission time, shaded from the lowest to the highest seed."""
    # a bare Figure renders with the Agg canvas and leaves pyplot's backend alone
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    folder = Path(folder)
    grid = np.linspace(0, settings.max_mission_s, 200)
    written = []
    for key, name, label in (("reduction_pct", "reduction.png", "expected uncertainty reduction (%)"),
                             ("coverage_pct", "coverage.png", "coverage of the inspectable area (%)")):
        fig = Figure(figsize=(7, 4.5), dpi=110)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        for rule in settings.rules:
            mine = [r for r in runs if r["rule"] == rule]
            if not mine:
                continue
            curves = np.array([[_interp(r["rows"], key, t) for t in grid] for r in mine])
            line, = ax.plot(grid, curves.mean(axis=0), label=rule)
            if len(mine) > 1:
                ax.fill_between(grid, curves.min(axis=0), curves.max(axis=0), color=line.get_color(), alpha=0.2)
        ax.set_xlabel("mission time (s)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right")
        path = folder / name
        with atomic_write(path, "wb") as handle:
            fig.savefig(handle, format="png")
        written.append(path)
    return written


def evaluate(mesh: TriangleMesh, predict: Predict, prior_points: np.ndarray, prior_normals: np.ndarray,
             variance: np.ndarray | None = None, settings: EvaluationSettings = EvaluationSettings(), *,
             query_points: np.ndarray | None = None, query_normals: np.ndarray | None = None,
             executor: Executor | None = None, tour_fn: TourFn | None = None,
             out_dir: str | os.PathLike | None = None, roadmaps: dict[int, Roadmap] | None = None) -> dict:
    """Run every rule with every seed and summarise.

    ``variance``: the GPIS variance per face or vertex for the shortcut rules (None:
    predicted at the face centroids from the prior points). ``query_points`` and
    ``query_normals``: where the reduction is measured (default: mesh_query_points). ``roadmaps``: a roadmap
    per seed to reuse (else one is built per seed, as tasks). Returns
    {"rules": summarise(...), "runs": [...], "files": [...], "seconds": ...}; with
    ``out_dir`` writes curves.csv, reduction.png, coverage.png and summary.json."""
    started = time.perf_counter()
    folder = None if out_dir is None else make_folder(out_dir)  # before the runs: a bad folder fails at once
    prior_points = np.asarray(prior_points, np.float64).reshape(-1, 3)
    prior_normals = np.asarray(prior_normals, np.float64).reshape(-1, 3)
    if len(prior_points) != len(prior_normals):
        raise InputError("the prior points and their normals differ in number")
    if query_points is None:
        query_points, query_normals = mesh_query_points(mesh, settings.max_query_points)
    elif query_normals is None or len(query_normals) != len(query_points):
        raise InputError("the query points need one normal each")
    variance_before = np.asarray(predict(prior_points, prior_normals, query_points, query_normals), np.float64)
    if variance is None:
        centroids = mesh.vertices[mesh.faces].mean(axis=1)
        variance = predict(prior_points, prior_normals, centroids, mesh.face_normals())
    variance = face_values(mesh, variance)
    own = executor is None
    executor = default_executor() if own else executor
    try:
        roadmaps = dict(roadmaps or {})
        futures = {s: executor.submit(_build_roadmap_task, {"mesh": mesh, "model": settings.model,
                                                            "settings": _with_seed(settings.roadmap, s)})
                   for s in settings.seeds if s not in roadmaps}
        for s, f in futures.items():
            roadmaps[s] = f.result()
        alpha_fit = None
        if settings.fit_alpha and "uncertainty" in settings.rules:  # the only rule alpha defines
            alpha, alpha_fit = fit_alpha_measured(mesh, roadmaps[settings.seeds[0]], predict, prior_points,
                                                  prior_normals, settings.points_per_m2, settings.seeds[0],
                                                  influence_radius_m=settings.influence_radius_m)
            settings = replace(settings, alpha=alpha, fit_alpha=False)
        sighting = None
        if "cost-aware" in settings.rules:  # faces any seed's roadmap sees are inspectable
            inspectable = np.logical_or.reduce([roadmaps[s].counts > 0 for s in settings.seeds])
            sighting = sighting_model(mesh, predict, prior_points, prior_normals, settings.points_per_m2, inspectable)
        base = {"mesh": mesh, "predict": predict, "prior_points": prior_points, "prior_normals": prior_normals,
                "query_points": query_points, "query_normals": query_normals, "variance_before": variance_before,
                "variance": variance, "settings": settings, "tour_fn": tour_fn, "sighting": sighting}
        jobs = [executor.submit(run_rule, {**base, "roadmap": roadmaps[s], "rule": rule, "seed": s})
                for s in settings.seeds for rule in settings.rules]
        runs = [j.result() for j in jobs]
    finally:
        if own:
            executor.shutdown()
    summary = {"rules": summarise(runs, settings), "runs": runs, "alpha": settings.alpha, "alpha_fit": alpha_fit,
               "roadmaps": {str(s): roadmaps[s].summary() for s in settings.seeds}, "files": []}
    if folder is not None:
        files = [write_csv(runs, folder / "curves.csv"), *plot_curves(runs, settings, folder)]
        summary["files"] = [str(p) for p in files]
        with atomic_write(folder / "summary.json", "w") as handle:
            json.dump({"rules": summary["rules"], "roadmaps": summary["roadmaps"], "alpha_fit": alpha_fit,
                       "settings": _settings_dict(settings)}, handle, indent=2)
        summary["files"].append(str(folder / "summary.json"))
    summary["seconds"] = round(time.perf_counter() - started, 2)
    return summary


def mesh_query_points(mesh: TriangleMesh, max_points: int = 20_000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Where the reduction is measured by default: the mesh the variance is shown on
    (face centroids with face normals; an area-weighted seeded sample of at most
    ``max_points`` faces on large meshes)."""
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    normals = mesh.face_normals()
    if mesh.n_triangles <= max_points:
        return centroids, normals
    areas = mesh.face_areas()
    rng = np.random.default_rng(seed)
    pick = rng.choice(mesh.n_triangles, size=max_points, replace=False, p=areas / areas.sum())
    return centroids[pick], normals[pick]


def _with_seed(settings: RoadmapSettings, seed: int) -> RoadmapSettings:
    return replace(settings, seed=int(seed))


def _settings_dict(settings: EvaluationSettings) -> dict:
    d = asdict(settings)
    d["rules"] = list(settings.rules)
    d["seeds"] = list(settings.seeds)
    return d
