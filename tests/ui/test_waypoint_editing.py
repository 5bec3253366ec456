"""Waypoint editing as in QGroundControl (issue 17): type a station's position, depth,
heading and hover time in the table, reorder and insert stations, one selection for
the table, the 3-D view and the top-down map, direction arrows and a start marker.
Each edit is one undo step and is checked against the plan's clearance.

The plan is made once per module, in this process (planning itself is the Planner
panel's other tests' business), and stored in each test's project as the panel's
Plan stores it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app.core.planning.plan_edit import point_along

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def planned():
    """The Nantucket stern built coarse (about 3700 triangles: a tenth of a second, where
    simplifying the full one takes seconds) and a coverage plan of 6 stations on it."""
    from hullplanner_app.core.planning.planner import PlanSettings, plan_job
    from hullplanner_app.core.survey.stern import PRESETS, build_stern

    mesh = build_stern(PRESETS["nantucket"].scaled(resolution=0.2))
    settings = PlanSettings(rule="coverage", n_views=6, clearance_m=0.5, seed=3, tsp_time_limit_s=0.1,
                            rrt_time_limit_s=0.2).to_dict()
    mission, figures, arrays = plan_job(mesh.vertices, mesh.faces, None, settings, details=True)
    return mesh, mission, figures, arrays, settings


@pytest.fixture
def panel(window, planned):
    from hullplanner_app.core.document.results import store_plan

    mesh, mission, figures, arrays, settings = planned
    window.quiet = True
    window.project.meshes["final mesh"] = mesh
    store_plan(window.project, mission, figures, arrays, settings, None)
    window.project_edited()
    window.refresh_view(reset_camera=True)
    window.flush_view()
    window.docks["planner"].raise_()
    return window.planner_panel


def _type_into(qtbot, table, row: int, column: int, text: str) -> None:
    """Select the cell, press F2, type, press Enter: as the operator does."""
    table.setFocus()
    table.setCurrentCell(row, column)
    qtbot.keyClick(table, QtCore.Qt.Key_F2)
    editor = QtWidgets.QApplication.focusWidget()
    assert isinstance(editor, QtWidgets.QLineEdit)
    editor.selectAll()
    qtbot.keyClicks(editor, text)
    qtbot.keyClick(editor, QtCore.Qt.Key_Return)


def _cell(panel, row: int, column: int) -> float:
    return float(panel.table.item(row, column).text())


def _free_spot(panel, near, clearance: float):
    """A point within a metre of ``near`` in free water, at least 0.3 m beyond the clearance."""
    checker = panel._checker()
    rng = np.random.default_rng(1)
    for _ in range(400):
        p = np.asarray(near) + rng.uniform(-1, 1, 3) * [1.0, 1.0, 0.5]
        if checker.why_not_free(p) is None and checker.distance(p)[0] > clearance + 0.3:
            return p
    raise AssertionError("no free water near the station")


def test_typed_position_depth_heading_and_dwell_each_one_undo_step(qtbot, window, panel):
    project = window.project
    table = panel.table
    mission = panel.mission()
    n = len(mission.stations)
    assert table.rowCount() == n and table.horizontalHeaderItem(5).text() == "Dwell (s)"
    assert "from bow" in table.horizontalHeaderItem(4).text()  # not georeferenced
    before_time = panel.figures()["mission_time_s"]

    # dwell: the hover time of station 2 becomes 12 s; every later arrival is 7 s later
    arrivals = [_cell(panel, r, 7) for r in range(n)]
    _type_into(qtbot, table, 1, 5, "12")
    qtbot.waitUntil(lambda: _cell(panel, 1, 5) == 12.0, timeout=3000)
    assert [_cell(panel, r, 7) for r in range(2, n)] == pytest.approx([a + 7.0 for a in arrivals[2:]], abs=0.11)
    assert panel.figures()["mission_time_s"] == pytest.approx(before_time + 7.0, abs=0.1)
    assert project.results["plan"]["meta"]["unchecked_legs"] == []

    # heading: typed from the bow, clockwise; stored as the hull-frame angle
    _type_into(qtbot, table, 2, 4, "45")
    qtbot.waitUntil(lambda: _cell(panel, 2, 4) == 45.0, timeout=3000)
    assert panel.mission().stations[2].heading_rad == pytest.approx(math.radians(45.0))  # 45° from bow = 45° from +x
    assert window.viewport.has_layer("plan: sectors")

    # position: x and depth typed; the station moves to free water and its legs are checked
    target = _free_spot(panel, mission.stations[3].position_m, 0.5)
    _type_into(qtbot, table, 3, 1, f"{target[0]:.2f}")
    qtbot.waitUntil(lambda: _cell(panel, 3, 1) == pytest.approx(target[0], abs=0.006), timeout=3000)
    depth = panel.site.site().surface_z_m - target[2]
    _type_into(qtbot, table, 3, 3, f"{depth:.2f}")
    qtbot.waitUntil(lambda: _cell(panel, 3, 3) == pytest.approx(depth, abs=0.006), timeout=3000)
    moved = panel.mission().stations[3]
    assert moved.position_m[2] == pytest.approx(target[2], abs=0.006)
    legs = {leg.from_station: leg for leg in panel.mission().legs}
    assert np.allclose(legs[3].waypoints_m[0], moved.position_m) and np.allclose(legs[2].waypoints_m[-1],
                                                                                 moved.position_m)
    unchecked = project.results["plan"]["meta"]["unchecked_legs"]
    checker = panel._checker()
    for k in (2, 3):  # a new leg is unchecked exactly when it fails the clearance check
        leg = legs[k]
        blocked = not checker.segments_free(leg.waypoints_m[:1], leg.waypoints_m[-1:])[0]
        pair = [panel.mission().stations[k].view, panel.mission().stations[(k + 1) % n].view]
        assert (pair in unchecked) == blocked
    assert table.selected_rows() == {3}  # the edited station stays selected

    # each was one undo step: four Ctrl+Z bring the plan back
    for _ in range(4):
        qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    assert np.allclose(panel.mission().stations[3].position_m, mission.stations[3].position_m)
    assert panel.mission().stations[1].dwell_s == mission.stations[1].dwell_s
    assert panel.figures()["mission_time_s"] == pytest.approx(before_time)

    # into the hull's clearance (an x that puts a station there), or above the water: each
    # refused in one sentence in the status line, the mission and the table as they were
    def too_close(p):
        return (checker.why_not_free(p) or "").startswith(("is inside the mesh", "is 0."))

    row, bad_x = next((r, x) for r, s in enumerate(panel.mission().stations) for x in np.linspace(-6, 6, 97)
                      if too_close([x, s.position_m[1], s.position_m[2]]))
    where = panel.mission().stations[row].position_m.copy()
    edits, shown = len(project.history.edits), table.item(row, 1).text()
    _type_into(qtbot, table, row, 1, f"{bad_x:.3f}")
    qtbot.waitUntil(lambda: panel.last_refusal is not None, timeout=3000)
    message = window.statusBar().currentMessage()
    assert message.startswith(f"Station {row + 1} cannot go to x = ") and message.endswith(".")
    assert "inside the mesh" in message or "closer than the clearance of 0.5 m" in message
    assert len(project.history.edits) == edits and table.item(row, 1).text() == shown
    _type_into(qtbot, table, row, 3, "-1")  # a depth of -1 m: a metre above the surface
    qtbot.waitUntil(lambda: "above the water surface" in window.statusBar().currentMessage(), timeout=3000)
    assert len(project.history.edits) == edits and np.allclose(panel.mission().stations[row].position_m, where)


def test_reorder_insert_and_one_selection_for_table_view_and_map(qtbot, window, panel):
    table = panel.table
    mission = panel.mission()
    n = len(mission.stations)
    views = [s.view for s in mission.stations]

    # the start marker, the arrows (one per leg) and the labels are drawn
    for layer in ("plan: start", "plan: arrows", "plan: labels"):
        assert window.viewport.has_layer(layer), layer
    start = window.viewport.actors["plan: start"].GetMapper().GetInput()
    assert np.allclose(start.GetPoint(0), mission.stations[0].position_m)
    assert window.viewport.actors["plan: arrows"].GetMapper().GetInput().GetNumberOfCells() > 0

    # select_station: the row is selected and the station ringed in the view and on the map
    panel.select_station(4)
    assert table.selected_rows() == {4}
    ring = window.viewport.actors["plan: selected"].GetMapper().GetInput()
    assert ring.GetNumberOfPoints() == 1 and np.allclose(ring.GetPoint(0), mission.stations[4].position_m)
    assert panel.tour_map.rows == {4}

    # Ctrl+Up: station 5 is visited fourth; the selection follows it; one undo step
    table.setFocus()
    qtbot.keyClick(table, QtCore.Qt.Key_Up, QtCore.Qt.ControlModifier)
    assert [s.view for s in panel.mission().stations] == views[:3] + [views[4], views[3]] + views[5:]
    assert table.selected_rows() == {3}
    assert np.allclose(window.viewport.actors["plan: selected"].GetMapper().GetInput().GetPoint(0),
                       mission.stations[4].position_m)
    qtbot.mouseClick(panel.down_button, QtCore.Qt.LeftButton)
    assert [s.view for s in panel.mission().stations] == views and table.selected_rows() == {4}
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    assert [s.view for s in panel.mission().stations] != views

    # Ins: a new station half-way along the leg after the selected one, selected, one undo step
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    legs = {leg.from_station: leg for leg in panel.mission().legs}
    checker = panel._checker()
    row = next(k for k in range(n) if checker.why_not_free(point_along(legs[k].waypoints_m, 0.5)) is None)
    coverage = panel.figures()["coverage_pct"]
    panel.select_station(row)
    table.setFocus()
    qtbot.keyClick(table, QtCore.Qt.Key_Insert)
    assert panel.last_refusal is None
    inserted = panel.mission().stations[row + 1]
    assert len(panel.mission().stations) == n + 1 and table.selected_rows() == {row + 1}
    assert np.allclose(inserted.position_m, point_along(legs[row].waypoints_m, 0.5), atol=1e-3)  # 0.1 mm in the file
    # not the planned view it sits between: what it sees comes from the plan's sonar model, so the
    # coverage is recomputed with it (one more station sees no less)
    assert inserted.view >= panel._planned_views()
    assert str(inserted.view) in window.project.results["plan"]["meta"]["hand_seen"]
    figures = panel.figures()
    assert figures["placed_by_hand"] == 1 and figures["added_by_hand"] == 0
    assert figures["coverage_pct"] >= coverage and "counting 1 station placed by hand" in panel.summary.text()
    assert "Inserted station" in window.statusBar().currentMessage()
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    assert len(panel.mission().stations) == n

    # dragging row 2 onto row 5 (the drop end of the drag: QDrag's own loop needs a real
    # mouse, so the drop events are sent as the drag delivers them)
    views = [s.view for s in panel.mission().stations]
    panel.select_station(1)
    mime = table.model().mimeData([table.model().index(1, c) for c in range(table.columnCount())])
    target = table.visualItemRect(table.item(4, 0)).center()
    for kind in (QtCore.QEvent.DragEnter, QtCore.QEvent.DragMove):
        cls = QtGui.QDragEnterEvent if kind == QtCore.QEvent.DragEnter else QtGui.QDragMoveEvent
        QtWidgets.QApplication.sendEvent(table.viewport(), cls(QtCore.QPointF(target), QtCore.Qt.MoveAction, mime,
                                                               QtCore.Qt.LeftButton, QtCore.Qt.NoModifier))
    drop = QtGui.QDropEvent(QtCore.QPointF(target), QtCore.Qt.MoveAction, mime, QtCore.Qt.LeftButton,
                            QtCore.Qt.NoModifier)
    QtWidgets.QApplication.sendEvent(table.viewport(), drop)
    qtbot.waitUntil(lambda: [s.view for s in panel.mission().stations] != views, timeout=3000)
    assert [s.view for s in panel.mission().stations] == [views[0]] + views[2:5] + [views[1]] + views[5:]
    assert table.rowCount() == len(views) and table.selected_rows() == {4}
    assert all(table.item(r, 1).text() for r in range(table.rowCount()))  # no row cleared by the drag
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    assert [s.view for s in panel.mission().stations] == views

    # a click on a station on the map selects its row
    panel.show_map(True)
    qtbot.waitUntil(panel.tour_map.isVisible, timeout=3000)
    m = panel.tour_map
    px = m.to_pixels(m.station_xy())[n - 1]
    qtbot.mouseClick(m, QtCore.Qt.LeftButton, pos=QtCore.QPoint(int(round(px[0])), int(round(px[1]))))
    assert table.selected_rows() == {n - 1}
    assert m.rows == {n - 1}
    assert m.axis_names() == ("x, starboard (m)", "y, forward (m)")
    assert m.describe(*px).startswith("x ")


def test_georeferenced_headings_are_compass_true_and_the_map_is_east_north(qtbot, window, panel):
    from hullplanner_app.core.document.results import store_site
    from hullplanner_app.core.survey.site import Site

    store_site(window.project, Site(lat_deg=42.36, lon_deg=-71.05, ship_heading_deg=90.0))
    window.project_edited()
    # the heading column is degrees true: typed due north with the bow pointing east, the hull's -x (port)
    assert panel.table.horizontalHeaderItem(4).text() == "Heading (° true)"
    _type_into(qtbot, panel.table, 0, 4, "0")
    qtbot.waitUntil(lambda: _cell(panel, 0, 4) == 0.0, timeout=3000)
    assert math.cos(panel.mission().stations[0].heading_rad) == pytest.approx(-1.0, abs=1e-6)

    # the map: east / north axes, the hull's outline turned with the ship, lat / lon under the cursor
    qtbot.keyClick(window, QtCore.Qt.Key_M, QtCore.Qt.ControlModifier | QtCore.Qt.ShiftModifier)
    m = panel.tour_map
    qtbot.waitUntil(m.isVisible, timeout=3000)
    assert panel.map_button.isChecked()
    assert m.axis_names() == ("East (m)", "North (m)")
    # ship heading east: the bow (+y) points east on the map, so the hull is longer east-west than north-south
    mesh = panel._mesh()
    en = m.plan_xy(mesh.vertices[:, :2])
    assert np.ptp(en[:, 0]) == pytest.approx(np.ptp(mesh.vertices[:, 1]), rel=1e-6)
    image = m.grab().toImage()
    centre = m.to_pixels(en.mean(axis=0, keepdims=True))[0]
    colour = image.pixelColor(int(centre[0]), int(centre[1]))
    assert (colour.red(), colour.green(), colour.blue()) != (0xf4, 0xf6, 0xf9)  # the hull's footprint is painted
    text = m.describe(*centre)
    lat, lon = (float(v) for v in text.split("(")[1].rstrip(")").split(","))
    expected = m.site.origin().east_north_to_lat_lon(m.to_metres(*centre))[0]
    assert text.startswith("E ") and (lat, lon) == pytest.approx(tuple(expected), abs=2e-7)


def test_a_leg_blocked_by_a_move_refuses_export_until_re_planned_in_order(qtbot, window, panel, tmp_path):
    """Typing x to put a station on the far side of the hull: the station is in free water,
    but a straight leg to a neighbour now runs through the hull; it stays unchecked,
    the status line and the summary say so, and the export is refused until Re-plan
    legs routes it round the hull in the visiting order the operator chose."""
    mission = panel.mission()
    n = len(mission.stations)
    checker = panel._checker()
    found = None
    for r in range(n):
        s = mission.stations[r]
        prev, nxt = mission.stations[r - 1].position_m, mission.stations[(r + 1) % n].position_m
        for x in np.linspace(-6, 6, 49):
            p = np.array([x, s.position_m[1], s.position_m[2]])
            if checker.why_not_free(p) is None and not checker.segments_free(np.array([prev, p]),
                                                                               np.array([p, nxt])).all():
                found = (r, x)
                break
        if found:
            break
    assert found is not None, "no station can be moved across the hull"
    r, x = found
    _type_into(qtbot, panel.table, r, 1, f"{x:.2f}")
    qtbot.waitUntil(lambda: bool(window.project.results["plan"]["meta"]["unchecked_legs"]), timeout=3000)
    assert "closer than the clearance: re-plan the legs" in window.statusBar().currentMessage()
    assert "Re-solve the tour" in panel.summary.text() and panel.replan_button.isEnabled()
    assert panel.export_to(tmp_path / "refused.plan", "qgc-plan", wait=True) is None
    assert "re-solve the tour" in window.last_error and not (tmp_path / "refused.plan").exists()

    # Re-plan legs: the blocked legs go round the hull (a worker process), the order stays
    views = [s.view for s in panel.mission().stations]
    qtbot.mouseClick(panel.replan_button, QtCore.Qt.LeftButton)
    assert panel.running
    qtbot.waitUntil(lambda: not panel.running, timeout=60000)
    assert window.project.results["plan"]["meta"]["unchecked_legs"] == []
    replanned = panel.mission()
    assert [s.view for s in replanned.stations] == views
    assert all(checker.polyline_free(leg.waypoints_m) for leg in replanned.legs)
    assert "Re-solve the tour" not in panel.summary.text()
    assert panel.export_to(tmp_path / "mission.json", "hauv", wait=True) is not None


def _free_pick_pixel(window, panel, mesh, standoff_m: float):
    """A pixel over the hull, nearest the middle of the view, whose picked station
    (``standoff_m`` out along the face normal) is in the plan's free water."""
    from hullplanner_app.core.cleaning.cleaning import project_to_pixels
    from hullplanner_app.ui.view.selection import view_projection
    from tests.ui.test_planner_panel import _pick

    m, w, h = view_projection(window.viewport)
    px, visible = project_to_pixels(mesh.vertices[mesh.faces].mean(axis=1), m, w, h)
    checker, eye = panel._checker(), np.array(window.viewport.plotter.camera_position[0])
    for face in np.flatnonzero(visible)[np.argsort(np.linalg.norm(px[visible] - [w / 2, h / 2], axis=1))][:300]:
        pixel = (int(px[face][0]), int(px[face][1]))
        hit, point = _pick(window, *pixel)
        if hit is None or hit < 0:
            continue
        normal = mesh.face_normals()[hit]
        normal = normal if np.dot(normal, eye - point) >= 0 else -normal  # turned to the camera, as the picker does
        if checker.why_not_free(point + standoff_m * normal) is None:
            return pixel, normal, point
    raise AssertionError("no face of the view leaves room for a station")


