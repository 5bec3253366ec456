"""Tour repair (method.md section 5, "Tour") at SS Curtiss scale.

Stations: points spread uniformly over the Curtiss stern's surface, moved 2 m
out along the face normal (a sonar stand-off inside the 1-4 m window), kept
where they are free (0.5 m clearance, the default workspace box, below the
surface); about 100 and 300 of them, as many as a plan selects.

Rows per size and seed:
- straight-line tour (baseline): the TSP on Euclidean distances, no checks; its
  length is a lower bound, but some of its edges cut through the stern;
- patch only (baseline): that tour with each blocked edge replaced by an RRT
  path, no re-solve (plan_tour with max_rounds=1);
- repair loop (HullPlanner): re-solve with the feasible costs until the tour
  stops changing; the shortest of up to 4 RRT runs per blocked edge (and, as a
  baseline, a single run).
A second table plans blocked edges between near stations on their own, with
one RRTConnect run and with the shortest of four. Every leg of the feasible
tours is re-checked independently (a separate open3d scene, a sample every
centimetre): the least clearance is reported.

    .venv/bin/python benchmarks/bench_paths.py [--quick] [--tsp-time-limit S]

The first row of each size is the tour as `hullplanner tour` and the GUI run it (defaults:
tour.RepeatableSolver, 1 s RRT limit, 4 runs per blocked edge, the checker built in the
time); the rows after it are the baselines and reduced settings. The first row of a run
includes the own TSP search's one-off load (numba's kernels, PyMatching) in its total,
printed apart ("load").
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from hullplanner_app.core.base.mesh_quality import distance_to, sample_surface
from hullplanner_app.core.planning.paths import ClearanceChecker
from hullplanner_app.core.survey.stern import build_stern
from hullplanner_app.core.planning.tour import plan_tour

STANDOFF_M = 2.0
CLEARANCE_M = 0.5


def tsp_solver():
    """The tour loop's default (tour.RepeatableSolver: the own search with a kick count)."""
    from hullplanner_app.core.planning.tour import RepeatableSolver

    return RepeatableSolver(), "tour.RepeatableSolver (default)"


def stations_around(mesh, checker: ClearanceChecker, n: int, seed: int) -> np.ndarray:
    pts, face = sample_surface(mesh, 3 * n, seed=seed)
    st = pts + STANDOFF_M * mesh.face_normals()[face]
    st = st[checker.points_free(st)]
    if len(st) < n:
        raise RuntimeError(f"only {len(st)} free stations of {3 * n} samples")
    return st[:n]


def dense_min_clearance(mesh, legs, spacing_m: float = 0.01) -> float:
    pts = []
    for leg in legs:
        for a, b in zip(leg[:-1], leg[1:]):
            k = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing_m)))
            pts.append(a + np.linspace(0, 1, k + 1)[:, None] * (b - a))
    return float(distance_to(mesh, np.concatenate(pts)).min())


def detours(n_edges: int = 30, seed: int = 3) -> list[dict]:
    """RRT detours alone: blocked edges between near stations (the kind a tour
    uses), each planned with 1 RRTConnect run and with the shortest of 4."""
    from scipy.spatial import cKDTree

    from hullplanner_app.core.planning.paths import plan_path, polyline_length

    mesh = build_stern("curtiss")
    checker = ClearanceChecker(mesh, CLEARANCE_M)
    stations = stations_around(mesh, checker, 300, seed)
    _, near = cKDTree(stations).query(stations, 9)
    pairs = np.unique(np.sort(np.stack([np.repeat(np.arange(len(stations)), 8), near[:, 1:].ravel()], 1), 1), axis=0)
    blocked = pairs[~checker.segments_free(stations[pairs[:, 0]], stations[pairs[:, 1]])][:n_edges]
    rows = []
    for attempts in (1, 4):
        lengths, seconds = [], []
        for i, j in blocked:
            started = time.perf_counter()
            path = plan_path(stations[i], stations[j], checker, 1.0, seed, attempts=attempts)
            seconds.append(time.perf_counter() - started)
            lengths.append(polyline_length(path) / np.linalg.norm(stations[j] - stations[i]))
        rows.append({"preset": "curtiss", "method": f"RRT detour, {attempts} run(s) per edge",
                     "blocked_near_edges": int(len(blocked)), "of_near_edges": int(len(pairs)),
                     "mean_length_over_straight": round(float(np.mean(lengths)), 3),
                     "max_length_over_straight": round(float(np.max(lengths)), 3),
                     "mean_s": round(float(np.mean(seconds)), 3), "max_s": round(float(np.max(seconds)), 3)})
    return rows


