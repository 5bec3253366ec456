"""The plan's layers in the 3-D view: candidate views, the tour with its RRT detours
and an arrow half-way along every leg in the direction it is flown, the stations as
numbered sonar sectors along their heading, a start marker on station 1 (the
launch), the stations selected in the waypoint table, and the faces chosen
stations see. Drawn by the Planner panel from the stored plan (core/document/results.py).

The station numbers are always-on-top labels on a dark box: readable wherever the
camera is, never hidden by (nor mistaken for something on) the hull behind them."""

from __future__ import annotations

import math

import numpy as np
import pyvista as pv

from hullplanner_app.ui.view.actors import plain_actor

LAYERS = ("plan: candidates", "plan: tour", "plan: detours", "plan: arrows", "plan: stations", "plan: start",
          "plan: sectors", "plan: labels", "plan: selected", "plan: selected labels", "plan: faces seen")
SELECTED, SELECTED_LABELS = "plan: selected", "plan: selected labels"
SELECTED_COLOUR = "#ff3df2"  # magenta: stands out on the grey hull, the cyan sectors and the yellow tour
START_COLOUR = "#3ddc84"


def draw_plan(viewport, mission, arrays: dict, mesh, candidates: bool = True, seen: bool = False,
              rows: set | None = None) -> None:
    """Replace the plan's layers in ``viewport`` by ``mission``'s (none when it is None).
    ``arrays``: the plan's (candidate_views, seen_indptr, seen_indices, and hand_seen:
    {view: faces} of the stations placed by hand); ``rows``: the
    waypoint-table rows whose seen faces to show (all stations when empty)."""
    key = _drawn_key(mission, arrays, mesh, candidates, seen, rows)
    drawn = viewport._plan_drawn
    if drawn is not None and _same_key(drawn, key) and (mission is None or viewport.has_layer("plan: stations")):
        return  # the same plan drawn the same way: nothing to upload (a refresh after a cleaning edit)
    viewport._plan_drawn = key
    had = any(viewport.has_layer(name) for name in LAYERS)
    for name in LAYERS:
        viewport.remove(name)
    if mission is None:
        if had:
            viewport.plotter.render()
        return
    plotter = viewport.plotter
    cand = arrays.get("candidate_views")
    if candidates and cand is not None and len(cand):
        viewport.add_actor("plan: candidates", plain_actor(plotter, pv.PolyData(np.asarray(cand)[:, :3]), "#a9bcd0",
                                                           opacity=0.5, point_size=5, spheres=True))
    path = [np.asarray(leg.waypoints_m) for leg in mission.legs]
    if path:
        points = np.vstack(path)
        cells, start = [], 0
        for leg in path:
            cells += [len(leg)] + list(range(start, start + len(leg)))
            start += len(leg)
        tour = pv.PolyData(points, lines=np.array(cells))
        viewport.add_actor("plan: tour", plain_actor(plotter, tour, "#ffd23f", line_width=3))
        arrows = leg_arrows(path, arrow_size_m(mission))
        if arrows.n_points:
            viewport.add_actor("plan: arrows", plain_actor(plotter, arrows, "#ffd23f", lighting=False))
        inner = np.vstack([leg[1:-1] for leg in path if len(leg) > 2] or [np.zeros((0, 3))])
        if len(inner):
            viewport.add_actor("plan: detours", plain_actor(plotter, pv.PolyData(inner), "#ff8c42", point_size=7,
                                                            spheres=True))
    xyz = np.array([s.position_m for s in mission.stations])
    heading = np.array([s.heading_rad for s in mission.stations])
    viewport.add_actor("plan: stations", plain_actor(plotter, pv.PolyData(xyz), "#ff5a5f", point_size=11,
                                                     spheres=True))
    sonar = mission.vehicle.sonar
    viewport.add_actor("plan: sectors", plain_actor(
        plotter, sector_glyphs(xyz, heading, math.radians(sonar.heading_sector_deg), sonar.range_min_m,
                               sonar.range_max_m), "#5ee0d6", opacity=0.75, lighting=False))
    viewport.add_actor("plan: start", plain_actor(plotter, pv.PolyData(xyz[:1]), START_COLOUR, point_size=22,
                                                  spheres=True))
    names = ["1 start"] + [str(i + 1) for i in range(1, len(xyz))]
    viewport.add_actor("plan: labels", plotter.add_point_labels(
        xyz, names, font_size=14, text_color="white", shape_color="#28323f", shape_opacity=0.8, point_size=1,
        always_visible=True, reset_camera=False, pickable=False, render=False))
    draw_selection(viewport, mission, rows or set(), render=False)
    if seen:
        _draw_seen(viewport, mission, arrays, mesh, rows or set())
    plotter.render()


def _drawn_key(mission, arrays: dict, mesh, candidates: bool, seen: bool, rows) -> tuple:
    """What a drawing of the plan depends on: the objects themselves (compared by identity,
    kept alive by the key) and the options."""
    hand = arrays.get("hand_seen") or {}
    return (mission, mesh, bool(candidates), bool(seen), tuple(sorted(rows or ())),
            tuple((k, v) for k, v in sorted(arrays.items()) if k != "hand_seen"),
            tuple(sorted((k, np.asarray(v).tobytes()) for k, v in hand.items())))


