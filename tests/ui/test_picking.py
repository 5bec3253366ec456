"""Picking in the 3-D view as an operator uses it (issue 17): hover for the readout in the
status bar, click a station, measure a distance (M, two clicks, Esc), and "Show in view"
for the faces no collision-free view can see."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.survey.site import bow_heading_deg
from hullplanner_app.ui.view.selection import view_projection
from tests.ui.plans import coarse_stern, coverage_plan, store_plan

pytestmark = pytest.mark.gui
K = QtCore.Qt


@pytest.fixture(scope="module")
def planned_stern():
    """A small stern and its plan of 4 stations by the coverage rule (tests/ui/plans.py)."""
    mesh = coarse_stern()
    return mesh, *coverage_plan(mesh, 4)


def _load(qtbot, window, planned_stern, cloud: bool = True):
    """The stern as the final mesh, its vertices as a kept cloud (with intensities), and its plan."""
    mesh, plan = planned_stern[0], planned_stern[1:]
    if cloud:
        intensity = np.arange(len(mesh.vertices)) % 200 + 40.0
        window.project.set_cloud(PointCloud(mesh.vertices.copy(), {"intensity": intensity}))
    store_plan(window, mesh, plan)
    qtbot.waitUntil(lambda: window.settled, timeout=10000)
    window.flush_view()
    window.viewport.plotter.render_now()


def _pixel(window, point):
    m, w, h = view_projection(window.viewport)
    clip = m @ np.append(point, 1.0)
    ndc = clip[:3] / clip[3]
    return QtCore.QPoint(round((ndc[0] + 1) / 2 * w), round((1 - ndc[1]) / 2 * h))


def _move(window, pos):
    """The mouse moved to ``pos`` over the view, no button held (QTest's mouseMove moves the
    X cursor, whose events Xvfb delivers at another offset)."""
    plotter = window.viewport.plotter
    event = QtGui.QMouseEvent(QtCore.QEvent.MouseMove, QtCore.QPointF(pos), QtCore.QPointF(plotter.mapToGlobal(pos)),
                              K.NoButton, K.NoButton, K.NoModifier)
    QtWidgets.QApplication.sendEvent(plotter, event)


def _hover(qtbot, window, pos):
    """Hover at ``pos`` until the readout has picked there."""
    picks = window.readout.picks
    _move(window, pos)
    qtbot.waitUntil(lambda: window.readout.picks > picks, timeout=3000)


def _front_point(window, points):
    """Of ``points``, the one nearest the camera among those near the view's centre and
    at least 25 px off every station on the screen."""
    m, w, h = view_projection(window.viewport)
    eye = np.array(window.viewport.plotter.camera_position[0])
    clip = np.c_[points, np.ones(len(points))] @ m.T
    px = np.c_[(clip[:, 0] / clip[:, 3] + 1) / 2 * w, (1 - clip[:, 1] / clip[:, 3]) / 2 * h]
    near = np.hypot(px[:, 0] - w / 2, px[:, 1] - h / 2) < min(w, h) / 4
    for s in window.planner_panel.mission().stations:
        near &= np.hypot(*(px - _pixel(window, s.position_m).toTuple()).T) > 25
    near = np.flatnonzero(near)
    return int(near[np.argmin(np.linalg.norm(points[near] - eye, axis=1))])


def _hidden_stations(window, mission) -> list[int]:
    """The stations the final mesh hides from the camera (a ray from the eye meets the mesh
    more than 10 cm before the station), by open3d's ray casting."""
    import open3d as o3d

    mesh = window.project.meshes["final mesh"]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    eye = np.array(window.viewport.plotter.camera_position[0])
    xyz = np.array([s.position_m for s in mission.stations])
    far = np.linalg.norm(xyz - eye, axis=1)
    rays = np.c_[np.repeat(eye[None], len(xyz), axis=0), (xyz - eye) / far[:, None]].astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return [int(j) for j in np.flatnonzero(hit < far - 0.1)]


