"""Mission exports for the vehicles people run, and their readers.

- QGroundControl's plain-text waypoint file, "QGC WPL 110" (``.waypoints``),
  as mavlink.io "File Formats" defines it: a header line, then one mission
  item per line with twelve TAB-separated fields INDEX CURRENT_WP COORD_FRAME
  COMMAND PARAM1 PARAM2 PARAM3 PARAM4 X/LAT Y/LON Z/ALT AUTOCONTINUE. Item 0
  is the home position (ArduPilot's convention for version 110).
- QGroundControl's ``.plan`` JSON for ArduSub (firmwareType 3 = MAV_AUTOPILOT_
  ARDUPILOTMEGA, vehicleType 12 = MAV_TYPE_SUBMARINE), with the keys and types
  QGroundControl's loader checks (MissionController::_loadJsonMissionFileV2,
  MissionItem::load).
- A plain CSV, one row per waypoint, for anything else.

Every station and every transit waypoint is a MAV_CMD_NAV_WAYPOINT (16) in
MAV_FRAME_GLOBAL_RELATIVE_ALT (3): latitude and longitude from the hull
frame's geodetic origin (core.geodesy), altitude = -depth relative to home
(home is on the sea surface above the origin), PARAM1 the hold time in
seconds (the station's dwell, 0 on transit), PARAM4 the yaw in degrees true
(the station's heading; on transit, the direction of travel). The tour is
closed, so the last waypoint brings the vehicle back over the first station.

ArduSub (ArduSub/commands_logic.cpp) takes the position and the hold time of
a NAV_WAYPOINT but not its yaw, and turns the vehicle with
MAV_CMD_CONDITION_YAW (115) instead; ``yaw_commands=True`` adds one after each
station (absolute heading, degrees true), which the vehicle runs while it
travels to that station. It refuses waypoints above the surface and reads an
altitude of 0 as "stay at the current depth", so every waypoint must lie at
least MIN_DEPTH_M below the surface.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass

from hullplanner_app.core.base.atomic import atomic_write
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geodesy import GeoOrigin
from hullplanner_app.core.mission.mission import Mission, RoutePoint, route
from hullplanner_app.core.mission.report import write_report

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_CONDITION_YAW = 115
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_SUBMARINE = 12
QGC_ALTITUDE_MODE_RELATIVE = 1  # QGroundControlQmlGlobal::AltitudeModeRelative
WPL_HEADER = "QGC WPL 110"
CSV_COLUMNS = ("index", "kind", "x", "y", "z", "heading_deg", "lat", "lon", "depth", "hold_s", "arrival_s",
               "compass_deg", "station", "bow_heading_deg")
FORMATS = ("hauv", "csv", "qgc-wpl", "qgc-plan", "html")
MIN_DEPTH_M = 0.01


def _need_origin(mission: Mission, what: str) -> GeoOrigin:
    if mission.origin is None:
        raise InputError(f"the {what} needs the hull frame's geodetic origin: give --origin LAT,LON,DEPTH and "
                         f"--ship-heading DEG")
    return mission.origin


def _mavlink_route(mission: Mission, what: str) -> list[RoutePoint]:
    _need_origin(mission, what)
    points = route(mission)
    for k, p in enumerate(points):
        if p.depth_m < MIN_DEPTH_M:
            where = f"station {p.station}" if p.kind == "station" else f"{p.kind} waypoint {k}"
            raise InputError(f"{where} is {p.depth_m:.2f} m deep; MAVLink submarines need every waypoint at least "
                             f"{MIN_DEPTH_M * 100:g} cm below the surface (an altitude of 0 means 'stay at the "
                             f"current depth')")
    return points


def _mavlink_items(mission: Mission, what: str, yaw_commands: bool) -> list[tuple]:
    """(command, frame, params[7]) for every mission item after home."""
    items = []
    for p in _mavlink_route(mission, what):
        items.append((MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                      [p.hold_s, 0, 0, p.compass_deg, p.lat_deg, p.lon_deg, -p.depth_m]))
        if yaw_commands and p.kind == "station":
            # absolute heading (param4 0), shortest way round (param3 0), the vehicle's default rate (param2 0)
            items.append((MAV_CMD_CONDITION_YAW, MAV_FRAME_MISSION, [p.compass_deg, 0, 0, 0, 0, 0, 0]))
    return items


def _num(value: float) -> str:
    """Shortest text that reads back to the same double (QGC reads with toDouble)."""
    value = float(value)
    if value == int(value) and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


# -- QGC WPL 110 -------------------------------------------------------------------------
def qgc_wpl_text(mission: Mission, yaw_commands: bool = False) -> str:
    origin = _need_origin(mission, "QGC WPL export")
    lines = [WPL_HEADER,
             "\t".join(_num(v) for v in (0, 1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0,
                                         origin.lat_deg, origin.lon_deg, 0.0, 1))]
    for k, (command, frame, params) in enumerate(_mavlink_items(mission, "QGC WPL export", yaw_commands), start=1):
        lines.append("\t".join(_num(v) for v in (k, 0, frame, command, *params, 1)))
    return "\n".join(lines) + "\n"


def write_qgc_wpl(mission: Mission, path, yaw_commands: bool = False) -> dict:
    text = qgc_wpl_text(mission, yaw_commands)
    with atomic_write(path, "w") as handle:
        handle.write(text)
    return _figures(mission, "qgc-wpl", len(route(mission)), text.count("\n") - 2)


@dataclass
class MavlinkItem:
    """One MISSION_ITEM as a file holds it (``params``: PARAM1..4, X, Y, Z)."""

    seq: int
    current: bool
    frame: int
    command: int
    params: tuple
    autocontinue: bool


def read_qgc_wpl(path) -> tuple[MavlinkItem, list[MavlinkItem]]:
    """The home item and the mission items of a QGC WPL 110 file."""
    path = os.fspath(path)
    text = _read_text(path)
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or lines[0].strip() != WPL_HEADER:
        raise InputError(f"is not a QGC WPL 110 waypoint file (its first line must be \"{WPL_HEADER}\")", path)
    items = []
    for number, line in enumerate(lines[1:], start=2):
        fields = line.split("\t")
        if len(fields) != 12:
            raise InputError(f"line {number} has {len(fields)} TAB-separated fields; QGC WPL 110 lines have 12", path)
        try:
            seq, current, frame, command = (int(f) for f in fields[:4])
            params = tuple(float(f) for f in fields[4:11])
            auto = int(fields[11])
        except ValueError:
            raise InputError(f"line {number} holds a field that is not a number", path) from None
        if seq != len(items):
            raise InputError(f"line {number} is item {seq}, but item {len(items)} was expected", path)
        items.append(MavlinkItem(seq, current == 1, frame, command, params, auto == 1))
    if not items:
        raise InputError("holds no home position and no waypoints", path)
    return items[0], items[1:]


# -- QGC .plan -------------------------------------------------------------------------------
def qgc_plan_document(mission: Mission, yaw_commands: bool = False) -> dict:
    origin = _need_origin(mission, "QGroundControl plan export")
    items = []
    for k, (command, frame, params) in enumerate(_mavlink_items(mission, "QGroundControl plan export", yaw_commands),
                                                 start=1):
        item = {"autoContinue": True, "command": command, "doJumpId": k, "frame": frame, "params": params,
                "type": "SimpleItem"}
        if command == MAV_CMD_NAV_WAYPOINT:  # QGroundControl stores these three for items with an altitude
            item.update({"AMSLAltAboveTerrain": None, "Altitude": params[6],
                         "AltitudeMode": QGC_ALTITUDE_MODE_RELATIVE})
        items.append(dict(sorted(item.items())))
    speed = mission.vehicle.speed_m_s
    return {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"version": 2, "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA, "vehicleType": MAV_TYPE_SUBMARINE,
                        "cruiseSpeed": speed, "hoverSpeed": speed, "globalPlanAltitudeMode": QGC_ALTITUDE_MODE_RELATIVE,
                        "plannedHomePosition": [origin.lat_deg, origin.lon_deg, 0.0], "items": items},
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2}}


def write_qgc_plan(mission: Mission, path, yaw_commands: bool = False) -> dict:
    doc = qgc_plan_document(mission, yaw_commands)
    with atomic_write(path, "w") as handle:
        json.dump(doc, handle, indent=4, allow_nan=False)
        handle.write("\n")
    return _figures(mission, "qgc-plan", len(route(mission)), len(doc["mission"]["items"]))


def read_qgc_plan(path) -> tuple[list, list[MavlinkItem]]:
    """The planned home [lat, lon, alt] and the SimpleItems of a .plan file,
    checked the way QGroundControl's loader checks them."""
    path = os.fspath(path)
    try:
        doc = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise InputError(f"is not valid JSON (line {exc.lineno}: {exc.msg})", path) from None

    def need(obj, key, kinds, what):
        value = obj.get(key) if isinstance(obj, dict) else None
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            raise InputError(f"{what} has no {key} of the right type", path)
        return value

    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise InputError("is not a QGroundControl plan (fileType must be \"Plan\")", path)
    if need(doc, "version", (int,), "the plan") != 1:
        raise InputError(f"is a plan of version {doc['version']}; QGroundControl plans are version 1", path)
    need(doc, "groundStation", (str,), "the plan")
    m = need(doc, "mission", (dict,), "the plan")
    if need(m, "version", (int,), "the mission") != 2:
        raise InputError("holds a mission object of a version other than 2", path)
    need(m, "firmwareType", (int, float), "the mission")
    for key in ("vehicleType", "cruiseSpeed", "hoverSpeed", "globalPlanAltitudeMode"):
        if key in m:
            need(m, key, (int, float), "the mission")
    home = need(m, "plannedHomePosition", (list,), "the mission")
    if len(home) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in home):
        raise InputError("has a plannedHomePosition that is not latitude, longitude and altitude", path)
    items = []
    for k, item in enumerate(need(m, "items", (list,), "the mission")):
        what = f"mission item {k}"
        if need(item, "type", (str,), what) != "SimpleItem":
            raise InputError(f"{what} is a {item['type']}; HullPlanner reads SimpleItems only", path)
        frame = need(item, "frame", (int,), what)
        command = need(item, "command", (int,), what)
        auto = need(item, "autoContinue", (bool,), what)
        if "doJumpId" in item:
            need(item, "doJumpId", (int,), what)
        params = need(item, "params", (list,), what)
        if len(params) != 7:
            raise InputError(f"{what} has {len(params)} params; a SimpleItem has 7", path)
        if not all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in params):
            raise InputError(f"{what} has a param that is neither a number nor null", path)
        items.append(MavlinkItem(k + 1, False, frame, command,
                                 tuple(math.nan if v is None else float(v) for v in params), auto))
    return list(home), items


