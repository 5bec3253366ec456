"""Collision-checked legs, RRT detours and the tour repair loop.

Every clearance claim is checked independently of the planner's checker: the
wall's distance analytically (distance to an axis-aligned box), the stern's
with a separate open3d scene, both sampled every centimetre along each leg.
"""

from __future__ import annotations

import multiprocessing
import time

import numpy as np
import pytest

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.mesh_quality import distance_to, sample_surface
from hullplanner_app.core.base.errors import Cancelled
from hullplanner_app.core.planning.paths import (ClearanceChecker, PlanningError, plan_path,
                                        polyline_length)
from hullplanner_app.core.base.jobs import run_in_process
from hullplanner_app.core.survey.stern import build_stern
from hullplanner_app.core.planning.tour import plan_tour, plan_tour_job
from hullplanner_app.core.planning.tsp import solve_tsp, tour_length

WALL_LO, WALL_HI = np.array([-0.05, -2.0, -3.0]), np.array([0.05, 2.0, -0.5])
BOX = dict(workspace_low=[-3, -4, -4], workspace_high=[3, 4, 1])


def box_mesh(lo, hi) -> TriangleMesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return TriangleMesh(v, f)


def dense(polyline: np.ndarray, spacing_m: float = 0.01) -> np.ndarray:
    """Every centimetre along a polyline, corners included."""
    out = [polyline[:1]]
    for a, b in zip(polyline[:-1], polyline[1:]):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing_m)))
        out.append(a + np.linspace(0, 1, k + 1)[1:, None] * (b - a))
    return np.concatenate(out)


def distance_to_wall(p: np.ndarray) -> np.ndarray:
    """Exact distance from points to the solid wall box (0 inside)."""
    return np.linalg.norm(np.maximum(np.maximum(WALL_LO - p, p - WALL_HI), 0.0), axis=1)


@pytest.fixture(scope="module")
def wall_checker():
    return ClearanceChecker(box_mesh(WALL_LO, WALL_HI), 0.5, **BOX)


def test_wall_blocks_the_straight_leg_and_rrt_goes_around(wall_checker):
    a, b = np.array([-1.5, 0.0, -1.5]), np.array([1.5, 0.0, -1.5])
    assert not wall_checker.segment_free(a, b)
    path = plan_path(a, b, wall_checker, time_limit_s=2.0, seed=3)
    assert np.allclose(path[0], a) and np.allclose(path[-1], b) and len(path) >= 3
    assert polyline_length(path) > 3.0
    d = distance_to_wall(dense(path))
    # the stated guarantee, checked without the planner's checker
    assert d.min() >= wall_checker.guaranteed_clearance_m - 1e-6
    assert wall_checker.guaranteed_clearance_m >= 0.75 * 0.5
    assert distance_to_wall(path).min() >= 0.5 - 1e-6  # the waypoints keep the full clearance
    assert np.all(path[:, 2] <= 0.0)  # never above the water surface


def test_free_space_and_segment_checks(wall_checker):
    c = wall_checker
    assert c.points_free([[-1.5, 0, -1.5], [0, 0, -1.5], [0.3, 0, -1.5], [-1.5, 0, 0.5], [-1.5, 5, -1]]).tolist() == \
        [True, False, False, False, False]
    assert "inside" in c.why_not_free([0, 0, -1.5])
    assert "0.25 m from the hull" in c.why_not_free([0.3, 0, -1.5])
    assert "above the water surface" in c.why_not_free([-1.5, 0, 0.5])
    # beside the wall, and just too close to its end
    assert c.segment_free([-1.5, 2.6, -1.5], [1.5, 2.6, -1.5])
    assert not c.segment_free([-1.5, 2.4, -1.5], [1.5, 2.4, -1.5])
    starts = np.array([[-1.5, 2.6, -1.5], [-1.5, 2.4, -1.5], [-1.5, 0, -3.6]])
    ends = starts * [-1, 1, 1]
    assert c.segments_free(starts, ends).tolist() == [True, False, True]


