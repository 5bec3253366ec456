"""File > Open of a LAS with the import dialog answered, File > Export, Edit > Apply Transformation."""

from __future__ import annotations

import os

import laspy
import numpy as np
import open3d as o3d
import pytest
from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.document.results import COMPONENT_PREFIX, FINAL_MESH
from hullplanner_app.ui.widgets.interchange import ImportDialog
from tests.ui.conftest import SAMPLE, open_and_wait

pytestmark = pytest.mark.gui


def _hull_points(n=2000, seed=0):
    """Hull-frame points (x starboard, y forward, z up), 30 m long, in metres."""
    rng = np.random.default_rng(seed)
    return rng.uniform([-4.0, -15.0, -6.0], [4.0, 15.0, 0.0], size=(n, 3))


def _box(size=(2.0, 6.0, 1.0), at=(0.0, 0.0, -3.0)) -> TriangleMesh:
    box = o3d.geometry.TriangleMesh.create_box(*size)
    box.translate(np.array(at) - np.array(size) / 2)
    return TriangleMesh(np.asarray(box.vertices), np.asarray(box.triangles))


def test_open_a_millimetre_x_forward_las_through_the_import_dialog(qtbot, window, monkeypatch, tmp_path):
    hull = _hull_points(250_000)  # large enough that the transform runs on the loading thread
    cad = np.column_stack([hull[:, 1], -hull[:, 0], hull[:, 2]]) * 1000.0  # x forward, y to port, mm
    las = laspy.LasData(laspy.LasHeader(point_format=1, version="1.2"))
    las.header.scales = [0.1, 0.1, 0.1]
    las.x, las.y, las.z = cad.T
    las.intensity = np.full(len(hull), 200 * 257, np.uint16)
    las.write(tmp_path / "scan.las")

    seen = {}

    def answer(dialog):
        seen["suggested"] = dialog.units.currentData()  # from the extent: 30,000 units long is mm
        dialog.show()
        qtbot.waitExposed(dialog)
        qtbot.keyClicks(dialog.forward, "+x")  # the forward axis typed into its box, as a person would
        dialog.set_choice("mm", "x", "z")
        dialog.grab().save(str(tmp_path / "import-dialog.png"))
        seen["preview"] = dialog.preview.text()
        qtbot.mouseClick(dialog.buttons.button(QtWidgets.QDialogButtonBox.Ok), QtCore.Qt.LeftButton)
        return dialog.result()

    monkeypatch.setattr(ImportDialog, "exec", answer)
    monkeypatch.setattr(QtWidgets.QFileDialog, "getOpenFileName", lambda *a, **k: (str(tmp_path / "scan.las"), ""))
    window.open_action.trigger()
    qtbot.waitUntil(lambda: window.settled and window.project.cloud is not None, timeout=60000)

    assert seen["suggested"] == "mm"
    assert "30 m long (y, forward)" in seen["preview"]
    cloud = window.project.cloud
    np.testing.assert_allclose(cloud.points, hull, atol=1e-4)  # metres, y forward
    assert (cloud.attributes["intensity"] == 200).all()
    record = window.project.source["import_transform"]
    assert (record["units"], record["forward"], record["up"]) == ("mm", "x", "z")
    assert "mm, x forward, z up" in window.survey_panel.labels["imported"].text()
    assert window.viewport.has_layer("cloud")
    if os.environ.get("HULLPLANNER_SCREENSHOTS"):
        window.grab().save(os.path.join(os.environ["HULLPLANNER_SCREENSHOTS"], "las-opened.png"))
        QtCore.QFile.copy(str(tmp_path / "import-dialog.png"),
                          os.path.join(os.environ["HULLPLANNER_SCREENSHOTS"], "import-dialog.png"))

    # the next file's dialog starts from the last choice
    dialog = ImportDialog(tmp_path / "scan.las", cad)
    assert (dialog.units.currentData(), dialog.forward.currentData(), dialog.up.currentData()) == ("mm", "x", "z")
    dialog.forward.setCurrentIndex(dialog.forward.findData("z"))  # forward = up: refused in place
    assert not dialog.buttons.button(QtWidgets.QDialogButtonBox.Ok).isEnabled()
    assert "--axes needs FORWARD,UP" in dialog.preview.text()


