"""Meshing (method.md section 2) at the published data-set scales.

For each preset the survey is simulated, the points are cleaned perfectly (truth
< 200) and labelled with their true component, as an operator would label them;
then per-component Poisson, closing and the final Poisson run as in the app, and
the result is scored against the ground truth (mesh_quality). Baseline in the same
run: one Poisson over all the points at once, without components (what the method
says loses thin parts). A diagnostic row meshes a Nantucket survey flown without
navigation drift, to show how much of the error is the drift's.

First row, the user's path: the README's own commands on the bundled sample survey,
`hullplanner clean resources/sample_survey` then `hullplanner mesh` with its defaults
(automatic components), each timed as a separate process the way a user runs it, with
one Poisson over all the cleaned points in the same run as the baseline. For the
presets, ``end_to_end_s`` of the automatic row is align + partition + mesh. Every row
gives CPU seconds (``*_cpu_s``: the CLI processes' user + system time, or this process's)
and the load average beside the wall seconds: on a shared machine the wall time is
mostly the others' work.

    .venv/bin/python benchmarks/bench_meshing.py [--quick] [--only sample|nantucket|curtiss|curtiss-auto]

(``curtiss-auto``: the Curtiss automatic-components row alone, the end to end path of issue 15.)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import sys

import numpy as np

# this checkout's code, not the installed (editable) package's, when run as a script
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hullplanner_app.core.cleaning.components import auto_partition  # noqa: E402
from hullplanner_app.core.base.errors import InputError  # noqa: E402
from hullplanner_app.core.base.mesh_quality import mesh_quality  # noqa: E402
from hullplanner_app.core.meshing.meshing import (ComponentSettings, MeshSettings, final_depth_for,  # noqa: E402
                                                  mesh_component, reconstruct)
from hullplanner_app.core.survey.navigation import drift_corrected_points  # noqa: E402
from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, NoiseModel, simulate  # noqa: E402
from hullplanner_app.core.survey.stern import build_stern  # noqa: E402
from timing import cli_json  # noqa: E402

TARGETS = {"mean_error_m": 0.03, "p95_error_m": 0.10, "recovered_thin": 0.90}


def _score(mesh, truth, points) -> dict:
    started = time.perf_counter()
    q = mesh_quality(mesh, truth, points)
    q["quality_s"] = round(time.perf_counter() - started, 2)
    return q


def run_preset(preset: str, seed: int, quick: bool = False, noise: NoiseModel = NoiseModel(),
               label: str | None = None, baseline: bool = True, auto: bool = True, unaligned: bool = True,
               truth: bool = True) -> list[dict]:
    pattern = PRESET_PATTERNS[preset]
    if quick:
        pattern = replace(pattern, frame_spacing_m=pattern.frame_spacing_m * 3)
    started = time.perf_counter()
    sim = simulate(build_stern(preset), pattern=pattern, noise=noise, seed=seed)
    simulate_s = time.perf_counter() - started
    cloud, truth = sim.cloud, sim.ground_truth
    clean = cloud.attributes["truth"] < 200
    raw_points, sensor = cloud.points[clean], cloud.attributes["sensor"][clean]
    started = time.perf_counter()
    try:
        moved, drift = drift_corrected_points(cloud, clean)
    except InputError as exc:  # --quick surveys are too sparse to align
        moved, drift = cloud.points, {"skipped": exc.problem}
    align_s = time.perf_counter() - started
    points = moved[clean]
    labels = cloud.attributes["truth"][clean].astype(np.int32)
    names = dict(truth.component_names)
    settings = MeshSettings()
    rows = []

    def hullplanner(pts, lab, nam, method, extra):
        timings: dict = {}
        started, cpu = time.perf_counter(), time.process_time()
        final, components = reconstruct(pts, sensor, lab, nam, settings, timings=timings)
        total_s, cpu_s = time.perf_counter() - started, time.process_time() - cpu
        rows.append({
            "preset": label or preset, "method": method, "seed": seed,
            "points": int(len(cloud)), "cleaned_points": int(clean.sum()),
            "points_per_component": {nam[c]: int((lab == c).sum()) for c in nam if c in set(lab.tolist())},
            "simulate_s": round(simulate_s, 2), "mesh_s": round(total_s, 2), "mesh_cpu_s": round(cpu_s, 2),
            "load": round(_load(), 2),
            "stages_s": {k: round(v, 2) if isinstance(v, float) else v for k, v in timings.items()},
            "component_triangles": {k: int(m.n_triangles) for k, m in components.items()},
            **extra, **_score(final, truth, pts),
        })

    if truth:
        hullplanner(points, labels, names, "aligned, truth components (HullPlanner)",
                    {"align_s": round(align_s, 2), "drift_correction": drift})
    if unaligned:
        hullplanner(raw_points, labels, names, "not aligned, truth components", {})
    if auto:
        started = time.perf_counter()
        auto_labels, auto_names = auto_partition(points, sensor)
        partition_s = time.perf_counter() - started
        hullplanner(points, auto_labels.astype(np.int32), dict(auto_names), "aligned, auto components (automatic pipeline)",
                    {"align_s": round(align_s, 2), "partition_s": round(partition_s, 2)})
        rows[-1]["end_to_end_s"] = round(align_s + partition_s + rows[-1]["mesh_s"], 2)
    if baseline:
        # one Poisson over everything, default sub-sampling, at the final depth
        depth = final_depth_for(points, settings)
        started = time.perf_counter()
        mesh = mesh_component(points, sensor, ComponentSettings(depth=min(depth, 11)), "all points")
        base_s = time.perf_counter() - started
        qb = _score(mesh, truth, points)
        rows.append({"preset": label or preset, "method": f"one Poisson over all points (baseline, depth {min(depth, 11)})",
                     "seed": seed, "points": int(len(cloud)), "cleaned_points": int(clean.sum()),
                     "mesh_s": round(base_s, 2), **qb})
    return rows


SAMPLE = Path(__file__).resolve().parent.parent / "resources" / "sample_survey"


def _timed_cli(*args) -> tuple[dict, float, float]:
    """cli_json, and the CPU seconds (user + system) the command's process used: on a
    shared 2-core machine the wall time is inflated by the others, the CPU time much less."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    figures, seconds = cli_json(*args)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return figures, seconds, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def _load() -> float:
    """The one-minute load average (the machine's other work during a run)."""
    return os.getloadavg()[0]


