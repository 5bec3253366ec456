"""The Planner panel as an operator uses it: plan on the final mesh in a worker
process, see the stations, delete and add waypoints (undo, redo), re-solve the
tour and export the mission for the vehicle."""

from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest
from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.cleaning.cleaning import project_to_pixels
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.ui.view.selection import view_projection
from tests.ui.conftest import open_and_wait

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def small_stern():
    """The Nantucket stern built coarse, about 3700 triangles (a tenth of a second;
    simplifying the full surface to that size took five)."""
    from hullplanner_app.core.survey.stern import PRESETS, build_stern

    return build_stern(PRESETS["nantucket"].scaled(resolution=0.2))


def _distance(mesh: TriangleMesh, points) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32).reshape(-1, 3))).numpy()


def _pick(window, x, y):
    """The final mesh's face and point under widget pixel (x, y), by VTK's cell picker."""
    import vtk

    plotter = window.viewport.plotter
    picker = vtk.vtkCellPicker()
    picker.SetTolerance(0.0005)
    picker.PickFromListOn()
    picker.AddPickList(window.viewport.actors["final mesh"])
    ratio = plotter.devicePixelRatioF()
    if not picker.Pick(x * ratio, (plotter.height() - y) * ratio, 0, plotter.renderer):
        return None, None
    return picker.GetCellId(), np.array(picker.GetPickPosition())


def _good_pick_pixel(window, mesh):
    """A pixel over the hull, nearest the middle of the view, whose station
    (2 m out: clearance 1 m + 1 m) lies in free water below the surface margin."""
    m, w, h = view_projection(window.viewport)
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    normals = mesh.face_normals()
    px, visible = project_to_pixels(centroids, m, w, h)
    for face in np.flatnonzero(visible)[np.argsort(np.linalg.norm(px[visible] - [w / 2, h / 2], axis=1))][:300]:
        pixel = (int(px[face][0]), int(px[face][1]))  # the whole pixel a click lands on
        hit, point = _pick(window, *pixel)
        if hit is None or hit < 0:
            continue
        station = point + 2.0 * normals[hit]
        if station[2] < -0.8 and _distance(mesh, station)[0] > 1.3:
            return pixel, hit, point
    raise AssertionError("no face of the view leaves room for a station")