def test_cancelling_the_import_dialog_keeps_the_project(qtbot, window, monkeypatch, tmp_path):
    open_and_wait(qtbot, window, SAMPLE)
    before = window.project
    las = laspy.LasData(laspy.LasHeader(point_format=0, version="1.2"))
    las.x, las.y, las.z = _hull_points(50).T
    las.write(tmp_path / "other.las")
    monkeypatch.setattr(ImportDialog, "exec", lambda dialog: QtWidgets.QDialog.Rejected)
    open_and_wait(qtbot, window, tmp_path / "other.las")
    assert window.project is before and "cancelled" in window.statusBar().currentMessage()


def test_export_the_final_and_component_meshes_through_file_export(qtbot, window, monkeypatch, tmp_path):
    project = window.project
    hull, rudder = _box(), _box(size=(0.2, 1.0, 2.0), at=(0.0, -4.0, -3.0))
    project.meshes[COMPONENT_PREFIX + "hull"] = hull
    project.meshes[COMPONENT_PREFIX + "rudder"] = rudder
    project.meshes[FINAL_MESH] = TriangleMesh.concatenate([hull, rudder])
    window.project_edited()
    window.export_menu.aboutToShow.emit()
    assert window.export_mesh_action.isEnabled() and not window.export_cloud_action.isEnabled()

    target = tmp_path / "final.stl"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(target), "STL (*.stl)"))
    window.export_mesh_action.trigger()
    qtbot.waitUntil(lambda: target.exists() and not window.export_jobs.running, timeout=30000)
    back = o3d.io.read_triangle_mesh(str(target))
    assert len(back.triangles) == 24
    assert "Wrote final.stl" in window.statusBar().currentMessage()

    parts = tmp_path / "parts"
    parts.mkdir()
    monkeypatch.setattr(QtWidgets.QFileDialog, "getExistingDirectory", lambda *a, **k: str(parts))
    monkeypatch.setattr(QtWidgets.QInputDialog, "getItem", lambda *a, **k: ("OBJ", True))
    window.export_components_action.trigger()
    qtbot.waitUntil(lambda: not window.export_jobs.running and len(list(parts.glob("*.obj"))) == 2, timeout=30000)
    assert sorted(p.name for p in parts.iterdir()) == ["hull.obj", "rudder.obj"]  # no scratch folder left


def test_export_the_kept_cloud_as_laz_then_apply_and_undo_a_transformation(qtbot, window, monkeypatch, tmp_path):
    open_and_wait(qtbot, window, SAMPLE)
    project = window.project
    keep = project.layers["keep"].copy()
    keep[::2] = False
    project.replace_layer("keep", keep, "crop", "every other point")
    window.after_edit()
    target = tmp_path / "kept.laz"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(target), ""))
    window.export_cloud_action.trigger()
    qtbot.waitUntil(lambda: target.exists() and not window.export_jobs.running, timeout=30000)
    assert laspy.read(target).header.point_count == int(keep.sum())

    before = project.cloud.points.copy()
    sensor = project.cloud.attributes["sensor"].copy()
    edits = len(project.history.edits)
    turn = np.array([[0, -1, 0, 1.0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])

    def answer(dialog):
        dialog.matrix.set_matrix(turn)
        dialog.accept()
        return dialog.result()

    monkeypatch.setattr("hullplanner_app.ui.widgets.interchange.TransformDialog.exec", answer)
    qtbot.keyClick(window, QtCore.Qt.Key_T, QtCore.Qt.ControlModifier)  # Edit > Apply Transformation
    assert len(project.history.edits) == edits + 1
    np.testing.assert_allclose(project.cloud.points, np.column_stack([1.0 - before[:, 1], before[:, 0], before[:, 2]]),
                               atol=1e-9)
    np.testing.assert_allclose(project.cloud.attributes["sensor"][:, 0], 1.0 - sensor[:, 1], atol=1e-5)
    assert "1 transformation" in window.survey_panel.labels["imported"].text()
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)  # one undo step brings it back
    np.testing.assert_allclose(project.cloud.points, before, atol=1e-9)
    np.testing.assert_allclose(project.cloud.attributes["sensor"], sensor, atol=1e-5)
    assert project.layers["keep"].sum() == keep.sum()  # the crop before it stays
