"""GPIS uncertainty (method.md section 3) at the published data-set scales, k = 100.

Inputs per preset: the build_stern truth mesh decimated (open3d quadric decimation,
after one midpoint subdivision where the truth has fewer triangles) to the published
triangle count, and the surface points of a simulated survey (preset pattern, truth
labels < 200) sub-sampled to the published point count. Rows, all in the same run:

* fast: the grouped local GP (HullPlanner's default), 2 worker threads and 1;
* per-point local, vectorised: the published approximation, batched (the reference
  for the fast path's bound: exact <= fast <= local);
* per-point local, straightforward: a Python loop, one scipy Cholesky per query, run
  on a subset of the queries and extrapolated (said so in the row);
* preview: the coarse live-slider computation, median latency over slider values;
* the propeller / hull ratio of mean normalized variance with and without augmented
  inputs, and J_avg / J_max.

    .venv/bin/python benchmarks/bench_gpis.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial import cKDTree

from hullplanner_app.core.geometry import TriangleMesh
from hullplanner_app.core.gpis import GPISettings, UncertaintyModel, _one_blas_thread, per_component_variance, weighted_inputs
from hullplanner_app.core.mesh_quality import to_open3d
from hullplanner_app.core.simulator import PRESET_PATTERNS, simulate
from hullplanner_app.core.stern import build_stern

PUBLISHED = {"nantucket": {"points": 21_246, "triangles": 42_088, "published_s": 60.0, "target_s": 3.0},
             "curtiss": {"points": 107_712, "triangles": 214_419, "published_s": 180.0, "target_s": 15.0}}
PREVIEW_TARGET_S = 0.3
STRAIGHTFORWARD_QUERIES = 300


def decimated_truth(preset: str, triangles: int) -> tuple[TriangleMesh, TriangleMesh]:
    truth = build_stern(preset)
    o3 = to_open3d(truth)
    if len(truth.faces) < triangles:
        o3 = o3.subdivide_midpoint(1)
    o3 = o3.simplify_quadric_decimation(triangles)
    return truth, TriangleMesh(np.asarray(o3.vertices), np.asarray(o3.triangles))


def survey_points(preset: str, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, dict]:
    sim = simulate(build_stern(preset), pattern=PRESET_PATTERNS[preset], seed=seed)
    truth = sim.cloud.attributes["truth"]
    surface = np.flatnonzero(truth < 200)
    pick = np.sort(np.random.default_rng(seed).choice(surface, size=min(n, len(surface)), replace=False))
    return sim.cloud.points[pick], truth[pick], dict(sim.cloud.truth_names)


def straightforward_local(model: UncertaintyModel, settings: GPISettings, queries: np.ndarray) -> float:
    """Seconds per query of a plain loop: kNN, kernel, Cholesky, solve, one query at a time."""
    train = weighted_inputs(model.points, model.point_normals, settings)
    query = weighted_inputs(model.mesh.vertices[queries], model.vertex_normals[queries], settings)
    tree = cKDTree(train)
    sf2, sn2 = settings.sf ** 2, settings.sn ** 2
    started = time.perf_counter()
    with _one_blas_thread():
        for q in query:
            _, idx = tree.query(q, k=settings.k)
            x = train[idx]
            d = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
            K = sf2 * np.exp(-d) + sn2 * np.eye(len(idx))
            ks = sf2 * np.exp(-((x - q) ** 2).sum(-1))
            f = cho_factor(K, lower=True)
            _ = sf2 - ks @ cho_solve(f, ks)
    return (time.perf_counter() - started) / len(query)


def main_thread_stalls(work) -> dict:
    """How late a 10 ms sleep on the calling thread wakes while ``work`` runs on a
    worker thread (what a GUI thread would feel), and with no work (the machine's
    own noise, as the baseline). Milliseconds."""
    import threading

    def late(until) -> list[float]:
        out = []
        while not until():
            t0 = time.perf_counter()
            time.sleep(0.01)
            out.append(1000 * (time.perf_counter() - t0 - 0.01))
        return out

    done = threading.Event()
    thread = threading.Thread(target=lambda: (work(), done.set()))
    thread.start()
    busy = late(done.is_set)
    thread.join()
    stop = time.perf_counter() + 2.0
    idle = late(lambda: time.perf_counter() > stop)
    return {"max_ms": round(max(busy), 1), "p99_ms": round(float(np.percentile(busy, 99)), 1),
            "idle_max_ms": round(max(idle), 1), "idle_p99_ms": round(float(np.percentile(idle, 99)), 1)}


def run_preset(preset: str, seed: int, quick: bool) -> dict:
    pub = PUBLISHED[preset]
    n_points = pub["points"] // (4 if quick else 1)
    started = time.perf_counter()
    truth, mesh = decimated_truth(preset, pub["triangles"] // (4 if quick else 1))
    points, labels, names = survey_points(preset, n_points, seed)
    setup_s = time.perf_counter() - started
    started = time.perf_counter()
    model = UncertaintyModel(mesh, points)
    model_s = time.perf_counter() - started
    s = GPISettings()
    row = {"preset": preset, "points": int(len(points)), "vertices": int(len(mesh.vertices)),
           "triangles": int(len(mesh.faces)), "k": s.k, "setup_s": round(setup_s, 2),
           "training_normals_s": round(model_s, 3)}

    fast2 = model.predict(s, workers=2)
    fast1 = model.predict(s, workers=1)
    local = model.predict(s, method="local", workers=2)
    row["fast_s"] = round(fast2.seconds, 3)
    row["fast_1_thread_s"] = round(fast1.seconds, 3)
    row["local_vectorised_s"] = round(local.seconds, 3)
    queries = np.random.default_rng(seed).choice(len(mesh.vertices), STRAIGHTFORWARD_QUERIES, replace=False)
    per_query = straightforward_local(model, s, queries)
    row["local_straightforward_s_extrapolated"] = round(per_query * len(mesh.vertices), 2)
    row["local_straightforward_note"] = f"timed on {STRAIGHTFORWARD_QUERIES} queries, extrapolated"
    row["speedup_vs_vectorised_local"] = round(local.seconds / fast2.seconds, 2)
    row["speedup_vs_straightforward"] = round(per_query * len(mesh.vertices) / fast2.seconds, 1)
    row["published_s"] = pub["published_s"]
    row["target_s"] = pub["target_s"]
    row["target_met"] = bool(fast2.seconds <= pub["target_s"])

    # the bound: exact <= fast <= local; measured gap to the per-point local GP
    gap = local.variance - fast2.variance
    row["bound_violations"] = int(np.sum(gap < -1e-9))
    row["variance_gap_to_local"] = {"max": float(gap.max()), "mean": float(gap.mean()),
                                    "mean_relative": float(np.mean(gap / local.variance))}
    row["mean_difference_to_local_max"] = float(np.abs(local.mean - fast2.mean).max())
    row["j_avg"] = fast2.j_avg
    row["j_max"] = fast2.j_max
    row["j_avg_local"] = local.j_avg

    started = time.perf_counter()
    model.prepare_preview()  # as the panel does once, when it builds the model
    row["preview_prepare_s"] = round(time.perf_counter() - started, 3)
    latencies = []
    for w in (0.5, 0.8, 1.25, 2.0, 3.0):
        latencies.append(model.predict(GPISettings(w_space=w), coarse=True).seconds)
    row["preview_s_median"] = round(float(np.median(latencies)), 3)
    row["preview_s_max"] = round(float(np.max(latencies)), 3)
    row["preview_target_met"] = bool(np.median(latencies) <= PREVIEW_TARGET_S)

    stalls = [main_thread_stalls(lambda: model.predict(s)) for _ in range(3)]
    row["gui_thread_stall"] = {key: float(np.median([st[key] for st in stalls])) for key in stalls[0]}
    row["gui_thread_stall"]["note"] = "median over 3 full runs"

    ratios = {}
    for augmented in (True, False):
        res = fast2 if augmented else model.predict(GPISettings(augmented=False))
        comp = per_component_variance(mesh.vertices, res.variance_normalized, points, labels, names)
        ratios["augmented" if augmented else "spatial_only"] = {
            "per_component": {k: round(v, 4) for k, v in comp.items()},
            "propeller_over_hull": round(comp["propeller"] / comp["hull"], 2)}
    row["normalized_variance"] = ratios
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a quarter of the published sizes (a smoke run)")
    parser.add_argument("--preset", choices=sorted(PUBLISHED), action="append", help="only these presets")
    args = parser.parse_args()
    rows = [run_preset(p, seed, args.quick) for seed, p in enumerate(args.preset or ["nantucket", "curtiss"], 1)]
    print(f"{'preset':10} {'points':>8} {'verts':>8} {'fast s':>7} {'1 thr':>7} {'local s':>8} {'loop s*':>8} "
          f"{'target':>6} {'preview':>8} {'viol':>5} {'gap rel':>8} {'prop/hull aug':>13} {'xyz':>5}")
    for r in rows:
        nv = r["normalized_variance"]
        print(f"{r['preset']:10} {r['points']:8d} {r['vertices']:8d} {r['fast_s']:7.2f} {r['fast_1_thread_s']:7.2f} "
              f"{r['local_vectorised_s']:8.2f} {r['local_straightforward_s_extrapolated']:8.1f} "
              f"{'met' if r['target_met'] else 'MISS':>6} {r['preview_s_median']:8.3f} {r['bound_violations']:5d} "
              f"{r['variance_gap_to_local']['mean_relative']:8.3f} {nv['augmented']['propeller_over_hull']:13.2f} "
              f"{nv['spatial_only']['propeller_over_hull']:5.2f}")
    print("* straightforward per-point loop timed on", STRAIGHTFORWARD_QUERIES, "queries and extrapolated")
    for r in rows:
        print(f"{r['preset']}: per component (augmented) {r['normalized_variance']['augmented']['per_component']}, "
              f"J_avg {r['j_avg']:.4g}, J_max {r['j_max']:.4g}, preview max {r['preview_s_max']} s, "
              f"calling-thread stall during a full run {r['gui_thread_stall']}, "
              f"variance gap to local {r['variance_gap_to_local']}, mean difference max "
              f"{r['mean_difference_to_local_max']:.3g}")
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / ("gpis_quick.json" if args.quick else "gpis.json")).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
