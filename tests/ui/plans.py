"""A small stern and a plan over it for GUI tests of the view (picking, framing), made in
this process as `hullplanner plan --project-out` makes and stores it: a second or so,
where planning through the Planner panel's worker process takes ten or more."""

from __future__ import annotations

import numpy as np


def coarse_stern():
    """The Nantucket stern's true surface clustered on a 0.5 m grid (about 1,250 triangles):
    12 ms, where the quadric decimation of conftest.simplified_stern takes 1.5-2 s."""
    import open3d as o3d

    from hullplanner_app.core.base.geometry import TriangleMesh
    from hullplanner_app.core.survey.stern import build_stern

    stern = build_stern("nantucket")
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(stern.vertices),
                                     o3d.utility.Vector3iVector(stern.faces.astype(np.int32)))
    mesh = mesh.simplify_vertex_clustering(0.5)
    mesh.remove_degenerate_triangles()
    mesh.remove_unreferenced_vertices()
    return TriangleMesh(np.asarray(mesh.vertices), np.asarray(mesh.triangles))


def coverage_plan(mesh, views: int = 4) -> tuple:
    """(mission dict, figures, arrays, settings) of a coverage plan of ``views`` stations,
    as cli.cmd_plan stores them with --project-out."""
    from hullplanner_app.core.planning.planner import PlanSettings, plan_mission

    settings = PlanSettings(rule="coverage", n_views=views)
    plan = plan_mission(mesh, None, settings)
    chosen = plan.roadmap.seen[plan.selection.order]
    arrays = {"candidate_views": plan.roadmap.views, "seen_indptr": chosen.indptr.astype("int64"),
              "seen_indices": chosen.indices.astype("int32"), "inspectable": plan.roadmap.counts > 0}
    return plan.mission.to_dict(), plan.figures, arrays, settings.to_dict()


def store_plan(window, mesh, plan: tuple) -> None:
    """``mesh`` as the window's final mesh with ``plan`` stored over it, shown and framed."""
    from hullplanner_app.core.document import results

    project = window.project
    project.meshes["final mesh"] = mesh
    results.store_plan(project, *plan, None)
    window.quiet = True
    window.project_edited()
    window.refresh_view(reset_camera=True)
