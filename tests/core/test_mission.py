"""The mission file and its exports: what the operator takes to the boat.

Round trips of every format; the QGC files checked field by field against
the published definitions (mavlink.io "File Formats", QGroundControl's plan
format and loader); the geodetic conversion against known values; and the
one-sentence errors for broken files.
"""

from __future__ import annotations

import base64
import json
import math
import re

import numpy as np
import pytest

from hullplanner_app.cli import main
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.mission.export import (CSV_COLUMNS, csv_text, export_mission, qgc_plan_document, qgc_wpl_text,
                                         read_csv, read_qgc_plan, read_qgc_wpl, route)
from hullplanner_app.core.base.geodesy import (GeoOrigin, meridian_radius_m, parse_origin, prime_vertical_radius_m)
from hullplanner_app.core.mission.mission import Mission, Sonar, Vehicle, read_mission
from hullplanner_app.core.planning.paths import ClearanceChecker
from hullplanner_app.core.document.project import Project
from hullplanner_app.core.mission.report import report_html, tour_png
from hullplanner_app.core.planning.tour import Tour, plan_tour
from tests.core.test_paths import BOX, box_mesh
from hullplanner_app.core.planning.tsp import solve_tsp

ORIGIN = GeoOrigin(42.3601, -71.0589, 0.5, 37.0)  # a berth in Boston, hull's bow at 37 degrees true
WALL_LO, WALL_HI = np.array([-0.05, -2.0, -3.0]), np.array([0.05, 2.0, -0.5])


def small_tour() -> Tour:
    """Three stations; the first leg has one detour waypoint; closed."""
    st = np.array([[2.0, 0.0, -1.0], [0.0, 3.0, -1.5], [-2.0, 0.0, -2.0]])
    legs = [np.array([st[0], [2.0, 2.0, -1.2], st[1]]), np.array([st[1], st[2]]), np.array([st[2], st[0]])]
    lengths = np.array([np.linalg.norm(np.diff(leg, axis=0), axis=1).sum() for leg in legs])
    return Tour(st, np.array([0, 1, 2]), legs, lengths)


@pytest.fixture
def mission() -> Mission:
    return Mission.from_tour(small_tour(), [0.0, math.pi / 2, math.pi], origin=ORIGIN, planner_rule="uncertainty",
                             settings={"views": np.int64(3), "alpha": 2.0, "weights": np.ones(2)})


@pytest.fixture(scope="module")
def planned():
    """A real tour from the planner: stations on both sides of a wall, so RRT detours."""
    checker = ClearanceChecker(box_mesh(WALL_LO, WALL_HI), 0.5, **BOX)
    stations = np.array([[-1.5, 0.0, -1.5], [1.5, 0.5, -1.5], [1.5, -1.0, -2.0], [-1.5, -1.2, -1.0]])
    tour = plan_tour(stations, checker, solve_tsp, tsp_time_limit_s=0.1, rrt_time_limit_s=1.0, seed=1)
    headings = np.array([0.0, math.pi, math.pi, 0.0])  # every station faces the wall
    return tour, Mission.from_tour(tour, headings, Vehicle(clearance_m=0.5), ORIGIN, "coverage")


# -- the mission file ------------------------------------------------------------------------
def test_mission_times_follow_the_tour(planned):
    tour, m = planned
    assert tour.blocked_edges  # the wall forces detours, which the mission must carry
    assert m.path_length_m == pytest.approx(tour.length_m)
    assert m.mission_time_s == pytest.approx(tour.mission_time_s(5.0, 0.25))
    assert [s.view for s in m.stations] == [int(i) for i in tour.order]
    t = 0.0
    for s, leg in zip(m.stations, m.legs):
        assert s.arrival_s == pytest.approx(t)
        assert leg.departure_s == pytest.approx(t + 5.0)
        t += 5.0 + leg.length_m / 0.25
    assert m.legs[-1].to_station == 0  # back to the start
    transit = [p for p in route(m) if p.kind == "transit"]
    assert len(transit) == sum(len(leg) - 2 for leg in tour.legs) > 0


