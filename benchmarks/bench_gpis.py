"""GPIS uncertainty (method.md section 3) as the CLI and the Uncertainty panel run it, k = 100.

Inputs per preset: a simulated survey (the preset's pattern), cleaned by
`hullplanner clean` (run as a command, as a user does), and the build_stern truth mesh
decimated (open3d quadric decimation) to the vertex count of a meshed survey (Nantucket
21.5k, Curtiss 108k: meshing itself takes minutes and is bench_meshing's). Rows, all in
the same run:

* the user's path: `hullplanner uncertainty MESH CLEANED --k 100 --json` as a command
  (wall time, Python start and imports included) and the same call in process
  (UncertaintyModel(mesh, kept points).predict(), what the panel runs): the default
  (the points merged into about one observation per vertex), every point
  (points_per_vertex 0), and the implementation before this change (BASELINE, loaded
  from git) on every point, the baseline; the effect of merging on the variance; and
  the default with gpis.py as it was before the last session's work (SESSION_BASELINE,
  also from git; on 1 M vertices too), with the CLI process's CPU seconds beside its wall;
* the reduced setting: the published point counts (21,246 / 107,712 surface points,
  a random subset) on the published triangle counts, new and baseline;
* the bound at scale, both ways: a patch of the Nantucket survey (about 5,000 kept
  points on the hull and the mesh under them), exact, fast and local GP with every
  point and merged: vertices where exact > fast or fast > local (beyond 1e-9);
* 1 M vertices: the Curtiss truth decimated to 125k triangles and subdivided twice
  (2 M triangles), with the Curtiss cleaned cloud (not in --quick);
* the slider preview: what a slider move computes (the coarse GP and the colour
  scale), median over five slider values, at every size;
* where the CLI's seconds go, its start-up with open3d imported as the command now
  imports it (without its notebook viewer, core/base/open3d_import.py) and with a
  plain ``import open3d`` (before), in CPU seconds too;
* tried, not kept: mixed precision with refinement (``_mixed_rows``: float32 factor,
  one refinement in double precision) on a share of the user path's blocks, one
  thread, against double and single on the same blocks (CPU microseconds per query,
  the variances against double), the same with the residual against the float32
  kernel, and its bound exact <= fast <= local on the patch beyond 1e-6, both ways.

    .venv/bin/python benchmarks/bench_gpis.py [--quick] [--preset nantucket|curtiss] [--cache DIR]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hullplanner_app.core.uncertainty import gpis  # noqa: E402
from hullplanner_app.core.io.fileio import read_cloud, write_mesh  # noqa: E402
from hullplanner_app.core.base.geometry import TriangleMesh  # noqa: E402
from hullplanner_app.core.base.mesh_quality import to_open3d  # noqa: E402
from hullplanner_app.core.survey.stern import build_stern  # noqa: E402
from timing import cli_json  # noqa: E402

BASELINE = "de876e1"  # gpis.py before the merged observations (the fast path on every point)
SESSION_BASELINE = ("96f86f8", "hullplanner_app/core/uncertainty/gpis.py")  # gpis.py before this session's changes
SIZES = {"nantucket": {"triangles": 43_000, "published_points": 21_246, "published_triangles": 42_088,
                       "target_s": 0.7, "seed": 1},
         "curtiss": {"triangles": 216_000, "published_points": 107_712, "published_triangles": 214_419,
                     "target_s": 3.0, "seed": 2}}
LAYOUT_MOVES = {"errors": "base.errors", "geometry": "base.geometry", "mesh_quality": "base.mesh_quality",
                "survey": "survey.survey", "workflow": "document.workflow"}
MILLION_TARGET_S = 20.0
PREVIEW_TARGET_S = 0.1
SLIDER_VALUES = (0.5, 0.8, 1.25, 2.0, 3.0)
ROUNDS = 3  # interleaved rounds of the mixed-precision experiment


def baseline_module(folder: Path, commit: str = BASELINE, where: str = "hullplanner_app/core/gpis.py",
                    name: str = "gpis_baseline"):
    """gpis.py at ``commit`` (its path then: ``where``), importable (None without git or that commit)."""
    try:
        src = subprocess.run(["git", "show", f"{commit}:{where}"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    # the package's layout moved after BASELINE (core/ became stage packages): its imports, renamed
    for before, after in LAYOUT_MOVES.items():
        src = src.replace(f"hullplanner_app.core.{before} import", f"hullplanner_app.core.{after} import")
    path = folder / f"{name}.py"
    path.write_text(src, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def decimated(mesh: TriangleMesh, triangles: int) -> TriangleMesh:
    o3 = to_open3d(mesh)
    if len(mesh.faces) < triangles:
        o3 = o3.subdivide_midpoint(1)
    o3 = o3.simplify_quadric_decimation(triangles)
    return TriangleMesh(np.asarray(o3.vertices), np.asarray(o3.triangles))


def inputs(preset: str, cache: Path, quick: bool) -> dict:
    """Survey, cleaned cloud and mesh files for a preset (made once per cache folder)."""
    folder = cache / (preset + ("-quick" if quick else ""))
    cleaned, mesh_path = folder / "cleaned.ply", folder / "mesh.ply"
    size = SIZES[preset]
    if not cleaned.exists():
        options = ["--density", "0.3"] if quick else []
        cli_json("simulate", "--preset", preset, "--seed", str(size["seed"]), *options, "--out", str(folder / "survey"))
        cli_json("clean", str(folder / "survey" / "survey.json"), "-o", str(cleaned))
    if not mesh_path.exists():
        write_mesh(mesh_path, decimated(build_stern(preset), size["triangles"] // (4 if quick else 1)))
    from hullplanner_app.core.io.fileio import read_mesh

    return {"cleaned": cleaned, "mesh_path": mesh_path, "mesh": read_mesh(mesh_path), "cloud": read_cloud(cleaned)}


def timed(fn):
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def preview_seconds(model, module) -> float:
    """Median seconds of what one slider move computes: the coarse GP and the colours."""
    model.prepare_preview()
    seconds = []
    for w in SLIDER_VALUES:
        t0 = time.perf_counter()
        r = model.predict(module.GPISettings(w_space=w), coarse=True)
        gpis.normalized(r.variance, "log")
        seconds.append(time.perf_counter() - t0)
    return float(np.median(seconds))


def merging_effect(merged: np.ndarray, full: np.ndarray, mesh, cloud) -> dict:
    ratio = merged / full
    out = {"median_ratio": round(float(np.median(ratio)), 3),
           "ratio_p10_p90": [round(float(v), 3) for v in np.percentile(ratio, [10, 90])],
           "log_correlation": round(float(np.corrcoef(np.log(merged), np.log(full))[0, 1]), 4)}
    truth = cloud.attributes.get("truth")
    if truth is not None:
        comp = {}
        for name, v in (("merged", merged), ("every point", full)):
            per = gpis.per_component_variance(mesh.vertices, gpis.normalized(v, "log"), cloud.points, truth,
                                              cloud.truth_names)
            comp[name] = {k: round(x, 3) for k, x in per.items()}
        out["per_component_log_normalized"] = comp
    return out


def children_cpu() -> float:
    """CPU seconds (user + system) of the finished child processes so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def user_path(preset: str, data: dict, old, quick: bool, session=None) -> dict:
    mesh, cloud = data["mesh"], data["cloud"]
    size = SIZES[preset]
    row = {"preset": preset, "setting": "user path (full kept cloud)", "vertices": int(len(mesh.vertices)),
           "points": int(len(cloud)), "target_s": size["target_s"]}
    cpu0 = children_cpu()
    fig, wall = cli_json("uncertainty", str(data["mesh_path"]), str(data["cleaned"]), "-o",
                    str(data["cleaned"].with_name("variance.ply")), "--k", "100")
    row.update(cli_wall_s=round(wall, 2), cli_cpu_s=round(children_cpu() - cpu0, 2), cli_reported_s=fig["seconds"],
               observations=fig["points_used"])
    if session is not None:  # the same call with gpis.py as it was before this session (a fresh model: no caches)
        before, row["session_baseline_s"], row["session_baseline_cpu_s"] = timed(
            lambda: session.UncertaintyModel(mesh, cloud.points).predict(session.GPISettings(k=100)))
    model = gpis.UncertaintyModel(mesh, cloud.points)
    new, row["new_s"], row["new_cpu_s"] = timed(lambda: model.predict(gpis.GPISettings(k=100)))
    if session is not None:
        row["session_speedup_cpu"] = round(row["session_baseline_cpu_s"] / row["new_cpu_s"], 2)
        row["session_max_rel_difference"] = float(np.max(np.abs(new.variance - before.variance) / before.variance))
    every, row["every_point_s"], row["every_point_cpu_s"] = timed(
        lambda: model.predict(gpis.GPISettings(k=100, points_per_vertex=0)))
    row["target_met"] = bool(row["new_s"] <= size["target_s"])
    single, row["single_s"], row["single_cpu_s"] = timed(
        lambda: model.predict(gpis.GPISettings(k=100, precision="single")))
    rel = np.abs(single.variance - new.variance) / new.variance
    row["single_vs_double_rel"] = {"median": float(np.median(rel)), "p99": float(np.percentile(rel, 99)),
                                   "max": float(rel.max())}
    row["j_avg"] = {"merged": round(new.j_avg, 3), "every_point": round(every.j_avg, 3)}
    if old is not None:
        base, row["baseline_s"], row["baseline_cpu_s"] = timed(
            lambda: old.UncertaintyModel(mesh, cloud.points).predict(old.GPISettings(k=100)))
        row["speedup_vs_baseline"] = round(row["baseline_s"] / row["new_s"], 2)
        row["j_avg"]["baseline"] = round(base.j_avg, 3)
        row["every_point_matches_baseline_max_rel"] = float(np.max(np.abs(every.variance - base.variance)
                                                                   / base.variance))
    row["merging_vs_every_point"] = merging_effect(new.variance, every.variance, mesh, cloud)
    row["preview_s"] = round(preview_seconds(model, gpis), 3)
    if old is not None:
        row["preview_baseline_s"] = round(preview_seconds(old.UncertaintyModel(mesh, cloud.points), old), 3)
    for key in ("new_s", "new_cpu_s", "every_point_s", "every_point_cpu_s", "baseline_s", "baseline_cpu_s",
                "single_s", "single_cpu_s", "session_baseline_s", "session_baseline_cpu_s"):
        if key in row:
            row[key] = round(row[key], 2)
    return row