def test_segment_check_guarantee_on_random_segments():
    """Passed segments keep clearance - step/2 (checked exactly); segments that keep
    the full clearance everywhere always pass."""
    lo, hi = np.array([-1.0, -1.0, -2.005]), np.array([1.0, 1.0, -1.995])  # a plate 1 cm thick
    c = ClearanceChecker(box_mesh(lo, hi), 0.4, step_m=0.2, workspace_low=[-3, -3, -4], workspace_high=[3, 3, 0])
    rng = np.random.default_rng(4)
    a = rng.uniform([-2.5, -2.5, -3.5], [2.5, 2.5, -0.5], (300, 3))
    b = rng.uniform([-2.5, -2.5, -3.5], [2.5, 2.5, -0.5], (300, 3))
    ends_free = c.points_free(a) & c.points_free(b)
    a, b = a[ends_free], b[ends_free]
    passed = c.segments_free(a, b)
    assert passed.tolist() == [c.segment_free(p, q) for p, q in zip(a, b)]
    least = np.array([np.linalg.norm(np.maximum(np.maximum(lo - d, d - hi), 0), axis=1).min()
                      for d in (dense(np.stack([p, q])) for p, q in zip(a, b))])
    assert 20 < passed.sum() < len(a) - 20  # both outcomes occur
    assert c.guaranteed_clearance_m == pytest.approx(0.3)
    assert least[passed].min() >= 0.3 - 1e-6
    assert passed[least >= 0.4 + 1e-6].all()


def test_bad_checker_settings_are_one_sentence():
    wall = box_mesh(WALL_LO, WALL_HI)
    with pytest.raises(InputError, match="at most half the clearance"):
        ClearanceChecker(wall, 0.5, step_m=0.3)
    with pytest.raises(InputError, match="clearance must be a positive"):
        ClearanceChecker(wall, 0.0)
    with pytest.raises(InputError, match="workspace box is empty"):
        ClearanceChecker(wall, 0.5, workspace_low=[-3, -3, 1], workspace_high=[3, 3, 2])


def test_waypoint_inside_the_hull_is_named(wall_checker):
    with pytest.raises(PlanningError) as info:
        plan_path([0.0, 0.0, -1.5], [1.5, 0.0, -1.5], wall_checker, names=("station 4", "station 9"))
    message = str(info.value)
    assert message == "Station 4 (0.00, 0.00, -1.50) m is inside the mesh (inside the hull), " \
                      "so no path can start or end there."


def test_unreachable_goal_fails_naming_both_ends():
    # a wall across the whole workspace: no way round
    c = ClearanceChecker(box_mesh([-0.05, -10, -10], [0.05, 10, 0.5]), 0.5, **BOX)
    with pytest.raises(PlanningError) as info:
        plan_path([-1.5, 0, -1.5], [1.5, 0, -1.5], c, time_limit_s=0.3, names=("station 1", "station 2"))
    assert str(info.value) == ("No collision-free path joins station 1 (-1.50, 0.00, -1.50) m and station 2 "
                               "(1.50, 0.00, -1.50) m within 0.3 s of RRT search (clearance 0.5 m).")
    # the tour names the pair it cannot avoid
    with pytest.raises(PlanningError) as info:
        plan_tour([[-1.5, 0, -1.5], [1.5, 0, -1.5]], c, rrt_time_limit_s=0.3)
    assert str(info.value) == ("No collision-free path joins station 0 (-1.50, 0.00, -1.50) m and station 1 "
                               "(1.50, 0.00, -1.50) m within 0.3 s of RRT search, and the tour cannot avoid it.")
    assert info.value.edges == [(0, 1)]


def test_cancel_stops_the_search(wall_checker):
    c = ClearanceChecker(box_mesh([-0.05, -10, -10], [0.05, 10, 0.5]), 0.5, **BOX)
    calls = []

    def cancel():
        calls.append(1)
        return len(calls) > 3

    with pytest.raises(Cancelled):
        plan_path([-1.5, 0, -1.5], [1.5, 0, -1.5], c, time_limit_s=600.0, cancel=cancel)


@pytest.fixture(scope="module")
def nantucket():
    mesh = build_stern("nantucket")
    checker = ClearanceChecker(mesh, 0.5)
    pts, face = sample_surface(mesh, 40, seed=11)
    stations = pts + 2.0 * mesh.face_normals()[face]  # 2 m stand-off along the outward normal
    stations = stations[checker.points_free(stations)][:14]
    return mesh, checker, stations


