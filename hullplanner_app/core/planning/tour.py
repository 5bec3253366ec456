"""The inspection tour: visit every station once, on collision-free legs.

method.md section 5: solve the TSP on straight-line distances, collision-check
each edge of the tour, replace a blocked edge by an RRT path and its cost by the
path's length, solve again, and repeat until the tour stops changing.

Why the loop ends well: the cost matrix holds true leg lengths for the edges
checked so far and straight-line distances (lower bounds of any path) for the
rest. When a solved tour uses only checked edges, its cost is exact, and every
other tour costs at least its lower bound; so the tour stops changing exactly
when a round finds no unchecked edge, and (up to the TSP solver's own gap) no
other tour is shorter on the true costs.

Mission time (method.md): ``scan_s`` per station (no data while moving) plus
the tour length at ``speed_m_s``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hullplanner_app.core.base.atomic import atomic_write
from hullplanner_app.core.base.errors import Cancelled, InputError
from hullplanner_app.core.base.jobs import cancel_test, no_emit
from hullplanner_app.core.planning.paths import ClearanceChecker, PlanningError, describe_point, plan_path, polyline_length
from hullplanner_app.core.planning.tsp import ensure_compiled, solve_tsp

SCAN_S = 5.0
SPEED_M_S = 0.25


@dataclass
class Tour:
    """A closed tour over ``stations`` (n, 3) metres.

    ``order``: station indices in visiting order, starting at station 0; the
    vehicle returns from the last to the first. ``legs[k]``: the polyline (m, 3)
    from ``order[k]`` to ``order[(k + 1) % n]``, ends included (RRT waypoints
    between them when the straight line was blocked); ``leg_lengths_m[k]`` its
    length. ``blocked_edges``: station pairs whose straight line was blocked and
    that RRT joined; ``unconnected_edges``: pairs that RRT could not join (the
    tour avoids them). ``rounds``: TSP solves; ``converged``: the last solve
    used only checked edges. The tour kept is the shortest feasible one of all
    rounds (a heuristic TSP solver may find it before the last round).
    ``seconds``: time spent in collision checks, RRT and the TSP solver, and with the
    default solver ``tsp_load_s``, its one-off load in this process (0 after the first).
    """

    stations: np.ndarray
    order: np.ndarray
    legs: list
    leg_lengths_m: np.ndarray
    blocked_edges: list = field(default_factory=list)
    unconnected_edges: list = field(default_factory=list)
    rounds: int = 0
    converged: bool = True
    seconds: dict = field(default_factory=dict)

    @property
    def length_m(self) -> float:
        return float(np.sum(self.leg_lengths_m))

    def mission_time_s(self, scan_s: float = SCAN_S, speed_m_s: float = SPEED_M_S) -> float:
        """Scan time at every station plus travel time along the tour (seconds)."""
        if not (scan_s >= 0 and speed_m_s > 0):
            raise InputError("the scan time must be zero or more seconds and the speed a positive number of m/s")
        return scan_s * len(self.stations) + self.length_m / speed_m_s

    def figures(self, scan_s: float = SCAN_S, speed_m_s: float = SPEED_M_S) -> dict:
        """The tour's figures for the CLI's --json and for reports."""
        return {"stations": int(len(self.stations)), "length_m": round(self.length_m, 3),
                "mission_time_s": round(self.mission_time_s(scan_s, speed_m_s), 2),
                "blocked_edges": len(self.blocked_edges), "unconnected_edges": len(self.unconnected_edges),
                "rrt_waypoints": int(sum(len(leg) - 2 for leg in self.legs)),
                "rounds": self.rounds, "converged": self.converged,
                **{k: round(v, 3) for k, v in self.seconds.items()}}



def tsp_kicks(n: int) -> int:
    """The own search's kicks for the tour loop's first TSP solve: a fixed count, so the
    same stations and seed give the same tour on any machine (a time limit would not, and
    fast-tsp, the faster solver, has no seed). 1000 + 5 n: about 0.07 s at 300 stations,
    where it finds the same tour as 17,000 kicks (the count until issue 15, 0.4 s)."""
    return 1000 + 5 * int(n)


class RepeatableSolver:
    """The tour loop's default TSP solver: core.tsp's own search with :func:`tsp_kicks`
    kicks for the first solve, then each later solve of the same cities warm-started from
    the previous tour (only the costs of newly blocked legs changed) with a quarter of
    them. Deterministic: the same matrices and seed give the same tours."""

    def __init__(self):
        self.last = None

    def __call__(self, dist, time_limit_s, seed):
        n = len(dist)
        warm = self.last is not None and len(self.last) == n
        tour = solve_tsp(dist, time_limit_s, seed, max_iterations=tsp_kicks(n) // (4 if warm else 1),
                         initial_order=self.last if warm else None)
        self.last = np.asarray(tour.order, np.int64)
        return tour


def _default_solver():
    return RepeatableSolver()


def _solve(tsp_solver: Callable, dist: np.ndarray, time_limit_s: float, seed: int) -> np.ndarray:
    n = len(dist)
    if n <= 3:  # every closed tour over three or fewer stations is the same
        return np.arange(n)
    order = np.asarray(tsp_solver(dist, time_limit_s, seed).order, np.int64).ravel()
    if len(order) == n + 1 and order[0] == order[-1]:
        order = order[:-1]
    if len(order) != n or not np.array_equal(np.sort(order), np.arange(n)):
        raise ValueError(f"the TSP solver returned {len(order)} indices that are not a tour over {n} stations")
    return np.roll(order, -int(np.flatnonzero(order == 0)[0]))


def _edges(order: np.ndarray) -> list[tuple[int, int]]:
    n = len(order)
    if n < 2:
        return []
    return [(int(min(order[k], order[(k + 1) % n])), int(max(order[k], order[(k + 1) % n]))) for k in range(n)]


def _station_sentence(stations: np.ndarray, bad: list[tuple[int, str]]) -> str:
    shown = "; ".join(f"station {i} {describe_point(stations[i])} {why}" for i, why in bad[:3])
    more = f" (and {len(bad) - 3} more)" if len(bad) > 3 else ""
    if len(bad) == 1:
        return f"{shown}, so the tour cannot visit it"
    return f"{len(bad)} stations are not in free space: {shown}{more}"


def plan_tour(stations, checker: ClearanceChecker, tsp_solver: Callable | None = None, tsp_time_limit_s: float = 1.0,
              rrt_time_limit_s: float = 1.0, max_rounds: int = 25, seed: int = 0, cancel=None,
              emit: Callable = no_emit, rrt_attempts: int = 4) -> Tour:
    """The shortest collision-free closed tour over ``stations`` (n, 3) that the
    TSP-and-repair loop finds (see the module docstring).

    ``tsp_solver(dist, time_limit_s, seed)`` returns an object with ``.order``
    (default: :class:`RepeatableSolver`, core.tsp's own search with a kick count,
    warm-started after the first round; ``tsp_time_limit_s`` then being a ceiling). ``rrt_attempts``: RRT runs per blocked edge
    within ``rrt_time_limit_s``, the shortest kept. Raises PlanningError naming the stations
    that are not free, or the station pairs of the final tour that RRT could
    not join; Cancelled when ``cancel`` (an Event or a callable) is set.
    """
    t_start = time.perf_counter()
    stations = np.asarray(stations, np.float64)
    if stations.ndim != 2 or stations.shape[1] < 3 or not len(stations):
        raise InputError(f"the stations must be rows of x, y, z in metres, not an array of shape {stations.shape}")
    stations = np.ascontiguousarray(stations[:, :3])
    if not np.all(np.isfinite(stations)):
        raise InputError("the stations hold coordinates that are not finite numbers")
    if max_rounds < 1:
        raise InputError("the tour repair needs at least one round")
    if not (rrt_time_limit_s > 0 and tsp_time_limit_s >= 0):
        raise InputError("the RRT time limit must be a positive and the TSP time limit a non-negative "
                         "number of seconds")
    stop = cancel_test(cancel)
    tsp_solver = _default_solver() if tsp_solver is None and len(stations) > 3 else tsp_solver
    n = len(stations)
    free = checker.points_free(stations)
    if not free.all():
        bad = [(int(i), checker.why_not_free(stations[i]) or "is not free") for i in np.flatnonzero(~free)]
        raise PlanningError(_station_sentence(stations, bad), stations=[i for i, _ in bad])

    dist = np.linalg.norm(stations[:, None, :] - stations[None, :, :], axis=2)
    big = 10.0 * (float(dist.max()) + 1.0) * n  # a cost no tour pays if it can avoid it
    legs: dict[tuple[int, int], np.ndarray] = {}  # (i, j), i < j -> polyline from i to j
    blocked: list[tuple[int, int]] = []
    failed: list[tuple[int, int]] = []
    seconds = {"collision_checks_s": 0.0, "rrt_s": 0.0, "tsp_s": 0.0}
    if isinstance(tsp_solver, RepeatableSolver):
        # the own search's one-off load in this process (numba and its kernels, PyMatching),
        # apart from the solves
        t0 = time.perf_counter()
        ensure_compiled()
        seconds["tsp_load_s"] = time.perf_counter() - t0
    converged, rounds, order = False, 0, np.arange(n)
    best, best_length = None, np.inf  # the shortest tour seen whose every leg is known and feasible

    def keep_if_best(candidate: np.ndarray) -> None:
        nonlocal best, best_length
        edges = _edges(candidate)
        if all(e in legs for e in edges):
            length = float(sum(dist[i, j] for i, j in edges))
            if length < best_length - 1e-9:
                best, best_length = candidate, length

    for rounds in range(1, max_rounds + 1):
        if stop():
            raise Cancelled()
        emit("progress", (rounds - 1) / max_rounds, f"Solving the tour (round {rounds})")
        t0 = time.perf_counter()
        order = _solve(tsp_solver, dist, tsp_time_limit_s, seed)
        seconds["tsp_s"] += time.perf_counter() - t0
        new = [e for e in dict.fromkeys(_edges(order)) if e not in legs and e not in failed]
        if not new:
            converged = True
            keep_if_best(order)
            break
        t0 = time.perf_counter()
        a, b = stations[[i for i, _ in new]], stations[[j for _, j in new]]
        ok = checker.segments_free(a, b)
        seconds["collision_checks_s"] += time.perf_counter() - t0
        for (i, j), straight in zip(new, ok):
            if straight:
                legs[(i, j)] = np.stack([stations[i], stations[j]])
        todo = [e for e, straight in zip(new, ok) if not straight]
        t0 = time.perf_counter()
        for k, (i, j) in enumerate(todo):
            emit("progress", (rounds - 1 + k / len(todo)) / max_rounds,
                 f"Planning around the hull from station {i} to station {j}")
            try:
                path = plan_path(stations[i], stations[j], checker, rrt_time_limit_s, seed, cancel,
                                 names=(f"station {i}", f"station {j}"), attempts=rrt_attempts)
            except Cancelled:
                raise
            except PlanningError:
                failed.append((i, j))
                dist[i, j] = dist[j, i] = big
                continue
            legs[(i, j)] = path
            blocked.append((i, j))
            dist[i, j] = dist[j, i] = polyline_length(path)
        seconds["rrt_s"] += time.perf_counter() - t0
        keep_if_best(order)

    if best is not None:
        order = best
    bad = [e for e in dict.fromkeys(_edges(order)) if e in failed]
    if bad:
        i, j = bad[0]
        more = f" (and {len(bad) - 1} more station pair{'s' if len(bad) > 2 else ''})" if len(bad) > 1 else ""
        raise PlanningError(f"no collision-free path joins station {i} {describe_point(stations[i])} and station {j} "
                            f"{describe_point(stations[j])} within {rrt_time_limit_s:g} s of RRT search{more}, "
                            f"and the tour cannot avoid {'them' if len(bad) > 1 else 'it'}", edges=bad)
    tour_legs = []
    for k in range(n if n > 1 else 0):
        i, j = int(order[k]), int(order[(k + 1) % n])
        leg = legs[(min(i, j), max(i, j))]
        tour_legs.append(leg if i < j else leg[::-1].copy())
    lengths = np.array([polyline_length(leg) for leg in tour_legs], np.float64)
    seconds["total_s"] = time.perf_counter() - t_start
    emit("progress", 1.0, "Tour done")
    return Tour(stations, order, tour_legs, lengths, blocked, failed, rounds, converged, seconds)


def plan_tour_job(vertices, faces, stations, clearance_m: float = 0.5, workspace_low=None, workspace_high=None,
                  surface_z_m: float = 0.0, step_m: float | None = None, tsp_solver: Callable | None = None,
                  tsp_time_limit_s: float = 1.0, rrt_time_limit_s: float = 1.0, max_rounds: int = 25,
                  seed: int = 0, rrt_attempts: int = 4, cancel_event=None, emit: Callable = no_emit,
                  seafloor_z_m: float | None = None) -> Tour:
    """``plan_tour`` for a worker process (core.base.jobs.run_in_process, ui/jobs.py):
    every argument pickles (mesh arrays, not open3d objects; ``tsp_solver`` a
    module-level function); ``cancel_event`` a multiprocessing Event that OMPL's
    termination condition polls, so cancelling stops a running RRT search."""
    checker = ClearanceChecker((vertices, faces), clearance_m, workspace_low, workspace_high, surface_z_m, step_m,
                               seafloor_z_m=seafloor_z_m)
    return plan_tour(stations, checker, tsp_solver, tsp_time_limit_s, rrt_time_limit_s, max_rounds, seed,
                     cancel_event, emit, rrt_attempts)


def read_stations(path) -> np.ndarray:
    """Stations (n, 3) metres from a .npy array or a text file (.csv, .txt, .xyz)
    of rows x, y, z[, heading ...] separated by commas or spaces (lines starting
    with # and a header line of names are skipped)."""
    import os

    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError("does not exist", path)
    try:
        if path.lower().endswith(".npy"):
            data = np.load(path, allow_pickle=False)
        else:
            with open(path, encoding="utf-8") as handle:
                lines = [ln for ln in handle.read().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
            if lines and not any(ch.isdigit() for ch in lines[0].split(",")[0].split()[0]):
                lines = lines[1:]  # a header of column names
            data = np.array([[float(v) for v in ln.replace(",", " ").split()] for ln in lines], dtype=np.float64)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"is not a table of station coordinates x, y, z in metres ({exc})", path) from None
    if data.ndim != 2 or data.shape[1] < 3 or not len(data):
        raise InputError(f"must hold rows of at least x, y, z in metres, not an array of shape {data.shape}", path)
    if not np.all(np.isfinite(data[:, :3])):
        raise InputError("holds station coordinates that are not finite numbers", path)
    return np.ascontiguousarray(data[:, :3], dtype=np.float64)


def write_tour(path, tour: Tour, scan_s: float = SCAN_S, speed_m_s: float = SPEED_M_S) -> dict:
    """The tour as JSON (stations in visiting order, each leg's waypoints, lengths,
    times), written atomically; returns the figures."""
    import json

    figures = tour.figures(scan_s, speed_m_s)
    doc = {"format": "hullplanner-tour", "version": 1, "scan_s": scan_s, "speed_m_s": speed_m_s, **figures,
           "order": [int(i) for i in tour.order],
           "stations_m": [[round(float(v), 4) for v in tour.stations[i]] for i in tour.order],
           "legs": [{"from": int(tour.order[k]), "to": int(tour.order[(k + 1) % len(tour.order)]),
                     "length_m": round(float(tour.leg_lengths_m[k]), 4),
                     "travel_s": round(float(tour.leg_lengths_m[k]) / speed_m_s, 2),
                     "waypoints_m": [[round(float(v), 4) for v in p] for p in leg]}
                    for k, leg in enumerate(tour.legs)]}
    with atomic_write(path, "w") as handle:
        json.dump(doc, handle, indent=1)
    return figures
