"""Hand edits of a mission (delete, add, re-solve) and their undo through the project."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.mission.mission import Mission, Vehicle
from hullplanner_app.core.planning.plan_edit import (add_station, coverage_pct, delete_station, resolve_job,
                                            station_from_pick)
from hullplanner_app.core.document.project import Project


def _square_mission() -> Mission:
    """Four stations on a 4 m square at 2 m depth; the leg 1 -> 2 has a detour waypoint."""
    xyz = np.array([[0.0, 0.0, -2.0], [4.0, 0.0, -2.0], [4.0, 4.0, -2.0], [0.0, 4.0, -2.0]])
    legs = [np.stack([xyz[0], xyz[1]]), np.array([xyz[1], [5.0, 2.0, -2.0], xyz[2]]),
            np.stack([xyz[2], xyz[3]]), np.stack([xyz[3], xyz[0]])]
    tour = SimpleNamespace(stations=xyz, order=np.arange(4), legs=legs)
    return Mission.from_tour(tour, [0.0, 0.5, 1.0, 1.5], Vehicle(speed_m_s=0.5, scan_s=10.0))


def test_delete_joins_the_neighbours_with_one_unchecked_leg_and_keeps_the_others():
    mission = _square_mission()
    edited, unchecked = delete_station(mission, 2)
    assert len(edited.stations) == 3
    assert [s.view for s in edited.stations] == [0, 1, 3]
    assert [round(s.heading_rad, 3) for s in edited.stations] == [0.0, 0.5, 1.5]
    # 1 -> 3 is new (straight, unchecked); 0 -> 1 and 3 -> 0 are the old legs
    assert unchecked == [1]
    assert edited.path_length_m == pytest.approx(4.0 + math.hypot(4, 4) + 4.0)
    assert edited.mission_time_s == pytest.approx(3 * 10.0 + edited.path_length_m / 0.5)
    # the result is a valid mission file
    again = Mission.from_dict(edited.to_dict())
    assert len(again.legs) == 3 and again.stations[2].view == 3
    with pytest.raises(InputError, match="no station 9"):
        delete_station(mission, 8)


def test_add_inserts_where_the_tour_grows_least_and_numbers_a_new_view():
    mission = _square_mission()
    edited, index, unchecked = add_station(mission, [2.0, -1.0, -2.0], math.pi / 2)
    assert index == 1  # between the stations at (0, 0) and (4, 0)
    assert edited.stations[1].view == 4 and edited.stations[1].dwell_s == 10.0
    assert unchecked == [0, 1]
    # the detour of the old leg 1 -> 2 is kept (now leg 2 -> 3)
    assert len(edited.legs[2].waypoints_m) == 3
    Mission.from_dict(edited.to_dict())


def test_pick_places_the_station_out_along_the_normal_looking_back():
    position, heading = station_from_pick([1.0, 2.0, -3.0], [0.0, -2.0, 0.0], clearance_m=1.5)
    assert np.allclose(position, [1.0, -0.5, -3.0])
    assert heading == pytest.approx(math.pi / 2)  # looking toward +y, at the point
    position, heading = station_from_pick([0.0, 0.0, -3.0], [0.0, 0.0, -1.0], clearance_m=1.0)
    assert np.allclose(position, [0.0, 0.0, -5.0]) and heading == 0.0


def test_plan_edit_is_undone_redone_and_saved_with_the_project(tmp_path):
    project = Project("p")
    before = _square_mission().to_dict()
    project.results["plan"] = {"meta": {"mission": before}, "arrays": {"candidate_views": np.zeros((5, 4))}}
    after, _ = delete_station(Mission.from_dict(before), 0)
    edit = project.replace_result_meta("plan", {"mission": after.to_dict()}, "plan", "deleted station 1")
    assert edit is not None and project.history.can_undo
    assert project.replace_result_meta("plan", {"mission": after.to_dict()}, "plan", "again") is None
    project.undo()
    assert len(project.results["plan"]["meta"]["mission"]["totals"]) and \
        project.results["plan"]["meta"]["mission"]["totals"]["stations"] == 4
    project.redo()
    assert project.results["plan"]["meta"]["mission"]["totals"]["stations"] == 3
    project.save(tmp_path / "p.hullproj")
    loaded = Project.load(tmp_path / "p.hullproj")
    assert loaded.results["plan"]["arrays"]["candidate_views"].shape == (5, 4)
    assert loaded.results["plan"]["meta"]["mission"]["totals"]["stations"] == 3
    loaded.undo()  # the loaded history still undoes the plan edit
    assert loaded.results["plan"]["meta"]["mission"]["totals"]["stations"] == 4


def test_resolve_routes_around_a_box_between_stations():
    # a 2 m cube centred at (0, 0, -3); three stations around it, two on opposite sides
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-4, -2)], np.float64)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    xyz = np.array([[-3.0, 0.0, -3.0], [3.0, 0.0, -3.0], [0.0, 3.0, -3.0]])
    straight = SimpleNamespace(stations=xyz, order=np.arange(3),
                               legs=[np.stack([xyz[k], xyz[(k + 1) % 3]]) for k in range(3)])
    mission = Mission.from_tour(straight, [0.0, math.pi, -math.pi / 2], Vehicle(clearance_m=0.5))
    doc = resolve_job(v, f, mission.to_dict(), {"clearance_m": 0.5, "workspace_low": np.array([-6, -6, -8.0]),
                                                "workspace_high": np.array([6, 6, -0.5]), "surface_z_m": -0.5,
                                                "rrt_time_limit_s": 1.0})
    resolved = Mission.from_dict(doc)
    blocked = [leg for leg in resolved.legs if {leg.from_station, leg.to_station} ==
               {next(s.index for s in resolved.stations if s.view == 0),
                next(s.index for s in resolved.stations if s.view == 1)}]
    assert blocked and len(blocked[0].waypoints_m) > 2  # the leg through the cube became a detour
    assert resolved.path_length_m > 6.0 + 2 * math.hypot(3, 3)
    assert {s.view: round(s.heading_rad, 3) for s in resolved.stations}[1] == round(math.pi, 3)


def test_coverage_counts_planned_views_only():
    areas = np.array([1.0, 1.0, 2.0, 4.0])
    indptr, indices = np.array([0, 2, 3]), np.array([0, 1, 2])
    inspectable = np.array([True, True, True, False])
    assert coverage_pct(indptr, indices, inspectable, areas, [0, 1]) == pytest.approx(100.0)
    assert coverage_pct(indptr, indices, inspectable, areas, [1, 7]) == pytest.approx(50.0)


def test_a_new_plan_forgets_the_old_plans_edits_but_not_the_cleaning():
    project = Project("p")
    project.set_cloud(PointCloud(np.zeros((4, 3))))
    project.set_layer("keep", [0], False, "crop")
    project.results["plan"] = {"meta": {"mission": 1}, "arrays": {}}
    project.replace_result_meta("plan", {"mission": 2}, "plan", "edit")
    project.set_layer("keep", [1], False, "crop")
    project.undo()  # the second crop is undone, the plan edit stays applied
    assert project.forget_result_edits("plan") == 1
    assert [e.kind for e in project.history.edits] == ["crop", "crop"] and project.history.position == 1
    project.redo()
    assert not project.layers["keep"][1]


def _cube_checker(clearance_m: float = 0.5):
    """A 2 m cube centred at (2, 2, -2) inside the square mission's stations, and the
    clearance check the planner would use around it."""
    from hullplanner_app.core.planning.paths import ClearanceChecker
    from tests.core.planning_fixtures import box

    cube = box(2.0, (2.0, 2.0, -2.0))
    return cube, ClearanceChecker(cube, clearance_m, [-6, -6, -8.0], [10, 10, -0.5], surface_z_m=-0.5)


def test_a_typed_position_replans_its_legs_and_a_position_in_the_clearance_is_refused():
    from hullplanner_app.core.planning.plan_edit import set_station

    mission = _square_mission()
    _, checker = _cube_checker()
    # out along -y: both new legs pass the cube clear of it, so none stays unchecked
    edited, unchecked = set_station(mission, 0, position_m=[0.0, -1.0, -2.0], checker=checker, planned_views=4)
    assert unchecked == [] and np.allclose(edited.stations[0].position_m, [0.0, -1.0, -2.0])
    assert edited.stations[0].view == 4  # no longer the planned view: not counted in coverage
    assert edited.legs[0].length_m == pytest.approx(math.hypot(4, 1))
    assert edited.legs[1].waypoints_m.shape == (3, 3)  # the untouched leg keeps its detour
    later = [s.arrival_s for s in edited.stations]
    assert later[1] == pytest.approx(10.0 + math.hypot(4, 1) / 0.5)
    # across the square: the leg to station 2 runs through the cube and stays unchecked
    edited, unchecked = set_station(mission, 0, position_m=[3.0, 4.5, -2.0], checker=checker)
    assert 0 in unchecked
    # into the cube's clearance, or above the water: refused with a sentence, nothing changed
    with pytest.raises(InputError, match=r"Station 1 cannot go to .* from the hull, closer than the clearance"):
        set_station(mission, 0, position_m=[2.0, 0.8, -2.0], checker=checker)
    with pytest.raises(InputError, match="inside the mesh|from the hull"):
        set_station(mission, 0, position_m=[2.0, 2.0, -2.0], checker=checker)
    with pytest.raises(InputError, match="above the water surface"):
        set_station(mission, 0, position_m=[0.0, 0.0, 0.5], checker=checker)


def test_heading_and_dwell_keep_the_legs_and_the_dwell_sets_the_times_and_the_qgc_hold(tmp_path):
    from hullplanner_app.core.base.geodesy import GeoOrigin
    from hullplanner_app.core.mission.export import export_mission, read_qgc_plan
    from hullplanner_app.core.planning.plan_edit import set_station

    mission = _square_mission()
    edited, unchecked = set_station(mission, 1, heading_rad=math.pi, dwell_s=42.0)
    assert unchecked == [] and [len(leg.waypoints_m) for leg in edited.legs] == [2, 3, 2, 2]
    assert edited.stations[1].heading_rad == pytest.approx(math.pi) and edited.stations[1].view == 4
    assert edited.mission_time_s == pytest.approx(mission.mission_time_s + 32.0)
    assert edited.stations[2].arrival_s == pytest.approx(mission.stations[2].arrival_s + 32.0)
    same, _ = set_station(mission, 1, dwell_s=42.0)
    assert same.stations[1].view == 1  # a longer hover looks where the planned view did
    with pytest.raises(InputError, match="hover time of station 2 must be zero or more"):
        set_station(mission, 1, dwell_s=-1.0)
    # the hover time is the waypoint's hold time (PARAM1) in the QGroundControl plan
    export_mission(edited.georeferenced(GeoOrigin(42.36, -71.05, 0.0, 90.0)), "qgc-plan", tmp_path / "m.plan")
    _, items = read_qgc_plan(tmp_path / "m.plan")
    holds = [i.params[0] for i in items if i.params[0] > 0]
    assert holds == [10.0, 42.0, 10.0, 10.0]


def test_move_in_order_and_insert_at_the_middle_of_a_leg():
    from hullplanner_app.core.planning.plan_edit import insert_after, move_in_order

    mission = _square_mission()
    _, checker = _cube_checker()
    moved, unchecked = move_in_order(mission, 3, 2)  # visit (0, 4) before (4, 4)
    assert [s.view for s in moved.stations] == [0, 1, 3, 2]
    assert [len(leg.waypoints_m) for leg in moved.legs][0] == 2 and unchecked == [1, 2, 3]
    # with the cube in the middle: the diagonal legs 1 -> 3 and 2 -> 0 pass through it
    _, unchecked = move_in_order(mission, 3, 2, checker=checker)
    assert unchecked == [1, 3]
    with pytest.raises(InputError, match="cannot move to place 5"):
        move_in_order(mission, 0, 4)
    # half-way along the detour leg 1 -> 2 (4, 0) -> (5, 2) -> (4, 4): at its bend
    inserted, index, unchecked = insert_after(mission, 1, checker=checker, planned_views=4)
    assert index == 2 and np.allclose(inserted.stations[2].position_m, [5.0, 2.0, -2.0])
    assert inserted.stations[2].view == 4 and inserted.stations[2].heading_rad == pytest.approx(0.5)
    assert unchecked == [] and len(inserted.stations) == 5
    assert inserted.path_length_m == pytest.approx(mission.path_length_m)
    Mission.from_dict(inserted.to_dict())
    with pytest.raises(InputError, match="Station 2 cannot go to"):
        insert_after(mission, 0, position_m=[2.0, 2.0, -2.0], checker=checker)


def test_a_station_placed_by_hand_counts_what_the_sonar_model_sees_from_it():
    """Two plates facing -y; the plan saw the first; a station moved to face the second
    adds its faces to the coverage, a deleted one's record goes with it."""
    from hullplanner_app.core.base.geometry import TriangleMesh
    from hullplanner_app.core.planning.plan_edit import hand_seen_faces, set_station, visibility_engine
    from hullplanner_app.core.planning.planner import PlanSettings
    from tests.core.planning_fixtures import plate

    a, b = plate((0.0, 0.0, -3.0)), plate((6.0, 0.0, -3.0))
    mesh = TriangleMesh(np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + len(a.vertices)]))
    xyz = np.array([[0.0, -2.5, -3.0], [-3.0, -6.0, -3.0]])
    tour = SimpleNamespace(stations=xyz, order=np.arange(2), legs=[xyz[[0, 1]], xyz[[1, 0]]])
    mission = Mission.from_tour(tour, [math.pi / 2, math.pi / 2])
    n_a = len(a.faces)
    indptr, indices = np.array([0, n_a, n_a]), np.arange(n_a)  # view 0 saw plate a, view 1 nothing
    inspectable, areas = np.ones(mesh.n_triangles, bool), mesh.face_areas()
    views = [s.view for s in mission.stations]
    assert coverage_pct(indptr, indices, inspectable, areas, views) == pytest.approx(50.0)
    engine = visibility_engine(mesh, PlanSettings(n_views=2).to_dict())
    moved, _ = set_station(mission, 1, position_m=[6.0, -2.5, -3.0], planned_views=2)
    seen = hand_seen_faces(engine, moved, planned_views=2)
    assert list(seen) == [2] and set(seen[2].tolist()) == set(range(n_a, mesh.n_triangles))
    assert coverage_pct(indptr, indices, inspectable, areas, [s.view for s in moved.stations],
                        seen) == pytest.approx(100.0)
    # known views are not seen again, and views no station has any more are dropped
    assert hand_seen_faces(engine, moved, 2, {2: [0], 9: [1]}) == {2: [0]}
    back, _ = delete_station(moved, 1)
    assert hand_seen_faces(engine, back, 2, seen) == {}


def test_replan_legs_routes_the_blocked_leg_around_and_keeps_the_order():
    from hullplanner_app.core.planning.plan_edit import move_in_order, replan_legs_job

    cube, checker = _cube_checker()
    mission = _square_mission()
    crossed, unchecked = move_in_order(mission, 3, 2, checker=checker)  # diagonals through the cube
    assert unchecked == [1, 3]
    kwargs = {"clearance_m": 0.5, "workspace_low": checker.low, "workspace_high": checker.high,
              "surface_z_m": -0.5, "rrt_time_limit_s": 1.0}
    doc = replan_legs_job(cube.vertices, cube.faces, crossed.to_dict(), kwargs)
    replanned = Mission.from_dict(doc)
    assert [s.view for s in replanned.stations] == [s.view for s in crossed.stations]  # the order as it was
    for k, leg in enumerate(replanned.legs):
        assert checker.polyline_free(leg.waypoints_m), k
        if k in (1, 3):
            assert len(leg.waypoints_m) > 2  # round the cube
        else:
            assert np.allclose(leg.waypoints_m, crossed.legs[k].waypoints_m, atol=1e-4)
    assert replanned.path_length_m > crossed.path_length_m
