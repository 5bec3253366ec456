"""The Layers dock as an operator uses it: hide a layer, fade another, and find both so
after saving and reopening the project."""

from __future__ import annotations

import pytest
from PySide6 import QtCore

from tests.ui.conftest import SAMPLE, open_and_wait

pytestmark = pytest.mark.gui


def _row(layers, title):
    return next(r for r in range(layers.table.rowCount()) if layers.table.item(r, 0).text() == title)


def test_hide_and_fade_layers_kept_with_the_project(qtbot, window, tmp_path):
    open_and_wait(qtbot, window, SAMPLE)
    window.survey_panel.truth_box.setChecked(True)
    qtbot.waitUntil(lambda: window.settled, timeout=5000)
    assert window.layers_dock.isHidden()  # until asked for: the panel tabs keep their width
    qtbot.keyClick(window, QtCore.Qt.Key_L, QtCore.Qt.ControlModifier)
    assert window.layers_dock.isVisible()
    layers = window.layer_list
    qtbot.waitUntil(lambda: layers.table.rowCount() == 2, timeout=5000)
    assert {layers.table.item(r, 0).text() for r in range(2)} == {"Points (kept)", "Ground truth (simulated)"}
    viewport = window.viewport

    # untick the points: hidden, and still hidden after the cloud is drawn again in other colours
    item = layers.table.item(_row(layers, "Points (kept)"), 0)
    rect = layers.table.visualItemRect(item)
    qtbot.mouseClick(layers.table.viewport(), QtCore.Qt.LeftButton, pos=QtCore.QPoint(rect.left() + 10, rect.center().y()))
    assert item.checkState() == QtCore.Qt.Unchecked
    viewport.plotter.render_now()
    assert not viewport.actors["cloud"].GetVisibility()
    assert not viewport.plotter.scalar_bars["Intensity"].GetVisibility()  # the cloud's colour bar goes with it
    window.survey_panel.show_colouring("height")
    window.flush_view()
    viewport.plotter.render_now()
    assert not viewport.actors["cloud"].GetVisibility()
    # the ground truth at half its own opacity (0.35)
    box = layers.table.cellWidget(_row(layers, "Ground truth (simulated)"), 1)
    box.setFocus()
    box.lineEdit().selectAll()
    qtbot.keyClicks(box.lineEdit(), "50")
    qtbot.keyClick(box, QtCore.Qt.Key_Return)
    viewport.plotter.render_now()
    assert viewport.actors["ground truth"].GetProperty().GetOpacity() == pytest.approx(0.175)
    assert window.project.dirty
    window.grab().save(str(tmp_path / "layers.png"))

    # saved with the project, and back on reopening it
    target = tmp_path / "looks.hullproj"
    assert window._save_to(target, wait=True)
    window.new_project()
    qtbot.waitUntil(lambda: window.settled and layers.table.rowCount() == 0, timeout=5000)
    open_and_wait(qtbot, window, target)
    window.survey_panel.truth_box.setChecked(True)
    qtbot.waitUntil(lambda: window.settled and layers.table.rowCount() == 2, timeout=5000)
    viewport.plotter.render_now()
    assert not viewport.actors["cloud"].GetVisibility()
    assert viewport.actors["ground truth"].GetProperty().GetOpacity() == pytest.approx(0.175)
    assert layers.table.item(_row(layers, "Points (kept)"), 0).checkState() == QtCore.Qt.Unchecked
    assert layers.table.cellWidget(_row(layers, "Ground truth (simulated)"), 1).value() == 50
    # ticked again: shown again
    layers.set_visible("cloud", True)
    viewport.plotter.render_now()
    assert viewport.actors["cloud"].GetVisibility()
    assert all(bar.GetVisibility() for bar in viewport.plotter.scalar_bars.values())