def breakdown(data: dict) -> dict:
    """Where the CLI's seconds go, step by step as cmd_uncertainty runs them (CPU
    seconds in brackets): Python start and the imports (a process of its own; and the
    same with a plain `import open3d`, as before core/base/open3d_import.py), reading
    the inputs, the training set (the sides of the points, merging, training normals),
    the GP (neighbour searches and factorisations), the per-component figures (the
    survey has truth labels), writing the mesh."""
    # the imports as the command makes them: open3d (for the training normals) without its
    # viewer; and before (a plain `import open3d`, which imports dash and plotly), in the same run
    imports = ("import hullplanner_app.cli, hullplanner_app.core.uncertainty.gpis, "
               "hullplanner_app.core.document.documents, hullplanner_app.core.io.fileio, sys; ")
    now = "from hullplanner_app.core.base.open3d_import import import_open3d; import_open3d(); "
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def process(code: str) -> tuple[float, float, str]:
        cpu0, t0 = children_cpu(), time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True, capture_output=True,
                              text=True)
        return round(time.perf_counter() - t0, 2), round(children_cpu() - cpu0, 2), proc.stdout.strip()

    wall, cpu, dash = process(imports + now + "print(int('dash' in sys.modules))")
    out = {"start_and_imports_s": wall, "start_and_imports_cpu_s": cpu, "dash_imported": dash == "1"}
    out["start_and_imports_before_s"], out["start_and_imports_before_cpu_s"], _ = process(imports + "import open3d")
    # of the above: the training normals need open3d
    out["open3d_import_alone_s"], out["open3d_import_alone_cpu_s"], _ = process("import open3d")
    out["open3d_without_viewer_s"], out["open3d_without_viewer_cpu_s"], _ = process(now)
    from hullplanner_app.core.document.documents import open_document
    from hullplanner_app.core.io.fileio import read_mesh

    def read():
        return read_mesh(data["mesh_path"]), open_document(data["cleaned"]).project.kept_cloud()

    (mesh, cloud), wall, cpu = timed(read)
    out["read_s"] = [round(wall, 2), round(cpu, 2)]
    settings = gpis.GPISettings(k=100)
    model = gpis.UncertaintyModel(mesh, cloud.points)
    _, wall, cpu = timed(lambda: model.training(settings.points_per_vertex))
    out["training_set_s"] = [round(wall, 2), round(cpu, 2)]
    result, wall, cpu = timed(lambda: model.predict(settings))
    out["gp_s"] = [round(wall, 2), round(cpu, 2)]
    truth = cloud.attributes.get("truth")
    if truth is not None:
        _, wall, cpu = timed(lambda: gpis.per_component_variance(mesh.vertices, result.variance_normalized,
                                                                 cloud.points, truth, cloud.truth_names))
        out["per_component_s"] = [round(wall, 2), round(cpu, 2)]
    mesh.vertex_attributes.update(variance=result.variance, variance_normalized=result.variance_normalized)
    _, wall, cpu = timed(lambda: write_mesh(data["cleaned"].with_name("variance_breakdown.ply"), mesh))
    out["write_s"] = [round(wall, 2), round(cpu, 2)]
    return out


