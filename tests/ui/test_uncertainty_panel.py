"""The Uncertainty panel as an operator uses it: sliders recolour the mesh live, a
newer slider value cancels the older job, results land in the project."""

from __future__ import annotations

import time

import numpy as np
import pytest
from PySide6 import QtCore

from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def stern_inputs():
    from hullplanner_app.core.base.mesh_quality import sample_surface, to_open3d
    from hullplanner_app.core.survey.stern import build_stern

    truth = build_stern("nantucket")
    small = to_open3d(truth).simplify_quadric_decimation(6000)
    mesh = TriangleMesh(np.asarray(small.vertices), np.asarray(small.triangles))
    points, _ = sample_surface(truth, 3000, seed=2)
    return mesh, points


def _load(window, stern_inputs):
    mesh, points = stern_inputs
    project = window.project
    project.set_cloud(PointCloud(points))
    project.meshes["final mesh"] = mesh
    window.refresh_view(reset_camera=True)
    window.project_edited()
    window.docks["uncertainty"].raise_()
    return window.uncertainty_panel


def _full_result(panel, **expect):
    r = panel.result
    return r is not None and not r.coarse and all(getattr(r.settings, k) == v for k, v in expect.items())


def test_slider_recolours_the_mesh_and_result_is_stored(qtbot, window, stern_inputs):
    panel = _load(window, stern_inputs)
    assert "Ready" in panel.status.text()
    qtbot.mouseClick(panel.compute_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: _full_result(panel), timeout=60000)
    before = panel.mesh_colours()
    assert before is not None and len(before) == len(stern_inputs[0].vertices)
    actors = window.viewport.actors
    assert actors["uncertainty"].GetVisibility() and not actors["final mesh"].GetVisibility()
    # the variance's colour bar is in the view (so in its screenshots), beside the cloud's, and goes with the layer
    bars = window.viewport.plotter.scalar_bars
    assert "Norm. variance" in bars and bars["Norm. variance"].GetVisibility()
    panel.show_box.setChecked(False)
    assert "Norm. variance" not in bars and actors.get("uncertainty") is None
    panel.show_box.setChecked(True)
    assert "Norm. variance" in window.viewport.plotter.scalar_bars
    before = panel.mesh_colours()
    stored = window.project.results["uncertainty"]
    assert stored["meta"]["settings"]["w_space"] == pytest.approx(1.0)
    # drag the spatial weight up by keyboard, as a person would: the preview, then the full result
    slider = panel.w_space.slider
    slider.setFocus()
    seen_preview = []
    panel.jobs.partial.connect(lambda kind, payload: seen_preview.append(getattr(payload[0], "coarse", False)))
    qtbot.keyClick(slider, QtCore.Qt.Key_PageUp)
    qtbot.keyClick(slider, QtCore.Qt.Key_PageUp)
    target = panel.w_space.value()
    assert target > 1.5
    qtbot.waitUntil(lambda: _full_result(panel, w_space=target), timeout=60000)
    after = panel.mesh_colours()
    assert any(seen_preview)  # a coarse preview was shown first
    changed = np.abs(after[:, :3].astype(int) - before[:, :3].astype(int)).max(axis=1) > 8
    assert changed.mean() > 0.2
    assert window.project.results["uncertainty"]["meta"]["settings"]["w_space"] == pytest.approx(target)
    assert window.isWindowModified()
    # or type an exact value beside the slider: it is kept as typed (2.5, not the nearest slider step, 2.51)
    box = panel.w_space.box
    box.setFocus()
    box.lineEdit().selectAll()
    qtbot.keyClicks(box.lineEdit(), "2.5")
    qtbot.keyClick(box.lineEdit(), QtCore.Qt.Key_Return)
    assert panel.w_space.value() == 2.5
    qtbot.waitUntil(lambda: _full_result(panel, w_space=2.5), timeout=60000)
    assert window.project.results["uncertainty"]["meta"]["settings"]["w_space"] == 2.5
    # cleaning away points afterwards: the stored result is shown, flagged as out of date
    keep = window.project.layers["keep"].copy()
    keep[:200] = False
    window.record("keep", keep, "box", "Remove 200 points", {})
    assert "press Compute" in panel.status.text() and panel.result is not None
    assert panel.mesh_colours() is not None  # the cloud redraw left the coloured mesh in place


