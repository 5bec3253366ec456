"""Collision-free travel between stations: the clearance test and OMPL RRT paths.

The vehicle travels in straight lines between hover stations; a straight leg
that comes closer to the hull than the clearance is replaced by a path that
OMPL's RRTConnect finds around the obstacle (method.md section 5, "Tour").

Free space is what the vehicle may occupy: at least ``clearance_m`` from the
mesh, inside the workspace box, at or below the water surface, and not inside
a solid part of the mesh (a point deep inside the hull is far from its
surface, so the distance alone would call it free). An open model (no deck, a
forward cut, many pieces) has its holes capped first (core/planning/solids.py), and the
clearance is kept from the caps too, so no path slips in through a hole.

The guarantee of a segment check (``ClearanceChecker.segment_free`` and
``segments_free``): the distance to a surface is 1-Lipschitz, so on a piece of the
segment of length l whose ends are at distances d0 and d1 from the mesh, every point is
at least (d0 + d1 - l) / 2 from it. The check measures both ends, and halves every piece
whose bound is below ``guaranteed_clearance_m`` = ``clearance_m - step_m / 2``, measuring
the new midpoints, until every piece is bounded (the segment passes) or a measured point
is closer than ``clearance_m`` (it fails). A piece no longer than ``step_m`` <=
``clearance_m / 2`` with both ends at ``clearance_m`` or more is always bounded, so the
halving ends, and every point of a passing segment is at least ``guaranteed_clearance_m``
(>= 3/4 of the clearance) from the mesh. The segment therefore never touches the mesh, so
it stays on the outside like its ends; the box and the half-space below the surface are
convex, so it stays in them like its ends. In open water a leg metres from the hull is
settled by its two ends, not by a sample every ``step_m`` (a distance query costs 10 to
40 microseconds a point on a 180k-triangle stern, so this is what makes the checks fast).

OMPL's ``solve`` holds the GIL: in the GUI, run ``plan_path`` (or
``tour.plan_tour_job``) in a worker process; cancellation is polled through
OMPL's termination condition.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import open3d as o3d

from hullplanner_app.core.base.errors import Cancelled, InputError
from hullplanner_app.core.base.jobs import cancel_test
from hullplanner_app.core.base.geometry import TriangleMesh, describe_point
from hullplanner_app.core.planning.solids import Solids

#: defaults: half a metre of clearance; the box reaches one sonar range (4 m) past the mesh
DEFAULT_CLEARANCE_M = 0.5
DEFAULT_MARGIN_M = 4.0

_SEEDED = False  # OMPL's random seed can be set only once per process


class PlanningError(InputError):
    """No collision-free path could be found (or a station is not in free space).

    ``edges`` lists the station pairs (i, j) that could not be joined, and
    ``stations`` the station indices that are not free, when known.
    """

    def __init__(self, problem: str, edges=(), stations=()):
        super().__init__(problem)
        self.edges = [tuple(int(k) for k in e) for e in edges]
        self.stations = [int(k) for k in stations]


class ClearanceChecker:
    """Is a point, or a straight segment, in the vehicle's free space?

    ``mesh``: a TriangleMesh, or a (vertices, faces) pair (what a worker process
    receives, since open3d objects do not pickle). ``clearance_m``: the least
    distance to the mesh. ``workspace_low``/``workspace_high``: the box (3
    numbers each, metres); by default the mesh's bounding box grown by
    ``margin_m``. ``surface_z_m``: the water surface; free points have
    z <= surface_z_m (the box top is lowered to it); ``seafloor_z_m``: the
    seafloor, if any (the box bottom is raised to it). ``step_m``: the sampling
    step of segment checks, at most half the clearance (default a quarter).
    """

    def __init__(self, mesh, clearance_m: float = DEFAULT_CLEARANCE_M, workspace_low=None, workspace_high=None,
                 surface_z_m: float = 0.0, step_m: float | None = None, margin_m: float = DEFAULT_MARGIN_M,
                 seafloor_z_m: float | None = None):
        if isinstance(mesh, TriangleMesh):
            vertices, faces = mesh.vertices, mesh.faces
        else:
            vertices, faces = mesh
        vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
        if not len(faces):
            raise InputError("the mesh has no triangles, so there is nothing to keep clear of")
        if not (np.isfinite(clearance_m) and clearance_m > 0):
            raise InputError("the clearance must be a positive distance in metres")
        step_m = clearance_m / 4 if step_m is None else float(step_m)
        if not (step_m > 0 and step_m <= clearance_m / 2 + 1e-12):
            raise InputError(f"the collision-check step must be positive and at most half the clearance "
                             f"({clearance_m / 2:g} m), not {step_m:g} m")
        lo, hi = vertices.min(axis=0) - margin_m, vertices.max(axis=0) + margin_m
        low = lo if workspace_low is None else np.asarray(workspace_low, np.float64).reshape(3)
        high = hi if workspace_high is None else np.asarray(workspace_high, np.float64).reshape(3)
        high, low = high.copy(), low.copy()
        high[2] = min(high[2], float(surface_z_m))
        if seafloor_z_m is not None:
            low[2] = max(low[2], float(seafloor_z_m))
        if not np.all(high > low):
            raise InputError("the workspace box is empty (below the water surface, every upper bound must "
                             "exceed its lower bound)")
        self.vertices, self.faces = vertices, faces
        self.clearance_m = float(clearance_m)
        self.step_m = step_m
        self.low, self.high = low, high
        self.surface_z_m = float(surface_z_m)
        self.seafloor_z_m = None if seafloor_z_m is None else float(seafloor_z_m)
        # an open model (no deck, a forward cut) is capped, so nobody slips in through its holes
        self.solids = Solids(vertices, faces)
        self._scene = self.solids.obstacle
        self.distance_queries = 0

    @property
    def guaranteed_clearance_m(self) -> float:
        """The least distance to the mesh of any point of a segment that passes."""
        return self.clearance_m - self.step_m / 2

    def distance(self, points) -> np.ndarray:
        """Unsigned distance (metres) from each point to the mesh surface."""
        p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3), np.float32)
        self.distance_queries += len(p)
        if not len(p):
            return np.zeros(0)
        return self._scene.compute_distance(o3d.core.Tensor(p)).numpy().astype(np.float64)

    def inside(self, points) -> np.ndarray:
        """True for points inside a solid piece of the mesh, closed or capped
        (core/planning/solids.py: each piece on its own, so parts that overlap, like a
        rudder buried in the counter, still count; three rays vote)."""
        return self.solids.inside(points)

    def in_box(self, points) -> np.ndarray:
        p = np.asarray(points, np.float64).reshape(-1, 3)
        return np.all((p >= self.low) & (p <= self.high), axis=1)

    def points_free(self, points) -> np.ndarray:
        """True for each point in free space (clearance, box, surface, not inside)."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        ok = self.in_box(p)
        if ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = self.distance(p[idx]) >= self.clearance_m
        if ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = ~self.inside(p[idx])
        return ok

    def why_not_free(self, point) -> str | None:
        """Why a point is not free, in the operator's words (None when it is)."""
        p = np.asarray(point, np.float64).reshape(3)
        if p[2] > self.surface_z_m:
            return f"is above the water surface (z = {self.surface_z_m:g} m)"
        if self.seafloor_z_m is not None and p[2] < self.seafloor_z_m:
            return f"is below the seafloor (z = {self.seafloor_z_m:g} m)"
        if not self.in_box(p)[0]:
            return (f"is outside the workspace box {describe_point(self.low)} to {describe_point(self.high)}")
        if self.inside(p)[0]:
            return "is inside the mesh (inside the hull)"
        d = float(self.distance(p)[0])
        if d < self.clearance_m:
            return f"is {d:.2f} m from the hull, closer than the clearance of {self.clearance_m:g} m"
        return None

    def segment_free(self, a, b, d_a: float | None = None, d_b: float | None = None) -> bool:
        """True when the straight segment a->b is free (see the module docstring for
        the guarantee: every point keeps ``guaranteed_clearance_m``). ``d_a``, ``d_b``:
        the ends' distances to the mesh when already measured (the RRT's states).

        The same test as :meth:`segments_free`, written for one segment in plain Python
        floats: OMPL calls it for every motion, where numpy's per-call overhead on
        three-element arrays would cost more than the distance queries."""
        ax, ay, az = (float(v) for v in np.asarray(a, np.float64).reshape(3))
        bx, by, bz = (float(v) for v in np.asarray(b, np.float64).reshape(3))
        lo, hi = self.low, self.high
        for x, y, z in ((ax, ay, az), (bx, by, bz)):
            if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2]):
                return False
        clearance, bound = self.clearance_m, self.guaranteed_clearance_m
        if d_a is None or d_b is None:
            d = self.distance([[ax, ay, az], [bx, by, bz]])
            d_a, d_b = float(d[0]), float(d[1])
        if d_a < clearance or d_b < clearance:
            return False
        full = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
        pieces = [(0.0, 1.0, d_a, d_b)]
        while True:
            pieces = [q for q in pieces if (q[2] + q[3] - (q[1] - q[0]) * full) / 2 < bound]
            if not pieces:
                return True
            mids = [(q[0] + q[1]) / 2 for q in pieces]
            dm = self.distance([[ax + t * (bx - ax), ay + t * (by - ay), az + t * (bz - az)] for t in mids])
            if float(dm.min()) < clearance:
                return False
            pieces = [r for q, t, m in zip(pieces, mids, dm.tolist()) for r in ((q[0], t, q[2], m), (t, q[1], m, q[3]))]

    def segments_free(self, starts, ends) -> np.ndarray:
        """``segment_free`` for many segments (a tour's edges), one distance query per
        halving round for all of them (module docstring: the bound and the halving)."""
        starts = np.asarray(starts, np.float64).reshape(-1, 3)
        ends = np.asarray(ends, np.float64).reshape(-1, 3)
        m = len(starts)
        if m == 0:
            return np.zeros(0, bool)
        ok = self.in_box(starts) & self.in_box(ends)
        idx = np.flatnonzero(ok)
        if not len(idx):
            return ok
        d = self.distance(np.concatenate([starts[idx], ends[idx]]))
        d0, d1 = d[:len(idx)], d[len(idx):]
        ok[idx] = (d0 >= self.clearance_m) & (d1 >= self.clearance_m)
        keep = ok[idx]
        # open pieces: segment, parameter range [t0, t1], distances at both ends
        seg, t0, t1, d0, d1 = idx[keep], np.zeros(keep.sum()), np.ones(keep.sum()), d0[keep], d1[keep]
        full = np.linalg.norm(ends - starts, axis=1)
        bound = self.guaranteed_clearance_m
        while len(seg):
            length = (t1 - t0) * full[seg]
            open_ = (d0 + d1 - length) / 2 < bound
            open_ &= ok[seg]  # a segment already failed needs no more work
            seg, t0, t1, d0, d1 = seg[open_], t0[open_], t1[open_], d0[open_], d1[open_]
            if not len(seg):
                break
            tm = (t0 + t1) / 2
            dm = self.distance(starts[seg] + tm[:, None] * (ends[seg] - starts[seg]))
            close = dm < self.clearance_m
            ok[seg[close]] = False
            seg = np.concatenate([seg, seg])
            t0, t1 = np.concatenate([t0, tm]), np.concatenate([tm, t1])
            d0, d1 = np.concatenate([d0, dm]), np.concatenate([dm, d1])
        return ok

    def polyline_free(self, waypoints) -> bool:
        w = np.asarray(waypoints, np.float64).reshape(-1, 3)
        return bool(len(w) >= 2 and self.segments_free(w[:-1], w[1:]).all())


