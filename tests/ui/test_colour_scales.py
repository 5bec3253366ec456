"""The cloud's colour scales as an operator uses them: depth below the water surface over a
robust range, a display range per colouring with Auto, and the colour bar in the view and
in File > Save Screenshot."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore, QtGui, QtWidgets

from tests.ui.conftest import SAMPLE, open_and_wait

pytestmark = pytest.mark.gui


def _spin(qtbot, box, text):
    box.setFocus()
    box.lineEdit().selectAll()
    qtbot.keyClicks(box.lineEdit(), text)
    qtbot.keyClick(box, QtCore.Qt.Key_Return)


def _shown(window):
    """The cloud's drawn scalars and the colour range its mapper uses."""
    window.flush_view()

    mapper = window.viewport.actors["cloud"].GetMapper()
    return np.asarray(mapper.dataset.point_data[mapper.GetArrayName()]), tuple(mapper.GetScalarRange())


def test_depth_below_the_surface_with_a_range_per_colouring(qtbot, window, tmp_path):
    open_and_wait(qtbot, window, SAMPLE)
    panel = window.survey_panel
    project = window.project
    panel.show_colouring("height")
    assert panel.colour_by.currentText() == "Depth below the surface"
    values, (lo, hi) = _shown(window)
    keep = project.layers["keep"]
    depth = 0.0 - project.cloud.points[keep, 2]  # the default site: the surface at z = 0
    assert np.allclose(np.sort(values), np.sort(depth), atol=1e-4)  # under the point budget: every kept point
    # a robust range: the 2nd to 98th percentile, not the noise's whole span
    assert (lo, hi) == pytest.approx(tuple(np.percentile(depth, [2, 98])), abs=1e-4)
    assert hi - lo < 0.8 * np.ptp(depth)
    assert "Depth (m)" in window.viewport.plotter.scalar_bars
    assert panel.range_auto.isChecked() and panel.range_low.suffix() == " m"
    assert panel.range_low.value() == pytest.approx(lo, abs=0.01)

    # the operator types a range: the view follows, and Auto is off
    _spin(qtbot, panel.range_low, "1.5")
    _spin(qtbot, panel.range_high, "4.5")
    assert _shown(window)[1] == pytest.approx((1.5, 4.5))
    assert not panel.range_auto.isChecked()
    # a low end past the high one moves the high end along
    _spin(qtbot, panel.range_low, "6")
    assert _shown(window)[1] == pytest.approx((6.0, 6.1))
    _spin(qtbot, panel.range_low, "1.5")
    _spin(qtbot, panel.range_high, "4.5")

    # each colouring keeps its own range
    panel.show_colouring("intensity")
    assert _shown(window)[1] == pytest.approx((0.0, 255.0)) and panel.range_auto.isChecked()
    assert panel.range_low.suffix() == "" and panel.range_high.value() == 255.0
    _spin(qtbot, panel.range_high, "120")
    assert _shown(window)[1] == pytest.approx((0.0, 120.0))
    panel.show_colouring("height")
    assert _shown(window)[1] == pytest.approx((1.5, 4.5)) and panel.range_low.value() == pytest.approx(1.5)
    # categories have no range
    panel.show_colouring("component")
    assert not panel.range_low.isEnabled() and not panel.range_auto.isEnabled()
    panel.show_colouring("height")
    assert panel.range_low.isEnabled()
    # Auto: the robust range again
    qtbot.mouseClick(panel.range_auto, QtCore.Qt.LeftButton)
    assert panel.range_auto.isChecked()
    assert _shown(window)[1] == pytest.approx((lo, hi), abs=1e-4)

    # the water surface set in the Planner panel moves every depth (and the automatic range)
    planner = window.planner_panel
    _spin(qtbot, planner.site.surface_z, "0.5")
    values, (lo2, hi2) = _shown(window)
    assert np.allclose(np.sort(values), np.sort(0.5 - project.cloud.points[keep, 2]), atol=1e-4)
    assert (lo2, hi2) == pytest.approx((lo + 0.5, hi + 0.5), abs=1e-3)
    assert panel.range_low.value() == pytest.approx(lo + 0.5, abs=0.01)

    # removing points (a threshold in the Cleaning panel): the automatic range is the kept points'
    window.cleaning_panel.threshold.setValue(60)
    qtbot.mouseClick(window.cleaning_panel.threshold_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: not project.layers["keep"].all() and window.settled, timeout=10000)
    keep = project.layers["keep"]
    values, shown_range = _shown(window)
    assert len(values) == keep.sum()
    assert shown_range == pytest.approx(tuple(np.percentile(0.5 - project.cloud.points[keep, 2], [2, 98])), abs=1e-4)
    assert (panel.range_low.value(), panel.range_high.value()) == pytest.approx(shown_range, abs=0.01)
    window.docks["survey"].raise_()
    window.viewport.plotter.render_now()
    window.grab().save(str(tmp_path / "window.png"))


