"""Hand edits of a planned mission: delete a station, add one, re-solve the tour.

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
see, so the coverage after an edit is recomputed rather than guessed.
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
from hullplanner_app.core.planning.planner import PlanSettings
from hullplanner_app.core.planning.roadmap import workspace_box
from hullplanner_app.core.planning.tour import plan_tour_job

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


def delete_station(mission: Mission, index: int) -> tuple[Mission, list[int]]:
    """The mission without station ``index`` (visiting order); its neighbours are
    joined by a straight unchecked leg. Returns (mission, unchecked leg indices)."""
    n = len(mission.stations)
    if not 0 <= index < n:
        raise InputError(f"there is no station {index + 1}; the mission has {n}")
    if n == 1:
        raise InputError("the mission has only this station; a mission needs at least one")
    stations = _edited(mission)
    del stations[index]
    return _rebuild(mission, stations)


def add_station(mission: Mission, position_m, heading_rad: float, dwell_s: float | None = None
                ) -> tuple[Mission, int, list[int]]:
    """The mission with a new station at ``position_m`` (x, y, z metres, hull
    frame) looking along ``heading_rad``, inserted where it lengthens the
    straight-line tour least. Returns (mission, the new station's index,
    unchecked leg indices). Its view index follows every existing one."""
    p = np.asarray(position_m, np.float64).ravel()
    if p.shape != (3,) or not np.all(np.isfinite(p)) or not math.isfinite(heading_rad):
        raise InputError("a new station needs a finite position x, y, z in metres and a finite heading")
    stations = _edited(mission)
    xyz = np.array([s.position_m for s in stations])
    nxt = np.roll(xyz, -1, axis=0)
    added = np.linalg.norm(xyz - p, axis=1) + np.linalg.norm(nxt - p, axis=1) - np.linalg.norm(nxt - xyz, axis=1)
    after = int(np.argmin(added)) if len(stations) > 1 else 0
    view = max((s.view for s in stations), default=-1) + 1
    dwell = mission.vehicle.scan_s if dwell_s is None else float(dwell_s)
    stations.insert(after + 1, EditedStation(None, p, float(heading_rad), view, dwell))
    rebuilt, unchecked = _rebuild(mission, stations)
    return rebuilt, after + 1, unchecked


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
            "tsp_time_limit_s": s.tsp_time_limit_s, "rrt_time_limit_s": s.rrt_time_limit_s, "seed": s.seed}


def resolve_job(vertices, faces, mission_doc: dict, tour_kwargs: dict, emit: Callable = no_emit,
                cancel_event=None) -> dict:
    """Worker-process entry: solve the tour over the stations of ``mission_doc``
    again (collision-free legs, RRT detours) and return the new mission's
    dictionary; headings, hover times and view indices stay with their stations."""
    mission = Mission.from_dict(mission_doc)
    tour = plan_tour_job(vertices, faces, np.array([s.position_m for s in mission.stations]),
                         cancel_event=cancel_event, emit=emit, **tour_kwargs)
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


def coverage_pct(seen_indptr, seen_indices, inspectable, face_areas, views) -> float:
    """Percent of the inspectable area that the planned views among ``views``
    see (views beyond the planned ones, added by hand, are not counted)."""
    indptr = np.asarray(seen_indptr)
    seen = np.zeros(len(face_areas), bool)
    for v in views:
        if 0 <= v < len(indptr) - 1:
            seen[np.asarray(seen_indices)[indptr[v]:indptr[v + 1]]] = True
    total = float(np.asarray(face_areas)[np.asarray(inspectable, bool)].sum())
    return 100.0 * float(np.asarray(face_areas)[seen].sum()) / max(total, 1e-12)
