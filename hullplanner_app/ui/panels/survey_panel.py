"""The Survey panel: what was loaded, and how the points are coloured."""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.document.project import Project
from hullplanner_app.core.survey.survey import SPECKLE

COLOURINGS = {
    "intensity": "Echo intensity",
    "height": "Depth (z)",
    "frame": "Survey frame (time)",
    "truth": "Truth label (simulated)",
    "component": "Component",
}


def _imported(project: Project) -> str:
    """The import options of the cloud (units, axes, matrix) and the transformations applied since."""
    from hullplanner_app.core.io.import_transform import ImportTransform
    from hullplanner_app.core.document.project import TRANSFORM_EDIT

    record = project.source.get("import_transform")
    text = ImportTransform.from_record(record).describe() if record else "–"
    moved = sum(e.layer == TRANSFORM_EDIT for e in project.history.edits[:project.history.position])
    if moved:
        text += f"; then {moved} transformation{'s' if moved > 1 else ''} (Edit > Apply Transformation)"
    return text


class SurveyPanel(QtWidgets.QWidget):
    """Figures of the loaded survey and the display controls of its cloud."""

    display_changed = QtCore.Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        self.project: Project | None = None
        self._figures_of: PointCloud | None = None  # the cloud _figures describe
        self._figures: dict = {}
        form = QtWidgets.QFormLayout(self)
        self.labels: dict[str, QtWidgets.QLabel] = {}
        for key, text in (("source", "Source"), ("frames", "Frames"), ("duration", "Survey time"),
                          ("points", "Points"), ("kept", "Kept"), ("bbox", "Extent"), ("noise", "Noise (truth)"),
                          ("imported", "Imported as")):
            label = QtWidgets.QLabel("–")
            label.setTextInteractionFlags(QtCore.Qt.TextSelectableByMouse)
            label.setWordWrap(True)
            self.labels[key] = label
            form.addRow(text, label)
        self.colour_by = QtWidgets.QComboBox()
        self.colour_by.setToolTip("What the colours of the points show")
        self.colour_by.currentIndexChanged.connect(lambda *_: self.display_changed.emit())
        form.addRow("Colour by", self.colour_by)
        self.size = QtWidgets.QDoubleSpinBox()
        self.size.setRange(1.0, 10.0)
        self.size.setSingleStep(0.5)
        self.size.setValue(2.0)
        self.size.setToolTip("Size of the points on screen, in pixels")
        self.size.valueChanged.connect(lambda *_: self.display_changed.emit())
        form.addRow("Point size", self.size)
        self.truth_box = QtWidgets.QCheckBox("Show ground-truth mesh")
        self.truth_box.setToolTip("Overlay the true hull a simulated survey was made from")
        self.truth_box.toggled.connect(lambda *_: self.display_changed.emit())
        form.addRow(self.truth_box)
        self.set_project(None)

    def set_project(self, project: Project | None) -> None:
        self.project = project
        cloud = None if project is None else project.cloud
        current = self.colour_by.currentData()
        self.colour_by.blockSignals(True)
        self.colour_by.clear()
        if cloud is not None:
            for key, text in COLOURINGS.items():
                if key in ("intensity", "frame", "truth") and key not in cloud.attributes:
                    continue
                self.colour_by.addItem(text, key)
            index = self.colour_by.findData(current)
            self.colour_by.setCurrentIndex(max(index, 0))
        self.colour_by.blockSignals(False)
        has_truth = project is not None and project.ground_truth is not None
        self.truth_box.setEnabled(has_truth)
        if not has_truth:
            self.truth_box.setChecked(False)
        self.update_figures()

    def _cloud_figures(self, cloud: PointCloud) -> dict:
        """The size and noise share of a cloud, computed once per cloud (its points never
        change; every edit of the project shows the figures again)."""
        if self._figures_of is not cloud:
            lo, hi = cloud.bounds()
            figures = {"bbox": " × ".join(f"{v:.1f}" for v in hi - lo) + " m"}
            truth = cloud.attributes.get("truth")
            if truth is not None:
                figures["noise"] = f"{100 * np.mean(truth >= SPECKLE):.1f} % of points"
            self._figures_of, self._figures = cloud, figures
        return self._figures

    def update_figures(self) -> None:
        p = self.project
        values = dict.fromkeys(self.labels, "–")
        if p is not None:
            values["source"] = next(iter(p.source.values()), p.name) if p.source else p.name
            if p.survey is not None:
                values["frames"] = f"{p.survey.n_frames:,}"
                if p.survey.n_frames:
                    values["duration"] = f"{p.survey.time_s[-1] / 60:.1f} min"
            if p.cloud is not None:
                n = len(p.cloud)
                kept = int(p.layers["keep"].sum())
                values["points"] = f"{n:,}"
                values["kept"] = f"{kept:,} ({100 * kept / max(n, 1):.1f} %)"
                values.update(self._cloud_figures(p.cloud))
            values["imported"] = _imported(p)
        for key, text in values.items():
            self.labels[key].setText(str(text))

    def show_colouring(self, key: str) -> None:
        index = self.colour_by.findData(key)
        if index >= 0:
            self.colour_by.setCurrentIndex(index)

    def point_size(self) -> float:
        return self.size.value()

    def show_ground_truth(self) -> bool:
        return self.truth_box.isChecked()

    def colouring(self, cloud: PointCloud):
        """(scalars, title, colour map, limits, categorical) for the chosen colouring."""
        key = self.colour_by.currentData() or "height"
        if key == "intensity":
            return cloud.attributes["intensity"].astype(np.float32), "Intensity", "viridis", (0, 255), False
        if key == "frame":
            return cloud.attributes["frame"].astype(np.float32), "Frame", "turbo", None, False
        if key == "component" and self.project is not None:
            colours = {c.id: c.color for c in self.project.components}
            layer = self.project.layers["component"]
            rgb = np.full((len(layer), 3), 0.55, np.float32)
            for cid, colour in colours.items():
                rgb[layer == cid] = colour
            return (rgb * 255).astype(np.uint8), "Component", None, None, False
        if key == "truth":
            truth = cloud.attributes["truth"].astype(np.int32)
            # components 0..n, noise kinds shown after them
            codes = np.where(truth >= SPECKLE, truth - SPECKLE + 10, truth).astype(np.float32)
            return codes, "Truth", "tab20", (0, 19), False
        return cloud.points[:, 2].astype(np.float32), "Depth (m)", "cividis", None, False
