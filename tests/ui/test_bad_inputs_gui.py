"""Bad inputs in the GUI (issue 8): a message with the sentence, and the open
project stays as it was. The files are the ones of tests/bad_inputs.py."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore, QtGui, QtWidgets

from tests.bad_inputs import CASES, Scratch
from tests.ui.conftest import SAMPLE, open_and_wait

pytestmark = pytest.mark.gui

OPENED = ["damaged-project", "newer-project", "project-path-traversal", "project-pickle", "survey-cloud-outside",
          "garbage-ply", "truncated-stl", "nan-coordinates"]


@pytest.fixture
def shown(monkeypatch):
    """The sentences of the message boxes the window shows."""
    texts: list[str] = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "critical", lambda parent, title, text: texts.append(text))
    return texts


def _drop(window, path) -> None:
    mime = QtCore.QMimeData()
    mime.setUrls([QtCore.QUrl.fromLocalFile(str(path))])
    event = QtGui.QDropEvent(QtCore.QPointF(20, 20), QtCore.Qt.CopyAction, mime, QtCore.Qt.LeftButton,
                             QtCore.Qt.NoModifier)
    window.dropEvent(event)


def test_bad_files_opened_or_dropped_keep_the_project(qtbot, window, tmp_path, shown):
    open_and_wait(qtbot, window, SAMPLE)
    before, n_points = window.project, len(window.project.cloud)
    scratch = Scratch(tmp_path)
    for k, case in enumerate(c for c in CASES if c.id in OPENED):
        path = scratch.path(case.argv(scratch)[1])
        if k % 2:
            _drop(window, path)
            qtbot.waitUntil(lambda: window.settled, timeout=60000)
        else:
            open_and_wait(qtbot, window, path)
        assert len(shown) == k + 1, case.id
        assert shown[-1].startswith(f"{path}: ") and case.expect in shown[-1], shown[-1]
        assert window.project is before and len(window.project.cloud) == n_points
        assert window.viewport.has_layer("cloud")


def test_a_crop_that_would_remove_every_point_is_refused(qtbot, window, shown):
    open_and_wait(qtbot, window, SAMPLE)
    project, panel = window.project, window.cleaning_panel
    edits = len(project.history.edits)
    lo, hi = project.cloud.points.max(axis=0) + 10.0, project.cloud.points.max(axis=0) + 11.0
    window.box.show(lo, hi)  # a box dragged away from the cloud
    panel.keep_inside.setChecked(True)
    panel.apply_box()
    assert len(shown) == 1 and "would remove every one of the" in shown[0] and "nothing was changed" in shown[0]
    assert len(project.history.edits) == edits and project.layers["keep"].all()
    assert not window.isWindowModified()


def test_a_component_with_too_few_points_is_refused_before_meshing(qtbot, window, shown):
    open_and_wait(qtbot, window, SAMPLE)
    project = window.project
    labels = np.zeros(len(project.cloud), np.int16)
    labels[:6] = 1  # six points of shaft: the shaft keeps every point, and normals need ten
    project.replace_layer("component", labels, "label", "hull and a few shaft points")
    window.after_edit()
    window.meshing_panel.run()
    assert not window.meshing_panel.running  # no worker was started
    assert len(shown) == 1 and shown[0].startswith("Component 'shaft' has only 6 points; at least 10 ")
    assert not project.meshes


def test_save_into_a_file_instead_of_a_folder_keeps_the_project_unsaved(qtbot, window, tmp_path, monkeypatch, shown):
    open_and_wait(qtbot, window, SAMPLE)
    window.project.set_layer("keep", np.arange(10), False, "crop", "removed 10 points")
    window.after_edit()
    blocker = tmp_path / "notes.txt"
    blocker.write_text("a file")
    target = blocker / "job.hullproj"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(target), ""))
    window.save_action.trigger()
    assert shown == [f"{target}: cannot be written because {blocker} is a file, not a folder."]
    assert window.isWindowModified() and window.project.dirty and window.project.path is None


def test_a_gp_with_fewer_points_than_k_shows_its_note(qtbot, window):
    from hullplanner_app.core.base.geometry import PointCloud
    from tests.bad_inputs import _points, _sphere

    project = window.project
    project.set_cloud(PointCloud(_points(20)))
    project.meshes["final mesh"] = _sphere()
    window.refresh_view(reset_camera=True)
    window.project_edited()
    window.docks["uncertainty"].raise_()
    panel = window.uncertainty_panel
    qtbot.mouseClick(panel.compute_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: panel.result is not None and not panel.result.coarse, timeout=60000)
    assert window.last_error is None
    assert "Note: The GP setting k is 100 but the cloud has only 20 measured points" in panel.status.text()


def test_faces_no_view_can_see_are_named_in_the_plan_summary(qtbot, window, tmp_path):
    from hullplanner_app.core.io.fileio import read_mesh
    from tests.bad_inputs import _box_at_surface

    window.quiet = True
    scratch = Scratch(tmp_path)
    window.project.meshes["final mesh"] = read_mesh(scratch.path(_box_at_surface(scratch)))
    window.project_edited()
    window.refresh_view(reset_camera=True)
    window.docks["planner"].raise_()
    panel = window.planner_panel
    panel.set_rule("coverage")
    panel.set_stop("views", 4)
    qtbot.mouseClick(panel.plan_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: not panel.running, timeout=180000)
    assert window.last_error is None, window.last_error
    text = panel.summary.text()
    assert "2 faces (4.00 m², 16.7 % of the area) cannot be seen from any collision-free view" in text
    assert "(-0.33, -0.33, -0.10) m to (0.33, 0.33, -0.10) m" in text


def test_auto_clean_that_would_leave_no_point_records_nothing(qtbot, window, monkeypatch, shown):
    from hullplanner_app.core.cleaning.cleaning import CleanSettings

    open_and_wait(qtbot, window, SAMPLE)
    panel, project = window.cleaning_panel, window.project
    edits = len(project.history.edits)
    # an isolated-point filter no point can pass (more neighbours than the survey has points)
    monkeypatch.setattr(panel, "settings", lambda: CleanSettings(min_neighbours=len(project.cloud) + 1))
    panel.apply_auto()
    qtbot.waitUntil(lambda: not panel.running, timeout=60000)  # on a worker thread
    assert len(shown) == 1 and "would remove every one of the" in shown[0], shown
    assert len(project.history.edits) == edits and project.layers["keep"].all()
