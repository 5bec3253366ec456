"""The plan command end to end: roadmap, selection, tour and the mission file, and an
independent check that every leg of the exported tour keeps the clearance."""

from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest

from hullplanner_app.cli import main
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.io.fileio import write_mesh
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.mission.export import read_csv
from hullplanner_app.core.mission.mission import Mission
from hullplanner_app.core.planning.planner import PlanSettings, plan_mission
from hullplanner_app.core.planning.view_selection import DEFAULT_ALPHA


@pytest.fixture(scope="module")
def small_stern(tmp_path_factory):
    """The Nantucket stern's true surface, simplified to a few thousand triangles."""
    from hullplanner_app.core.survey.stern import build_stern

    stern = build_stern("nantucket")
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(stern.vertices),
                                  o3d.utility.Vector3iVector(stern.faces.astype(np.int32)))
    m = m.simplify_quadric_decimation(3000)
    mesh = TriangleMesh(np.asarray(m.vertices), np.asarray(m.triangles))
    path = tmp_path_factory.mktemp("plan") / "stern.ply"
    write_mesh(path, mesh)
    return mesh, path


def _dense_clearance(mesh: TriangleMesh, polyline: np.ndarray, step_m: float = 0.01) -> float:
    """Least distance from the mesh along a polyline sampled every centimetre (own scene)."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    samples = []
    for a, b in zip(polyline[:-1], polyline[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step_m)) + 1)
        samples.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    pts = np.vstack(samples).astype(np.float32)
    return float(scene.compute_distance(o3d.core.Tensor(pts)).numpy().min())


def test_plan_command_writes_a_mission_whose_legs_keep_the_clearance(small_stern, tmp_path, capsys):
    mesh, path = small_stern
    out = tmp_path / "mission.json"
    assert main(["plan", str(path), "--method", "coverage", "--views", "10", "--clearance", "0.8",
                 "-o", str(out), "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["views"] == 10 and figures["coverage_pct"] > 30
    mission = Mission.read(out)
    assert len(mission.stations) == 10
    assert abs(mission.path_length_m - figures["path_length_m"]) < 0.01
    # mission time = 5 s per scan + path length at 0.25 m/s
    assert abs(figures["mission_time_s"] - (10 * 5.0 + figures["path_length_m"] / 0.25)) < 0.1
    for leg in mission.legs:
        # the planner guarantees clearance - step/2 between samples; check every centimetre independently
        assert _dense_clearance(mesh, np.asarray(leg.waypoints_m)) >= 0.8 - 0.8 / 4 / 2 - 1e-3
    for station in mission.stations:
        assert station.position_m[2] <= -0.5 + 1e-6  # below the surface margin


def test_uncertainty_rule_needs_a_variance_and_says_so(small_stern, tmp_path, capsys):
    _, path = small_stern
    assert main(["plan", str(path), "--method", "uncertainty", "--views", "5", "-o", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{path}: has no variance, and the uncertainty rule plans by the variance" in err and len(err.splitlines()) == 1


def test_higher_variance_draws_the_uncertainty_rule(small_stern):
    mesh, _ = small_stern
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    variance = np.where(centroids[:, 0] > 0, 1.0, 0.01)  # starboard is uncertain
    plan = plan_mission(mesh, variance, PlanSettings(rule="uncertainty", n_views=6, clearance_m=0.8))
    xs = np.array([s.position_m[0] for s in plan.mission.stations])
    assert np.mean(xs > 0) > 0.6


def test_a_plan_needs_a_stop():
    with pytest.raises(InputError, match="Say when to stop"):
        PlanSettings(rule="coverage")


def test_evaluate_command_prints_each_rule_and_writes_the_curves(small_stern, tmp_path, capsys):
    from hullplanner_app.core.io.fileio import write_cloud
    from hullplanner_app.core.base.geometry import PointCloud
    from hullplanner_app.core.base.mesh_quality import sample_surface

    mesh, path = small_stern
    top = mesh.vertices[mesh.faces].mean(axis=1)[:, 0] < 0  # the survey saw the port side only
    points, _ = sample_surface(mesh, 3000, seed=2, face_mask=top)
    cloud_path = tmp_path / "cloud.ply"
    write_cloud(cloud_path, PointCloud(points))
    out = tmp_path / "evaluation"
    assert main(["evaluate", str(path), str(cloud_path), "--methods", "coverage,random", "--seeds", "1",
                 "--budget", "300", "--checkpoints", "3", "--workers", "1", "--alpha", "fit", "--out", str(out),
                 "--project-out", str(tmp_path / "compared.hullproj"), "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(figures["rules"]) == {"coverage", "random"}
    assert figures["alpha_fit"] is None and figures["alpha"] == DEFAULT_ALPHA  # alpha defines neither rule: nothing fitted
    for rule in figures["rules"].values():
        assert "t99_coverage_s" in rule and rule["reduction_pct_at"]
        assert max(rule["reduction_pct_at"].values()) > 0  # new views of the unseen side reduce the variance
    for name in ("curves.csv", "reduction.png", "coverage.png", "summary.json"):
        assert (out / name).stat().st_size > 0
    # the project keeps the comparison, each curve's rows as curves.csv has them, around the mesh it was made on
    from hullplanner_app.core.document import results
    from hullplanner_app.core.document.project import Project

    project = Project.load(figures["project_out"])
    rows = results.evaluation_rows(project)
    assert {r["rule"] for r in rows} == {"coverage", "random"}
    assert len(rows) == len((out / "curves.csv").read_text().splitlines()) - 1
    assert results.model_origin(project)["origin"] == "imported" and project.cloud is not None
    # a mission planned into that project carries the comparison into its HTML report, as the Planner's export does
    planned = tmp_path / "planned.hullproj"
    assert main(["plan", figures["project_out"], "--method", "coverage", "--views", "3", "-o", str(tmp_path / "m.json"),
                 "--project-out", str(planned), "--json"]) == 0
    capsys.readouterr()
    assert main(["export", str(planned), "--format", "html", "-o", str(tmp_path / "report.html"), "--json"]) == 0
    report = (tmp_path / "report.html").read_text()
    assert "<h2>Evaluation</h2>" in report and "the rules compared" in report
    assert main(["export", str(tmp_path / "m.json"), "--format", "html", "-o", str(tmp_path / "plain.html")]) == 0
    assert "<h2>Evaluation</h2>" not in (tmp_path / "plain.html").read_text()  # a mission file has no comparison


def test_a_project_goes_through_uncertainty_and_plan_and_keeps_each_result(small_stern, tmp_path, capsys):
    from hullplanner_app.core.document import workflow
    from hullplanner_app.core.document import results
    from hullplanner_app.core.base.geometry import PointCloud
    from hullplanner_app.core.base.mesh_quality import sample_surface
    from hullplanner_app.core.document.project import Project

    mesh, _ = small_stern
    project = Project("job")
    points, _ = sample_surface(mesh, 2000, seed=3)
    project.set_cloud(PointCloud(points))
    project.save(tmp_path / "bare.hullproj")
    assert main(["plan", str(tmp_path / "bare.hullproj"), "--views", "3", "-o", str(tmp_path / "m.json")]) == 2
    assert "has no final mesh yet" in capsys.readouterr().err
    results.store_meshing(project, mesh, {}, {}, {}, results.inputs_for(project, results.MESHING))
    project.save(tmp_path / "meshed.hullproj")

    assert main(["uncertainty", str(tmp_path / "meshed.hullproj"), "-o", str(tmp_path / "unc.hullproj"),
                 "--k", "30", "--sigma-n", "0.2"]) == 0
    assert main(["plan", str(tmp_path / "unc.hullproj"), "--method", "uncertainty", "--views", "4",
                 "--clearance", "0.8", "-o", str(tmp_path / "m.json"), "--project-out",
                 str(tmp_path / "planned.hullproj")]) == 0
    # the uncertainty rule's floor is the noise variance the project's GP was computed with
    assert Mission.read(tmp_path / "m.json").provenance["settings"]["variance_floor"] == pytest.approx(0.04)
    assert main(["plan", str(tmp_path / "unc.hullproj"), "--views", "3", "--variance-floor", "-1",
                 "-o", str(tmp_path / "neg.json")]) == 2
    assert "--variance-floor must be zero or a positive variance" in capsys.readouterr().err
    planned = Project.load(tmp_path / "planned.hullproj")
    assert planned.results["plan"]["meta"]["mission"]["totals"]["stations"] == 4
    assert [s.status for s in workflow.step_states(planned)][3:6] == ["done", "done", "done"]
    assert Mission.read(tmp_path / "m.json").to_dict()["items"] == planned.results["plan"]["meta"]["mission"]["items"]
    # the planned project exports as it is: the mission the plan stored (QGC needs a georeference: not here)
    for fmt in ("csv", "hauv"):
        out = tmp_path / f"from_project.{fmt}"
        assert main(["export", str(tmp_path / "planned.hullproj"), "--format", fmt, "-o", str(out)]) == 0
    assert Mission.read(tmp_path / "from_project.hauv").to_dict()["items"] == Mission.read(tmp_path / "m.json").to_dict()["items"]
    assert sum(r["kind"] == "station" for r in read_csv(tmp_path / "from_project.csv")) == 4
    # the project's report shows the hull's variance with its colour bar; a mission file's has none to show
    assert main(["export", str(tmp_path / "planned.hullproj"), "--format", "html", "-o", str(tmp_path / "r.html")]) == 0
    assert "<h2>Uncertainty</h2>" in (tmp_path / "r.html").read_text()
    assert main(["export", str(tmp_path / "m.json"), "--format", "html", "-o", str(tmp_path / "plain.html")]) == 0
    assert "<h2>Uncertainty</h2>" not in (tmp_path / "plain.html").read_text()
    # the waypoint table's edits from the command line: each one undoable edit of the plan, checked
    edited = tmp_path / "edited.hullproj"
    capsys.readouterr()
    assert main(["edit-plan", str(tmp_path / "planned.hullproj"), "--station", "2", "--dwell", "9",
                 "-o", str(edited), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stations"] == 4
    assert Mission.from_dict(Project.load(edited).results["plan"]["meta"]["mission"]).stations[1].dwell_s == 9
    assert Project.load(edited).history.edits[-1].label == "Station 2 edited"
    assert main(["edit-plan", str(edited), "--station", "1", "--move-to", "3", "-o", str(edited)]) == 0
    assert main(["edit-plan", str(edited), "--station", "4", "--delete", "-o", str(edited)]) == 0
    again = Project.load(edited)
    assert [e.label for e in again.history.edits[-3:]] == ["Station 2 edited", "Station 1 moved to place 3",
                                                             "Deleted station 4"]
    assert len(again.results["plan"]["meta"]["mission"]["items"]) < len(planned.results["plan"]["meta"]["mission"]["items"])
    capsys.readouterr()
    inside = mesh.vertices.mean(axis=0)  # the middle of the stern: inside the hull
    assert main(["edit-plan", str(edited), "--station", "1", "--x", repr(float(inside[0])), "--y",
                 repr(float(inside[1])), "-o", str(tmp_path / "no.hullproj")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Station 1 cannot go to" in err and not (tmp_path / "no.hullproj").exists()
    assert main(["edit-plan", str(edited), "--station", "9", "--delete", "-o", str(tmp_path / "no.hullproj")]) == 2
    assert main(["plan", str(tmp_path / "m.json"), "--views", "3", "-o", str(tmp_path / "x.json"),
                 "--project-out", str(tmp_path / "y.hullproj")]) == 2


def test_plan_fits_alpha_against_the_gp_and_selects_with_it():
    from hullplanner_app.core.uncertainty import gpis
    from hullplanner_app.core.base.mesh_quality import sample_surface
    from tests.core.planning_fixtures import sphere

    mesh = sphere(1.0, (0, 0, -5), 8)
    port = mesh.vertices[mesh.faces].mean(axis=1)[:, 0] < 0  # the survey saw the port half only
    points, face = sample_surface(mesh, 400, seed=1, face_mask=port)
    normals = mesh.face_normals()[face]
    variance = gpis.UncertaintyModel(mesh, points, normals).predict().variance
    settings = PlanSettings(rule="uncertainty", n_views=4, clearance_m=0.8, fit_alpha=True,
                            sighting_points_per_m2=5.0)
    plan = plan_mission(mesh, variance, settings, gp_points=(points, normals))
    fitted = plan.figures["alpha_fit"]["alpha"]
    assert fitted != settings.alpha and plan.figures["alpha_fit"]["samples"] > 0
    assert plan.figures["alpha"] == fitted and plan.selection.alpha == fitted  # the selection used it
    with pytest.raises(InputError, match="itting alpha needs the GP's measured points"):
        plan_mission(mesh, variance, settings)
    # the cost-aware rule takes the GP's sighting model from the same points and goes to the unseen side
    aware = plan_mission(mesh, variance, PlanSettings(rule="cost-aware", n_views=3, clearance_m=0.8),
                         gp_points=(points, normals))
    assert np.mean([s.position_m[0] > 0 for s in aware.mission.stations]) > 0.5


def test_plan_and_evaluate_refuse_a_bad_alpha_in_one_sentence(small_stern, tmp_path, capsys):
    _, path = small_stern
    out = str(tmp_path / "m.json")
    assert main(["plan", str(path), "--method", "coverage", "--views", "3", "--alpha", "fit", "-o", out]) == 2
    err = capsys.readouterr().err.strip()
    assert "--alpha fit needs --cloud" in err and len(err.splitlines()) == 1
    assert main(["plan", str(path), "--method", "coverage", "--views", "3", "--alpha", "-2", "-o", out]) == 2
    err = capsys.readouterr().err.strip()
    assert "positive number or 'fit'" in err and len(err.splitlines()) == 1