def test_mission_json_round_trip(mission, tmp_path):
    path = tmp_path / "mission.json"
    figures = mission.write(path)
    assert figures["stations"] == 3 and figures["georeferenced"]
    back = Mission.read(path)
    assert len(back.stations) == 3 and len(back.legs) == 3
    for a, b in zip(mission.stations, back.stations):
        assert np.allclose(a.position_m, b.position_m, atol=1e-4)
        assert b.heading_rad == pytest.approx(a.heading_rad, abs=1e-7)
        assert (b.dwell_s, b.view, b.index) == (a.dwell_s, a.view, a.index)
        assert b.arrival_s == pytest.approx(a.arrival_s, abs=1e-3)
        assert b.sonar == a.sonar
    for a, b in zip(mission.legs, back.legs):
        assert np.allclose(a.waypoints_m, b.waypoints_m, atol=1e-4)
        assert b.length_m == pytest.approx(a.length_m, abs=1e-4)
    assert back.origin == mission.origin and back.vehicle == mission.vehicle
    assert back.provenance["planner_rule"] == "uncertainty"
    assert back.provenance["settings"] == {"views": 3, "alpha": 2.0, "weights": [1.0, 1.0]}
    assert back.mission_time_s == pytest.approx(mission.mission_time_s, abs=1e-3)
    doc = json.loads(path.read_text())
    assert (doc["format"], doc["version"]) == ("hullplanner-mission", 2)
    assert [i["type"] for i in doc["items"]] == ["station", "leg"] * 3
    # compass heading: hull +x (starboard) on a ship heading 37 deg true points at 127 deg
    assert doc["items"][0]["compass_heading_deg"] == pytest.approx(127.0)
    assert doc["items"][2]["compass_heading_deg"] == pytest.approx(37.0)


def test_own_sonar_and_hover_times_round_trip(tmp_path):
    vehicle = Vehicle(speed_m_s=0.5, scan_s=8.0, clearance_m=0.8, sonar=Sonar(-60.0, 45.0, 20.0, 0.5, 6.0))
    tour = small_tour()
    m = Mission.from_tour(tour, [0.0, 1.0, 2.0], vehicle, dwell_s=[3.0, 4.0, 12.0])
    assert m.mission_time_s == pytest.approx(19.0 + tour.length_m / 0.5)
    assert [s.arrival_s for s in m.stations] == pytest.approx(
        [0.0, 3.0 + tour.leg_lengths_m[0] / 0.5, 7.0 + tour.leg_lengths_m[:2].sum() / 0.5])
    m.write(tmp_path / "m.json")
    back = Mission.read(tmp_path / "m.json")
    assert back.vehicle == vehicle and [s.dwell_s for s in back.stations] == [3.0, 4.0, 12.0]
    assert all(s.sonar == vehicle.sonar for s in back.stations)
    with pytest.raises(InputError, match="sweeps pitch from 45 to -60 degrees"):
        Mission.from_tour(tour, [0.0, 1.0, 2.0], Vehicle(sonar=Sonar(45.0, -60.0)))


def test_mission_without_origin_round_trips_and_refuses_geodetic_exports(tmp_path):
    m = Mission.from_tour(small_tour(), [0.0, 1.0, 2.0])
    back = Mission.read(m.write(tmp_path / "m.json") and tmp_path / "m.json")
    assert back.origin is None and back.compass_headings_deg() is None
    with pytest.raises(InputError, match="needs the hull frame's geodetic origin"):
        qgc_wpl_text(back)
    rows = read_csv(_write(tmp_path / "m.csv", csv_text(back)))
    assert rows[0]["lat"] is None and rows[0]["depth"] == pytest.approx(1.0)  # depth below the waterline


def test_a_project_without_a_plan_has_no_mission(tmp_path):
    # a planned project's mission is exported in tests/core/test_planner.py (plan --project-out, then export)
    with pytest.raises(InputError, match="holds no mission yet"):
        read_mission(Project("empty").save(tmp_path / "e.hullproj"))


def _write(path, text):
    path.write_text(text)
    return path


def _broken(doc: dict, change) -> dict:
    doc = json.loads(json.dumps(doc))
    change(doc)
    return doc


