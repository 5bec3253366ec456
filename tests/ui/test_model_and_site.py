"""A hull model from CAD as the model, the water levels and the georeference, in
the GUI: open an open stern (no deck, no forward cut), plan on it by the coverage
rule without meshing anything, with the surface, seafloor and origin set in the
Planner; the table reads compass headings and depths; the project keeps all of
it, and an export from the saved project needs no retyping."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PySide6 import QtCore, QtWidgets

from tests.ui.conftest import open_and_wait

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def sterns(tmp_path_factory):
    from hullplanner_app.core.io.fileio import write_mesh
    from tests.core.planning_fixtures import open_stern

    opened, closed = open_stern()
    path = tmp_path_factory.mktemp("model") / "open_stern.stl"
    write_mesh(path, opened)
    return path, opened, closed


def _type(qtbot, widget, text):
    widget.setFocus()
    widget.selectAll()
    qtbot.keyClicks(widget, text)
    qtbot.keyClick(widget, QtCore.Qt.Key_Return)


def _spin(qtbot, box, text):
    box.setFocus()
    box.lineEdit().selectAll()
    qtbot.keyClicks(box.lineEdit(), text)
    qtbot.keyClick(box, QtCore.Qt.Key_Return)


def test_an_opened_model_is_planned_on_without_meshing(qtbot, window, sterns, monkeypatch):
    path, opened, _ = sterns
    open_and_wait(qtbot, window, path)
    project = window.project
    assert project.cloud is None and project.meshes["final mesh"].n_triangles == opened.n_triangles
    mesh_tip = window.step_buttons["mesh"].toolTip()
    assert "done" in mesh_tip and "Model imported from open_stern.stl" in mesh_tip
    # no survey: the uncertainty cannot be computed, and both panels say why
    unc = window.uncertainty_panel
    assert not unc.compute_button.isEnabled() and "only the model" in unc.compute_button.toolTip()
    assert "only the model" in window.step_buttons["uncertainty"].toolTip()
    panel = window.planner_panel
    item = panel.rule.model().item(panel.rule.findData("uncertainty"))
    assert not item.isEnabled() and "only the model" in item.toolTip()
    assert panel.rule.currentData() == "coverage" and "only the model" in panel.variance_note.text()

    # meshing a survey later would replace the model: the operator is asked first
    asked = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "question",
                        lambda *a, **k: asked.append(a[2]) or QtWidgets.QMessageBox.Cancel)
    assert not window.meshing_panel._may_replace_model()
    assert asked and "open_stern.stl" in asked[0]


@pytest.mark.slow
def test_plan_on_an_open_stern_with_levels_and_georeference_then_export_from_the_saved_project(
        qtbot, window, sterns, tmp_path):
    from hullplanner_app.cli import main
    from hullplanner_app.core.mission.export import read_qgc_wpl
    from hullplanner_app.core.document.project import Project
    from hullplanner_app.core.document.results import site_of
    from hullplanner_app.core.planning.solids import Solids

    path, opened, closed = sterns
    window.quiet = True
    open_and_wait(qtbot, window, path)
    window.docks["planner"].raise_()
    panel = window.planner_panel
    # before any georeference the heading column is from the bow
    assert panel.table.horizontalHeaderItem(4).text() == "Heading (° from bow, clockwise)"
    _spin(qtbot, panel.site.surface_z, "0.3")  # a surface above the deck's cut: no station in the top 0.8 m
    _spin(qtbot, panel.site.seafloor_z, "-6")
    _type(qtbot, panel.site.origin_lat, "42.3601")
    _type(qtbot, panel.site.origin_lon, "-71.05")
    _type(qtbot, panel.site.ship_heading, "30")
    site = site_of(window.project)
    assert (site.surface_z_m, site.seafloor_z_m, site.lat_deg, site.ship_heading_deg) == (0.3, -6.0, 42.3601, 30.0)
    assert panel.site.origin_depth.text().startswith("0.3 m") and "42.36" in panel.site.label.text()
    panel.set_rule("coverage")
    panel.set_stop("views", 5)
    panel.redundancy.setValue(1)
    qtbot.keyClick(window, QtCore.Qt.Key_P, QtCore.Qt.ControlModifier)
    qtbot.waitUntil(lambda: not panel.running, timeout=240000)
    assert window.last_error is None, window.last_error
    assert window.step_states["plan"].status == "done"
    mission = panel.mission()
    xyz = np.array([s.position_m for s in mission.stations])
    assert len(xyz) == 5
    # the views keep below the surface and above the seafloor, with half a metre each, and out of the hull
    assert xyz[:, 2].max() <= 0.3 - 0.5 + 1e-9 and xyz[:, 2].min() >= -6 + 0.5 - 1e-9
    assert not Solids(closed.vertices, closed.faces).inside(xyz).any()
    legs = np.vstack([np.linspace(a, b, 20) for leg in mission.legs for a, b in zip(leg.waypoints_m[:-1],
                                                                                      leg.waypoints_m[1:])])
    assert not Solids(closed.vertices, closed.faces).inside(legs).any()
    # the table: depth below the surface, compass heading (true: the ship heads 30 degrees)
    assert panel.table.horizontalHeaderItem(3).text() == "Depth (m)"
    assert panel.table.horizontalHeaderItem(4).text() == "Heading (° true)"
    for r, s in enumerate(mission.stations):
        assert float(panel.table.item(r, 3).text()) == pytest.approx(0.3 - s.position_m[2], abs=0.006)
        compass = (30.0 + 90.0 - math.degrees(s.heading_rad)) % 360
        shown = float(panel.table.item(r, 4).text())
        assert min(abs(shown - compass), 360 - abs(shown - compass)) < 0.06

    # saved, reopened: the fields fill from the project; the CLI exports it without --origin
    saved = window.project.save(tmp_path / "job.hullproj")
    window.new_project()
    assert panel.site.origin_lat.text() == "" and panel.site.surface_z.value() == 0.0
    open_and_wait(qtbot, window, saved)
    assert panel.site.origin_lat.text() == "42.3601" and panel.site.ship_heading.text() == "30"
    assert panel.site.surface_z.value() == pytest.approx(0.3) and panel.site.seafloor_z.value() == pytest.approx(-6.0)
    assert window.step_states["plan"].status == "done"
    assert main(["export", str(saved), "--format", "qgc-wpl", "-o", str(tmp_path / "m.waypoints")]) == 0
    home, items = read_qgc_wpl(tmp_path / "m.waypoints")
    assert home.params[4:6] == (42.3601, -71.05)
    first = items[0]
    assert first.params[3] == pytest.approx((30.0 + 90.0 - math.degrees(mission.stations[0].heading_rad)) % 360,
                                            abs=1e-4)
    assert -first.params[6] == pytest.approx(0.3 - mission.stations[0].position_m[2], abs=1e-4)  # altitude = -depth
    # the GUI's export uses the stored origin too, and the HAUV file carries it with the levels
    figures = panel.export_to(tmp_path / "m.json", "hauv", wait=True)
    assert figures is not None and figures["georeferenced"]
    doc = json.loads((tmp_path / "m.json").read_text())
    frame = doc["hull_frame"]
    assert frame["origin"] == {"lat_deg": 42.3601, "lon_deg": -71.05, "depth_m": 0.3}
    assert (frame["ship_heading_deg"], frame["waterline_z_m"], frame["seafloor_z_m"]) == (30.0, 0.3, -6.0)
    assert Project.load(saved).results["site"]["meta"]["lat_deg"] == 42.3601
