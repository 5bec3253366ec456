"""Import options, Apply Transformation and File > Export: clouds and meshes to and from other tools.

The import dialog asks, for a cloud or mesh file (never a survey or a project, which
are already in metres in the hull frame), its units (suggested from its extent), which
of its axes points forward and which up, and an optional 4x4 matrix; the last choice is
remembered. Exports run on a thread into a scratch folder beside the target and are
moved into place when they finish, so Cancel leaves nothing behind.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.io.import_transform import UNIT_WORDS, UNITS
from hullplanner_app.core.io.import_transform import (AXIS_NAMES, ImportTransform, apply_affine, parse_axes,
                                                   parse_matrix, suggest_units)
from hullplanner_app.ui.widgets.settings import app_settings

AXIS_WORDS = {"x": "+x", "y": "+y", "z": "+z", "-x": "-x", "-y": "-y", "-z": "-z"}
IDENTITY_TEXT = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1"


def _size(value: float) -> str:
    return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.4g}"


def _matrix_text(matrix: np.ndarray) -> str:
    return "\n".join(" ".join(f"{v:.10g}" for v in row) for row in np.asarray(matrix).reshape(4, 4))


class MatrixEditor(QtWidgets.QWidget):
    """A 4x4 matrix as text (four rows of four numbers, as CloudCompare shows and saves it),
    with Load… for a matrix file and Identity to reset."""

    changed = QtCore.Signal()

    def __init__(self, text: str = IDENTITY_TEXT, parent=None):
        super().__init__(parent)
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.text = QtWidgets.QPlainTextEdit(text)
        self.text.setObjectName("matrix")
        font = QtGui.QFontDatabase.systemFont(QtGui.QFontDatabase.FixedFont)
        self.text.setFont(font)
        self.text.setFixedHeight(QtGui.QFontMetrics(font).lineSpacing() * 5 + 12)
        self.text.setToolTip("A 4x4 affine matrix by rows, in metres in the hull frame (x starboard, y forward, "
                             "z up); the last row is 0 0 0 1")
        self.text.textChanged.connect(self.changed)
        layout.addWidget(self.text)
        row = QtWidgets.QHBoxLayout()
        self.load_button = QtWidgets.QPushButton("Load…")
        self.load_button.setToolTip("Read a matrix file (16 numbers, e.g. saved by CloudCompare)")
        self.load_button.clicked.connect(self.load)
        self.identity_button = QtWidgets.QPushButton("Identity")
        self.identity_button.clicked.connect(lambda: self.text.setPlainText(IDENTITY_TEXT))
        row.addWidget(self.load_button)
        row.addWidget(self.identity_button)
        row.addStretch(1)
        layout.addLayout(row)

    def load(self) -> None:
        folder = str(app_settings().value("last_folder", str(Path.home())))
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Load matrix", folder,
                                                        "Matrix files (*.txt *.mat *.csv);;All files (*)")
        if path:
            try:
                self.text.setPlainText(_matrix_text(parse_matrix(path)))
            except InputError as exc:
                QtWidgets.QMessageBox.critical(self, "HullPlanner", str(exc))

    def matrix(self) -> np.ndarray:
        """The matrix, or InputError with the sentence of the CLI's --transform."""
        text = " ".join(self.text.toPlainText().split())
        if not text:
            return np.eye(4)
        return parse_matrix(text.replace(" ", ","))

    def set_matrix(self, matrix) -> None:
        self.text.setPlainText(_matrix_text(matrix))