def test_tour_repair_around_the_nantucket_stern(nantucket):
    mesh, checker, stations = nantucket
    tour = plan_tour(stations, checker, solve_tsp, tsp_time_limit_s=0.5, rrt_time_limit_s=1.0, seed=0)
    n = len(stations)
    assert n >= 10 and sorted(tour.order.tolist()) == list(range(n)) and tour.order[0] == 0
    assert tour.converged and tour.rounds >= 2  # the first straight-line tour crossed the hull
    assert len(tour.blocked_edges) >= 1 and not tour.unconnected_edges
    assert len(tour.legs) == n
    for k, leg in enumerate(tour.legs):  # a closed chain through the stations in order
        assert np.allclose(leg[0], stations[tour.order[k]]) and np.allclose(leg[-1], stations[tour.order[(k + 1) % n]])
        assert tour.leg_lengths_m[k] == pytest.approx(np.linalg.norm(np.diff(leg, axis=0), axis=1).sum())
    assert tour.length_m == pytest.approx(tour.leg_lengths_m.sum())
    # independent dense check of every leg with a separate open3d scene
    d = distance_to(mesh, np.concatenate([dense(leg) for leg in tour.legs]))
    assert d.min() >= checker.guaranteed_clearance_m - 1e-4
    assert tour.mission_time_s() == pytest.approx(5.0 * n + tour.length_m / 0.25)
    assert tour.mission_time_s(scan_s=2.0, speed_m_s=0.5) == pytest.approx(2.0 * n + tour.length_m / 0.5)
    # the repaired tour is no shorter than the straight-line tour it replaced
    dist = np.linalg.norm(stations[:, None] - stations[None], axis=2)
    assert tour.length_m >= solve_tsp(dist, 0.5, 0).length - 1e-6


def test_two_stations_on_opposite_sides_detour_both_ways(nantucket):
    mesh, checker, _ = nantucket
    # port and starboard of the keel, level with the propeller shaft: the straight line cuts the hull
    stations = np.array([[-3.5, 4.0, -2.5], [3.5, 4.0, -2.5]])
    tour = plan_tour(stations, checker, rrt_time_limit_s=2.0)
    assert tour.blocked_edges == [(0, 1)]
    assert all(len(leg) >= 3 for leg in tour.legs)
    assert np.allclose(tour.legs[1], tour.legs[0][::-1])
    assert tour.length_m > 2 * 7.0
    d = distance_to(mesh, np.concatenate([dense(leg) for leg in tour.legs]))
    assert d.min() >= checker.guaranteed_clearance_m - 1e-4


def test_station_inside_the_hull_is_named(nantucket):
    mesh, checker, stations = nantucket
    bad = np.concatenate([stations[:2], [[0.0, 5.0, -1.0]], stations[2:4]])
    with pytest.raises(PlanningError) as info:
        plan_tour(bad, checker, solve_tsp)
    assert str(info.value) == ("Station 2 (0.00, 5.00, -1.00) m is inside the mesh (inside the hull), "
                               "so the tour cannot visit it.")
    assert info.value.stations == [2]




def test_worker_process_plans_and_can_be_cancelled():
    ctx = multiprocessing.get_context("spawn")
    wall = box_mesh(WALL_LO, WALL_HI)
    queue, unused = ctx.Queue(), ctx.Event()  # (kept referenced: the child opens it after start)
    job = ctx.Process(target=run_in_process, args=(queue, unused, plan_tour_job, (wall.vertices, wall.faces,
                                                                         [[-1.5, 0, -1.5], [1.5, 0, -1.5]]),
                                                 dict(BOX, clearance_m=0.5)))
    job.start()
    messages = [queue.get(timeout=120)]
    while messages[-1][0] not in ("done", "error", "cancelled"):
        messages.append(queue.get(timeout=120))
    job.join(30)
    assert messages[-1][0] == "done", messages[-1]
    tour = messages[-1][1]
    assert tour.blocked_edges == [(0, 1)] and distance_to_wall(dense(tour.legs[0])).min() >= 0.43
    assert any(m[0] == "progress" for m in messages)

    # no way round a full wall: the search would run for ten minutes unless the event stops it
    full = box_mesh([-0.05, -10, -10], [0.05, 10, 0.5])
    cancel = ctx.Event()
    job = ctx.Process(target=run_in_process, args=(queue, cancel, plan_tour_job, (full.vertices, full.faces,
                                                                         [[-1.5, 0, -1.5], [1.5, 0, -1.5]]),
                                                 dict(BOX, clearance_m=0.5, rrt_time_limit_s=600.0,
                                                      cancel_event=cancel)))
    job.start()
    message = queue.get(timeout=120)
    while message[0] == "progress" and "Planning around" not in message[2]:
        message = queue.get(timeout=120)
    time.sleep(0.5)
    cancel.set()
    while message[0] not in ("done", "error", "cancelled"):
        message = queue.get(timeout=60)
    job.join(30)
    assert message == ("cancelled",)