def test_newer_slider_value_cancels_the_older_job(qtbot, window, stern_inputs, monkeypatch):
    from hullplanner_app.core.uncertainty import gpis

    real = gpis._condition_rows
    slow_down = [True]

    def slow(*args, **kwargs):  # the first job's chunks take a while, so it still runs when the next value comes
        if slow_down[0]:
            time.sleep(0.1)
        return real(*args, **kwargs)

    monkeypatch.setattr(gpis, "_condition_rows", slow)
    monkeypatch.setattr(gpis, "_CHUNK_DOUBLES", 60_000)
    panel = _load(window, stern_inputs)
    progress = []
    panel.jobs.progress.connect(lambda f, message: progress.append(f))
    panel.w_normal.setValue(3.0)
    qtbot.waitUntil(lambda: panel.jobs_started == 1 and bool(progress), timeout=60000)
    first_job = panel._job
    panel.w_normal.setValue(0.3)  # the operator moves on before the first result is in
    newest = panel.w_normal.value()
    qtbot.waitUntil(lambda: panel.jobs_started == 2, timeout=30000)
    slow_down[0] = False
    qtbot.waitUntil(lambda: panel.jobs_cancelled >= 1, timeout=30000)
    qtbot.waitUntil(lambda: _full_result(panel, w_normal=newest), timeout=120000)
    assert panel.jobs_started == 2 and panel._job == first_job + 1 and panel.jobs_cancelled == 1
    assert panel.progress.value() == 100
    assert not panel.running and not panel.cancel_button.isEnabled()
    assert window.project.results["uncertainty"]["meta"]["settings"]["w_normal"] == pytest.approx(newest)


def test_compare_dialog_shows_with_and_without_normals(qtbot, window, stern_inputs):
    panel = _load(window, stern_inputs)
    qtbot.mouseClick(panel.compare_button, QtCore.Qt.LeftButton)
    dialog = panel.compare_dialog
    qtbot.waitUntil(lambda: len(dialog.results) == 2, timeout=60000)
    with_n, without = dialog.results[0], dialog.results[1]
    assert with_n.settings.augmented and not without.settings.augmented
    assert not np.allclose(with_n.variance_normalized, without.variance_normalized)
    dialog.close()


def test_merge_checkbox_switches_between_merged_and_every_point(qtbot, window, stern_inputs):
    """A survey denser than the mesh: by default the status says how many observations
    the points were merged into; unticking the box recomputes on every point."""
    from hullplanner_app.core.base.mesh_quality import sample_surface
    from hullplanner_app.core.survey.stern import build_stern

    mesh = stern_inputs[0]
    dense, _ = sample_surface(build_stern("nantucket"), 4 * len(mesh.vertices), seed=3)
    panel = _load(window, (mesh, dense))
    assert panel.subsample.isChecked()
    qtbot.mouseClick(panel.compute_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: _full_result(panel), timeout=60000)
    merged = panel.result
    assert merged.points == len(dense) and merged.points_used < 0.5 * len(dense)
    assert f"merged into {merged.points_used:,} observations" in panel.status.text()
    panel.subsample.click()  # live: recomputes on every point
    qtbot.waitUntil(lambda: _full_result(panel, points_per_vertex=0.0), timeout=60000)
    assert panel.result.points_used == len(dense) and "merged" not in panel.status.text()
    assert window.project.results["uncertainty"]["meta"]["settings"]["points_per_vertex"] == 0.0
    assert not np.allclose(panel.result.variance, merged.variance)