def polyline_length(waypoints) -> float:
    """Length in metres of a polyline (k, 3)."""
    w = np.asarray(waypoints, np.float64).reshape(-1, 3)
    return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum()) if len(w) > 1 else 0.0


def plan_path(a, b, checker: ClearanceChecker, time_limit_s: float = 1.0, seed: int = 0, cancel=None,
              simplify_time_s: float | None = None, names: tuple[str, str] | None = None,
              attempts: int = 4) -> np.ndarray:
    """A collision-free polyline from ``a`` to ``b`` (k, 3), both ends included.

    The straight segment is returned as is when it is free. Otherwise OMPL's
    RRTConnect searches the workspace box (a validity checker on the clearance
    and a motion validator that is ``checker.segment_free``), the path is
    simplified (shortcuts, vertex reduction), and every segment of the result is
    checked again; a segment that fails is re-planned, so the result always
    passes ``checker.polyline_free``. One RRTConnect run picks a way round at
    random (over or under a wall), so ``attempts`` runs are made and the
    shortest simplified path is kept. Each run stops at its first solution and
    its simplification runs until it stops improving, so how much work is done
    does not depend on the machine's speed; ``time_limit_s`` per run (and
    ``simplify_time_s``, default the larger of 2 s and the run's limit) are
    ceilings that only a path that cannot be found, or a pathological one, reaches.

    ``names`` name the two ends in messages (e.g. "station 3"). Raises
    PlanningError, naming both ends, when an end is not free or no path is
    found within ``time_limit_s``; Cancelled when ``cancel`` (an Event
    or a callable) is set while searching. ``seed`` seeds OMPL's generator on
    the first search of the process (OMPL allows it only once); later searches
    continue that stream, so a whole run in a fresh process (a worker, the CLI)
    repeats.
    """
    a, b = np.asarray(a, np.float64).reshape(3), np.asarray(b, np.float64).reshape(3)
    label_a, label_b = (f"{n} {describe_point(p)}" for n, p in zip(names or ("the waypoint",) * 2, (a, b)))
    if not (time_limit_s > 0):
        raise InputError("the path planning time limit must be a positive number of seconds")
    for label, p, idx in ((label_a, a, 0), (label_b, b, 1)):
        why = checker.why_not_free(p)
        if why is not None:
            raise PlanningError(f"{label} {why}, so no path can start or end there", stations=[idx])
    if checker.segment_free(a, b):
        return np.stack([a, b])
    stop = cancel_test(cancel)
    path = _rrt(a, b, checker, time_limit_s, seed, stop, simplify_time_s)
    for _ in range(max(0, int(attempts) - 1)):
        if path is None or stop():
            break
        other = _rrt(a, b, checker, time_limit_s, seed, stop, simplify_time_s)
        if other is not None and polyline_length(other) < polyline_length(path):
            path = other
    if path is None:
        if stop():
            raise Cancelled()
        raise PlanningError(f"no collision-free path joins {label_a} and {label_b} within {time_limit_s:g} s "
                            f"of RRT search (clearance {checker.clearance_m:g} m)", edges=[(0, 1)])
    return path


