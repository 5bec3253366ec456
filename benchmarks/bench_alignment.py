"""Navigation drift alignment (`clean`'s Align step) against the true poses: does it bring the points to the hull?

For each geometry the survey is simulated as `simulate` flies it with its defaults
(density 1.0), once with the default navigation drift and once with none, and its
surface points (the truth labels) are aligned as `clean` aligns them
(navigation.correct_drift with DriftSettings()). Figures: the points' distance to
the true surface (mean / p95) as navigated, after the alignment, after the
alignment with its mean shift taken out (the part of a correction no data can
see), placed with the true poses (the oracle: what is left is the range noise),
and with the true poses less their mean drift (the best an alignment can do from
the data alone: a drift common to every pass, the start fix's, is not in them); and the error of the estimated per-frame shift against the true drift
(rms per axis, relative to the first frame, which the alignment anchors).

A survey without drift is the control: an alignment that moves it has found
disagreements between the passes that are not drift.

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/bench_alignment.py [--only nantucket|cad-stern|curtiss] [--out FILE]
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

from hullplanner_app.core.base.errors import InputError  # noqa: E402
from hullplanner_app.core.base.mesh_quality import distance_to  # noqa: E402
from hullplanner_app.core.survey.navigation import DriftCorrection, DriftSettings, correct_drift  # noqa: E402
from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, NoiseModel, SurveyPattern, fitted_pattern  # noqa: E402
from hullplanner_app.core.survey.simulator import simulate  # noqa: E402
from hullplanner_app.core.survey.stern import build_stern  # noqa: E402

SEEDS = {"nantucket": 21, "cad-stern": 6, "curtiss": 8}  # curtiss: a long survey (740 m of track), where drift grows most


def _geometry(name: str):
    if name == "cad-stern":  # as `simulate --model open-stern` flies it
        from hullplanner_app.core.survey.model_sterns import build_model

        truth = build_model("open-stern", frame="app")
        return truth, fitted_pattern(truth, SurveyPattern(), noise=NoiseModel())
    return build_stern(name), PRESET_PATTERNS[name]


def _score(truth, points: np.ndarray) -> tuple[float, float]:
    d = distance_to(truth, points)
    return round(100 * float(d.mean()), 2), round(100 * float(np.quantile(d, 0.95)), 2)


def run_one(name: str, drift: bool, sample: int = 40_000) -> dict:
    mesh, pattern = _geometry(name)
    noise = NoiseModel() if drift else replace(NoiseModel(), nav_drift_m_per_sqrt_m=0.0,
                                               nav_heading_drift_deg_per_sqrt_m=0.0)
    sim = simulate(mesh, noise=noise, pattern=pattern, seed=SEEDS[name])
    cloud = sim.cloud
    surface = cloud.attributes["truth"] < 200
    points, frame = cloud.points[surface], cloud.attributes["frame"][surface]
    sensor = cloud.attributes["sensor"][surface]
    pick = np.random.default_rng(0).choice(len(points), min(sample, len(points)), replace=False)
    started = time.perf_counter()
    try:
        correction = correct_drift(points, frame, sensor, DriftSettings())
        rejected = None
    except InputError as exc:  # the safety net: the navigation is kept, the points do not move
        rejected = exc.problem
        kept = np.unique(frame)
        correction = DriftCorrection(kept, np.zeros((len(kept), 3)), np.zeros(len(kept)),
                                     {"pair_rms_before_m": float("nan"), "pair_rms_after_m": float("nan")})
    seconds = time.perf_counter() - started
    moved = correction.apply(points, frame, sensor)
    frames = correction.frames
    true_pose, nav_pose = sim.survey.true_pose[frames], sim.survey.nav_pose[frames]
    oracle = DriftCorrection(frames, true_pose[:, :3] - nav_pose[:, :3], true_pose[:, 3] - nav_pose[:, 3], {})
    true_shift = oracle.shift_m - oracle.shift_m[0]
    error = true_shift - (correction.shift_m - correction.shift_m[0])
    mean_shift = correction.shift_m[np.searchsorted(frames, frame)].mean(axis=0)
    true_mean = oracle.shift_m[np.searchsorted(frames, frame)].mean(axis=0)
    common_out = DriftCorrection(frames, oracle.shift_m - true_mean, oracle.turn_rad, {})
    truth = sim.ground_truth
    return {
        "geometry": name, "drift": "default" if drift else "none", "points": int(len(points)),
        "frame_spacing_m": round(pattern.frame_spacing_m, 3),
        "navigated_cm": _score(truth, points[pick]), "aligned_cm": _score(truth, moved[pick]),
        "aligned_mean_shift_removed_cm": _score(truth, moved[pick] - mean_shift),
        "true_poses_cm": _score(truth, oracle.apply(points[pick], frame[pick], sensor[pick])),
        "true_poses_common_out_cm": _score(truth, common_out.apply(points[pick], frame[pick], sensor[pick])),
        "true_mean_drift_cm": [round(100 * float(v), 1) for v in true_mean],
        "mean_shift_cm": [round(100 * float(v), 1) for v in mean_shift],
        "true_drift_rms_cm": [round(100 * float(v), 1) for v in np.sqrt((true_shift ** 2).mean(axis=0))],
        "shift_error_rms_cm": [round(100 * float(v), 1) for v in np.sqrt((error ** 2).mean(axis=0))],
        "pair_rms_cm": [round(100 * correction.figures["pair_rms_before_m"], 2),
                        round(100 * correction.figures["pair_rms_after_m"], 2)],
        "rejected": rejected, "seconds": round(seconds, 1),
    }


def table(rows: list[dict]) -> str:
    def cm(v):
        return f"{v[0]:.2f} / {v[1]:.2f}"

    lines = ["| geometry | drift | frames apart | navigated mean / p95 cm | aligned | aligned, mean shift out "
             "| true poses | true poses, common drift out | shift error rms x / y / z cm (true drift) | pair rms before → after cm | s |",
             "|" + " --- |" * 11]
    for r in rows:
        lines.append(
            f"| {r['geometry']} | {r['drift']} | {r['frame_spacing_m']} m | {cm(r['navigated_cm'])} "
            f"| {cm(r['aligned_cm'])} | {cm(r['aligned_mean_shift_removed_cm'])} | {cm(r['true_poses_cm'])} "
            f"| {cm(r['true_poses_common_out_cm'])} "
            f"| {' / '.join(map(str, r['shift_error_rms_cm']))} ({' / '.join(map(str, r['true_drift_rms_cm']))}) "
            f"| {r['pair_rms_cm'][0]} → {r['pair_rms_cm'][1]} | {r['seconds']:.0f} |")
        if r.get("rejected"):
            lines[-1] += " rejected: " + r["rejected"]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=list(SEEDS), action="append", help="only this geometry (repeatable)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "alignment.json")
    args = parser.parse_args()
    rows = []
    for name in args.only or list(SEEDS):
        for drift in (True, False):
            rows.append(run_one(name, drift))
            print(f"{name}, drift {rows[-1]['drift']}: {rows[-1]['aligned_cm']} cm aligned", flush=True)
    print(table(rows))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
