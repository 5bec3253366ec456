"""The Uncertainty panel: GPIS variance on the final mesh, recoloured live by sliders.

Moving a slider starts a job on a worker thread (numpy's linear algebra releases the
GIL, so the window stays responsive): first the coarse preview, then the full
result, which replaces it. A newer slider value cancels the older job, which stops
at its next chunk. The full result is stored in the project (results "uncertainty").
A side-by-side dialog shows the variance with and without augmented inputs (the
published Fig. 4).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document.results import FINAL_MESH as FINAL
from hullplanner_app.core.document.results import UNCERTAINTY, inputs_for
from hullplanner_app.ui.jobs import JobPanel, JobRunner

LAYER = "uncertainty"
CMAP = "coolwarm"  # blue low, red high
BAR_TITLE = "Norm. variance"  # on the colour scale chosen in the panel (log by default)


class LogSlider(QtWidgets.QWidget):
    """A horizontal slider over [lo, hi] on a log scale, paired with a spin box: drag for
    a quick look, type for an exact value (kept as typed, not rounded to a slider step)."""

    valueChanged = QtCore.Signal(float)

    def __init__(self, lo: float, hi: float, value: float, steps: int = 80, parent=None):
        super().__init__(parent)
        self.lo, self.hi, self.steps = math.log10(lo), math.log10(hi), steps
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.slider = QtWidgets.QSlider(QtCore.Qt.Horizontal)
        self.slider.setRange(0, steps)
        self.slider.setPageStep(max(1, steps // 10))
        self.box = QtWidgets.QDoubleSpinBox()
        self.box.setRange(lo, hi)
        self.box.setDecimals(max(3, 1 - math.floor(self.lo)))  # 0.01 shows as 0.010, 0.001 as 0.0010
        self.box.setStepType(QtWidgets.QAbstractSpinBox.AdaptiveDecimalStepType)
        self.box.setKeyboardTracking(False)  # a typed value counts once it is complete (Enter, leaving the box)
        layout.addWidget(self.slider, 1)
        layout.addWidget(self.box)
        self._value = float(value)
        self.slider.valueChanged.connect(self._moved)
        self.box.valueChanged.connect(self._typed)
        self._show()

    def value(self) -> float:
        return self._value

    def setValue(self, value: float) -> None:  # noqa: N802 (Qt's name)
        """Show ``value`` (clamped to the range); valueChanged when it changed, as Qt's own widgets do."""
        old, self._value = self._value, float(min(max(value, 10 ** self.lo), 10 ** self.hi))
        self._show()
        if self._value != old:
            self.valueChanged.emit(self._value)

    def setToolTip(self, tip: str) -> None:  # noqa: N802 (Qt's name)
        super().setToolTip(tip)
        self.slider.setToolTip(tip)
        self.box.setToolTip(tip)

    def _show(self) -> None:
        t = (math.log10(max(self._value, 1e-12)) - self.lo) / (self.hi - self.lo)
        for widget, value in ((self.slider, int(round(min(max(t, 0.0), 1.0) * self.steps))), (self.box, self._value)):
            widget.blockSignals(True)
            widget.setValue(value)
            widget.blockSignals(False)

    def _moved(self, position: int) -> None:
        value = 10 ** (self.lo + (self.hi - self.lo) * position / self.steps)
        self._value = float(f"{value:.3g}")  # a dragged value reads as one: 2.51, not 2.5118864
        self._show()
        self.valueChanged.emit(self._value)

    def _typed(self, value: float) -> None:
        self._value = float(value)
        self._show()
        self.valueChanged.emit(self._value)


