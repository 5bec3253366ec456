"""Issue 14: the final mesh says what it invented (face origins), stays on the data
except where it is labelled invented, the planner leaves invented faces out, and
the simplification reaches its triangle budget or says why."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.mesh_quality import mesh_quality, mesh_topology
from hullplanner_app.core.base.mesh_quality import ORIGIN_CAP, ORIGIN_DATA, ORIGIN_GAP, ORIGIN_NAMES, invented_area
from hullplanner_app.core.meshing.meshing import (ComponentSettings, MeshSettings, face_origin, kdtree, reconstruct,
                                          simplify_to_budget)
from hullplanner_app.core.planning.roadmap import RoadmapSettings, build_roadmap
from tests.core.planning_fixtures import sphere
from tests.core.test_meshing import _ball_truth, _box_points

FAST = MeshSettings(default=ComponentSettings(subsample=0.5, depth=7), per_component={}, final_depth=7,
                    final_cell_m=None)


@pytest.fixture(scope="module")
def open_box():
    """A box 1.2 x 1.0 x 0.6 m surveyed on every face but its top (a hull without
    its deck) and a 40 cm square on its starboard side, with a keel fin under it,
    meshed as the app meshes it."""
    hull, hull_s = _box_points(6000, (-0.6, -0.5, -0.6), (0.6, 0.5, 0.0), noise=0.003)
    hole = (hull[:, 0] > 0.59) & (np.abs(hull[:, 1]) < 0.2) & (np.abs(hull[:, 2] + 0.3) < 0.2)
    hull, hull_s = hull[~hole], hull_s[~hole]
    keel, keel_s = _box_points(1000, (-0.03, -0.5, -0.7), (0.03, 0.3, -0.6), noise=0.002)
    points, sensor = np.vstack([hull, keel]), np.vstack([hull_s, keel_s])
    labels = np.r_[np.zeros(len(hull), int), np.ones(len(keel), int)]
    timings: dict = {}
    final, _ = reconstruct(points, sensor, labels, {0: "hull", 1: "keel"}, FAST, timings=timings)
    return points, final, timings


def test_every_face_records_where_it_comes_from(open_box):
    points, final, _ = open_box
    origin = final.face_attributes["origin"]
    assert origin.dtype == np.int8 and len(origin) == final.n_triangles
    assert set(np.unique(origin)) <= set(ORIGIN_NAMES)
    c = final.vertices[final.faces].mean(axis=1)
    areas = final.face_areas()
    # the unsurveyed top is closed by a cap, labelled as one
    top = (c[:, 2] > -0.01) & (np.abs(c[:, 0]) < 0.5) & (np.abs(c[:, 1]) < 0.4)
    assert areas[top & (origin == ORIGIN_CAP)].sum() > 0.9 * areas[top].sum() > 0.7
    # the surveyed side is reconstructed; the middle of the unsurveyed square on the other spans a gap
    side = (np.abs(c[:, 2] + 0.3) < 0.2) & (np.abs(c[:, 0] + 0.6) < 0.02)
    assert np.mean(origin[side] == ORIGIN_DATA) > 0.97
    gap = (np.abs(c[:, 0] - 0.6) < 0.03) & (np.abs(c[:, 1]) < 0.1) & (np.abs(c[:, 2] + 0.3) < 0.1)
    assert gap.any() and np.all(origin[gap] != ORIGIN_DATA)
    invented = invented_area(final)
    assert abs(invented["cap"] - 1.2) < 0.25
    assert invented["total"] == pytest.approx(sum(v for k, v in invented.items() if k != "total"), abs=0.002)


def test_surface_spanning_a_gap_in_the_points_is_labelled_a_gap():
    from tests.core.planning_fixtures import plate

    sheet = plate((0, 0, 0), 2, 1.0, 40)  # 2 x 2 m, a Poisson surface from samples all over it
    samples = sheet.vertices[sheet.faces].mean(axis=1)
    measured = samples[samples[:, 0] < 0]  # but points only on one half
    origin = face_origin(sheet, samples, np.zeros(len(samples), np.int8), far_m=0.05, points=measured, reach_m=0.10)
    c = sheet.vertices[sheet.faces].mean(axis=1)
    assert np.all(origin[c[:, 0] < 0.05] == ORIGIN_DATA) and np.all(origin[c[:, 0] > 0.15] == ORIGIN_GAP)


def test_no_surface_far_from_the_data_unless_labelled_invented(open_box):
    points, final, _ = open_box
    c = final.vertices[final.faces].mean(axis=1)
    d, _ = kdtree(points).query(c)
    data = final.face_attributes["origin"] == ORIGIN_DATA
    assert np.quantile(d[data], 0.9) < 0.025  # the reconstructed faces lie on the points (6,000 of them: 2 cm apart)
    far = d > MeshSettings().data_reach_m
    assert far.any() and not (far & data).any()  # what is far (the top, the unsurveyed square) is labelled
    topo = mesh_topology(final.vertices, final.faces, self_intersection=False)
    assert topo["watertight"] and topo["pieces"] == 1  # still closed for the planner and the GP


def test_quality_scores_reconstructed_faces_both_ways_and_reports_invented_area():
    truth = _ball_truth()
    upper = truth.vertices[truth.faces].mean(axis=1)[:, 2] > 0
    measured = truth.vertices[truth.vertices[:, 2] > 0.05]
    # the lower half pushed 20 cm out and labelled a cap: invented, not scored
    mesh = TriangleMesh(truth.vertices * np.where(truth.vertices[:, 2:] < -0.05, 1.2, 1.0), truth.faces,
                        face_attributes={"origin": np.where(upper, ORIGIN_DATA, ORIGIN_CAP).astype(np.int8)})
    q = mesh_quality(mesh, truth, measured, self_intersection=False)
    assert q["invented_area_m2"]["cap"] > 2.0 and q["invented_area_m2"]["total"] == q["invented_area_m2"]["cap"]
    assert q["mesh_to_truth_p95_m"] < 0.01 and q["error_scored_on"].startswith("reconstructed")
    assert q["mean_error_m"] == max(q["truth_to_mesh_mean_m"], q["mesh_to_truth_mean_m"])
    assert q["p95_error_m"] == max(q["truth_to_mesh_p95_m"], q["mesh_to_truth_p95_m"])
    # the same faces called reconstructed: the bulge is scored
    plain = TriangleMesh(mesh.vertices, mesh.faces, face_attributes={"origin": np.zeros(mesh.n_triangles, np.int8)})
    assert mesh_quality(plain, truth, measured, self_intersection=False)["mesh_to_truth_p95_m"] > 0.05


def test_the_planner_leaves_invented_faces_out():
    mesh = sphere(1.0, (0, 0, -5), 10)
    c = mesh.vertices[mesh.faces].mean(axis=1)
    cap = c[:, 2] > -5.3  # the upper part: a cap over an opening
    mesh.face_attributes["origin"] = np.where(cap, ORIGIN_CAP, ORIGIN_DATA).astype(np.int8)
    roadmap = build_roadmap(mesh, settings=RoadmapSettings(redundancy=2, seed=4))
    assert roadmap.counts[cap].max() == 0  # no view inspects it: not in coverage, not a target
    assert roadmap.counts[~cap].min() >= 2
    summary = roadmap.summary()
    assert summary["unseeable"]["faces"] == 0 and summary["invented_faces_left_out"] == int(cap.sum())
    plain = build_roadmap(TriangleMesh(mesh.vertices, mesh.faces), settings=RoadmapSettings(redundancy=2, seed=4))
    assert plain.counts[cap].min() >= 2  # without the labels the same faces are inspected


def test_simplification_reaches_its_budget_or_says_why():
    fine = _ball_truth()
    simple, info = simplify_to_budget(fine, 2000)
    assert info["reached"] and simple.n_triangles <= 1.1 * 2000 and "reason" not in info
    assert mesh_topology(simple.vertices, simple.faces)["watertight"]
    # two parts: decimated and repaired, one would be dropped; kept whole, and the reason given
    apart = TriangleMesh.concatenate([fine, TriangleMesh(fine.vertices * 0.5 + [3.0, 0, 0], fine.faces)])
    kept, info = simplify_to_budget(apart, 1000)
    assert not info["reached"] and kept is apart and info["triangles"] == apart.n_triangles
    assert f"{apart.n_triangles:,}" in info["reason"] and "1,000" in info["reason"] and "split off" in info["reason"]


def test_a_big_reduction_is_made_in_checked_steps():
    from hullplanner_app.core.meshing.meshing import STEP_RATIO

    fine = _ball_truth()
    target = fine.n_triangles // 12
    simple, info = simplify_to_budget(fine, target)
    assert info["reached"] and len(info["steps"]) >= 2 and info["attempts"] == len(info["steps"])
    start = fine.n_triangles
    for goal, got, kept in info["steps"]:  # no step reduces more than STEP_RATIO times
        assert kept and goal >= start / STEP_RATIO - 1 and got <= start
        start = got
    assert info["triangles"] == simple.n_triangles <= 1.1 * target
    topo = mesh_topology(simple.vertices, simple.faces)
    assert topo["watertight"] and topo["pieces"] == 1
    # without retries: one step straight to the budget
    _, once = simplify_to_budget(fine, target, retry=False)
    assert once["attempts"] == 1 and once["steps"][0][0] == target


def test_the_repair_reports_the_topology_it_checked():
    from hullplanner_app.core.meshing.meshing import _repair

    fine = _ball_truth()
    holed = TriangleMesh(fine.vertices, fine.faces[5:])  # five faces missing: a hole
    fixed, topo = _repair(holed)
    again = mesh_topology(fixed.vertices, fixed.faces)
    assert topo is not None and topo["watertight"] and again["watertight"]
    assert {k: topo[k] for k in again} == again and fixed.face_attributes["filled"].sum() >= 1


def test_box_closing_setting_round_trips_and_is_checked():
    settings = replace(MeshSettings(), closing="box")
    assert MeshSettings.from_dict(settings.to_dict()).closing == "box"
    with pytest.raises(InputError, match="(?i)closing must be one of"):
        MeshSettings(closing="lid")


def test_origins_are_saved_with_the_project_and_the_ply(open_box, tmp_path):
    from hullplanner_app.core.io.fileio import read_mesh, write_mesh
    from hullplanner_app.core.document.project import Project
    from hullplanner_app.core.document.results import FINAL_MESH

    _, final, _ = open_box
    project = Project()
    project.meshes[FINAL_MESH] = final
    project.save(tmp_path / "p.hullproj")
    loaded = Project.load(tmp_path / "p.hullproj").meshes[FINAL_MESH]
    np.testing.assert_array_equal(loaded.face_attributes["origin"], final.face_attributes["origin"])
    write_mesh(tmp_path / "final.ply", final)
    np.testing.assert_array_equal(read_mesh(tmp_path / "final.ply").face_attributes["origin"],
                                  final.face_attributes["origin"])


def test_a_detached_part_is_welded_before_the_final_poisson():
    """A part 12 cm from the hull (its junction unseen) is joined to it from the
    samples, so the final Poisson runs once and gives one piece with a weld."""
    from hullplanner_app.core.base.mesh_quality import ORIGIN_WELD
    from hullplanner_app.core.meshing.meshing import merge_and_close

    hull = sphere(0.5, (0.0, 0.0, -2.0), 30)
    part = sphere(0.15, (0.77, 0.0, -2.0), 20)
    settings = replace(FAST, final_depth=8)
    timings: dict = {}
    final = merge_and_close({"hull": hull, "part": part}, settings, timings=timings)
    topo = mesh_topology(final.vertices, final.faces)
    assert topo["watertight"] and topo["pieces"] == 1
    assert timings["welds"] == 1 and timings["final_poisson_runs"] == 1
    assert (final.face_attributes["origin"] == ORIGIN_WELD).any()
    assert final.vertices[:, 0].max() > 0.85  # the part is kept, not dropped as a second piece


def test_a_big_part_far_from_the_hull_is_welded_not_dropped():
    """A part of 0.8 m2 whose nearest point is 0.45 m from the hull (beyond the 0.3 m of
    an ordinary weld; the Nantucket preset's shaft and propeller came out so) is
    welded with a thicker capsule and kept; a speck as far away is still dropped."""
    from hullplanner_app.core.base.mesh_quality import ORIGIN_WELD
    from hullplanner_app.core.meshing.meshing import FAR_JOIN_AREA_M2, merge_and_close

    hull = sphere(0.5, (0.0, 0.0, -2.0), 30)
    part = sphere(0.25, (1.2, 0.0, -2.0), 20)  # gap 1.2 - 0.5 - 0.25 = 0.45 m
    speck = sphere(0.08, (0.0, 1.05, -2.0), 10)  # 0.08 m2, gap 0.47 m
    assert part.face_areas().sum() >= FAR_JOIN_AREA_M2 > speck.face_areas().sum()
    settings = replace(FAST, final_depth=8)
    timings: dict = {}
    final = merge_and_close({"hull": hull, "part": part, "speck": speck}, settings, timings=timings)
    topo = mesh_topology(final.vertices, final.faces)
    assert topo["watertight"] and topo["pieces"] == 1
    assert timings["welds"] == 1
    assert final.vertices[:, 0].max() > 1.4  # the part is kept
    assert final.vertices[:, 1].max() < 0.6  # the speck is not
    weld = final.face_attributes["origin"] == ORIGIN_WELD
    c = final.vertices[final.faces[weld]].mean(axis=1)
    assert weld.any() and (c[:, 0] > 0.4).all() and (c[:, 0] < 1.05).all()  # the weld spans the gap
    assert 0.03 < timings["dropped_area_m2"] < 0.12  # only the speck
