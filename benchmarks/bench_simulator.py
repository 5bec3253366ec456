"""Simulator throughput at the published data-set scales (points per second).

Baselines in the same run: the same simulator rendering one frame at a time
(``chunk_frames=1``: no batching across frames), and the bare cost of casting the
survey's rays against the mesh with open3d (what any sonar simulator over a mesh
must pay; the rest is the intensity model and the noise).

    .venv/bin/python benchmarks/bench_simulator.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, _Scene, simulate, survey_track
from hullplanner_app.core.survey.stern import build_stern
from hullplanner_app.core.survey.survey import SonarConfig, beam_directions


def bare_ray_casting(mesh, pattern) -> tuple[float, int]:
    """Seconds to cast every ray of the survey (3 per beam), and the hits."""
    track = survey_track(mesh, pattern)
    sonar = SonarConfig()
    elev = np.radians(sonar.vertical_beam_deg) * np.array([-0.4, 0.0, 0.4])
    scene = _Scene(mesh)
    started = time.perf_counter()
    hits = 0
    for s in range(0, len(track["yaw"]), 128):
        sl = slice(s, s + 128)
        dirs = beam_directions(track["yaw"][sl, None, None], track["pitch"][sl, None, None],
                               sonar.beam_azimuths()[None, :, None], elev[None, None, :])
        origins = np.broadcast_to(track["position"][sl, None, None, :], dirs.shape)
        t_hit, _, _ = scene.cast(origins.reshape(-1, 3), dirs.reshape(-1, 3))
        hits += int(np.isfinite(t_hit).sum())
    return time.perf_counter() - started, hits


def run(quick: bool = False) -> list[dict]:
    rows = []
    for preset in ("nantucket", "curtiss"):
        mesh = build_stern(preset)
        pattern = PRESET_PATTERNS[preset]
        if quick:
            pattern = replace(pattern, frame_spacing_m=pattern.frame_spacing_m * 4)
        for label, chunk in (("batched (HullPlanner)", 128), ("one frame at a time (baseline)", 1)):
            started = time.perf_counter()
            result = simulate(mesh, pattern=pattern, seed=0, chunk_frames=chunk)
            seconds = time.perf_counter() - started
            rows.append({"benchmark": "simulate", "preset": preset, "method": label,
                         "frames": result.survey.n_frames, "points": len(result.cloud),
                         "surface_points": result.figures["surface_points"], "seconds": round(seconds, 2),
                         "points_per_s": round(len(result.cloud) / seconds)})
        seconds, hits = bare_ray_casting(mesh, pattern)
        rows.append({"benchmark": "simulate", "preset": preset, "method": "bare ray casting (reference)",
                     "frames": rows[-1]["frames"], "points": hits, "surface_points": hits,
                     "seconds": round(seconds, 2), "points_per_s": round(hits / seconds)})
    for preset in ("nantucket", "curtiss"):
        fast, slow, _ = (r for r in rows if r["preset"] == preset)
        fast["speedup_vs_baseline"] = round(slow["seconds"] / fast["seconds"], 1)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a quarter of the frames (a smoke run)")
    args = parser.parse_args()
    rows = run(args.quick)
    print(f"{'preset':10} {'method':32} {'frames':>7} {'points':>10} {'seconds':>8} {'points/s':>10} {'speed-up':>8}")
    for r in rows:
        print(f"{r['preset']:10} {r['method']:32} {r['frames']:7d} {r['points']:10,d} {r['seconds']:8.2f} "
              f"{r['points_per_s']:10,d} {r.get('speedup_vs_baseline', ''):>8}")
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "simulator.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
