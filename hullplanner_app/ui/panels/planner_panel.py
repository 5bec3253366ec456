"""The Planner panel: plan the inspection on the final mesh, edit the waypoints, export the mission.

Planning (roadmap, view selection, collision-free tour) runs core/planning/planner.py
``plan_job`` in a worker process (OMPL and open3d hold the GIL), with progress
and Cancel, as the Meshing panel does. The result is stored as
the project's plan (core/document/results.py): meta {"settings", "figures", "mission",
"unchecked_legs"} and arrays {"candidate_views", "seen_indptr", "seen_indices",
"inspectable"}; it is saved with the project. Waypoint edits (ui/panels/waypoint_edits.py: a position, depth,
heading or hover time typed in the table, move up / down or drag in the visiting
order, insert at a leg's middle, delete, add by picking on the mesh, re-solve the
tour; core/planning/plan_edit.py) replace the meta's mission as one undoable edit
each (Project.replace_result_meta), so Ctrl+Z / Ctrl+Shift+Z in the window's Edit
menu undo and redo them. Each is checked against the plan's clearance: a station
in the clearance (or inside the hull, above the water) is refused with one
sentence in the status line, and a new straight leg that passes too close stays
unchecked until Re-plan legs (RRT round the hull, the order kept) or Re-solve
tour; the panel says so and will not export such a mission. What a station placed,
moved or turned by hand sees is worked out with the plan's sonar model (meta
"hand_seen"), so the coverage follows the edits. One selection serves the table, the 3-D view (plan_layers.py's
``plan: selected``) and the Tour map dock (ui/widgets/tour_map.py);
``select_station(i)`` is how a click on a station elsewhere selects it.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
from matplotlib.figure import Figure
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document import results
from hullplanner_app.core.document.results import FINAL_MESH as FINAL
from hullplanner_app.core.document.results import PLAN, inputs_for, record_export, site_of, store_plan
from hullplanner_app.core.mission.report import plot_evaluation
from hullplanner_app.core.planning.plan_edit import coverage_pct, stored_hand_seen
from hullplanner_app.core.survey.site import Site
from hullplanner_app.ui.export_work import write_export
from hullplanner_app.ui.jobs import JobControls, JobPanel, JobRunner
from hullplanner_app.ui.panels.waypoint_edits import WaypointEdits
from hullplanner_app.ui.view.plan_layers import draw_plan
from hullplanner_app.ui.view.surface_pick import SurfacePicker
from hullplanner_app.ui.widgets.site_fields import SiteFields
from hullplanner_app.ui.widgets.spin import dspin, ispin
from hullplanner_app.ui.widgets.tips import label_rows
from hullplanner_app.ui.widgets.waypoint_table import WaypointTable

# what the rules need and what a planner calls them
RULE_LABELS = {
    "uncertainty": "Uncertainty (most expected variance reduction)",
    "cost-aware": "Cost-aware (reduction per second of mission)",
    "coverage": "Coverage (most unseen area)",
    "random": "Random (a baseline)",
}
NEEDS_VARIANCE = ("uncertainty", "cost-aware")
STOPS = (("views", "Number of views"), ("budget", "Mission time budget"), ("gain", "Minimum gain"))
EXPORT_FORMATS = (("hauv", "HAUV mission (.json)", ".json"), ("qgc-plan", "QGroundControl plan (.plan)", ".plan"),
                  ("qgc-wpl", "QGC WPL 110 waypoints (.waypoints)", ".waypoints"), ("csv", "CSV table (.csv)", ".csv"),
                  ("html", "Mission report (.html)", ".html"))


class PlannerPanel(WaypointEdits, JobPanel):
    """Parameters, Plan / Cancel, the waypoint table with edits, the summary, the plots, Export."""

    def __init__(self, window):
        super().__init__(window, "planning")
        from hullplanner_app.core.planning.planner import PlanSettings

        self._settings_shown = None  # (project, settings) of the plan whose settings the form took
        self.last_refusal: str | None = None  # the sentence of the last waypoint edit refused
        self._mission_of = None  # (the stored mission document, its Mission): a refresh asks several times
        self.picker = SurfacePicker(window.viewport, FINAL, self._mesh, self.add_station_at,
                                    lambda sentence: window.statusBar().showMessage(sentence, 4000), self)
        self.picker.active_changed.connect(lambda on: None if on else self.set_picking(False))
        d = PlanSettings(n_views=20)  # the published defaults (a stop must be given)
        layout = QtWidgets.QVBoxLayout(self)

        # -- parameters ---------------------------------------------------------
        group = QtWidgets.QGroupBox("Plan")
        outer = QtWidgets.QVBoxLayout(group)
        form = QtWidgets.QFormLayout()
        outer.addLayout(form)
        self.rule = QtWidgets.QComboBox()
        for key, label in RULE_LABELS.items():
            self.rule.addItem(label, key)
        self.rule.setToolTip("How the next view is chosen: the uncertainty rules go where the surface estimate is "
                             "least certain (they need the Uncertainty step); coverage goes where nothing has been "
                             "seen yet; random is the baseline to compare against")
        form.addRow("Rule", self.rule)
        self.alpha = dspin(d.alpha, 0.01, 10.0, 0.05, 2, "", "Uncertainty rule: a face seen v times keeps "
                            "exp(-v/alpha) of its value (alpha in views, like v); small alpha: one look is enough, "
                            "large: look again")
        self.fit_alpha = QtWidgets.QCheckBox("Fit to the GP")
        self.fit_alpha.setToolTip("Fit alpha against the GP's exact reductions on this mesh, as published "
                                  "(slow: many GP runs; needs the kept survey points)")
        self.fit_alpha.toggled.connect(lambda on: self.alpha.setEnabled(not on))
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.alpha)
        row.addWidget(self.fit_alpha)
        self.alpha_label = QtWidgets.QLabel("Alpha (views)")
        form.addRow(self.alpha_label, row)
        self.rule.currentIndexChanged.connect(self._rule_changed)
        self.variance_note = QtWidgets.QLabel("")
        self.variance_note.setWordWrap(True)
        self.variance_note.setStyleSheet("color: #b07000")
        self.stop = QtWidgets.QComboBox()
        for key, label in STOPS:
            self.stop.addItem(label, key)
        self.stop.setToolTip("When to stop adding views: after a number of them, before the mission would take "
                             "longer than a budget, or when the next view would add less than a fraction of the "
                             "first view's gain")
        self.n_views = ispin(20, 1, 5000, "Stations to visit")
        self.budget = dspin(600.0, 10.0, 100000.0, 30.0, 0, " s",
                             "Longest mission: scan time at every station plus the transit at the set speed")
        self.min_gain = dspin(0.01, 0.0001, 1.0, 0.005, 4, "",
                               "Stop when a view would add less than this fraction of what the first view added")
        self.stop_value = QtWidgets.QStackedWidget()
        for box in (self.n_views, self.budget, self.min_gain):
            self.stop_value.addWidget(box)
        self.stop.currentIndexChanged.connect(self.stop_value.setCurrentIndex)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.stop)
        row.addWidget(self.stop_value)
        form.addRow("Stop", row)
        self.redundancy = ispin(d.redundancy, 1, 20, "Candidate views are sampled until every part of the hull is "
                                 "seen by this many of them, so the rule has alternatives to choose from",
                                 " views/face")
        form.addRow("Redundancy", self.redundancy)
        self.clearance = dspin(d.clearance_m, 0.1, 10.0, 0.1, 2, " m",
                                "Closest the vehicle may come to the hull, at stations and on every leg")
        form.addRow("Clearance", self.clearance)
        self.site = SiteFields(lambda: self.project, d.surface_z_m, self)
        self.site.stored.connect(self.window.project_edited)
        form.addRow("Water surface z", self.site.surface_z)
        form.addRow("Seafloor z", self.site.seafloor_z)
        self.min_range = dspin(d.min_range_m, 0.0, 50.0, 0.25, 2, " m", "Nearest range at which the sonar images "
                                "the hull well")
        self.max_range = dspin(d.max_range_m, 0.5, 100.0, 0.25, 2, " m", "Farthest range at which the sonar images "
                                "the hull well")
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.min_range)
        row.addWidget(QtWidgets.QLabel("to"))
        row.addWidget(self.max_range)
        form.addRow("Range window", row)
        self.scan = dspin(d.scan_s, 0.0, 600.0, 1.0, 1, " s", "Hover time at each station while the sonar sweeps "
                           "its pitch range (no data are taken while moving)")
        form.addRow("Scan time", self.scan)
        self.speed = dspin(d.speed_m_s, 0.01, 5.0, 0.05, 2, " m/s", "Transit speed between stations")
        form.addRow("Speed", self.speed)
        self.seed = ispin(d.seed, 0, 2**31 - 1, "Seed of the random sampling: the same seed gives the same plan")
        form.addRow("Seed", self.seed)
        self._restore_vehicle()
        outer.addWidget(self.variance_note)
        layout.addWidget(group)

        self.add_job_controls(layout, "Plan (Ctrl+P)", "Sample candidate views, choose stations by the rule and plan "
                              "a collision-free tour over them (runs in the background)", self.run)
        self.plan_button = self.run_button
        self.jobs.ended.connect(self.refresh)  # the edit buttons follow the plan again
        # a window-wide shortcut: it works whichever panel is in front (run() brings this one forward)
        shortcut = QtGui.QShortcut(QtGui.QKeySequence("Ctrl+P"), window)
        shortcut.activated.connect(self.run)

        row = QtWidgets.QHBoxLayout()
        self.show_candidates = QtWidgets.QCheckBox("Candidate views")
        self.show_candidates.setChecked(True)
        self.show_candidates.setToolTip("Every feasible view the rule could choose from, drawn faint")
        self.show_seen = QtWidgets.QCheckBox("Faces seen")
        self.show_seen.setToolTip("Colour the hull the chosen stations see (the selected rows only, when any)")
        for box in (self.show_candidates, self.show_seen):
            box.toggled.connect(lambda *_: self.draw())
            row.addWidget(box)
        layout.addLayout(row)

        # -- waypoints ----------------------------------------------------------
        group = QtWidgets.QGroupBox("Waypoints")
        g = QtWidgets.QVBoxLayout(group)
        self.table = WaypointTable()
        self.table.itemSelectionChanged.connect(self._selection_changed)
        self.table.edited.connect(self.edit_station, QtCore.Qt.QueuedConnection)  # after the editor has closed
        self.table.dropped.connect(self.move_station, QtCore.Qt.QueuedConnection)  # after the drag has ended
        g.addWidget(self.table)
        for keys, slot in ((QtGui.QKeySequence.StandardKey.Delete, self.delete_selected),
                           ("Ctrl+Up", lambda: self.move_selected(-1)), ("Ctrl+Down", lambda: self.move_selected(1)),
                           ("Ins", self.insert_selected)):
            shortcut = QtGui.QShortcut(QtGui.QKeySequence(keys), self.table)
            shortcut.setContext(QtCore.Qt.WidgetWithChildrenShortcut)
            shortcut.activated.connect(slot)
        self.up_button = QtWidgets.QPushButton("Up")
        self.up_button.setToolTip("Visit the selected station one place earlier (Ctrl+Up); its legs become "
                                  "straight ones, checked against the clearance")
        self.up_button.clicked.connect(lambda: self.move_selected(-1))
        self.down_button = QtWidgets.QPushButton("Down")
        self.down_button.setToolTip("Visit the selected station one place later (Ctrl+Down)")
        self.down_button.clicked.connect(lambda: self.move_selected(1))
        self.insert_button = QtWidgets.QPushButton("Insert")
        self.insert_button.setToolTip("A new station half-way along the leg after the selected one (Ins), "
                                      "looking the same way; type its position, or add by picking instead")
        self.insert_button.clicked.connect(self.insert_selected)
        self.map_button = QtWidgets.QPushButton("Map")
        self.map_button.setCheckable(True)
        self.map_button.setToolTip("The tour from above, with the hull's outline, in east/north metres when the "
                                   "project is georeferenced (Ctrl+Shift+M)")
        self.map_button.toggled.connect(self.show_map)
        self.delete_button = QtWidgets.QPushButton("Delete")
        self.delete_button.setToolTip("Drop the selected stations (Del); their neighbours are joined straight, "
                                      "checked against the clearance")
        self.delete_button.clicked.connect(self.delete_selected)
        self.add_button = QtWidgets.QPushButton("Add by picking")
        self.add_button.setCheckable(True)
        self.add_button.setToolTip("Click the hull in the 3-D view: a station is placed the clearance plus 1 m out "
                                   "along the surface normal, looking at the point, after the selected station "
                                   "(else where the tour grows least); Esc to stop")
        self.add_button.toggled.connect(self.set_picking)
        self.resolve_button = QtWidgets.QPushButton("Re-solve tour")
        self.resolve_button.setToolTip("Plan the shortest collision-free tour over the stations as they are now "
                                       "(the visiting order may change)")
        self.resolve_button.clicked.connect(self.resolve)
        self.replan_button = QtWidgets.QPushButton("Re-plan legs")
        self.replan_button.setToolTip("Plan the legs that pass too close to the hull around it, keeping the "
                                      "visiting order as it is (runs in the background)")
        self.replan_button.clicked.connect(self.replan_legs)
        grid = QtWidgets.QGridLayout()  # three to a row: the panel keeps its narrowest width
        buttons = (self.up_button, self.down_button, self.insert_button, self.delete_button, self.add_button,
                   self.map_button, self.replan_button, self.resolve_button)
        for k, b in enumerate(buttons):
            grid.addWidget(b, k // 3, k % 3)
        g.addLayout(grid)
        layout.addWidget(group)
        self._build_map(window)

        # -- summary and plots ---------------------------------------------------
        self.summary = QtWidgets.QLabel("")
        self.summary.setWordWrap(True)
        self.summary.setTextInteractionFlags(QtCore.Qt.TextBrowserInteraction)  # "Show in view" is a link
        self.summary.linkActivated.connect(lambda link: self.window.show_unseeable() if link == "#unseeable" else None)
        layout.addWidget(self.summary)
        self.figure = Figure(figsize=(3.4, 3.2), dpi=90, tight_layout=True)
        self.canvas = FigureCanvasQTAgg(self.figure)
        self.canvas.setMinimumHeight(260)
        self.canvas.setToolTip("Evaluation: expected reduction and coverage against mission time, every rule")
        layout.addWidget(self.canvas)
        self.compare_button = QtWidgets.QPushButton("Compare the rules")
        self.compare_button.setToolTip("Plan by every rule (coverage, uncertainty, random, cost-aware) up to the "
                                       "mission-time budget and draw how fast each reduces the uncertainty and "
                                       "covers the hull, as `hullplanner evaluate` does; kept with the project. "
                                       "Takes minutes on a full survey")
        self.compare_button.clicked.connect(self.compare)
        layout.addWidget(self.compare_button)

        # -- export ----------------------------------------------------------------
        group = QtWidgets.QGroupBox("Export")
        form = QtWidgets.QFormLayout(group)
        self.export_format = QtWidgets.QComboBox()
        for key, label, _ in EXPORT_FORMATS:
            self.export_format.addItem(label, key)
        self.export_format.setToolTip("HAUV: HullPlanner's mission file; QGroundControl plan / WPL for ArduSub "
                                      "(need the origin); CSV for anything else; the report to hand on")
        form.addRow("Format", self.export_format)
        for edit, label, _tip in self.site.georeference_rows:
            form.addRow(label, edit)
        form.addRow(self.site.label)
        self.export_button = QtWidgets.QPushButton("Export…")
        self.export_button.setToolTip("Write the mission in the chosen format")
        self.export_button.clicked.connect(self.export_dialog)
        form.addRow(self.export_button)
        self.export_jobs = JobRunner(self, "export")  # beside planning: an export may run while a plan does
        self.export_jobs.failed.connect(self.window.show_error)
        self.export_controls = JobControls(self.export_jobs, None, parent=self)
        self.export_controls.status.setOpenExternalLinks(True)  # "Open the report" after an HTML export
        form.addRow(self.export_controls)
        layout.addWidget(group)
        layout.addStretch(1)
        for combo in self.findChildren(QtWidgets.QComboBox):  # long labels must not widen the dock
            combo.setSizeAdjustPolicy(QtWidgets.QComboBox.AdjustToMinimumContentsLengthWithIcon)
            combo.setMinimumContentsLength(12)
        for row_form in self.findChildren(QtWidgets.QFormLayout):  # a row's label explains it as its field does
            label_rows(row_form)
        self._rule_changed()
        self.refresh()

    # -- the tour map (ui/widgets/tour_map.py), a dock of its own ---------------------
    def _build_map(self, window) -> None:
        """The top-down map in a dock beside the view (hidden until Map or Ctrl+Shift+M);
        the window's saved layout restores it by its object name."""
        from hullplanner_app.ui.widgets.tour_map import TourMap

        pane = QtWidgets.QWidget()
        box = QtWidgets.QVBoxLayout(pane)
        box.setContentsMargins(2, 2, 2, 2)
        self.tour_map = TourMap(pane)
        self.tour_map.station_clicked.connect(self.select_station)
        pane.cursor_label = QtWidgets.QLabel("")
        pane.cursor_label.setToolTip("The position under the cursor on the map")
        box.addWidget(self.tour_map, 1)
        box.addWidget(pane.cursor_label)
        self.map_dock = QtWidgets.QDockWidget("Tour map", window)
        self.map_dock.setObjectName("dock-tour-map")
        self.map_dock.setWidget(pane)
        self.map_dock.setAllowedAreas(QtCore.Qt.LeftDockWidgetArea | QtCore.Qt.RightDockWidgetArea
                                      | QtCore.Qt.BottomDockWidgetArea)
        window.addDockWidget(QtCore.Qt.RightDockWidgetArea, self.map_dock)
        self.map_dock.hide()
        self.map_dock.visibilityChanged.connect(self._map_shown)
        shortcut = QtGui.QShortcut(QtGui.QKeySequence("Ctrl+Shift+M"), window)  # (Ctrl+M meshes)
        shortcut.activated.connect(lambda: self.show_map(not self.map_dock.isVisible()))

    def show_map(self, on: bool) -> None:
        self.map_dock.setVisible(bool(on))
        if on:
            self.map_dock.raise_()

    def _map_shown(self, *_args) -> None:
        self.map_button.blockSignals(True)
        self.map_button.setChecked(self.map_dock.isVisible())
        self.map_button.blockSignals(False)

    @property
    def project(self):
        return self.window.project

    # -- inputs ------------------------------------------------------------------
    def _mesh(self):
        return self.project.meshes.get(FINAL)

    def _variance(self):
        """The Uncertainty step's variance per vertex of the final mesh, or None."""
        mesh = self._mesh()
        variance = results.variance(self.project)
        if mesh is None or variance is None or len(variance) != len(mesh.vertices):
            return None
        return np.asarray(variance, np.float64)

    def settings_dict(self) -> dict:
        """The PlanSettings the controls describe (as a dictionary)."""
        from hullplanner_app.core.planning.planner import PlanSettings, noise_floor

        stop = self.stop.currentData()
        return PlanSettings(rule=self.rule.currentData(), surface_z_m=self.site.surface_z.value(),
                            seafloor_z_m=self.site.seafloor_value(),
                            n_views=self.n_views.value() if stop == "views" else None,
                            budget_s=self.budget.value() if stop == "budget" else None,
                            min_gain_fraction=self.min_gain.value() if stop == "gain" else None,
                            redundancy=self.redundancy.value(), clearance_m=self.clearance.value(),
                            min_range_m=self.min_range.value(), max_range_m=self.max_range.value(),
                            heading_span_deg=self._heading_span_deg,
                            scan_s=self.scan.value(), speed_m_s=self.speed.value(), seed=self.seed.value(),
                            alpha=self.alpha.value(), variance_floor=noise_floor(self.project),
                            fit_alpha=self.fit_alpha.isChecked() and self.rule.currentData() == "uncertainty").to_dict()

    def _form_settings(self) -> dict | None:
        """settings_dict(), or None after saying in one sentence why the form describes no plan."""
        try:
            return self.settings_dict()
        except InputError as exc:
            self.window.show_error(str(exc))
            return None

    def show_settings(self, settings: dict) -> None:
        """Set the form to a plan's settings (PlanSettings.to_dict), so that Plan repeats it;
        the water levels are the site's (SiteFields). A rule whose inputs are gone (the
        variance) stays as the panel chose."""
        rule = settings.get("rule")
        index = self.rule.findData(rule)
        if index >= 0 and self.rule.model().item(index).isEnabled():
            self.rule.setCurrentIndex(index)
        for kind, key in (("views", "n_views"), ("budget", "budget_s"), ("gain", "min_gain_fraction")):
            if settings.get(key) is not None:
                self.set_stop(kind, settings[key])
                break
        for key, box in {**self._vehicle_fields(), "alpha": self.alpha, "seed": self.seed}.items():
            if settings.get(key) is not None:
                box.setValue(type(box.value())(settings[key]))
        if settings.get("heading_span_deg") is not None:
            self._heading_span_deg = float(settings["heading_span_deg"])
        if rule == "uncertainty":
            self.fit_alpha.setChecked(bool(settings.get("fit_alpha")))

    def _show_stored_settings(self, meta: dict | None) -> None:
        """Once per plan shown: the form takes the stored plan's settings (a reopened
        project plans the same mission again instead of the panel's defaults)."""
        key = None if meta is None else (id(self.project), id(meta.get("settings")))
        if meta is None or key == self._settings_shown:
            return
        self._settings_shown = key
        if meta.get("settings"):
            self.show_settings(meta["settings"])

    def _rule_changed(self, *_args) -> None:
        """Alpha belongs to the uncertainty rule only."""
        on = self.rule.currentData() == "uncertainty"
        for widget in (self.alpha_label, self.alpha, self.fit_alpha):
            widget.setVisible(on)

    def _vehicle_fields(self) -> dict:
        return {"redundancy": self.redundancy, "clearance_m": self.clearance, "min_range_m": self.min_range,
                "max_range_m": self.max_range, "scan_s": self.scan, "speed_m_s": self.speed}

    def _restore_vehicle(self) -> None:
        """The vehicle and sonar values last planned with are the defaults of the next run."""
        from hullplanner_app.ui.widgets.settings import setting

        for key, widget in self._vehicle_fields().items():
            widget.setValue(setting(f"planner/{key}", widget.value(), type(widget.value())))

    def _remember_vehicle(self) -> None:
        from hullplanner_app.ui.widgets.settings import app_settings

        settings = app_settings()
        for key, widget in self._vehicle_fields().items():
            settings.setValue(f"planner/{key}", widget.value())

    def set_rule(self, rule: str) -> None:
        self.rule.setCurrentIndex(self.rule.findData(rule))

    def set_stop(self, kind: str, value) -> None:
        self.stop.setCurrentIndex([k for k, _ in STOPS].index(kind))
        {"views": self.n_views, "budget": self.budget, "gain": self.min_gain}[kind].setValue(value)

    def _update_rules(self) -> None:
        from hullplanner_app.core.document.workflow import NO_SURVEY_SENTENCE

        has_variance = self._variance() is not None
        no_survey = self._mesh() is not None and self.project.cloud is None and not has_variance
        why = NO_SURVEY_SENTENCE if no_survey else "Needs the Uncertainty step's variance on this mesh."
        model = self.rule.model()
        for i in range(self.rule.count()):
            needs = self.rule.itemData(i) in NEEDS_VARIANCE
            model.item(i).setEnabled(has_variance or not needs)
            model.item(i).setToolTip(why if needs and not has_variance else "")
        if not has_variance and self.rule.currentData() in NEEDS_VARIANCE:
            self.set_rule("coverage")
        if self._mesh() is None:
            self.variance_note.setText("Mesh the survey, or open a hull model (File > Open or a drop): the plan is "
                                       "made on the model.")
        elif no_survey:
            self.variance_note.setText(NO_SURVEY_SENTENCE)
        elif not has_variance:
            self.variance_note.setText("No uncertainty for this mesh yet, so only the coverage and random rules "
                                       "are available; run the Uncertainty step for the others.")
        else:
            self.variance_note.setText("")
        self.variance_note.setVisible(bool(self.variance_note.text()))

    # -- planning -----------------------------------------------------------------
    def _start(self, what: str, func, *args, on_finished, **kwargs) -> None:
        # OMPL's solve and open3d hold the GIL: a worker process
        self.jobs.start(func, *args, mode="process", what=what, on_finished=on_finished, **kwargs)
        for b in self._edit_buttons():
            b.setEnabled(False)  # no edit while the worker plans on the stations as they were
        self.set_picking(False)

    def run(self) -> None:
        """Plan on the final mesh with the settings shown (in a worker process)."""
        from hullplanner_app.core.planning.planner import plan_job

        if self.running:
            return
        mesh = self._mesh()
        if mesh is None:
            self.window.show_error("Mesh the survey, or open a hull model: the plan is made on the model.")
            return
        if not self.site.store():
            self.window.show_error(self.site.problem)
            return
        settings = self._form_settings()
        if settings is None:
            return
        variance = self._variance() if settings["rule"] in NEEDS_VARIANCE else None
        self._remember_vehicle()
        self._settings = settings
        self._inputs = inputs_for(self.project, PLAN)  # what this plan is made from, for the stale check
        dock = getattr(self.window, "docks", {}).get("planner")
        if dock is not None:
            dock.raise_()
        cloud = self.project.kept_cloud()
        gp_cloud = cloud.points if cloud is not None and len(cloud) else None
        if settings["fit_alpha"] and gp_cloud is None:
            self.window.show_error("Fitting alpha needs the survey's kept points; open the survey or clear Fit.")
            return
        # the GP's points as the CLI's plan on the project takes them: the cost-aware rule's sighting model
        # (their normals, a nearest-face search over every kept point, are found in the worker)
        self._start("Planning", plan_job, mesh.vertices, mesh.faces, variance, settings, details=True,
                    gp_cloud=gp_cloud, origin=mesh.face_attributes.get("origin"), on_finished=self._planned)

    def compare(self) -> None:
        """Compare the rules on the final mesh with the GP on the kept points (in a worker
        process); the curves are kept with the project and drawn below the summary."""
        from hullplanner_app.core.planning.planner import compare_job

        if self.running:
            return
        mesh, cloud = self._mesh(), self.project.kept_cloud()
        if mesh is None:
            self.window.show_error("Mesh the survey, or open a hull model: the rules are compared on the model.")
            return
        if cloud is None or not len(cloud):
            self.window.show_error("Comparing the rules needs the survey's kept points: the GP measures each "
                                   "rule's reduction from them.")
            return
        settings = self._form_settings()
        if settings is None:
            return
        self._inputs = inputs_for(self.project, PLAN)
        project = self.project

        def compared(result) -> None:
            if project is not self.project:
                return
            results.store_evaluation(self.project, result["rows"], result["rules"], result["settings"])
            self.window.project_edited()
            self._draw_plots()
            t99 = {rule: r.get("t99_coverage_s") for rule, r in result["rules"].items()}
            self.status.setText("Compared the rules: 99 % coverage at " + ", ".join(
                f"{rule} {'never' if t is None else f'{t:.0f} s'}" for rule, t in t99.items()) + ".")

        self._start("Comparing the rules", compare_job, mesh.vertices, mesh.faces, cloud.points, self._variance(),
                    settings, on_finished=compared)

    def resolve(self) -> None:
        """Solve the tour again over the stations as edited (in a worker process)."""
        from hullplanner_app.core.planning.plan_edit import resolve_job

        self._tour_job("Re-solving the tour", resolve_job, self._resolved)

    def replan_legs(self) -> None:
        """Plan the blocked legs around the hull in the order as it is (in a worker process)."""
        from hullplanner_app.core.planning.plan_edit import replan_legs_job

        self._tour_job("Planning the legs", replan_legs_job, self._replanned)

    def _tour_job(self, what: str, job, on_finished) -> None:
        """``job`` (plan_edit.resolve_job or replan_legs_job) over the stored mission, with the plan's tour settings."""
        from hullplanner_app.core.planning.plan_edit import tour_arguments

        if self.running:
            return
        meta, mesh = self._meta(), self._mesh()
        if meta is None or mesh is None:
            self.window.show_error("Plan a mission first.")
            return
        try:
            kwargs = tour_arguments(mesh, meta["settings"])
        except InputError as exc:
            self.window.show_error(str(exc))
            return
        self._start(what, job, mesh.vertices, mesh.faces, meta["mission"], kwargs, on_finished=on_finished)

    def _replanned(self, result) -> None:
        meta = dict(self._meta())
        meta["mission"], meta["unchecked_legs"] = result, []
        self._record(meta, "Re-planned the legs")
        self.status.setText("Legs re-planned in the visiting order: every leg is collision-free.")

    def _planned(self, result) -> None:
        mission, figures, arrays = result
        store_plan(self.project, mission, figures, arrays, self._settings, self._inputs)
        self.window.project_edited()
        self.window.refresh_view()
        self.status.setText(f"Planned {figures['views']} stations by the {figures['rule']} rule: "
                            f"{figures['path_length_m']:.1f} m, {figures['mission_time_s']:.0f} s.")

    def _resolved(self, result) -> None:
        meta = dict(self._meta())
        meta["mission"], meta["unchecked_legs"] = result, []
        self._record(meta, "Re-solved the tour")
        self.status.setText("Tour re-solved: every leg is collision-free.")

    # -- the plan and its edits -------------------------------------------------------
    def _meta(self) -> dict | None:
        return results.plan(self.project) if results.has_plan(self.project) else None

    def mission(self):
        """The plan's mission (core.mission.Mission), or None before a plan."""
        from hullplanner_app.core.mission.mission import Mission

        meta = self._meta()
        if meta is None:
            return None
        document = meta["mission"]
        cached = self._mission_of
        if cached is None or cached[0] is not document:
            cached = self._mission_of = (document, Mission.from_dict(document))
        return cached[1]

    # -- picking ---------------------------------------------------------------------
    def set_picking(self, on: bool) -> None:
        """Add by picking on or off: the final mesh's picker (ui/view/surface_pick.py)."""
        if on and not self.picker.active and (self._meta() is None or not self.window.viewport.has_layer(FINAL)):
            self.window.show_error("Plan a mission and show the final mesh to pick stations on it.")
            on = False
        self.picker.set_active(on)
        if on:
            self.window.statusBar().showMessage("Click the hull where a new station should look; Esc to stop.", 6000)
        self.add_button.blockSignals(True)
        self.add_button.setChecked(self.picker.active)
        self.add_button.blockSignals(False)

    # -- display -----------------------------------------------------------------------
    def _follow_sonar(self) -> None:
        """A project whose survey was imported plans with the sonar that flew (its
        range window and fan width) until the operator changes the range."""
        from hullplanner_app.core.planning.planner import PlanSettings, survey_sonar_defaults

        if getattr(self, "_sonar_of", None) is self.project:
            return
        self._sonar_of = self.project
        sonar = survey_sonar_defaults(self.project)
        self._heading_span_deg = sonar.get("heading_span_deg", PlanSettings.heading_span_deg)
        if sonar:
            self.max_range.setValue(sonar["max_range_m"])
            self.min_range.setValue(sonar["min_range_m"])

    def refresh(self) -> None:
        """Follow the project: the sonar that flew, rules on offer, the site, the table, the summary, the plots."""
        self._follow_sonar()
        self._update_rules()
        self.site.load()
        meta = self._meta()
        self._show_stored_settings(meta)
        mission = None
        if meta is not None:
            try:
                mission = self.mission()
            except InputError as exc:
                self.summary.setText(f"The stored plan cannot be read: {exc}")
        self._fill_table(mission)
        if mission is not None:
            self.summary.setText(self._summary_html(meta, mission))
        elif meta is None:
            self.summary.setText("No plan yet.")
        for b in self._edit_buttons():
            b.setEnabled(mission is not None and not self.running)
        self.export_button.setEnabled(mission is not None)
        self.compare_button.setEnabled(self._mesh() is not None and not self.running)
        self._draw_plots()

    def _edit_buttons(self) -> tuple:
        return (self.delete_button, self.add_button, self.resolve_button, self.replan_button, self.up_button,
                self.down_button, self.insert_button)

    def _fill_table(self, mission) -> None:
        try:
            site = site_of(self.project)
        except InputError:
            site = Site()
        self.table.show_mission(mission, site)
        self.tour_map.show_plan(mission, self._mesh(), site, self.table.selected_rows())

    def figures(self) -> dict:
        """Views, path length, mission time, coverage and expected reduction of the plan as it stands."""
        meta, mission = self._meta(), self.mission()
        if mission is None:
            return {}
        planned = meta.get("figures", {})
        arrays = results.plan_arrays(self.project)
        mesh = self._mesh()
        coverage = planned.get("coverage_pct")
        hand = stored_hand_seen(meta)
        past = [s.view for s in mission.stations if "seen_indptr" in arrays and s.view >= len(arrays["seen_indptr"]) - 1]
        added = sum(1 for v in past if v not in hand)  # placed by hand with nothing known of what they see
        if "seen_indptr" in arrays and mesh is not None and len(arrays["inspectable"]) == mesh.n_triangles:
            coverage = round(coverage_pct(arrays["seen_indptr"], arrays["seen_indices"], arrays["inspectable"],
                                          mesh.face_areas(), [s.view for s in mission.stations], hand), 2)
        return {"views": len(mission.stations), "path_length_m": round(mission.path_length_m, 2),
                "mission_time_s": round(mission.mission_time_s, 1), "coverage_pct": coverage,
                "expected_reduction_pct": planned.get("expected_reduction_pct"), "added_by_hand": added,
                "placed_by_hand": len(past),
                "edited": bool(mission.provenance.get("edited")), "unchecked": bool(meta.get("unchecked_legs")),
                "rule": planned.get("rule", meta.get("settings", {}).get("rule"))}

    def _summary_html(self, meta, mission) -> str:
        f = self.figures()
        lines = [f"<b>{f['views']}</b> stations ({f['rule']} rule), path <b>{f['path_length_m']:.1f} m</b>, "
                 f"mission <b>{f['mission_time_s']:.0f} s</b> ({f['mission_time_s'] / 60:.1f} min)"]
        if f["coverage_pct"] is not None:
            extra = (f" (not counting {f['added_by_hand']} placed by hand)" if f["added_by_hand"] else
                     f" (counting {f['placed_by_hand']} station{'s' if f['placed_by_hand'] > 1 else ''} placed by "
                     f"hand by what the sonar sees from {'them' if f['placed_by_hand'] > 1 else 'it'})"
                     if f["placed_by_hand"] else "")
            lines.append(f"Coverage of the inspectable hull: <b>{f['coverage_pct']:.1f} %</b>{extra}")
        if f["expected_reduction_pct"] is not None and f["rule"] in NEEDS_VARIANCE:
            note = " (as planned, before the edits)" if f["edited"] else ""
            lines.append(f"Expected uncertainty reduction: <b>{f['expected_reduction_pct']:.1f} %</b>{note}")
        fit = meta.get("figures", {}).get("alpha_fit")
        if fit:
            lines.append(f"Alpha fitted to the GP: <b>{fit['alpha']:.3g}</b> (r² {fit.get('r2', float('nan')):.2f}"
                         f"{', at the bound of the search' if fit.get('at_bound') else ''})")
        unseeable = meta.get("figures", {}).get("unseeable") or {}
        if unseeable.get("faces"):
            from hullplanner_app.core.planning.roadmap import unseeable_sentence

            sentence = unseeable_sentence(unseeable)
            lines.append(f"<span style='color:#c04000'>{html.escape(sentence[:1].upper() + sentence[1:])}.</span> "
                         "<a href='#unseeable'>Show in view</a>")
        if f["unchecked"]:
            lines.append("<span style='color:#c04000'>Edited: some straight legs are not known to keep the "
                         "clearance from the hull. Re-plan legs (the order kept) or Re-solve the tour before "
                         "exporting.</span>")
        return "<br>".join(lines)

    def _draw_plots(self) -> None:
        """Reduction and coverage against mission time, mean over seeds, every rule
        (core/planning/evaluation.py rows, stored by results.store_evaluation)."""
        rows = results.evaluation_rows(self.project)
        self.canvas.setVisible(bool(rows))
        plot_evaluation(self.figure, rows)
        self.canvas.draw_idle()

    def draw(self) -> None:
        """Draw the plan in the 3-D view (ui/view/plan_layers.py): candidates faint,
        stations as numbered sonar sectors along their heading, the tour with its
        detours, and the faces the selected stations (all when none) see."""
        try:
            mission = self.mission()
        except InputError:
            mission = None
        rows = self.table.selected_rows()
        arrays = dict(results.plan_arrays(self.project), hand_seen=stored_hand_seen(self._meta()))
        draw_plan(self.window.viewport, mission, arrays, self._mesh(),
                  candidates=self.show_candidates.isChecked(), seen=self.show_seen.isChecked(), rows=rows)

    # -- export ---------------------------------------------------------------------------
    def export_dialog(self) -> None:
        fmt = self.export_format.currentData()
        suffix = next(s for k, _, s in EXPORT_FORMATS if k == fmt)
        start = str(Path(self.project.path).parent if self.project.path else Path.home()) + \
            f"/{self.project.name}-mission{suffix}"
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Export Mission", start,
                                                        f"{self.export_format.currentText()};;All files (*)")
        if path:
            self.export_to(path, fmt)

    def export_to(self, path, fmt: str, wait: bool = False) -> dict | bool | None:
        """Write the mission as ``fmt`` (core/mission/export.py FORMATS) to ``path`` on a
        worker thread (the report's plots are drawn there too); one sentence on failure,
        and the project is never touched. None when refused at once; else True, or with
        ``wait`` (scripts, the self-test) the figures once written (None if it failed)."""
        meta = self._meta()
        if meta is None:
            self.window.show_error("Plan a mission first.")
            return None
        if meta.get("unchecked_legs"):
            self.window.show_error("The edited tour has straight legs nobody checked against the hull: "
                                   "re-solve the tour before exporting.")
            return None
        from dataclasses import replace

        try:
            mission = self.mission()
            site = self.site.site()
            origin = site.origin()
            mission = replace(mission, surface_z_m=site.surface_z_m, seafloor_z_m=site.seafloor_z_m)
            if origin is None and fmt in ("qgc-plan", "qgc-wpl"):
                raise InputError("QGroundControl files need the hull's place on the Earth: fill in the origin "
                                 "latitude, longitude and the ship heading")
            if origin is not None:
                mission = mission.georeferenced(origin)
        except InputError as exc:
            self.window.show_error(str(exc))
            return None
        rows, mesh = (results.evaluation_rows(self.project) if fmt == "html" else []), self._mesh()
        variance = self._variance() if fmt == "html" else None

        self.last_export = None
        project = self.project

        def written(figures) -> None:
            self.last_export = figures
            if project is self.project:
                self.site.store()  # the origin exported with is the project's from now on
                record_export(self.project, path, fmt)
                self.window.project_edited()
            self.window.statusBar().showMessage(f"Exported {figures['waypoints']} waypoints to {path}", 6000)
            written_to = html.escape(os.fspath(path))
            link = QtCore.QUrl.fromLocalFile(os.path.abspath(path)).toString()
            opener = f" <a href='{html.escape(link)}'>Open the report</a>" if fmt == "html" else ""
            self.export_controls.status.setText(f"Exported {figures['waypoints']} waypoints to {written_to}.{opener}")

        # the HTML report in a worker process: its plots (matplotlib) and surface sampling hold
        # the GIL for long stretches, which stalled the window from a thread (211 ms with 1 ms
        # of the GUI thread's own CPU, benchmarks/bench_gui.py); the other formats are quick
        self.export_jobs.start(write_export, mission, fmt, os.fspath(path), mesh, rows, variance,
                               mode="process" if fmt == "html" else "thread", what="The export", on_finished=written)
        if not wait:
            return True
        self.export_jobs.wait(600)
        return self.last_export