def test_hover_readout_and_station_click(qtbot, window, planned_stern, tmp_path):
    _load(qtbot, window, planned_stern)
    mission = window.planner_panel.mission()
    readout, label = window.readout, window.pick_label
    # over a station: its number, depth, heading and arrival; a click says which station
    eye = np.array(window.viewport.plotter.camera_position[0])
    k = int(np.argmin([np.linalg.norm(s.position_m - eye) for s in mission.stations]))  # in front of the hull
    station = mission.stations[k]
    pos = _pixel(window, station.position_m)
    _hover(qtbot, window, pos)
    text = label.text()
    assert text.startswith(f"Station {k + 1} of 4:"), text
    assert f"depth {-station.position_m[2]:.2f} m" in text
    assert f"arrival {station.arrival_s:.0f} s" in text
    # the heading as the waypoint table reads it without a georeference: clockwise from the bow
    assert f"heading {bow_heading_deg(station.heading_rad) % 360:.1f}° from the bow" in text
    clicked = []
    readout.station_clicked.connect(clicked.append)
    qtbot.mouseClick(window.viewport.plotter, K.LeftButton, pos=pos)
    assert clicked == [k]
    # a click where a station behind the hull projects selects nothing (the hull is under the cursor)
    for view in ("bow", "stern", "port", "starboard", "top", "bottom"):  # a standard view that hides one
        window.standard_view(view)
        window.viewport.plotter.render_now()
        hidden = _hidden_stations(window, mission)
        if hidden:
            break
    assert hidden, "some standard view hides a station behind the hull"
    qtbot.mouseClick(window.viewport.plotter, K.LeftButton, pos=_pixel(window, mission.stations[hidden[0]].position_m))
    assert clicked == [k]
    window.reset_view()
    window.flush_view()
    panel = window.planner_panel
    if hasattr(panel, "select_station"):  # the waypoint table's row follows (wp's half of issue 17)
        assert panel.table.selected_rows() == {k}
    # the readout is shown whole in the status bar (it takes its own width once the layout has run)
    qtbot.waitUntil(lambda: label.isVisible() and label.width() >= label.sizeHint().width(), timeout=3000)
    window.grab().save(str(tmp_path / "station-readout.png"))

    # over a kept point of the hull: its number, position, intensity and component
    cloud = window.project.cloud.points
    i = _front_point(window, cloud)
    _hover(qtbot, window, _pixel(window, cloud[i]))
    text = label.text()
    assert text.startswith("Point ") and "(kept)" in text and "intensity" in text and "component unassigned" in text
    picked = readout.last
    assert picked.layer == "cloud"
    # the point under the cursor: within a few pixels of it and not behind the mesh
    assert np.hypot(*(np.array(_pixel(window, picked.point).toTuple()) - _pixel(window, cloud[i]).toTuple())) < 8
    assert f"intensity {window.project.cloud.attributes['intensity'][picked.index]:.0f}" in text
    # an edit removes that point: the readout follows without a move (the point is no longer drawn)
    keep = window.project.layers["keep"].copy()
    keep[picked.index] = False
    picks = readout.picks
    window.record("keep", keep, "crop", "Removed 1 point", {})
    qtbot.waitUntil(lambda: readout.picks > picks, timeout=3000)
    assert not label.text().startswith(f"Point {picked.index:,} ")

    # the points hidden: the mesh's face under the cursor, and its component
    window.layer_list.set_visible("cloud", False)
    window.viewport.plotter.render_now()
    mesh = window.project.meshes["final mesh"]
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    face = _front_point(window, centroids)
    _hover(qtbot, window, _pixel(window, centroids[face]))
    assert label.text().startswith("Final mesh, face"), label.text()
    hit = readout.last
    assert hit.layer == "final mesh" and hit.normal is not None
    assert np.linalg.norm(hit.point - centroids[face]) < 0.2  # the face under the cursor, or its neighbour
    assert "component" in label.text() or "component" not in mesh.vertex_attributes

    # many moves in a burst are picked at most once per 50 ms, and leaving the view clears the readout
    before = readout.picks
    for dx in range(30):
        _move(window, pos + QtCore.QPoint(dx, 0))
    qtbot.wait(120)
    assert readout.picks - before <= 4
    QtCore.QCoreApplication.sendEvent(window.viewport.plotter, QtCore.QEvent(QtCore.QEvent.Leave))
    assert label.text() == ""


def test_measure_distance_between_two_points(qtbot, window, planned_stern, tmp_path):
    _load(qtbot, window, planned_stern)
    cloud = window.project.cloud.points
    i = _front_point(window, cloud)
    m, w, h = view_projection(window.viewport)
    # a second point some way off the first, also in front
    others = np.flatnonzero(np.linalg.norm(cloud - cloud[i], axis=1) > 1.0)
    j = int(others[_front_point(window, cloud[others])])
    qtbot.keyClick(window, K.Key_M)
    assert window.measure_action.isChecked() and window.measure.active
    plotter = window.viewport.plotter
    qtbot.mouseClick(plotter, K.LeftButton, pos=_pixel(window, cloud[i]))
    assert window.viewport.has_layer("measure") and not window.viewport.has_layer("measure: distance")
    qtbot.mouseClick(plotter, K.LeftButton, pos=_pixel(window, cloud[j]))
    # each end snapped to the point under the cursor: the distance is the two points' to the millimetre
    a, b = (p for p, _ in window.measure.ends)
    assert any(np.allclose(a, c) for c in cloud) and any(np.allclose(b, c) for c in cloud)
    assert window.measure.distance_m == pytest.approx(np.linalg.norm(b - a))
    assert window.measure.distance_m > 0.5
    message = window.statusBar().currentMessage()
    assert message.startswith(f"Distance {window.measure.distance_m:.3f} m") and "point to point" in message
    assert window.viewport.has_layer("measure: distance")
    window.viewport.screenshot(str(tmp_path / "measure.png"))
    # Esc ends the tool and clears its marks
    qtbot.keyClick(plotter, K.Key_Escape)
    assert not window.measure.active and not window.measure_action.isChecked()
    assert not window.viewport.has_layer("measure") and not window.viewport.has_layer("measure: distance")
    # one tool owns the view's clicks: the lasso (L) ends the distance tool
    qtbot.keyClick(window, K.Key_M)
    assert window.measure.active
    qtbot.keyClick(window, K.Key_L)
    assert window.lasso.active and not window.measure.active and not window.measure_action.isChecked()
    window.lasso.set_active(False)