def test_cli_tour_writes_collision_free_legs(capsys, tmp_path, nantucket):
    import json

    from hullplanner_app.cli import main
    from hullplanner_app.core.io.fileio import write_mesh

    mesh, checker, _ = nantucket
    write_mesh(tmp_path / "stern.ply", mesh)
    (tmp_path / "stations.csv").write_text("x,y,z,heading\n-3.5,4.0,-2.5,0\n3.5,4.0,-2.5,3.14\n")
    code = main(["tour", str(tmp_path / "stern.ply"), str(tmp_path / "stations.csv"), "-o", str(tmp_path / "t.json"),
                 "--rrt-time-limit", "2", "--scan-s", "4", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    fig = json.loads(out)
    assert fig["stations"] == 2 and fig["blocked_edges"] == 1 and fig["converged"]
    assert fig["mission_time_s"] == pytest.approx(2 * 4 + fig["length_m"] / 0.25, abs=0.02)
    doc = json.loads((tmp_path / "t.json").read_text())
    legs = [np.array(leg["waypoints_m"]) for leg in doc["legs"]]
    assert [(leg["from"], leg["to"]) for leg in doc["legs"]] == [(0, 1), (1, 0)]
    assert sum(leg["length_m"] for leg in doc["legs"]) == pytest.approx(fig["length_m"], abs=1e-3)
    assert distance_to(mesh, np.concatenate([dense(leg) for leg in legs])).min() >= checker.guaranteed_clearance_m - 1e-3

    (tmp_path / "inside.csv").write_text("-3.5,4.0,-2.5\n0,5,-1\n")
    code = main(["tour", str(tmp_path / "stern.ply"), str(tmp_path / "inside.csv"), "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.strip() == (f"{tmp_path / 'inside.csv'}: station 1 (0.00, 5.00, -1.00) m is inside the mesh (inside "
                           "the hull), so the tour cannot visit it.")
    code = main(["tour", str(tmp_path / "stern.ply"), str(tmp_path / "missing.csv"), "--box", "1,2,3", "--json"])
    assert code == 2 and "--box needs 6 numbers" in capsys.readouterr().err
    (tmp_path / "bad.csv").write_text("1,2\n3,4\n")
    code = main(["tour", str(tmp_path / "stern.ply"), str(tmp_path / "bad.csv")])
    assert code == 2 and "bad.csv: must hold rows of at least x, y, z" in capsys.readouterr().err


def test_segment_halving_keeps_the_guarantee_near_a_curved_hull_and_settles_open_water_fast():
    """Segments grazing a sphere: every passing one keeps clearance - step/2 (dense
    exact check); a long leg far from it is settled by its two ends alone."""
    centre, radius = np.array([0.0, 0.0, -5.0]), 1.0
    from tests.core.planning_fixtures import sphere

    m = sphere(radius, centre, 30)
    c = ClearanceChecker(m, 0.4, step_m=0.2)
    rng = np.random.default_rng(11)
    a = centre + rng.uniform(-2.5, 2.5, (200, 3))
    b = centre + rng.uniform(-2.5, 2.5, (200, 3))
    ends_free = c.points_free(a) & c.points_free(b)
    a, b = a[ends_free], b[ends_free]
    passed = c.segments_free(a, b)
    least = np.array([distance_to(m, dense(np.stack([p, q]), 0.005)).min() for p, q in zip(a, b)])
    assert 10 < passed.sum() < len(a) - 10  # both outcomes occur
    assert least[passed].min() >= c.guaranteed_clearance_m - 1e-4
    assert passed[least >= 0.4 + 1e-3].all()
    before = c.distance_queries
    far = np.array([[-4.5, 3.0, -5.0], [4.5, 3.0, -5.0]])  # 9 m long, 2 m from the sphere at the closest
    assert c.segment_free(*far)
    assert c.distance_queries - before <= 8  # not 9 / 0.2 = 45 samples


def test_the_tour_loops_default_solver_repeats_and_warm_starts():
    from hullplanner_app.core.planning.tour import RepeatableSolver, tsp_kicks

    rng = np.random.default_rng(5)
    pts = rng.random((120, 3)) * [20.0, 8.0, 4.0]
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    first = [RepeatableSolver(), RepeatableSolver()]
    a, b = (s(d, 10.0, 3) for s in first)
    np.testing.assert_array_equal(a.order, b.order)  # same matrix and seed: same tour
    assert a.iterations == tsp_kicks(120)
    # a later round: the tour's first leg is blocked and costs a detour; both solvers agree again
    d2 = d.copy()
    i, j = int(a.order[0]), int(a.order[1])
    d2[i, j] = d2[j, i] = 50.0
    a2, b2 = (s(d2, 10.0, 3) for s in first)
    np.testing.assert_array_equal(a2.order, b2.order)
    assert a2.iterations == tsp_kicks(120) // 4 and a2.christofides_length == pytest.approx(tour_length(d2, a.order))
    assert a2.length < tour_length(d2, a.order)  # the warm start left the detoured leg
