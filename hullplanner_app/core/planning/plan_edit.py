"""Hand edits of a planned mission: delete a station, add one, type a station's
position, depth, heading or hover time, move it in the visiting order, insert
one half-way along a leg, re-solve the tour.

The Planner panel lets the operator drop a station the planner chose or add one
where they want a closer look. Until the tour is solved again, the stations
next to an edit are joined by straight legs that nobody has checked against the
hull; those legs are listed (``unchecked_legs``) so the panel can say so and
refuse to export a mission that might run the vehicle into the ship. Re-solving
runs core/planning/tour.py over the edited stations (in a worker process:
``resolve_job``) and rebuilds the mission with every station's heading, hover
time and view index kept.

The plan result (core/document/results.py, ``results.plan``) holds, besides the mission, which
faces each planned view sees (CSR arrays) and which faces any feasible view can
see, so the coverage after an edit is recomputed rather than guessed. A station
moved or turned by hand no longer looks where its planned view did, so it gets a
view index past the planned ones (``planned_views``), and what it sees is worked
out with the plan's sonar model, as for a station added by hand
(:func:`hand_seen_faces`, kept in the plan's meta as ``hand_seen``).

Every edit can be checked against the hull (``checker``, a
core/planning/paths.py ClearanceChecker built as the plan was, see
:func:`edit_checker`): a station the edit would place in the hull's clearance,
inside the hull, above the water or below the seafloor is refused with one
sentence, and each new straight leg is tested as the tour planner tests its
edges, so only the legs that really pass too close stay unchecked (and need
the tour re-solved).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Callable

import numpy as np

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.jobs import no_emit
from hullplanner_app.core.mission.mission import Mission
from hullplanner_app.core.planning.paths import ClearanceChecker
from hullplanner_app.core.planning.planner import PlanSettings
from hullplanner_app.core.planning.roadmap import workspace_box
from hullplanner_app.core.planning.tour import plan_tour_job
from hullplanner_app.core.survey.site import typed_heading_rad

PICK_STANDOFF_M = 1.0  # a picked station sits this far beyond the clearance, out along the face normal


@dataclass
class EditedStation:
    """A station of an edited mission, in visiting order. ``old``: its index in
    the mission it came from (None for a new one)."""

    old: int | None
    position_m: np.ndarray
    heading_rad: float
    view: int
    dwell_s: float


def _rebuild(mission: Mission, stations: list[EditedStation]) -> tuple[Mission, list[int]]:
    """The mission over ``stations``: a leg of the old mission is kept where two
    stations follow each other as before; any other pair gets a straight,
    unchecked leg. Returns the mission and the indices of its unchecked legs."""
    n = len(stations)
    if n == 0:
        raise InputError("a mission needs at least one station")
    old_n = len(mission.stations)
    old_legs = {leg.from_station: leg for leg in mission.legs}
    legs, unchecked = [], []
    for k in range(n if n > 1 else 0):
        a, b = stations[k], stations[(k + 1) % n]
        leg = old_legs.get(a.old) if a.old is not None else None
        if leg is not None and b.old is not None and leg.to_station == b.old and (b.old - a.old) % old_n == 1:
            legs.append(np.asarray(leg.waypoints_m, np.float64))
        else:
            legs.append(np.stack([a.position_m, b.position_m]).astype(np.float64))
            unchecked.append(k)
    tour = SimpleNamespace(stations=np.array([s.position_m for s in stations], np.float64), order=np.arange(n),
                           legs=legs)
    rebuilt = Mission.from_tour(tour, [s.heading_rad for s in stations], mission.vehicle, mission.origin,
                                dwell_s=[s.dwell_s for s in stations], surface_z_m=mission.surface_z_m,
                                seafloor_z_m=mission.seafloor_z_m)
    for station, edited in zip(rebuilt.stations, stations):
        station.view = int(edited.view)
    provenance = dict(mission.provenance)
    provenance["edited"] = True
    return replace(rebuilt, provenance=provenance), unchecked


def _edited(mission: Mission) -> list[EditedStation]:
    return [EditedStation(s.index, np.asarray(s.position_m, np.float64), float(s.heading_rad), int(s.view),
                          float(s.dwell_s)) for s in mission.stations]


def delete_station(mission: Mission, index: int, checker: ClearanceChecker | None = None
                   ) -> tuple[Mission, list[int]]:
    """The mission without station ``index`` (visiting order); its neighbours are
    joined by a straight leg, unchecked unless the ``checker`` passes it. Returns
    (mission, unchecked leg indices)."""
    n = len(mission.stations)
    if not 0 <= index < n:
        raise InputError(f"there is no station {index + 1}; the mission has {n}")
    if n == 1:
        raise InputError("the mission has only this station; a mission needs at least one")
    stations = _edited(mission)
    del stations[index]
    rebuilt, unchecked = _rebuild(mission, stations)
    return rebuilt, blocked_legs(rebuilt, unchecked, checker)


def add_station(mission: Mission, position_m, heading_rad: float, dwell_s: float | None = None,
                checker: ClearanceChecker | None = None, planned_views: int = 0) -> tuple[Mission, int, list[int]]:
    """The mission with a new station at ``position_m`` (x, y, z metres, hull
    frame) looking along ``heading_rad``, inserted where it lengthens the
    straight-line tour least. Returns (mission, the new station's index,
    unchecked leg indices: every new one, or those the ``checker`` finds blocked).
    Its view index follows every existing and planned (``planned_views``) one."""
    p = np.asarray(position_m, np.float64).ravel()
    if p.shape != (3,) or not np.all(np.isfinite(p)) or not math.isfinite(heading_rad):
        raise InputError("a new station needs a finite position x, y, z in metres and a finite heading")
    stations = _edited(mission)
    xyz = np.array([s.position_m for s in stations])
    nxt = np.roll(xyz, -1, axis=0)
    added = np.linalg.norm(xyz - p, axis=1) + np.linalg.norm(nxt - p, axis=1) - np.linalg.norm(nxt - xyz, axis=1)
    after = int(np.argmin(added)) if len(stations) > 1 else 0
    _check_position(checker, after + 2, p)
    view = _free_view(stations, planned_views)
    dwell = mission.vehicle.scan_s if dwell_s is None else float(dwell_s)
    stations.insert(after + 1, EditedStation(None, p, float(heading_rad), view, dwell))
    rebuilt, unchecked = _rebuild(mission, stations)
    return rebuilt, after + 1, blocked_legs(rebuilt, unchecked, checker)


def _free_view(stations: list[EditedStation], planned_views: int) -> int:
    """A view index no planned view and no station has (so coverage does not count it)."""
    return max(max((s.view for s in stations), default=-1) + 1, int(planned_views))


def blocked_legs(mission: Mission, unchecked: list[int], checker: ClearanceChecker | None) -> list[int]:
    """Of the new straight legs ``unchecked`` (indices into ``mission.legs``), those
    the clearance check does not pass (all of them without a ``checker``)."""
    if checker is None or not unchecked:
        return list(unchecked)
    ends = np.array([[mission.legs[k].waypoints_m[0], mission.legs[k].waypoints_m[-1]] for k in unchecked])
    free = checker.segments_free(ends[:, 0], ends[:, 1])
    return [k for k, ok in zip(unchecked, free) if not ok]


def _check_position(checker: ClearanceChecker | None, number: int, p: np.ndarray) -> None:
    if checker is None:
        return
    why = checker.why_not_free(p)
    if why is not None:
        raise InputError(f"station {number} cannot go to x = {p[0]:.2f}, y = {p[1]:.2f}, z = {p[2]:.2f} m, "
                         f"which {why}")


def set_station(mission: Mission, index: int, position_m=None, heading_rad: float | None = None,
                dwell_s: float | None = None, checker: ClearanceChecker | None = None,
                planned_views: int = 0) -> tuple[Mission, list[int]]:
    """Station ``index`` (visiting order) given a new ``position_m`` (x, y, z metres,
    hull frame), ``heading_rad`` (hull frame, from +x toward +y) and/or hover time
    ``dwell_s`` (seconds); what is None stays. A move replaces its two legs by
    straight ones. Returns (mission, the legs still unchecked: new legs the
    ``checker`` finds blocked, or every new leg without one). InputError, the
    mission untouched, for a position that is not free water or a negative time."""
    n = len(mission.stations)
    if not 0 <= index < n:
        raise InputError(f"there is no station {index + 1}; the mission has {n}")
    stations = _edited(mission)
    s = stations[index]
    moved = turned = False
    if position_m is not None:
        p = np.asarray(position_m, np.float64).ravel()
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError(f"station {index + 1} needs a finite position x, y, z in metres")
        moved = bool(np.linalg.norm(p - s.position_m) > 1e-9)
        if moved:
            _check_position(checker, index + 1, p)
            s.position_m = p
    if heading_rad is not None:
        if not math.isfinite(heading_rad):
            raise InputError(f"station {index + 1} needs a finite heading")
        turned = abs(math.remainder(float(heading_rad) - s.heading_rad, 2 * math.pi)) > 1e-9
        s.heading_rad = float(math.remainder(float(heading_rad), 2 * math.pi))
    if dwell_s is not None:
        if not (math.isfinite(dwell_s) and dwell_s >= 0):
            raise InputError(f"the hover time of station {index + 1} must be zero or more seconds")
        s.dwell_s = float(dwell_s)
    if moved or turned:
        s.view = _free_view(stations, planned_views)
    if moved:  # its legs are new: no old leg joins a station that is not where it was
        s.old = None
    rebuilt, unchecked = _rebuild(mission, stations)
    return rebuilt, blocked_legs(rebuilt, unchecked, checker)


def move_in_order(mission: Mission, index: int, new_index: int,
                  checker: ClearanceChecker | None = None) -> tuple[Mission, list[int]]:
    """Station ``index`` visited at place ``new_index`` instead (visiting order, the
    others keep theirs); the legs around the old and new places become straight
    ones. Returns (mission, the legs still unchecked)."""
    n = len(mission.stations)
    if not 0 <= index < n:
        raise InputError(f"there is no station {index + 1}; the mission has {n}")
    if not 0 <= new_index < n:
        raise InputError(f"station {index + 1} cannot move to place {new_index + 1}; the mission has {n} stations")
    stations = _edited(mission)
    stations.insert(new_index, stations.pop(index))
    rebuilt, unchecked = _rebuild(mission, stations)
    return rebuilt, blocked_legs(rebuilt, unchecked, checker)


def insert_after(mission: Mission, index: int, position_m=None, heading_rad: float | None = None,
                 checker: ClearanceChecker | None = None, planned_views: int = 0
                 ) -> tuple[Mission, int, list[int]]:
    """A new station visited right after station ``index``: at ``position_m``, or
    half-way along the leg from it (the middle of the leg's length, detours
    included), heading as station ``index`` unless ``heading_rad`` is given, with
    the vehicle's scan time. Returns (mission, the new station's index, the legs
    still unchecked)."""
    n = len(mission.stations)
    if not 0 <= index < n:
        raise InputError(f"there is no station {index + 1}; the mission has {n}")
    stations = _edited(mission)
    if position_m is None:
        leg = next((leg for leg in mission.legs if leg.from_station == index), None)
        if leg is None:
            raise InputError("a one-station mission has no leg to insert a station on; add one by picking")
        p = point_along(np.asarray(leg.waypoints_m, np.float64), 0.5)
    else:
        p = np.asarray(position_m, np.float64).ravel()
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError("a new station needs a finite position x, y, z in metres")
    _check_position(checker, index + 2, p)
    heading = stations[index].heading_rad if heading_rad is None else float(heading_rad)
    stations.insert(index + 1, EditedStation(None, p, heading, _free_view(stations, planned_views),
                                             mission.vehicle.scan_s))
    rebuilt, unchecked = _rebuild(mission, stations)
    return rebuilt, index + 1, blocked_legs(rebuilt, unchecked, checker)


def typed_change(station, site, x: float | None = None, y: float | None = None, depth: float | None = None,
                 heading_deg: float | None = None, dwell_s: float | None = None) -> dict:
    """What an operator typed for ``station`` (the waypoint table's cells, ``hullplanner
    edit-plan``'s options) as :func:`set_station`'s keywords: x and y in metres (hull
    frame), depth in metres below ``site``'s water surface, heading in degrees as
    site.shown_heading_deg shows it, dwell in seconds; None leaves a value as it is."""
    change = {}
    if x is not None or y is not None or depth is not None:
        position = np.array(station.position_m, np.float64)
        for axis, value in ((0, x), (1, y)):
            if value is not None:
                position[axis] = value
        if depth is not None:
            position[2] = site.surface_z_m - depth
        change["position_m"] = position
    if heading_deg is not None:
        change["heading_rad"] = typed_heading_rad(heading_deg, site)
    if dwell_s is not None:
        change["dwell_s"] = dwell_s
    return change


def unchecked_pairs(mission: Mission, new_legs, earlier=()) -> set[tuple[int, int]]:
    """The mission's unchecked legs as (view, view) pairs, which stay true through later
    edits: ``new_legs`` (leg indices of ``mission`` an edit made and the checker did not
    pass) and those of the ``earlier`` pairs the mission still flies."""
    views = [s.view for s in mission.stations]
    n = len(views)
    flown = {(views[k], views[(k + 1) % n]) for k in range(len(mission.legs))}
    return {(views[k], views[(k + 1) % n]) for k in new_legs} | ({tuple(p) for p in earlier} & flown)


def stored_hand_seen(meta: dict | None) -> dict[int, np.ndarray]:
    """The faces each station placed by hand sees, {view: face indices}, as a plan's meta stores them."""
    return {int(k): np.asarray(v, np.int64) for k, v in ((meta or {}).get("hand_seen") or {}).items()}


def edited_plan_meta(meta: dict, mission: Mission, pairs, hand_seen: dict | None) -> dict:
    """A plan's meta with ``mission`` as edited: its unchecked leg ``pairs``
    (unchecked_pairs) and what its hand-placed stations see (hand_seen_faces; None
    keeps the stored record). The Planner panel and ``hullplanner edit-plan`` store it."""
    out = dict(meta)
    out["mission"] = mission.to_dict()
    out["unchecked_legs"] = sorted([list(p) for p in pairs])
    if hand_seen is not None:
        out["hand_seen"] = {str(v): np.asarray(faces).tolist() for v, faces in hand_seen.items()}
    return out


def point_along(polyline: np.ndarray, fraction: float) -> np.ndarray:
    """The point ``fraction`` of the way along ``polyline`` (k, 3) by length."""
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    total = float(seg.sum())
    if total <= 0:
        return polyline[0].copy()
    target, run = fraction * total, np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.clip(np.searchsorted(run, target, side="right") - 1, 0, len(seg) - 1))
    t = (target - run[k]) / seg[k] if seg[k] > 0 else 0.0
    return polyline[k] + t * (polyline[k + 1] - polyline[k])