# -- CSV ---------------------------------------------------------------------------------------
def csv_text(mission: Mission) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for k, p in enumerate(route(mission)):
        geo = p.lat_deg is not None
        writer.writerow([k, p.kind, f"{p.position_m[0]:.4f}", f"{p.position_m[1]:.4f}", f"{p.position_m[2]:.4f}",
                         f"{math.degrees(p.heading_rad):.4f}", f"{p.lat_deg:.10f}" if geo else "",
                         f"{p.lon_deg:.10f}" if geo else "", f"{p.depth_m:.4f}", f"{p.hold_s:g}", f"{p.arrival_s:.3f}",
                         f"{p.compass_deg:.4f}" if geo else "", "" if p.station is None else p.station,
                         f"{p.bow_deg:.4f}"])
    return out.getvalue()


def write_csv(mission: Mission, path) -> dict:
    text = csv_text(mission)
    with atomic_write(path, "w") as handle:
        handle.write(text)
    return _figures(mission, "csv", text.count("\n") - 1)


def read_csv(path) -> list[dict]:
    """The rows of an exported CSV (numbers as floats; None where empty)."""
    path = os.fspath(path)
    rows = list(csv.reader(io.StringIO(_read_text(path))))
    if not rows or tuple(rows[0][:len(CSV_COLUMNS)]) != CSV_COLUMNS:
        raise InputError(f"is not a HullPlanner waypoint CSV (its header must be {','.join(CSV_COLUMNS)})", path)
    out = []
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(CSV_COLUMNS):
            raise InputError(f"line {number} has {len(row)} columns instead of {len(CSV_COLUMNS)}", path)
        record = {}
        for key, value in zip(CSV_COLUMNS, row):
            if key == "kind":
                if value not in ("station", "transit", "return"):
                    raise InputError(f"line {number} has the kind {value!r}, not station, transit or return", path)
                record[key] = value
                continue
            try:
                record[key] = None if value == "" else (int(value) if key in ("index", "station") else float(value))
            except ValueError:
                raise InputError(f"line {number} has a {key} that is not a number ({value!r})", path) from None
        out.append(record)
    return out