def run(sizes=(100, 300), seeds=(1, 2), tsp_time_limit_s: float = 1.0) -> list[dict]:
    mesh = build_stern("curtiss")
    rows = []
    solver_name = tsp_solver()[1]
    for n in sizes:
        for seed in seeds:
            checker = ClearanceChecker(mesh, CLEARANCE_M)
            stations = stations_around(mesh, checker, n, seed)
            base = {"preset": "curtiss", "stations": n, "seed": seed, "tsp_solver": solver_name,
                    "tsp_time_limit_s": tsp_time_limit_s}
            # first: the tour as `hullplanner tour` and the GUI run it, defaults throughout,
            # the checker (its open3d scenes) built in the time
            started = time.perf_counter()
            checker = ClearanceChecker(mesh, CLEARANCE_M)
            tour = plan_tour(stations, checker, None, 1.0, 1.0, 25, seed)
            cli_s = time.perf_counter() - started
            rows.append({**base, "method": "tour as the CLI runs it (defaults)", **tour.figures(),
                         "with_checker_s": round(cli_s, 3), "rrt_legs_in_tour": int(sum(len(g) > 2 for g in tour.legs)),
                         "distance_queries": int(checker.distance_queries),
                         "dense_min_clearance_m": round(dense_min_clearance(mesh, tour.legs), 4),
                         "guaranteed_clearance_m": checker.guaranteed_clearance_m})
            dist = np.linalg.norm(stations[:, None] - stations[None], axis=2)
            solver, solver_name = tsp_solver()
            started = time.perf_counter()
            straight = solver(dist, tsp_time_limit_s, seed)
            straight_s = time.perf_counter() - started
            order = np.asarray(straight.order)
            crossing = int((~checker.segments_free(stations[order], stations[np.roll(order, -1)])).sum())
            rows.append({**base, "method": "straight-line tour (baseline, infeasible)",
                         "length_m": round(float(straight.length), 2), "edges_through_the_stern": crossing,
                         "total_s": round(straight_s, 3)})
            for method, rounds, attempts in (("patch only (baseline, 1 round)", 1, 4),
                                             ("repair loop, 1 RRT run per edge", 25, 1),
                                             ("repair loop (HullPlanner)", 25, 4)):
                checker = ClearanceChecker(mesh, CLEARANCE_M)
                tour = plan_tour(stations, checker, None, tsp_time_limit_s, 1.0, max_rounds=rounds, seed=seed,
                                 rrt_attempts=attempts)
                fig = tour.figures()
                rows.append({**base, "method": method, **fig,
                             "rrt_legs_in_tour": int(sum(len(leg) > 2 for leg in tour.legs)),
                             "distance_queries": int(checker.distance_queries),
                             "detour_vs_straight_pct": round(100 * (tour.length_m / straight.length - 1), 2),
                             "dense_min_clearance_m": round(dense_min_clearance(mesh, tour.legs), 4),
                             "guaranteed_clearance_m": checker.guaranteed_clearance_m})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="100 stations, one seed (a smoke run)")
    parser.add_argument("--tsp-time-limit", type=float, default=1.0, help="seconds per TSP solve (default 1)")
    args = parser.parse_args()
    rows = run((100,), (1,), args.tsp_time_limit) if args.quick else run(tsp_time_limit_s=args.tsp_time_limit)
    print(f"{'n':>4} {'seed':>4} {'method':36} {'length m':>9} {'+%':>6} {'mission s':>9} {'blocked':>7} "
          f"{'rrt legs':>8} {'rounds':>6} {'conv':>4} {'check s':>7} {'rrt s':>6} {'tsp s':>6} {'total s':>7} "
          f"{'min clr':>7}")
    for r in rows:
        if "with_checker_s" in r:
            print(f"{r['stations']:4d} {r['seed']:4d} {r['method'][:36]:36} {r['length_m']:9.2f} {'':>6} "
                  f"{r['mission_time_s']:9.1f} {r['blocked_edges']:7d} {r['rrt_legs_in_tour']:8d} {r['rounds']:6d} "
                  f"{'y' if r['converged'] else 'n':>4} {r['collision_checks_s']:7.2f} {r['rrt_s']:6.2f} "
                  f"{r['tsp_s']:6.2f} {r['total_s']:7.2f} {r['dense_min_clearance_m']:7.3f}  "
                  f"(with the checker's build: {r['with_checker_s']:.2f} s; load {r.get('tsp_load_s', 0.0):.2f} s)")
            continue
        if "mission_time_s" not in r:
            print(f"{r['stations']:4d} {r['seed']:4d} {r['method'][:36]:36} {r['length_m']:9.2f} {'':>6} {'':>9} "
                  f"{r['edges_through_the_stern']:7d} (edges through the stern) {'':>30} {r['total_s']:7.2f}")
            continue
        print(f"{r['stations']:4d} {r['seed']:4d} {r['method'][:36]:36} {r['length_m']:9.2f} "
              f"{r['detour_vs_straight_pct']:6.2f} {r['mission_time_s']:9.1f} {r['blocked_edges']:7d} "
              f"{r['rrt_legs_in_tour']:8d} {r['rounds']:6d} {'y' if r['converged'] else 'n':>4} "
              f"{r['collision_checks_s']:7.2f} {r['rrt_s']:6.2f} {r['tsp_s']:6.2f} {r['total_s']:7.2f} "
              f"{r['dense_min_clearance_m']:7.3f}")
    print(f"TSP solver: {rows[0]['tsp_solver']}; clearance {CLEARANCE_M} m, guaranteed by the checker "
          f"{rows[0]['guaranteed_clearance_m']} m")
    extra = detours()
    for r in extra:
        print(f"{r['method']}: {r['blocked_near_edges']} blocked of {r['of_near_edges']} edges to the 8 nearest "
              f"stations; length / straight mean {r['mean_length_over_straight']}, max "
              f"{r['max_length_over_straight']}; seconds mean {r['mean_s']}, max {r['max_s']}")
    rows += extra
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "paths.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