def edit_checker(mesh, settings: dict) -> ClearanceChecker:
    """The clearance check the plan's legs were planned with (:func:`tour_arguments`: its
    clearance, workspace box, water surface and seafloor), for checking hand edits in
    the GUI thread (building it takes a tenth of a second on a full stern, checking a
    station or two legs milliseconds: benchmarks/bench_plan_edit.py)."""
    k = tour_arguments(mesh, settings)
    return ClearanceChecker(mesh, k["clearance_m"], k["workspace_low"], k["workspace_high"], k["surface_z_m"],
                            seafloor_z_m=k["seafloor_z_m"])


def station_from_pick(point_m, normal, clearance_m: float, standoff_m: float = PICK_STANDOFF_M
                      ) -> tuple[np.ndarray, float]:
    """Where to hover to look at a picked hull point: ``clearance_m + standoff_m``
    out along the face's unit ``normal``, heading toward the point. Under a flat
    bottom (normal straight down) the heading has no horizontal direction and is
    0 (starboard); the sonar's pitch sweep still looks up at the point."""
    point = np.asarray(point_m, np.float64).ravel()
    normal = np.asarray(normal, np.float64).ravel()
    length = float(np.linalg.norm(normal))
    if point.shape != (3,) or normal.shape != (3,) or length == 0 or not np.all(np.isfinite(point)):
        raise InputError("the picked point needs a position and a face normal")
    normal = normal / length
    position = point + (clearance_m + standoff_m) * normal
    look = point - position
    heading = math.atan2(look[1], look[0]) if math.hypot(look[0], look[1]) > 1e-6 * (clearance_m + standoff_m) else 0.0
    return position, heading


