"""The Survey panel: what was loaded, and how the points are coloured (over which range)."""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document.project import Project
from hullplanner_app.core.document.results import site_of
from hullplanner_app.core.survey.site import Site
from hullplanner_app.core.survey.survey import SPECKLE
from hullplanner_app.ui.widgets.tips import explain

# colourings by a number with a display range (the others are categories)
RANGED = {"intensity": "", "height": " m", "frame": ""}
ROBUST = (2.0, 98.0)  # the percentiles of the kept points an automatic depth range spans

# the figures shown: key, label (with the unit where the value has none), what it is
FIGURES = (
    ("source", "Source", "The survey folder or file the points came from"),
    ("frames", "Frames (count)", "Sonar frames (pings) in the survey"),
    ("duration", "Survey time (min)", "Time from the survey's first frame to its last, in minutes"),
    ("points", "Points (count)", "Points extracted from the survey's frames"),
    ("kept", "Kept (count, %)", "Points the cleaning edits keep, and their share of all points"),
    ("bbox", "Extent (x × y × z)", "Size of the points' bounding box along the hull frame's x (starboard), "
                                   "y (bow) and z (up) axes, in metres"),
    ("noise", "Noise (truth, %)", "Share of the points a simulated survey made as noise (speckle, multipath, "
                                  "fish), from its truth labels"),
    ("imported", "Imported as", "The units, axes and matrix the file was read with, and the transformations "
                                "applied since (Edit > Apply Transformation)"),
)

