"""TSP solvers side by side on TSPLIB instances: fast-tsp against the own iterated local search.

For each instance in benchmarks/tsplib/ (12, up to 442 cities), each budget (0.2 s, the
target's, and 1.9 s, the default budget of the benchmark until now: the CLI's 2 s less a
margin for descheduling) and each of three runs: the gap to the published optimum of
* fast-tsp (PyPI fast-tsp, the default of ``solve_tsp`` with a time limit; no seed: every
  run differs), with how many runs returned the same tour as the first;
* the own search (core/planning/tsp.py, ``method="ils"``, seeds 0, 1, 2), Christofides then
  2-opt + Or-opt + Or-3opt with double-bridge kicks;
* baseline in the same run: the nearest-neighbour tour from a random city improved by
  plain 2-opt (all pairs, first improvement, until no move helps).
The target (issue 15): mean gap <= 0.05 % in <= 0.2 s over the instances. The own
search's one-off kernel compilation (numba) is done first and reported apart.

    .venv/bin/python benchmarks/bench_tsp.py [--quick] [--runs N] [--budgets S,S] [--only NAME,...]

``--quick``: one run per solver at 0.2 s. Writes benchmarks/results/tsp.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np

from hullplanner_app.core.planning.tsp import christofides, ensure_compiled, solve_tsp, tour_length, two_opt_nearest_neighbour
from hullplanner_app.core.planning.tsplib import read_tsplib

TARGET_GAP_PCT = 0.05
TARGET_SECONDS = 0.2
BUDGETS_S = (0.2, 1.9)
SOLVERS = ("fast-tsp", "ils")
HERE = Path(__file__).parent


def _gap(length: float, optimal: int) -> float:
    return 100.0 * (length - optimal) / optimal


def run(budgets, runs: int, only: set[str] | None) -> dict:
    compile_s = ensure_compiled()
    rows = []
    files = sorted(HERE.glob("tsplib/*.tsp"), key=lambda p: read_tsplib(p).dimension)
    for path in files:
        inst = read_tsplib(path)
        if only and inst.name not in only:
            continue
        d = inst.distance_matrix()
        opt = inst.optimal_length
        first_len = tour_length(d, christofides(d))
        rng = np.random.default_rng(0)
        base = two_opt_nearest_neighbour(d, seed_city=int(rng.integers(inst.dimension)))
        row = {"instance": inst.name, "n": inst.dimension, "optimal": opt,
               "christofides_gap_pct": round(_gap(first_len, opt), 3),
               "baseline_gap_pct": round(_gap(base.length, opt), 3), "baseline_s": round(base.seconds, 4)}
        for budget in budgets:
            for solver in SOLVERS:
                gaps, seconds, orders = [], [], []
                for r in range(runs):
                    tour = solve_tsp(d, time_limit_s=budget, seed=r, method=solver)
                    gaps.append(_gap(tour.length, opt))
                    seconds.append(tour.seconds)
                    orders.append(tour.order)
                key = f"{solver}@{budget:g}"
                row[key] = {"mean_gap_pct": round(float(np.mean(gaps)), 4), "worst_gap_pct": round(max(gaps), 4),
                            "worst_s": round(max(seconds), 3),
                            "same_tour_as_first_run": int(sum(np.array_equal(o, orders[0]) for o in orders))}
        rows.append(row)
    summary = {}
    for budget in budgets:
        for solver in SOLVERS:
            key = f"{solver}@{budget:g}"
            mean = float(np.mean([r[key]["mean_gap_pct"] for r in rows]))
            summary[key] = {"mean_gap_pct": round(mean, 4),
                            "worst_gap_pct": round(max(r[key]["worst_gap_pct"] for r in rows), 4),
                            "worst_s": max(r[key]["worst_s"] for r in rows),
                            "optimum_found_runs": int(sum(r[key]["worst_gap_pct"] <= 1e-9 for r in rows)),
                            "meets_target": bool(budget <= TARGET_SECONDS and mean <= TARGET_GAP_PCT)}
    summary["baseline (NN + 2-opt)"] = {"mean_gap_pct": round(float(np.mean([r["baseline_gap_pct"] for r in rows])), 4)}
    return {"budgets_s": list(budgets), "runs": runs, "compile_s": round(compile_s, 3),
            "machine": {"python": platform.python_version(), "processor": platform.machine(),
                        "load_average_at_end": [round(x, 2) for x in os.getloadavg()]},
            "target": {"gap_pct": TARGET_GAP_PCT, "seconds": TARGET_SECONDS},
            "rows": rows, "summary": summary}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one run per solver at 0.2 s")
    parser.add_argument("--runs", type=int, default=3, help="runs (seeds) per solver and budget (default 3)")
    parser.add_argument("--budgets", default=",".join(f"{b:g}" for b in BUDGETS_S), help="seconds per solve")
    parser.add_argument("--only", default="", help="comma-separated instance names")
    args = parser.parse_args()
    budgets = (0.2,) if args.quick else tuple(float(b) for b in args.budgets.split(","))
    result = run(budgets, 1 if args.quick else args.runs, set(filter(None, args.only.split(","))) or None)
    keys = [f"{s}@{b:g}" for b in budgets for s in SOLVERS]
    print(f"gap % to the TSPLIB optimum, mean of {result['runs']} run(s); own search's kernels compiled/loaded in "
          f"{result['compile_s']} s first; load average at the end {result['machine']['load_average_at_end']}")
    print(f"{'instance':10} {'n':>4} {'christof':>8} {'NN+2opt':>8} " + " ".join(f"{k:>14}" for k in keys)
          + "  same tour (fast-tsp)")
    for r in result["rows"]:
        same = " ".join(f"{r[k]['same_tour_as_first_run']}/{result['runs']}" for k in keys if k.startswith("fast"))
        print(f"{r['instance']:10} {r['n']:4d} {r['christofides_gap_pct']:8.2f} {r['baseline_gap_pct']:8.2f} "
              + " ".join(f"{r[k]['mean_gap_pct']:14.3f}" for k in keys) + f"  {same}")
    print()
    print(f"{'solver@budget s':18} {'mean gap %':>10} {'worst gap %':>11} {'worst s':>7} {'optimal on':>10} target "
          f"(mean <= {TARGET_GAP_PCT} % in <= {TARGET_SECONDS} s)")
    for k in keys:
        s = result["summary"][k]
        print(f"{k:18} {s['mean_gap_pct']:10.3f} {s['worst_gap_pct']:11.3f} {s['worst_s']:7.2f} "
              f"{s['optimum_found_runs']:>4d} of {len(result['rows']):<3d} {'met' if s['meets_target'] else '-'}")
    print(f"{'NN + 2-opt':18} {result['summary']['baseline (NN + 2-opt)']['mean_gap_pct']:10.3f}  (baseline)")
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / "tsp.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
