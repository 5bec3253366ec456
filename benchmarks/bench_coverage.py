"""How densely a simulated survey covers its hull: presets against CAD-like open sterns.

For every geometry: surface points per square metre of surveyable true surface (every
face an AUV can see: all but a preset's deck and forward cap) and the percent of that
surface within 5 cm of a surface point, overall and per part. The baseline in the same
run is the pattern `simulate --mesh` flew before (circuits around the bounding box,
open towards +y, 7.4 cm between frames: ``layout="box"``); the presets fly their own
calibrated pattern, which is the density target. The open stern is surveyed as its file
is (x forward, the CAD frame) and in the app's frame (y forward).

    .venv/bin/python benchmarks/bench_coverage.py [--quick] [--models open-stern,...]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from hullplanner_app.core.survey.model_sterns import build_model
from hullplanner_app.core.survey.simulator import (PILOT_FRAME_FACTOR, PRESET_PATTERNS, NoiseModel, SurveyPattern,
                                            fitted_pattern, simulate, survey_coverage)
from hullplanner_app.core.survey.stern import build_stern


def _row(geometry: str, pattern_name: str, mesh, pattern, seconds_fit: float = 0.0) -> dict:
    started = time.perf_counter()
    result = simulate(mesh, pattern=pattern, noise=NoiseModel(), seed=0)
    seconds = time.perf_counter() - started
    cov = survey_coverage(result)
    return {"geometry": geometry, "pattern": pattern_name, "frames": int(result.survey.n_frames),
            "frame_spacing_m": round(pattern.frame_spacing_m, 4), "surface_points": cov["surface_points"],
            "surveyable_area_m2": cov["surveyable_area_m2"], "points_per_m2": cov["points_per_m2"],
            "area_within_5cm_pct": cov["area_within_pct"],
            "per_component_within_5cm_pct": {k: v["area_within_pct"] for k, v in cov["per_component"].items()},
            "survey_time_s": result.figures["survey_time_s"], "seconds": round(seconds + seconds_fit, 1)}


def run(quick: bool = False, models: list[str] | None = None, curtiss: bool = False) -> list[dict]:
    factor = 4 if quick else 1
    rows = []
    presets = ["nantucket"] + (["curtiss"] if curtiss else [])
    for preset in presets:
        pattern = PRESET_PATTERNS[preset]
        rows.append(_row(preset, "preset (target)", build_stern(preset),
                         replace(pattern, frame_spacing_m=factor * pattern.frame_spacing_m)))
    target = rows[0]["points_per_m2"]
    geometries = []
    for name in models or ["open-stern", "separate-blades"]:
        geometries.append((f"{name} (x forward)", build_model(name)))
    geometries.append(("open-stern (app frame)", build_model("open-stern", frame="app")))
    geometries.append(("nantucket", build_stern("nantucket")))
    for label, mesh in geometries:
        if label != "nantucket":
            rows.append(_row(label, "box (before)", mesh, SurveyPattern(frame_spacing_m=factor * 0.074)))
        started = time.perf_counter()
        # the path of `simulate --mesh`: a pilot survey aimed at the Nantucket preset's density
        # (measured by its own pilot); --quick aims at the quick preset row instead
        pattern = fitted_pattern(mesh, SurveyPattern(frame_spacing_m=factor * 0.074),
                                 target_points_per_m2=target if quick else None)
        rows.append(_row(label, "fitted (after)", mesh, pattern, time.perf_counter() - started))
    for r in rows:
        r["density_vs_target"] = round(r["points_per_m2"] / target, 2)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a frame in four everywhere (a smoke run)")
    parser.add_argument("--models", help="comma-separated models of core/survey/model_sterns.py (default: open-stern, "
                                         "separate-blades)")
    parser.add_argument("--curtiss", action="store_true", help="add the Curtiss preset's row (slow)")
    args = parser.parse_args()
    rows = run(args.quick, args.models.split(",") if args.models else None, args.curtiss)
    print("| geometry | pattern | frames | frame spacing | surface points | area m² | points/m² | vs target "
          "| area within 5 cm | per part within 5 cm | seconds |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        parts = ", ".join(f"{k} {v:.0f}" for k, v in r["per_component_within_5cm_pct"].items())
        print(f"| {r['geometry']} | {r['pattern']} | {r['frames']:,} | {100 * r['frame_spacing_m']:.1f} cm "
              f"| {r['surface_points']:,} | {r['surveyable_area_m2']:.1f} | {r['points_per_m2']:,.0f} "
              f"| {r['density_vs_target']:.2f} | {r['area_within_5cm_pct']:.1f} % | {parts} | {r['seconds']} |")
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "coverage.json").write_text(json.dumps({"pilot_frame_factor": PILOT_FRAME_FACTOR, "quick": args.quick,
                                                   "rows": rows}, indent=2))
    print(f"wrote {out / 'coverage.json'}")


if __name__ == "__main__":
    main()
