"""HullPlanner's main window: the 3-D view, the File and Edit menus, the Survey panel."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app import __version__
from hullplanner_app.core.document.autosave import (DEFAULT_INTERVAL_S, DEFAULT_KEEP, AutosaveSession, discard, recover,
                                           recoverable)
from hullplanner_app.core.document.documents import Document, open_document
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document.project import PROJECT_SUFFIX, Project
from hullplanner_app.core.survey.survey import SPECKLE
from hullplanner_app.core.document.workflow import STEPS, step_states
from hullplanner_app.ui.panels.cleaning_panel import CleaningPanel
from hullplanner_app.ui.panels.components_panel import ComponentsPanel
from hullplanner_app.ui.jobs import JobControls, JobRunner, project_stamp
from hullplanner_app.ui.widgets.interchange import InterchangeMixin
from hullplanner_app.ui.panels.meshing_panel import MeshingPanel
from hullplanner_app.ui.panels.planner_panel import PlannerPanel
from hullplanner_app.ui.view.selection import BoxTool, LassoTool, points_in_lasso
from hullplanner_app.ui.widgets.settings import app_settings, autosave_folder, setting
from hullplanner_app.ui.panels.survey_panel import SurveyPanel
from hullplanner_app.ui.panels.uncertainty_panel import UncertaintyPanel
from hullplanner_app.ui.view.camera import ORTHO_KEY, VIEWS
from hullplanner_app.ui.view.layer_list import LayerList
from hullplanner_app.ui.view.viewport import REMOVED, Viewport, component_points_layer

OPEN_FILTER = ("All HullPlanner files (*.hullproj survey.json *.ply *.pcd *.xyz *.txt *.csv *.npy *.npz *.las *.laz "
               "*.e57 *.obj *.stl *.off);;Projects (*.hullproj);;Surveys (survey.json);;"
               "Point clouds (*.ply *.pcd *.xyz *.txt *.csv *.npy *.npz *.las *.laz *.e57);;"
               "Meshes (*.ply *.obj *.stl *.off);;All files (*)")
MAX_RECENT = 8
DOCK_STEPS = {"survey": "survey", "cleaning": "clean", "components": "components", "meshing": "mesh",
              "uncertainty": "uncertainty", "planner": "plan"}  # the step each panel does
STEP_DOCKS = {step: dock for dock, step in DOCK_STEPS.items()} | {"export": "planner"}
DOCK_TITLES = {"survey": "Survey", "cleaning": "Cleaning", "components": "Components", "meshing": "Meshing",
               "uncertainty": "Uncertainty", "planner": "Planner"}
STATUS_COLOURS = {"done": "#2e7d32", "stale": "#c77700", "ready": "#1565c0", "waiting": "#888888"}
STATUS_WORDS = {"done": "done", "stale": "out of date (an earlier step changed)", "ready": "ready to run",
                "waiting": "waiting for an earlier step"}


class MainWindow(InterchangeMixin, QtWidgets.QMainWindow):
    """One project at a time; every load runs off the GUI thread."""

    project_changed = QtCore.Signal()
    autosave_failed = QtCore.Signal(str)

    def __init__(self):
        super().__init__()
        self.setWindowTitle("HullPlanner")
        self.resize(1400, 900)
        self.project = Project()
        # the window's long jobs, each on a worker thread, shown in the status bar with Cancel
        self.open_jobs = JobRunner(self, "open")  # reading a file, applying an import transform
        self.save_jobs = JobRunner(self, "save")
        self.export_jobs = JobRunner(self, "export")  # File > Export
        self.autosave_jobs = JobRunner(self, "autosave")  # silent: its failures go to the status bar
        self._changes = 0  # project_edited() calls, so a save knows whether the project changed meanwhile
        self.quiet = False  # True: errors are printed, not shown in message boxes
        self.last_error: str | None = None

        self.viewport = Viewport(self)
        self._view_pending = self._view_reset_camera = False  # a view refresh asked for this turn (refresh_view)
        self._view_steps = None  # the steps of the refresh under way (_refresh_view_steps)
        self._view_of = None  # the project the view last finished drawing
        self.setCentralWidget(self.viewport)
        self.lasso = LassoTool(self.viewport)
        self.box = BoxTool(self.viewport)
        self.selection_owner = None  # the panel that receives the next lasso
        self.survey_panel = SurveyPanel(self)
        self.survey_panel.display_changed.connect(self.refresh_view)
        self.cleaning_panel = CleaningPanel(self)
        self.components_panel = ComponentsPanel(self)
        self.meshing_panel = MeshingPanel(self)
        self.uncertainty_panel = UncertaintyPanel(self)
        self.planner_panel = PlannerPanel(self)
        self.docks = {}
        for key, panel in (("survey", self.survey_panel), ("cleaning", self.cleaning_panel),
                           ("components", self.components_panel), ("meshing", self.meshing_panel),
                           ("uncertainty", self.uncertainty_panel), ("planner", self.planner_panel)):
            dock = QtWidgets.QDockWidget(DOCK_TITLES[key], self)
            dock.setObjectName(f"dock-{key}")
            scroll = QtWidgets.QScrollArea()
            scroll.setWidgetResizable(True)
            scroll.setWidget(panel)
            dock.setWidget(scroll)
            dock.setMinimumWidth(360)
            dock.setAllowedAreas(QtCore.Qt.LeftDockWidgetArea | QtCore.Qt.RightDockWidgetArea)
            self.addDockWidget(QtCore.Qt.LeftDockWidgetArea, dock)  # Qt tabifies docks already in the window
            if self.docks:
                self.tabifyDockWidget(next(iter(self.docks.values())), dock)
            self.docks[key] = dock
        self.docks["survey"].raise_()
        self.docks["components"].visibilityChanged.connect(self._components_shown)
        self.survey_dock = self.docks["survey"]
        self.layer_list = LayerList(self)  # the view's layers, shown / opacity (ui/view/layer_list.py)
        self.layers_dock = QtWidgets.QDockWidget("Layers", self)
        self.layers_dock.setObjectName("dock-layers")
        self.layers_dock.setWidget(self.layer_list)
        self.layers_dock.setAllowedAreas(QtCore.Qt.LeftDockWidgetArea | QtCore.Qt.RightDockWidgetArea)
        self.addDockWidget(QtCore.Qt.RightDockWidgetArea, self.layers_dock)
        self.layers_dock.hide()  # View > Layers (Ctrl+L); the panel tabs keep their width

        self.points_label = QtWidgets.QLabel("No survey loaded")
        self.job_blocks = {}
        for key, runner in (("open", self.open_jobs), ("save", self.save_jobs), ("export", self.export_jobs)):
            runner.failed.connect(self.show_error)
            self.job_blocks[key] = JobControls(runner, None, compact=True, parent=self)
            self.statusBar().addPermanentWidget(self.job_blocks[key])
        self.job_blocks["save"].cancel_button.hide()  # a save is not cancelled half-way: the write finishes
        self._build_picking()
        self.points_label.setToolTip("Points in the cloud, those the cleaning keeps, and those the view draws (counts); "
                                     "or the meshes open when there is no cloud")
        self.statusBar().addPermanentWidget(self.points_label)
        self._build_actions()
        self._restore_layout()
        self._tabs_readable()
        self.setAcceptDrops(True)
        self._start_autosave()
        self._update_workflow()
        self._update_title()

    # -- actions and menus --------------------------------------------------
    def _action(self, text: str, slot, shortcut=None, tip: str = "") -> QtGui.QAction:
        action = QtGui.QAction(text, self)
        if shortcut is not None:
            action.setShortcut(QtGui.QKeySequence(shortcut))
        action.setStatusTip(tip)
        action.setToolTip(tip)
        action.triggered.connect(slot)
        return action

    def _build_actions(self) -> None:
        K = QtGui.QKeySequence.StandardKey
        self.new_action = self._action("&New Project", self.new_project, K.New,
                                       "Start an empty project (asks first when there is unsaved work)")
        self.open_action = self._action("&Open…", self.open_dialog, K.Open,
                                        "Open a project, a survey folder's survey.json, a point cloud or a mesh")
        self.save_action = self._action("&Save Project", self.save, K.Save, "Save the project")
        self.save_as_action = self._action("Save Project &As…", self.save_as, K.SaveAs,
                                           "Save the project under a new name")
        self.screenshot_action = self._action("Save &Screenshot…", self.save_screenshot, "Ctrl+Shift+P",
                                              "Save the 3-D view as a PNG picture")
        self.quit_action = self._action("&Quit", self.close, K.Quit, "Quit HullPlanner")
        self.undo_action = self._action("&Undo", self.undo, K.Undo, "Undo the last edit")
        self.redo_action = self._action("&Redo", self.redo, "Ctrl+Shift+Z", "Redo the edit you undid")
        self.reset_view_action = self._action("&Reset View", self.reset_view, "Ctrl+R",
                                              "Frame everything shown, from aft, below and to port")
        self.about_action = self._action("&About HullPlanner", self.about, None, "Versions of HullPlanner and its libraries")
        self.import_action = self._action("&Import Recording…", self.import_recording, "Ctrl+I",
                                          "Read a sonar recording (ROS 1 bag, ROS 2 bag folder) into a survey")

        menu = self.menuBar().addMenu("&File")
        menu.addAction(self.new_action)
        menu.addAction(self.open_action)
        menu.addAction(self.import_action)
        self.recent_menu = menu.addMenu("Open &Recent")
        menu.addSeparator()
        menu.addAction(self.save_action)
        menu.addAction(self.save_as_action)
        menu.addAction(self.screenshot_action)
        menu.addSeparator()
        menu.addAction(self.quit_action)
        edit = self.menuBar().addMenu("&Edit")
        edit.addAction(self.undo_action)
        edit.addAction(self.redo_action)
        self.preferences_action = self._action("&Preferences…", self.preferences, "Ctrl+,",
                                               "How often HullPlanner autosaves and how many versions it keeps")
        view = self.menuBar().addMenu("&View")
        view.addAction(self.reset_view_action)
        self.all_points_action = self._action(
            "Draw &Every Point", self.draw_every_point, "Ctrl+Shift+D",
            f"Draw every kept point. Off, a software-rendered view (no GPU) draws an even "
            f"{Viewport.SOFTWARE_POINT_BUDGET:,} of them, so the window stays responsive")
        self.all_points_action.setCheckable(True)
        view.addAction(self.all_points_action)
        view.addSeparator()  # the standard views and the projection (ui/view/camera.py)
        self.view_actions = {name: self._action(text, lambda _=False, n=name: self.standard_view(n), key,
                                                f"Look {tip}, framing everything shown ({key})")
                             for name, (text, key, _d, _up, tip) in VIEWS.items()}
        self.ortho_action = self._action("&Orthographic", self.set_orthographic, ORTHO_KEY,
                                         f"Orthographic projection (no perspective: sizes compare across the view), "
                                         f"or perspective ({ORTHO_KEY})")
        self.ortho_action.setCheckable(True)
        views_bar = QtWidgets.QToolBar("Views", self)
        views_bar.setObjectName("toolbar-views")
        for action in (*self.view_actions.values(), self.ortho_action):
            view.addAction(action)
            views_bar.addAction(action)
        view.addSeparator()
        view.addAction(self.measure_action)  # on the main toolbar with the other tools (Lasso, Box)
        view.addSeparator()
        layers_action = self.layers_dock.toggleViewAction()
        layers_action.setShortcut(QtGui.QKeySequence("Ctrl+L"))
        layers_action.setToolTip("Show or hide the Layers list: each layer of the view shown or not, "
                                 "and its opacity (Ctrl+L)")
        view.addAction(layers_action)
        views_bar.addAction(layers_action)
        for dock in self.docks.values():
            view.addAction(dock.toggleViewAction())
        self.lasso_action = self._action("&Lasso", self.toggle_lasso, "L",
                                         "Draw round points on the screen (crop in Cleaning, assign in Components)")
        self.box_action = self._action("&Box", self.toggle_box, "B", "Show or hide the crop box")
        edit.addSeparator()
        edit.addAction(self.lasso_action)
        edit.addAction(self.box_action)
        edit.addSeparator()
        edit.addAction(self.preferences_action)
        self._build_interchange_menus(menu, edit, self.screenshot_action, self.preferences_action)  # Export, Transform
        help_menu = self.menuBar().addMenu("&Help")
        help_menu.addAction(self.about_action)

        toolbar = self.addToolBar("Main")
        toolbar.setObjectName("toolbar-main")
        for action in (self.new_action, self.open_action, self.save_action, self.undo_action, self.redo_action,
                       self.reset_view_action, self.lasso_action, self.box_action, self.measure_action):
            toolbar.addAction(action)
        self.addToolBar(views_bar)
        self._build_workflow_bar()
        self._update_recent_menu()

    def _build_workflow_bar(self) -> None:
        """One button per step of the job, in order, showing done / stale / ready / waiting;
        a click brings that step's panel to the front."""
        bar = QtWidgets.QToolBar("Workflow", self)
        bar.setObjectName("toolbar-workflow")
        bar.setMovable(False)
        self.addToolBarBreak()
        self.addToolBar(bar)
        self.step_buttons: dict[str, QtWidgets.QToolButton] = {}
        for i, (step, title) in enumerate(STEPS):
            if i:
                arrow = QtWidgets.QLabel("→")
                arrow.setStyleSheet("color: #888; padding: 0 2px;")
                bar.addWidget(arrow)
            button = QtWidgets.QToolButton()
            button.setObjectName(f"step-{step}")
            button.setAutoRaise(True)
            button.clicked.connect(lambda checked=False, s=step: self.show_step(s))
            bar.addWidget(button)
            self.step_buttons[step] = button
        self.workflow_bar = bar

    def show_step(self, step: str) -> None:
        self.docks[STEP_DOCKS[step]].raise_()

    def _update_workflow(self) -> None:
        self.step_states = {s.step: s for s in step_states(self.project)}
        for step, state in self.step_states.items():
            button = self.step_buttons[step]
            button.setText(f"{state.symbol} {state.title}")
            button.setToolTip(f"{state.title}: {STATUS_WORDS[state.status]}. {state.detail}")
            button.setStyleSheet(f"QToolButton {{ color: {STATUS_COLOURS[state.status]}; font-weight: "
                                 f"{'bold' if state.status in ('stale', 'ready') else 'normal'}; }}")
        for key, dock in self.docks.items():
            dock.setWindowTitle(f"{DOCK_TITLES[key]} {self.step_states[DOCK_STEPS[key]].symbol}")

    # -- opening ------------------------------------------------------------
    def open_dialog(self) -> None:
        settings = app_settings()
        folder = str(settings.value("last_folder", str(Path.home())))
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Open", folder, OPEN_FILTER)
        if path:
            self.open_path(path)

    def import_recording(self, recording: str | None = None):
        """File > Import Recording…: the dialog (ui/widgets/import_dialog.py); the survey it
        writes opens as any survey does. Returns the dialog (shown, not modal-blocking)."""
        from hullplanner_app.ui.widgets.import_dialog import ImportDialog

        dialog = ImportDialog(self, recording)
        dialog.imported.connect(lambda out, _figures: self.open_path(out))
        dialog.setModal(True)
        dialog.show()
        self.import_dialog = dialog
        return dialog

    @property
    def busy(self) -> bool:
        return self.open_jobs.running

    @property
    def settled(self) -> bool:
        """Nothing is being opened and the view shows the project (no refresh pending)."""
        return not self.open_jobs.running and not self._view_pending

    def open_path(self, path: str | os.PathLike) -> None:
        """Read ``path`` on a worker thread; the current project stays until it succeeds.
        Cancel drops the result (a read cannot be stopped half-way)."""
        if self.busy:
            self.statusBar().showMessage("Still opening the previous file…", 3000)
            return
        self.run_open_job(Path(path), f"Opening {Path(path).name}", lambda: open_document(Path(path)))

    def run_open_job(self, path: Path, what: str, read) -> None:
        """``read()`` (a Document) on the open runner; the document is accepted on the GUI thread."""
        def work(emit):
            emit("progress", 0.0, f"{what}…")
            try:
                return read()
            except InputError:
                raise
            except Exception as exc:  # a bug: keep the project and say what happened
                raise InputError(f"could not be opened because of an internal error ({exc})", path) from exc

        self.open_jobs.start(work, what=what, on_finished=self._accept_document,
                             on_cancelled=lambda: self.statusBar().showMessage("Opening cancelled.", 4000))

    def _accept_document(self, doc: Document) -> None:
        doc = self.ask_import(doc)  # units, axes and transform of a cloud or mesh file (ui/widgets/interchange.py)
        if doc is None:
            return
        if doc.kind == "mesh":  # the mesh becomes the model the Uncertainty and Planner steps use
            if not self._accept_model(doc):
                return
        else:
            if not self.confirm_discard():
                return
            self.project = doc.project
        self._remember(doc.path)
        self.set_project(self.project)
        imported = f" ({doc.import_transform['units']}, {doc.import_transform['forward']} forward, " \
                   f"{doc.import_transform['up']} up)" if doc.import_transform else ""
        self.statusBar().showMessage(f"Opened {doc.path.name}{imported}", 5000)
        if doc.warning:
            QtWidgets.QMessageBox.warning(self, "HullPlanner", f"{doc.path}: {doc.warning}")

    def _accept_model(self, doc: Document) -> bool:
        """An opened or dropped mesh as the project's model (results.store_imported_model),
        after asking when it would replace a model the project has."""
        from hullplanner_app.core.document.results import FINAL_MESH, model_sentence, store_imported_model

        if self.project.cloud is None and not self.project.meshes:
            self.project = Project(doc.path.stem)
        elif FINAL_MESH in self.project.meshes:
            answer = QtWidgets.QMessageBox.question(
                self, "HullPlanner", f"{model_sentence(self.project)} Use {doc.path.name} as the model instead? "
                "The plan and the uncertainty made on the old model are kept but go out of date.",
                QtWidgets.QMessageBox.Yes | QtWidgets.QMessageBox.Cancel, QtWidgets.QMessageBox.Cancel)
            if answer != QtWidgets.QMessageBox.Yes:
                return False
        store_imported_model(self.project, doc.mesh, str(doc.path), import_transform=doc.import_transform)
        if self.project.cloud is None:
            self.project.source = {"model": str(doc.path)}
        return True

    def new_project(self) -> bool:
        """An empty project in place of the current one (after asking about unsaved work)."""
        if self.busy or not self.confirm_discard():
            return False
        self.set_project(Project())
        self.statusBar().showMessage("New project: open a survey, a point cloud or a mesh.", 5000)
        return True

    def set_project(self, project: Project) -> None:
        """Show ``project`` in every panel and the view."""
        self.project = project
        self.lasso.set_active(False)
        self.box.hide()
        self.survey_panel.set_project(self.project)
        self.layer_list.set_project(self.project)
        self.refresh_view(reset_camera=True)
        self.project_edited()

    # -- autosave and recovery -----------------------------------------------
    def _start_autosave(self) -> None:
        self._autosave_wanted = False
        self.autosave = None
        try:
            self.autosave = AutosaveSession(autosave_folder(), setting("autosave/keep", DEFAULT_KEEP))
        except (OSError, InputError) as exc:
            self.statusBar().showMessage(f"Autosave is off: {autosave_folder()} cannot be written ({exc}).", 10000)
        self.autosave_failed.connect(lambda text: self.statusBar().showMessage(text, 10000))
        self.autosave_jobs.failed.connect(self._autosave_error)
        self.autosave_timer = QtCore.QTimer(self)
        self.autosave_timer.timeout.connect(self._autosave_tick)
        self.apply_autosave_settings()

    def apply_autosave_settings(self) -> None:
        interval_s = setting("autosave/interval_s", DEFAULT_INTERVAL_S)
        if self.autosave is not None:
            self.autosave.keep = max(1, setting("autosave/keep", DEFAULT_KEEP))
        if interval_s > 0 and self.autosave is not None:
            self.autosave_timer.start(int(interval_s * 1000))
        else:
            self.autosave_timer.stop()

    def _autosave_tick(self) -> None:
        if self._autosave_wanted and self.project.dirty:
            self.autosave_now()

    def autosave_now(self, wait: bool = False) -> JobRunner | None:
        """Write a version of the project beside the others (on a worker thread; ``wait`` for it).
        The snapshot is taken here, so edits made while it is written are in the next one."""
        if self.autosave is None:
            return None
        if self.autosave_jobs.running:
            return self.autosave_jobs  # the previous one is still being written; the next tick follows up
        snapshot, info = self.autosave.snapshot(self.project)
        self._autosave_wanted = False
        session = self.autosave
        self.autosave_jobs.start(lambda emit: session.write(snapshot, info), what="Autosave")
        if wait:
            self.autosave_jobs.wait(600)
        return self.autosave_jobs

    def _autosave_error(self, sentence: str) -> None:
        # said in the status bar: an autosave failure must not interrupt the work
        self._autosave_wanted = True
        self.autosave_failed.emit(f"Autosave failed: {sentence}")

    def offer_recovery(self) -> bool:
        """After a crash: offer the newest autosaved project. True when one was recovered."""
        found = recoverable(autosave_folder())
        if not found:
            return False
        item = found[0]
        others = f"\n\n{len(found) - 1} older session(s) are kept for later." if len(found) > 1 else ""
        answer = QtWidgets.QMessageBox.question(
            self, "Recover HullPlanner project",
            f"HullPlanner did not close properly last time. Recover {item.describe()}?{others}\n\n"
            "Yes opens it as unsaved work; No deletes the autosaved versions; Cancel asks again next time.",
            QtWidgets.QMessageBox.Yes | QtWidgets.QMessageBox.No | QtWidgets.QMessageBox.Cancel,
            QtWidgets.QMessageBox.Yes)
        if answer == QtWidgets.QMessageBox.No:
            discard(item)
            return False
        if answer != QtWidgets.QMessageBox.Yes or not self.confirm_discard():
            return False
        try:
            project = recover(item)
        except InputError as exc:
            self.show_error(str(exc))
            return False
        discard(item)
        self.set_project(project)
        self._autosave_wanted = True
        self.statusBar().showMessage(f"Recovered {project.name}: save it to keep it.", 8000)
        return True

    def preferences(self) -> None:
        dialog = PreferencesDialog(self)
        if dialog.exec() == QtWidgets.QDialog.Accepted:
            dialog.store()
            self.apply_autosave_settings()

    def show_error(self, sentence: str) -> None:
        self.last_error = sentence
        self.statusBar().showMessage(sentence, 10000)
        if self.quiet:
            print(sentence, file=sys.stderr)
        else:
            QtWidgets.QMessageBox.critical(self, "HullPlanner", sentence)

    # -- saving -------------------------------------------------------------
    def save(self, wait: bool = False) -> bool:
        if self.project.path is None:
            return self.save_as(wait)
        return self._save_to(self.project.path, wait)

    def save_as(self, wait: bool = False) -> bool:
        settings = app_settings()
        start = str(Path(str(settings.value("last_folder", str(Path.home())))) / f"{self.project.name}{PROJECT_SUFFIX}")
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save Project", start, f"Projects (*{PROJECT_SUFFIX})")
        return bool(path) and self._save_to(Path(path), wait)

    def _save_to(self, path: Path, wait: bool = False) -> bool:
        """Save on a worker thread: the snapshot is taken here (edits made while it is
        written stay unsaved), the file is written beside and renamed into place, so a
        failed save never touches the old file. True when started (``wait``: when saved)."""
        target = Path(path)
        if target.suffix != PROJECT_SUFFIX:
            target = target.with_name(target.name + PROJECT_SUFFIX)
        if self.save_jobs.running:
            self.statusBar().showMessage("Still saving…", 3000)
            return False
        from hullplanner_app.core.base.atomic import check_writable

        try:
            check_writable(target)  # a wrong folder is said at once
        except InputError as exc:
            self.show_error(str(exc))
            return False
        project, snapshot = self.project, self.project.snapshot(copy_arrays=True)
        unchanged = (project_stamp(project), self._changes)

        def work(emit):
            emit("progress", 0.0, f"Saving {target.name}…")
            try:
                return snapshot.write(target)
            except OSError as exc:
                raise InputError(f"cannot be written ({exc.strerror or exc})", target) from None

        self._saved = None

        def saved(written: Path) -> None:
            self._saved = written
            project.path = written
            project.name = written.stem
            if (project_stamp(project), self._changes) == unchanged:
                project.dirty = False
            self._remember(written)
            self._update_title()
            self.statusBar().showMessage(f"Saved {written}", 5000)

        self.save_jobs.start(work, what=f"Saving {target.name}", on_finished=saved)
        if not wait:
            return True
        self.save_jobs.wait(600)
        return self._saved == target

    def save_screenshot(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save Screenshot", f"{self.project.name}.png",
                                                        "PNG pictures (*.png)")
        if path:
            if not path.lower().endswith(".png"):
                path += ".png"
            try:
                self.flush_view()
                self.viewport.screenshot(path)
            except (OSError, RuntimeError, ValueError) as exc:
                self.show_error(f"{path}: cannot be written ({exc}).")
                return
            self.statusBar().showMessage(f"Saved {path}", 5000)

    def confirm_discard(self) -> bool:
        """Ask before unsaved work is replaced or closed; True when it may go."""
        if not self.project.dirty:
            return True
        answer = QtWidgets.QMessageBox.question(
            self, "HullPlanner", f"Save the changes to {self.project.name} first?",
            QtWidgets.QMessageBox.Save | QtWidgets.QMessageBox.Discard | QtWidgets.QMessageBox.Cancel,
            QtWidgets.QMessageBox.Save)
        if answer == QtWidgets.QMessageBox.Save:
            return self.save(wait=True)
        return answer == QtWidgets.QMessageBox.Discard

    # -- edits --------------------------------------------------------------
    def undo(self) -> None:
        edit = self.project.undo()
        if edit is not None:
            self.statusBar().showMessage(f"Undid: {edit.label or edit.kind}", 4000)
            self.after_edit()

    def redo(self) -> None:
        edit = self.project.redo()
        if edit is not None:
            self.statusBar().showMessage(f"Redid: {edit.label or edit.kind}", 4000)
            self.after_edit()

    def record(self, layer: str, values: np.ndarray, kind: str, label: str, params: dict) -> None:
        """Apply a whole new layer as one undoable edit (or say that nothing changed)."""
        edit = self.project.replace_layer(layer, values, kind, label, params)
        if edit is None:
            self.statusBar().showMessage(f"{label.split(':')[0]}: nothing changed.", 4000)
            return
        self.statusBar().showMessage(label, 5000)
        self.after_edit()

    def record_edits(self, edits: list[tuple]) -> None:
        """Several whole layers, (layer, values, kind, label, params) each, as one undoable edit
        each, with the panels and the view refreshed once (Auto clean's steps)."""
        done = [e for e in edits if self.project.replace_layer(*e) is not None]
        if not done:
            self.statusBar().showMessage(f"{edits[0][3].split(':')[0] if edits else 'Edit'}: nothing changed.", 4000)
            return
        self.statusBar().showMessage(done[-1][3], 5000)
        self.after_edit()

    def after_edit(self) -> None:
        """After an edit of the project: the view and every panel follow it (the panels' way to say so)."""
        self.refresh_view()
        self.project_edited()

    def project_edited(self) -> None:
        """Panels and title follow the project after any change."""
        self._changes += 1
        self.survey_panel.update_figures()
        self.cleaning_panel.refresh()
        self.components_panel.refresh()
        self.meshing_panel.refresh()
        self.planner_panel.refresh()
        self._autosave_wanted = True
        self._update_workflow()
        self._update_title()
        self.project_changed.emit()

    # -- hand selection -----------------------------------------------------
    def active_editor(self):
        """The panel whose tab is in front: Components when shown, else Cleaning."""
        if not self.docks["components"].visibleRegion().isEmpty():
            return self.components_panel
        return self.cleaning_panel

    def bind_lasso(self, owner, button, on_inside) -> None:
        """``button`` turns the lasso on for ``owner``; a finished lasso gives
        ``on_inside(mask over the cloud, polygon)`` to the owner only."""
        def toggled(on: bool) -> None:
            if on:
                self.start_selection(owner)
            elif self.lasso.active and self.selection_owner is owner:
                self.lasso.set_active(False)

        def changed(on: bool) -> None:
            button.blockSignals(True)
            button.setChecked(on and self.selection_owner is owner)
            button.blockSignals(False)

        def finished(polygon: np.ndarray) -> None:
            if self.selection_owner is owner and self.project.cloud is not None:
                on_inside(points_in_lasso(self.viewport, self.project.cloud.points, polygon), polygon)

        button.toggled.connect(toggled)
        self.lasso.active_changed.connect(changed)
        self.lasso.finished.connect(finished)

    def start_selection(self, owner) -> None:
        self.lasso.set_active(False)
        self.selection_owner = owner
        self.lasso.set_active(True)
        self.statusBar().showMessage("Lasso: draw round points with the left mouse button; Esc to stop.", 6000)

    def toggle_lasso(self) -> None:
        if self.lasso.active:
            self.lasso.set_active(False)
        else:
            self.start_selection(self.active_editor())

    def toggle_box(self) -> None:
        self.cleaning_panel.box_button.toggle()

    def _components_shown(self, visible: bool) -> None:
        if visible and self.project.cloud is not None:
            self.survey_panel.show_colouring("component")

    # -- picking: the hover readout, the distance tool, show in view (issue 17) ----------
    def _build_picking(self) -> None:
        from hullplanner_app.ui.view.measure import MeasureTool
        from hullplanner_app.ui.view.pick_readout import HoverReadout

        self.pick_label = QtWidgets.QLabel("")
        self.pick_label.setToolTip("What is under the cursor in the 3-D view: its position in the hull frame "
                                   "(x to starboard, y to the bow, z up, metres), its depth below the water surface "
                                   "(m), and a point's echo intensity (0-255) and component, a face's variance "
                                   "(Uncertainty layer) and component, or a station's number, heading and arrival")
        self.pick_label.setContentsMargins(0, 0, 12, 0)  # apart from the point count
        self.statusBar().addPermanentWidget(self.pick_label)  # no stretch: the messages keep the left
        self.readout = HoverReadout(self)
        self.readout.changed.connect(self.pick_label.setText)
        select = getattr(self.planner_panel, "select_station", None)  # the waypoint table's row (issue 17)
        if select is not None:
            self.readout.station_clicked.connect(select)
        self.measure = MeasureTool(self.viewport, lambda text: self.statusBar().showMessage(text))
        self.measure_action = self._action("&Measure Distance", self.toggle_measure, "M",
                                           "Click two places on the points or a surface: the distance between them "
                                           "in metres, in the view and the status bar; Esc ends (M)")
        self.measure_action.setCheckable(True)
        self.measure.active_changed.connect(self.measure_action.setChecked)
        for other in (self.lasso, self.planner_panel.picker):  # one tool owns the view's clicks at a time
            other.active_changed.connect(lambda on: self.measure.set_active(False) if on else None)

    def toggle_measure(self, on: bool | None = None) -> None:
        on = self.measure_action.isChecked() if on is None else on
        if on:
            self.lasso.set_active(False)
            self.planner_panel.picker.set_active(False)
        self.measure.set_active(on)

    def show_unseeable(self) -> bool:
        """Frame the view on the faces no collision-free view can see and mark them
        (the layer "Unseeable faces", ui/view/focus.py); False when there are none."""
        from hullplanner_app.core.document import results
        from hullplanner_app.ui.view.focus import UNSEEABLE_LAYER, show_places, unseeable_faces

        self.flush_view()
        meta = results.plan(self.project) or {}
        report = (meta.get("figures") or {}).get("unseeable") or {}
        mesh = self.project.meshes.get(results.FINAL_MESH)
        faces = unseeable_faces(mesh, results.plan_arrays(self.project).get("inspectable"))
        if not show_places(self.viewport, report.get("places_m") or [], mesh, faces):
            self.statusBar().showMessage("No face is out of every collision-free view.", 5000)
            return False
        self._unseeable_of = meta
        n = report.get("faces", 0 if faces is None else len(faces))
        self.statusBar().showMessage(f"{n:,} faces no collision-free view can see, {report.get('area_m2', 0):.2f} m², "
                                     f"in violet (the layer {UNSEEABLE_LAYER.capitalize()!r}); Reset View "
                                     f"(Ctrl+R) frames everything again", 8000)
        return True

    def _drop_stale_unseeable(self) -> None:
        from hullplanner_app.core.document import results
        from hullplanner_app.ui.view.focus import UNSEEABLE_LAYER

        if self.viewport.has_layer(UNSEEABLE_LAYER) and results.plan(self.project) is not getattr(
                self, "_unseeable_of", None):
            self.viewport.remove(UNSEEABLE_LAYER)  # another plan (or none): its unseeable faces are not these

    # -- view ---------------------------------------------------------------
    def refresh_view(self, reset_camera: bool = False) -> None:
        """Bring the 3-D view up to the project from the next turn of the event loop on:
        every call in one turn (an edit, the panel that made it, a job's result) makes one
        refresh, done one layer per turn (the cloud, the removed points, each mesh, the
        plan, the camera) with one frame at the end, so the uploads of a job's result do
        not add up to one long stall of the GUI thread. A call while a refresh is under way
        starts it again (the layers already up to date cost nothing)."""
        self._view_reset_camera = self._view_reset_camera or reset_camera
        self._view_steps = None  # (re)start from the first layer, with the project as it is now
        if not self._view_pending:
            self._view_pending = True
            self.viewport.plotter.hold_frames()
            QtCore.QTimer.singleShot(0, self._view_step)

    def _view_step(self) -> None:
        """One step of the pending refresh (refresh_view); the next one on the next turn."""
        if not self._view_pending:
            return
        if not self._run_view_step():
            QtCore.QTimer.singleShot(0, self._view_step)

    def _run_view_step(self) -> bool:
        """Run the pending refresh's next step; True once it is done (its frame asked for)."""
        steps = self._view_steps
        if steps is None:
            steps = self._view_steps = self._refresh_view_steps()
        try:
            done = next(steps, StopIteration) is StopIteration
        except BaseException:
            self._view_steps, self._view_pending = None, False
            self.viewport.plotter.release_frames()
            raise
        if done and self._view_steps is steps:  # (not restarted by a step of its own)
            self._view_steps, self._view_pending = None, False
            self.viewport.plotter.release_frames()
            return True
        return False

    def flush_view(self) -> None:
        """Finish the pending refresh now, if any (before a screenshot or a check)."""
        while self._view_pending and not self._run_view_step():
            pass

    def shown_points(self) -> np.ndarray:
        """The kept points the view draws: all but those of the components the Components
        panel hides (the lasso and box assign only these)."""
        project = self.project
        shown = project.layers["keep"]
        hidden = [c.id for c in project.components
                  if not self.viewport.style_of(component_points_layer(c.name)).get("visible", True)]
        if hidden:
            shown = shown & ~np.isin(project.layers["component"], hidden)
        return shown

    def _refresh_view_steps(self):
        """The view's refresh as steps, one layer each (see refresh_view)."""
        project, panel = self.project, self.survey_panel
        cloud = project.cloud
        if cloud is None and self._view_of is not project:
            self.viewport.clear()  # another project: nothing of the last one stays
        elif cloud is None:  # (the other layers follow in the steps below: none goes missing meanwhile)
            self.viewport.remove("cloud")
            self.viewport.remove(REMOVED)
        else:
            scalars, title, cmap, clim, categorical = panel.colouring(cloud)
            self.viewport.point_size = panel.point_size()
            self.viewport.show_cloud(cloud, self.shown_points(), scalars, title, cmap, clim, categorical)
            self._update_status()  # the points drawn, with the cloud that draws them
            yield
            self.viewport.show_removed(cloud, ~project.layers["keep"])
            yield
        if project.ground_truth is not None and panel.show_ground_truth():
            self.viewport.show_mesh("ground truth", project.ground_truth, color="#d8c9a8", opacity=0.35)
            yield
        else:
            self.viewport.remove("ground truth")
        yield from self._sync_meshes()
        self.planner_panel.draw()
        yield
        self._view_of = project
        self._drop_stale_unseeable()
        self._update_status()
        if self._view_reset_camera:
            self._view_reset_camera = False
            self.viewport.reset_camera(self._view_focus())
        self.viewport.plotter.render()

    def _view_focus(self) -> np.ndarray | None:
        """The points a camera frames for the cloud: the surface's when the truth says which."""
        cloud = self.project.cloud
        if cloud is None or not len(cloud):
            return None
        truth = cloud.attributes.get("truth")
        return cloud.points[truth < SPECKLE] if truth is not None and np.any(truth < SPECKLE) else cloud.points

    def standard_view(self, name: str) -> None:
        """Look from a standard side (ui/view/camera.py VIEWS), framing everything shown."""
        self.flush_view()
        self.viewport.reset_camera(self._view_focus(), view=name)
        self.statusBar().showMessage(f"View: {VIEWS[name][4]}", 3000)

    def set_orthographic(self, on: bool | None = None) -> None:
        on = self.ortho_action.isChecked() if on is None else on
        self.ortho_action.setChecked(on)
        self.viewport.set_orthographic(on)

    def _sync_meshes(self):
        """Meshes in the view follow the project; the Meshing panel says which to show
        (a step of the view's refresh per mesh uploaded)."""
        wanted = self.meshing_panel.visible_meshes()
        for name in self.viewport.mesh_layers():
            if name != "ground truth" and name not in wanted:
                self.viewport.remove(name)
        for name, (mesh, style) in wanted.items():
            if self.viewport.show_mesh(name, mesh, **style):
                yield

    def reset_view(self) -> None:
        self.refresh_view(reset_camera=True)

    def draw_every_point(self, on: bool | None = None) -> None:
        """Every kept point drawn (on), or the view's point budget (off; a software renderer)."""
        on = self.all_points_action.isChecked() if on is None else on
        self.all_points_action.setChecked(on)
        viewport = self.viewport
        viewport.point_budget_default = False
        viewport.point_budget = None if on or not viewport.software else viewport.SOFTWARE_POINT_BUDGET
        self.refresh_view()

    def _update_status(self) -> None:
        cloud = self.project.cloud
        if cloud is None:
            meshes = len(self.project.meshes)
            self.points_label.setText(f"{meshes} mesh{'es' if meshes != 1 else ''}" if meshes else "No survey loaded")
        else:
            kept = int(np.count_nonzero(self.project.layers["keep"]))
            shown, drawn = int(np.count_nonzero(self.shown_points())), self.viewport.drawn_points
            extra = f", {shown:,} shown (components hidden)" if shown < kept else ""
            if 0 < drawn < shown:  # the software renderer's point budget, not a choice of the operator's
                extra += f", {drawn:,} drawn (View > Draw Every Point)"
            self.points_label.setText(f"{len(cloud):,} points, {kept:,} kept{extra}")
        self.undo_action.setEnabled(self.project.history.can_undo)
        self.redo_action.setEnabled(self.project.history.can_redo)

    def _update_title(self) -> None:
        self.setWindowTitle(f"{self.project.name}[*] — HullPlanner")
        self.setWindowModified(self.project.dirty)
        self._update_status()

    def about(self) -> None:
        QtWidgets.QMessageBox.about(self, "About HullPlanner", (
            f"<b>HullPlanner {__version__}</b><br>Uncertainty-driven sonar inspection planning for ship hulls."
            f"<br><br>Qt {QtCore.qVersion()}, " + ", ".join(f"{name} {library_version(dist)}" for name, dist in (
                ("PySide6", "PySide6-Essentials"), ("VTK", "vtk"), ("pyvista", "pyvista"), ("open3d", "open3d"),
                ("OMPL", "ompl"), ("fast-tsp", "fast-tsp"), ("numba", "numba"), ("PyMatching", "PyMatching"), ("numpy", "numpy"),
                ("scipy", "scipy"), ("Python", None)))))

    # -- settings, recent files, drag and drop ------------------------------
    def _remember(self, path: Path) -> None:
        settings = app_settings()
        settings.setValue("last_folder", str(path.parent if path.is_file() else path))
        recent = [p for p in _as_list(settings.value("recent")) if p != str(path)]
        settings.setValue("recent", [str(path)] + recent[:MAX_RECENT - 1])
        self._update_recent_menu()

    def _update_recent_menu(self) -> None:
        self.recent_menu.clear()
        recent = _as_list(app_settings().value("recent"))
        for i, item in enumerate(recent):
            action = self.recent_menu.addAction(f"&{i + 1} {item}")
            action.triggered.connect(lambda checked=False, p=item: self.open_path(p))
        self.recent_menu.setEnabled(bool(recent))

    def _tabs_readable(self) -> None:
        """The panel tabs keep their whole names and marks ("Components •"), with scroll
        arrows when they do not fit, instead of names cut to "Compo…" in a narrow window."""
        for bar in self.findChildren(QtWidgets.QTabBar):
            bar.setElideMode(QtCore.Qt.ElideNone)
            bar.setUsesScrollButtons(True)

    def showEvent(self, event: QtGui.QShowEvent) -> None:  # noqa: N802 (Qt's name)
        super().showEvent(event)
        self._tabs_readable()  # tab bars the layout made since (a restored or rearranged layout)

    def _restore_layout(self) -> None:
        settings = app_settings()
        geometry, state = settings.value("window/geometry"), settings.value("window/state")
        if geometry is not None:
            self.restoreGeometry(geometry)
        if state is not None:
            self.restoreState(state)

    def dragEnterEvent(self, event: QtGui.QDragEnterEvent) -> None:
        if event.mimeData().hasUrls():
            event.acceptProposedAction()

    def dropEvent(self, event: QtGui.QDropEvent) -> None:
        urls = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
        if urls:
            self.open_path(urls[0])

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        if not self.confirm_discard():
            event.ignore()
            return
        settings = app_settings()
        settings.setValue("window/geometry", self.saveGeometry())
        settings.setValue("window/state", self.saveState())
        self.open_jobs.cancel()
        self.autosave_timer.stop()
        if self.autosave_jobs.running:  # the version being written is finished before the session closes
            self.autosave_jobs.thread.join()
            self.autosave_jobs.cancel()
        if self.autosave is not None:
            self.autosave.close()  # a clean exit: nothing to recover
        self.viewport.close()
        event.accept()


