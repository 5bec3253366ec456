"""The Meshing panel: per-component Poisson in a worker process, then one closed mesh."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document import results
from hullplanner_app.core.document.project import UNASSIGNED
from hullplanner_app.core.document.results import COMPONENT_PREFIX as PREFIX
from hullplanner_app.core.document.results import FINAL_MESH as FINAL
from hullplanner_app.core.document.results import MESHING, inputs_for, store_meshing
from hullplanner_app.ui.jobs import JobPanel
from hullplanner_app.ui.widgets.tips import explain

INVENTED = FINAL + " (invented)"  # the view layer of the final mesh's caps, welds and filled holes


class MeshingPanel(JobPanel):
    """Settings per component, Run / Cancel with progress, and the quality report."""

    def __init__(self, window):
        super().__init__(window, "meshing")
        from hullplanner_app.core.meshing.meshing import MeshSettings

        self._partial: dict[str, object] = {}
        defaults = MeshSettings()
        # ComponentSettings by component name, from MeshSettings' own (thin parts keep all their points)
        self._per: dict[str, object] = dict(defaults.per_component)
        self._default = defaults.default
        self._base = defaults  # the settings the form has no field for: the defaults, or the shown result's
        self._settings_of = None  # the stored meshing whose settings the form shows (show_stored_settings)
        layout = QtWidgets.QVBoxLayout(self)
        self.table = QtWidgets.QTableWidget(0, 5)
        self._rows_shown: list | None = None  # the (component, points) rows the table shows
        self.table.setHorizontalHeaderLabels(["Component", "Points", "Sub-sample %", "Depth", "Two-sided"])
        for column, tip in enumerate(("The component's name (Components panel)",
                                      "Kept points of the component (a count)",
                                      "Share of the component's points Poisson sees, per cent",
                                      "Poisson octree depth (levels): each level halves the smallest cell",
                                      "Copy a flat part seen from one side to its far side so Poisson can close it")):
            self.table.horizontalHeaderItem(column).setToolTip(tip)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.verticalHeader().setVisible(False)
        self.table.setToolTip("Each component is meshed on its own. Two-sided: copy a flat part seen from one side "
                              "to its far side so Poisson can close it (a rudder seen from one side)")
        layout.addWidget(self.table)
        form = QtWidgets.QFormLayout()
        self.final_depth = QtWidgets.QSpinBox()
        self.final_depth.setRange(5, 12)
        self.final_depth.setValue(defaults.final_depth)
        self.final_depth.setToolTip("Octree depth of the final Poisson over all components: higher keeps thinner parts")
        self.final_depth.setSuffix(" levels")
        form.addRow("Final depth (octree)", self.final_depth)
        explain(form, self.final_depth, "Octree depth of the final Poisson over all components, in levels (each "
                "halves the smallest cell): higher keeps thinner parts")
        self.subdivide = QtWidgets.QDoubleSpinBox()
        self.subdivide.setRange(0.0, 5.0)
        self.subdivide.setDecimals(3)
        self.subdivide.setSingleStep(0.01)
        self.subdivide.setSuffix(" m")
        self.subdivide.setSpecialValueText("off")
        self.subdivide.setToolTip("Subdivide the final mesh until its edges are this short (inspection granularity)")
        form.addRow("Subdivide to (edge, m)", self.subdivide)
        explain(form, self.subdivide, "Subdivide the final mesh until its edges are this short, in metres "
                "(inspection granularity); off keeps Poisson's edges")
        self.simplify = QtWidgets.QDoubleSpinBox()
        self.simplify.setRange(0.0, 5.0)
        self.simplify.setDecimals(2)
        self.simplify.setSingleStep(0.05)
        self.simplify.setValue(defaults.triangles_per_point or 0.0)
        self.simplify.setSpecialValueText("off")
        self.simplify.setToolTip("Simplify the final mesh to this many triangles per cleaned point (0.2 gives meshes "
                                 "like the published ones); it stays closed. Smaller meshes make uncertainty and "
                                 "planning faster")
        form.addRow("Triangles per point (ratio)", self.simplify)
        form.labelForField(self.simplify).setToolTip(self.simplify.toolTip())
        layout.addLayout(form)
        self.add_job_controls(layout, "Mesh (Ctrl+M)",
                              "Mesh every component, then close one watertight mesh over all of them", self.run)
        self.jobs.ended.connect(self._ended)
        self.run_button.setShortcut("Ctrl+M")
        row = QtWidgets.QHBoxLayout()
        self.show_components = QtWidgets.QCheckBox("Show component meshes")
        self.show_components.setChecked(True)
        self.show_components.setToolTip("Draw each component's own mesh in the view, in its colour (while meshing, "
                                        "and when the final mesh is hidden)")
        self.show_final = QtWidgets.QCheckBox("Show final mesh")
        self.show_final.setToolTip("Draw the closed final mesh, coloured by component; its invented faces (caps, "
                                   "welds, filled holes) in translucent grey")
        self.show_final.setChecked(True)
        for box in (self.show_components, self.show_final):
            box.toggled.connect(lambda *_: self.window.refresh_view())
            row.addWidget(box)
        layout.addLayout(row)
        self.report = QtWidgets.QLabel("")
        self.report.setWordWrap(True)
        self.report.setToolTip("The final mesh's quality: triangles (a count), watertight and manifold, pieces; "
                               "with a simulated survey's truth the distances between mesh and truth in cm (mean "
                               "and 95th percentile) and the share of each part recovered within 10 cm; the "
                               "invented area in m²")
        self.report.setTextInteractionFlags(QtCore.Qt.TextSelectableByMouse)
        layout.addWidget(self.report)
        layout.addStretch(1)

    @property
    def project(self):
        return self.window.project

    # -- table ----------------------------------------------------------------
    def _component_counts(self) -> list[tuple[str, int]]:
        layer, keep = self.project.layers.get("component"), self.project.layers.get("keep")
        if layer is None:
            return []
        labels = layer[keep]
        labels = labels[labels >= 0]
        counts = np.bincount(labels) if len(labels) else np.zeros(0, np.int64)
        out = []
        for comp in self.project.components:
            n = int(counts[comp.id]) if 0 <= comp.id < len(counts) else 0
            if n:
                out.append((comp.name, n))
        return out

    def _read_table(self) -> None:
        for row in range(self.table.rowCount()):
            name = self.table.item(row, 0).text()
            sub = self.table.cellWidget(row, 2).value() / 100.0
            depth = self.table.cellWidget(row, 3).value()
            two = self.table.cellWidget(row, 4).isChecked()
            self._per[name] = replace(self._per.get(name, self._default), subsample=sub, depth=depth,
                                      duplicate_far_side=two)

    def refresh(self) -> None:
        rows = self._component_counts()
        if rows != self._rows_shown:  # the table is built again only when the components changed
            self._fill_table(rows)
        meta = results.meta(self.project, MESHING)
        if not self.running:
            self.report.setText(_report_html(meta.get("report")) if meta.get("report") else "")
            self.show_stored_settings(meta)

    def show_stored_settings(self, meta: dict) -> None:
        """Once per stored meshing (a reopened project, a new result): the form shows the
        settings it was made with, so Mesh repeats it; the operator's changes to the form
        stay until another result comes."""
        from hullplanner_app.core.meshing.meshing import MeshSettings

        if meta is self._settings_of or not meta.get("settings"):
            return
        self._settings_of = meta
        try:
            stored = MeshSettings.from_dict(meta["settings"])
        except InputError:
            return  # settings of another version: the form keeps its own
        self._base, self._default, self._per = stored, stored.default, dict(stored.per_component)
        self.final_depth.setValue(stored.final_depth)
        self.subdivide.setValue(stored.subdivide_edge_m or 0.0)
        self.simplify.setValue(stored.triangles_per_point or 0.0)
        self.table.setRowCount(0)  # rebuilt from the stored settings, not read back into them
        self._fill_table(self._component_counts())

    def _fill_table(self, rows: list[tuple[str, int]]) -> None:
        """One row per component with points: its count and its Poisson settings."""
        if self.table.rowCount():
            self._read_table()
        self.table.setRowCount(len(rows))
        for r, (name, n) in enumerate(rows):
            s = self._per.get(name, self._default)
            item = QtWidgets.QTableWidgetItem(name)
            item.setFlags(item.flags() & ~QtCore.Qt.ItemIsEditable)
            self.table.setItem(r, 0, item)
            count = QtWidgets.QTableWidgetItem(f"{n:,}")
            count.setFlags(count.flags() & ~QtCore.Qt.ItemIsEditable)
            self.table.setItem(r, 1, count)
            sub = QtWidgets.QDoubleSpinBox()
            sub.setRange(0.5, 100.0)
            sub.setDecimals(1)
            sub.setValue(100.0 * s.subsample)
            sub.setSuffix(" %")
            sub.setToolTip("Share of this component's points that Poisson sees, evenly spread, per cent")
            depth = QtWidgets.QSpinBox()
            depth.setRange(4, 12)
            depth.setValue(s.depth)
            depth.setToolTip("Poisson octree depth, in levels: detail against fitting the noise")
            two = QtWidgets.QCheckBox()
            two.setChecked(s.duplicate_far_side)
            two.setToolTip("Two-sided: copy this part's points to its far side so Poisson can close it")
            count.setToolTip(f"{n:,} kept points of {name}")
            self.table.setCellWidget(r, 2, sub)
            self.table.setCellWidget(r, 3, depth)
            self.table.setCellWidget(r, 4, two)
        self.table.resizeColumnsToContents()
        self._rows_shown = rows

    def settings(self):
        self._read_table()
        sub, simple = self.subdivide.value(), self.simplify.value()
        return replace(self._base, default=self._default, per_component=dict(self._per),
                       final_depth=self.final_depth.value(), subdivide_edge_m=sub if sub > 0 else None,
                       triangles_per_point=simple if simple > 0 else None)

    # -- running --------------------------------------------------------------
    def run(self) -> None:
        from hullplanner_app.core.meshing.meshing import check_component_sizes
        from hullplanner_app.core.meshing.pipeline import component_inputs, run_meshing

        if self.running:
            return
        if self.project.cloud is None:
            self.window.show_error("Open a survey or a point cloud first.")
            return
        if not self._may_replace_model():
            return
        try:
            if not np.any((self.project.layers["component"] != UNASSIGNED) & self.project.layers["keep"]):
                raise InputError("no kept point belongs to a component; label them in the Components panel "
                                 "(Auto partition gives a first split)")
            points, sensor, labels, names = component_inputs(self.project, None)
            settings = self.settings()
            check_component_sizes(labels, names, settings, points=points)  # at once, not in a worker
        except InputError as exc:
            self.window.show_error(str(exc))
            return
        self._partial = {}
        self._settings = settings
        self._inputs = inputs_for(self.project, MESHING)  # what this mesh is made from, for the stale check
        # Poisson holds the GIL: a worker process
        self.jobs.start(run_meshing, points, sensor, labels, names, settings.to_dict(), truth=self.project.ground_truth,
                        mode="process", what="Meshing", on_finished=self._on_finished, on_partial=self._on_partial)

    def _ended(self) -> None:
        self._partial = {}
        self.window.refresh_view()

    def _on_partial(self, kind: str, payload) -> None:
        if kind == "component":
            name, mesh = payload
            self._partial[PREFIX + name] = mesh
            self.window.refresh_view()

    def _may_replace_model(self) -> bool:
        """Meshing the survey replaces an imported model: ask first."""
        from hullplanner_app.core.document.results import model_origin, model_sentence

        origin = model_origin(self.project)
        if origin is None or origin["origin"] != "imported":
            return True
        answer = QtWidgets.QMessageBox.question(
            self.window, "HullPlanner", f"{model_sentence(self.project)} Meshing the survey replaces it as the model "
            "the Uncertainty and Planner steps use. Mesh the survey?",
            QtWidgets.QMessageBox.Yes | QtWidgets.QMessageBox.Cancel, QtWidgets.QMessageBox.Cancel)
        return answer == QtWidgets.QMessageBox.Yes

    def _on_finished(self, result) -> None:
        final, meshes, report = result
        store_meshing(self.project, final, meshes, self._settings.to_dict(), report, self._inputs)
        q = report["final"]
        self.status.setText(f"Final mesh: {q['triangles']:,} triangles, "
                   f"{'watertight' if q['watertight'] else 'NOT watertight'}, {q['pieces']} piece(s).")
        self.report.setText(_report_html(report))
        self.window.project_edited()

    # -- view -----------------------------------------------------------------
    def visible_meshes(self) -> dict:
        """name -> (mesh, style) for the 3-D view."""
        colours = {c.name: c.color for c in self.project.components}
        out = {}
        meshes = dict(self.project.meshes)
        meshes.update(self._partial)
        for name, mesh in meshes.items():
            if name.startswith(PREFIX):
                if self.show_components.isChecked() and (self.running or not self.show_final.isChecked()
                                                         or FINAL not in meshes):
                    out[name] = (mesh, {"color": colours.get(name[len(PREFIX):], (0.8, 0.8, 0.8)), "opacity": 0.9})
            elif name == FINAL:
                if self.show_final.isChecked() and not self.running:
                    data, invented = self._split_invented(mesh)
                    out[name] = (data, {"vertex_rgb": self._vertex_colours(data)})
                    if invented is not None:  # caps, welds, filled holes: not hull plating, not inspected
                        out[INVENTED] = (invented, {"color": "#8a8f99", "opacity": 0.3})
            else:
                out[name] = (mesh, {})
        return out

    def _split_invented(self, mesh):
        """(reconstructed faces, invented faces or None) of the final mesh, kept while it is the same."""
        from hullplanner_app.core.meshing.meshing import _keep_faces
        from hullplanner_app.core.base.mesh_quality import invented_mask

        cached = getattr(self, "_split", None)
        if cached is None or cached[0] is not mesh:
            invented = invented_mask(mesh)
            if not invented.any() or invented.all():
                cached = (mesh, mesh, None)
            else:
                cached = (mesh, _keep_faces(mesh, ~invented), _keep_faces(mesh, invented))
            self._split = cached
        return cached[1], cached[2]

    def _vertex_colours(self, mesh) -> np.ndarray | None:
        comp = mesh.vertex_attributes.get("component")
        if comp is None:
            return None
        colours = {c.id: c.color for c in self.project.components}
        rgb = np.full((len(comp), 3), 0.75, np.float32)
        for cid, colour in colours.items():
            rgb[comp == cid] = colour
        return (rgb * 255).astype(np.uint8)


def _report_html(report: dict | None) -> str:
    if not report:
        return ""
    q = report["final"]
    lines = [f"<b>Final mesh</b>: {q['triangles']:,} triangles; watertight {q['watertight']}, "
             f"manifold {q['manifold']}, {q['pieces']} piece(s)"]
    if "mean_error_m" in q:
        lines.append(f"Against the truth: mean error {100 * q['mean_error_m']:.1f} cm, "
                     f"95 % within {100 * q['p95_error_m']:.1f} cm")
        rec = q.get("recovered_fraction", {})
        lines.append("Recovered within 10 cm: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in rec.items()))
        if "unscored_area_m2" in q and "invented_area_m2" not in q:
            lines.append(f"Unscored caps (over 0.5 m from any point): {q['unscored_area_m2']:.1f} m²")
        if "truth_to_mesh_mean_m" in q:
            lines.append(f"Truth → mesh {100 * q['truth_to_mesh_mean_m']:.1f} / {100 * q['truth_to_mesh_p95_m']:.1f} cm, "
                         f"mesh → truth {100 * q['mesh_to_truth_mean_m']:.1f} / {100 * q['mesh_to_truth_p95_m']:.1f} cm "
                         f"(mean / 95 %)")
    inv = q.get("invented_area_m2")
    if inv:
        lines.append(f"Invented (grey, not inspected): {inv['total']:.1f} m² — caps {inv['cap']:.1f}, "
                     f"gaps far from the points {inv.get('gap', 0):.1f}, welds {inv['weld']:.2f}, "
                     f"filled holes {inv['hole']:.2f} m²")
    if q.get("simplification", {}).get("reason"):
        lines.append(f"<span style='color:#b00'>{q['simplification']['reason']}</span>")
    for name, c in report.get("components", {}).items():
        lines.append(f"{name}: {c['triangles']:,} triangles, watertight {c['watertight']}, {c['pieces']} piece(s)")
    return "<br>".join(lines)
