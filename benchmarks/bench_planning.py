"""Planning (method.md sections 5 and 6) at the published data-set scales, with the real GP.

Inputs per preset (the same as benchmarks/bench_gpis.py): the build_stern truth mesh
decimated with open3d's quadric decimation to the published triangle count
(Nantucket 42,088; Curtiss 214,419), and the surface points of a simulated survey
(preset pattern, seed 21, truth labels < 200) sub-sampled to the published point
count (21,246; 107,712). The variance is core/uncertainty/gpis.py's (fast path, published
settings) at the mesh vertices. So the GP is the real one; the mesh is the decimated
truth, not a reconstruction (a reconstruction takes 3-13 minutes per preset here;
`hullplanner evaluate` runs the same comparison on any mesh and cloud).

Timed, seed 0 (the target: roadmap + selection + tour <= 60 s at Curtiss scale):

* the redundant roadmap (default view model and settings, redundancy 3), with the
  baseline of the same 200 stations' visibility tested against every face;
* the alpha fit of the uncertainty rule against the GP's exact reductions
  (evaluation.fit_alpha_measured: 3 runs of 12 views, 2 rounds);
* the cost-aware rule's GP sighting model (evaluation.sighting_model);
* selection by each rule up to the budget, and its collision-free tour as `plan` runs it
  (planner.plan's checker and tour loop: TSP, straight legs checked, RRT round blocked
  ones; in the planning seconds), with the straight-line TSP alone beside it; the
  uncertainty rule's incremental gains against recomputing every gain every round;
* one exact-gain evaluation with the real GP (the lazy greedy's first round needs
  one per candidate view; its total is extrapolated, not run).

Then the rule comparison (core/planning/evaluation.py with the real GP predictor,
simulated measurements at 150 points/m^2 per sighting, ``--seeds`` seeds):
coverage, uncertainty at the fitted alpha and at alpha 1 (the baseline before
fitting), random and cost-aware, and as baselines the uncertainty rule on the raw
variance (variance_floor 0) and the cost-aware rule without travel sharing
(share_radius_m None), the rules before the variance floor and the sharing; reduction at checkpoints and mission seconds to
99 % coverage per rule. Curves and summaries go to benchmarks/results/planning_<preset>/,
all figures to benchmarks/results/planning.json.

    .venv/bin/python benchmarks/bench_planning.py [--presets nantucket,curtiss] [--seeds 2] [--quick] [--alpha A]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hullplanner_app.core.uncertainty import gpis  # noqa: E402
from hullplanner_app.core.base.geometry import TriangleMesh  # noqa: E402
from hullplanner_app.core.base.mesh_quality import to_open3d  # noqa: E402
from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, simulate  # noqa: E402
from hullplanner_app.core.survey.stern import build_stern  # noqa: E402
from hullplanner_app.core.planning.evaluation import (EvaluationSettings, MeasuredVariance, default_executor,  # noqa: E402
                                             evaluate, fit_alpha_measured, sighting_model, tsp_tour)
from hullplanner_app.core.planning.paths import ClearanceChecker  # noqa: E402
from hullplanner_app.core.planning.planner import PlanSettings, gpis_variance  # noqa: E402
from hullplanner_app.core.planning.roadmap import RoadmapSettings, build_roadmap, workspace_box  # noqa: E402
from hullplanner_app.core.planning.tour import plan_tour  # noqa: E402
from hullplanner_app.core.planning.tsp import ensure_compiled  # noqa: E402

# the published data-set sizes (method.md): the reduced setting this benchmark plans on
PUBLISHED = {"nantucket": {"points": 21_246, "triangles": 42_088},
             "curtiss": {"points": 107_712, "triangles": 214_419}}


def decimated_truth(preset: str, triangles: int) -> tuple[TriangleMesh, TriangleMesh]:
    """The preset's true mesh and a copy decimated to the published triangle count."""
    truth = build_stern(preset)
    o3 = to_open3d(truth)
    if len(truth.faces) < triangles:
        o3 = o3.subdivide_midpoint(1)
    o3 = o3.simplify_quadric_decimation(triangles)
    return truth, TriangleMesh(np.asarray(o3.vertices), np.asarray(o3.triangles))