class ImportDialog(QtWidgets.QDialog):
    """Units, forward and up axes, and a 4x4 matrix for a cloud or mesh being opened."""

    def __init__(self, path: Path, points: np.ndarray, parent=None):
        super().__init__(parent)
        self.setWindowTitle(f"Import {path.name}")
        self.setObjectName("import-dialog")
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        self.n_points = len(self.points)
        if len(self.points) > 100_000:  # the preview follows every change: a sample, with the extremes kept
            extremes = np.unique(np.r_[self.points.argmin(axis=0), self.points.argmax(axis=0)])
            sample = np.random.default_rng(0).choice(len(self.points), 100_000, replace=False)
            self.points = self.points[np.union1d(sample, extremes)]
        settings = app_settings()
        last_units = str(settings.value("import/units", "m"))
        self.suggested = suggest_units(self.points, preferred=last_units)
        form = QtWidgets.QFormLayout(self)
        span = np.ptp(self.points, axis=0) if len(self.points) else np.zeros(3)
        form.addRow(QtWidgets.QLabel(
            f"<b>{path.name}</b>: {self.n_points:,} {'points' if self.n_points != 1 else 'point'}, "
            f"extent {' × '.join(_size(v) for v in span)} in the file's units."))
        self.units = QtWidgets.QComboBox()
        for unit in UNITS:
            self.units.addItem(UNIT_WORDS[unit] + (" (suggested by the size)" if unit == self.suggested else ""), unit)
        self.units.setCurrentIndex(list(UNITS).index(self.suggested))
        self.units.setToolTip("The unit of the file's coordinates; HullPlanner works in metres")
        form.addRow("&Units", self.units)
        self.forward = self._axis_box(str(settings.value("import/forward", "y")),
                                      "The file's axis that points to the bow (CAD models: often +x)")
        self.up = self._axis_box(str(settings.value("import/up", "z")),
                                 "The file's axis that points up, away from the keel (some mesh tools: +y)")
        form.addRow("&Forward axis", self.forward)
        form.addRow("U&p axis", self.up)
        self.matrix = MatrixEditor(str(settings.value("import/matrix", IDENTITY_TEXT)))
        form.addRow("Then &transform", self.matrix)
        self.preview = QtWidgets.QLabel()
        self.preview.setObjectName("import-preview")
        self.preview.setWordWrap(True)
        form.addRow(self.preview)
        self.buttons = QtWidgets.QDialogButtonBox(QtWidgets.QDialogButtonBox.Ok | QtWidgets.QDialogButtonBox.Cancel)
        self.buttons.accepted.connect(self.accept)
        self.buttons.rejected.connect(self.reject)
        form.addRow(self.buttons)
        for box in (self.units, self.forward, self.up):
            box.currentIndexChanged.connect(self._update_preview)
        self.matrix.changed.connect(self._update_preview)
        self._update_preview()

    def _axis_box(self, value: str, tip: str) -> QtWidgets.QComboBox:
        box = QtWidgets.QComboBox()
        for name in AXIS_NAMES:
            box.addItem(AXIS_WORDS[name], name)
        box.setCurrentIndex(AXIS_NAMES.index(value) if value in AXIS_NAMES else 0)
        box.setToolTip(tip)
        return box

    def set_choice(self, units: str, forward: str, up: str, matrix=None) -> None:
        self.units.setCurrentIndex(list(UNITS).index(units))
        self.forward.setCurrentIndex(AXIS_NAMES.index(forward))
        self.up.setCurrentIndex(AXIS_NAMES.index(up))
        if matrix is not None:
            self.matrix.set_matrix(matrix)

    def transform(self) -> ImportTransform:
        """The choice, or InputError with one sentence."""
        forward, up = parse_axes(f"{self.forward.currentData()},{self.up.currentData()}")
        matrix = self.matrix.matrix()
        return ImportTransform(units=self.units.currentData(), forward=forward, up=up,
                               matrix=tuple(matrix.ravel().tolist()))

    def _update_preview(self) -> None:
        try:
            transform = self.transform()
        except InputError as exc:
            self.preview.setText(f"<span style='color:#b00020'>{exc}</span>")
            self.buttons.button(QtWidgets.QDialogButtonBox.Ok).setEnabled(False)
            return
        self.buttons.button(QtWidgets.QDialogButtonBox.Ok).setEnabled(True)
        moved = apply_affine(self.points, transform.affine()) if len(self.points) else np.zeros((1, 3))
        span = np.ptp(moved, axis=0)
        self.preview.setText(f"In HullPlanner: {span[0]:.3g} m wide (x, starboard), {span[1]:.3g} m long "
                             f"(y, forward), {span[2]:.3g} m high (z, up).")

    def accept(self) -> None:
        try:
            transform = self.transform()
        except InputError as exc:
            self.preview.setText(f"<span style='color:#b00020'>{exc}</span>")
            return
        settings = app_settings()
        settings.setValue("import/units", transform.units)
        settings.setValue("import/forward", transform.forward)
        settings.setValue("import/up", transform.up)
        settings.setValue("import/matrix", _matrix_text(transform.user_matrix()))
        super().accept()