def tour_arguments(mesh, settings: dict) -> dict:
    """The keyword arguments of core/planning/tour.py plan_tour_job that plan the legs as
    the plan did (clearance, workspace box, water surface, time limits, seed)."""
    s = PlanSettings.from_dict(settings)
    lo, hi = workspace_box(mesh, s.view_model(), s.roadmap_settings())
    return {"clearance_m": s.clearance_m, "workspace_low": lo, "workspace_high": hi,
            "surface_z_m": float(s.surface_z_m) if s.surface_z_m is not None else float("inf"),
            "tsp_time_limit_s": s.tsp_time_limit_s, "rrt_time_limit_s": s.rrt_time_limit_s, "seed": s.seed,
            "seafloor_z_m": s.seafloor_z_m}


def resolve_job(vertices, faces, mission_doc: dict, tour_kwargs: dict, emit: Callable = no_emit,
                cancel_event=None) -> dict:
    """Worker-process entry: solve the tour over the stations of ``mission_doc``
    again (collision-free legs, RRT detours) and return the new mission's
    dictionary; headings, hover times and view indices stay with their stations."""
    mission = Mission.from_dict(mission_doc)
    tour = plan_tour_job(vertices, faces, np.array([s.position_m for s in mission.stations]),
                         cancel_event=cancel_event, emit=emit, **tour_kwargs)
    return resolved_mission(mission, tour).to_dict()