COLOURINGS = {
    "intensity": "Echo intensity",
    "height": "Depth below the surface",
    "frame": "Survey time",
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
        for key, text, tip in FIGURES:
            label = QtWidgets.QLabel("–")
            label.setTextInteractionFlags(QtCore.Qt.TextSelectableByMouse)
            label.setWordWrap(True)
            self.labels[key] = label
            form.addRow(text, label)
            explain(form, label, tip)
        self.colour_by = QtWidgets.QComboBox()
        self.colour_by.setToolTip("What the colours of the points show")
        self.colour_by.currentIndexChanged.connect(lambda *_: self.display_changed.emit())
        form.addRow("Colour by", self.colour_by)
        explain(form, self.colour_by, "What the colours of the points show: echo intensity (0-255), depth below "
                "the water surface (m), survey time (s from the start; frame number when the times are not "
                "known), the simulation's truth label, or the component")
        self._ranges: dict[str, tuple[float, float]] = {}  # colouring: the operator's range (absent: automatic)
        self._auto: tuple | None = None  # (key of the inputs, the automatic ranges)
        self._surface_shown: float | None = None  # the water surface the depth colours were made for
        range_row = QtWidgets.QHBoxLayout()
        self.range_low, self.range_high = QtWidgets.QDoubleSpinBox(), QtWidgets.QDoubleSpinBox()
        for box, end in ((self.range_low, "lowest"), (self.range_high, "highest")):
            box.setRange(-1e6, 1e6)
            box.setDecimals(2)
            box.setKeyboardTracking(False)  # a typed number applies on Enter, not at every digit
            box.setToolTip(f"The value the {end} colour of the scale stands for; points beyond it take that colour")
            box.valueChanged.connect(self._range_edited)
            range_row.addWidget(box, 1)
        self.range_auto = QtWidgets.QPushButton("Auto")
        self.range_auto.setCheckable(True)
        self.range_auto.setChecked(True)
        self.range_auto.setToolTip("The range from the data: depth over the 2nd to 98th percentile of the kept "
                                   "points, intensity 0-255, survey time first to last")
        self.range_auto.clicked.connect(self._range_auto_clicked)
        range_row.addWidget(self.range_auto)
        form.addRow("Colour range", range_row)
        self.range_label = form.labelForField(range_row)  # its unit follows the colouring (_show_range)
        self.range_label.setToolTip("The values the colour scale's ends stand for, in the colouring's "
                                                 "unit (m for depth, s for survey time, 0-255 for intensity)")
        self.colour_by.currentIndexChanged.connect(lambda *_: self._show_range())
        self.size = QtWidgets.QDoubleSpinBox()
        self.size.setRange(1.0, 10.0)
        self.size.setSingleStep(0.5)
        self.size.setValue(2.0)
        self.size.setToolTip("Size of the points on screen, in pixels")
        self.size.valueChanged.connect(lambda *_: self.display_changed.emit())
        self.size.setSuffix(" px")
        form.addRow("Point size", self.size)
        explain(form, self.size, "Size of the points on screen, in pixels")
        self.truth_box = QtWidgets.QCheckBox("Show ground-truth mesh")
        self.truth_box.setToolTip("Overlay the true hull a simulated survey was made from")
        self.truth_box.toggled.connect(lambda *_: self.display_changed.emit())
        form.addRow(self.truth_box)
        self.set_project(None)

    def set_project(self, project: Project | None) -> None:
        if project is not self.project:
            self._ranges.clear()  # another survey: its own ranges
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
        self._show_range()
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
                    values["duration"] = f"{p.survey.time_s[-1] / 60:.1f}"
            if p.cloud is not None:
                n = len(p.cloud)
                kept = int(p.layers["keep"].sum())
                values["points"] = f"{n:,}"
                values["kept"] = f"{kept:,} ({100 * kept / max(n, 1):.1f} %)"
                values.update(self._cloud_figures(p.cloud))
            values["imported"] = _imported(p)
        for key, text in values.items():
            self.labels[key].setText(str(text))
        key = self.colour_by.currentData()
        moved = key == "height" and self._surface_shown is not None and self._site().surface_z_m != self._surface_shown
        if key in RANGED and key not in self._ranges or moved:
            self._show_range()  # the automatic range of the points kept now
        if moved:
            self.display_changed.emit()  # the water surface moved (Planner panel): new depths

    # -- the colour range ---------------------------------------------------
    def _site(self) -> Site:
        try:
            return Site() if self.project is None else site_of(self.project)
        except InputError:
            return Site()  # a damaged stored site: the Planner panel says so; depth from z = 0 meanwhile

    def auto_range(self, key: str) -> tuple[float, float] | None:
        """The range a colouring takes from the data: depth below the surface over the
        kept points' 2nd to 98th percentile (the noise's far points would make the hull
        one colour), intensity 0-255, survey time first to last. Computed once per cloud,
        kept points and water surface."""
        p = self.project
        if p is None or p.cloud is None or key not in RANGED:
            return None
        if key == "intensity":
            return 0.0, 255.0
        keep = p.layers["keep"]
        inputs = (id(p.cloud.points), hash(keep.tobytes()), self._site().surface_z_m)
        if self._auto is None or self._auto[0] != inputs:
            self._auto = (inputs, {})
        ranges = self._auto[1]
        if key not in ranges:
            if key == "height":
                z = p.cloud.points[keep, 2] if keep.any() else p.cloud.points[:, 2]
                lo, hi = (np.percentile(self._site().depth_m(z), ROBUST) if len(z) else (0.0, 1.0))
            else:
                values = self._frame_values(p.cloud)[0]
                values = values[keep] if keep.any() else values
                lo, hi = (float(values.min()), float(values.max())) if len(values) else (0.0, 1.0)
            ranges[key] = (float(lo), float(hi) if hi > lo else float(lo) + 1.0)
        return ranges[key]

    def colour_range(self, key: str | None = None) -> tuple[float, float] | None:
        """The range colouring ``key`` (the current one by default) shows: the operator's, or the automatic one."""
        key = key or self.colour_by.currentData() or "height"
        return self._ranges.get(key) or self.auto_range(key)

    def set_colour_range(self, low: float | None, high: float | None = None) -> None:
        """The current colouring's range (``low`` None: automatic again), shown at once."""
        key = self.colour_by.currentData()
        if key not in RANGED:
            return
        if low is None:
            self._ranges.pop(key, None)
        else:
            self._ranges[key] = (float(low), float(high))
        self._show_range()
        self.display_changed.emit()

    def _show_range(self) -> None:
        """The range fields follow the current colouring (off for categories)."""
        key = self.colour_by.currentData()
        ranged = key in RANGED and self.project is not None and self.project.cloud is not None
        for widget in (self.range_low, self.range_high, self.range_auto):
            widget.setEnabled(ranged)
        if key == "height":
            self._surface_shown = self._site().surface_z_m
        if not ranged:
            self.range_label.setText("Colour range (off)")  # categories, or no points: no range
            return
        low, high = self.colour_range(key)
        suffix = " s" if key == "frame" and self._frame_times(self.project.cloud) is not None else RANGED[key]
        self.range_label.setText(f"Colour range ({suffix.strip() or ('0-255' if key == 'intensity' else 'number')})")
        for box, value in ((self.range_low, low), (self.range_high, high)):
            box.blockSignals(True)
            box.setSuffix(suffix)
            box.setSingleStep(0.1 if key == "height" else 1.0)
            box.setValue(value)
            box.blockSignals(False)
        self.range_auto.setChecked(key not in self._ranges)

    def _range_edited(self, *_) -> None:
        low, high = self.range_low.value(), self.range_high.value()
        if high <= low:  # the other end moves along: a scale always runs low to high
            step = self.range_low.singleStep()
            low, high = (low, low + step) if self.sender() is self.range_low else (high - step, high)
        self.set_colour_range(low, high)

    def _range_auto_clicked(self, checked: bool) -> None:
        if checked:
            self.set_colour_range(None)
        else:  # the automatic range, kept from now on as the operator's
            self.set_colour_range(*self.colour_range())

    def show_colouring(self, key: str) -> None:
        index = self.colour_by.findData(key)
        if index >= 0:
            self.colour_by.setCurrentIndex(index)

    def point_size(self) -> float:
        return self.size.value()

    def show_ground_truth(self) -> bool:
        return self.truth_box.isChecked()

    def _frame_times(self, cloud: PointCloud) -> np.ndarray | None:
        """The survey's frame times when they cover the cloud's frame numbers; None where
        they are not known (a cloud file with frame numbers only)."""
        frames = cloud.attributes["frame"]
        survey = None if self.project is None else self.project.survey
        times = None if survey is None else np.asarray(survey.time_s, np.float64)
        if times is None or not len(times) or not len(frames) or int(frames.min()) < 0 or \
                int(frames.max()) >= len(times):
            return None
        return times

    def _frame_values(self, cloud: PointCloud) -> tuple[np.ndarray, str]:
        """Each point's survey time in seconds from the start (its frame's time), and the
        colour bar's title; the frame number where the survey's times are not known."""
        frames, times = cloud.attributes["frame"], self._frame_times(cloud)
        if times is None:
            return frames.astype(np.float32), "Frame"
        return (times[frames] - times[0]).astype(np.float32), "Survey time (s)"

    def colouring(self, cloud: PointCloud):
        """(scalars, title, colour map, limits, categorical) for the chosen colouring."""
        key = self.colour_by.currentData() or "height"
        clim = self.colour_range(key) if key in RANGED else None
        if key == "intensity":
            return cloud.attributes["intensity"].astype(np.float32), "Intensity", "viridis", clim, False
        if key == "frame":
            values, title = self._frame_values(cloud)
            return values, title, "turbo", clim, False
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
        depth = self._site().depth_m(cloud.points[:, 2]).astype(np.float32)
        return depth, "Depth (m)", "YlGnBu", clim, False  # shallow pale yellow, deep dark blue