BROKEN = [
    (lambda d: d["items"][6].pop("heading_deg"), "m.json: station 3 has no heading."),
    (lambda d: d.update(version=3), "m.json: was written by a newer HullPlanner (mission format version 3; this "
                                    "version reads up to 2), so update HullPlanner to read it."),
    (lambda d: d["items"][1]["waypoints_m"][1].pop(), "m.json: leg 0 must list at least two waypoints of x, y, z "
                                                      "in metres."),
    (lambda d: d["items"][2].update(x_m="port"), "m.json: station 1 has a x_m that is not a finite number."),
    (lambda d: d["items"][4].update(dwell_s=-1), "m.json: station 2 has a negative hover time."),
    (lambda d: d["vehicle"].update(speed_m_s=0), "m.json: the vehicle speed must be a positive number of m/s."),
    (lambda d: d["hull_frame"].update(ship_heading_deg=None),
     "m.json: has a geodetic origin but no ship_heading_deg (the true bearing of the hull's +y axis)."),
    (lambda d: d.update(format="something-else"), "m.json: is not a HullPlanner mission (no \"format\": "
                                                  "\"hullplanner-mission\")."),
]


def _four_station_doc() -> dict:
    st = np.array([[2.0, 0.0, -1.0], [0.0, 3.0, -1.5], [-2.0, 0.0, -2.0], [0.0, -2.0, -1.0]])
    legs = [np.stack([st[k], st[(k + 1) % 4]]) for k in range(4)]
    tour = Tour(st, np.arange(4), legs, np.array([np.linalg.norm(leg[1] - leg[0]) for leg in legs]))
    return Mission.from_tour(tour, [0.0, 1.0, 2.0, 3.0], origin=ORIGIN).to_dict()


@pytest.mark.parametrize("change, sentence", BROKEN)
def test_broken_mission_files_give_one_sentence(tmp_path, monkeypatch, change, sentence):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "m.json", json.dumps(_broken(_four_station_doc(), change)))
    with pytest.raises(InputError) as info:
        Mission.read("m.json")
    assert str(info.value) == sentence


def test_damaged_mission_files(tmp_path, monkeypatch, mission):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError, match=r"^nope.json: does not exist\.$"):
        Mission.read("nope.json")
    _write(tmp_path / "cut.json", mission.to_json()[:200])
    with pytest.raises(InputError, match=r"^cut.json: is not valid JSON \(line \d+"):
        Mission.read("cut.json")
    doc = mission.to_dict()
    doc["items"][1]["waypoints_m"][-1] = [9.0, 9.0, -1.0]  # the leg no longer reaches station 1
    _write(tmp_path / "moved.json", json.dumps(doc))
    with pytest.raises(InputError, match=r"^moved.json: leg 0 gives a length of"):
        Mission.read("moved.json")
    doc = mission.to_dict()
    doc["totals"]["mission_time_s"] += 60
    _write(tmp_path / "time.json", json.dumps(doc))
    with pytest.raises(InputError, match=r"^time.json: gives a mission time of .* but its stations and legs add up"):
        Mission.read("time.json")


def test_schema_accepts_what_we_write_and_rejects_broken_files(mission):
    jsonschema = pytest.importorskip("jsonschema")
    from pathlib import Path

    schema = json.loads((Path(__file__).parents[2] / "docs" / "mission.schema.json").read_text())
    validator = jsonschema.Draft202012Validator(schema)
    validator.check_schema(schema)
    assert not list(validator.iter_errors(mission.to_dict()))
    assert not list(validator.iter_errors(Mission.from_tour(small_tour(), [0, 1, 2]).to_dict()))  # no origin
    for change, _ in BROKEN:
        assert list(validator.iter_errors(_broken(_four_station_doc(), change))), change