def run_sample() -> list[dict]:
    """The bundled sample as a user meshes it: `clean`, then `mesh` (defaults)."""
    from hullplanner_app.core.io.fileio import read_cloud, read_mesh

    load = _load()
    with tempfile.TemporaryDirectory() as tmp:
        cleaned = Path(tmp) / "clean.ply"
        clean, clean_s, clean_cpu = _timed_cli("clean", str(SAMPLE), "-o", str(cleaned))
        mesh, mesh_s, mesh_cpu = _timed_cli("mesh", str(cleaned), "-o", str(Path(tmp) / "mesh.ply"), "--ground-truth",
                                            str(SAMPLE / "ground_truth.ply"))
        cloud = read_cloud(cleaned)
    truth = read_mesh(SAMPLE / "ground_truth.ply")
    rows = [{"preset": "sample", "method": "the user's path: clean + mesh (CLI, automatic components)",
             "points": clean.get("points"), "cleaned_points": int(len(cloud)), "clean_s": round(clean_s, 2),
             "mesh_s": round(mesh_s, 2), "end_to_end_s": round(clean_s + mesh_s, 2),
             "clean_cpu_s": round(clean_cpu, 2), "mesh_cpu_s": round(mesh_cpu, 2),
             "end_to_end_cpu_s": round(clean_cpu + mesh_cpu, 2), "load": [round(load, 2), round(_load(), 2)],
             "stages_s": mesh.get("stage_seconds", {}),
             **{k: v for k, v in mesh.items() if k not in ("components", "stage_seconds", "out", "seconds")}}]
    settings = MeshSettings()
    depth = final_depth_for(cloud.points, settings)
    started = time.perf_counter()
    base = mesh_component(cloud.points, cloud.attributes["sensor"], ComponentSettings(depth=min(depth, 11)), "all points")
    rows.append({"preset": "sample", "method": f"one Poisson over all points (baseline, depth {min(depth, 11)})",
                 "cleaned_points": int(len(cloud)), "mesh_s": round(time.perf_counter() - started, 2),
                 **_score(base, truth, cloud.points)})
    return rows


