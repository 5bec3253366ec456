"""The Cleaning panel: automatic filters and hand cropping; every operation is one undoable edit."""

from __future__ import annotations

import numpy as np
from PySide6 import QtWidgets

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.cleaning import cleaning
from hullplanner_app.ui import clean_work
from hullplanner_app.ui.jobs import JobPanel
from hullplanner_app.ui.view.viewport import REMOVED
from hullplanner_app.ui.widgets.histogram import Histogram
from hullplanner_app.ui.widgets.spin import dspin, ispin
from hullplanner_app.ui.widgets.tips import label


class CleaningPanel(JobPanel):
    """Filters change the project's keep layer through ``window.record``. The filters and
    Auto clean run in a worker process (ui/clean_work.py: on a thread, numpy's sorts held
    the GIL for 30-70 ms at a time beside the window), the pass alignment on a worker thread
    (scipy's neighbour searches release the GIL), with progress and Cancel in the panel; the
    result is recorded as an edit when it arrives, unless the project changed meanwhile."""

    def __init__(self, window):
        super().__init__(window, "cleaning")
        d = cleaning.CleanSettings()
        layout = QtWidgets.QVBoxLayout(self)

        # intensity threshold with the survey's histogram
        group = QtWidgets.QGroupBox("Echo intensity")
        g = QtWidgets.QVBoxLayout(group)
        self.histogram = Histogram()
        self.histogram.setToolTip("Echo intensities of the kept points (counts on a log scale); the red line is "
                                  "the minimum below which Apply threshold removes points")
        g.addWidget(self.histogram)
        row = QtWidgets.QHBoxLayout()
        self.threshold = ispin(d.min_intensity, 0, 255, "Points with a weaker echo than this are removed")
        self.threshold.valueChanged.connect(self.histogram.set_marker)  # only the red line moves
        apply_threshold = self.threshold_button = QtWidgets.QPushButton("Apply threshold")
        apply_threshold.clicked.connect(self.apply_threshold)
        apply_threshold.setToolTip("Remove the kept points whose echo is weaker than the minimum (one undoable edit)")
        row.addWidget(label("Minimum (0-255)", "The weakest echo intensity kept, on the sonar's 0-255 scale"))
        row.addWidget(self.threshold)
        row.addWidget(apply_threshold)
        g.addLayout(row)
        layout.addWidget(group)

        # automatic filters
        group = QtWidgets.QGroupBox("Filters")
        form = QtWidgets.QGridLayout(group)
        self.strong = ispin(d.strong_intensity, 1, 255, "An echo at least this strong counts as the first real return of a beam")
        self.after = dspin(d.after_m, 0.01, 5.0, 0.05, 2, " m", "Keep points up to this far beyond the first return")
        b = QtWidgets.QPushButton("Second returns")
        b.setToolTip("Keep only the first strong return along each beam: removes multipath ghosts behind the hull")
        b.clicked.connect(self.apply_second_return)
        form.addWidget(label("Strong echo (0-255), after (m)", "The intensity a first real return has at least "
                             "(0-255), and how far beyond it along the beam points are kept (metres)"), 0, 0)
        form.addWidget(self.strong, 0, 1)
        form.addWidget(self.after, 0, 2)
        form.addWidget(b, 0, 3)
        self.radius = dspin(d.radius_m, 0.01, 5.0, 0.01, 2, " m", "Neighbourhood radius, metres")
        self.neighbours = ispin(d.min_neighbours, 1, 200, "Points with fewer neighbours within the radius are removed")
        b = QtWidgets.QPushButton("Isolated points")
        b.setToolTip("Radius filter: removes speckle and stray returns that have few neighbours")
        b.clicked.connect(self.apply_radius)
        form.addWidget(label("Radius (m), neighbours", "The neighbourhood radius (metres) and the fewest neighbours "
                             "within it a point keeps"), 1, 0)
        form.addWidget(self.radius, 1, 1)
        form.addWidget(self.neighbours, 1, 2)
        form.addWidget(b, 1, 3)
        self.k = ispin(d.statistical_k, 2, 200, "Neighbours each point's mean distance is measured over (a count)")
        self.std = dspin(d.std_ratio, 0.1, 10.0, 0.1, 1, " σ", "Points whose mean neighbour distance is this many standard deviations above average are removed")
        b = QtWidgets.QPushButton("Outliers")
        b.setToolTip("Statistical outlier filter")
        b.clicked.connect(self.apply_statistical)
        form.addWidget(label("Neighbours k, σ ratio", "k: the neighbours each point is compared with (a count); "
                             "σ ratio: how many standard deviations above the average mean neighbour distance a "
                             "point may lie before it is removed"), 2, 0)
        form.addWidget(self.k, 2, 1)
        form.addWidget(self.std, 2, 2)
        form.addWidget(b, 2, 3)
        self.first_frame = ispin(0, 0, 10**7, "First survey frame to keep")
        self.last_frame = ispin(0, 0, 10**7, "Last survey frame to keep")
        b = QtWidgets.QPushButton("Keep frames")
        b.setToolTip("Remove every point measured outside this frame range")
        b.clicked.connect(self.apply_frames)
        form.addWidget(label("Frames (first, last)", "The survey's sonar frames to keep, by number (0 is the first "
                             "frame); the points of every other frame are removed"), 3, 0)
        form.addWidget(self.first_frame, 3, 1)
        form.addWidget(self.last_frame, 3, 2)
        form.addWidget(b, 3, 3)
        self.auto_button = QtWidgets.QPushButton("Auto clean")
        self.auto_button.setToolTip("Threshold, second returns, isolated points and outliers with the settings above, "
                                    "one edit each")
        self.auto_button.clicked.connect(self.apply_auto)
        form.addWidget(self.auto_button, 4, 0, 1, 4)
        layout.addWidget(group)

        # hand cropping
        group = QtWidgets.QGroupBox("Hand crop")
        g = QtWidgets.QGridLayout(group)
        self.lasso_button = QtWidgets.QPushButton("Lasso (L)")
        self.lasso_button.setCheckable(True)
        self.lasso_button.setToolTip("Draw round points on the screen with the left mouse button; Esc leaves the lasso")
        self.box_button = QtWidgets.QPushButton("Box (B)")
        self.box_button.setCheckable(True)
        self.box_button.setToolTip("Show a box to drag round points; then Keep inside or Remove inside")
        self.box_button.toggled.connect(self._toggle_box)
        self.keep_inside = QtWidgets.QRadioButton("Keep inside")
        self.remove_inside = QtWidgets.QRadioButton("Remove inside")
        self.remove_inside.setChecked(True)
        self.keep_inside.setToolTip("Apply box keeps only the kept points inside the box")
        self.remove_inside.setToolTip("Apply box removes the kept points inside the box")
        apply_box = QtWidgets.QPushButton("Apply box")
        apply_box.setToolTip("Keep or remove the points inside the box (one undoable edit)")
        apply_box.clicked.connect(self.apply_box)
        reset = QtWidgets.QPushButton("Reset (keep all)")
        reset.setToolTip("Bring back every point (undoable)")
        reset.clicked.connect(self.reset)
        g.addWidget(self.lasso_button, 0, 0)
        g.addWidget(self.box_button, 0, 1)
        g.addWidget(apply_box, 0, 2)
        g.addWidget(self.keep_inside, 1, 0)
        g.addWidget(self.remove_inside, 1, 1)
        g.addWidget(reset, 1, 2)
        layout.addWidget(group)

        # navigation drift
        group = QtWidgets.QGroupBox("Navigation")
        g = QtWidgets.QHBoxLayout(group)
        self.align_button = QtWidgets.QPushButton("Align passes (Ctrl+Shift+A)")
        self.align_button.setShortcut("Ctrl+Shift+A")
        self.align_button.setToolTip("Correct navigation drift: move each stretch of the track so that the passes "
                                     "that saw the same plating agree (uses the kept points; clean first)")
        self.align_button.clicked.connect(self.align_passes)
        g.addWidget(self.align_button)
        layout.addWidget(group)
        self.add_job_controls(layout, None)  # Cancel, progress and status of the filters, Auto clean, alignment

        self.summary = QtWidgets.QLabel()
        self.summary.setWordWrap(True)
        self.summary.setToolTip("Points kept and removed by the edits so far (counts). With a simulated survey's "
                                "truth: precision, the share of removed points that were noise; recall, the share "
                                "of the noise removed; surface points lost, the share of hull points removed (%)")
        self.show_removed = QtWidgets.QCheckBox("Show removed points")
        self.show_removed.setToolTip("Draw the points the edits removed, in orange beside the kept ones, to judge a "
                                     "filter or a crop (the layer 'Points (removed)' of the Layers list; saved with "
                                     "the project)")
        self.show_removed.toggled.connect(self._show_removed)
        window.viewport.styles_changed.connect(self._sync_show_removed)  # the Layers list can show them too
        layout.addWidget(self.summary)
        layout.addWidget(self.show_removed)
        layout.addStretch(1)

        window.bind_lasso(self, self.lasso_button,
                          lambda inside, polygon: self._crop(inside, "lasso", {"polygon_px": polygon.round(1).tolist()}))

    # -- state ----------------------------------------------------------------
    @property
    def project(self):
        return self.window.project

    def _show_removed(self, on: bool) -> None:
        self.window.layer_list.set_visible(REMOVED, on)

    def _sync_show_removed(self) -> None:
        self.show_removed.blockSignals(True)  # as the Layers list has it (the project's looks)
        self.show_removed.setChecked(bool(self.window.viewport.style_of(REMOVED).get("visible", True)))
        self.show_removed.blockSignals(False)

    def refresh(self) -> None:
        """Show the project's kept / removed counts and noise scores; redraw the histogram."""
        self._sync_show_removed()
        cloud = self.project.cloud
        if cloud is None:
            self.summary.setText("No points loaded.")
            self.histogram.set_data(None, None)
            return
        keep = self.project.layers["keep"]
        n, kept = len(cloud), int(keep.sum())
        text = f"<b>{kept:,}</b> kept, <b>{n - kept:,}</b> removed of {n:,} points"
        truth = cloud.attributes.get("truth")
        if truth is not None:
            s = cleaning.noise_scores(truth, keep)
            pct = lambda v: "–" if v is None else f"{100 * v:.1f} %"  # noqa: E731
            text += (f"<br>Noise removal (truth): precision {pct(s['noise_precision'])}, "
                     f"recall {pct(s['noise_recall'])}; surface points lost {pct(s['surface_lost'])}")
        self.summary.setText(text)
        frames = cloud.attributes.get("frame")
        if frames is not None and len(frames):
            top = int(frames.max())
            if self.last_frame.maximum() != top:
                self.first_frame.setRange(0, top)
                self.last_frame.setRange(0, top)
                self.last_frame.setValue(top)
        self._draw_histogram()

    def _draw_histogram(self) -> None:
        """The kept points' intensities with the threshold."""
        cloud = self.project.cloud
        if cloud is not None and "intensity" in cloud.attributes:
            self.histogram.set_data(*cleaning.intensity_histogram(
                cloud.attributes["intensity"][self.project.layers["keep"]]))
        else:
            self.histogram.set_data(None, None)
        self.histogram.set_marker(self.threshold.value())

    def _need_cloud(self) -> bool:
        if self.project.cloud is None:
            self.window.show_error("Open a survey or a point cloud first.")
            return False
        return True

    def _record(self, new_keep: np.ndarray, kind: str, label: str, params: dict) -> None:
        try:  # an edit that would leave no point is a slip (a box beside the cloud): refuse it
            cleaning.check_keeps_points(self.project.layers["keep"], new_keep, label.split(":")[0],
                                        self.project.cloud.points)
        except InputError as exc:
            self.window.show_error(str(exc))
            return
        removed = int(self.project.layers["keep"].sum() - new_keep.sum())
        self.window.record("keep", new_keep, kind, label.format(removed=f"{removed:,}"), params)

    # -- operations -----------------------------------------------------------
    def apply_threshold(self) -> None:
        if not self._need_cloud():
            return
        cloud = self.project.cloud
        if "intensity" not in cloud.attributes:
            self.window.show_error("This cloud has no echo intensities, so it cannot be thresholded.")
            return
        t = self.threshold.value()
        new = self.project.layers["keep"] & cleaning.threshold_mask(cloud.attributes["intensity"], t)
        self._record(new, "threshold", f"Threshold {t}: removed {{removed}} points", {"min_intensity": t})

    def _guarded(self, func, args: tuple, kind, label, params, mode: str = "process") -> None:
        """Run ``func(*args)`` (the new keep layer) in a worker process (ui/clean_work.py);
        record it as one edit when it arrives."""
        self.start_edit_job(func, *args, mode=mode, what=label.split(":")[0],
                            apply=lambda new: self._record(new, kind, label, params))

    def _inputs(self):
        """The cloud's points and the filters' attributes, and a copy of the keep layer."""
        points, attributes = clean_work.cleaning_inputs(self.project.cloud)
        return points, attributes, self.project.layers["keep"].copy()

    def apply_second_return(self) -> None:
        if not self._need_cloud():
            return
        p = {"strong_intensity": self.strong.value(), "after_m": self.after.value()}
        points, attributes, keep = self._inputs()
        self._guarded(clean_work.second_return_job, (points, attributes, keep, p["strong_intensity"],
                                                     cleaning.CleanSettings().before_m, p["after_m"]),
                      "second-return", "Second returns: removed {removed} points", p)

    def apply_radius(self) -> None:
        if not self._need_cloud():
            return
        p = {"radius_m": self.radius.value(), "min_neighbours": self.neighbours.value()}
        points, _attributes, keep = self._inputs()
        self._guarded(clean_work.radius_job, (points, keep, p["radius_m"], p["min_neighbours"]),
                      "radius", "Isolated points: removed {removed} points", p)

    def apply_statistical(self) -> None:
        if not self._need_cloud():
            return
        p = {"k": self.k.value(), "std_ratio": self.std.value()}
        points, _attributes, keep = self._inputs()
        self._guarded(clean_work.statistical_job, (points, keep, p["k"], p["std_ratio"]),
                      "statistical", "Outliers: removed {removed} points", p)

    def apply_frames(self) -> None:
        if not self._need_cloud():
            return
        p = {"first": self.first_frame.value(), "last": self.last_frame.value()}
        cloud, keep = self.project.cloud, self.project.layers["keep"].copy()
        # one comparison over the frames (a few ms): a thread, no process start
        self._guarded(lambda emit: keep & cleaning.frame_range_mask(cloud, p["first"], p["last"]), (), "frames",
                      "Frames {first}-{last}: removed {{removed}} points".format(**p), p, mode="thread")

    def apply_auto(self) -> None:
        """Threshold, second returns, isolated points and outliers in a worker process; one edit each."""
        if not self._need_cloud():
            return
        points, attributes, keep = self._inputs()

        def apply(steps) -> None:  # one undoable edit per step, the view refreshed once
            self.window.record_edits([("keep", step.keep, step.name, step.label, step.params) for step in steps])
            self.status.setText(f"Auto clean: {len(steps)} steps, {int(self.project.layers['keep'].sum()):,} points "
                                "kept.")

        self.start_edit_job(clean_work.auto_clean_job, points, attributes, self.settings(), keep, mode="process",
                            what="Auto clean", apply=apply)

    def align_passes(self) -> None:
        """Estimate the drift correction on a worker thread (scipy releases the GIL), with progress and Cancel."""
        from hullplanner_app.core.survey.navigation import ALIGN_LABEL, drift_corrected_points

        if not self._need_cloud() or self.running:
            return
        cloud, keep = self.project.cloud, self.project.layers["keep"].copy()

        def work(emit):
            return drift_corrected_points(cloud, keep, progress=emit.progress_callback("Aligning the survey's passes…"),
                                          cancel=emit.is_set)

        def apply(result) -> None:
            moved, figures = result
            label = f"{ALIGN_LABEL}: moved points by up to {figures.get('max_shift_m', 0.0) * 100:.1f} cm"
            if figures.get("pair_rms_before_m") is not None:
                label += (f", pass mismatch {figures['pair_rms_before_m'] * 100:.1f} -> "
                          f"{figures['pair_rms_after_m'] * 100:.1f} cm")
            self.window.record("points", moved, "align", label, figures)
            self.status.setText(label + ".")

        self.start_edit_job(work, what="Alignment", apply=apply)

    def settings(self) -> cleaning.CleanSettings:
        from dataclasses import replace

        return replace(cleaning.CleanSettings(), min_intensity=self.threshold.value(),
                       strong_intensity=self.strong.value(), after_m=self.after.value(), radius_m=self.radius.value(),
                       min_neighbours=self.neighbours.value(), statistical_k=self.k.value(),
                       std_ratio=self.std.value())

    def reset(self) -> None:
        if self._need_cloud():
            n = len(self.project.cloud)
            self.window.record("keep", np.ones(n, bool), "reset", "Reset: kept every point", {})

    # -- hand tools -----------------------------------------------------------
    def _crop(self, inside: np.ndarray, kind: str, params: dict) -> None:
        keep = self.project.layers["keep"]
        hidden = keep & ~self.window.shown_points()  # a hidden component's points: not cropped, as they are not seen
        if self.keep_inside.isChecked():
            new, verb = keep & (inside | hidden), "kept inside"
        else:
            new, verb = keep & ~(inside & ~hidden), "removed inside"
        params = dict(params, mode="keep-inside" if self.keep_inside.isChecked() else "remove-inside")
        self._record(new, kind, f"{kind.capitalize()} ({verb}): removed {{removed}} points", params)

    def _toggle_box(self, on: bool) -> None:
        box = self.window.box
        if on and self.project.cloud is not None:
            pts = self.project.cloud.points[self.project.layers["keep"]]
            if len(pts):
                lo, hi = np.percentile(pts, [5, 95], axis=0)
                box.show(lo, hi)
        else:
            box.hide()

    def apply_box(self) -> None:
        box = self.window.box
        if not box.active:
            self.window.show_error("Show the box first (Box button), drag it round the points, then apply it.")
            return
        self._crop(box.inside(self.project.cloud.points), "box", {"lo": box.bounds[0].tolist(), "hi": box.bounds[1].tolist()})