def published_setting(preset: str, data: dict, old, quick: bool) -> dict:
    """The reduced setting: published counts of surface points and triangles."""
    size = SIZES[preset]
    cloud = data["cloud"]
    truth = cloud.attributes.get("truth")
    surface = np.flatnonzero(truth < 200) if truth is not None else np.arange(len(cloud))
    n = min(size["published_points"] // (4 if quick else 1), len(surface))
    pick = np.sort(np.random.default_rng(size["seed"]).choice(surface, n, replace=False))
    mesh = decimated(build_stern(preset), size["published_triangles"] // (4 if quick else 1))
    points = cloud.points[pick]
    model = gpis.UncertaintyModel(mesh, points)
    row = {"preset": preset, "setting": "published sizes (points sub-sampled)", "vertices": int(len(mesh.vertices)),
           "points": int(n)}
    r, row["new_s"], _ = timed(lambda: model.predict(gpis.GPISettings(k=100)))
    row["observations"] = r.points_used
    if old is not None:
        _, row["baseline_s"], _ = timed(lambda: old.UncertaintyModel(mesh, points).predict(old.GPISettings(k=100)))
        row["speedup_vs_baseline"] = round(row["baseline_s"] / row["new_s"], 2)
    row["new_s"] = round(row["new_s"], 2)
    row["baseline_s"] = round(row.get("baseline_s", float("nan")), 2)
    return row


def _bound_patch_inputs(data: dict):
    """A patch of the survey (about 5,000 kept points on the hull), the mesh under it, its radius."""
    mesh, cloud = data["mesh"], data["cloud"]
    pts = cloud.points
    centre = mesh.vertices[np.argmin(np.abs(mesh.vertices[:, 2] - np.median(mesh.vertices[:, 2]))
                                     + np.abs(mesh.vertices[:, 0] - np.median(mesh.vertices[:, 0])))]
    d_pts = np.linalg.norm(pts - centre, axis=1)
    radius = float(np.sort(d_pts)[min(len(d_pts) - 1, 5000)])
    inside_v = np.linalg.norm(mesh.vertices - centre, axis=1) < radius
    faces = mesh.faces[inside_v[mesh.faces].all(1)]
    used = np.unique(faces)
    remap = np.full(len(mesh.vertices), -1)
    remap[used] = np.arange(len(used))
    patch = TriangleMesh(mesh.vertices[used], remap[faces])
    return patch, pts[d_pts < radius], radius


def bound_patch(data: dict) -> dict:
    """exact <= fast <= local on a realistic patch (every point, and merged)."""
    patch, points, radius = _bound_patch_inputs(data)
    model = gpis.UncertaintyModel(patch, points)
    out = {"vertices": int(len(patch.vertices)), "points": int(len(points)), "radius_m": round(radius, 2)}
    reference = None
    for label, ppv, precision in (("every point", 0.0, "double"), ("merged", 1.0, "double"),
                                  ("merged, fast and local in single precision", 1.0, "single")):
        s = gpis.GPISettings(k=100, points_per_vertex=ppv, precision=precision)
        ex, fa, lo = (model.predict(s, method=m).variance for m in ("exact", "fast", "local"))
        if precision == "single":  # against the double-precision exact and local GPs, beyond 1e-9 and 2 %
            ex = model.predict(replace(s, precision="double"), method="exact").variance
            lo = model.predict(replace(s, precision="double"), method="local").variance
            out[label + ": beyond 2 %"] = {"exact_above_fast": int(np.sum(ex > fa * 1.02)),
                                           "fast_above_local": int(np.sum(fa > lo * 1.02))}
        if reference is None:
            reference = ex  # the exact GP over every point: what the approximations stand for
        # how far the fast (default) result is from the exact GP over every point
        out[f"{label}: fast / exact over every point, median"] = round(float(np.median(fa / reference)), 3)
        out[label] = {"observations": model.predict(s).points_used,
                      "exact_above_fast": int(np.sum(ex > fa + 1e-9)), "fast_above_local": int(np.sum(fa > lo + 1e-9)),
                      "median_local_minus_exact": float(np.median(lo - ex)),
                      "median_local_minus_fast": float(np.median(lo - fa)),
                      "share_fast_tighter_than_local": round(float(np.mean(fa < lo - 1e-9)), 3)}
    return out


# -- tried, not kept: mixed precision with refinement ------------------------------------------
def _mixed_rows(train, query, sets, groups, settings, counts=None, rounded_kernel=False):
    """gpis._condition_rows in mixed precision (the experiment, not in gpis.py): the
    kernel in double precision (as the double path builds it, lower triangle), its
    Cholesky factor and the solves in float32, and one refinement in double precision.
    Per group, with K = K_UU + noise and the queries' kernel rows k: x0 = K^-1 k from
    the float32 factor L, r0 = k - K x0 in double precision (dsymm on the lower
    triangle), w = L^-1 r0 in float32; then exactly var = sf^2 - k^T x0 - x0^T r0 -
    r0^T K^-1 r0, and |w|^2 for the last term errs by the product of two float32
    round-offs (second order). ``rounded_kernel``: the residual against the float32
    kernel instead (the question whether the double kernel is needed at all)."""
    from scipy.linalg.blas import dsymm, strsm
    from scipy.linalg.lapack import spotrf, spotrs

    sf2, sn2, m0 = settings.sf ** 2, settings.sn ** 2, settings.m0
    G, M = sets.shape
    g = groups.shape[1]
    n = M + g
    valid_u, valid_q = sets >= 0, groups >= 0
    valid = np.concatenate([valid_u, valid_q], axis=1)
    A = gpis._group_kernel(train, query, sets, groups, valid, sf2)  # as the double path builds it
    noise = sn2 if counts is None else sn2 / counts[np.where(valid_u, sets, 0)]
    A[:, np.arange(M), np.arange(M)] = np.where(valid_u, sf2 + noise, 1.0)
    with np.errstate(over="ignore", invalid="ignore"):  # the unset upper triangle: never read
        if rounded_kernel:
            A = A.astype(np.float32).astype(np.float64)
        F = A[:, :M, :M].astype(np.float32)
    for i in range(G):
        _, info = spotrf(F[i].T, lower=0, overwrite_a=1, clean=0)
        if info:
            return gpis._condition_rows(train, query, sets, groups, replace(settings, precision="double"), counts)
    kq = A[:, M:, :M]
    x32 = kq.astype(np.float32)
    for i in range(G):
        spotrs(F[i].T, x32[i].T, lower=0, overwrite_b=1)
    y = np.zeros((G, g, n))
    y[:, :, :M] = x32
    x = y[:, :, :M]
    kx = np.empty((G, g, M))
    for i in range(G):
        kx[i] = dsymm(1.0, A[i].T, y[i].T, side=0, lower=0)[:M].T
    r = kq - kx
    rhs = np.empty((G, g + 1, M), np.float32)
    rhs[:, :g] = r
    rhs[:, g] = 1.0
    for i in range(G):
        strsm(1.0, F[i].T, rhs[i].T, side=0, lower=0, trans_a=1, overwrite_b=1)
    w = rhs[:, :g].astype(np.float64)
    var = sf2 - np.einsum("gij,gij->gi", kq, x) - np.einsum("gij,gij->gi", x, r) - np.einsum("gij,gij->gi", w, w)
    mean = m0 * (1.0 - x.sum(2) - np.einsum("gij,gj->gi", w, rhs[:, g].astype(np.float64)))
    return mean, np.maximum(var, 0.0)


class _Mixed:
    """gpis._condition_rows routed to _mixed_rows for precision "mixed" (and
    "mixed-rounded") while in the block; double and single as they are."""

    def __enter__(self):
        self.original = original = gpis._condition_rows

        def rows(train, query, sets, groups, settings, counts=None):
            if settings.precision.startswith("mixed"):
                return _mixed_rows(train, query, sets, groups, settings, counts,
                                   rounded_kernel=settings.precision == "mixed-rounded")
            return original(train, query, sets, groups, settings, counts)

        gpis._condition_rows = rows
        return self

    def __exit__(self, *exc):
        gpis._condition_rows = self.original


def mixed_precision(preset: str, data: dict, share: float = 0.25) -> dict:
    """The factorisations of the user path (merged observations, k = 100) in double,
    single and mixed precision on the same blocks (every 1/share-th block of queries,
    one thread): CPU microseconds per query (the least of ROUNDS interleaved rounds)
    and the variances against double."""
    mesh, cloud = data["mesh"], data["cloud"]
    model = gpis.UncertaintyModel(mesh, cloud.points)
    base = gpis.GPISettings(k=100)
    pts, normals, counts = model.training(base.points_per_vertex)
    train = gpis.weighted_inputs(pts, normals, base)
    query = gpis.weighted_inputs(mesh.vertices, model.vertex_normals, base)
    tree = gpis.cKDTree(train)
    groups = gpis.query_groups(query, base.group_size)
    step = max(1, gpis._BLOCK_QUERIES // groups.shape[1])
    blocks = [groups[a:a + step] for a in range(0, len(groups), step)][::max(1, round(1 / share))]
    work = []
    for block in blocks:
        members = block[block >= 0]
        work.append((query[members], gpis._block_parts(tree, train, query, block, base.k, 1)))
    out = {"preset": preset, "queries": int(sum(len(q) for q, _ in work))}
    results = {}
    with gpis._one_blas_thread(), _Mixed():
        for _ in range(ROUNDS):  # interleaved rounds, the least CPU time of each (the machine is shared)
            for precision in ("double", "single", "mixed", "mixed-rounded"):
                s = replace(base, precision=precision)
                c0 = time.process_time()
                results[precision] = [gpis._condition(train, q, parts, s, None, None, 1, counts) for q, parts in work]
                us = round((time.process_time() - c0) / out["queries"] * 1e6, 1)
                out[f"{precision}_us_per_query"] = min(us, out.get(f"{precision}_us_per_query", us))
    ref_mean = np.concatenate([m for m, _ in results["double"]])
    ref = np.concatenate([v for _, v in results["double"]])
    for precision in ("single", "mixed", "mixed-rounded"):
        mean = np.concatenate([m for m, _ in results[precision]])
        var = np.concatenate([v for _, v in results[precision]])
        rel = np.abs(var - ref) / ref
        out[f"{precision}_vs_double_rel"] = {"median": float(np.median(rel)), "max": float(rel.max()),
                                             "mean_max_abs": float(np.abs(mean - ref_mean).max())}
    return out


def mixed_bound(data: dict) -> dict:
    """exact <= fast <= local with fast and local in mixed precision (the exact GP in
    double) on the bound patch: queries beyond 1e-6 relative, either way."""
    patch, points, _ = _bound_patch_inputs(data)
    model = gpis.UncertaintyModel(patch, points)
    out = {}
    for label, ppv in (("every point", 0.0), ("merged", 1.0)):
        s = gpis.GPISettings(k=100, points_per_vertex=ppv)
        exact = model.predict(s, method="exact").variance
        pts, normals, counts = model.training(ppv)
        train = gpis.weighted_inputs(pts, normals, s)
        query = gpis.weighted_inputs(patch.vertices, model.vertex_normals, s)
        with gpis._one_blas_thread(), _Mixed():
            mixed = replace(s, precision="mixed")
            _, fast = gpis.fast_gp(train, query, mixed, counts=counts)
            _, local = gpis.local_gp(train, query, mixed, counts=counts)
        out[label] = {"exact_above_fast": int(np.sum(exact > fast * (1 + 1e-6))),
                      "fast_above_local": int(np.sum(fast > local * (1 + 1e-6))), "vertices": int(len(fast))}
    return out


def million(data: dict, session=None) -> dict:
    t0 = time.perf_counter()
    # decimate the truth to 125k triangles, then two midpoint subdivisions: 2 M triangles,
    # 1 M vertices in seconds (decimating a twice-subdivided truth took 5 minutes)
    o3 = to_open3d(build_stern("curtiss")).simplify_quadric_decimation(125_000).subdivide_midpoint(2)
    mesh = TriangleMesh(np.asarray(o3.vertices), np.asarray(o3.triangles))
    build = time.perf_counter() - t0
    cloud = data["cloud"]
    model = gpis.UncertaintyModel(mesh, cloud.points)
    r, wall, cpu = timed(lambda: model.predict(gpis.GPISettings(k=100)))
    before = {}
    if session is not None:  # gpis.py before this session, in the same run
        _, w, c = timed(lambda: session.UncertaintyModel(mesh, cloud.points).predict(session.GPISettings(k=100)))
        before = {"session_baseline_s": round(w, 2), "session_baseline_cpu_s": round(c, 2)}
    return {"vertices": int(len(mesh.vertices)), "points": int(len(cloud)), "observations": r.points_used,
            "mesh_build_s": round(build, 1), "new_s": round(wall, 2), "new_cpu_s": round(cpu, 2), **before,
            "target_s": MILLION_TARGET_S, "target_met": bool(wall <= MILLION_TARGET_S),
            "preview_s": round(preview_seconds(model, gpis), 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Nantucket only, a sparser survey and a quarter of the "
                                                             "mesh (a smoke run)")
    parser.add_argument("--preset", choices=sorted(SIZES), action="append", help="only these presets")
    parser.add_argument("--cache", type=Path, help="keep the surveys and meshes here between runs")
    args = parser.parse_args()
    presets = args.preset or (["nantucket"] if args.quick else ["nantucket", "curtiss"])
    with tempfile.TemporaryDirectory(prefix="bench_gpis_") as tmp:
        cache = args.cache or Path(tmp)
        cache.mkdir(parents=True, exist_ok=True)
        old = baseline_module(Path(tmp))
        session = baseline_module(Path(tmp), *SESSION_BASELINE, name="gpis_session")
        data = {p: inputs(p, cache, args.quick) for p in presets}
        load_start = os.getloadavg()[0]
        rows = [user_path(p, data[p], old, args.quick, session) for p in presets]
        for r in rows:
            r["cli_breakdown"] = breakdown(data[r["preset"]])
        reduced = [published_setting(p, data[p], old, args.quick) for p in presets]
        bound = bound_patch(data[presets[0]])
        mixed = [mixed_precision(p, data[p], 0.25 if p == "nantucket" else 0.1) for p in presets]
        mb = mixed_bound(data[presets[0]])
        big = million(data["curtiss"], session) if "curtiss" in data and not args.quick else None

    base = f"baseline: gpis.py at {BASELINE}" if old is not None else "baseline: not available (no git)"
    print(f"GPIS, k = 100; {base}; wall seconds (cpu seconds); machine load {load_start:.1f} at the start, "
          f"{os.getloadavg()[0]:.1f} at the end (2 cores: above 2, wall times are inflated; compare the CPU seconds)")
    print(f"{'preset':10} {'setting':36} {'verts':>8} {'points':>9} {'obs':>8} {'new s':>13} {'every pt s':>13} "
          f"{'baseline s':>13} {'x':>5} {'target':>7} {'CLI wall':>8}")
    for r in rows:
        print(f"{r['preset']:10} {r['setting']:36} {r['vertices']:8d} {r['points']:9d} {r['observations']:8d} "
              f"{r['new_s']:6.2f} ({r['new_cpu_s']:4.1f}) {r['every_point_s']:6.2f} ({r['every_point_cpu_s']:4.1f}) "
              f"{r.get('baseline_s', float('nan')):6.2f} ({r.get('baseline_cpu_s', float('nan')):4.1f}) "
              f"{r.get('speedup_vs_baseline', float('nan')):5.1f} "
              f"{('met' if r['target_met'] else 'MISS') + ' ' + format(r['target_s'], 'g'):>7} {r['cli_wall_s']:8.2f}")
    for r in reduced:
        print(f"{r['preset']:10} {r['setting']:36} {r['vertices']:8d} {r['points']:9d} {r['observations']:8d} "
              f"{r['new_s']:6.2f}        {'':13} {r['baseline_s']:6.2f}        {r.get('speedup_vs_baseline', 0):5.1f}")
    for r in rows:
        e = r["single_vs_double_rel"]
        print(f"{r['preset']:10} {'user path, precision single (float32)':36} {r['vertices']:8d} {r['points']:9d} "
              f"{r['observations']:8d} {r['single_s']:6.2f} ({r['single_cpu_s']:4.1f})   variance vs double: median "
              f"{e['median']:.1e}, 99 % {e['p99']:.1e}, max {e['max']:.1e}")
    if big:
        print(f"{'curtiss':10} {'1 M vertices (subdivided truth)':36} {big['vertices']:8d} {big['points']:9d} "
              f"{big['observations']:8d} {big['new_s']:6.2f} ({big['new_cpu_s']:4.1f}) {'':13} {'':13} {'':5} "
              f"{('met' if big['target_met'] else 'MISS') + ' 20':>7}"
              + (f"   before this session {big['session_baseline_s']:.2f} ({big['session_baseline_cpu_s']:.1f})"
                 if "session_baseline_s" in big else ""))
    print("slider preview (coarse GP + colours, median of 5 values; target 0.1 s): "
          + ", ".join(f"{r['preset']} {r['preview_s']:.3f} s (baseline {r.get('preview_baseline_s', float('nan')):.3f})"
                      for r in rows) + (f", 1 M vertices {big['preview_s']:.3f} s" if big else ""))
    for r in rows:
        if "session_baseline_s" in r:
            print(f"{r['preset']}: user path in process, gpis.py before this session ({SESSION_BASELINE[0]}) "
                  f"{r['session_baseline_s']:.2f} s ({r['session_baseline_cpu_s']:.2f} cpu), now {r['new_s']:.2f} s "
                  f"({r['new_cpu_s']:.2f} cpu): x{r['session_speedup_cpu']} in CPU, variances the same to "
                  f"{r['session_max_rel_difference']:.1e} (relative); the CLI as a process {r['cli_wall_s']:.2f} s wall, "
                  f"{r['cli_cpu_s']:.2f} s cpu")
    for r in rows:
        b = r["cli_breakdown"]
        print(f"{r['preset']}: where the CLI's {r['cli_wall_s']:.2f} s go, wall (cpu) s: start + imports "
              f"{b['start_and_imports_s']:.2f} ({b['start_and_imports_cpu_s']:.2f}; with a plain import of open3d "
              f"{b['start_and_imports_before_s']:.2f} ({b['start_and_imports_before_cpu_s']:.2f})), " + ", ".join(
                  f"{k[:-2].replace('_', ' ')} {v[0]:.2f} ({v[1]:.2f})" for k, v in b.items() if isinstance(v, list))
              + f"; open3d's import alone {b['open3d_import_alone_s']:.2f} ({b['open3d_import_alone_cpu_s']:.2f}), "
                f"without its viewer (dash, plotly) {b['open3d_without_viewer_s']:.2f} "
                f"({b['open3d_without_viewer_cpu_s']:.2f}){' (dash was imported!)' if b['dash_imported'] else ''}")
    for r in rows:
        m = r["merging_vs_every_point"]
        print(f"{r['preset']}: merged / every-point variance median {m['median_ratio']}, 10-90 % "
              f"{m['ratio_p10_p90']}, log correlation {m['log_correlation']}; J_avg {r['j_avg']}; "
              f"every point vs baseline max relative difference {r.get('every_point_matches_baseline_max_rel')}")
        if "per_component_log_normalized" in m:
            print(f"  per component (log-normalized variance): {m['per_component_log_normalized']}")
    print(f"bound on a patch ({bound['vertices']} vertices, {bound['points']} points within {bound['radius_m']} m): "
          + "; ".join(f"{k}: {v['observations']} observations, exact > fast at {v['exact_above_fast']}, "
                      f"fast > local at {v['fast_above_local']} vertices, median local - exact "
                      f"{v['median_local_minus_exact']:.3g}, local - fast {v['median_local_minus_fast']:.3g}"
                      for k, v in bound.items() if isinstance(v, dict) and "observations" in v)
          + "; " + "; ".join(f"{k}: exact > fast at {v['exact_above_fast']}, fast > local at {v['fast_above_local']}"
                             for k, v in bound.items() if isinstance(v, dict) and "observations" not in v)
          + "; fast / exact-over-every-point median: "
          + ", ".join(f"{k.split(':')[0]} {v}" for k, v in bound.items() if k.endswith("median")))
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    for m in mixed:
        e, r = m["mixed_vs_double_rel"], m["mixed-rounded_vs_double_rel"]
        print(f"{m['preset']:10} {'tried: mixed precision (refined)':36} the factorisations of {m['queries']:,} queries "
              f"of the user path, one thread, CPU us per query: double {m['double_us_per_query']}, single "
              f"{m['single_us_per_query']}, mixed {m['mixed_us_per_query']} (variance vs double: median "
              f"{e['median']:.1e}, max {e['max']:.1e}); residual against the float32 kernel: max {r['max']:.1e}")
    print("mixed precision on the bound patch, vertices beyond 1e-6 relative: " + "; ".join(
        f"{k}: exact > fast at {v['exact_above_fast']}, fast > local at {v['fast_above_local']} of {v['vertices']}"
        for k, v in mb.items()))
    result = {"user_path": rows, "published_sizes": reduced, "bound_patch": bound, "million_vertices": big,
              "mixed_precision": mixed, "mixed_precision_bound": mb,
              "baseline": BASELINE if old is not None else None,
              "session_baseline": SESSION_BASELINE[0] if session is not None else None,
              "load_average": os.getloadavg()[0], "load_average_start": load_start}
    (out / ("gpis_quick.json" if args.quick else "gpis.json")).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