class ColourBar(QtWidgets.QLabel):
    """The colour map as a gradient strip, low (blue) to high (red)."""

    def __init__(self, parent=None):
        super().__init__(parent)
        import matplotlib

        rgb = (matplotlib.colormaps[CMAP](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)
        strip = np.ascontiguousarray(np.repeat(rgb[None], 14, axis=0))
        image = QtGui.QImage(strip.data, 256, 14, 3 * 256, QtGui.QImage.Format_RGB888).copy()
        self.setPixmap(QtGui.QPixmap.fromImage(image))
        self.setScaledContents(True)
        self.setFixedHeight(14)
        self.setToolTip("Normalized variance: blue = low (well measured), red = high (uncertain)")


class UncertaintyPanel(JobPanel):
    """GP settings as sliders, Compute, progress, figures and the Fig. 4 comparison."""

    def __init__(self, window):
        super().__init__(window, "gp")
        from hullplanner_app.core.uncertainty.gpis import GPISettings, warm_up

        warm_up()
        self._model = None
        self._model_key = None
        self._poly = None
        self.result = None  # the UncertaintyResult on screen
        self.compare_dialog = None
        self._debounce = QtCore.QTimer(self)
        self._debounce.setSingleShot(True)
        self._debounce.setInterval(40)
        self._debounce.timeout.connect(self.compute)

        d = GPISettings()
        layout = QtWidgets.QVBoxLayout(self)
        intro = QtWidgets.QLabel("Where the mesh is poorly supported by the measurements. Spatial weight: how fast "
                                 "evidence fades with distance (sparsity); normal weight: with a change of surface "
                                 "orientation (variability).")
        intro.setWordWrap(True)
        intro.setToolTip("The Gaussian-process implicit surface (GPIS) of the kept points gives each mesh vertex a "
                         "variance (m²): low where many points measured it, high where none did")
        layout.addWidget(intro)
        form = QtWidgets.QFormLayout()
        self.w_space = LogSlider(0.01, 100.0, d.w_space)
        self.w_space.setToolTip("Kernel weight of x, y, z (1/m²): higher = evidence fades faster with distance")
        form.addRow("Spatial weight (1/m²)", self.w_space)
        form.labelForField(self.w_space).setToolTip(self.w_space.toolTip())
        self.w_normal = LogSlider(0.01, 100.0, d.w_normal)
        self.w_normal.setToolTip("Kernel weight of the normal (no unit: normals are unit vectors): higher = curved "
                                 "and complex parts more uncertain")
        form.addRow("Normal weight (no unit)", self.w_normal)
        form.labelForField(self.w_normal).setToolTip(self.w_normal.toolTip())
        self.sf = LogSlider(0.1, 10.0, d.sf)
        self.sf.setToolTip("Prior standard deviation of the implicit surface, in metres (its value is a signed "
                           "distance); σf² is the variance where nothing was measured")
        form.addRow("σf (m)", self.sf)
        form.labelForField(self.sf).setToolTip(self.sf.toolTip())
        self.sn = LogSlider(0.01, 1.0, d.sn)
        self.sn.setToolTip("Measurement noise standard deviation, in metres")
        form.addRow("σn (m)", self.sn)
        form.labelForField(self.sn).setToolTip(self.sn.toolTip())
        self.k = QtWidgets.QSlider(QtCore.Qt.Horizontal)
        self.k.setRange(5, 200)
        self.k.setValue(d.k)
        self.k_box = QtWidgets.QSpinBox()  # the slider's value, typed exactly
        self.k_box.setRange(5, 200)
        self.k_box.setValue(d.k)
        self.k_box.setKeyboardTracking(False)
        self.k_box.valueChanged.connect(self.k.setValue)
        self.k.valueChanged.connect(lambda v: (self.k_box.blockSignals(True), self.k_box.setValue(v),
                                               self.k_box.blockSignals(False)))
        krow = QtWidgets.QHBoxLayout()
        krow.addWidget(self.k, 1)
        krow.addWidget(self.k_box)
        for widget in (self.k, self.k_box):
            widget.setToolTip("Neighbours of the local GP per vertex, a count of observations (published: 100)")
        form.addRow("Neighbours k (count)", krow)
        form.labelForField(krow).setToolTip(self.k.toolTip())
        self.augmented = QtWidgets.QCheckBox("Augmented inputs (normals)")
        self.augmented.setChecked(d.augmented)
        self.augmented.setToolTip("Use the surface normal as extra GP inputs, so complex parts light up")
        form.addRow(self.augmented)
        self.subsample = QtWidgets.QCheckBox("Merge the points (about one observation per vertex)")
        self.subsample.setChecked(d.points_per_vertex > 0)
        self.subsample.setToolTip("Merge the kept points into about one observation per mesh vertex, each standing "
                                  "for its points' measurements (the published data sets' density; several times "
                                  "faster on a dense survey). Off: the GP conditions on every kept point")
        form.addRow(self.subsample)
        self.live = QtWidgets.QCheckBox("Recompute while the sliders move")
        self.live.setChecked(True)
        self.live.setToolTip("Recompute at every slider move, a quick coarse pass first; off: only on Compute")
        form.addRow(self.live)
        layout.addLayout(form)
        for slider in (self.w_space, self.w_normal, self.sf, self.sn):
            slider.valueChanged.connect(self._changed)
        self.k.valueChanged.connect(lambda v: self._changed())
        self.augmented.toggled.connect(self._changed)
        self.subsample.toggled.connect(self._changed)

        self.add_job_controls(layout, "Compute", "Compute the variance on the final mesh from the kept points",
                              self.compute)
        self.compute_button = self.run_button
        self.status.setTextInteractionFlags(QtCore.Qt.TextSelectableByMouse)
        self.status.setToolTip("A variance is in σf's unit squared (m²) and runs from 0 (certain) to σf² (nothing "
                               "known). J_avg: the variance summed over the hull, each vertex's variance times its "
                               "area (m²), the figure the planner lowers; the mean variance is J_avg over the "
                               "hull's area (m²); J_max: the largest variance of a vertex")
        self.compare_button = QtWidgets.QPushButton("Compare with / without normals…")
        self.compare_button.setToolTip("Side by side: the variance with and without augmented inputs")
        self.compare_button.clicked.connect(self.compare)
        layout.addWidget(self.compare_button)
        self.show_box = QtWidgets.QCheckBox("Show the variance on the mesh")
        self.show_box.setChecked(True)
        self.show_box.setToolTip("Colour the final mesh by the variance (the Uncertainty layer), with its colour "
                                 "bar in the view")
        self.show_box.toggled.connect(lambda *_: self._draw())
        self.scale = QtWidgets.QComboBox()
        self.scale.addItem("log scale", "log")
        self.scale.addItem("linear scale", "linear")
        self.scale.setToolTip("Log: the variance spans decades, from densely measured plating to unsurveyed caps; "
                              "linear: the published normalized variance")
        self.scale.currentIndexChanged.connect(lambda *_: self._draw())
        show_row = QtWidgets.QHBoxLayout()
        show_row.addWidget(self.show_box, 1)
        show_row.addWidget(self.scale)
        layout.addLayout(show_row)
        bar = QtWidgets.QHBoxLayout()
        self.bar_low = QtWidgets.QLabel("low")
        self.bar_high = QtWidgets.QLabel("high")
        self.bar_low.setToolTip("Lowest variance on the mesh (blue), m²")
        self.bar_high.setToolTip("Highest variance on the mesh (red), m²")
        bar.addWidget(self.bar_low)
        bar.addWidget(ColourBar(), 1)
        bar.addWidget(self.bar_high)
        layout.addLayout(bar)
        layout.addStretch(1)
        window.project_changed.connect(self.refresh)
        app = QtWidgets.QApplication.instance()
        if app is not None:
            app.aboutToQuit.connect(self.shutdown)
        self.destroyed.connect(lambda *_: self.shutdown())
        self.refresh()

    def shutdown(self) -> None:
        """Stop the running job at its next chunk (on quit; it touches no widget, which
        may be gone by then)."""
        state = self.jobs.state
        if state is not None:
            state.cancel()

    # -- state ----------------------------------------------------------------
    @property
    def project(self):
        return self.window.project

    def settings(self):
        from hullplanner_app.core.uncertainty.gpis import GPISettings

        return GPISettings(sf=self.sf.value(), sn=self.sn.value(), w_space=self.w_space.value(),
                           w_normal=self.w_normal.value(), k=self.k.value(), augmented=self.augmented.isChecked(),
                           points_per_vertex=1.0 if self.subsample.isChecked() else 0.0)

    def set_settings(self, s) -> None:
        for widget, value in ((self.w_space, s.w_space), (self.w_normal, s.w_normal), (self.sf, s.sf), (self.sn, s.sn)):
            widget.blockSignals(True)
            widget.setValue(value)
            widget.blockSignals(False)
        for widget, value, setter in ((self.k, s.k, "setValue"), (self.augmented, s.augmented, "setChecked"),
                                      (self.subsample, s.points_per_vertex > 0, "setChecked")):
            widget.blockSignals(True)
            getattr(widget, setter)(value)
            widget.blockSignals(False)
        self.k_box.blockSignals(True)
        self.k_box.setValue(self.k.value())
        self.k_box.blockSignals(False)

    def _mesh(self):
        """The final mesh (or the one model mesh), or None."""
        mesh = self.project.meshes.get(FINAL)
        if mesh is None:
            others = [m for n, m in self.project.meshes.items() if not n.startswith("component: ")]
            mesh = others[-1] if len(others) == 1 else None
        return mesh

    def _kept_count(self) -> int:
        """How many kept points the GP would use; InputError saying what is missing (no
        copy of the cloud: every edit of the project asks)."""
        mesh = self._mesh()
        if mesh is None:
            raise InputError("there is no final mesh yet; make one in the Meshing panel")
        if self.project.cloud is None:
            from hullplanner_app.core.document.workflow import NO_SURVEY_SENTENCE

            raise InputError(NO_SURVEY_SENTENCE[:1].lower() + NO_SURVEY_SENTENCE[1:].rstrip("."))
        kept = int(np.count_nonzero(self.project.layers["keep"]))
        if kept == 0:
            raise InputError("there are no kept points to measure the mesh's support with")
        return kept

    def _inputs(self):
        """The final mesh and the kept points, or an InputError saying what is missing."""
        self._kept_count()
        return self._mesh(), self.project.kept_cloud()

    def refresh(self) -> None:
        """After a project change: show the stored result, or forget a stale one."""
        from hullplanner_app.core.uncertainty.gpis import load_result

        try:
            kept = self._kept_count()
        except InputError as exc:
            self._model, self._model_key = None, None
            if self.result is not None:
                self.result = None
                self._draw()
            self.status.setText(str(exc)[:1].upper() + str(exc)[1:])
            for button in (self.compute_button, self.compare_button):  # nothing to compute from: say why
                button.setEnabled(False)
                button.setToolTip(self.status.text())
            return
        self.compute_button.setEnabled(True)
        self.compare_button.setEnabled(True)
        self.compute_button.setToolTip("Compute the variance on the final mesh from the kept points")
        self.compare_button.setToolTip("Side by side: the variance with and without augmented inputs")
        mesh = self._mesh()
        key = (id(mesh), len(mesh.vertices), id(self.project.cloud), kept)
        if key == self._model_key:
            return
        self._model, self._model_key = None, key
        self.result = None
        try:
            stored = load_result(self.project)
        except InputError:
            stored = None
        if stored is not None and self.project.meshes.get(stored[1]) is mesh:
            self.result = stored[0]
            self.set_settings(stored[0].settings)
            text = self._figures_text(stored[0], "Stored result")
            if stored[0].points and stored[0].points != kept:
                text += (f" It was computed from {stored[0].points:,} points and {kept:,} are kept now: "
                         "press Compute to bring it up to date.")
            self.status.setText(text)
        else:
            self.status.setText(f"Ready: {len(mesh.vertices):,} vertices, {kept:,} kept points. "
                                "Press Compute or move a slider.")
        self._draw()

    # -- jobs -----------------------------------------------------------------
    @property
    def jobs_started(self) -> int:
        return self.jobs.started_count

    @property
    def jobs_cancelled(self) -> int:
        return self.jobs.cancelled_count

    @property
    def _job(self) -> int:
        """Number of the newest job."""
        return self.jobs.started_count

    def _changed(self, *_args) -> None:
        if self.live.isChecked() and self._model_key is not None:
            self._debounce.start()

    def compute(self) -> None:
        """Start a job with the current settings (on a worker thread: numpy's linear algebra
        releases the GIL); the older job is cancelled and stops at its next chunk."""
        from hullplanner_app.core.uncertainty.gpis import UncertaintyModel

        self._debounce.stop()
        try:
            mesh, cloud = self._inputs()
            settings = self.settings().validate()
        except InputError as exc:
            self.window.show_error(str(exc))
            return
        self._job_inputs = inputs_for(self.project, UNCERTAINTY)  # what this variance is made from
        model = self._model

        def work(emit):
            nonlocal model
            if model is None:
                model = UncertaintyModel(mesh, cloud.points)
                model.prepare_preview()
                emit("model", model)  # cached on the GUI thread
            emit.check()
            emit("preview", model.predict(settings, coarse=True, cancel=emit.is_set))
            emit("progress", 0.0, "Preview shown; computing the full result…")
            return model.predict(settings, cancel=emit.is_set, progress=emit.progress_callback())

        self.jobs.start(work, what="The GP computation", on_partial=self._on_partial, on_finished=self._on_result)
        self.status.setText("Computing the preview…")

    def _on_partial(self, kind: str, payload) -> None:
        if kind == "model":
            self._model = payload[0]
        elif kind == "preview":
            self.result = payload[0]
            self._draw()
            self.status.setText(f"Preview in {self.result.seconds:.2f} s; computing the full result…")

    def _on_result(self, result) -> None:
        from hullplanner_app.core.uncertainty.gpis import store_result

        self.result = result
        self._draw()
        store_result(self.project, result, FINAL if FINAL in self.project.meshes else self._mesh_name(),
                     inputs=self._job_inputs)
        text = self._figures_text(result, "Full result")
        if result.warning:  # k clamped to a small cloud: the result stands, with a note
            text += " Note: " + result.warning[:1].upper() + result.warning[1:] + "."
        self.status.setText(text)
        self.window.project_edited()

    def _mesh_name(self) -> str:
        mesh = self._mesh()
        return next(n for n, m in self.project.meshes.items() if m is mesh)

    @staticmethod
    def _figures_text(r, what: str) -> str:
        mode = "with normals" if r.settings.augmented else "spatial only"
        used = "" if not r.points_used or r.points_used == r.points else \
            f" from {r.points:,} points merged into {r.points_used:,} observations"
        return (f"{what} ({r.method}, {mode}, k {r.settings.k}) on {len(r.variance):,} vertices{used} in "
                f"{r.seconds:.2f} s. Uncertainty over the hull (J_avg, variance × area): {r.j_avg:.4g} m², "
                f"a mean variance of {r.mean_variance:.3g} over {r.area_m2:.1f} m²; the most uncertain "
                f"vertex (J_max): {r.j_max:.3g}. A variance runs from 0 (certain) to the prior's σ_f² = "
                f"{r.settings.sf ** 2:.3g} (nothing known).")

    # -- view -----------------------------------------------------------------
    def _draw(self) -> None:
        """Colour the mesh by normalized variance (in place when the mesh is the same)."""
        from hullplanner_app.ui.view.viewport import SMOOTH, mesh_to_polydata

        viewport = self.window.viewport
        show = self.result is not None and self.show_box.isChecked()
        if not show:
            viewport.remove(LAYER)
            self._poly = None
            viewport.set_visible(FINAL, True)
            return
        from hullplanner_app.core.uncertainty.gpis import normalized

        mesh = self._mesh()
        if mesh is None:
            return
        values = normalized(self.result.variance, self.scale.currentData())
        self.bar_low.setText(f"{self.result.variance.min():.2g} m²")
        self.bar_high.setText(f"{self.result.variance.max():.2g} m²")
        if len(values) != len(mesh.vertices):
            return
        final = viewport.actors.get(FINAL)
        if final is not None and final.GetVisibility():
            final.SetVisibility(False)  # no render of its own: one render per recolour
        if self._poly is not None and LAYER in viewport.actors and self._poly.n_points == len(values):
            # a recolour (every slider move): new scalars in place, and one frame at the
            # next paint instead of a synchronous render and the paint's own render
            self._poly.point_data[BAR_TITLE][:] = values
            self._poly.Modified()
            viewport.plotter.update()
            return
        viewport.remove(LAYER)
        self._poly = mesh_to_polydata(mesh)
        self._poly.point_data[BAR_TITLE] = values
        # its colour bar in the view (and its screenshots) on the left, the cloud's on the right;
        # shown and hidden with the layer (Viewport.bars)
        viewport.actors[LAYER] = viewport.plotter.add_mesh(
            self._poly, scalars=BAR_TITLE, cmap=CMAP, clim=(0.0, 1.0), reset_camera=False, **SMOOTH,
            name=LAYER, show_scalar_bar=True,
            scalar_bar_args={"title": BAR_TITLE, "vertical": True, "position_x": 0.08, "position_y": 0.3,
                             "height": 0.6, "width": 0.06, "fmt": "%.1f", "color": "white"})
        viewport.bars[LAYER] = BAR_TITLE
        viewport.plotter.render()

    def mesh_colours(self) -> np.ndarray | None:
        """The RGBA colours the 3-D view gives the mesh's vertices now (for checks)."""
        actor = self.window.viewport.actors.get(LAYER)
        if actor is None:
            return None
        from vtkmodules.util.numpy_support import vtk_to_numpy

        self.window.viewport.plotter.render_now()  # the view's pipeline is brought up to date by a render
        mapper = actor.GetMapper()
        data = mapper.GetInput().GetPointData().GetArray(BAR_TITLE)
        return vtk_to_numpy(mapper.GetLookupTable().MapScalars(data, 0, -1)).copy()

    # -- Fig. 4 ---------------------------------------------------------------
    def compare(self) -> None:
        """Side by side, with and without augmented inputs (computed in the background)."""
        try:
            mesh, cloud = self._inputs()
            settings = self.settings().validate()
        except InputError as exc:
            self.window.show_error(str(exc))
            return
        dialog = CompareDialog(self, mesh, self.scale.currentData())
        self.compare_dialog = dialog
        dialog.show()
        model = self._model

        def work(emit):
            from hullplanner_app.core.uncertainty.gpis import UncertaintyModel

            m = model if model is not None else UncertaintyModel(mesh, cloud.points)
            for side, aug in ((0, True), (1, False)):
                emit("side", side, m.predict(replace(settings, augmented=aug), cancel=emit.is_set))

        # its own runner (a second comparison replaces the first); failures reach the operator
        runner = getattr(self, "_compare_jobs", None)
        if runner is None:
            runner = self._compare_jobs = JobRunner(self, "gp-compare")
            runner.failed.connect(self.window.show_error)
        runner.start(work, what="The comparison", on_partial=lambda _kind, p: dialog.set_result(*p))


class CompareDialog(QtWidgets.QDialog):
    """Two linked 3-D views of the mesh: with and without normals as GP inputs."""

    def __init__(self, parent, mesh, scale: str = "log"):
        super().__init__(parent)
        self.scale = scale
        from pyvistaqt import QtInteractor

        from hullplanner_app.ui.view.viewport import SMOOTH, mesh_to_polydata

        self.setWindowTitle("Variance with and without augmented inputs")
        self.resize(1100, 560)
        layout = QtWidgets.QVBoxLayout(self)
        self.plotter = QtInteractor(self, shape=(1, 2))
        layout.addWidget(self.plotter)
        self.results: dict[int, object] = {}
        self.polys = []
        for side, title in ((0, "With normals (augmented inputs)"), (1, "Spatial inputs only")):
            self.plotter.subplot(0, side)
            self.plotter.set_background("#1d2430", top="#3b4a5e")
            poly = mesh_to_polydata(mesh)
            poly.point_data[BAR_TITLE] = np.zeros(poly.n_points)
            self.plotter.add_mesh(poly, scalars=BAR_TITLE, cmap=CMAP, clim=(0.0, 1.0), **SMOOTH,
                                  show_scalar_bar=side == 1,
                                  scalar_bar_args={"title": BAR_TITLE, "color": "white", "fmt": "%.1f"})
            self.plotter.add_text(title + " (computing…)", font_size=10, name="title")
            self.polys.append(poly)
        self.plotter.link_views()
        lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
        centre, size = (lo + hi) / 2, float(np.max(hi - lo))
        self.plotter.camera_position = [tuple(centre + size * np.array([-1.0, -1.1, -0.6])), tuple(centre), (0, 0, 1)]
        self.plotter.reset_camera()
        self.label = QtWidgets.QLabel("Computing both…")
        layout.addWidget(self.label)

    def set_result(self, side: int, result) -> None:
        from hullplanner_app.core.uncertainty.gpis import normalized

        self.results[side] = result
        self.polys[side].point_data[BAR_TITLE][:] = normalized(result.variance, self.scale)
        self.polys[side].Modified()
        self.plotter.subplot(0, side)
        title = "With normals (augmented inputs)" if side == 0 else "Spatial inputs only"
        self.plotter.add_text(f"{title}: J_avg {result.j_avg:.3g}", font_size=10, name="title")
        self.plotter.render()
        if len(self.results) == 2:
            self.label.setText("Red = high variance, blue = low. With normals, complex parts (propeller, "
                               "places where the mesh fused wrongly) stand out.")

    def closeEvent(self, event) -> None:
        self.plotter.close()
        super().closeEvent(event)
