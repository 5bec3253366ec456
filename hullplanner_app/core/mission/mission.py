"""The HAUV mission file: what the operator takes to the boat.

No public mission format exists for the Bluefin-MIT HAUV class of vehicle, so
this is HullPlanner's own, versioned JSON ("hullplanner-mission", version 2),
described in docs/mission.md with a JSON Schema in docs/mission.schema.json.
It holds everything a vehicle's mission layer needs to fly the inspection and
everything a planner needs to check it: the hull frame and where it sits on
the Earth, the vehicle and sonar parameters, the ordered stations (pose, hover
time, sonar sweep) and legs (transit waypoints around the hull, RRT detours
included), each with the time it is expected to start, and the totals.

Reading validates the whole file and names the first problem in one sentence
("mission.json: station 3 has no heading."), so a damaged or hand-edited file
never reaches the vehicle; a file written by a newer HullPlanner is refused
rather than half understood.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone

import numpy as np

from hullplanner_app import __version__
from hullplanner_app.core.base.atomic import atomic_write
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geodesy import GeoOrigin
from hullplanner_app.core.survey.site import bow_heading_deg
from hullplanner_app.core.document import results
from hullplanner_app.core.document.project import Project
from hullplanner_app.core.document.results import has_site, site_of

FORMAT = "hullplanner-mission"
VERSION = 2  # 2: the water surface may lie elsewhere than z = 0 (hull_frame.waterline_z_m), seafloor_z_m
# A leg's ends must coincide with its stations, and its stated length with its
# polyline's, to this tolerance (the file rounds coordinates to 0.1 mm).
TOLERANCE_M = 1e-3


@dataclass(frozen=True)
class Sonar:
    """The imaging sonar's sweep at each station (method.md section 5): the
    vehicle hovers and tilts the sonar through ``pitch_from_deg`` to
    ``pitch_to_deg``; one frame spans ``heading_sector_deg`` of heading; a
    surface point is seen between ``range_min_m`` and ``range_max_m``."""

    pitch_from_deg: float = -90.0
    pitch_to_deg: float = 90.0
    heading_sector_deg: float = 30.0
    range_min_m: float = 1.0
    range_max_m: float = 4.0


@dataclass(frozen=True)
class Vehicle:
    """Transit speed, the scan (hover) time per station, the clearance the
    legs keep from the hull, and the sonar."""

    speed_m_s: float = 0.25
    scan_s: float = 5.0
    clearance_m: float = 0.5
    sonar: Sonar = field(default_factory=Sonar)


@dataclass
class Station:
    """One hover-and-scan pose. ``index``: position in the visiting order
    (0 first); ``view``: the index of this pose among the planner's views;
    ``heading_rad``: hull frame, from +x (starboard) toward +y (forward);
    ``arrival_s``: expected time of arrival from the mission start."""

    index: int
    view: int
    position_m: np.ndarray
    heading_rad: float
    dwell_s: float
    sonar: Sonar
    arrival_s: float


@dataclass
class Leg:
    """The transit from station ``from_station`` to ``to_station`` (visiting
    order indices) along ``waypoints_m`` (m, 3), ends included."""

    from_station: int
    to_station: int
    waypoints_m: np.ndarray
    length_m: float
    departure_s: float
    duration_s: float


@dataclass
class Mission:
    stations: list[Station]
    legs: list[Leg]
    vehicle: Vehicle = field(default_factory=Vehicle)
    origin: GeoOrigin | None = None
    provenance: dict = field(default_factory=dict)
    surface_z_m: float = 0.0  # the water surface in the hull frame: depth = surface_z_m - z
    seafloor_z_m: float | None = None

    # -- building ---------------------------------------------------------------
    @classmethod
    def from_tour(cls, tour, views_heading_rad, vehicle: Vehicle | None = None, origin: GeoOrigin | None = None,
                  planner_rule: str = "", settings: dict | None = None, dwell_s=None,
                  surface_z_m: float = 0.0, seafloor_z_m: float | None = None) -> "Mission":
        """A mission that flies ``tour`` (core.tour.Tour) from its first station.

        ``views_heading_rad[i]``: the heading of ``tour.stations[i]`` (hull
        frame radians). ``dwell_s``: hover time per station (one number or one
        per tour station; default the vehicle's scan time). Times follow
        method.md: no data while moving, legs at the vehicle's speed; the last
        leg returns to the first station, so the mission time equals
        ``tour.mission_time_s(scan_s, speed_m_s)`` when every dwell is the
        scan time.
        """
        vehicle = vehicle or Vehicle()
        _check_vehicle(vehicle)
        points = np.asarray(tour.stations, np.float64)
        n = len(points)
        headings = np.asarray(views_heading_rad, np.float64).ravel()
        if len(headings) != n:
            raise InputError(f"the tour has {n} stations but {len(headings)} view headings were given")
        if not np.all(np.isfinite(headings)):
            raise InputError("the view headings hold values that are not finite numbers")
        dwell = np.full(n, vehicle.scan_s) if dwell_s is None else np.broadcast_to(
            np.asarray(dwell_s, np.float64), (n,)).copy()
        if not np.all(np.isfinite(dwell) & (dwell >= 0)):
            raise InputError("the hover time at every station must be zero or more seconds")
        order = [int(i) for i in np.asarray(tour.order).ravel()]
        stations, legs, t = [], [], 0.0
        for k, view in enumerate(order):
            stations.append(Station(k, view, points[view].copy(), float(headings[view]), float(dwell[view]),
                                    vehicle.sonar, t))
            t += float(dwell[view])
            if k < len(tour.legs):
                leg = np.asarray(tour.legs[k], np.float64)
                length = _polyline_length(leg)
                duration = length / vehicle.speed_m_s
                legs.append(Leg(k, (k + 1) % n, leg.copy(), length, t, duration))
                t += duration
        provenance = {"app": "HullPlanner", "app_version": __version__,
                      "created_utc": datetime.now(timezone.utc).replace(microsecond=0).isoformat(),
                      "planner_rule": planner_rule, "settings": _plain(dict(settings or {}))}
        return cls(stations, legs, vehicle, origin, provenance, float(surface_z_m),
                   None if seafloor_z_m is None else float(seafloor_z_m))

    def georeferenced(self, origin: GeoOrigin) -> "Mission":
        """The same mission with its hull frame placed at ``origin``."""
        return replace(self, origin=origin)

    # -- figures ------------------------------------------------------------------
    @property
    def path_length_m(self) -> float:
        return float(sum(leg.length_m for leg in self.legs))

    @property
    def mission_time_s(self) -> float:
        return float(sum(s.dwell_s for s in self.stations) + sum(leg.duration_s for leg in self.legs))

    def figures(self) -> dict:
        return {"stations": len(self.stations), "leg_waypoints": int(sum(len(leg.waypoints_m) - 2 for leg in self.legs)),
                "path_length_m": round(self.path_length_m, 3), "mission_time_s": round(self.mission_time_s, 2),
                "georeferenced": self.origin is not None}

    def compass_headings_deg(self) -> np.ndarray | None:
        if self.origin is None:
            return None
        return self.origin.compass_heading_deg([s.heading_rad for s in self.stations])

    def depth_of(self, z_m):
        """Depth below the water surface (metres, positive down) of heights ``z_m``:
        from the georeference's origin depth when there is one, else from the surface level."""
        top = self.origin.depth_m if self.origin is not None else self.surface_z_m
        return top - np.asarray(z_m, np.float64)

    # -- JSON ---------------------------------------------------------------------
    def to_dict(self) -> dict:
        compass = self.compass_headings_deg()
        items = []
        for k, s in enumerate(self.stations):
            items.append({"type": "station", "index": s.index, "view": s.view,
                          "x_m": _r(s.position_m[0]), "y_m": _r(s.position_m[1]), "z_m": _r(s.position_m[2]),
                          "depth_m": _r(self.depth_of(s.position_m[2])),
                          "heading_deg": _r(math.degrees(s.heading_rad), 6),
                          "compass_heading_deg": None if compass is None else _r(compass[k], 6),
                          "bow_heading_deg": _r(bow_heading_deg(s.heading_rad), 6),
                          "dwell_s": _r(s.dwell_s, 3),
                          "sonar": {"pitch_from_deg": s.sonar.pitch_from_deg, "pitch_to_deg": s.sonar.pitch_to_deg,
                                    "range_min_m": s.sonar.range_min_m, "range_max_m": s.sonar.range_max_m},
                          "arrival_s": _r(s.arrival_s, 3)})
            for leg in self.legs:
                if leg.from_station == k:
                    items.append({"type": "leg", "from": leg.from_station, "to": leg.to_station,
                                  "waypoints_m": [[_r(v) for v in p] for p in leg.waypoints_m],
                                  "length_m": _r(leg.length_m), "departure_s": _r(leg.departure_s, 3),
                                  "duration_s": _r(leg.duration_s, 3)})
        v = self.vehicle
        return {
            "format": FORMAT, "version": VERSION,
            "hull_frame": {
                "axes": {"x": "starboard", "y": "forward", "z": "up"}, "units": "m",
                "waterline_z_m": _r(self.surface_z_m),
                "seafloor_z_m": None if self.seafloor_z_m is None else _r(self.seafloor_z_m),
                "heading": "heading_deg: degrees from +x (starboard) toward +y (forward); "
                           "compass_heading_deg: degrees true, clockwise from north; "
                           "bow_heading_deg: degrees clockwise from the bow (+y)",
                "origin": None if self.origin is None else {"lat_deg": self.origin.lat_deg,
                                                            "lon_deg": self.origin.lon_deg,
                                                            "depth_m": self.origin.depth_m},
                "ship_heading_deg": None if self.origin is None else self.origin.ship_heading_deg,
                "datum": "WGS84"},
            "vehicle": {"speed_m_s": v.speed_m_s, "scan_s": v.scan_s, "clearance_m": v.clearance_m,
                        "sonar": {"pitch_sweep_deg": [v.sonar.pitch_from_deg, v.sonar.pitch_to_deg],
                                  "heading_sector_deg": v.sonar.heading_sector_deg,
                                  "range_window_m": [v.sonar.range_min_m, v.sonar.range_max_m]}},
            "items": items,
            # totals of the rounded items, so that a mission read back writes the same file
            "totals": {"stations": len(self.stations),
                       "path_length_m": _r(sum(_r(leg.length_m) for leg in self.legs)),
                       "mission_time_s": _r(sum(_r(s.dwell_s, 3) for s in self.stations)
                                            + sum(_r(leg.duration_s, 3) for leg in self.legs), 3)},
            "provenance": dict(self.provenance)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False)

    def write(self, path) -> dict:
        """Write atomically; returns the figures."""
        text = self.to_json()
        with atomic_write(path, "w") as handle:
            handle.write(text + "\n")
        return self.figures()

    @classmethod
    def from_dict(cls, doc, path=None) -> "Mission":
        """Validate a parsed mission document and build the Mission (InputError
        naming ``path`` and the first problem otherwise)."""
        return _Reader(path).mission(doc)

    @classmethod
    def read(cls, path) -> "Mission":
        path = os.fspath(path)
        if not os.path.exists(path):
            raise InputError("does not exist", path)
        try:
            with open(path, encoding="utf-8") as handle:
                doc = json.load(handle)
        except UnicodeDecodeError:
            raise InputError("is not a text file, so not a HullPlanner mission", path) from None
        except json.JSONDecodeError as exc:
            raise InputError(f"is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})", path) from None
        except OSError as exc:
            raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None
        return cls.from_dict(doc, path)



def read_mission(path) -> Mission:
    """A mission from a mission file (.json) or from a project (.hullproj)
    that holds one: its plan's mission (as the Planner and ``plan --project-out``
    store it, core/document/results.py), placed at the project's georeference (core/survey/site.py) when it has one."""
    return read_for_report(path).mission


@dataclass
class ReportInputs:
    """What a mission's report shows besides the mission: a project's rule comparison (the
    rows of ``evaluate --project-out`` or the Planner's Compare), its final mesh and the
    Uncertainty step's variance on it (None / empty for a mission file)."""

    mission: Mission
    evaluation_rows: list
    mesh: object | None = None
    variance: np.ndarray | None = None


def read_for_report(path) -> ReportInputs:
    """:func:`read_mission`, with what the report draws beside it (ReportInputs)."""
    path = os.fspath(path)
    if not path.lower().endswith(".hullproj"):
        return ReportInputs(Mission.read(path), [])
    if not os.path.exists(path):
        raise InputError("does not exist", path)
    project = Project.load(path)
    mesh, variance = project.meshes.get(results.FINAL_MESH), results.variance(project)
    if mesh is None or variance is None or len(variance) != len(mesh.vertices):
        variance = None
    return ReportInputs(_project_mission(project, path), results.evaluation_rows(project), mesh, variance)


def _project_mission(project, path) -> Mission:
    """The plan's mission of ``project`` (read from ``path``), at its site."""
    if results.plan(project).get("unchecked_legs"):
        raise InputError("holds an edited tour whose straight legs nobody checked against the hull; "
                         "re-solve the tour in the Planner before exporting", path)
    document = results.mission_document(project)
    if document is None:
        raise InputError("holds no mission yet (plan one first)", path)
    mission = Mission.from_dict(document, path)
    if has_site(project):
        site = site_of(project)
        mission = replace(mission, origin=site.origin() or mission.origin, surface_z_m=site.surface_z_m,
                          seafloor_z_m=site.seafloor_z_m)
    return mission


# -- helpers ---------------------------------------------------------------------------
def _r(value, digits: int = 4) -> float:
    return round(float(value), digits)


def _plain(value):
    """Planner settings as plain JSON values (numpy numbers and arrays become
    numbers and lists, anything else its text), so writing never fails on them."""
    return json.loads(json.dumps(value, allow_nan=False, default=lambda v: v.tolist() if hasattr(v, "tolist")
                                 else str(v)))


def _polyline_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def _check_vehicle(v: Vehicle) -> None:
    if not (v.speed_m_s > 0 and math.isfinite(v.speed_m_s)):
        raise InputError("the vehicle speed must be a positive number of m/s")
    if not (v.scan_s >= 0 and math.isfinite(v.scan_s)):
        raise InputError("the scan time must be zero or more seconds")
    if not (v.clearance_m >= 0 and math.isfinite(v.clearance_m)):
        raise InputError("the clearance must be zero or more metres")
    _check_sonar(v.sonar, "the vehicle's sonar")


def _check_sonar(s: Sonar, who: str) -> None:
    values = (s.pitch_from_deg, s.pitch_to_deg, s.heading_sector_deg, s.range_min_m, s.range_max_m)
    if not all(math.isfinite(x) for x in values):
        raise InputError(f"{who} has settings that are not finite numbers")
    if not -180.0 <= s.pitch_from_deg <= s.pitch_to_deg <= 180.0:
        raise InputError(f"{who} sweeps pitch from {s.pitch_from_deg:g} to {s.pitch_to_deg:g} degrees; "
                         f"the sweep must run upward within -180 to 180 degrees")
    if not 0.0 < s.heading_sector_deg <= 360.0:
        raise InputError(f"{who} has a heading sector of {s.heading_sector_deg:g} degrees, not within 0 to 360")
    if not 0.0 <= s.range_min_m < s.range_max_m:
        raise InputError(f"{who} has a range window of {s.range_min_m:g} to {s.range_max_m:g} m; "
                         f"it must start at zero or more and end farther out")


class _Reader:
    """Validation of a mission document with one-sentence errors."""

    def __init__(self, path):
        self.path = None if path is None else os.fspath(path)

    def fail(self, problem: str):
        raise InputError(problem, self.path)

    def obj(self, value, what: str) -> dict:
        if not isinstance(value, dict):
            self.fail(f"{what} must be a JSON object")
        return value

    def num(self, obj: dict, key: str, what: str, missing: str | None = None) -> float:
        value = obj.get(key)
        if value is None:
            self.fail(missing or f"{what} has no {key}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(f"{what} has a {key} that is not a finite number")
        return float(value)

    def integer(self, obj: dict, key: str, what: str) -> int:
        value = obj.get(key)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(f"{what} has no whole-number {key}")
        return int(value)

    def pair(self, obj: dict, key: str, what: str) -> tuple[float, float]:
        value = obj.get(key)
        if not (isinstance(value, list) and len(value) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
            self.fail(f"{what} must give {key} as two numbers")
        return float(value[0]), float(value[1])

    def mission(self, doc) -> Mission:
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            self.fail(f"is not a HullPlanner mission (no \"format\": \"{FORMAT}\")")
        version = doc.get("version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            self.fail("has no valid mission format version")
        if version > VERSION:
            self.fail(f"was written by a newer HullPlanner (mission format version {version}; this version "
                      f"reads up to {VERSION}), so update HullPlanner to read it")
        vehicle = self.vehicle(self.obj(doc.get("vehicle"), "the vehicle section"))
        self.sonar = vehicle.sonar
        origin = self.frame(self.obj(doc.get("hull_frame"), "the hull_frame section"))
        items = doc.get("items")
        if not isinstance(items, list) or not items:
            self.fail("has no items (stations and legs)")
        stations, legs = self.items(items)
        totals = self.obj(doc.get("totals"), "the totals section")
        if self.integer(totals, "stations", "the totals section") != len(stations):
            self.fail(f"says it has {totals['stations']} stations but lists {len(stations)}")
        length = self.num(totals, "path_length_m", "the totals section")
        actual = sum(leg.length_m for leg in legs)
        if abs(length - actual) > TOLERANCE_M * max(1, len(legs)):
            self.fail(f"gives a path length of {length:g} m but its legs add up to {actual:.3f} m")
        frame = doc["hull_frame"]
        surface = self.num(frame, "waterline_z_m", "the hull frame") if frame.get("waterline_z_m") is not None else 0.0
        floor = self.num(frame, "seafloor_z_m", "the hull frame") if frame.get("seafloor_z_m") is not None else None
        mission = Mission(stations, legs, vehicle, origin, dict(doc.get("provenance") or {}), surface, floor)
        stated = self.num(totals, "mission_time_s", "the totals section")
        if abs(stated - mission.mission_time_s) > 0.01 * max(1, len(stations) + len(legs)):
            self.fail(f"gives a mission time of {stated:g} s but its stations and legs add up to "
                      f"{mission.mission_time_s:.2f} s")
        return mission

    def vehicle(self, v: dict) -> Vehicle:
        sonar = self.obj(v.get("sonar"), "the vehicle's sonar section")
        pitch = self.pair(sonar, "pitch_sweep_deg", "the vehicle's sonar")
        window = self.pair(sonar, "range_window_m", "the vehicle's sonar")
        vehicle = Vehicle(self.num(v, "speed_m_s", "the vehicle"), self.num(v, "scan_s", "the vehicle"),
                          self.num(v, "clearance_m", "the vehicle"),
                          Sonar(pitch[0], pitch[1], self.num(sonar, "heading_sector_deg", "the vehicle's sonar"),
                                window[0], window[1]))
        try:
            _check_vehicle(vehicle)
        except InputError as exc:
            self.fail(exc.problem)
        return vehicle

    def frame(self, frame: dict) -> GeoOrigin | None:
        axes = frame.get("axes")
        if axes != {"x": "starboard", "y": "forward", "z": "up"} or frame.get("units") != "m":
            self.fail("has a hull frame other than x starboard, y forward, z up in metres")
        origin = frame.get("origin")
        if origin is None:
            return None
        origin = self.obj(origin, "the hull frame's origin")
        heading = frame.get("ship_heading_deg")
        if isinstance(heading, bool) or not isinstance(heading, (int, float)):
            self.fail("has a geodetic origin but no ship_heading_deg (the true bearing of the hull's +y axis)")
        try:
            return GeoOrigin(self.num(origin, "lat_deg", "the hull frame's origin"),
                             self.num(origin, "lon_deg", "the hull frame's origin"),
                             self.num(origin, "depth_m", "the hull frame's origin"), float(heading) % 360.0)
        except InputError as exc:
            self.fail(exc.problem)

    def items(self, items: list):
        stations: list[Station] = []
        legs: list[Leg] = []
        for k, item in enumerate(items):
            if not isinstance(item, dict) or item.get("type") not in ("station", "leg"):
                self.fail(f"item {k} is neither a station nor a leg")
            if item["type"] == "station":
                if legs and legs[-1].to_station != len(stations):
                    self.fail(f"leg {len(legs) - 1} leads to station {legs[-1].to_station}, "
                              f"but station {len(stations)} follows it")
                if stations and (not legs or legs[-1].from_station != len(stations) - 1):
                    self.fail(f"station {len(stations)} follows station {len(stations) - 1} with no leg between them")
                stations.append(self.station(item, len(stations)))
            else:
                legs.append(self.leg(item, len(legs), stations))
        n = len(stations)
        for i, leg in enumerate(legs):
            if leg.to_station >= n:
                self.fail(f"leg {i} leads to station {leg.to_station}, which the mission does not have")
            end = stations[leg.to_station].position_m
            if np.linalg.norm(leg.waypoints_m[-1] - end) > TOLERANCE_M:
                self.fail(f"leg {i} does not end at station {leg.to_station}")
        if len(legs) > n or (len(legs) == n and n > 1 and legs[-1].to_station != 0):
            self.fail("has a leg after its last station that does not return to station 0")
        return stations, legs

    def station(self, item: dict, k: int) -> Station:
        what = f"station {k}"
        if self.integer(item, "index", what) != k:
            self.fail(f"station {k} is numbered {item['index']}; stations must be numbered 0, 1, 2, ... in order")
        view = self.integer(item, "view", what)
        xyz = np.array([self.num(item, key, what, f"station {k} has no {key[0]} coordinate")
                        for key in ("x_m", "y_m", "z_m")])
        heading = math.radians(self.num(item, "heading_deg", what, f"station {k} has no heading"))
        dwell = self.num(item, "dwell_s", what, f"station {k} has no hover time (dwell_s)")
        if dwell < 0:
            self.fail(f"station {k} has a negative hover time")
        arrival = self.num(item, "arrival_s", what, f"station {k} has no expected arrival time")
        sonar_item = self.obj(item.get("sonar"), f"station {k}'s sonar")
        sonar = replace(self.sonar, pitch_from_deg=self.num(sonar_item, "pitch_from_deg", f"station {k}'s sonar"),
                        pitch_to_deg=self.num(sonar_item, "pitch_to_deg", f"station {k}'s sonar"),
                        range_min_m=self.num(sonar_item, "range_min_m", f"station {k}'s sonar"),
                        range_max_m=self.num(sonar_item, "range_max_m", f"station {k}'s sonar"))
        try:
            _check_sonar(sonar, f"station {k}'s sonar")
        except InputError as exc:
            self.fail(exc.problem)
        return Station(k, view, xyz, heading, dwell, sonar, arrival)

    def leg(self, item: dict, i: int, stations: list[Station]) -> Leg:
        what = f"leg {i}"
        start, end = self.integer(item, "from", what), self.integer(item, "to", what)
        if start != len(stations) - 1:
            self.fail(f"leg {i} starts at station {start} but follows station {len(stations) - 1}")
        points = item.get("waypoints_m")
        try:
            wp = np.array(points, dtype=np.float64)
        except (TypeError, ValueError):
            wp = np.zeros((0,))
        if wp.ndim != 2 or wp.shape[1] != 3 or len(wp) < 2 or not np.all(np.isfinite(wp)):
            self.fail(f"leg {i} must list at least two waypoints of x, y, z in metres")
        if np.linalg.norm(wp[0] - stations[-1].position_m) > TOLERANCE_M:
            self.fail(f"leg {i} does not start at station {start}")
        length = self.num(item, "length_m", what)
        if abs(length - _polyline_length(wp)) > TOLERANCE_M:
            self.fail(f"leg {i} gives a length of {length:g} m but its waypoints are {_polyline_length(wp):.3f} m apart")
        departure = self.num(item, "departure_s", what)
        duration = self.num(item, "duration_s", what)
        if duration < 0:
            self.fail(f"leg {i} has a negative duration")
        return Leg(start, end, wp, length, departure, duration)


@dataclass
class RoutePoint:
    """One waypoint the vehicle flies to, in visiting order.

    ``kind``: "station" (hover and scan), "transit" (an RRT detour point) or
    "return" (back over the first station at the end). ``heading_rad``: hull
    frame; ``compass_deg`` (degrees true), ``lat_deg``, ``lon_deg``: None
    without an origin; ``bow_deg``: degrees clockwise from the bow (always);
    ``depth_m``: below the water surface, positive down.
    """

    kind: str
    station: int | None
    position_m: np.ndarray
    heading_rad: float
    hold_s: float
    arrival_s: float
    depth_m: float
    compass_deg: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    bow_deg: float | None = None

    @property
    def heading_label_deg(self) -> float:
        """The heading an operator reads: compass (true) when georeferenced, else from the bow."""
        return self.compass_deg if self.compass_deg is not None else self.bow_deg


def route(mission: Mission) -> list[RoutePoint]:
    """The mission as the waypoints a MAVLink vehicle flies, in order."""
    origin = mission.origin
    depth0 = float(mission.depth_of(0.0))  # the origin's depth, else the surface level
    points: list[RoutePoint] = []
    legs = {leg.from_station: leg for leg in mission.legs}
    for s in mission.stations:
        points.append(RoutePoint("station", s.index, s.position_m, s.heading_rad, s.dwell_s, s.arrival_s,
                                 depth0 - s.position_m[2]))
        leg = legs.get(s.index)
        if leg is None:
            continue
        wp = leg.waypoints_m
        seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
        distance = np.concatenate([[0.0], np.cumsum(seg)])
        speed = leg.length_m / leg.duration_s if leg.duration_s > 0 else mission.vehicle.speed_m_s
        heading = s.heading_rad
        for j in range(1, len(wp) - 1):
            d = wp[j + 1] - wp[j]
            if math.hypot(d[0], d[1]) > 1e-6:  # a vertical step keeps the heading it had
                heading = math.atan2(d[1], d[0])
            points.append(RoutePoint("transit", None, wp[j], heading, 0.0, leg.departure_s + distance[j] / speed,
                                     depth0 - wp[j][2]))
        if leg.to_station == 0 and len(mission.stations) > 1:
            first = mission.stations[0]
            points.append(RoutePoint("return", 0, wp[-1], first.heading_rad, 0.0, leg.departure_s + leg.duration_s,
                                     depth0 - wp[-1][2]))
    if points:
        for p, b in zip(points, bow_heading_deg([p.heading_rad for p in points])):
            p.bow_deg = float(b)
    if origin is not None and points:
        geo = origin.hull_to_geodetic(np.array([p.position_m for p in points]))
        compass = origin.compass_heading_deg([p.heading_rad for p in points])
        for p, g, c in zip(points, geo, compass):
            p.lat_deg, p.lon_deg, p.compass_deg = float(g[0]), float(g[1]), float(c)
    return points