def library_version(distribution: str | None) -> str:
    """The installed version of a Python distribution (None: Python itself), or "?" when
    its metadata is missing (a frozen bundle may leave it out)."""
    import importlib.metadata
    import platform

    if distribution is None:
        return platform.python_version()
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def _as_list(value) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    return [str(v) for v in value]


class PreferencesDialog(QtWidgets.QDialog):
    """Autosave interval and the number of versions kept (stored in the settings)."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Preferences")
        form = QtWidgets.QFormLayout(self)
        self.interval = QtWidgets.QSpinBox()
        self.interval.setRange(0, 3600)
        self.interval.setSuffix(" s")
        self.interval.setSpecialValueText("off")
        self.interval.setValue(setting("autosave/interval_s", DEFAULT_INTERVAL_S))
        self.interval.setToolTip("Unsaved work is written to the autosave folder this often (0 turns autosave off)")
        self.keep = QtWidgets.QSpinBox()
        self.keep.setRange(1, 50)
        self.keep.setValue(setting("autosave/keep", DEFAULT_KEEP))
        self.keep.setToolTip("How many autosaved versions are kept; the oldest goes first")
        form.addRow("Autosave every", self.interval)
        form.addRow("Versions kept", self.keep)
        form.addRow("Autosave folder", QtWidgets.QLabel(autosave_folder()))
        buttons = QtWidgets.QDialogButtonBox(QtWidgets.QDialogButtonBox.Ok | QtWidgets.QDialogButtonBox.Cancel)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        form.addRow(buttons)

    def store(self) -> None:
        settings = app_settings()
        settings.setValue("autosave/interval_s", self.interval.value())
        settings.setValue("autosave/keep", self.keep.value())
