"""Waypoint edits on the GUI thread: what one typed edit, move, insert or delete costs
with the clearance check, at the published hull scales.

The Planner panel applies a table edit in the GUI thread (core/planning/plan_edit.py):
it rebuilds the mission and checks the station and its new straight legs against the
hull with the plan's ClearanceChecker (built once per mesh and settings, then kept).
Missions are synthetic closed tours 2 m outside the Nantucket and Curtiss sterns'
boxes (benchmarks/bench_export.py's), 50 and 200 stations. Baseline in the same run:
the same edit without the check (the mission rebuild alone, which every edit paid
before). Also timed: building the checker (once per plan), the Tour map's hull
footprint (ui/widgets/tour_map.py, once per mesh), the plan's sonar model (once per
plan) and what one station placed by hand sees (every move, turn or insert).

    .venv/bin/python benchmarks/bench_plan_edit.py [--quick]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from bench_export import synthetic_tour
from timing import best_of

from hullplanner_app.core.mission.mission import Mission
from hullplanner_app.core.planning.paths import ClearanceChecker
from hullplanner_app.core.planning.plan_edit import (delete_station, hand_seen_faces, insert_after, move_in_order,
                                                     set_station, station_from_pick, visibility_engine)
from hullplanner_app.core.planning.planner import PlanSettings
from hullplanner_app.core.survey.stern import build_stern


def run(preset: str, n: int, repeats: int) -> dict:
    import scipy.ndimage  # noqa: F401  (imported long before in the app: not the map's cost)

    from hullplanner_app.ui.widgets.tour_map import footprint

    mesh = build_stern(preset)
    tour, headings = synthetic_tour(mesh, n, seed=n)
    mission = Mission.from_tour(tour, headings)
    k = n // 2
    target = mission.stations[k].position_m + np.array([0.3, 0.0, -0.2])
    row = {"preset": preset, "stations": n, "mesh_triangles": len(mesh.faces)}
    row["checker_build_s"] = best_of(lambda: ClearanceChecker(mesh, 0.5), 1)
    checker = ClearanceChecker(mesh, 0.5)
    checker.why_not_free(target)  # the solids' first inside test builds their scenes: not an edit's cost
    row["baseline_move_unchecked_s"] = best_of(lambda: set_station(mission, k, position_m=target), repeats)
    row["move_checked_s"] = best_of(lambda: set_station(mission, k, position_m=target, checker=checker), repeats)
    row["dwell_s"] = best_of(lambda: set_station(mission, k, dwell_s=9.0, checker=checker), repeats)
    row["reorder_checked_s"] = best_of(lambda: move_in_order(mission, k, k - 1, checker=checker), repeats)
    row["insert_checked_s"] = best_of(lambda: insert_after(mission, k, checker=checker), repeats)
    row["delete_checked_s"] = best_of(lambda: delete_station(mission, k, checker=checker), repeats)
    row["map_footprint_s"] = best_of(lambda: footprint(mesh.vertices[:, :2], mesh.faces), 1)
    settings = PlanSettings(n_views=n).to_dict()
    row["sonar_model_build_s"] = best_of(lambda: visibility_engine(mesh, settings), 1)
    engine = visibility_engine(mesh, settings)
    # a station picked 2 m off the starboard side, half-way along, looking at it
    normals, centroids = mesh.face_normals(), mesh.vertices[mesh.faces].mean(axis=1)
    side = np.flatnonzero(normals[:, 0] > 0.9)
    face = side[np.argsort(centroids[side, 1])[len(side) // 2]]
    position, heading = station_from_pick(centroids[face], normals[face], 0.5, 1.5)
    moved, _ = set_station(mission, k, position_m=position, heading_rad=heading, planned_views=n)
    row["hand_station_sight_s"] = best_of(lambda: hand_seen_faces(engine, moved, n), repeats)
    row["hand_station_faces_seen"] = int(len(hand_seen_faces(engine, moved, n)[moved.stations[k].view]))
    row["checked_vs_unchecked_move"] = row["move_checked_s"] / row["baseline_move_unchecked_s"]
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one size per hull, one repeat")
    args = parser.parse_args()
    sizes = (50,) if args.quick else (50, 200)
    repeats = 1 if args.quick else 5
    rows = [run(preset, n, repeats) for preset in ("nantucket", "curtiss") for n in sizes]
    cols = ("preset", "stations", "mesh_triangles", "checker_build_s", "baseline_move_unchecked_s", "move_checked_s",
            "dwell_s", "reorder_checked_s", "insert_checked_s", "delete_checked_s", "map_footprint_s",
            "sonar_model_build_s", "hand_station_sight_s", "hand_station_faces_seen", "checked_vs_unchecked_move")
    print(" | ".join(cols))
    for r in rows:
        print(" | ".join(f"{r[c]:.4f}" if isinstance(r[c], float) else str(r[c]) for c in cols))
    out = Path(__file__).parent / "results" / "plan_edit.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "quick": args.quick}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