def replan_legs_job(vertices, faces, mission_doc: dict, tour_kwargs: dict, emit: Callable = no_emit,
                    cancel_event=None) -> dict:
    """Worker-process entry: every leg of ``mission_doc`` checked against the hull as
    the tour planner checks its edges, and each one that fails planned around the
    hull by RRT (core/planning/paths.py plan_path), in the visiting order as it is
    (Re-solve tour solves the order again; this keeps the operator's). Returns the
    new mission's dictionary; PlanningError names a leg no path joins."""
    from hullplanner_app.core.planning.paths import plan_path

    mission = Mission.from_dict(mission_doc)
    k = tour_kwargs
    checker = ClearanceChecker((vertices, faces), k["clearance_m"], k.get("workspace_low"), k.get("workspace_high"),
                               k.get("surface_z_m", 0.0), seafloor_z_m=k.get("seafloor_z_m"))
    n = len(mission.stations)
    legs = []
    for i, leg in enumerate(mission.legs):
        emit("progress", i / max(len(mission.legs), 1), f"Checking leg {i + 1} of {len(mission.legs)}")
        wp = np.asarray(leg.waypoints_m, np.float64)
        if checker.polyline_free(wp):
            legs.append(wp)
        else:
            legs.append(plan_path(wp[0], wp[-1], checker, k.get("rrt_time_limit_s", 1.0), k.get("seed", 0),
                                  cancel=cancel_event, names=(f"station {i + 1}", f"station {(i + 1) % n + 1}")))
    emit("progress", 1.0, "Legs planned")
    tour = SimpleNamespace(stations=np.array([s.position_m for s in mission.stations]), order=np.arange(n),
                           legs=legs)
    return resolved_mission(mission, tour).to_dict()


