"""HullPlanner's main window: the 3-D view, the File and Edit menus, the Survey panel."""

from __future__ import annotations

import concurrent.futures
import os
import sys
from pathlib import Path

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app import __version__
from hullplanner_app.core.documents import Document, open_document
from hullplanner_app.core.errors import InputError
from hullplanner_app.core.project import PROJECT_SUFFIX, Project
from hullplanner_app.core.survey import SPECKLE
from hullplanner_app.ui.cleaning_panel import CleaningPanel
from hullplanner_app.ui.components_panel import ComponentsPanel
from hullplanner_app.ui.meshing_panel import MeshingPanel
from hullplanner_app.ui.planner_panel import PlannerPanel
from hullplanner_app.ui.selection import BoxTool, LassoTool, points_in_lasso
from hullplanner_app.ui.settings import app_settings
from hullplanner_app.ui.survey_panel import SurveyPanel
from hullplanner_app.ui.uncertainty_panel import UncertaintyPanel
from hullplanner_app.ui.viewport import Viewport

OPEN_FILTER = ("All HullPlanner files (*.hullproj survey.json *.ply *.pcd *.xyz *.txt *.csv *.npy *.npz *.obj *.stl *.off);;"
               "Projects (*.hullproj);;Surveys (survey.json);;"
               "Point clouds (*.ply *.pcd *.xyz *.txt *.csv *.npy *.npz);;Meshes (*.ply *.obj *.stl *.off);;All files (*)")
MAX_RECENT = 8


