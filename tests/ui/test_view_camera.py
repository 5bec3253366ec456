"""The 3-D view's camera as an operator drives it: the standard views from the View menu,
the toolbar and the keys, the orthographic toggle, axes in ship terms, and Reset View
framing everything shown (the plan's stations and sectors too)."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app.core.cleaning.cleaning import project_to_pixels
from hullplanner_app.ui.view.selection import view_projection
from tests.ui.conftest import SAMPLE, open_and_wait
from tests.ui.plans import coarse_stern, coverage_plan, store_plan

pytestmark = pytest.mark.gui

K = QtCore.Qt


def _camera(window):
    camera = window.viewport.plotter.renderer.GetActiveCamera()
    return np.array(camera.GetDirectionOfProjection()), np.array(camera.GetViewUp())


def _all_in_view(window, points) -> bool:
    m, w, h = view_projection(window.viewport)
    _, visible = project_to_pixels(np.asarray(points, float), m, w, h)
    return bool(np.all(visible))


VIEW_KEYS = [
    ((K.Key_7, K.NoModifier), "top", (0, 0, -1), (0, 1, 0)),
    ((K.Key_7, K.ControlModifier), "bottom", (0, 0, 1), (0, 1, 0)),
    ((K.Key_3, K.NoModifier), "starboard", (-1, 0, 0), (0, 0, 1)),
    ((K.Key_3, K.ControlModifier), "port", (1, 0, 0), (0, 0, 1)),
    ((K.Key_1, K.KeypadModifier), "bow", (0, -1, 0), (0, 0, 1)),  # the numeric keypad's 1
    ((K.Key_1, K.ControlModifier), "stern", (0, 1, 0), (0, 0, 1)),
]


def test_standard_views_from_the_keys(qtbot, window):
    open_and_wait(qtbot, window, SAMPLE)
    surface = window._view_focus()
    lo, hi = np.percentile(surface, [2, 98], axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    for keys, view, looking, up in VIEW_KEYS:
        qtbot.keyClick(window.viewport.plotter, *keys)  # the keys work with the 3-D view focused
        direction, viewup = _camera(window)
        assert np.allclose(direction, looking, atol=1e-6), (view, direction)
        assert np.allclose(viewup, up, atol=1e-6)
        assert window.viewport.view_name == view
        # the whole hull (the cloud's surface points, 2nd to 98th percentile) is framed
        assert _all_in_view(window, corners), view
    # Reset View: from aft, below and to port again
    qtbot.keyClick(window, K.Key_R, K.ControlModifier)
    qtbot.waitUntil(lambda: window.settled, timeout=5000)
    direction = _camera(window)[0]
    assert direction[0] > 0 and direction[1] > 0 and direction[2] > 0 and window.viewport.view_name == "reset"
    assert _all_in_view(window, corners)


def test_view_menu_toolbar_axes_and_orthographic(qtbot, window, tmp_path):
    open_and_wait(qtbot, window, SAMPLE)
    view_menu = next(a.menu() for a in window.menuBar().actions() if a.text() == "&View")
    texts = [a.text() for a in view_menu.actions()]
    for text in ("&Top", "Botto&m", "&Port", "&Starboard", "Bo&w", "Ster&n", "&Orthographic", "&Reset View"):
        assert text in texts
    bar = window.findChild(QtWidgets.QToolBar, "toolbar-views")
    assert [a.text().replace("&", "") for a in bar.actions()] == ["Top", "Bottom", "Port", "Starboard", "Bow",
                                                                   "Stern", "Orthographic", "Layers"]
    # every shortcut of the window is used once
    keys = [s.toString() for a in window.findChildren(QtGui.QAction) for s in a.shortcuts()]
    assert len(keys) == len(set(keys)), sorted(k for k in keys if keys.count(k) > 1)
    # the axes widget names the hull frame's axes in ship terms (+x starboard, +y bow, z up)
    axes = window.viewport.plotter.renderer.axes_actor
    assert (axes.GetXAxisLabelText(), axes.GetYAxisLabelText(), axes.GetZAxisLabelText()) == ("Stbd", "Bow", "Up")

    # the toolbar's Top button, then 5: orthographic, still framing the hull
    bar.actions()[0].trigger()
    assert np.allclose(_camera(window)[0], (0, 0, -1))
    camera = window.viewport.plotter.renderer.GetActiveCamera()
    assert not camera.GetParallelProjection()
    qtbot.keyClick(window.viewport.plotter, K.Key_5)
    assert camera.GetParallelProjection() and window.ortho_action.isChecked()
    lo, hi = np.percentile(window._view_focus(), [2, 98], axis=0)
    assert _all_in_view(window, [lo, hi])
    # a standard view keeps the projection; the hull fills a good part of the view
    qtbot.keyClick(window.viewport.plotter, K.Key_3)
    assert camera.GetParallelProjection()
    m, w, h = view_projection(window.viewport)
    px, visible = project_to_pixels(np.array([lo, hi]), m, w, h)
    assert visible.all() and abs(px[1, 0] - px[0, 0]) > 0.3 * w
    qtbot.keyClick(window.viewport.plotter, K.Key_5)
    assert not camera.GetParallelProjection() and not window.ortho_action.isChecked()
    window.viewport.screenshot(str(tmp_path / "starboard.png"))


@pytest.fixture(scope="module")
def small_stern():
    """A small stern and a coverage plan of 4 stations over it (tests/ui/plans.py: made in
    this process; planning through the panel is test_planner_panel's)."""
    mesh = coarse_stern()
    return mesh, coverage_plan(mesh, 4)


def test_reset_view_frames_the_plan_too(qtbot, window, small_stern, tmp_path):
    small_stern, plan = small_stern
    store_plan(window, small_stern, plan)
    panel = window.planner_panel
    qtbot.waitUntil(lambda: window.settled, timeout=10000)
    stations = np.array([s.position_m for s in panel.mission().stations])
    sectors = np.asarray(window.viewport.actors["plan: sectors"].GetMapper().GetInput().GetPoints().GetData())
    # the stations stand off the hull, some outside the mesh's box
    lo, hi = small_stern.vertices.min(axis=0), small_stern.vertices.max(axis=0)
    assert np.any((sectors < lo - 0.3) | (sectors > hi + 0.3))
    for keys in ((K.Key_R, K.ControlModifier), (K.Key_7, K.NoModifier), (K.Key_3, K.ControlModifier),
                 (K.Key_1, K.NoModifier)):
        qtbot.keyClick(window, *keys)
        qtbot.waitUntil(lambda: window.settled, timeout=5000)
        assert _all_in_view(window, stations), keys
        assert _all_in_view(window, sectors), keys
        assert _all_in_view(window, small_stern.vertices), keys
    # hiding a layer takes it out of the framing: the mesh alone fills more of the view
    m, w, h = view_projection(window.viewport)
    span_all = np.ptp(project_to_pixels(small_stern.vertices, m, w, h)[0][:, 0])
    for name in ("plan: sectors", "plan: stations", "plan: tour", "plan: candidates", "plan: detours",
                 "plan: labels"):
        window.viewport.set_visible(name, False)
    qtbot.keyClick(window, K.Key_1)
    m, w, h = view_projection(window.viewport)
    assert np.ptp(project_to_pixels(small_stern.vertices, m, w, h)[0][:, 0]) > 1.1 * span_all
    window.viewport.screenshot(str(tmp_path / "bow.png"))