# -- geodesy ------------------------------------------------------------------------------------
def test_geodetic_conversion_against_known_values():
    # one degree of latitude at 45 deg is 111,132 m (WGS84 meridian radius of curvature)
    assert meridian_radius_m(45.0) * math.pi / 180 == pytest.approx(111_132.0, abs=1.0)
    o = GeoOrigin(45.0, 0.0, 0.0, 0.0)  # ship heading 0: hull +y is north, +x east
    lat, lon, depth = o.hull_to_geodetic([[0.0, 100.0, -3.0]])[0]
    assert (lat - 45.0) * 111_132.0 == pytest.approx(100.0, abs=0.01)
    assert (lat - 45.0) == pytest.approx(math.degrees(100.0 / meridian_radius_m(45.0)), abs=1e-8)  # ~1 mm
    assert lon == pytest.approx(0.0, abs=1e-12) and depth == pytest.approx(3.0)
    # 100 m east on the equator: 100 / a radians of longitude, latitude unchanged
    lat, lon, _ = GeoOrigin(0.0, 0.0).hull_to_geodetic([[100.0, 0.0, 0.0]])[0]
    assert lon == pytest.approx(math.degrees(100.0 / 6378137.0), abs=1e-10) and abs(lat) < 1e-12
    # 100 m east at 60 deg: the parallel's radius is N cos(lat)
    _, lon, _ = GeoOrigin(60.0, 10.0).hull_to_geodetic([[100.0, 0.0, 0.0]])[0]
    assert (lon - 10.0) == pytest.approx(math.degrees(100.0 / (prime_vertical_radius_m(60.0) * 0.5)), rel=1e-6)


def test_ship_heading_turns_the_hull_frame():
    o = GeoOrigin(10.0, 20.0, 0.0, 90.0)  # bow pointing east
    east_north = o.hull_to_east_north([[0.0, 10.0], [10.0, 0.0]])
    assert np.allclose(east_north, [[10.0, 0.0], [0.0, -10.0]])  # forward = east, starboard = south
    assert np.allclose(o.compass_heading_deg([math.pi / 2, 0.0, math.pi]), [90.0, 180.0, 0.0])
    assert np.allclose(o.hull_heading_rad(o.compass_heading_deg([0.3, -2.0])), [0.3, -2.0])
    rng = np.random.default_rng(0)
    pts = rng.uniform([-70, -70, -10], [70, 70, 0], (50, 3))
    for origin in (ORIGIN, GeoOrigin(-33.9, 151.2, 2.0, 271.5), GeoOrigin(78.2, 15.6, 0.0, 180.0)):
        back = origin.geodetic_to_hull(origin.hull_to_geodetic(pts))
        assert np.abs(back - pts).max() < 1e-6  # micrometres over 100 m


def test_origin_option_parsing():
    assert parse_origin("42.36, -71.06, 1.5", 400.0) == GeoOrigin(42.36, -71.06, 1.5, 40.0)
    assert parse_origin("42.36,-71.06").depth_m == 0.0
    for bad in ("42.36", "north,west", "95,0,0"):
        with pytest.raises(InputError):
            parse_origin(bad, 0.0)


# -- QGroundControl WPL 110 -------------------------------------------------------------------------
def test_wpl_lines_follow_the_published_definition(mission, tmp_path):
    text = qgc_wpl_text(mission)
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    points = route(mission)
    assert len(lines) == 2 + len(points)  # header, home, one line per waypoint
    for k, line in enumerate(lines[1:]):
        fields = line.split("\t")
        assert len(fields) == 12 and " " not in line
        assert int(fields[0]) == k
        values = [float(f) for f in fields]
        assert all(math.isfinite(v) for v in values)
    home = lines[1].split("\t")
    assert home[1:4] == ["1", "0", "16"]  # current, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT
    assert (float(home[8]), float(home[9]), float(home[10])) == (ORIGIN.lat_deg, ORIGIN.lon_deg, 0.0)
    for line, p in zip(lines[2:], points):
        f = line.split("\t")
        assert f[1:4] == ["0", "3", "16"] and f[11] == "1"  # MAV_FRAME_GLOBAL_RELATIVE_ALT, autocontinue
        assert float(f[4]) == (5.0 if p.kind == "station" else 0.0)  # hold time (s)
        assert float(f[7]) == pytest.approx(p.compass_deg)  # yaw, degrees true
        assert float(f[10]) == pytest.approx(-p.depth_m)  # depth as negative altitude relative to home
    assert [p.kind for p in points] == ["station", "transit", "station", "station", "return"]


