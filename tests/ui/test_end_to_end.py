"""The whole job on the bundled sample survey, as an operator does it, then the same job
headless through the CLI, which must end in the same mission.

GUI: open, threshold, lasso-crop, label components with the lasso, mesh, move the
weight sliders, plan, export the planned mission, edit a waypoint, re-solve, export the
HAUV mission and the QGroundControl .plan, save, close, reopen: everything as it was.
A screenshot of each step is kept as a test artefact in ``test-artefacts/end-to-end``
(or ``$HULLPLANNER_ARTEFACTS``).

CLI: from the project as it stood after the hand work (cropping and labels cannot be
typed), `hullplanner mesh`, `uncertainty` (the slider values) and `plan` (the panel's
settings and seed); its mission equals the one the GUI planned, station for station
and waypoint for waypoint; only the creation time differs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PySide6 import QtCore

from hullplanner_app.core.cleaning.cleaning import polygon_mask
from hullplanner_app.core.mission.mission import Mission
from hullplanner_app.ui.view.selection import view_projection
from tests.ui.conftest import SAMPLE, open_and_wait
from tests.ui.test_cleaning_meshing import _draw_lasso

pytestmark = [pytest.mark.gui, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def artefacts():
    folder = Path(os.environ.get("HULLPLANNER_ARTEFACTS") or ROOT / "test-artefacts") / "end-to-end"
    folder.mkdir(parents=True, exist_ok=True)
    for old in [*folder.glob("*.png"), *folder.glob("*.json")]:
        old.unlink()
    return folder


def _shot(qtbot, window, folder: Path, name: str) -> None:
    window.viewport.plotter.render()
    qtbot.wait(50)
    assert window.grab().save(str(folder / f"{name}.png")), name


def _polygon(plotter, fractions):
    w, h = plotter.width(), plotter.height()
    return np.array([[fx * w, fy * h] for fx, fy in fractions]).round()


def _mission_doc(path: Path) -> dict:
    doc = json.loads(Path(path).read_text())
    doc["provenance"].pop("created_utc")
    return doc


def _cli(*args) -> dict:
    done = subprocess.run([sys.executable, "-m", "hullplanner_app", *map(str, args), "--json"], capture_output=True,
                          text=True, timeout=900, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_the_whole_job_in_the_gui_then_headless_gives_the_same_mission(qtbot, window, tmp_path, artefacts):
    from hullplanner_app.core.document.project import Project
    from hullplanner_app.ui.main_window import MainWindow

    window.quiet = True  # an error fails the test through last_error instead of a dialog nobody answers
    # -- open -------------------------------------------------------------------------------
    open_and_wait(qtbot, window, SAMPLE)
    project = window.project
    n = len(project.cloud)
    assert window.step_states["survey"].status == "done" and window.step_states["mesh"].status == "waiting"
    _shot(qtbot, window, artefacts, "01-open")

    # -- clean: threshold, the filters, then a lasso that keeps the stern and drops the water round it ----------
    window.show_step("clean")
    cleaning = window.cleaning_panel
    cleaning.threshold.setValue(45)
    qtbot.mouseClick(cleaning.threshold_button, QtCore.Qt.LeftButton)
    assert project.history.edits[-1].kind == "threshold" and int(project.layers["keep"].sum()) < n
    qtbot.mouseClick(cleaning.auto_button, QtCore.Qt.LeftButton)  # second returns, isolated points, outliers
    qtbot.waitUntil(lambda: not cleaning.running, timeout=120000)  # on a worker thread
    assert len(project.history.edits) >= 3
    after_threshold = int(project.layers["keep"].sum())
    plotter = window.viewport.plotter
    cleaning.keep_inside.setChecked(True)
    qtbot.mouseClick(cleaning.lasso_button, QtCore.Qt.LeftButton)
    crop = _polygon(plotter, [(0.15, 0.1), (0.85, 0.1), (0.9, 0.9), (0.1, 0.9)])
    m, vw, vh = view_projection(window.viewport)
    outside = ~polygon_mask(project.cloud.points, m, vw, vh, crop) & project.layers["keep"]
    assert outside.sum() > 0
    _draw_lasso(qtbot, plotter, crop)
    assert project.history.edits[-1].kind == "lasso"
    assert int(project.layers["keep"].sum()) == after_threshold - int(outside.sum())
    qtbot.keyClick(plotter, QtCore.Qt.Key_Escape)
    assert window.step_states["clean"].status == "done"
    _shot(qtbot, window, artefacts, "02-cleaned")

    # -- components: everything kept is hull, the middle of the view the rudder ------------------
    window.show_step("components")
    qtbot.waitUntil(lambda: window.survey_panel.colour_by.currentData() == "component", timeout=5000)
    comps = window.components_panel
    for name, fractions in (("hull", [(0.02, 0.02), (0.98, 0.02), (0.98, 0.98), (0.02, 0.98)]),
                            ("rudder", [(0.42, 0.35), (0.58, 0.35), (0.58, 0.65), (0.42, 0.65)])):
        comps.list.setCurrentRow(next(i for i in range(comps.list.count())
                                      if comps.list.item(i).text().startswith(name)))
        if not comps.lasso_button.isChecked():
            qtbot.mouseClick(comps.lasso_button, QtCore.Qt.LeftButton)
        polygon = _polygon(plotter, fractions)
        m, vw, vh = view_projection(window.viewport)
        inside = polygon_mask(project.cloud.points, m, vw, vh, polygon) & project.layers["keep"]
        _draw_lasso(qtbot, plotter, polygon)
        assert inside.sum() > 100 and (project.layers["component"][inside] == (0 if name == "hull" else 3)).all()
    qtbot.keyClick(plotter, QtCore.Qt.Key_Escape)
    labels = project.layers["component"][project.layers["keep"]]
    assert set(np.unique(labels[labels >= 0])) == {0, 3}
    assert window.step_states["components"].status == "done" and window.step_states["mesh"].status == "ready"
    handwork = tmp_path / "handwork.hullproj"
    project.snapshot(copy_arrays=True).write(handwork)  # where the headless job starts from
    _shot(qtbot, window, artefacts, "03-components")

    # -- mesh ---------------------------------------------------------------------------------------
    window.show_step("mesh")
    meshing = window.meshing_panel
    meshing.simplify.setValue(0.25)  # a setting of the operator's own: kept with the mesh, repeated by the CLI
    qtbot.mouseClick(meshing.run_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: not meshing.running and window.settled, timeout=900000)
    assert window.last_error is None, window.last_error
    final = project.meshes["final mesh"]
    assert project.results["meshing"]["meta"]["report"]["final"]["pieces"] == 1
    assert window.viewport.has_layer("final mesh")
    assert "Final mesh" in meshing.report.text() and "Against the truth" in meshing.report.text()
    assert window.step_states["mesh"].status == "done"
    _shot(qtbot, window, artefacts, "04-mesh")

    # -- uncertainty: move the two weight sliders ----------------------------------------------------
    window.show_step("uncertainty")
    unc = window.uncertainty_panel
    unc.w_space.slider.setValue(unc.w_space.slider.value() + 8)  # 80 steps over four decades: x 2.5
    unc.w_normal.slider.setValue(unc.w_normal.slider.value() - 6)  # x 0.5
    w_space, w_normal = unc.w_space.value(), unc.w_normal.value()
    assert w_space > 1.0 and w_normal < 1.0

    def variance_ready():
        meta = project.results.get("uncertainty", {}).get("meta", {})
        return (not unc.running and meta.get("settings", {}).get("w_space") == w_space
                and meta.get("settings", {}).get("w_normal") == w_normal)

    if not unc.running and not variance_ready():
        unc.compute()
    qtbot.waitUntil(variance_ready, timeout=300000)
    gp = dict(project.results["uncertainty"]["meta"]["settings"])
    variance = project.results["uncertainty"]["arrays"]["variance"].copy()
    assert len(variance) == len(final.vertices) and window.step_states["uncertainty"].status == "done"
    _shot(qtbot, window, artefacts, "05-uncertainty")

    # -- plan ------------------------------------------------------------------------------------------
    window.show_step("plan")
    planner = window.planner_panel
    planner.set_rule("uncertainty")
    planner.set_stop("views", 10)
    planner.seed.setValue(3)
    qtbot.keyClick(window, QtCore.Qt.Key_P, QtCore.Qt.ControlModifier)
    assert planner.running
    qtbot.waitUntil(lambda: not planner.running, timeout=600000)
    assert window.last_error is None, window.last_error
    assert planner.table.rowCount() == 10
    plan_settings = dict(project.results["plan"]["meta"]["settings"])
    planned = artefacts / "gui-planned.json"  # kept with the screenshots, beside the CLI's
    assert planner.export_to(planned, "hauv", wait=True) is not None
    _shot(qtbot, window, artefacts, "06-plan")

    # -- edit a waypoint, re-solve, export the HAUV mission and the .plan ------------------------------------
    planner.table.setFocus()
    planner.table.selectRow(4)
    qtbot.keyClick(planner.table, QtCore.Qt.Key_Delete)
    assert planner.table.rowCount() == 9
    assert window.step_states["export"].status == "stale"  # the plan changed after it was exported
    qtbot.mouseClick(planner.resolve_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: not planner.running, timeout=300000)
    assert project.results["plan"]["meta"]["unchecked_legs"] == []
    hauv = tmp_path / "mission.json"
    assert planner.export_to(hauv, "hauv", wait=True) is not None
    planner.site.origin_lat.setText("42.3601")
    planner.site.origin_lon.setText("-71.05")
    planner.site.ship_heading.setText("90")
    assert planner.export_to(tmp_path / "mission.plan", "qgc-plan", wait=True) is not None
    geo = tmp_path / "mission-geo.json"  # the origin typed for the .plan is the project's from now on
    assert planner.export_to(geo, "hauv", wait=True) is not None and Mission.read(geo).origin.lat_deg == 42.3601
    assert len(Mission.read(hauv).stations) == 9
    assert json.loads((tmp_path / "mission.plan").read_text())["fileType"] == "Plan"
    assert [s.status for s in window.step_states.values()] == ["done"] * 7
    _shot(qtbot, window, artefacts, "07-edited-and-exported")

    # -- save, close, reopen: everything as it was ---------------------------------------------------------
    saved = tmp_path / "job.hullproj"
    assert window._save_to(saved, wait=True)
    before = {"keep": project.layers["keep"].copy(), "component": project.layers["component"].copy(),
              "edits": [(e.kind, e.label) for e in project.history.edits], "mission": hauv.read_text(),
              "states": {k: v.status for k, v in window.step_states.items()}}
    window.close()
    again = MainWindow()
    again.quiet = True
    again.show()
    qtbot.waitExposed(again)
    try:
        open_and_wait(qtbot, again, saved)
        p = again.project
        assert np.array_equal(p.layers["keep"], before["keep"])
        assert np.array_equal(p.layers["component"], before["component"])
        assert [(e.kind, e.label) for e in p.history.edits] == before["edits"]
        assert np.array_equal(p.meshes["final mesh"].faces, final.faces)
        assert np.array_equal(p.results["uncertainty"]["arrays"]["variance"], variance)
        assert {k: v.status for k, v in again.step_states.items()} == before["states"]
        assert again.planner_panel.table.rowCount() == 9
        assert again.planner_panel.site.origin_lat.text() == "42.3601"  # the georeference came back with the job
        # the Meshing panel shows the settings the mesh was made with, so Mesh repeats it
        assert again.meshing_panel.simplify.value() == 0.25
        assert again.meshing_panel.settings().to_dict() == p.results["meshing"]["meta"]["settings"]
        assert again.planner_panel.export_to(tmp_path / "again.json", "hauv", wait=True) is not None
        assert _mission_doc(tmp_path / "again.json") == _mission_doc(geo)
        _shot(qtbot, again, artefacts, "08-reopened")
    finally:
        again.project.dirty = False
        again.close()

    # -- the same job headless ---------------------------------------------------------------------------------
    meshed = _cli("mesh", handwork, "-o", tmp_path / "cli-mesh.hullproj", "--triangles-per-point", "0.25")
    assert meshed["triangles"] == final.n_triangles
    _cli("uncertainty", tmp_path / "cli-mesh.hullproj", "-o", tmp_path / "cli-unc.hullproj",
         "--w-space", repr(gp["w_space"]), "--w-normal", repr(gp["w_normal"]), "--sigma-f", repr(gp["sf"]),
         "--sigma-n", repr(gp["sn"]), "--k", str(gp["k"]))
    assert np.array_equal(Project.load(tmp_path / "cli-unc.hullproj").results["uncertainty"]["arrays"]["variance"],
                          variance)
    _cli("plan", tmp_path / "cli-unc.hullproj", "-o", artefacts / "cli-mission.json", "--method",
         plan_settings["rule"], "--views", str(plan_settings["n_views"]), "--seed", str(plan_settings["seed"]),
         "--redundancy", str(plan_settings["redundancy"]), "--clearance", repr(plan_settings["clearance_m"]),
         "--range", f"{plan_settings['min_range_m']!r},{plan_settings['max_range_m']!r}",
         "--scan-s", repr(plan_settings["scan_s"]), "--speed", repr(plan_settings["speed_m_s"]),
         "--alpha", repr(plan_settings["alpha"]))
    assert _mission_doc(artefacts / "cli-mission.json") == _mission_doc(planned)
