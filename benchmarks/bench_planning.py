"""Planning (method.md section 5) at the published data-set scales: roadmap, selection, tour.

For each preset the stern is built and decimated with open3d's quadric decimation
to the published triangle count (Nantucket 42,088; Curtiss 214,419, built at resolution 1.7
first since the Curtiss preset has 177,876), then timed:

* the redundant roadmap (default view model and settings, redundancy 3);
* selection by each rule up to a mission-time budget (coverage, uncertainty,
  random, cost-aware; exact-gain on a capped number of views, see below);
* a tour over the chosen views (nearest neighbour + 2-opt from core/evaluation.py,
  the stand-in until core/tsp.py is merged) and the mission time from it;
* "planning" = roadmap + selection + tour for the uncertainty and cost-aware rules:
  the target is <= 60 s at Curtiss scale.

Baselines in the same run: visibility of 200 stations with the face grid against
every face tested per station (one cell), and the uncertainty rule with its
incremental gain updates against recomputing every view's gain every round.

The variance is a stand-in until core/gpis.py is merged: 1 - exp(-d^2 / 0.25 m^2),
d the distance from a face centroid to the nearest of a sparse set of simulated
survey points (the published point counts), so that faces far from data are
uncertain. The exact-gain rule uses a local variance stand-in (a face's variance
shrinks with its own sightings and those in its 0.5 m cell); only its cost is
measured here.

    .venv/bin/python benchmarks/bench_planning.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from hullplanner_app.core.evaluation import tsp_tour
from hullplanner_app.core.geometry import TriangleMesh
from hullplanner_app.core.mesh_quality import sample_surface, to_open3d
from hullplanner_app.core.roadmap import RoadmapSettings, build_roadmap
from hullplanner_app.core.stern import PRESETS, build_stern
from hullplanner_app.core.view_selection import MissionCost, select_views
from hullplanner_app.core.views import FaceGrid, VisibilityEngine

SIZES = {"nantucket": (42_088, 21_246, 1.0), "curtiss": (214_419, 107_712, 1.7)}
BUDGET_S = {"nantucket": 1500.0, "curtiss": 4000.0}
TARGET_PLANNING_S = 60.0


def decimated_stern(preset: str) -> TriangleMesh:
    triangles, _, resolution = SIZES[preset]
    mesh = build_stern(PRESETS[preset].scaled(resolution=resolution))
    o3d_mesh = to_open3d(mesh).simplify_quadric_decimation(triangles)
    return TriangleMesh(np.asarray(o3d_mesh.vertices), np.asarray(o3d_mesh.triangles))


def stand_in_variance(mesh: TriangleMesh, n_points: int, seed: int) -> np.ndarray:
    points, _ = sample_surface(mesh, n_points // 4, seed=seed)  # a sparse survey: a quarter of the points
    d, _ = cKDTree(points).query(mesh.vertices[mesh.faces].mean(axis=1))
    return 1.0 - np.exp(-(d ** 2) / 0.25)


def _incremental_baseline(roadmap, variance, budget_s, cost, alpha=1.0) -> tuple[float, int]:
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


def run_preset(preset: str, quick: bool = False, seed: int = 0) -> dict:
    triangles, n_points, _ = SIZES[preset]
    started = time.perf_counter()
    mesh = decimated_stern(preset)
    build_s = time.perf_counter() - started
    variance = stand_in_variance(mesh, n_points, seed)
    cost = MissionCost()
    settings = RoadmapSettings(seed=seed, max_samples=40_000 if quick else 200_000)
    row: dict = {"preset": preset, "triangles": int(mesh.n_triangles), "mesh_build_s": round(build_s, 2)}

    t = time.perf_counter()
    engine = VisibilityEngine(mesh)
    engine_s = time.perf_counter() - t
    t = time.perf_counter()
    roadmap = build_roadmap(mesh, settings=settings, engine=engine)
    roadmap_s = time.perf_counter() - t + engine_s
    row["roadmap_s"] = round(roadmap_s, 2)
    row["roadmap"] = roadmap.summary()

    # baseline: the same 200 stations, every face tested per station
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
    row["visibility_200_views_s"] = {"face grid": round(grid_s, 3), "all faces (baseline)": round(brute_s, 3),
                                     "speedup": round(brute_s / grid_s, 2)}

    budget = BUDGET_S[preset]
    row["budget_s"] = budget
    row["rules"] = {}
    for rule in ("coverage", "uncertainty", "random", "cost-aware"):
        t = time.perf_counter()
        sel = select_views(roadmap, rule, variance, budget_s=budget, cost=cost, seed=seed)
        select_s = time.perf_counter() - t
        t = time.perf_counter()
        _, length = tsp_tour(sel.views(roadmap)[:, :3])
        tour_s = time.perf_counter() - t
        row["rules"][rule] = {
            "views": int(len(sel.order)), "stop": sel.stop_reason, "select_s": round(select_s, 3),
            "tour_s": round(tour_s, 3), "insertion_tour_m": round(sel.tour_length_m, 1), "two_opt_tour_m": round(length, 1),
            "mission_time_s": round(cost.mission_time_s(len(sel.order), length), 1),
            "expected_reduction_pct": round(float(sel.expected_reduction_pct[-1]), 2) if len(sel.order) else 0.0,
            "planning_s": round(roadmap_s + select_s + tour_s, 2),
        }
    base_s, base_picks = _incremental_baseline(roadmap, variance, budget, cost)
    row["uncertainty_recompute_all_gains_baseline_s"] = round(base_s, 3)
    assert base_picks == row["rules"]["uncertainty"]["views"], (base_picks, row["rules"]["uncertainty"]["views"])

    # exact-gain: a local variance stand-in (each sighting of a face shrinks its variance, and
    # sightings within its 0.5 m cell shrink it a little too), lazy greedy with local updates
    key = np.floor((roadmap.face_centroids - roadmap.face_centroids.min(axis=0)) / 0.5).astype(np.int64)
    _, cell = np.unique(key, axis=0, return_inverse=True)
    cell = cell.ravel()
    per_cell = np.bincount(cell).astype(np.float64)

    def local_variance(counts, faces=None):
        near = np.bincount(cell, weights=counts, minlength=len(per_cell)) / per_cell
        q = slice(None) if faces is None else faces
        return variance[q] / (1.0 + counts[q] + 0.5 * near[cell[q]])

    n_exact = 10 if quick else 25
    t = time.perf_counter()
    sel = select_views(roadmap, "exact-gain", variance, n_views=n_exact, variance_fn=local_variance,
                       influence_radius_m=0.5)
    row["exact_gain"] = {"views": int(len(sel.order)), "select_s": round(time.perf_counter() - t, 2),
                         "gain_evaluations": sel.info["gain_evaluations"], "candidates": int(roadmap.n_views)}
    row["planning_target_met"] = all(row["rules"][r]["planning_s"] <= TARGET_PLANNING_S
                                     for r in ("uncertainty", "cost-aware"))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sample budget and exact-gain run")
    parser.add_argument("--presets", default="nantucket,curtiss")
    args = parser.parse_args()
    rows = [run_preset(p, args.quick) for p in args.presets.split(",")]
    print(f"{'preset':10} {'tris':>8} {'views':>6} {'unseen m2':>9} {'roadmap s':>9} {'vis grid/all s':>15} "
          f"{'rule':12} {'views':>5} {'select s':>8} {'tour s':>7} {'mission s':>9} {'red %':>6} {'plan s':>7}")
    for r in rows:
        vis = r["visibility_200_views_s"]
        head = (f"{r['preset']:10} {r['triangles']:8d} {r['roadmap']['views']:6d} "
                f"{r['roadmap']['unseeable']['area_m2']:9.1f} {r['roadmap_s']:9.1f} "
                f"{vis['face grid']:6.2f}/{vis['all faces (baseline)']:6.2f}  ")
        for i, (rule, q) in enumerate(r["rules"].items()):
            print((head if i == 0 else " " * len(head))
                  + f"{rule:12} {q['views']:5d} {q['select_s']:8.2f} {q['tour_s']:7.2f} {q['mission_time_s']:9.0f} "
                  f"{q['expected_reduction_pct']:6.1f} {q['planning_s']:7.1f}")
        print(f"{'':10} uncertainty rule recomputing all gains (baseline): {r['uncertainty_recompute_all_gains_baseline_s']:.2f} s; "
              f"exact-gain {r['exact_gain']['views']} views in {r['exact_gain']['select_s']:.1f} s "
              f"({r['exact_gain']['gain_evaluations']} evaluations, {r['exact_gain']['candidates']} candidates); "
              f"planning <= {TARGET_PLANNING_S:.0f} s: {'met' if r['planning_target_met'] else 'NOT met'}")
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "planning.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