def test_the_colour_bar_is_in_the_saved_screenshot(qtbot, window, tmp_path, monkeypatch):
    open_and_wait(qtbot, window, SAMPLE)
    window.survey_panel.show_colouring("height")
    target = tmp_path / "view.png"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(target), ""))
    qtbot.keyClick(window, QtCore.Qt.Key_P, QtCore.Qt.ControlModifier | QtCore.Qt.ShiftModifier)
    assert target.exists(), window.last_error
    image = QtGui.QImage(str(target))
    w, h = image.width(), image.height()
    # the bar's strip (position_x 0.88, from 0.1 to 0.8 of the height): the deepest (top)
    # dark blue, the shallowest (bottom) pale yellow
    column = [QtGui.QColor(image.pixel(int(0.893 * w), int(y * h))) for y in np.linspace(0.23, 0.88, 14)]
    top, bottom = column[0], column[-1]
    assert top.blue() > top.red() and top.lightness() < 110, top.name()  # deep: dark blue
    assert bottom.red() > bottom.blue() + 20 and bottom.lightness() > 180, bottom.name()  # shallow: pale yellow
    assert len({c.name() for c in column}) > 8  # a scale, not one colour


def test_frames_are_coloured_by_survey_time(qtbot, window):
    open_and_wait(qtbot, window, SAMPLE)
    panel, project = window.survey_panel, window.project
    panel.show_colouring("frame")
    assert panel.colour_by.currentText() == "Survey time"
    values, (lo, hi) = _shown(window)
    keep = project.layers["keep"]
    times = project.survey.time_s[project.cloud.attributes["frame"][keep]] - project.survey.time_s[0]
    assert np.allclose(np.sort(values), np.sort(times), atol=1e-3)  # seconds from the start, not frame numbers
    assert (lo, hi) == pytest.approx((times.min(), times.max()), abs=1e-3)
    assert "Survey time (s)" in window.viewport.plotter.scalar_bars and panel.range_low.suffix() == " s"


def test_an_edit_of_the_kept_points_redraws_them_in_the_cloud_s_own_actor(qtbot, window):
    """A filter or a crop keeps the colouring: the new points go into the actor drawn now,
    with its colour range and colour bar, instead of a new actor and bar each edit."""
    open_and_wait(qtbot, window, SAMPLE)
    project, viewport = window.project, window.viewport
    window.survey_panel.show_colouring("height")
    values, shown_range = _shown(window)
    actor, bar = viewport.actors["cloud"], viewport.plotter.scalar_bars["Depth (m)"]
    keep = project.layers["keep"].copy()
    keep[::3] = False
    window.record("keep", keep, "box", "Remove a third", {})
    values, edited_range = _shown(window)
    assert viewport.actors["cloud"] is actor and viewport.plotter.scalar_bars["Depth (m)"] is bar
    assert viewport.drawn_points == len(values) == int(keep.sum())
    depth = 0.0 - project.cloud.points[keep, 2]
    assert np.allclose(np.sort(values), np.sort(depth), atol=1e-4)
    # the robust range of the points kept now, on the mapper and on the colour bar's table
    assert edited_range != shown_range
    assert edited_range == pytest.approx(tuple(np.percentile(depth, [2, 98])), abs=1e-4)
    assert tuple(bar.GetLookupTable().GetRange()) == pytest.approx(edited_range)
    pick_index = viewport.cloud_index  # a picked point is found in the whole cloud
    assert np.array_equal(pick_index, np.flatnonzero(keep))
    window.undo()
    values, _range = _shown(window)
    assert viewport.actors["cloud"] is actor and len(values) == len(project.cloud)

    window.survey_panel.show_colouring("intensity")  # another colouring: drawn anew, with its own bar
    window.flush_view()
    assert viewport.actors["cloud"] is not actor and "Intensity" in viewport.plotter.scalar_bars
    assert "Depth (m)" not in viewport.plotter.scalar_bars