def survey_points(preset: str, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """``n`` surface points of a simulated preset survey, drawn at random."""
    sim = simulate(build_stern(preset), pattern=PRESET_PATTERNS[preset], seed=seed)
    truth = sim.cloud.attributes["truth"]
    surface = np.flatnonzero(truth < 200)
    pick = np.sort(np.random.default_rng(seed).choice(surface, size=min(n, len(surface)), replace=False))
    return sim.cloud.points[pick], truth[pick], dict(sim.cloud.truth_names)
from hullplanner_app.core.planning.view_selection import MissionCost, face_values, select_views  # noqa: E402
from hullplanner_app.core.planning.views import FaceGrid, VisibilityEngine  # noqa: E402

# budgets past the coverage rule's 99 % (Nantucket ~330 s, Curtiss ~1000 s): the reduction saturates after it
BUDGET_S = {"nantucket": 900.0, "curtiss": 1500.0}
REPORT_S = {"nantucket": (150, 300, 450, 600, 900), "curtiss": (150, 300, 600, 900, 1200, 1500)}
TARGET_PLANNING_S = 60.0
SURVEY_SEED = 21


def _incremental_baseline(roadmap, variance, budget_s, cost, alpha) -> tuple[float, int]:
    """The uncertainty rule recomputing S @ w for all views every round."""
    started = time.perf_counter()
    seen = roadmap.seen.astype(np.float64).tocsr()
    value = roadmap.face_areas * variance
    counts = np.zeros(len(value))
    available = np.ones(roadmap.n_views, bool)
    tour_pts: list[np.ndarray] = []
    length = 0.0
    picks = 0
    while available.any():
        gains = seen @ (value * np.exp(-counts / alpha) * (1 - math.exp(-1 / alpha)))
        gains[~available] = -np.inf
        v = int(np.argmax(gains))
        if gains[v] <= 0:
            break
        p = roadmap.views[v, :3]
        at = len(tour_pts)
        if len(tour_pts) == 1:
            add = 2 * np.linalg.norm(p - tour_pts[0])
        elif tour_pts:
            a = np.array(tour_pts)
            b = np.roll(a, -1, axis=0)
            added = np.linalg.norm(a - p, axis=1) + np.linalg.norm(b - p, axis=1) - np.linalg.norm(b - a, axis=1)
            at = int(np.argmin(added)) + 1
            add = float(added[at - 1])
        else:
            add = 0.0
        if cost.mission_time_s(picks + 1, length + add) > budget_s:
            break
        length += add
        tour_pts.insert(at, p)
        counts[seen.indices[seen.indptr[v]:seen.indptr[v + 1]]] += 1
        available[v] = False
        picks += 1
    return time.perf_counter() - started, picks


def inputs(preset: str) -> dict:
    started = time.perf_counter()
    _, mesh = decimated_truth(preset, PUBLISHED[preset]["triangles"])
    points, _, _ = survey_points(preset, PUBLISHED[preset]["points"], SURVEY_SEED)
    prep_s = time.perf_counter() - started
    t = time.perf_counter()
    normals = gpis.nearest_face_normals(mesh, points)
    variance = gpis.UncertaintyModel(mesh, points, normals).predict().variance
    return {"mesh": mesh, "points": points, "normals": normals, "variance": variance,
            "inputs_s": round(prep_s, 1), "gp_s": round(time.perf_counter() - t, 2)}


def timings(preset: str, data: dict, quick: bool, alpha: float | None = None) -> tuple[dict, dict]:
    """Planning times at seed 0; returns the row and the roadmap for the evaluation."""
    mesh, cost = data["mesh"], MissionCost()
    budget = BUDGET_S[preset]
    row: dict = {"triangles": int(mesh.n_triangles), "points": int(len(data["points"])), "budget_s": budget}
    t = time.perf_counter()
    engine = VisibilityEngine(mesh)
    roadmap = build_roadmap(mesh, settings=RoadmapSettings(seed=0), engine=engine)
    roadmap_s = time.perf_counter() - t
    row["roadmap_s"] = round(roadmap_s, 2)
    row["roadmap"] = roadmap.summary()

    sample = roadmap.views[np.linspace(0, roadmap.n_views - 1, min(200, roadmap.n_views)).astype(int)]
    t = time.perf_counter()
    grid_seen = engine.visible(sample)
    grid_s = time.perf_counter() - t
    brute = VisibilityEngine.__new__(VisibilityEngine)
    brute.__dict__.update(engine.__dict__)
    brute.grid = FaceGrid(engine.centroids, 1e9)
    t = time.perf_counter()
    brute_seen = brute.visible(sample)
    brute_s = time.perf_counter() - t
    assert all(np.array_equal(a, b) for a, b in zip(grid_seen, brute_seen))
    row["visibility_200_views_s"] = {"face grid": round(grid_s, 3), "all faces (baseline)": round(brute_s, 3)}

    if alpha is None:
        t = time.perf_counter()
        alpha, fit = fit_alpha_measured(mesh, roadmap, gpis_variance, data["points"], data["normals"],
                                        runs=2 if quick else 3, steps=6 if quick else 12)
        row["alpha_fit"] = {**{k: v for k, v in fit.items() if k != "history"},
                            "seconds": round(time.perf_counter() - t, 1)}
    else:  # given (from an earlier run's fit): the fit takes 7-13 minutes on the shared machine
        row["alpha_fit"] = {"alpha": alpha, "given": True}
    t = time.perf_counter()
    sighting = sighting_model(mesh, gpis_variance, data["points"], data["normals"], 150.0, roadmap.counts > 0)
    row["sighting_model_s"] = round(time.perf_counter() - t, 2)

    variance = face_values(mesh, data["variance"])
    ensure_compiled()  # numba compiles the tour loop's TSP once per process: not part of any rule's time
    plan_settings = PlanSettings(budget_s=budget)  # its checker and tour settings, as planner.plan uses them
    plan_box = workspace_box(mesh, plan_settings.view_model(), plan_settings.roadmap_settings())
    row["rules"] = {}
    for rule in ("coverage", "uncertainty", "random", "cost-aware"):
        t = time.perf_counter()
        sel = select_views(roadmap, rule, variance, budget_s=budget, cost=cost, alpha=alpha, sighting=sighting)
        select_s = time.perf_counter() - t
        # the collision-free tour as `plan` and the GUI run it (planner.plan: its checker, default solver)
        t = time.perf_counter()
        checker = ClearanceChecker(mesh, plan_settings.clearance_m, *plan_box,
                                   plan_settings.surface_z_m if plan_settings.surface_z_m is not None else np.inf)
        tour = plan_tour(sel.views(roadmap)[:, :3], checker, None, plan_settings.tsp_time_limit_s,
                         plan_settings.rrt_time_limit_s, seed=plan_settings.seed)
        tour_s = time.perf_counter() - t
        # second: the straight-line TSP alone (fast-tsp, 1 s), what this figure timed until issue 15
        t = time.perf_counter()
        _, length = tsp_tour(sel.views(roadmap)[:, :3], time_limit_s=1.0)
        straight_s = time.perf_counter() - t
        extra = row["sighting_model_s"] if rule == "cost-aware" else 0.0
        row["rules"][rule] = {
            "views": int(len(sel.order)), "stop": sel.stop_reason, "select_s": round(select_s, 3),
            "tour_s": round(tour_s, 3), "tour": tour.figures(), "insertion_tour_m": round(sel.tour_length_m, 1),
            "collision_free_tour_m": round(tour.length_m, 1),
            "straight_tsp_s": round(straight_s, 3), "tsp_tour_m": round(length, 1),
            "mission_time_s": round(cost.mission_time_s(len(sel.order), tour.length_m), 1),
            "planning_s": round(roadmap_s + extra + select_s + tour_s, 2),
        }
    # incremental gain updates against recomputing every gain, at alpha 1 (at the fitted alpha nearly
    # every seen face's weight is ~e^-20, and round-off decides among the resulting ties)
    t = time.perf_counter()
    incremental = select_views(roadmap, "uncertainty", variance, budget_s=budget, cost=cost, alpha=1.0,
                               variance_floor=0.0)  # the baseline recomputes on the raw variance
    incremental_s = time.perf_counter() - t
    base_s, base_picks = _incremental_baseline(roadmap, variance, budget, cost, 1.0)
    row["uncertainty_alpha1_select_s"] = {"incremental": round(incremental_s, 3),
                                          "recompute all gains (baseline)": round(base_s, 3)}
    assert base_picks == len(incremental.order), (base_picks, len(incremental.order))

    # one exact-gain evaluation = the GP at the faces within 2 m of a candidate's faces, with its measurements added
    from hullplanner_app.core.planning.view_selection import _FaceNeighbourhood

    variance_fn = MeasuredVariance(mesh, gpis_variance, data["points"], data["normals"], 150.0, 0)
    hood = _FaceNeighbourhood(roadmap.face_centroids, 2.0)
    seen = roadmap.seen
    probes = np.linspace(0, roadmap.n_views - 1, 3).astype(int)
    t = time.perf_counter()
    for v in probes:
        counts = np.zeros(mesh.n_triangles, np.int64)
        faces = seen.indices[seen.indptr[v]:seen.indptr[v + 1]]
        counts[faces] = 1
        variance_fn(counts, hood.around(faces))
    per_eval = (time.perf_counter() - t) / len(probes)
    row["exact_gain"] = {"seconds_per_evaluation": round(per_eval, 2), "candidates": int(roadmap.n_views),
                         "first_round_s_extrapolated": round(per_eval * roadmap.n_views, 0)}
    row["planning_target_met"] = all(row["rules"][r]["planning_s"] <= TARGET_PLANNING_S
                                     for r in ("uncertainty", "cost-aware"))
    return row, {"roadmap": roadmap, "alpha": alpha}


def compare(preset: str, data: dict, roadmap0, alpha: float, seeds: int, quick: bool) -> dict:
    """The rule comparison with the real GP; uncertainty at the fitted alpha and at 1."""
    out = Path(__file__).parent / "results" / f"planning_{preset}"
    budget = BUDGET_S[preset] if not quick else BUDGET_S[preset] / 3
    report = tuple(t for t in REPORT_S[preset] if t <= budget) or (budget,)
    base = EvaluationSettings(rules=("coverage", "uncertainty", "random", "cost-aware"), seeds=tuple(range(seeds)),
                              max_mission_s=budget, checkpoints=4 if quick else 8, alpha=alpha,
                              report_times_s=report, influence_radius_m=2.0)
    executor = default_executor(2)
    try:
        t = time.perf_counter()
        fitted = evaluate(data["mesh"], gpis_variance, data["points"], data["normals"], data["variance"], base,
                          executor=executor, out_dir=out, roadmaps={0: roadmap0})
        fitted_s = time.perf_counter() - t
        t = time.perf_counter()
        alpha1 = evaluate(data["mesh"], gpis_variance, data["points"], data["normals"], data["variance"],
                          replace(base, rules=("uncertainty",), alpha=1.0), executor=executor,
                          roadmaps={0: roadmap0})
        alpha1_s = time.perf_counter() - t
        t = time.perf_counter()  # the rules' inputs before issue 5's tail: raw variance, full travel per view
        before = evaluate(data["mesh"], gpis_variance, data["points"], data["normals"], data["variance"],
                          replace(base, rules=("uncertainty", "cost-aware"), variance_floor=0.0, share_radius_m=None),
                          executor=executor, roadmaps={0: roadmap0})
        before_s = time.perf_counter() - t
    finally:
        executor.shutdown()
    rules = dict(fitted["rules"])
    rules["uncertainty, alpha 1"] = alpha1["rules"]["uncertainty"]
    rules["uncertainty, raw variance (before)"] = before["rules"]["uncertainty"]
    rules["cost-aware, no travel sharing (before)"] = before["rules"]["cost-aware"]
    for q in rules.values():  # one figure for "reduction per mission second": the mean over the report times
        q["mean_reduction_pct"] = round(float(np.mean(list(q["reduction_pct_at"].values()))), 3)
    return {"alpha": alpha, "seeds": seeds, "budget_s": budget, "rules": rules, "files": fitted["files"],
            "seconds": round(fitted_s + alpha1_s + before_s, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default="nantucket,curtiss")
    parser.add_argument("--seeds", type=int, default=2, help="seeds of the rule comparison")
    parser.add_argument("--quick", action="store_true", help="smaller fit, shorter budget, fewer checkpoints")
    parser.add_argument("--alpha", type=float, help="use this alpha instead of fitting it (e.g. an earlier fit's)")
    args = parser.parse_args()
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    path = out / "planning.json"
    for preset in args.presets.split(","):
        data = inputs(preset)
        row, keep = timings(preset, data, args.quick, args.alpha)
        row.update(inputs_s=data["inputs_s"], gp_s=data["gp_s"])
        row["comparison"] = compare(preset, data, keep["roadmap"], keep["alpha"], args.seeds, args.quick)
        results = json.loads(path.read_text()) if path.exists() else {}  # other presets' rows stay
        results = results if isinstance(results, dict) else {}
        results[preset] = row
        path.write_text(json.dumps(results, indent=2))
        print(f"\n{preset}: {row['triangles']:,} triangles, {row['points']:,} points, GP {row['gp_s']} s; "
              f"roadmap {row['roadmap']['views']} views in {row['roadmap_s']} s "
              f"(visibility of 200 views {row['visibility_200_views_s']['face grid']} s, "
              f"every face tested {row['visibility_200_views_s']['all faces (baseline)']} s)")
        fit = row["alpha_fit"]
        fitted = ("given" if fit.get("given") else f"fitted (r2 {fit['r2']:.2f}, {fit['samples']} steps, at bound: "
                  f"{fit['at_bound']}, {fit['seconds']} s)")
        print(f"  alpha {fit['alpha']:.3g} {fitted}; GP sighting model {row['sighting_model_s']} s; "
              f"exact-gain {row['exact_gain']['seconds_per_evaluation']} s per evaluation "
              f"(first round ~{row['exact_gain']['first_round_s_extrapolated']:.0f} s)")
        print(f"  {'rule':12} {'views':>5} {'select s':>8} {'tour s':>7} {'blocked':>7} {'straight TSP s':>14} "
              f"{'mission s':>9} {'planning s':>10}")
        for rule, q in row["rules"].items():
            print(f"  {rule:12} {q['views']:5d} {q['select_s']:8.2f} {q['tour_s']:7.2f} {q['tour']['blocked_edges']:7d} "
                  f"{q['straight_tsp_s']:14.2f} {q['mission_time_s']:9.0f} {q['planning_s']:10.1f}")
        inc = row["uncertainty_alpha1_select_s"]
        print(f"  uncertainty selection at alpha 1: incremental {inc['incremental']} s, recomputing all gains "
              f"(baseline) {inc['recompute all gains (baseline)']} s; "
              f"planning <= {TARGET_PLANNING_S:.0f} s: {'met' if row['planning_target_met'] else 'NOT met'}")
        cmp_ = row["comparison"]
        times = list(next(iter(cmp_["rules"].values()))["reduction_pct_at"])
        print(f"  comparison ({cmp_['seeds']} seeds, budget {cmp_['budget_s']:.0f} s, {cmp_['seconds']} s): "
              f"reduction % at {', '.join(times)} s, their mean; 99 % coverage")
        for rule, q in cmp_["rules"].items():
            red = " ".join(f"{q['reduction_pct_at'][t]:6.2f}" for t in times)
            t99 = "never" if q["t99_coverage_s"] is None else f"{q['t99_coverage_s']:.0f} s"
            print(f"  {rule:38} {red}  {q['mean_reduction_pct']:6.2f}  {t99:>8} {q['t99_coverage_s_per_seed']}")
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
