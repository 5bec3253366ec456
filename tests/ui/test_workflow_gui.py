"""One application: the step bar follows the job, New project, autosave and recovery after a kill."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from PySide6 import QtWidgets

from hullplanner_app.core.document import results
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.survey.survey import SPECKLE
from tests.ui.conftest import open_and_wait

pytestmark = pytest.mark.gui


def _labels(window):
    return {step: button.text() for step, button in window.step_buttons.items()}


def test_the_step_bar_follows_the_job_and_marks_a_mesh_stale_after_a_crop(qtbot, window, small_survey_folder):
    assert _labels(window)["survey"] == "• Survey" and _labels(window)["mesh"] == "○ Mesh"
    open_and_wait(qtbot, window, small_survey_folder)
    project = window.project
    window.record("component", np.zeros(len(project.cloud), np.int16), "label", "All hull", {})
    tetra = TriangleMesh(np.eye(4, 3), np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    results.store_meshing(project, tetra, {}, {}, {}, results.inputs_for(project, results.MESHING))
    window.project_edited()
    labels = _labels(window)
    assert labels["survey"] == "✓ Survey" and labels["components"] == "✓ Components"
    assert labels["mesh"] == "✓ Mesh" and labels["uncertainty"] == "• Uncertainty" and labels["export"] == "○ Export"
    keep = project.layers["keep"].copy()
    keep[:20] = False
    window.record("keep", keep, "crop", "Crop 20 points", {})
    assert _labels(window)["mesh"] == "⚠ Mesh"
    assert "changed" in window.step_buttons["mesh"].toolTip()
    assert window.docks["meshing"].windowTitle() == "Meshing ⚠"
    window.undo_action.trigger()
    assert _labels(window)["mesh"] == "✓ Mesh"
    window.step_buttons["plan"].click()
    qtbot.waitUntil(lambda: not window.docks["planner"].visibleRegion().isEmpty(), timeout=5000)


def test_new_project_asks_about_unsaved_work_then_starts_empty(qtbot, window, monkeypatch, small_survey_folder):
    open_and_wait(qtbot, window, small_survey_folder)
    window.record("keep", np.zeros(len(window.project.cloud), bool), "crop", "Crop all", {})
    asked = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "question",
                        lambda *a, **k: asked.append(a[2]) or QtWidgets.QMessageBox.Cancel)
    window.new_action.trigger()
    assert len(asked) == 1 and window.project.cloud is not None  # Cancel keeps the work
    monkeypatch.setattr(QtWidgets.QMessageBox, "question", lambda *a, **k: QtWidgets.QMessageBox.Discard)
    window.new_action.trigger()
    assert window.project.cloud is None
    qtbot.waitUntil(lambda: not window.viewport.has_layer("cloud"))  # the view follows on the next turn
    assert window.windowTitle().startswith("Untitled")


CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from PySide6 import QtWidgets
    app = QtWidgets.QApplication([])
    from hullplanner_app.ui.main_window import MainWindow
    window = MainWindow()
    window.quiet = True
    window.show()
    window.open_path(sys.argv[1])
    while window.busy:
        app.processEvents()
        time.sleep(0.02)
    keep = window.project.layers["keep"].copy()
    keep[:25] = False
    window.record("keep", keep, "crop", "Crop 25 points", {})
    window.autosave_now(wait=True)
    print("AUTOSAVED", len(window.project.history.edits), flush=True)
    app.exec()  # works on until it is killed
""")


def test_a_killed_hullplanner_offers_its_autosave_and_the_work_comes_back(qtbot, window, monkeypatch,
                                                                          small_survey_folder):
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(small_survey_folder)], stdout=subprocess.PIPE,
                             text=True, env=dict(os.environ))
    try:
        line = child.stdout.readline()
        assert line.startswith("AUTOSAVED"), line
        assert window.offer_recovery() is False  # a HullPlanner that still runs is not offered (nor asked about)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    asked = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "question",
                        lambda *a, **k: asked.append(a[2]) or QtWidgets.QMessageBox.Yes)
    assert window.offer_recovery()
    assert len(asked) == 1 and "did not close properly" in asked[0]
    project = window.project
    assert int((~project.layers["keep"]).sum()) == 25 and project.history.edits[-1].label == "Crop 25 points"
    assert project.dirty and window.isWindowModified()
    qtbot.waitUntil(lambda: window.viewport.has_layer("cloud"))  # the view follows on the next turn
    assert window.offer_recovery() is False  # offered once: the versions are gone once recovered


