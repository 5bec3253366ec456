"""Fidelity of the final mesh (issue 14): does it stay on the data and say what it invented?

For each geometry the survey is simulated, cleaned as `clean` does (noise removed
by the truth labels, navigation drift corrected), meshed with the true components
and with the automatic partition, and scored against the ground truth on the
faces reconstructed from the points (face_attributes['origin'] == data), in both
directions: truth -> mesh over the truth the sonar saw (mesh_quality.in_sight: near
a measured point and in sight of its sonar, so not surface buried in another part),
mesh -> truth over the reconstructed faces. Also: the fraction of each part's seen area recovered
(within 10 cm), the invented area by kind (caps, welds, filled holes), the area
lying > 10 cm from any true surface and how much of it is labelled invented,
triangles against the budget, seconds.

Baseline in the same run: the earlier method (MeshSettings(closing="box"): every
box cap, one simplification attempt), scored as main scored it then (all faces
within 0.5 m of the data, both directions pooled) and on its reconstructed faces.

Densities: first the CLI's default (1.0: `simulate` with its defaults, then `clean`,
which aligns the passes), then a third of the frames (0.34) as reduced settings for a
busy machine. At 0.34 the frames lie 0.22 to 0.25 m apart, too far for the alignment
(navigation.DriftSettings.max_frame_spacing_m, 0.12 m: `clean` then reports it skipped),
so those rows carry the navigation drift uncorrected.

Geometries: the Nantucket preset; cad-stern, the CAD-like open stern of issue 14
(core/survey/model_sterns.py: 5.5 x 7.4 x 2.7 m, no deck, cut forward, four blades),
surveyed with the fitted pattern `simulate --model open-stern` flies; open-stern,
the Nantucket stern without its deck and forward-cut faces (box pattern); and with
--curtiss the Curtiss preset (slow on a busy machine).

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/bench_fidelity.py [--density 1.0 0.34] [--curtiss]
        [--only nantucket|cad-stern|open-stern|curtiss] [--no-baseline] [--no-auto]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402

from hullplanner_app.core.cleaning.components import auto_partition  # noqa: E402
from hullplanner_app.core.base.errors import InputError  # noqa: E402
from hullplanner_app.core.base.geometry import TriangleMesh  # noqa: E402
from hullplanner_app.core.base.mesh_quality import distance_to, mesh_quality  # noqa: E402
from hullplanner_app.core.base.mesh_quality import invented_mask  # noqa: E402
from hullplanner_app.core.meshing.meshing import MeshSettings, _keep_faces, reconstruct  # noqa: E402
from hullplanner_app.core.survey.navigation import drift_corrected_points  # noqa: E402
from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, SurveyPattern, simulate  # noqa: E402
from hullplanner_app.core.survey.stern import HULL, PRESETS, build_stern  # noqa: E402

TARGETS = {"mean_m": 0.02, "p95_m": 0.06, "recovered": 0.95, "auto_within": 0.10}


def open_stern(preset: str = "nantucket") -> TriangleMesh:
    """The preset stern without its deck (hull faces at the waterline facing up)
    and its forward cut (hull faces at y = length facing forward)."""
    mesh = build_stern(preset)
    length = PRESETS[preset].length
    c = mesh.vertices[mesh.faces].mean(axis=1)
    n = mesh.face_normals()
    hull = mesh.face_attributes["component"] == HULL
    deck = hull & (c[:, 2] > -0.02) & (n[:, 2] > 0.9)
    cut = hull & (c[:, 1] > length - 0.02) & (n[:, 1] > 0.9)
    return _keep_faces(mesh, ~(deck | cut))


def survey(name: str, density: float, seed: int):
    if name == "open-stern":
        truth, pattern = open_stern(), SurveyPattern()  # what `simulate --mesh --layout box` flies
    elif name == "cad-stern":  # the CAD-like open stern of issue 14, surveyed as `simulate --model open-stern`
        from hullplanner_app.core.survey.model_sterns import build_model
        from hullplanner_app.core.survey.simulator import NoiseModel, fitted_pattern

        truth = build_model("open-stern", frame="app")
        pattern = fitted_pattern(truth, SurveyPattern(), noise=NoiseModel())
    else:
        truth, pattern = build_stern(name), PRESET_PATTERNS[name]
    pattern = replace(pattern, frame_spacing_m=pattern.frame_spacing_m / density)
    sim = simulate(truth, pattern=pattern, seed=seed)
    cloud = sim.cloud
    clean = cloud.attributes["truth"] < 200
    skipped = None
    try:  # as `clean` aligns
        moved, _ = drift_corrected_points(cloud, clean)
        aligned = True
    except InputError as exc:  # too sparse to align, or the alignment rejected: `clean` reports it skipped
        moved, aligned, skipped = cloud.points, False, exc.problem
    return (moved[clean], cloud.attributes["sensor"][clean], cloud.attributes["truth"][clean].astype(np.int32),
            dict(sim.ground_truth.component_names), sim.ground_truth,
            {"frame_spacing_m": round(pattern.frame_spacing_m, 3), "aligned": aligned, "align_skipped": skipped})


def _far_from_truth(mesh: TriangleMesh, truth: TriangleMesh) -> tuple[float, float]:
    """Area > 10 cm from any true surface, and the part of it labelled invented."""
    c = mesh.vertices[mesh.faces].mean(axis=1)
    far = distance_to(truth, c) > 0.10
    areas = mesh.face_areas()
    return float(areas[far].sum()), float(areas[far & invented_mask(mesh)].sum())


def run_one(geometry, points, sensor, labels, names, truth, components, closing, auto_cache,
            density: float = 1.0, survey_info: dict | None = None) -> dict:
    if components == "auto":
        if "labels" not in auto_cache:
            started = time.perf_counter()
            lab, nam = auto_partition(points, sensor)
            auto_cache.update(labels=lab.astype(np.int32), names=dict(nam), seconds=time.perf_counter() - started)
        labels, names = auto_cache["labels"], auto_cache["names"]
    timings: dict = {}
    started = time.perf_counter()
    final, parts = reconstruct(points, sensor, labels, names, MeshSettings(closing=closing), timings=timings)
    seconds = time.perf_counter() - started
    q = mesh_quality(final, truth, points, self_intersection=False, measured_sensor=sensor)
    far, far_labelled = _far_from_truth(final, truth)
    row = {"geometry": geometry, "density": density, **(survey_info or {}), "components": components,
           "closing": closing,
           "method": "HullPlanner (closing over the data)" if closing == "data" else "baseline: main's box caps",
           "points": int(len(points)), "parts": sorted(parts), "mesh_s": round(seconds, 1),
           "partition_s": round(auto_cache.get("seconds", 0.0), 1) if components == "auto" else 0.0,
           "area_m2": q["area_m2"], "truth_area_m2": round(float(truth.face_areas().sum()), 2),
           "far_from_truth_m2": round(far, 2), "far_from_truth_labelled_m2": round(far_labelled, 2),
           "stages_s": {k: (round(v, 2) if isinstance(v, float) else v) for k, v in timings.items()}, **q}
    if closing == "box":  # as main scored it: no origins, near-data faces, both directions pooled
        plain = mesh_quality(TriangleMesh(final.vertices, final.faces), truth, points, self_intersection=False)
        row["main_scoring"] = {k: plain[k] for k in ("mean_error_m", "p95_error_m", "truth_to_mesh_mean_m",
                                                     "truth_to_mesh_p95_m", "mesh_to_truth_mean_m",
                                                     "mesh_to_truth_p95_m", "unscored_area_m2")}
    return row


def check_targets(rows: list[dict]) -> None:
    by = {(r["geometry"], r.get("density", 0.34), r["components"], r["closing"]): r for r in rows}
    for r in rows:
        rec = {k: v for k, v in r["recovered_fraction"].items() if k != "overall" and v is not None}
        met = {
            "mean_both_directions": max(r["truth_to_mesh_mean_m"], r["mesh_to_truth_mean_m"]) <= TARGETS["mean_m"],
            "p95_both_directions": max(r["truth_to_mesh_p95_m"], r["mesh_to_truth_p95_m"]) <= TARGETS["p95_m"],
            "every_part_recovered": all(v >= TARGETS["recovered"] for v in rec.values()),
            "invented_reported": "invented_area_m2" in r,
            "budget_reached": bool(r.get("stages_s", {}).get("simplification", {}).get("reached", True)),
        }
        twin = by.get((r["geometry"], r.get("density", 0.34), "truth", r["closing"]))
        if r["components"] == "auto" and twin is not None:
            within = []
            for key in ("mean_error_m", "p95_error_m", "triangles"):
                a, b = r[key], twin[key]
                within.append(abs(a - b) <= TARGETS["auto_within"] * max(abs(b), 1e-9))
            met["auto_within_10pct_of_truth"] = all(within)
        r["targets_met"] = met


def _density(r: dict) -> str:
    if "frame_spacing_m" not in r:
        return f"{r.get('density', 0.34):g}"
    return f"{r['density']:g} ({r['frame_spacing_m']:.3f} m, {'aligned' if r['aligned'] else 'not aligned'})"


def table(rows: list[dict]) -> str:
    head = ("| geometry | density (frames apart, aligned) | components | method | truth→mesh mean / p95 | mesh→truth mean / p95 | main's pooled "
            "mean / p95 | recovered (worst part) | invented m² (cap / weld / hole) | > 10 cm from truth m² "
            "(labelled) | triangles (budget) | s |")
    lines = [head, "|" + " --- |" * 12]
    for r in rows:
        rec = {k: v for k, v in r["recovered_fraction"].items() if k != "overall" and v is not None}
        worst = min(rec, key=rec.get) if rec else "overall"
        inv = r.get("invented_area_m2", {})
        simp = r["stages_s"].get("simplification", {})
        budget = f"{simp.get('target_triangles', 0):,}" + ("" if simp.get("reached", True) else ", not reached")
        main = r.get("main_scoring")
        pooled = f"{100 * main['mean_error_m']:.1f} / {100 * main['p95_error_m']:.1f} cm" if main else ""
        lines.append(
            f"| {r['geometry']} | {_density(r)} | {r['components']} | {r['method']} "
            f"| {100 * r['truth_to_mesh_mean_m']:.1f} / {100 * r['truth_to_mesh_p95_m']:.1f} cm "
            f"| {100 * r['mesh_to_truth_mean_m']:.1f} / {100 * r['mesh_to_truth_p95_m']:.1f} cm | {pooled} "
            f"| {100 * rec.get(worst, r['recovered_fraction']['overall']):.1f} % ({worst}) "
            f"| {inv.get('total', 0):.1f} ({inv.get('cap', 0):.1f} / {inv.get('weld', 0):.2f} / {inv.get('hole', 0):.2f}) "
            f"| {r['far_from_truth_m2']:.1f} ({r['far_from_truth_labelled_m2']:.1f}) "
            f"| {r['triangles']:,} ({budget}) | {r['mesh_s']:.0f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--density", type=float, nargs="+", default=[1.0, 0.34],
                        help="frames per metre relative to the CLI's default, each a set of rows (default: 1.0, "
                             "the user's path, then 0.34, a third of the frames, for a busy machine)")
    parser.add_argument("--curtiss", action="store_true", help="also the Curtiss preset (slow)")
    parser.add_argument("--only", choices=["nantucket", "cad-stern", "open-stern", "curtiss"], action="append",
                        help="only this geometry (repeatable)")
    parser.add_argument("--table", type=Path, nargs="+", metavar="JSON",
                        help="print the table of earlier runs' JSON files (one table) instead of running")
    parser.add_argument("--no-baseline", action="store_true", help="skip main's box caps")
    parser.add_argument("--no-auto", action="store_true", help="skip the automatic components")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "fidelity.json")
    args = parser.parse_args()
    if args.table:
        rows = [r for path in args.table for r in json.loads(path.read_text())]
        check_targets(rows)
        print(table(rows))
        return
    geometries = ["nantucket", "cad-stern", "open-stern"] + (["curtiss"] if args.curtiss else [])
    if args.only:
        geometries = args.only
    seeds = {"nantucket": 21, "cad-stern": 6, "open-stern": 5, "curtiss": 22}
    rows = []
    for density in args.density:
        for geometry in geometries:
            started = time.perf_counter()
            points, sensor, labels, names, truth, info = survey(geometry, density, seeds[geometry])
            print(f"{geometry} at density {density:g} (frames {info['frame_spacing_m']} m apart, "
                  f"{'aligned' if info['aligned'] else 'not aligned: ' + info['align_skipped']}): {len(points):,} cleaned points, "
                  f"simulated in {time.perf_counter() - started:.0f} s", flush=True)
            auto_cache: dict = {}
            for components in ["truth"] + ([] if args.no_auto else ["auto"]):
                for closing in ["data"] + ([] if args.no_baseline else ["box"]):
                    rows.append(run_one(geometry, points, sensor, labels, names, truth, components, closing,
                                        auto_cache, density, info))
                    r = rows[-1]
                    print(f"  {components:5} {closing:4} {r['mesh_s']:.0f} s, {r['triangles']:,} triangles, "
                          f"invented {r.get('invented_area_m2')}", flush=True)
                    args.out.parent.mkdir(parents=True, exist_ok=True)
                    args.out.write_text(json.dumps(rows, indent=2, default=str))
    check_targets(rows)
    print(table(rows))
    for r in rows:
        print(f"{r['geometry']} {r['density']:g} {r['components']} {r['closing']}: targets {r['targets_met']}")
    args.out.write_text(json.dumps(rows, indent=2, default=str))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
