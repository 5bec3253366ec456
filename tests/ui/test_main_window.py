"""The main window as an operator uses it: open, look, save, undo, bad files."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore, QtGui, QtWidgets

from tests.ui.conftest import SAMPLE, open_and_wait

pytestmark = pytest.mark.gui


def test_window_opens_on_the_sample_survey(qtbot, window, tmp_path):
    open_and_wait(qtbot, window, SAMPLE)
    n = len(window.project.cloud)
    assert n > 10000
    assert f"{n:,} points" in window.points_label.text()
    assert window.viewport.has_layer("cloud")
    # the cloud is drawn coloured by intensity with a colour bar
    assert window.survey_panel.colour_by.currentData() == "intensity"
    assert "Intensity" in window.viewport.plotter.scalar_bars
    assert window.viewport.actors["cloud"].GetMapper().GetInput().GetNumberOfPoints() == n
    shot = tmp_path / "sample.png"
    window.viewport.screenshot(str(shot))
    image = QtGui.QImage(str(shot))
    assert image.width() > 100
    # the picture is not blank: the cloud shows up as many distinct colours
    colours = {image.pixel(x, y) for x in range(0, image.width(), 7) for y in range(0, image.height(), 7)}
    assert len(colours) > 50
    # Xvfb renders with Mesa's llvmpipe: no multisampling or FXAA there, each would multiply a frame's cost
    assert "llvmpipe" in window.viewport.renderer_name
    assert window.viewport.plotter.ren_win.GetMultiSamples() == 0
    assert not window.viewport.plotter.renderer.GetUseFXAA()


def test_a_software_view_draws_an_even_share_of_a_large_cloud_until_asked_for_all(qtbot, window):
    # under Xvfb the view is software-rendered: past its point budget it draws a fixed
    # share of the kept points (a small budget here, so the sample exceeds it)
    assert window.viewport.software and window.viewport.point_budget == window.viewport.SOFTWARE_POINT_BUDGET
    window.viewport.point_budget = 5000
    open_and_wait(qtbot, window, SAMPLE)
    kept = int(window.project.layers["keep"].sum())
    drawn = window.viewport.actors["cloud"].GetMapper().GetInput().GetNumberOfPoints()
    assert kept > 10000 and abs(drawn - 5000) < 500 and drawn == window.viewport.drawn_points
    assert f"{drawn:,} drawn" in window.points_label.text()
    # the drawn points are kept ones, the same ones after an edit that keeps them all
    first = window.viewport.drawn_mask(window.project.cloud, window.project.layers["keep"])
    assert not np.any(first & ~window.project.layers["keep"])
    window.all_points_action.trigger()  # View > Draw Every Point
    qtbot.waitUntil(lambda: window.viewport.actors["cloud"].GetMapper().GetInput().GetNumberOfPoints() == kept)
    assert "drawn" not in window.points_label.text()
    window.all_points_action.trigger()  # off again: the software budget
    assert window.viewport.point_budget == window.viewport.SOFTWARE_POINT_BUDGET


def test_open_through_the_file_menu_shows_the_file(qtbot, window, monkeypatch, small_survey_folder):
    target = small_survey_folder / "ground_truth.ply"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getOpenFileName", lambda *a, **k: (str(target), ""))
    window.open_action.trigger()
    qtbot.waitUntil(lambda: window.settled, timeout=60000)
    name = "final mesh"  # an opened mesh is the model the Uncertainty and Planner steps use
    assert name in window.project.meshes
    assert window.viewport.has_layer(name)
    assert "1 mesh" in window.points_label.text()
    assert "Model imported from ground_truth.ply" in window.step_buttons["mesh"].toolTip()
    # and it is remembered in Open Recent
    assert any(str(target) in a.text() for a in window.recent_menu.actions())


def test_bad_file_shows_one_sentence_and_keeps_the_project(qtbot, window, monkeypatch, tmp_path):
    open_and_wait(qtbot, window, SAMPLE)
    before = window.project
    bad = tmp_path / "scan.ply"
    bad.write_bytes(b"this is not a ply file at all")
    shown = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "critical", lambda parent, title, text: shown.append(text))
    open_and_wait(qtbot, window, bad)
    assert len(shown) == 1 and "scan.ply" in shown[0]
    assert window.project is before and window.viewport.has_layer("cloud")


def test_save_reopen_and_undo_with_the_keyboard(qtbot, window, monkeypatch, tmp_path):
    open_and_wait(qtbot, window, SAMPLE)
    project = window.project
    project.set_layer("keep", np.arange(1000), False, "crop", "removed 1000 points")
    window.after_edit()
    assert window.isWindowModified()
    n = len(project.cloud)
    assert f"{n - 1000:,} kept" in window.points_label.text()
    target = tmp_path / "job.hullproj"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(target), ""))
    window.save_action.trigger()
    qtbot.waitUntil(lambda: not window.save_jobs.running, timeout=60000)  # written on a worker thread
    assert target.exists() and not window.isWindowModified()
    assert "job" in window.windowTitle()
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    assert project.layers["keep"].all() and f"{n:,} kept" in window.points_label.text()
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier | QtCore.Qt.ShiftModifier)
    assert project.layers["keep"].sum() == n - 1000
    # the saved file reopens with its history
    project.dirty = False
    open_and_wait(qtbot, window, target)
    assert window.project is not project and window.project.layers["keep"].sum() == n - 1000
    assert window.project.history.can_undo


def test_unsaved_work_asks_before_it_is_replaced(qtbot, window, monkeypatch, small_survey_folder):
    open_and_wait(qtbot, window, SAMPLE)
    window.project.set_layer("keep", np.arange(10), False, "crop")
    window.after_edit()
    asked = []

    def cancel(*args, **kwargs):
        asked.append(args)
        return QtWidgets.QMessageBox.Cancel

    monkeypatch.setattr(QtWidgets.QMessageBox, "question", cancel)
    kept = window.project
    open_and_wait(qtbot, window, small_survey_folder / "survey.json")
    assert asked and window.project is kept


def test_command_line_opens_the_sample_and_saves_a_picture(tmp_path):
    import os
    import subprocess
    import sys

    shot = tmp_path / "window.png"
    env = dict(os.environ, HULLPLANNER_SETTINGS_DIR=str(tmp_path / "s"))
    res = subprocess.run([sys.executable, "-m", "hullplanner_app", str(SAMPLE), "--screenshot", str(shot)],
                         capture_output=True, text=True, timeout=180, env=env)
    assert res.returncode == 0, res.stderr
    image = QtGui.QImage(str(shot))
    assert image.width() >= 800 and image.height() >= 500
    bad = tmp_path / "bad.obj"
    bad.write_text("v 1 2\nf 1 2 3\n")
    res = subprocess.run([sys.executable, "-m", "hullplanner_app", str(bad), "--screenshot", str(tmp_path / "b.png")],
                         capture_output=True, text=True, timeout=180, env=env)
    assert res.returncode == 2 and "bad.obj" in res.stderr


def test_the_panel_tabs_keep_their_names_in_a_narrow_window(qtbot, window):
    window.resize(760, 700)
    window.resizeDocks([window.docks["survey"]], [360], QtCore.Qt.Horizontal)  # the panels' narrowest
    qtbot.waitUntil(lambda: window.docks["survey"].width() <= 400)
    bars = [b for b in window.findChildren(QtWidgets.QTabBar)
            if any(b.tabText(i).startswith("Planner") for i in range(b.count()))]
    assert bars
    bar = bars[0]
    for i in range(bar.count()):  # every tab wide enough for its whole name and mark (scroll arrows instead)
        assert bar.tabRect(i).width() >= bar.fontMetrics().horizontalAdvance(bar.tabText(i)), bar.tabText(i)