def test_vehicle_values_planned_with_are_the_next_runs_defaults(qtbot, window):
    from hullplanner_app.ui.main_window import MainWindow

    panel = window.planner_panel
    panel.speed.setValue(0.4)
    panel.clearance.setValue(1.5)
    panel._remember_vehicle()  # what Plan does before it starts
    other = MainWindow()
    try:
        assert other.planner_panel.speed.value() == pytest.approx(0.4)
        assert other.planner_panel.clearance.value() == pytest.approx(1.5)
        assert other.planner_panel.scan.value() == pytest.approx(5.0)  # untouched values keep the published default
    finally:
        other.close()


def test_a_dropped_survey_opens_and_about_names_the_library_versions(qtbot, window, monkeypatch, small_survey_folder):
    from PySide6 import QtCore, QtGui

    mime = QtCore.QMimeData()
    mime.setUrls([QtCore.QUrl.fromLocalFile(str(small_survey_folder / "survey.json"))])
    event = QtGui.QDropEvent(QtCore.QPointF(200, 200), QtCore.Qt.CopyAction, mime, QtCore.Qt.LeftButton,
                             QtCore.Qt.NoModifier)
    window.dropEvent(event)
    qtbot.waitUntil(lambda: window.settled, timeout=60000)
    assert window.project.cloud is not None and window.step_states["survey"].status == "done"
    shown = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "about", lambda parent, title, text: shown.append(text))
    window.about_action.trigger()
    assert len(shown) == 1
    assert all(name in shown[0] for name in ("VTK 9", "open3d 0", "PySide6 6", "OMPL 2", "numpy"))


def test_the_3d_view_is_saved_as_a_png(qtbot, window, monkeypatch, small_survey_folder, tmp_path):
    from PySide6 import QtGui

    open_and_wait(qtbot, window, small_survey_folder)
    target = tmp_path / "view"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(target), ""))
    window.screenshot_action.trigger()
    image = QtGui.QImage(str(target) + ".png")
    plotter = window.viewport.plotter
    assert (image.width(), image.height()) == (plotter.width(), plotter.height())
    assert len({image.pixel(x, y) for x in range(0, image.width(), 9) for y in range(0, image.height(), 9)}) > 20


@pytest.mark.parametrize("step", ["mesh", "plan"])
def test_a_killed_worker_is_an_error_not_a_hung_progress_bar(qtbot, window, small_survey_folder, step):
    from tests.core.planning_fixtures import sphere

    window.quiet = True
    open_and_wait(qtbot, window, small_survey_folder)
    project = window.project
    truth = project.cloud.attributes["truth"]
    window.record("component", np.where(truth < SPECKLE, truth, -1).astype(np.int16), "label", "by truth", {})
    if step == "plan":
        project.meshes["final mesh"] = sphere(1.0, (0, 0, -5), 8)
        window.project_edited()
        panel = window.planner_panel
        panel.set_rule("coverage")
        panel.set_stop("views", 3)
        panel.run()
    else:
        panel = window.meshing_panel
        for row in range(panel.table.rowCount()):  # a sparse test survey: let Poisson see every point
            panel.table.cellWidget(row, 2).setValue(100.0)
        panel.run()
    assert panel.running
    before = dict(project.meshes), dict(project.results)
    qtbot.waitUntil(lambda: panel.jobs.process.pid is not None, timeout=60000)  # a loaded machine starts the worker slowly
    os.kill(panel.jobs.process.pid, signal.SIGKILL)  # as the out-of-memory killer would
    qtbot.waitUntil(lambda: not panel.running, timeout=30000)
    assert "stopped unexpectedly" in (window.last_error or "")
    assert panel.progress.value() == 0 and "unchanged" in panel.status.text()
    assert (dict(project.meshes), dict(project.results)) == before