def run(quick: bool = False, only: list[str] | None = None) -> list[dict]:
    rows = []
    if not only or "sample" in only:
        rows += run_sample()
    if not only or "nantucket" in only:
        rows += run_preset("nantucket", 21, quick)
    if not only or "curtiss" in only:
        rows += run_preset("curtiss", 22, quick)
    elif "curtiss-auto" in only:  # the default path alone: align + partition + mesh, automatic components
        rows += run_preset("curtiss", 22, quick, baseline=False, unaligned=False, truth=False)
    for r in rows:
        rec = r.get("recovered_fraction", {})
        r["targets_met"] = {
            "watertight_manifold_one_piece": bool(r["watertight"] and r["manifold"] and r["pieces"] == 1),
            "mean_error": r.get("mean_error_m") is not None and r["mean_error_m"] <= TARGETS["mean_error_m"],
            "p95_error": r.get("p95_error_m") is not None and r["p95_error_m"] <= TARGETS["p95_error_m"],
            "propeller_rudder_recovered": all((rec.get(k) or 0) >= TARGETS["recovered_thin"]
                                              for k in ("propeller", "rudder")),
        }
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a third of the frames (a smoke run)")
    parser.add_argument("--only", choices=["sample", "nantucket", "curtiss", "curtiss-auto"], action="append",
                        help="these row groups only (repeat the option for several)")
    args = parser.parse_args()
    rows = run(args.quick, args.only)
    print(f"{'preset':12} {'method':52} {'tris':>9} {'wt':>3} {'mf':>3} {'pcs':>4} {'mean':>6} {'p95':>6} "
          f"{'hull':>5} {'shaft':>5} {'prop':>5} {'rudd':>5} {'unsc m2':>7} {'s':>6}")
    for r in rows:
        rec = r.get("recovered_fraction", {})
        print(f"{r['preset']:12} {r['method']:52} {r['triangles']:9d} {'y' if r['watertight'] else 'n':>3} "
              f"{'y' if r['manifold'] else 'n':>3} {r['pieces']:4d} {r['mean_error_m']:6.3f} {r['p95_error_m']:6.3f} "
              + " ".join(f"{(rec.get(k) or 0):5.3f}" for k in ("hull", "shaft", "propeller", "rudder"))
              + f" {r['unscored_area_m2']:7.1f} {r['mesh_s']:6.1f}")
    for r in rows:
        if "end_to_end_s" in r:
            cpu = f", {r['end_to_end_cpu_s']} CPU s" if "end_to_end_cpu_s" in r else ""
            load = f", load {r['load'][0]} -> {r['load'][1]}" if "load" in r else ""
            print(f"{r['preset']}, {r['method']}: end to end {r['end_to_end_s']} s{cpu}{load}")
    for r in rows:
        if "stages_s" in r:
            print(f"{r['preset']}: stages {r['stages_s']}, quality {r.get('quality_s', '-')} s, "
                  f"simulate {r.get('simulate_s', '-')} s")
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / f"meshing{'-' + '-'.join(args.only) if args.only else ''}.json").write_text(json.dumps(rows, indent=2, default=str))


if __name__ == "__main__":
    main()
