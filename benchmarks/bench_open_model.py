"""Open hull models: what capping their holes costs and what it buys (core/planning/solids.py).

The Nantucket stern (core/survey/stern.py) closed, and open as a CAD model comes (deck
and forward cut deleted). For each: the time to build the solids (pieces,
mirror, caps), the inside test on 20,000 points, and the roadmap (redundancy 1)
with the solids; baseline in the same run: the closed stern, and the feasibility
test without the solids (the ray test alone, as before), whose stations inside
the hull are counted against the closed stern's own inside test.

    .venv/bin/python benchmarks/bench_open_model.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hullplanner_app.core.planning.planner import PlanSettings  # noqa: E402
from hullplanner_app.core.planning.roadmap import build_roadmap, feasible, workspace_box  # noqa: E402
from hullplanner_app.core.planning.solids import Solids  # noqa: E402
from hullplanner_app.core.planning.views import VisibilityEngine  # noqa: E402
from tests.core.planning_fixtures import open_stern  # noqa: E402


def timed(func):
    t = time.perf_counter()
    value = func()
    return value, time.perf_counter() - t


def row(name, mesh, truth, samples, settings) -> dict:
    solids, t_solids = timed(lambda: Solids(mesh.vertices, mesh.faces))
    _, t_inside = timed(lambda: solids.inside(samples))
    model, road_settings = settings.view_model(), settings.roadmap_settings()
    lo, hi = workspace_box(mesh, model, road_settings)
    scene = VisibilityEngine(mesh, model).scene
    with_solids = feasible(samples, scene, lo, hi, settings.clearance_m, solids)
    rays_only = feasible(samples, scene, lo, hi, settings.clearance_m)
    inside = truth.inside(samples)
    road, t_road = timed(lambda: build_roadmap(mesh, model, road_settings))
    return {"mesh": name, "triangles": int(mesh.n_triangles), **solids.info, "solids_s": round(t_solids, 3),
            "inside_20k_s": round(t_inside, 3), "feasible_inside_hull_rays_only": int((rays_only & inside).sum()),
            "feasible_inside_hull_with_solids": int((with_solids & inside).sum()),
            "feasible_outside": int((with_solids & ~inside).sum()), "roadmap_views": int(road.n_views),
            "roadmap_views_inside_hull": int(truth.inside(road.views[:, :3]).sum()), "roadmap_s": round(t_road, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a coarse stern (resolution 0.35), for a smoke run")
    args = parser.parse_args()
    opened, closed = open_stern(0.35 if args.quick else 1.0)
    truth = Solids(closed.vertices, closed.faces)
    rng = np.random.default_rng(0)
    lo, hi = closed.bounds()
    samples = rng.uniform(lo - 1.0, np.minimum(hi + 1.0, [np.inf, np.inf, -0.5]), size=(20_000, 3))
    settings = PlanSettings(rule="coverage", n_views=10, redundancy=1)
    rows = [row("closed stern (baseline)", closed, truth, samples, settings),
            row("open stern (no deck, no forward cut)", opened, truth, samples, settings)]
    cols = list(rows[0])
    print(" | ".join(cols))
    for r in rows:
        print(" | ".join(str(r[c]) for c in cols))
    out = Path(__file__).parent / "results" / "open_model.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "quick": args.quick}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