class TransformDialog(QtWidgets.QDialog):
    """Edit > Apply Transformation: one 4x4 matrix for the whole project."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Apply Transformation")
        self.setMinimumWidth(440)
        layout = QtWidgets.QVBoxLayout(self)
        note = QtWidgets.QLabel("Moves the cloud (with its sonar positions) and every mesh by this matrix, in metres "
                                "in the hull frame (x starboard, y forward, z up). One undo step.")
        note.setWordWrap(True)
        layout.addWidget(note)
        self.matrix = MatrixEditor()
        layout.addWidget(self.matrix)
        self.error = QtWidgets.QLabel()
        self.error.setStyleSheet("color: #b00020")
        self.error.setWordWrap(True)
        layout.addWidget(self.error)
        buttons = QtWidgets.QDialogButtonBox(QtWidgets.QDialogButtonBox.Ok | QtWidgets.QDialogButtonBox.Cancel)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        layout.addWidget(buttons)

    def accept(self) -> None:
        try:
            self.matrix.matrix()
        except InputError as exc:
            self.error.setText(str(exc))
            return
        super().accept()


def write_export(target_folder: Path, write: Callable[[Path], dict], emit) -> list[str]:
    """One export, on a worker thread: ``write(folder)`` writes into a scratch folder beside
    the target and returns {scratch file: final path}; then the files are moved into place.
    Cancelled, the scratch folder goes and nothing is written."""
    scratch = Path(tempfile.mkdtemp(prefix=".hullplanner-export-", dir=target_folder))
    try:
        try:
            written = write(scratch)
        except OSError as exc:
            raise InputError(f"cannot be written ({exc.strerror or exc})", exc.filename or target_folder) from None
        emit.check()
        moved = []
        for part, final in written.items():
            os.replace(part, final)
            moved.append(str(final))
        return moved
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


class InterchangeMixin:
    """MainWindow's File > Export submenu, Edit > Apply Transformation… and the import
    options asked when a cloud or mesh file is opened or dropped."""

    def _build_interchange_menus(self, file_menu: QtWidgets.QMenu, edit_menu: QtWidgets.QMenu,
                                 before: QtGui.QAction, edit_before: QtGui.QAction) -> None:
        """File > Export before ``before``; Edit > Apply Transformation before ``edit_before``."""
        self.export_menu = QtWidgets.QMenu("&Export", self)
        self.export_cloud_action = self._action("&Kept Cloud…", self.export_cloud_dialog, "Ctrl+Shift+E",
                                                "Write the kept points as PLY, LAS or LAZ (for CloudCompare)")
        self.export_mesh_action = self._action("&Final Mesh…", self.export_final_mesh_dialog, None,
                                               "Write the final mesh as PLY, OBJ or STL (for MeshLab or CAD)")
        self.export_components_action = self._action("&Component Meshes…", self.export_components_dialog, None,
                                                     "Write each component's mesh into a folder")
        for action in (self.export_cloud_action, self.export_mesh_action, self.export_components_action):
            self.export_menu.addAction(action)
        file_menu.insertMenu(before, self.export_menu)
        self.export_menu.aboutToShow.connect(self._update_export_actions)
        self.transform_action = self._action("Apply &Transformation…", self.apply_transformation_dialog, "Ctrl+T",
                                             "Move the cloud and the meshes by a 4x4 matrix (one undo step)")
        edit_menu.insertAction(edit_before, self.transform_action)
        edit_menu.insertSeparator(edit_before)

    def _update_export_actions(self) -> None:
        from hullplanner_app.core.document.interchange import component_meshes

        project = self.project
        self.export_cloud_action.setEnabled(project.cloud is not None)
        self.export_mesh_action.setEnabled(bool(project.meshes))
        self.export_components_action.setEnabled(bool(component_meshes(project)))

    # -- import ---------------------------------------------------------------
    def ask_import(self, doc):
        """The document to accept now, or None: the operator cancelled the import dialog, or the
        chosen transform is being applied on the loading thread (the document comes back through
        the open job when it is done). Surveys and projects are already in the hull frame and pass
        unchanged; so does everything when nobody is there to answer (quiet: --screenshot)."""
        from hullplanner_app.core.document.documents import reimport

        if doc.kind not in ("cloud", "mesh") or self.quiet or getattr(doc, "asked", False):
            return doc
        points = doc.mesh.vertices if doc.kind == "mesh" else doc.cloud.points
        dialog = ImportDialog(doc.path, points, self)
        self.import_dialog = dialog  # for tests and screenshots
        if dialog.exec() != QtWidgets.QDialog.Accepted:
            self.statusBar().showMessage("Opening cancelled.", 4000)
            return None
        transform = dialog.transform()
        if transform.is_identity or len(points) < 200_000:  # a fraction of a second: no progress needed
            return _asked(reimport(doc, transform))
        self.run_open_job(doc.path, f"Importing {doc.path.name} ({transform.describe()})",
                          lambda: _asked(reimport(doc, transform)))
        return None

    # -- Apply Transformation ---------------------------------------------------
    def apply_transformation_dialog(self) -> None:
        if self.project.cloud is None and not self.project.meshes:
            self.show_error("Open a cloud, a survey or a mesh first: there is nothing to transform.")
            return
        dialog = TransformDialog(self)
        self.transform_dialog = dialog
        if dialog.exec() != QtWidgets.QDialog.Accepted:
            return
        self.apply_transformation(dialog.matrix.matrix())

    def apply_transformation(self, matrix) -> None:
        edit = self.project.apply_transform(matrix, "Apply transformation")
        if edit is None:
            self.statusBar().showMessage("Apply transformation: the identity changes nothing.", 4000)
            return
        self.statusBar().showMessage("Applied the transformation (Ctrl+Z undoes it).", 5000)
        self.refresh_view(reset_camera=True)
        self.project_edited()

    # -- export -----------------------------------------------------------------
    def _ask_path(self, title: str, name: str, filters: str) -> Path | None:
        folder = Path(str(app_settings().value("last_folder", str(Path.home()))))
        path, chosen = QtWidgets.QFileDialog.getSaveFileName(self, title, str(folder / name), filters)
        if not path:
            return None
        path = Path(path)
        if not path.suffix and "(*." in chosen:
            path = path.with_suffix(chosen.split("(*", 1)[1].split()[0].rstrip(")"))
        return path

    def export_cloud_dialog(self) -> None:
        from hullplanner_app.core.document.interchange import export_cloud

        if self.project.cloud is None:
            self.show_error("There is no point cloud to export: open a survey or a cloud first.")
            return
        path = self._ask_path("Export Kept Cloud", f"{self.project.name}-kept.las",
                              "LAS (*.las);;LAZ, compressed LAS (*.laz);;PLY, every attribute (*.ply)")
        if path is not None:
            project = self.project
            self._start_export(f"Writing {path.name}…", path.parent,
                               lambda folder: _one(export_cloud(project, folder / path.name), path))

    def export_final_mesh_dialog(self) -> None:
        from hullplanner_app.core.document.interchange import export_mesh, pick_mesh

        try:
            name, mesh = pick_mesh(self.project, None, self.project.name)
        except InputError as exc:
            self.show_error(str(exc))
            return
        path = self._ask_path("Export Final Mesh", f"{self.project.name}-mesh.ply",
                              "PLY (*.ply);;OBJ (*.obj);;STL (*.stl)")
        if path is not None:
            self._start_export(f"Writing {path.name}…", path.parent,
                               lambda folder: _one(export_mesh(mesh, folder / path.name), path))

    def export_components_dialog(self) -> None:
        from hullplanner_app.core.document.interchange import component_meshes, export_mesh, file_stem

        meshes = component_meshes(self.project)
        if not meshes:
            self.show_error("There are no component meshes yet: mesh the survey first (Ctrl+M).")
            return
        start = str(app_settings().value("last_folder", str(Path.home())))
        folder = QtWidgets.QFileDialog.getExistingDirectory(self, "Export Component Meshes into", start)
        if not folder:
            return
        formats = ["PLY", "OBJ", "STL"]
        last = str(app_settings().value("export/mesh_format", "PLY"))
        fmt, ok = QtWidgets.QInputDialog.getItem(self, "Export Component Meshes",
                                                 f"Format of the {len(meshes)} files:", formats,
                                                 formats.index(last) if last in formats else 0, False)
        if not ok:
            return
        app_settings().setValue("export/mesh_format", fmt)
        target, ext = Path(folder), "." + fmt.lower()

        def write(scratch: Path) -> dict:
            out = {}
            for name, mesh in meshes.items():
                file_name = f"{file_stem(name)}{ext}"
                export_mesh(mesh, scratch / file_name)
                out[scratch / file_name] = target / file_name
            return out

        self._start_export(f"Writing {len(meshes)} component meshes…", target, write)

    def _start_export(self, title: str, folder: Path, write: Callable[[Path], dict]) -> None:
        from hullplanner_app.core.base.atomic import check_writable

        if self.export_jobs.running:
            self.statusBar().showMessage("Still writing the previous export…", 3000)
            return
        try:
            check_writable(folder / "export")
        except InputError as exc:
            self.show_error(str(exc).replace(str(folder / "export"), str(folder)))
            return
        self.export_jobs.start(write_export, folder, write, what=title.rstrip("…"), on_finished=self._export_done)

    def _export_done(self, paths: list) -> None:
        self.statusBar().showMessage("Wrote " + ", ".join(Path(p).name for p in paths), 6000)
        self.last_export = paths


def _asked(doc):
    """Mark a document whose import options were answered (it is not asked again)."""
    doc.asked = True
    return doc


def _one(figures: dict, final: Path) -> dict:
    """{written scratch file: final path} for one exported file."""
    return {Path(figures["out"]): final}
