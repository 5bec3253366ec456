"""Cleaning, labelling and meshing as an operator does it: buttons, a lasso drawn
with the mouse, undo and redo from the keyboard, meshing in a worker process."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.cleaning.cleaning import polygon_mask
from hullplanner_app.core.survey.survey import SPECKLE
from hullplanner_app.ui.view.selection import view_projection
from tests.ui.conftest import SAMPLE, open_and_wait

pytestmark = pytest.mark.gui


def _draw_lasso(qtbot, widget, polygon):
    """Press, drag through the vertices, release: as a hand would."""
    pts = [QtCore.QPoint(int(x), int(y)) for x, y in polygon]
    qtbot.mousePress(widget, QtCore.Qt.LeftButton, pos=pts[0])
    for p in pts[1:]:
        qtbot.mouseMove(widget, pos=p)
    qtbot.mouseRelease(widget, QtCore.Qt.LeftButton, pos=pts[-1])


def test_threshold_lasso_undo_redo(qtbot, window, monkeypatch):
    open_and_wait(qtbot, window, SAMPLE)
    window.docks["cleaning"].raise_()
    panel = window.cleaning_panel
    project = window.project
    n = len(project.cloud)
    panel.threshold.setValue(60)
    qtbot.mouseClick(panel.threshold_button, QtCore.Qt.LeftButton)
    after_threshold = int(project.layers["keep"].sum())
    assert after_threshold < n
    assert project.history.edits[-1].kind == "threshold"
    assert f"{after_threshold:,}" in panel.summary.text() and "precision" in panel.summary.text()

    # a lasso round the middle of the view, removing what is inside
    qtbot.mouseClick(panel.lasso_button, QtCore.Qt.LeftButton)
    assert window.lasso.active
    plotter = window.viewport.plotter
    w, h = plotter.width(), plotter.height()
    polygon = np.array([[0.35 * w, 0.3 * h], [0.65 * w, 0.3 * h], [0.7 * w, 0.6 * h], [0.4 * w, 0.7 * h]]).round()
    m, vw, vh = view_projection(window.viewport)
    expected_inside = polygon_mask(project.cloud.points, m, vw, vh, polygon) & project.layers["keep"]
    assert expected_inside.sum() > 100
    camera_before = plotter.camera_position
    _draw_lasso(qtbot, plotter, polygon)
    assert plotter.camera_position == camera_before  # drawing does not turn the view
    assert project.history.edits[-1].kind == "lasso"
    kept = project.layers["keep"]
    assert not kept[expected_inside].any()
    assert kept.sum() == after_threshold - expected_inside.sum()
    # undo and redo from the keyboard
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    assert project.layers["keep"].sum() == after_threshold
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier | QtCore.Qt.ShiftModifier)
    assert project.layers["keep"].sum() == after_threshold - expected_inside.sum()
    # keep-inside round the same place: only removed points are inside, so it would remove every kept
    # point: refused with a message, nothing changes (issue 8); then reset brings every point back (undoable)
    shown = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "critical", lambda parent, title, text: shown.append(text))
    panel.keep_inside.setChecked(True)
    _draw_lasso(qtbot, plotter, polygon)
    assert len(shown) == 1 and "would remove every one of the" in shown[0]
    assert project.layers["keep"].sum() == after_threshold - expected_inside.sum()
    panel.reset()
    assert project.layers["keep"].all()
    window.undo()
    assert not project.layers["keep"].all()
    qtbot.keyClick(plotter, QtCore.Qt.Key_Escape)
    assert not window.lasso.active


def test_auto_clean_improves_noise_scores(qtbot, window):
    open_and_wait(qtbot, window, SAMPLE)
    window.docks["cleaning"].raise_()
    window.cleaning_panel.apply_auto()
    qtbot.waitUntil(lambda: not window.cleaning_panel.running, timeout=60000)  # on a worker thread
    project = window.project
    truth = project.cloud.attributes["truth"]
    keep = project.layers["keep"]
    assert len(project.history.edits) >= 3
    assert (truth[~keep] >= SPECKLE).mean() > 0.7  # mostly noise was removed
    assert (truth[keep] >= SPECKLE).mean() < (truth >= SPECKLE).mean() / 2


def test_label_with_lasso_and_undo(qtbot, window, small_survey_folder):
    open_and_wait(qtbot, window, small_survey_folder / "survey.json")
    project = window.project
    truth = project.cloud.attributes["truth"]
    # clean by the truth (as a careful operator would), then lasso-label the middle as the rudder
    project.replace_layer("keep", truth < SPECKLE, "truth-crop", "kept surface points")
    window.after_edit()
    window.docks["components"].raise_()
    qtbot.waitUntil(lambda: window.survey_panel.colour_by.currentData() == "component", timeout=5000)
    panel = window.components_panel
    rudder = next(i for i in range(panel.list.count()) if panel.list.item(i).text().startswith("rudder"))
    panel.list.setCurrentRow(rudder)
    qtbot.mouseClick(panel.lasso_button, QtCore.Qt.LeftButton)
    plotter = window.viewport.plotter
    w, h = plotter.width(), plotter.height()
    polygon = np.array([[0.45 * w, 0.4 * h], [0.55 * w, 0.4 * h], [0.55 * w, 0.6 * h], [0.45 * w, 0.6 * h]]).round()
    m, vw, vh = view_projection(window.viewport)
    inside = polygon_mask(project.cloud.points, m, vw, vh, polygon) & project.layers["keep"]
    _draw_lasso(qtbot, plotter, polygon)
    assert (project.layers["component"][inside] == 3).all() and inside.sum() > 0
    window.undo()
    assert (project.layers["component"] == -1).all()
    # meshing through the panel is driven in tests/ui/test_end_to_end.py on the sample survey


def test_cancel_meshing_leaves_the_project_unchanged(qtbot, window, small_survey_folder):
    open_and_wait(qtbot, window, small_survey_folder / "survey.json")
    project = window.project
    truth = project.cloud.attributes["truth"]
    project.replace_layer("component", np.where(truth < SPECKLE, truth, -1), "truth-label", "labelled by truth")
    window.after_edit()
    mp = window.meshing_panel
    for row in range(mp.table.rowCount()):  # a sparse test survey: too few points at the default 10 %
        mp.table.cellWidget(row, 2).setValue(100.0)
    mp.run()
    assert mp.running
    mp.cancel()
    assert not mp.running and "cancelled" in mp.status.text()
    assert not project.meshes


def test_align_passes_moves_points_and_undoes(qtbot, window, tmp_path):
    from dataclasses import replace

    from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, save_simulation, simulate
    from hullplanner_app.core.survey.stern import build_stern

    # the bundled sample is too sparse to align: one clear sentence, nothing changes
    window.quiet = True
    open_and_wait(qtbot, window, SAMPLE)
    before = window.project.cloud.points.copy()
    qtbot.mouseClick(window.cleaning_panel.align_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: not window.cleaning_panel.running, timeout=60000)
    assert "m apart along the track" in (window.last_error or "")
    assert np.array_equal(window.project.cloud.points, before)

    sim = simulate(build_stern("nantucket"), pattern=replace(PRESET_PATTERNS["nantucket"], frame_spacing_m=0.1), seed=4)
    save_simulation(sim, tmp_path / "dense")
    open_and_wait(qtbot, window, tmp_path / "dense" / "survey.json")
    project = window.project
    project.replace_layer("keep", project.cloud.attributes["truth"] < SPECKLE, "truth", "surface only")
    before = project.cloud.points.copy()
    qtbot.mouseClick(window.cleaning_panel.align_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: not window.cleaning_panel.running, timeout=120000)
    assert project.history.edits[-1].kind == "align"
    shift = np.linalg.norm(project.cloud.points - before, axis=1)
    assert shift.max() > 0.005
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    assert np.array_equal(project.cloud.points, before)


def test_invented_faces_are_drawn_apart_and_reported(qtbot, window, tmp_path):
    from hullplanner_app.core.base.mesh_quality import mesh_quality
    from hullplanner_app.core.base.mesh_quality import ORIGIN_CAP, ORIGIN_DATA
    from hullplanner_app.core.document.project import Project
    from hullplanner_app.core.document.results import store_meshing
    from hullplanner_app.ui.panels.meshing_panel import FINAL, INVENTED
    from tests.core.planning_fixtures import sphere

    mesh = sphere(1.0, (0, 0, -3), 12)
    cap = mesh.vertices[mesh.faces].mean(axis=1)[:, 2] > -2.5
    mesh.face_attributes["origin"] = np.where(cap, ORIGIN_CAP, ORIGIN_DATA).astype(np.int8)
    project = Project()
    store_meshing(project, mesh, {}, {}, {"final": mesh_quality(mesh), "components": {}}, None)
    path = tmp_path / "capped.hullproj"
    project.save(path)
    open_and_wait(qtbot, window, path)
    window.docks["meshing"].raise_()
    qtbot.waitUntil(lambda: window.viewport.has_layer(INVENTED), timeout=10000)
    cells = {name: window.viewport.actors[name].GetMapper().GetInput().GetNumberOfCells() for name in (FINAL, INVENTED)}
    assert cells == {FINAL: int((~cap).sum()), INVENTED: int(cap.sum())}
    assert window.viewport.actors[INVENTED].GetProperty().GetOpacity() < 0.5
    assert "Invented" in window.meshing_panel.report.text() and "not inspected" in window.meshing_panel.report.text()
