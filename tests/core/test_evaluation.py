"""Evaluation: simulated measurements, coverage and reduction curves, files, executors."""

from __future__ import annotations

import csv
import json
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from hullplanner_app.core.planning.evaluation import (EvaluationSettings, MeasurementPool, coverage_pct, evaluate,
                                             reduction_pct, sighting_model, tsp_tour)
from hullplanner_app.core.base.mesh_quality import distance_to, sample_surface
from hullplanner_app.core.planning.roadmap import RoadmapSettings
from tests.core.planning_fixtures import exact_gp_variance, sphere


@pytest.fixture(scope="module")
def ball():
    mesh = sphere(1.0, (0, 0, -5), 6)
    pts, face = sample_surface(mesh, 60, seed=3)
    return mesh, pts, mesh.face_normals()[face]


def test_measurements_lie_on_the_seen_faces_one_layer_per_sighting(ball):
    mesh = ball[0]
    pool = MeasurementPool(mesh, points_per_m2=40, seed=1)
    counts = np.zeros(mesh.n_triangles, np.int64)
    counts[: mesh.n_triangles // 2] = 1
    once, normals = pool.measured(counts)
    counts[: mesh.n_triangles // 2] = 2
    twice, _ = pool.measured(counts)
    assert len(once) > 0 and len(twice) > 1.6 * len(once)
    assert distance_to(mesh, once).max() < 1e-5
    # on the seen half only: points are nearer to those faces than to the others
    seen_half = type(mesh)(mesh.vertices, mesh.faces[: mesh.n_triangles // 2])
    assert distance_to(seen_half, twice).max() < 1e-5
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    # same seed, same points
    np.testing.assert_array_equal(MeasurementPool(mesh, 40, 1).measured(counts)[0], twice)


def test_coverage_and_reduction_figures(ball):
    mesh, pts, nrm = ball
    areas = mesh.face_areas()
    half = np.arange(mesh.n_triangles) < mesh.n_triangles // 2
    assert coverage_pct(areas, half) == pytest.approx(100 * areas[half].sum() / areas.sum())
    assert coverage_pct(areas, half, inspectable=half) == pytest.approx(100.0)
    new, new_n = MeasurementPool(mesh, 30, 0).measured(half)
    r = reduction_pct(exact_gp_variance, pts, nrm, pts, nrm, new, new_n)
    r_more = reduction_pct(exact_gp_variance, pts, nrm, pts, nrm, *MeasurementPool(mesh, 30, 0).measured(half * 3))
    assert 0 < r < r_more < 100
    assert reduction_pct(exact_gp_variance, pts, nrm, pts, nrm, np.zeros((0, 3)), np.zeros((0, 3))) == 0.0


def test_tour_finds_the_circle():
    angles = np.random.default_rng(0).permutation(np.linspace(0, 2 * math.pi, 40, endpoint=False))
    points = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(40)]) * 10
    order, length = tsp_tour(points)
    assert sorted(order.tolist()) == list(range(40))
    assert length == pytest.approx(40 * 2 * 10 * math.sin(math.pi / 40), rel=1e-9)


def _settings(**kw):
    base = dict(rules=("coverage", "uncertainty", "random", "cost-aware"), seeds=(0, 1), max_mission_s=400.0,
                checkpoints=5, points_per_m2=3.0, roadmap=RoadmapSettings(redundancy=3))
    base.update(kw)
    return EvaluationSettings(**base)


def test_evaluation_curves_files_and_summary(ball, tmp_path):
    mesh, pts, nrm = ball
    settings = _settings()
    with ThreadPoolExecutor(2) as pool:
        result = evaluate(mesh, exact_gp_variance, pts, nrm, settings=settings, executor=pool, out_dir=tmp_path)
    rules = result["rules"]
    assert set(rules) == set(settings.rules)
    for run in result["runs"]:
        rows = sorted(run["rows"], key=lambda r: r["views"])
        times = [r["mission_time_s"] for r in rows]
        cover = [r["coverage_pct"] for r in rows]
        assert times == sorted(times) and times[-1] <= settings.max_mission_s + 1e-6
        assert all(b >= a - 1e-9 for a, b in zip(cover, cover[1:]))  # coverage never drops
        assert all(0 <= r["reduction_pct"] < 100 for r in rows)
    # the coverage rule reaches full coverage of what can be seen, and reports when
    assert rules["coverage"]["final_coverage_pct"] == pytest.approx(100.0)
    assert rules["coverage"]["t99_coverage_s"] is not None and rules["coverage"]["t99_coverage_s"] > 0
    assert set(rules["uncertainty"]["reduction_pct_at"]) == {f"{t:g}" for t in settings.times()}
    # files
    with open(tmp_path / "curves.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert {r["rule"] for r in rows} == set(settings.rules) and {r["seed"] for r in rows} == {"0", "1"}
    for name in ("reduction.png", "coverage.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "summary.json").read_text())["rules"] == json.loads(json.dumps(rules))


def test_uncertainty_rule_reduces_more_than_coverage_after_full_coverage(ball):
    mesh, pts, nrm = ball
    settings = _settings(rules=("coverage", "uncertainty"), seeds=(0,), max_mission_s=600.0,
                         report_times_s=(600.0,), checkpoints=4)
    with ThreadPoolExecutor(1) as pool:
        rules = evaluate(mesh, exact_gp_variance, pts, nrm, settings=settings, executor=pool)["rules"]
    assert rules["uncertainty"]["reduction_pct_at"]["600"] > rules["coverage"]["reduction_pct_at"]["600"]


def test_evaluate_fits_alpha_and_runs_the_uncertainty_rule_with_it(ball):
    mesh, pts, nrm = ball
    from hullplanner_app.core.planning.planner import gpis_variance  # the app's GP: the fit needs ~70 predictions

    settings = _settings(rules=("coverage", "uncertainty"), seeds=(0,), checkpoints=2, max_mission_s=150.0,
                         fit_alpha=True, points_per_m2=5.0)
    with ThreadPoolExecutor(1) as pool:
        result = evaluate(mesh, gpis_variance, pts, nrm, settings=settings, executor=pool)
    fitted = result["alpha_fit"]["alpha"]
    assert result["alpha"] == fitted and fitted != settings.alpha
    assert result["alpha_fit"]["samples"] > 0
    assert all(run["alpha"] == fitted for run in result["runs"])


def test_sighting_model_credits_what_unseeable_faces_lose_to_the_seeable_faces_next_to_them():
    from tests.core.planning_fixtures import plate

    mesh = plate((0.0, 0.0, -5.0), normal_axis=2, half_m=2.0, n=8)  # 4 m x 4 m, no prior data: variance 1
    x = mesh.vertices[mesh.faces].mean(axis=1)[:, 0]
    inspectable = x < 0  # no view sees the half x > 0
    none = np.zeros((0, 3))
    model = sighting_model(mesh, exact_gp_variance, none, none, 20.0, inspectable)
    gain = model.first_gain / mesh.face_areas()
    assert (model.first_gain[~inspectable] == 0).all() and (model.precision[~inspectable] == 0).all()
    assert (model.precision[inspectable] > 0).all()
    # measuring next to the unseeable half also lowers its variance: those faces get the credit
    assert gain[inspectable & (x > -0.5)].mean() > 1.5 * gain[inspectable & (x < -1.5)].mean()
    # nothing is lost or made up: the credits add up to what seeing the inspectable half once removes
    layer_free = sighting_model(mesh, exact_gp_variance, none, none, 20.0, inspectable, share_k=1)
    assert model.first_gain.sum() == pytest.approx(layer_free.first_gain.sum(), rel=1e-9)


@pytest.mark.slow
def test_runs_in_the_default_process_pool(ball):
    mesh, pts, nrm = ball
    settings = _settings(rules=("random", "exact-gain"), seeds=(0,), checkpoints=2, max_mission_s=150.0)
    result = evaluate(mesh, exact_gp_variance, pts, nrm, settings=settings)
    assert {r["rule"] for r in result["runs"]} == {"random", "exact-gain"}
    assert all(r["views"] > 0 for r in result["runs"])


@pytest.mark.slow  # about 10 s: the cluster's two worker processes start and import HullPlanner
def test_runs_on_a_dask_cluster_through_the_scheduler_executor(ball):
    """evaluate's seeds x rules as tasks on a dask.distributed LocalCluster (what
    `evaluate --scheduler ADDRESS` does on a real one)."""
    distributed = pytest.importorskip("distributed")
    from hullplanner_app.core.planning.evaluation import scheduler_executor

    mesh, pts, nrm = ball
    settings = _settings(rules=("coverage", "random"), seeds=(0, 1), checkpoints=2, max_mission_s=150.0)
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        executor = scheduler_executor(cluster.scheduler_address)
        client = executor._client
        try:
            result = evaluate(mesh, exact_gp_variance, pts, nrm, settings=settings, executor=executor)
            executed = client.run(lambda dask_worker: dask_worker.state.executed_count)
        finally:
            executor.shutdown()
        assert client.status == "closed"
    assert sorted((r["rule"], r["seed"]) for r in result["runs"]) == [("coverage", 0), ("coverage", 1),
                                                                      ("random", 0), ("random", 1)]
    assert all(r["views"] > 0 for r in result["runs"])
    assert len(executed) == 2 and sum(executed.values()) >= 6  # 2 roadmaps + 4 runs, on the cluster's workers
    assert result["rules"]["coverage"]["final_coverage_pct"] == pytest.approx(100.0)


def test_an_unreachable_scheduler_is_one_sentence_naming_it():
    pytest.importorskip("distributed")
    from hullplanner_app.core.base.errors import InputError
    from hullplanner_app.core.planning.evaluation import scheduler_executor

    with pytest.raises(InputError, match=r"(?i)cannot reach the dask scheduler at tcp://127\.0\.0\.1:9"):
        scheduler_executor("tcp://127.0.0.1:9", timeout_s=1.0)