def test_plan_edit_undo_resolve_and_export(qtbot, window, small_stern, tmp_path):
    from hullplanner_app.core.mission.export import read_qgc_plan
    from hullplanner_app.core.mission.mission import Mission
    from hullplanner_app.core.document.project import Project

    window.quiet = True
    project = window.project
    project.meshes["final mesh"] = small_stern
    window.project_edited()
    window.refresh_view(reset_camera=True)
    window.docks["planner"].raise_()
    panel = window.planner_panel
    # no uncertainty yet: the uncertainty rules are offered but disabled, and the panel says why
    model = panel.rule.model()
    assert not model.item(panel.rule.findData("uncertainty")).isEnabled()
    assert model.item(panel.rule.findData("coverage")).isEnabled()
    assert "only the coverage and random rules" in panel.variance_note.text()
    assert panel.rule.currentData() == "coverage"

    panel.set_rule("coverage")
    panel.set_stop("views", 8)
    window.docks["meshing"].raise_()
    qtbot.keyClick(window, QtCore.Qt.Key_P, QtCore.Qt.ControlModifier)  # works from any panel
    assert panel.running and not panel.plan_button.isEnabled()
    assert not window.docks["planner"].visibleRegion().isEmpty()
    qtbot.waitUntil(lambda: not panel.running and window.settled, timeout=180000)  # the view follows next turn
    assert window.last_error is None, window.last_error
    result = project.results["plan"]
    assert result["arrays"]["candidate_views"].shape[1] == 4 and len(result["arrays"]["candidate_views"]) > 8
    assert panel.table.rowCount() == 8
    assert [panel.table.item(r, 0).text() for r in range(8)] == [str(i) for i in range(1, 9)]
    arrivals = [float(panel.table.item(r, 7).text()) for r in range(8)]
    assert arrivals == sorted(arrivals) and arrivals[0] == 0.0
    for layer in ("plan: candidates", "plan: tour", "plan: stations", "plan: sectors", "plan: labels"):
        assert window.viewport.has_layer(layer), layer
    planned_time = panel.figures()["mission_time_s"]
    assert "8</b> stations" in panel.summary.text() and "Coverage" in panel.summary.text()
    panel.show_seen.setChecked(True)
    assert window.viewport.has_layer("plan: faces seen")

    # delete the third station with the Del key; the gap is a straight leg, unchecked
    # exactly when it fails the plan's clearance check
    third = [panel.table.item(2, c).text() for c in (1, 2, 3)]
    panel.table.setFocus()
    panel.table.selectRow(2)
    qtbot.keyClick(panel.table, QtCore.Qt.Key_Delete)
    assert panel.table.rowCount() == 7
    assert [panel.table.item(2, c).text() for c in (1, 2, 3)] != third
    gap = panel.mission().legs[1].waypoints_m
    blocked = not panel._checker().segments_free(gap[:1], gap[-1:])[0]
    assert bool(project.results["plan"]["meta"]["unchecked_legs"]) == blocked
    assert ("Re-solve the tour" in panel.summary.text()) == blocked
    if blocked:  # (the refusal itself: tests/ui/test_waypoint_editing.py, on a leg made to cross the hull)
        assert panel.export_to(tmp_path / "refused.json", "hauv", wait=True) is None
    # undo and redo from the keyboard, through the window's Edit menu
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    assert panel.table.rowCount() == 8 and [panel.table.item(2, c).text() for c in (1, 2, 3)] == third
    assert project.results["plan"]["meta"]["unchecked_legs"] == []
    assert panel.figures()["mission_time_s"] == pytest.approx(planned_time)
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier | QtCore.Qt.ShiftModifier)
    assert panel.table.rowCount() == 7

    # add a station by clicking the hull in the view
    qtbot.mouseClick(panel.add_button, QtCore.Qt.LeftButton)
    assert panel.add_button.isChecked()
    (x, y), face, point = _good_pick_pixel(window, small_stern)
    qtbot.mouseClick(window.viewport.plotter, QtCore.Qt.LeftButton, pos=QtCore.QPoint(int(x), int(y)))
    assert panel.table.rowCount() == 8
    mission = panel.mission()
    added = next(s for s in mission.stations if s.view == 8)
    # clearance + 1 m out along the picked face's normal, looking back at the picked point
    assert np.allclose(added.position_m, point + 2.0 * small_stern.face_normals()[face], atol=0.01)
    look = point - added.position_m
    assert abs(np.angle(np.exp(1j * (added.heading_rad - np.arctan2(look[1], look[0]))))) < 0.01
    qtbot.keyClick(window.viewport.plotter, QtCore.Qt.Key_Escape)
    assert not panel.add_button.isChecked()

    # re-solve: every leg checked again, the edit is one more undo step
    qtbot.mouseClick(panel.resolve_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: not panel.running, timeout=120000)
    assert window.last_error is None or "re-solve" in window.last_error
    meta = project.results["plan"]["meta"]
    assert meta["unchecked_legs"] == [] and "Re-solve" not in panel.summary.text()
    resolved = panel.mission()
    assert sorted(s.view for s in resolved.stations) == sorted(s.view for s in mission.stations)
    for leg in resolved.legs:  # the 1 m clearance, checked every centimetre (the planner's step is 0.25 m)
        a, b = leg.waypoints_m[:-1], leg.waypoints_m[1:]
        t = np.linspace(0, 1, 101)[:, None, None]
        assert _distance(small_stern, (a + t * (b - a)).reshape(-1, 3)).min() > 1.0 - 0.125 - 1e-3

    # export for QGroundControl (placed on the Earth) and the HAUV mission file, and read them back
    panel.site.origin_lat.setText("42.36")
    panel.site.origin_lon.setText("-71.05")
    panel.site.ship_heading.setText("90")
    figures = panel.export_to(tmp_path / "mission.plan", "qgc-plan", wait=True)
    assert figures is not None and figures["stations"] == 8
    _, items = read_qgc_plan(tmp_path / "mission.plan")
    assert len(items) == figures["waypoints"] and all(abs(i.params[4] - 42.36) < 0.01 for i in items)
    doc = json.loads((tmp_path / "mission.plan").read_text())
    assert doc["fileType"] == "Plan"
    panel.site.origin_lat.setText("")
    panel.site.origin_lon.setText("")
    assert panel.export_to(tmp_path / "mission.json", "hauv", wait=True) is not None
    back = Mission.read(tmp_path / "mission.json")
    assert len(back.stations) == 8 and back.path_length_m == pytest.approx(resolved.path_length_m, abs=0.01)
    figures = panel.export_to(tmp_path / "report.html", "html", wait=True)
    html = (tmp_path / "report.html").read_text()
    assert figures["format"] == "html" and "<table" in html and "data:image/png;base64" in html
    status = panel.export_controls.status  # a link opens the report in the browser
    assert "Open the report" in status.text() and (tmp_path / "report.html").as_uri() in status.text()
    assert status.openExternalLinks()
    panel.site.origin_lat.setText("not a number")
    panel.site.origin_lon.setText("1")
    assert panel.export_to(tmp_path / "bad.plan", "qgc-plan", wait=True) is None
    assert "must be a number" in window.last_error

    # the plan and its edits are saved with the project
    project.save(tmp_path / "p.hullproj")
    loaded = Project.load(tmp_path / "p.hullproj")
    assert len(Mission.from_dict(loaded.results["plan"]["meta"]["mission"]).stations) == 8
    assert [e.kind for e in loaded.history.edits] == ["plan", "plan", "plan"]