def test_wpl_round_trip(mission, tmp_path):
    path = tmp_path / "m.waypoints"
    figures = export_mission(mission, "qgc-wpl", path)
    assert figures["format"] == "qgc-wpl" and figures["waypoints"] == 5
    home, items = read_qgc_wpl(path)
    assert home.current and home.frame == 0
    origin = GeoOrigin(home.params[4], home.params[5], mission.origin.depth_m, mission.origin.ship_heading_deg)
    # altitude is relative to home on the surface, so depth = -altitude
    xyz = origin.geodetic_to_hull([[i.params[4], i.params[5], -i.params[6]] for i in items])
    points = route(mission)
    assert np.abs(xyz - np.array([p.position_m for p in points])).max() < 1e-3  # millimetres
    assert [i.params[0] for i in items] == [p.hold_s for p in points]
    headings = origin.hull_heading_rad([i.params[3] for i in items])
    assert np.allclose(np.cos(headings - [p.heading_rad for p in points]), 1.0)


def test_the_vehicle_side_reads_the_wpl_file_as_written(mission, tmp_path):
    """pymavlink's own mission loader (what MAVProxy and ArduSub tooling use) reads the
    exported file: every waypoint with its frame, hold time, yaw and position."""
    from pymavlink import mavwp
    path = tmp_path / "m.waypoints"
    export_mission(mission, "qgc-wpl", path)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(route(mission)) + 1  # home, then one item per waypoint
    home = loader.wp(0)
    assert (home.command, home.frame, home.current) == (16, 0, 1)
    assert (home.x, home.y) == pytest.approx((ORIGIN.lat_deg, ORIGIN.lon_deg))
    for k, p in enumerate(route(mission), start=1):
        item = loader.wp(k)
        assert (item.seq, item.command, item.frame, item.autocontinue) == (k, 16, 3, 1)
        assert item.param1 == p.hold_s and item.param4 == pytest.approx(p.compass_deg)
        assert (item.x, item.y, item.z) == pytest.approx((p.lat_deg, p.lon_deg, -p.depth_m))


def test_wpl_reader_names_the_bad_line(tmp_path):
    path = _write(tmp_path / "bad.waypoints", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t0\t1\n"
                                               "1 0 3 16 0 0 0 0 1 2 -1 1\n")
    with pytest.raises(InputError, match=r"line 3 has 1 TAB-separated fields; QGC WPL 110 lines have 12\.$"):
        read_qgc_wpl(path)
    with pytest.raises(InputError, match="is not a QGC WPL 110 waypoint file"):
        read_qgc_wpl(_write(tmp_path / "x.waypoints", "QGC WPL 120\n"))


