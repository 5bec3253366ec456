"""The inspection plan in one call: roadmap, view selection, collision-free tour, mission.

method.md section 5: sample feasible views until every face is seen ``redundancy``
times (core/planning/roadmap.py), pick views by a rule until a stop (core/planning/view_selection.py),
visit them on a TSP tour whose blocked legs are replaced by RRT paths
(core/planning/tour.py, core/planning/paths.py), and write the mission the vehicle flies
(core/mission/mission.py). The GUI runs ``plan_job`` in a worker process: OMPL's solve
and open3d hold the GIL.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, fields
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numpy as np

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.jobs import no_emit
from hullplanner_app.core.document import results
from hullplanner_app.core.mission.mission import Mission, Sonar, Vehicle
from hullplanner_app.core.planning.evaluation import EvaluationSettings, evaluate, fit_alpha_measured, sighting_model
from hullplanner_app.core.planning.paths import ClearanceChecker
from hullplanner_app.core.planning.roadmap import RoadmapSettings, build_roadmap, workspace_box
from hullplanner_app.core.planning.tour import plan_tour
from hullplanner_app.core.planning.view_selection import DEFAULT_ALPHA, RULES, MissionCost, face_values, select_views
from hullplanner_app.core.planning.views import SonarViewModel
from hullplanner_app.core.uncertainty.gpis import GPISettings, UncertaintyModel, nearest_face_normals, predict_points


def survey_sonar_defaults(project) -> dict:
    """The planner's sonar view model from the sonar that flew: an imported survey's
    range window (first and last bin) and horizontal field of view, as PlanSettings
    keys; {} for other projects (the published 1-4 m, 30 degrees stay)."""
    survey = getattr(project, "survey", None)
    geometry = survey.meta.get("sonar_geometry") if survey is not None else None
    if not isinstance(geometry, dict):
        return {}
    try:
        return {"min_range_m": float(geometry["range_min_m"]), "max_range_m": float(geometry["range_max_m"]),
                "heading_span_deg": float(geometry["horizontal_fov_deg"])}
    except (KeyError, TypeError, ValueError):
        return {}


@dataclass(frozen=True)
class PlanSettings:
    """Every knob of the plan, with the published defaults (lengths in metres, times in seconds)."""

    rule: str = "uncertainty"
    n_views: int | None = None  # stop after this many views
    budget_s: float | None = None  # stop before the mission would take longer
    min_gain_fraction: float | None = None  # stop when a view adds less than this fraction
    redundancy: int = 3
    clearance_m: float = 1.0
    min_range_m: float = 1.0
    max_range_m: float = 4.0
    heading_span_deg: float = 30.0
    max_incidence_deg: float | None = None
    surface_z_m: float | None = 0.0  # the water surface in the hull frame (None: open water, no surface)
    seafloor_z_m: float | None = None  # the seafloor, if the vehicle must keep above one
    scan_s: float = 5.0
    speed_m_s: float = 0.25
    alpha: float = DEFAULT_ALPHA  # see view_selection.DEFAULT_ALPHA: measured, not the published 1
    fit_alpha: bool = False  # uncertainty rule: fit alpha against the GP's exact reductions (needs the points)
    sighting_points_per_m2: float = 150.0  # measurement density of a sighting (alpha fit, cost-aware model)
    variance_floor: float = 0.01  # uncertainty rule: the GP's noise variance sn^2 (noise_floor); 0 turns it off
    tsp_time_limit_s: float = 10.0  # a ceiling: each solve does a fixed number of kicks (tour.RepeatableSolver)
    rrt_time_limit_s: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise InputError(f"the selection rule must be one of {', '.join(RULES)}, not {self.rule!r}")
        if self.n_views is None and self.budget_s is None and self.min_gain_fraction is None:
            raise InputError("say when to stop: a number of views, a mission-time budget or a gain threshold")
        for name in ("surface_z_m", "seafloor_z_m"):
            value = getattr(self, name)
            if value is not None and not np.isfinite(value):
                raise InputError(f"the {'water surface' if name == 'surface_z_m' else 'seafloor'} level must be "
                                 f"a finite height in metres")
        if self.surface_z_m is not None and self.seafloor_z_m is not None and \
                self.seafloor_z_m >= self.surface_z_m - 1.0:
            raise InputError(f"the seafloor (z = {self.seafloor_z_m:g} m) must lie more than 1 m below the water "
                             f"surface (z = {self.surface_z_m:g} m): the vehicle keeps half a metre from each")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "PlanSettings":
        known = {f.name for f in fields(cls)}
        data = dict(data)
        if "water_surface_z_m" in data:  # the name before the surface level became a setting of the Planner
            data.setdefault("surface_z_m", data.pop("water_surface_z_m"))
        unknown = set(data) - known
        if unknown:
            raise InputError(f"unknown plan settings: {', '.join(sorted(unknown))}")
        return cls(**data)

    def view_model(self):
        import math

        return SonarViewModel(heading_span_rad=math.radians(self.heading_span_deg), min_range_m=self.min_range_m,
                              max_range_m=self.max_range_m,
                              max_incidence_rad=None if self.max_incidence_deg is None
                              else math.radians(self.max_incidence_deg))

    def roadmap_settings(self):
        return RoadmapSettings(redundancy=self.redundancy, clearance_m=self.clearance_m,
                               water_surface_z_m=self.surface_z_m, seafloor_z_m=self.seafloor_z_m, seed=self.seed)


@dataclass
class Plan:
    roadmap: object  # core.roadmap.Roadmap
    selection: object  # core.view_selection.Selection
    tour: object  # core.tour.Tour
    mission: object  # core.mission.Mission
    figures: dict


def plan_mission(mesh: TriangleMesh, variance: np.ndarray | None, settings: PlanSettings,
                 emit: Callable = no_emit, cancel=None, gp_points=None) -> Plan:
    """Roadmap, selection by ``settings.rule``, tour and mission over ``mesh``.

    ``variance`` per vertex or per face (the GP's, core/uncertainty/gpis.py) drives the
    uncertainty rules; None counts every face alike. ``gp_points``: the GP's
    measured points and normals (two (N, 3) arrays), needed for
    ``settings.fit_alpha``; with them the cost-aware rule takes the GP's own
    sighting model (evaluation.sighting_model), without them
    view_selection.SightingModel.from_variance. ``emit("progress", fraction,
    message)`` reports; ``cancel`` (callable or Event) stops the tour search.
    """
    if mesh.n_triangles == 0:
        raise InputError("the mesh has no faces, so there is nothing to inspect")
    if settings.rule in ("uncertainty", "cost-aware", "exact-gain") and variance is None:
        raise InputError(f"the {settings.rule} rule needs the mesh's variance: run the uncertainty step first "
                         "(or choose the coverage or random rule)")
    if settings.rule == "exact-gain":
        raise InputError("the exact-gain rule needs the GP itself; use `hullplanner evaluate` for it")
    if settings.fit_alpha and gp_points is None:
        raise InputError("fitting alpha needs the GP's measured points: give the cloud the variance came from")
    started = time.perf_counter()
    figures: dict = {"rule": settings.rule}
    emit("progress", 0.0, "Sampling feasible views (roadmap)")
    model = settings.view_model()
    road_settings = settings.roadmap_settings()
    roadmap = build_roadmap(mesh, model, road_settings)
    figures["roadmap"] = roadmap.summary()
    emit("progress", 0.4, f"Selecting views ({settings.rule})")
    cost = MissionCost(settings.scan_s, settings.speed_m_s)
    values = face_values(mesh, variance) if variance is not None else None
    alpha, sighting = settings.alpha, None
    if gp_points is not None and settings.rule in ("uncertainty", "cost-aware"):
        points, normals = (np.asarray(a, np.float64).reshape(-1, 3) for a in gp_points)
        if settings.rule == "uncertainty" and settings.fit_alpha:
            emit("progress", 0.3, "Fitting alpha against the GP's exact reductions")
            alpha, fit = fit_alpha_measured(mesh, roadmap, gpis_variance, points, normals,
                                            settings.sighting_points_per_m2, settings.seed)
            figures["alpha_fit"] = fit
        elif settings.rule == "cost-aware":
            emit("progress", 0.3, "The GP's sighting model")
            sighting = sighting_model(mesh, gpis_variance, points, normals, settings.sighting_points_per_m2,
                                      roadmap.counts > 0, settings.seed)
    selection = select_views(roadmap, settings.rule, values, n_views=settings.n_views, budget_s=settings.budget_s,
                             min_gain_fraction=settings.min_gain_fraction, alpha=alpha, cost=cost,
                             seed=settings.seed, sighting=sighting, variance_floor=settings.variance_floor)
    figures["selection"] = selection.summary()
    figures["alpha"] = alpha
    views = selection.views(roadmap)
    if len(views) == 0:
        raise InputError("no view was selected: loosen the stop (more views or a longer budget)")
    emit("progress", 0.55, f"Planning a collision-free tour over {len(views)} stations")
    lo, hi = workspace_box(mesh, model, road_settings)
    checker = ClearanceChecker(mesh, settings.clearance_m, lo, hi,
                               settings.surface_z_m if settings.surface_z_m is not None else np.inf)
    tour = plan_tour(views[:, :3], checker, None, settings.tsp_time_limit_s, settings.rrt_time_limit_s,
                     seed=settings.seed, cancel=cancel)
    figures["tour"] = tour.figures(settings.scan_s, settings.speed_m_s)
    vehicle = Vehicle(speed_m_s=settings.speed_m_s, scan_s=settings.scan_s, clearance_m=settings.clearance_m,
                      sonar=Sonar(heading_sector_deg=settings.heading_span_deg, range_min_m=settings.min_range_m,
                                  range_max_m=settings.max_range_m))
    mission = Mission.from_tour(tour, views[:, 3], vehicle, planner_rule=settings.rule, settings=settings.to_dict(),
                                surface_z_m=0.0 if settings.surface_z_m is None else settings.surface_z_m,
                                seafloor_z_m=settings.seafloor_z_m)
    seen = np.zeros(mesh.n_triangles, bool)
    seen[np.unique(roadmap.seen[selection.order].indices)] = True
    areas = mesh.face_areas()
    inspectable = roadmap.counts > 0
    figures.update({
        "views": int(len(views)),
        "path_length_m": round(float(tour.length_m), 3),
        "mission_time_s": round(float(tour.mission_time_s(settings.scan_s, settings.speed_m_s)), 2),
        "coverage_pct": round(100.0 * float(areas[seen].sum() / max(areas[inspectable].sum(), 1e-12)), 2),
        "coverage_of_mesh_pct": round(100.0 * float(areas[seen].sum() / max(areas.sum(), 1e-12)), 2),
        "expected_reduction_pct": (round(float(selection.expected_reduction_pct[-1]), 2)
                                   if len(selection.expected_reduction_pct) else 0.0),
        "unseeable": roadmap.unseeable_report(),
        "surface_z_m": settings.surface_z_m, "seafloor_z_m": settings.seafloor_z_m,
        "shallowest_station_depth_m": round(float(mission.depth_of(views[:, 2]).min()), 3),
        "deepest_station_depth_m": round(float(mission.depth_of(views[:, 2]).max()), 3),
        "seconds": round(time.perf_counter() - started, 2),
    })
    emit("progress", 1.0, "Done")
    return Plan(roadmap, selection, tour, mission, figures)


def noise_floor(project) -> float:
    """The uncertainty rule's variance floor for a project: the noise variance sn^2 of the
    GP settings its variance was computed with (PlanSettings' default when it has none)."""
    sn = results.uncertainty_settings(project).get("sn")
    try:
        return float(sn) ** 2 if sn is not None and float(sn) > 0 else PlanSettings.variance_floor
    except (TypeError, ValueError):
        return PlanSettings.variance_floor


def gp_inputs(mesh: TriangleMesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The GP's measured points and their normals (the nearest face's) for ``plan_mission(gp_points=...)``."""
    points = np.asarray(points, np.float64)
    return points, nearest_face_normals(mesh, points)


def plan_job(vertices, faces, variance, settings: dict, emit: Callable = no_emit, cancel_event=None,
             details: bool = False, gp_points=None, origin=None, gp_cloud=None):
    """``plan_mission`` for a worker process (core.base.jobs.run_in_process): arrays in,
    the mission's dictionary and the figures out (everything pickles).

    ``gp_points``: (points, normals) of the GP (``gp_inputs``), for the alpha fit and
    the cost-aware rule's sighting model, as in ``plan_mission``.
    ``details``: also return the arrays the Planner panel draws and edits with:
    ``candidate_views`` (the roadmap's views, m x 4), ``seen_indptr`` and
    ``seen_indices`` (CSR: the faces each chosen view sees, in selection order,
    which is the missions' ``view`` index) and ``inspectable`` (faces some
    feasible view sees). ``origin``: the faces' meshing origin (invented faces are
    not inspected, see views.inspection_targets). ``gp_cloud``: the measured points
    alone, in place of ``gp_points``; their normals (a nearest-face search over every
    point, seconds on a full survey) are then found here, in the worker."""
    mesh = TriangleMesh(np.asarray(vertices), np.asarray(faces),
                        face_attributes={} if origin is None else {"origin": np.asarray(origin)})
    if gp_points is None and gp_cloud is not None:
        emit("progress", 0.0, "Finding the measured points' normals")
        gp_points = gp_inputs(mesh, gp_cloud)
    plan = plan_mission(mesh, None if variance is None else np.asarray(variance), PlanSettings.from_dict(settings),
                        emit, cancel_event, gp_points=gp_points)
    if not details:
        return plan.mission.to_dict(), plan.figures
    chosen = plan.roadmap.seen[np.asarray(plan.selection.order, np.int64)]
    arrays = {"candidate_views": np.asarray(plan.roadmap.views, np.float64),
              "seen_indptr": np.asarray(chosen.indptr, np.int64), "seen_indices": np.asarray(chosen.indices, np.int32),
              "inspectable": np.asarray(plan.roadmap.counts > 0)}
    return plan.mission.to_dict(), plan.figures, arrays


COMPARED_RULES = ("coverage", "uncertainty", "random", "cost-aware")


def compare_rules(mesh: TriangleMesh, points: np.ndarray, settings: EvaluationSettings,
                  variance: np.ndarray | None = None, executor=None, out_dir=None,
                  emit: Callable = no_emit) -> dict:
    """The rule comparison ``hullplanner evaluate`` and the Planner panel run: the GP on
    the measured ``points`` (their normals the nearest face's), ``variance`` per vertex
    for the shortcut rules (predicted from the points when None), then
    evaluation.evaluate. The prior GP's warning, if any, is emitted as ("warning",
    sentence) before the comparison runs. Returns evaluate's dict with ``rows`` (every
    run's rows, as results.store_evaluation keeps them)."""
    points = np.asarray(points, np.float64)
    emit("progress", 0.0, "Finding the measured points' normals")
    normals = nearest_face_normals(mesh, points)
    if variance is None:
        emit("progress", 0.05, "Computing the variance")
        prior = UncertaintyModel(mesh, points).predict()
        variance = prior.variance
        if prior.warning:
            emit("warning", prior.warning)
    emit("progress", 0.1, f"Comparing {len(settings.rules)} rules over {settings.max_mission_s:.0f} s of mission")
    result = evaluate(mesh, gpis_variance, points, normals, variance, settings, executor=executor, out_dir=out_dir)
    result["rows"] = [row for run in result["runs"] for row in run["rows"]]
    return result


def compare_job(vertices, faces, gp_cloud, variance, settings: dict, seeds: int = 1, checkpoints: int = 8,
                emit: Callable = no_emit, cancel_event=None) -> dict:
    """``compare_rules`` for the Planner panel's worker process: the published rules on
    this mesh with the GP on the kept points (``gp_cloud``), each selecting up to the
    plan's mission-time budget (``settings``: PlanSettings' dictionary; 900 s without a
    budget). ``variance``: the project's variance per vertex, else predicted here. The
    tasks run one after the other in this process (a worker process may not start a
    pool of its own). Returns the rows, the summary by rule and the settings, as
    results.store_evaluation keeps them."""
    mesh = TriangleMesh(np.asarray(vertices), np.asarray(faces))
    plan = PlanSettings.from_dict(settings)
    budget = plan.budget_s or 900.0
    evaluation = EvaluationSettings(rules=COMPARED_RULES, seeds=tuple(range(int(seeds))), max_mission_s=budget,
                                    checkpoints=int(checkpoints), alpha=plan.alpha, fit_alpha=plan.fit_alpha,
                                    variance_floor=plan.variance_floor, influence_radius_m=2.0)
    with ThreadPoolExecutor(max_workers=1) as executor:
        result = compare_rules(mesh, gp_cloud, evaluation, None if variance is None else np.asarray(variance),
                               executor=executor, emit=emit)
    return {"rows": result["rows"], "rules": result["rules"],
            "settings": {"rules": list(COMPARED_RULES), "seeds": int(seeds), "budget_s": budget,
                         "alpha": result["alpha"], "checkpoints": int(checkpoints)}}


def gpis_variance(train_points, train_normals, query_points, query_normals, settings=None) -> np.ndarray:
    """GPIS posterior variance at the query points (core/uncertainty/gpis.py, fast path): the
    predictor of the evaluation. Module-level, so a process pool can run it."""
    _, variance = predict_points(np.asarray(train_points), np.asarray(train_normals), np.asarray(query_points),
                                 np.asarray(query_normals), settings or GPISettings())
    return variance