def test_the_removed_points_can_be_shown_beside_the_kept_ones(qtbot, window):
    from hullplanner_app.ui.view.viewport import REMOVED

    open_and_wait(qtbot, window, SAMPLE)
    cleaning, viewport = window.cleaning_panel, window.viewport
    window.show_step("clean")
    cleaning.threshold.setValue(60)
    qtbot.mouseClick(cleaning.threshold_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: window.settled, timeout=5000)
    removed = int((~window.project.layers["keep"]).sum())
    assert removed > 0 and REMOVED in viewport.actors
    viewport.plotter.render_now()
    assert not viewport.actors[REMOVED].GetVisibility() and not cleaning.show_removed.isChecked()  # hidden at first
    cleaning.show_removed.setChecked(True)
    viewport.plotter.render_now()
    actor = viewport.actors[REMOVED]
    assert actor.GetVisibility()
    assert actor.GetMapper().GetInput().GetNumberOfPoints() == int(viewport.drawn_mask(
        window.project.cloud, ~window.project.layers["keep"]).sum()) > 0
    layers = window.layer_list
    layers.rebuild()
    row = _row(layers, "Points (removed)")
    assert layers.table.item(row, 0).checkState() == QtCore.Qt.Checked
    # the Layers list hides them again; the panel follows
    item = layers.table.item(row, 0)
    rect = layers.table.visualItemRect(item)
    qtbot.mouseClick(layers.table.viewport(), QtCore.Qt.LeftButton, pos=QtCore.QPoint(rect.left() + 10, rect.center().y()))
    viewport.plotter.render_now()
    assert not viewport.actors[REMOVED].GetVisibility() and not cleaning.show_removed.isChecked()


def test_a_component_s_points_can_be_hidden_and_stay_hidden_in_the_project(qtbot, window, tmp_path):
    open_and_wait(qtbot, window, SAMPLE)
    window.show_step("components")
    parts = window.components_panel
    qtbot.mouseClick(parts.auto_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: not parts.running and window.settled, timeout=60000)
    project, viewport = window.project, window.viewport
    keep, labels = project.layers["keep"], project.layers["component"]
    hull = next(c for c in project.components if c.name == "hull")
    row = next(r for r in range(parts.list.count()) if int(parts.list.item(r).data(QtCore.Qt.UserRole)) == hull.id)
    before = viewport.drawn_points
    assert before == int(keep.sum()) and parts.list.item(row).checkState() == QtCore.Qt.Checked
    parts.list.item(row).setCheckState(QtCore.Qt.Unchecked)  # what a click on its box does
    qtbot.waitUntil(lambda: window.settled, timeout=5000)
    assert viewport.drawn_points == int((keep & (labels != hull.id)).sum()) < before
    assert f"{viewport.drawn_points:,} shown (components hidden)" in window.points_label.text()
    assert "Draw Every Point" not in window.points_label.text()  # not the renderer's point budget
    # a box assigns only the points the view shows: the hidden hull keeps its own
    window.box.show(project.cloud.points.min(axis=0) - 1, project.cloud.points.max(axis=0) + 1)  # round everything
    rudder = next(r for r in range(parts.list.count()) if parts.list.item(r).text().startswith("rudder"))
    parts.list.setCurrentRow(rudder)
    parts.assign_box()
    labels = project.layers["component"]
    assert (labels[keep & (labels != hull.id)] == parts.selected_id()).all() and (labels == hull.id).any()
    window.undo()
    labels = project.layers["component"]
    # a crop keeps the hidden hull as it is: "keep inside" a box round nothing removes every shown point only
    window.box.show(project.cloud.points.min(axis=0) - 3, project.cloud.points.min(axis=0) - 2)
    window.cleaning_panel.keep_inside.setChecked(True)
    window.cleaning_panel.apply_box()
    kept = project.layers["keep"]
    assert kept[keep & (labels == hull.id)].all() and not kept[keep & (labels != hull.id)].any()
    window.undo()
    assert (project.layers["keep"] == keep).all()
    path = window.project.save(tmp_path / "hidden.hullproj")
    window.project.dirty = False
    open_and_wait(qtbot, window, path)
    qtbot.waitUntil(lambda: window.settled, timeout=5000)
    assert viewport.drawn_points == int((keep & (labels != hull.id)).sum())
    row = next(r for r in range(parts.list.count()) if parts.list.item(r).text().startswith("hull"))
    assert parts.list.item(row).checkState() == QtCore.Qt.Unchecked
    parts.list.item(row).setCheckState(QtCore.Qt.Checked)
    qtbot.waitUntil(lambda: window.settled, timeout=5000)
    assert viewport.drawn_points == before