class MainWindow(QtWidgets.QMainWindow):
    """One project at a time; every load runs off the GUI thread."""

    project_changed = QtCore.Signal()

    def __init__(self):
        super().__init__()
        self.setWindowTitle("HullPlanner")
        self.resize(1400, 900)
        self.project = Project()
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="hullplanner-load")
        self._pending: concurrent.futures.Future | None = None
        self._progress: QtWidgets.QProgressDialog | None = None
        self.quiet = False  # True: errors are printed, not shown in message boxes
        self.last_error: str | None = None

        self.viewport = Viewport(self)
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
        for key, title, panel in (("survey", "Survey", self.survey_panel), ("cleaning", "Cleaning", self.cleaning_panel),
                                  ("components", "Components", self.components_panel),
                                  ("meshing", "Meshing", self.meshing_panel),
                                  ("uncertainty", "Uncertainty", self.uncertainty_panel),
                                  ("planner", "Planner", self.planner_panel)):
            dock = QtWidgets.QDockWidget(title, self)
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

        self.points_label = QtWidgets.QLabel("No survey loaded")
        self.statusBar().addPermanentWidget(self.points_label)
        self._build_actions()
        self._restore_layout()
        self.setAcceptDrops(True)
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
                                              "Frame the survey from aft, below and to port")
        self.about_action = self._action("&About HullPlanner", self.about, None, "Versions of HullPlanner and its libraries")

        menu = self.menuBar().addMenu("&File")
        menu.addAction(self.open_action)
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
        view = self.menuBar().addMenu("&View")
        view.addAction(self.reset_view_action)
        for dock in self.docks.values():
            view.addAction(dock.toggleViewAction())
        self.lasso_action = self._action("&Lasso", self.toggle_lasso, "L",
                                         "Draw round points on the screen (crop in Cleaning, assign in Components)")
        self.box_action = self._action("&Box", self.toggle_box, "B", "Show or hide the crop box")
        edit.addSeparator()
        edit.addAction(self.lasso_action)
        edit.addAction(self.box_action)
        help_menu = self.menuBar().addMenu("&Help")
        help_menu.addAction(self.about_action)

        toolbar = self.addToolBar("Main")
        toolbar.setObjectName("toolbar-main")
        for action in (self.open_action, self.save_action, self.undo_action, self.redo_action, self.reset_view_action,
                       self.lasso_action, self.box_action):
            toolbar.addAction(action)
        self._update_recent_menu()

    # -- opening ------------------------------------------------------------
    def open_dialog(self) -> None:
        settings = app_settings()
        folder = str(settings.value("last_folder", str(Path.home())))
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Open", folder, OPEN_FILTER)
        if path:
            self.open_path(path)

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def open_path(self, path: str | os.PathLike) -> None:
        """Read ``path`` in the background; the current project stays until it succeeds."""
        if self.busy:
            self.statusBar().showMessage("Still opening the previous file…", 3000)
            return
        path = Path(path)
        self._pending = self._executor.submit(open_document, path)
        self._pending.path = path  # type: ignore[attr-defined]
        self._progress = QtWidgets.QProgressDialog(f"Opening {path.name}…", "Cancel", 0, 0, self)
        self._progress.setWindowTitle("HullPlanner")
        self._progress.setMinimumDuration(400)
        self._progress.canceled.connect(self._cancel_open)
        QtCore.QTimer.singleShot(20, self._poll_open)

    def _cancel_open(self) -> None:
        # a read cannot be stopped half-way; its result is dropped when it arrives
        if self._pending is not None:
            self._pending.cancelled_by_user = True  # type: ignore[attr-defined]

    def _poll_open(self) -> None:
        future = self._pending
        if future is None:
            return
        if not future.done():
            QtCore.QTimer.singleShot(30, self._poll_open)
            return
        self._pending = None
        if self._progress is not None:
            self._progress.reset()
            self._progress.deleteLater()
            self._progress = None
        if getattr(future, "cancelled_by_user", False):
            self.statusBar().showMessage("Opening cancelled.", 4000)
            return
        try:
            doc = future.result()
        except InputError as exc:
            self.show_error(str(exc))
            return
        except Exception as exc:  # a bug: keep the project and say what happened
            self.show_error(f"{future.path}: could not be opened because of an internal error ({exc}).")
            return
        self._accept_document(doc)

    def _accept_document(self, doc: Document) -> None:
        if doc.kind == "mesh":
            if self.project.cloud is None and not self.project.meshes:
                self.project = Project(doc.path.stem)
            self.project.meshes[f"imported: {doc.path.name}"] = doc.mesh
            self.project.dirty = True
        else:
            if not self.confirm_discard():
                return
            self.project = doc.project
        self._remember(doc.path)
        self.lasso.set_active(False)
        self.box.hide()
        self.survey_panel.set_project(self.project)
        self.refresh_view(reset_camera=True)
        self.project_edited()
        self.statusBar().showMessage(f"Opened {doc.path.name}", 5000)
        if doc.warning:
            QtWidgets.QMessageBox.warning(self, "HullPlanner", f"{doc.path}: {doc.warning}")

    def show_error(self, sentence: str) -> None:
        self.last_error = sentence
        self.statusBar().showMessage(sentence, 10000)
        if self.quiet:
            print(sentence, file=sys.stderr)
        else:
            QtWidgets.QMessageBox.critical(self, "HullPlanner", sentence)

    # -- saving -------------------------------------------------------------
    def save(self) -> bool:
        if self.project.path is None:
            return self.save_as()
        return self._save_to(self.project.path)

    def save_as(self) -> bool:
        settings = app_settings()
        start = str(Path(str(settings.value("last_folder", str(Path.home())))) / f"{self.project.name}{PROJECT_SUFFIX}")
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save Project", start, f"Projects (*{PROJECT_SUFFIX})")
        return bool(path) and self._save_to(Path(path))

    def _save_to(self, path: Path) -> bool:
        QtWidgets.QApplication.setOverrideCursor(QtCore.Qt.WaitCursor)
        try:
            saved = self.project.save(path)
        except InputError as exc:
            self.show_error(str(exc))
            return False
        except OSError as exc:
            self.show_error(f"{path}: cannot be written ({exc.strerror or exc}).")
            return False
        finally:
            QtWidgets.QApplication.restoreOverrideCursor()
        self.project.name = saved.stem
        self._remember(saved)
        self._update_title()
        self.statusBar().showMessage(f"Saved {saved}", 5000)
        return True

    def save_screenshot(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save Screenshot", f"{self.project.name}.png",
                                                        "PNG pictures (*.png)")
        if path:
            if not path.lower().endswith(".png"):
                path += ".png"
            try:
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
            return self.save()
        return answer == QtWidgets.QMessageBox.Discard

    # -- edits --------------------------------------------------------------
    def undo(self) -> None:
        edit = self.project.undo()
        if edit is not None:
            self.statusBar().showMessage(f"Undid: {edit.label or edit.kind}", 4000)
            self._after_edit()

    def redo(self) -> None:
        edit = self.project.redo()
        if edit is not None:
            self.statusBar().showMessage(f"Redid: {edit.label or edit.kind}", 4000)
            self._after_edit()

    def record(self, layer: str, values: np.ndarray, kind: str, label: str, params: dict) -> None:
        """Apply a whole new layer as one undoable edit (or say that nothing changed)."""
        edit = self.project.replace_layer(layer, values, kind, label, params)
        if edit is None:
            self.statusBar().showMessage(f"{label.split(':')[0]}: nothing changed.", 4000)
            return
        self.statusBar().showMessage(label, 5000)
        self._after_edit()

    def _after_edit(self) -> None:
        self.refresh_view()
        self.project_edited()

    def project_edited(self) -> None:
        """Panels and title follow the project after any change."""
        self.survey_panel.update_figures()
        self.cleaning_panel.refresh()
        self.components_panel.refresh()
        self.meshing_panel.refresh()
        self.planner_panel.refresh()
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

    # -- view ---------------------------------------------------------------
    def refresh_view(self, reset_camera: bool = False) -> None:
        project, panel = self.project, self.survey_panel
        cloud = project.cloud
        if cloud is None:
            self.viewport.clear()
        else:
            scalars, title, cmap, clim, categorical = panel.colouring(cloud)
            self.viewport.point_size = panel.point_size()
            self.viewport.show_cloud(cloud, project.layers["keep"], scalars, title, cmap, clim, categorical)
        if project.ground_truth is not None and panel.show_ground_truth():
            self.viewport.show_mesh("ground truth", project.ground_truth, color="#d8c9a8", opacity=0.35)
        else:
            self.viewport.remove("ground truth")
        self._sync_meshes()
        self.planner_panel.draw()
        self._update_status()
        if reset_camera:
            focus = None
            if cloud is not None and len(cloud):
                focus = cloud.points
                truth = cloud.attributes.get("truth")
                if truth is not None and np.any(truth < SPECKLE):
                    focus = cloud.points[truth < SPECKLE]
            elif project.meshes:
                focus = np.vstack([m.vertices for m in project.meshes.values()])
            self.viewport.reset_camera(focus)
        self.viewport.plotter.render()

    def _sync_meshes(self) -> None:
        """Meshes in the view follow the project; the Meshing panel says which to show."""
        wanted = self.meshing_panel.visible_meshes()
        for name in self.viewport.mesh_layers():
            if name != "ground truth" and name not in wanted:
                self.viewport.remove(name)
        for name, (mesh, style) in wanted.items():
            self.viewport.show_mesh(name, mesh, **style)

    def reset_view(self) -> None:
        self.refresh_view(reset_camera=True)

    def _update_status(self) -> None:
        cloud = self.project.cloud
        if cloud is None:
            meshes = len(self.project.meshes)
            self.points_label.setText(f"{meshes} mesh{'es' if meshes != 1 else ''}" if meshes else "No survey loaded")
        else:
            kept = int(self.project.layers["keep"].sum())
            self.points_label.setText(f"{len(cloud):,} points, {kept:,} kept")
        self.undo_action.setEnabled(self.project.history.can_undo)
        self.redo_action.setEnabled(self.project.history.can_redo)

    def _update_title(self) -> None:
        self.setWindowTitle(f"{self.project.name}[*] — HullPlanner")
        self.setWindowModified(self.project.dirty)
        self._update_status()

    def about(self) -> None:
        import numpy
        import open3d
        import pyvista
        import PySide6
        import scipy
        import vtk

        QtWidgets.QMessageBox.about(self, "About HullPlanner", (
            f"<b>HullPlanner {__version__}</b><br>Uncertainty-driven sonar inspection planning for ship hulls."
            f"<br><br>Qt {QtCore.qVersion()} (PySide6 {PySide6.__version__}), VTK {vtk.vtkVersion.GetVTKVersion()}, "
            f"pyvista {pyvista.__version__}, open3d {open3d.__version__}, numpy {numpy.__version__}, "
            f"scipy {scipy.__version__}"))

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
        self._executor.shutdown(wait=False, cancel_futures=True)
        self.viewport.close()
        event.accept()


def _as_list(value) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    return [str(v) for v in value]