def _same_key(a: tuple, b: tuple) -> bool:
    if len(a[5]) != len(b[5]) or any(ka != kb or va is not vb for (ka, va), (kb, vb) in zip(a[5], b[5])):
        return False
    return a[0] is b[0] and a[1] is b[1] and a[2:5] == b[2:5] and a[6] == b[6]


def draw_selection(viewport, mission, rows: set, render: bool = True) -> None:
    """Mark the stations at visiting-order indices ``rows`` (the waypoint table's
    selection) in magenta, bigger than the others, in layer ``plan: selected``; only this
    layer is redrawn, so following the table's selection is cheap."""
    viewport.remove(SELECTED)
    viewport.remove(SELECTED_LABELS)
    rows = sorted(r for r in (rows or ()) if mission is not None and 0 <= r < len(mission.stations))
    if rows:
        xyz = np.array([mission.stations[r].position_m for r in rows])
        viewport.add_actor(SELECTED, plain_actor(viewport.plotter, pv.PolyData(xyz), SELECTED_COLOUR, point_size=22,
                                                 spheres=True))
        # the selected stations' numbers on magenta, over the others' (always on top, like them)
        viewport.add_actor(SELECTED_LABELS, viewport.plotter.add_point_labels(
            xyz, ["1 start" if r == 0 else str(r + 1) for r in rows], font_size=15, text_color="white",
            shape_color=SELECTED_COLOUR, shape_opacity=0.95, point_size=1, always_visible=True,
            reset_camera=False, pickable=False, bold=True, render=False))
    if render:
        viewport.plotter.render()


def arrow_size_m(mission) -> float:
    """Arrow length for the tour's legs: 4 % of the stations' spread, 0.15 to 0.6 m."""
    xyz = np.array([s.position_m for s in mission.stations])
    spread = float(np.linalg.norm(np.ptp(xyz, axis=0))) if len(xyz) > 1 else 0.0
    return float(np.clip(0.04 * spread, 0.15, 0.6))


def leg_arrows(legs: list[np.ndarray], size_m: float) -> pv.PolyData:
    """A cone half-way along each leg (by length, detours included) pointing the way
    the leg is flown."""
    centres, directions = [], []
    for leg in legs:
        leg = np.asarray(leg, np.float64)
        seg = np.diff(leg, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        total = float(lengths.sum())
        if total <= 1e-9:
            continue
        run = np.concatenate([[0.0], np.cumsum(lengths)])
        k = int(np.clip(np.searchsorted(run, total / 2, side="right") - 1, 0, len(seg) - 1))
        t = (total / 2 - run[k]) / lengths[k] if lengths[k] > 0 else 0.0
        centres.append(leg[k] + t * seg[k])
        directions.append(seg[k] / max(lengths[k], 1e-12))
    if not centres:
        return pv.PolyData()
    points = pv.PolyData(np.array(centres))
    points["direction"] = np.array(directions)
    cone = pv.Cone(center=(0.0, 0.0, 0.0), direction=(1.0, 0.0, 0.0), height=size_m, radius=size_m * 0.4,
                   resolution=12)
    return points.glyph(orient="direction", scale=False, geom=cone)


def _draw_seen(viewport, mission, arrays: dict, mesh, rows: set) -> None:
    indptr = arrays.get("seen_indptr")
    if mesh is None or indptr is None:
        return
    views = [s.view for k, s in enumerate(mission.stations) if not rows or k in rows]
    seen = np.zeros(mesh.n_triangles, bool)
    hand = arrays.get("hand_seen") or {}  # stations placed, moved or turned by hand
    for v in views:
        if 0 <= v < len(indptr) - 1:
            seen[np.asarray(arrays["seen_indices"])[indptr[v]:indptr[v + 1]]] = True
        elif v in hand:
            seen[np.asarray(hand[v], np.int64)] = True
    if not seen.any():
        return
    chosen = np.asarray(mesh.faces)[seen]  # the seen faces alone, on the mesh's vertices
    poly = pv.PolyData(mesh.vertices, np.hstack([np.full((len(chosen), 1), 3, np.int64), chosen]).ravel())
    actor = plain_actor(viewport.plotter, poly, "#7ddc1f", opacity=0.8)
    actor.GetMapper().SetResolveCoincidentTopologyToPolygonOffset()
    actor.GetMapper().SetRelativeCoincidentTopologyPolygonOffsetParameters(-2, -2)
    viewport.add_actor("plan: faces seen", actor)


def sector_glyphs(xyz: np.ndarray, heading_rad: np.ndarray, span_rad: float, min_range_m: float,
                  max_range_m: float, segments: int = 8) -> pv.PolyData:
    """One flat fan per station in the horizontal plane: the sonar's heading
    sector, from the station out to a third of the way into the range window
    (the full 4 m fans would hide the hull), pointing along the heading."""
    reach = min_range_m + (max_range_m - min_range_m) / 3.0
    angles = np.linspace(-span_rad / 2, span_rad / 2, segments + 1)
    points, faces = [], []
    for p, h in zip(np.asarray(xyz, np.float64), np.asarray(heading_rad, np.float64)):
        base = len(points)
        points.append(p)
        for a in angles:
            points.append(p + reach * np.array([math.cos(h + a), math.sin(h + a), 0.0]))
        for k in range(segments):
            faces += [3, base, base + 1 + k, base + 2 + k]
    if not points:
        return pv.PolyData()
    return pv.PolyData(np.array(points), faces=np.array(faces))