def _rrt(a, b, checker: ClearanceChecker, time_limit_s: float, seed: int, stop: Callable[[], bool],
         simplify_time_s: float | None, depth: int = 0):
    """RRTConnect from a to b, simplified and re-checked; None when not found."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    global _SEEDED
    ou.setLogLevel(ou.LOG_WARN)
    if not _SEEDED:  # OMPL takes its seed once per process, before its first sampler exists
        ou.RNG.setSeed(int(seed) + 1)
        _SEEDED = True
    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for i in range(3):
        bounds.setLow(i, float(checker.low[i]))
        bounds.setHigh(i, float(checker.high[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    clearance = checker.clearance_m
    scene = checker._scene

    known: dict = {}  # state -> its distance to the mesh, measured by valid(): motions reuse it

    def valid(state) -> bool:
        # clearance only: the state space is the box, and the inside test is not
        # needed because a tree grows from the free ends through checked motions,
        # which never cross the surface (module docstring)
        key = (state[0], state[1], state[2])
        q = np.array([key], np.float32)
        checker.distance_queries += 1
        d = float(scene.compute_distance(o3d.core.Tensor(q)).numpy()[0])
        if len(known) < 200_000:
            known[key] = d
        return d >= clearance

    motions: dict = {}  # (a, b) -> free: the simplifier tries a fifth of its motions more than once

    class SegmentValidator(ob.MotionValidator):
        """OMPL's motion check as the checker's segment test (Lipschitz halving), with
        the ends' distances from the validity checks when known."""

        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 (OMPL's name)
            a, b = (s1[0], s1[1], s1[2]), (s2[0], s2[1], s2[2])
            key = (a, b) if a <= b else (b, a)
            free = motions.get(key)
            if free is None:
                free = checker.segment_free(a, b, known.get(a), known.get(b))
                if len(motions) < 200_000:
                    motions[key] = free
            return free

    si.setStateValidityChecker(valid)
    validator = SegmentValidator(si)
    si.setMotionValidator(validator)
    si.setStateValidityCheckingResolution(min(1.0, checker.step_m / max(si.getMaximumExtent(), 1e-9)))
    si.setup()
    setup = og.SimpleSetup(si)
    start, goal = si.allocState(), si.allocState()
    for i in range(3):
        start[i], goal[i] = float(a[i]), float(b[i])
    setup.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si)
    setup.setPlanner(planner)
    ptc = ob.plannerOrTerminationCondition(ob.PlannerTerminationCondition(stop),
                                           ob.timedPlannerTerminationCondition(float(time_limit_s)))
    setup.solve(ptc)
    if not setup.haveExactSolutionPath() or stop():
        return None
    path = setup.getSolutionPath()
    simplifier = og.PathSimplifier(si)
    budget = max(2.0, time_limit_s) if simplify_time_s is None else float(simplify_time_s)
    simplifier.simplify(path, ob.plannerOrTerminationCondition(
        ob.PlannerTerminationCondition(stop), ob.timedPlannerTerminationCondition(budget)))
    w = np.array([[s[0], s[1], s[2]] for s in path.getStates()], np.float64)
    w[0], w[-1] = a, b
    # the simplifier's own checks went through our validator, but trust only a fresh check
    ok = checker.segments_free(w[:-1], w[1:])
    if ok.all():
        return w
    if depth >= 3:
        return None
    pieces = [w[:1]]
    for k in range(len(w) - 1):
        if ok[k]:
            pieces.append(w[k + 1:k + 2])
            continue
        sub = _rrt(w[k], w[k + 1], checker, time_limit_s, seed + 7919 * (k + 1), stop, simplify_time_s, depth + 1)
        if sub is None:
            return None
        pieces.append(sub[1:])
    return np.concatenate(pieces)
