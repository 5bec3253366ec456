"""Tour solver (method.md section 5) on TSPLIB instances with published optimal lengths.

For each instance in benchmarks/tsplib/ and each seed: Christofides' length and gap, the
final length and gap after the 2-opt + Or-opt + Or-3opt iterated local search, the
seconds spent and the number of kicks. The time limit is 1.9 s so that the measured wall
time stays within the 2 s target even when the process is descheduled during its last
batch of kicks on a machine shared with other work (that has cost up to 0.08 s). Baseline in
the same run: the nearest-neighbour tour from a random city (by the seed) improved by
plain 2-opt (all pairs, first improvement, until no move helps), compiled with numba too
so that only the method differs. The kernels are compiled before the first instance and
that one-off time is reported separately. An instance meets the target when every seed
is within 1 % of the optimum in at most 2 s of measured wall time.

    .venv/bin/python benchmarks/bench_tsp.py [--time-limit S] [--seeds N] [--only NAME,...]

The machine's load average is recorded with the results, since the kicks per second
(and so the gaps) depend on how much of the two cores the run gets.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from hullplanner_app.core.tsp import christofides, ensure_compiled, solve_tsp, tour_length, two_opt_nearest_neighbour
from hullplanner_app.core.tsplib import read_tsplib

TARGET_GAP_PCT = 1.0
TARGET_SECONDS = 2.0
TIME_LIMIT_S = 1.9
HERE = Path(__file__).parent


def _gap(length: float, optimal: int) -> float:
    return 100.0 * (length - optimal) / optimal


def run(time_limit_s: float, seeds: int, only: set[str] | None) -> dict:
    compile_s = ensure_compiled()
    rows = []
    files = sorted(HERE.glob("tsplib/*.tsp"), key=lambda p: read_tsplib(p).dimension)
    for path in files:
        inst = read_tsplib(path)
        if only and inst.name not in only:
            continue
        d = inst.distance_matrix()
        opt = inst.optimal_length
        started = time.perf_counter()
        first = christofides(d)
        christofides_s = time.perf_counter() - started
        first_len = tour_length(d, first)
        for seed in range(seeds):
            cpu0 = time.process_time()
            tour = solve_tsp(d, time_limit_s=time_limit_s, seed=seed)
            cpu_s = time.process_time() - cpu0
            rng = np.random.default_rng(seed)
            base = two_opt_nearest_neighbour(d, seed_city=int(rng.integers(inst.dimension)))
            rows.append({
                "instance": inst.name, "n": inst.dimension, "edge_weight_type": inst.edge_weight_type,
                "seed": seed, "optimal": opt,
                "christofides_length": first_len, "christofides_gap_pct": round(_gap(first_len, opt), 3),
                "christofides_s": round(christofides_s, 4),
                "length": tour.length, "gap_pct": round(_gap(tour.length, opt), 3),
                "seconds": round(tour.seconds, 3), "cpu_seconds": round(cpu_s, 3), "kicks": tour.iterations,
                "baseline_length": base.length, "baseline_gap_pct": round(_gap(base.length, opt), 3),
                "baseline_s": round(base.seconds, 4),
            })
    summary = {}
    for name in dict.fromkeys(r["instance"] for r in rows):
        rs = [r for r in rows if r["instance"] == name]
        gaps = [r["gap_pct"] for r in rs]
        summary[name] = {
            "n": rs[0]["n"], "optimal": rs[0]["optimal"], "christofides_gap_pct": rs[0]["christofides_gap_pct"],
            "mean_gap_pct": round(float(np.mean(gaps)), 3), "worst_gap_pct": round(float(np.max(gaps)), 3),
            "worst_seconds": max(r["seconds"] for r in rs),
            "baseline_mean_gap_pct": round(float(np.mean([r["baseline_gap_pct"] for r in rs])), 3),
            "meets_target": bool(max(gaps) <= TARGET_GAP_PCT and max(r["seconds"] for r in rs) <= TARGET_SECONDS),
        }
    return {"time_limit_s": time_limit_s, "seeds": seeds, "compile_s": round(compile_s, 3),
            "machine": {"python": platform.python_version(), "processor": platform.machine(),
                        "load_average_at_end": [round(x, 2) for x in os.getloadavg()]},
            "target": {"gap_pct": TARGET_GAP_PCT, "seconds": TARGET_SECONDS},
            "rows": rows, "summary": summary}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=TIME_LIMIT_S, help="seconds per solve (default 1.9)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds per instance (default 3)")
    parser.add_argument("--only", default="", help="comma-separated instance names")
    args = parser.parse_args()
    result = run(args.time_limit, args.seeds, set(filter(None, args.only.split(","))) or None)
    print(f"kernels compiled/loaded in {result['compile_s']} s (once per process, not in the times below); "
          f"time limit {result['time_limit_s']} s; load average at the end {result['machine']['load_average_at_end']}")
    print(f"{'instance':10} {'n':>4} {'type':7} {'seed':>4} {'optimal':>8} {'christof':>8} {'gap%':>6} "
          f"{'final':>8} {'gap%':>6} {'s':>5} {'cpu s':>5} {'kicks':>7} | {'2-opt NN':>8} {'gap%':>6} {'s':>6}")
    for r in result["rows"]:
        print(f"{r['instance']:10} {r['n']:4d} {r['edge_weight_type']:7} {r['seed']:4d} {r['optimal']:8d} "
              f"{r['christofides_length']:8.0f} {r['christofides_gap_pct']:6.2f} {r['length']:8.0f} "
              f"{r['gap_pct']:6.2f} {r['seconds']:5.2f} {r['cpu_seconds']:5.2f} {r['kicks']:7d} | {r['baseline_length']:8.0f} "
              f"{r['baseline_gap_pct']:6.2f} {r['baseline_s']:6.3f}")
    print()
    print(f"{'instance':10} {'n':>4} {'mean gap%':>9} {'worst gap%':>10} {'worst s':>7} {'2-opt NN mean gap%':>18} target")
    for name, s in result["summary"].items():
        print(f"{name:10} {s['n']:4d} {s['mean_gap_pct']:9.2f} {s['worst_gap_pct']:10.2f} {s['worst_seconds']:7.2f} "
              f"{s['baseline_mean_gap_pct']:18.2f} {'met' if s['meets_target'] else 'MISSED'}")
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / "tsp.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