# -- QGroundControl .plan ------------------------------------------------------------------------------
def test_plan_is_what_qgroundcontrol_loads(mission, tmp_path):
    path = tmp_path / "m.plan"
    export_mission(mission, "qgc-plan", path)
    doc = json.loads(path.read_text())  # strict JSON: no NaN, no Infinity
    assert "NaN" not in path.read_text()
    assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "QGroundControl")
    m = doc["mission"]
    assert (m["version"], m["firmwareType"], m["vehicleType"]) == (2, 3, 12)  # ArduPilot, MAV_TYPE_SUBMARINE
    assert m["cruiseSpeed"] == m["hoverSpeed"] == 0.25 and m["globalPlanAltitudeMode"] == 1
    assert m["plannedHomePosition"] == [ORIGIN.lat_deg, ORIGIN.lon_deg, 0.0]
    assert doc["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert doc["rallyPoints"] == {"points": [], "version": 2}
    points = route(mission)
    assert len(m["items"]) == len(points)
    for k, (item, p) in enumerate(zip(m["items"], points), start=1):
        assert set(item) == {"AMSLAltAboveTerrain", "Altitude", "AltitudeMode", "autoContinue", "command", "doJumpId",
                             "frame", "params", "type"}
        assert (item["type"], item["command"], item["frame"], item["doJumpId"]) == ("SimpleItem", 16, 3, k)
        assert item["autoContinue"] is True and item["AltitudeMode"] == 1 and item["AMSLAltAboveTerrain"] is None
        assert len(item["params"]) == 7 and all(isinstance(v, (int, float)) for v in item["params"])
        assert item["params"][6] == item["Altitude"] == pytest.approx(-p.depth_m)
        assert item["params"][0] == p.hold_s and item["params"][3] == pytest.approx(p.compass_deg)
    # the reader applies QGroundControl's own checks and gives the same items back
    home, items = read_qgc_plan(path)
    assert home == m["plannedHomePosition"]
    assert [list(i.params) for i in items] == [item["params"] for item in m["items"]]


def test_plan_reader_rejects_what_qgroundcontrol_rejects(mission, tmp_path):
    doc = qgc_plan_document(mission)
    cases = [(lambda d: d["mission"]["items"][0]["params"].pop(), "mission item 0 has 6 params; a SimpleItem has 7"),
             (lambda d: d["mission"]["items"][1].pop("autoContinue"), "mission item 1 has no autoContinue"),
             (lambda d: d["mission"].pop("firmwareType"), "the mission has no firmwareType"),
             (lambda d: d.update(fileType="Mission"), "is not a QGroundControl plan")]
    for change, message in cases:
        with pytest.raises(InputError, match=re.escape(message)):
            read_qgc_plan(_write(tmp_path / "b.plan", json.dumps(_broken(doc, change))))


def test_yaw_commands_for_ardusub(mission, tmp_path):
    doc = qgc_plan_document(mission, yaw_commands=True)
    items = doc["mission"]["items"]
    points = route(mission)
    stations = [p for p in points if p.kind == "station"]
    assert len(items) == len(points) + len(stations)
    yaw = [(k, item) for k, item in enumerate(items) if item["command"] == 115]
    assert len(yaw) == len(stations)
    for (k, item), p in zip(yaw, stations):
        before = items[k - 1]  # right after the station's own waypoint
        assert before["command"] == 16 and before["params"][0] == 5.0
        assert item["frame"] == 2 and item["params"] == [pytest.approx(p.compass_deg), 0, 0, 0, 0, 0, 0]
        assert "Altitude" not in item
    assert [item["doJumpId"] for item in items] == list(range(1, len(items) + 1))
    read_qgc_plan(_write(tmp_path / "y.plan", json.dumps(doc)))  # still what QGroundControl loads
    path = tmp_path / "y.waypoints"
    figures = export_mission(mission, "qgc-wpl", path, yaw_commands=True)
    assert (figures["waypoints"], figures["mission_items"]) == (len(points), len(points) + len(stations))
    _, wpl = read_qgc_wpl(path)
    assert [i.command for i in wpl] == [16, 115, 16, 16, 115, 16, 115, 16]


def test_waypoints_at_the_surface_are_refused(tmp_path):
    st = np.array([[2.0, 0.0, -1.0], [0.0, 3.0, 0.0]])  # station 1 on the waterline
    tour = Tour(st, np.arange(2), [st.copy(), st[::-1].copy()], np.full(2, np.linalg.norm(st[1] - st[0])))
    m = Mission.from_tour(tour, [0.0, 1.0], origin=ORIGIN.__class__(42.0, -71.0, 0.0, 0.0))
    with pytest.raises(InputError, match=r"^Station 1 is 0.00 m deep; MAVLink submarines need every waypoint"):
        qgc_plan_document(m)
    csv_text(m)  # the CSV has no such limit
    # the same station is fine when the hull frame's origin sits 2 m down
    assert qgc_wpl_text(m.georeferenced(GeoOrigin(42.0, -71.0, 2.0, 0.0))).count("\n") == 5


# -- CSV and HTML -------------------------------------------------------------------------------------
def test_csv_round_trip(mission, tmp_path):
    path = tmp_path / "m.csv"
    export_mission(mission, "csv", path)
    assert path.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    rows = read_csv(path)
    points = route(mission)
    assert [r["kind"] for r in rows] == [p.kind for p in points]
    for r, p in zip(rows, points):
        assert np.allclose([r["x"], r["y"], r["z"]], p.position_m, atol=1e-4)
        assert (r["lat"], r["lon"]) == (pytest.approx(p.lat_deg, abs=1e-9), pytest.approx(p.lon_deg, abs=1e-9))
        assert r["depth"] == pytest.approx(p.depth_m, abs=1e-4) and r["hold_s"] == p.hold_s
        assert r["arrival_s"] == pytest.approx(p.arrival_s, abs=1e-3)
    assert rows[-1]["arrival_s"] == pytest.approx(mission.mission_time_s, abs=1e-3)
    with pytest.raises(InputError, match="line 2 has 3 columns"):
        read_csv(_write(tmp_path / "b.csv", ",".join(CSV_COLUMNS) + "\n1,2,3\n"))


def test_html_report_is_self_contained(mission, tmp_path):
    plot = tmp_path / "reduction.png"
    plot.write_bytes(tour_png(mission))
    mesh = box_mesh(WALL_LO, WALL_HI)
    text = report_html(mission, mesh=(mesh.vertices, mesh.faces), plot_paths=[plot])
    sources = re.findall(r'src="([^"]*)"', text)
    assert len(sources) == 2 and all(s.startswith("data:image/png;base64,") for s in sources)
    assert base64.b64decode(sources[1].split(",", 1)[1]) == plot.read_bytes()
    assert "<link" not in text and "<script" not in text  # nothing fetched from elsewhere
    assert text.count("<tr><td>") == len(route(mission))  # the waypoint table, one row per waypoint
    assert f"<td>{mission.path_length_m:.2f} m</td>" in text and f"{mission.mission_time_s:.1f} s" in text
    assert "127.0" in text  # station 0's compass heading in the table
    with pytest.raises(InputError, match="is not a PNG image"):
        report_html(mission, plot_paths=[_write(tmp_path / "notes.png", "not a picture")])


# -- the command ------------------------------------------------------------------------------------------
def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_export_command_prints_the_figures(mission, tmp_path, capsys):
    source = tmp_path / "m.json"
    Mission.from_tour(small_tour(), [0.0, 1.0, 2.0]).write(source)  # no origin yet
    for fmt, suffix in (("qgc-plan", "plan"), ("qgc-wpl", "waypoints"), ("csv", "csv"), ("hauv", "json"),
                        ("html", "html")):
        out_path = tmp_path / f"out.{suffix}"
        code, out, err = _run(capsys, "export", source, "--format", fmt, "-o", out_path,
                              "--origin", "42.3601,-71.0589,0.5", "--ship-heading", "37", "--json")
        assert code == 0, err
        fig = json.loads(out)
        assert fig["format"] == fmt and fig["waypoints"] == 5
        assert fig["path_length_m"] == pytest.approx(mission.path_length_m, abs=1e-3)
        assert fig["mission_time_s"] == pytest.approx(mission.mission_time_s, abs=0.01)
        assert out_path.exists()
    # the exported HAUV file carries the origin given on the command line
    assert Mission.read(tmp_path / "out.json").origin == GeoOrigin(42.3601, -71.0589, 0.5, 37.0)


def test_export_command_errors_are_one_sentence(tmp_path, capsys):
    source = tmp_path / "m.json"
    Mission.from_tour(small_tour(), [0.0, 1.0, 2.0]).write(source)
    code, out, err = _run(capsys, "export", source, "--format", "qgc-plan", "-o", tmp_path / "no" / "such" / "m.plan",
                          "--origin", "42.36,-71.06,0", "--ship-heading", "10", "--json")
    assert code == 2 and out == ""
    assert err.strip() == f"{tmp_path / 'no' / 'such' / 'm.plan'}: cannot be written because its folder does not exist."
    code, _, err = _run(capsys, "export", source, "--format", "qgc-wpl", "-o", tmp_path / "m.waypoints")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert err.strip() == ("The QGC WPL export needs the hull frame's geodetic origin: give --origin LAT,LON,DEPTH "
                           "and --ship-heading DEG.")
    code, _, err = _run(capsys, "export", source, "--format", "csv", "-o", tmp_path / "m.csv", "--origin", "42,-71")
    assert code == 2 and "--origin needs --ship-heading" in err


def test_a_mission_read_back_writes_the_same_file(tmp_path):
    """The GUI exports the stored mission (read back from its dictionary), the CLI writes
    the planned one: both must be the same file."""
    rng = np.random.default_rng(5)
    st = rng.normal(size=(6, 3)) * 3.3333
    legs = [np.stack([st[k], st[(k + 1) % 6]]) for k in range(6)]
    tour = Tour(st, np.arange(6), legs, np.array([np.linalg.norm(b - a) for a, b in legs]))
    mission = Mission.from_tour(tour, rng.uniform(-3, 3, 6), Vehicle(speed_m_s=0.3))
    mission.write(tmp_path / "a.json")
    Mission.read(tmp_path / "a.json").write(tmp_path / "b.json")
    assert (tmp_path / "a.json").read_text() == (tmp_path / "b.json").read_text()