def test_show_unseeable_faces_in_view(qtbot, window, planned_stern, tmp_path):
    from hullplanner_app.ui.view.focus import COLOUR, UNSEEABLE_LAYER

    _load(qtbot, window, planned_stern, cloud=False)
    mesh, _, figures, arrays, _ = planned_stern
    window.docks["planner"].raise_()
    summary = window.planner_panel.summary
    assert "href='#unseeable'" in summary.text() and "Show in view" in summary.text()
    m, w, h = view_projection(window.viewport)
    before = np.array([list(v) for v in window.viewport.plotter.camera_position])
    summary.linkActivated.emit("#unseeable")  # what a click on the link does
    viewport = window.viewport
    assert viewport.has_layer(UNSEEABLE_LAYER)
    qtbot.waitUntil(lambda: any(window.layer_list.table.item(r, 0).text() == "Unseeable faces"
                                for r in range(window.layer_list.table.rowCount())), timeout=3000)
    actor = viewport.actors[UNSEEABLE_LAYER]
    assert np.allclose(actor.GetProperty().GetColor(), [int(COLOUR[k:k + 2], 16) / 255 for k in (1, 3, 5)])
    # the highlighted faces are the unseeable ones: as many as the plan's report counts
    assert actor.GetMapper().GetInput().GetNumberOfPolys() == figures["unseeable"]["faces"]
    # the camera moved and frames every place of the report, closer than the whole hull
    assert not np.allclose(np.array([list(v) for v in viewport.plotter.camera_position]), before)
    m, w, h = view_projection(viewport)
    places = np.array(figures["unseeable"]["places_m"])
    clip = np.c_[places, np.ones(len(places))] @ m.T
    ndc = clip[:, :3] / clip[:, 3:]
    assert np.all(np.abs(ndc[:, :2]) <= 1.0)
    viewport.screenshot(str(tmp_path / "unseeable.png"))
    # another plan (none here): the marks of the old one go
    window.project.results.pop("plan")
    window.after_edit()
    window.flush_view()
    assert not viewport.has_layer(UNSEEABLE_LAYER)


def test_hover_over_the_variance_reads_it(qtbot, window, planned_stern):
    _load(qtbot, window, planned_stern)
    window.layer_list.set_visible("cloud", False)
    panel = window.uncertainty_panel
    window.docks["uncertainty"].raise_()
    qtbot.mouseClick(panel.compute_button, K.LeftButton)
    qtbot.waitUntil(lambda: panel.result is not None and not panel.result.coarse and window.settled, timeout=60000)
    window.flush_view()
    window.viewport.plotter.render_now()
    assert window.viewport.actors["uncertainty"].GetVisibility()
    mesh = window.project.meshes["final mesh"]
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    face = _front_point(window, centroids)
    _hover(qtbot, window, _pixel(window, centroids[face]))
    hit, text = window.readout.last, window.pick_label.text()
    assert hit.layer == "uncertainty" and text.startswith("Uncertainty, face"), text
    # the variance at the hit, between those of the face's corners (interpolated over the face)
    corners = panel.result.variance[mesh.faces[hit.index]]
    shown = float(text.split("variance ")[1].split()[0])
    assert corners.min() * 0.99 - 1e-12 <= shown <= corners.max() * 1.01 + 1e-12


def test_screen_pixels_agree_with_the_lasso_projection():
    """The hover pick's projection (float32, element-wise) puts points where the lasso's does."""
    from hullplanner_app.core.cleaning.cleaning import project_to_pixels
    from hullplanner_app.ui.view.picking import screen_pixels

    rng = np.random.default_rng(3)
    points = rng.uniform(-5, 5, (2000, 3))
    m = np.array([[1.2, 0.1, 0.0, 0.3], [0.0, 1.1, 0.2, -0.1], [0.0, 0.0, -1.0, -2.0], [0.0, 0.0, -1.0, 12.0]])
    px, visible = screen_pixels(points, m, 800, 600)
    expected, inside = project_to_pixels(points, m, 800, 600)
    assert inside.sum() > 500
    assert np.all(visible[inside])  # every point the lasso sees, the pick sees (it skips only the depth test)
    assert np.allclose(px[inside], expected[inside], atol=0.01)