def resolved_mission(mission: Mission, tour) -> Mission:
    """``mission`` flown in the order and along the legs of ``tour`` (a tour over
    the mission's stations, index for index)."""
    old = mission.stations
    if len(tour.stations) != len(old):
        raise InputError(f"the tour has {len(tour.stations)} stations but the mission {len(old)}")
    rebuilt = Mission.from_tour(tour, [s.heading_rad for s in old], mission.vehicle, mission.origin,
                                dwell_s=[s.dwell_s for s in old], surface_z_m=mission.surface_z_m,
                                seafloor_z_m=mission.seafloor_z_m)
    for station in rebuilt.stations:
        station.view = int(old[station.view].view)  # from_tour numbers views by tour station
    return replace(rebuilt, provenance=dict(mission.provenance, edited=True))


def coverage_pct(seen_indptr, seen_indices, inspectable, face_areas, views, hand_seen: dict | None = None) -> float:
    """Percent of the inspectable area that the views among ``views`` see: planned
    views by the plan's CSR arrays, views past them (placed, moved or turned by hand)
    by ``hand_seen`` ({view: face indices}, :func:`hand_seen_faces`); a hand view
    without an entry is not counted."""
    indptr = np.asarray(seen_indptr)
    seen = np.zeros(len(face_areas), bool)
    hand_seen = hand_seen or {}
    for v in views:
        if 0 <= v < len(indptr) - 1:
            seen[np.asarray(seen_indices)[indptr[v]:indptr[v + 1]]] = True
        elif int(v) in hand_seen:
            seen[np.asarray(hand_seen[int(v)], np.int64)] = True
    inspectable = np.asarray(inspectable, bool)
    total = float(np.asarray(face_areas)[inspectable].sum())
    return 100.0 * float(np.asarray(face_areas)[seen & inspectable].sum()) / max(total, 1e-12)


def visibility_engine(mesh, settings: dict):
    """The plan's sonar model on ``mesh`` (core/planning/views.py VisibilityEngine), to
    work out what a station placed by hand sees as the planner would have."""
    from hullplanner_app.core.planning.views import VisibilityEngine

    return VisibilityEngine(mesh, PlanSettings.from_dict(settings).view_model())


def hand_seen_faces(engine, mission: Mission, planned_views: int, known: dict | None = None) -> dict[int, np.ndarray]:
    """{view: sorted face indices} for every station of ``mission`` past the planned
    views: taken from ``known`` where it has the view, else seen through ``engine``
    from the station's pose (milliseconds a station). Views no station has are dropped,
    so the record follows deletions."""
    known = {int(k): v for k, v in (known or {}).items()}
    out: dict[int, np.ndarray] = {}
    todo = [s for s in mission.stations if s.view >= planned_views]
    missing = [s for s in todo if s.view not in known]
    if missing:
        views = np.array([[*s.position_m, s.heading_rad] for s in missing], np.float64)
        for s, faces in zip(missing, engine.visible(views)):
            known[s.view] = faces
    for s in todo:
        out[s.view] = np.asarray(known[s.view], np.int64)
    return out
