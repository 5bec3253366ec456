"""Mission export: time per format and geodetic accuracy, at the published hull scales.

Missions are built from synthetic closed tours around the Nantucket and Curtiss
sterns' extents (stations on a ring 2 m outside the bounding box, one RRT-like
detour point on every third leg), with 50 and 200 stations. For each, the time
to write and read back every format, and the HTML report with the stern mesh's
outline; baseline in the same run: core.tour.write_tour, the tour JSON the
planner already writes. Accuracy: the largest hull-frame error after a round
trip through the QGC WPL file (latitude/longitude as text), and the gap between
the exact tangent plane and the first-order radius-of-curvature formula at
100 m (what "precise to the millimetre over 100 m" rests on).

    .venv/bin/python benchmarks/bench_export.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np
from timing import best_of

from hullplanner_app.core.mission.export import read_csv, read_qgc_plan, read_qgc_wpl, route, write_csv, write_qgc_plan, \
    write_qgc_wpl
from hullplanner_app.core.base.geodesy import GeoOrigin, meridian_radius_m, prime_vertical_radius_m
from hullplanner_app.core.mission.mission import Mission
from hullplanner_app.core.mission.report import write_report
from hullplanner_app.core.survey.stern import build_stern
from hullplanner_app.core.planning.tour import Tour, write_tour

ORIGIN = GeoOrigin(41.5, -71.3, 0.0, 123.0)


def synthetic_tour(mesh, n: int, seed: int) -> tuple[Tour, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = mesh.vertices.min(0) - 2.0, mesh.vertices.max(0) + 2.0
    angle = np.sort(rng.uniform(0, 2 * math.pi, n))
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    st = np.column_stack([centre[0] + half[0] * np.cos(angle), centre[1] + half[1] * np.sin(angle),
                          rng.uniform(lo[2] + 1.0, -0.5, n)])
    legs = []
    for k in range(n):
        a, b = st[k], st[(k + 1) % n]
        if k % 3 == 0:
            mid = (a + b) / 2 + np.array([0.0, 0.0, -0.5])
            legs.append(np.stack([a, mid, b]))
        else:
            legs.append(np.stack([a, b]))
    lengths = np.array([np.linalg.norm(np.diff(leg, axis=0), axis=1).sum() for leg in legs])
    return Tour(st, np.arange(n), legs, lengths), np.arctan2(centre[1] - st[:, 1], centre[0] - st[:, 0])


def run(preset: str, n: int, folder: Path, repeats: int) -> dict:
    mesh = build_stern(preset)
    tour, headings = synthetic_tour(mesh, n, seed=n)
    mission = Mission.from_tour(tour, headings, origin=ORIGIN, planner_rule="benchmark")
    f = folder / f"{preset}_{n}"
    row = {"preset": preset, "stations": n, "waypoints": len(route(mission)), "mesh_triangles": len(mesh.faces)}
    row["baseline_write_tour_s"] = best_of(lambda: write_tour(f.with_suffix(".tour.json"), tour), repeats)
    row["hauv_write_s"] = best_of(lambda: mission.write(f.with_suffix(".json")), repeats)
    row["hauv_read_s"] = best_of(lambda: Mission.read(f.with_suffix(".json")), repeats)
    row["wpl_write_s"] = best_of(lambda: write_qgc_wpl(mission, f.with_suffix(".waypoints")), repeats)
    row["wpl_read_s"] = best_of(lambda: read_qgc_wpl(f.with_suffix(".waypoints")), repeats)
    row["plan_write_s"] = best_of(lambda: write_qgc_plan(mission, f.with_suffix(".plan")), repeats)
    row["plan_read_s"] = best_of(lambda: read_qgc_plan(f.with_suffix(".plan")), repeats)
    row["csv_write_s"] = best_of(lambda: write_csv(mission, f.with_suffix(".csv")), repeats)
    row["csv_read_s"] = best_of(lambda: read_csv(f.with_suffix(".csv")), repeats)
    row["html_s"] = best_of(lambda: write_report(mission, f.with_suffix(".html"), mesh=mesh), 1)
    row["html_kb"] = round(f.with_suffix(".html").stat().st_size / 1024, 1)
    _, items = read_qgc_wpl(f.with_suffix(".waypoints"))
    back = ORIGIN.geodetic_to_hull([[i.params[4], i.params[5], -i.params[6]] for i in items])
    truth = np.array([p.position_m for p in route(mission)])
    row["wpl_round_trip_error_mm"] = float(np.abs(back - truth).max() * 1000)
    row["hauv_vs_tour_write"] = row["hauv_write_s"] / row["baseline_write_tour_s"]
    return row


def flat_gap_mm(lat_deg: float, distance_m: float = 100.0) -> float:
    """Largest horizontal gap between the exact tangent plane and the first-order
    radius-of-curvature formula over a circle of ``distance_m``."""
    o = GeoOrigin(lat_deg, 0.0)
    m, n = meridian_radius_m(lat_deg), prime_vertical_radius_m(lat_deg)
    a = np.linspace(0, 2 * math.pi, 73)
    en = np.column_stack([distance_m * np.cos(a), distance_m * np.sin(a)])
    exact = o.east_north_to_lat_lon(en)
    flat = np.column_stack([lat_deg + np.degrees(en[:, 1] / m), np.degrees(en[:, 0] / (n * math.cos(math.radians(lat_deg))))])
    d = exact - flat
    return float(np.hypot(np.radians(d[:, 0]) * m, np.radians(d[:, 1]) * n * math.cos(math.radians(lat_deg))).max() * 1000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one size per hull, one repeat")
    args = parser.parse_args()
    sizes = (50,) if args.quick else (50, 200)
    repeats = 1 if args.quick else 3
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in ("nantucket", "curtiss"):
            for n in sizes:
                rows.append(run(preset, n, Path(tmp), repeats))
    cols = ("preset", "stations", "waypoints", "baseline_write_tour_s", "hauv_write_s", "hauv_read_s", "wpl_write_s",
            "wpl_read_s", "plan_write_s", "plan_read_s", "csv_write_s", "csv_read_s", "html_s", "html_kb",
            "wpl_round_trip_error_mm")
    print(" | ".join(cols))
    for r in rows:
        print(" | ".join((f"{r[c]:.2e}" if c.endswith("_mm") else f"{r[c]:.4f}") if isinstance(r[c], float)
                         else str(r[c]) for c in cols))
    gaps = {f"lat_{lat}": round(flat_gap_mm(lat), 3) for lat in (0, 45, 60, 75)}
    print("exact tangent plane vs first-order radii at 100 m (mm):", gaps)
    out = Path(__file__).parent / "results" / "export.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "flat_formula_gap_mm_at_100m": gaps, "quick": args.quick}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