def test_a_pick_with_one_station_selected_is_visited_right_after_it(qtbot, window, panel, planned):
    mesh = planned[0]
    n = len(panel.mission().stations)
    panel.select_station(2)
    qtbot.mouseClick(panel.add_button, QtCore.Qt.LeftButton)
    assert panel.add_button.isChecked()
    (x, y), normal, point = _free_pick_pixel(window, panel, mesh, 1.5)
    qtbot.mouseClick(window.viewport.plotter, QtCore.Qt.LeftButton, pos=QtCore.QPoint(int(x), int(y)))
    assert panel.last_refusal is None
    mission = panel.mission()
    assert len(mission.stations) == n + 1 and panel.table.selected_rows() == {3}
    # the clearance (0.5 m) + 1 m out along the face normal, right after station 3
    assert np.allclose(mission.stations[3].position_m, point + 1.5 * normal, atol=0.01)
    window.flush_view()
    drawn = window.viewport.actors["plan: stations"].GetMapper().GetInput()
    assert drawn.GetNumberOfPoints() == n + 1 and np.allclose(drawn.GetPoint(3), mission.stations[3].position_m)
    qtbot.keyClick(window.viewport.plotter, QtCore.Qt.Key_Escape)
    assert not panel.add_button.isChecked()


def test_the_map_outline_is_the_area_the_hull_covers_from_above():
    """A 2 m x 1 m plate lying flat (two big triangles) and a ring of thin triangles
    round a 1 m hole: the footprint covers their area from above, the hole filled
    (a hull seen from above has no holes), to a cell or two at the edges."""
    from hullplanner_app.ui.widgets.tour_map import footprint

    xy = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    mask, (x0, y0), cell = footprint(xy, np.array([[0, 1, 2], [0, 2, 3]]), cells=200)
    assert cell == pytest.approx(0.01) and mask.sum() * cell ** 2 == pytest.approx(2.0, rel=0.05)
    assert x0 < 0 and y0 < 0  # a margin round the outline
    angles = np.linspace(0, 2 * np.pi, 65)[:-1]
    inner, outer = 0.5 * np.column_stack([np.cos(angles), np.sin(angles)]), np.column_stack([np.cos(angles),
                                                                                            np.sin(angles)])
    ring = np.vstack([inner, outer])
    k = np.arange(64)
    faces = np.vstack([np.column_stack([k, (k + 1) % 64, 64 + k]), np.column_stack([(k + 1) % 64, 64 + (k + 1) % 64,
                                                                                     64 + k])])
    mask, _, cell = footprint(ring, faces, cells=200)
    assert mask.sum() * cell ** 2 == pytest.approx(np.pi, rel=0.05)  # the whole disc, hole filled