def test_variance_enables_the_uncertainty_rules_and_cancel_leaves_the_project_unchanged(qtbot, window, small_stern):
    window.project.meshes["final mesh"] = small_stern
    window.project_edited()
    panel = window.planner_panel
    assert not panel.rule.model().item(panel.rule.findData("cost-aware")).isEnabled()
    # the Uncertainty step's variance per vertex of the final mesh
    window.project.results["uncertainty"] = {"meta": {}, "arrays": {"variance": np.ones(len(small_stern.vertices))}}
    window.project_edited()
    assert panel.rule.model().item(panel.rule.findData("cost-aware")).isEnabled()
    assert not panel.variance_note.isVisibleTo(panel)
    panel.set_rule("uncertainty")
    panel.set_stop("views", 5)
    panel.run()
    assert panel.running and not panel.delete_button.isEnabled()
    qtbot.mouseClick(panel.cancel_button, QtCore.Qt.LeftButton)
    assert not panel.running and "cancelled" in panel.status.text()
    assert "plan" not in window.project.results and panel.table.rowCount() == 0
    assert panel.plan_button.isEnabled()


def test_alpha_belongs_to_the_uncertainty_rule_and_a_fit_needs_the_survey(qtbot, window, small_stern):
    window.quiet = True
    window.project.meshes["final mesh"] = small_stern
    window.project.results["uncertainty"] = {"meta": {}, "arrays": {"variance": np.ones(len(small_stern.vertices))}}
    window.project_edited()
    panel = window.planner_panel
    panel.set_rule("coverage")
    assert not panel.alpha.isVisibleTo(panel)
    panel.set_rule("uncertainty")
    assert panel.alpha.isVisibleTo(panel) and panel.fit_alpha.isVisibleTo(panel)
    panel.alpha.setValue(0.3)
    assert panel.settings_dict()["alpha"] == pytest.approx(0.3) and not panel.settings_dict()["fit_alpha"]
    panel.fit_alpha.setChecked(True)
    assert panel.settings_dict()["fit_alpha"] and not panel.alpha.isEnabled()
    panel.set_stop("views", 3)
    panel.run()  # no survey points in this project: the fit cannot run
    assert not panel.running and "Fitting alpha needs the survey's kept points" in window.last_error


def test_compare_the_rules_draws_the_curves_and_keeps_them_with_the_project(qtbot, window, small_stern, tmp_path):
    from hullplanner_app.core.base.geometry import PointCloud
    from hullplanner_app.core.base.mesh_quality import sample_surface
    from hullplanner_app.core.document.project import Project

    window.quiet = True
    project = window.project
    points, _ = sample_surface(small_stern, 1500, seed=4)
    project.set_cloud(PointCloud(points))
    project.meshes["final mesh"] = small_stern
    window.project_edited()
    window.docks["planner"].raise_()
    panel = window.planner_panel
    assert not panel.canvas.isVisible()  # nothing compared yet: no curves
    panel.set_stop("budget", 120)
    qtbot.mouseClick(panel.compare_button, QtCore.Qt.LeftButton)
    assert panel.running
    qtbot.waitUntil(lambda: not panel.running, timeout=300000)
    assert window.last_error is None, window.last_error
    axes = panel.figure.axes
    assert len(axes) == 2 and {line.get_label() for line in axes[0].get_lines()} == {
        "coverage", "uncertainty", "random", "cost-aware"}
    assert panel.canvas.isVisible() and "99 % coverage" in panel.status.text()
    # saved with the project: reopened, the Planner draws the same curves without comparing again
    path = project.save(tmp_path / "compared.hullproj")
    project.dirty = False  # saved: reopening asks nothing
    window.open_path(path)
    qtbot.waitUntil(lambda: window.project is not project and bool(window.project.meshes), timeout=60000)
    qtbot.waitUntil(lambda: len(panel.figure.axes) == 2, timeout=10000)
    assert len(panel.figure.axes[0].get_lines()) == 4
    assert Project.load(path).results["evaluation"]["meta"]["settings"]["budget_s"] == 120


def test_a_reopened_project_shows_the_settings_of_its_plan(qtbot, window, small_stern, tmp_path, monkeypatch):
    """Plan with settings of one's own, save, change the form, reopen: the form is the
    plan's again, so Plan repeats the mission instead of planning with the defaults."""
    window.quiet = True
    window.project.meshes["final mesh"] = small_stern
    window.project_edited()
    panel = window.planner_panel
    panel.set_rule("coverage")
    panel.set_stop("budget", 900.0)
    panel.seed.setValue(5)
    panel.clearance.setValue(1.2)
    panel.scan.setValue(7.0)
    panel.run()
    qtbot.waitUntil(lambda: not panel.running, timeout=180000)
    assert window.last_error is None, window.last_error
    path = tmp_path / "planned.hullproj"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(path), ""))
    assert window.save_as(wait=True)
    panel.seed.setValue(0)
    panel.clearance.setValue(1.0)
    panel.scan.setValue(5.0)
    panel.set_stop("views", 20)
    open_and_wait(qtbot, window, path)
    assert panel.seed.value() == 5 and panel.clearance.value() == 1.2 and panel.scan.value() == 7.0
    assert panel.stop.currentData() == "budget" and panel.budget.value() == 900.0
    assert panel.rule.currentData() == "coverage"
    assert panel.settings_dict() == {**window.project.results["plan"]["meta"]["settings"],
                                     "variance_floor": panel.settings_dict()["variance_floor"]}