# -- one entry point -------------------------------------------------------------------------
def export_mission(mission: Mission, fmt: str, path, mesh=None, plot_paths=(), yaw_commands: bool = False,
                   evaluation_rows=(), variance=None) -> dict:
    """Write ``mission`` as ``fmt`` (one of FORMATS) to ``path``; returns the
    figures the CLI prints (format, waypoints, path_length_m, mission_time_s).
    ``mesh``, ``plot_paths``, ``evaluation_rows`` (the project's rule comparison),
    ``variance`` (per vertex of ``mesh``): for the HTML report; ``yaw_commands``: for the QGC formats (see the module docstring)."""
    if os.path.isdir(path):
        raise InputError("is a folder; give the file to write", path)
    if fmt == "hauv":
        mission.write(path)
        return _figures(mission, "hauv", len(route(mission)))
    if fmt == "csv":
        return write_csv(mission, path)
    if fmt == "qgc-wpl":
        return write_qgc_wpl(mission, path, yaw_commands)
    if fmt == "qgc-plan":
        return write_qgc_plan(mission, path, yaw_commands)
    if fmt == "html":
        write_report(mission, path, mesh=mesh, plot_paths=plot_paths, evaluation_rows=evaluation_rows,
                     variance=variance)
        return _figures(mission, "html", len(route(mission)))
    raise InputError(f"the export format must be one of {', '.join(FORMATS)}, not {fmt!r}")


def _figures(mission: Mission, fmt: str, waypoints: int, mission_items: int | None = None) -> dict:
    """``waypoints``: the positions flown to; ``mission_items``: the MAVLink
    items after home (waypoints plus any yaw commands)."""
    f = mission.figures()
    return {"format": fmt, "waypoints": int(waypoints),
            "mission_items": int(waypoints if mission_items is None else mission_items), "stations": f["stations"],
            "path_length_m": f["path_length_m"], "mission_time_s": f["mission_time_s"],
            "georeferenced": f["georeferenced"]}


def _read_text(path: str) -> str:
    if not os.path.exists(path):
        raise InputError("does not exist", path)
    try:
        with open(path, encoding="utf-8") as handle:
            return handle.read()
    except UnicodeDecodeError:
        raise InputError("is not a text file", path) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None
