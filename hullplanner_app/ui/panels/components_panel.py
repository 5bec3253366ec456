"""The Components panel: label points into parts that are meshed on their own."""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app.core.document.project import UNASSIGNED, Component
from hullplanner_app.ui.jobs import JobPanel
from hullplanner_app.ui.view.viewport import component_points_layer

PALETTE = [(0.35, 0.55, 0.85), (0.85, 0.35, 0.3), (0.95, 0.7, 0.2), (0.3, 0.75, 0.45), (0.65, 0.45, 0.8),
           (0.2, 0.75, 0.8), (0.85, 0.5, 0.7), (0.6, 0.6, 0.3), (0.9, 0.55, 0.35), (0.5, 0.8, 0.9)]


class ComponentsPanel(JobPanel):
    """The selected component receives the points of the next lasso or box; Auto
    partition runs on a worker thread (scipy's neighbour searches release the GIL)."""

    def __init__(self, window):
        super().__init__(window, "partition")
        layout = QtWidgets.QVBoxLayout(self)
        self.list = QtWidgets.QListWidget()
        self.list.setToolTip("Components; the selected one receives the points you lasso or box. Untick one to "
                             "hide its points in the view (saved with the project's looks)")
        self.list.itemChanged.connect(self._ticked)
        layout.addWidget(self.list)
        row = QtWidgets.QHBoxLayout()
        add = QtWidgets.QPushButton("Add…")
        add.setToolTip("A new component with a name of your choice")
        add.clicked.connect(self.add_component)
        rename = QtWidgets.QPushButton("Rename…")
        rename.setToolTip("Give the selected component another name")
        rename.clicked.connect(self.rename_component)
        auto = self.auto_button = QtWidgets.QPushButton("Auto partition")
        auto.setToolTip("A first split of the kept points into hull and thin parts, to correct by hand")
        auto.clicked.connect(self.auto_partition)
        for b in (add, rename, auto):
            row.addWidget(b)
        layout.addLayout(row)
        row = QtWidgets.QHBoxLayout()
        self.lasso_button = QtWidgets.QPushButton("Lasso assign (L)")
        self.lasso_button.setCheckable(True)
        self.lasso_button.setToolTip("Draw round points to give them to the selected component")
        box = QtWidgets.QPushButton("Box assign")
        box.setToolTip("Give the points inside the box (shown from the Cleaning panel or here) to the selected component")
        box.clicked.connect(self.assign_box)
        self.unassign = QtWidgets.QCheckBox("Unassign instead")
        self.unassign.setToolTip("The lasso or box takes points out of every component")
        row.addWidget(self.lasso_button)
        row.addWidget(box)
        row.addWidget(self.unassign)
        layout.addLayout(row)
        self.add_job_controls(layout, None)  # Cancel, progress and status of Auto partition
        self.summary = QtWidgets.QLabel()
        self.summary.setWordWrap(True)
        self.summary.setToolTip("How many kept points (a count) belong to no component yet; each component's own "
                                "count is in the list")
        layout.addWidget(self.summary)
        window.bind_lasso(self, self.lasso_button, lambda inside, polygon: self._assign(
            inside, "label-lasso", {"polygon_px": polygon.round(1).tolist()}))

    @property
    def project(self):
        return self.window.project

    def selected_id(self) -> int | None:
        item = self.list.currentItem()
        return None if item is None else int(item.data(QtCore.Qt.UserRole))

    def refresh(self) -> None:
        current = self.selected_id()
        self.list.blockSignals(True)
        self.list.clear()
        layer = self.project.layers.get("component")
        keep = self.project.layers.get("keep")
        for comp in self.project.components:
            count = 0 if layer is None else int(np.sum((layer == comp.id) & keep))
            item = QtWidgets.QListWidgetItem(f"{comp.name}  ({count:,} points)")
            item.setToolTip(f"{comp.name}: {count:,} kept points; meshed on its own")
            pix = QtGui.QPixmap(14, 14)
            pix.fill(QtGui.QColor.fromRgbF(*comp.color))
            item.setIcon(QtGui.QIcon(pix))
            item.setData(QtCore.Qt.UserRole, comp.id)
            item.setFlags(item.flags() | QtCore.Qt.ItemIsUserCheckable)
            shown = self.window.viewport.style_of(component_points_layer(comp.name)).get("visible", True)
            item.setCheckState(QtCore.Qt.Checked if shown else QtCore.Qt.Unchecked)
            self.list.addItem(item)
            if comp.id == current:
                self.list.setCurrentItem(item)
        if self.list.currentItem() is None and self.list.count():
            self.list.setCurrentRow(0)
        self.list.blockSignals(False)
        if layer is not None and keep is not None and keep.any():
            unassigned = int(np.sum((layer == UNASSIGNED) & keep))
            self.summary.setText(f"{unassigned:,} kept points belong to no component.")
        else:
            self.summary.setText("")

    def _ticked(self, item) -> None:
        """Show or hide a component's points in the view (a look, kept with the project)."""
        cid = int(item.data(QtCore.Qt.UserRole))
        comp = next((c for c in self.project.components if c.id == cid), None)
        if comp is not None:
            self.window.layer_list.set_visible(component_points_layer(comp.name),
                                               item.checkState() == QtCore.Qt.Checked)
            self.window.refresh_view()

    def add_component(self, name: str | None = None) -> Component | None:
        if not name:
            name, ok = QtWidgets.QInputDialog.getText(self, "Add component", "Name of the new component:")
            if not ok or not name.strip():
                return None
        name = name.strip()
        if any(c.name == name for c in self.project.components):
            self.window.show_error(f"A component called {name!r} exists already.")
            return None
        new_id = max([c.id for c in self.project.components], default=-1) + 1
        comp = Component(new_id, name, PALETTE[new_id % len(PALETTE)])
        self.project.components.append(comp)
        self.project.dirty = True
        self.window.project_edited()
        self._select(new_id)
        return comp

    def rename_component(self) -> None:
        cid = self.selected_id()
        comp = next((c for c in self.project.components if c.id == cid), None)
        if comp is None:
            return
        name, ok = QtWidgets.QInputDialog.getText(self, "Rename component", "New name:", text=comp.name)
        if ok and name.strip() and name.strip() != comp.name:
            if any(c.name == name.strip() for c in self.project.components):
                self.window.show_error(f"A component called {name.strip()!r} exists already.")
                return
            comp.name = name.strip()
            self.project.dirty = True
            self.window.project_edited()

    def _select(self, cid: int) -> None:
        for row in range(self.list.count()):
            if int(self.list.item(row).data(QtCore.Qt.UserRole)) == cid:
                self.list.setCurrentRow(row)

    def auto_partition(self) -> None:
        """Auto partition in a worker process (ui/clean_work.py: on a thread, its numpy work
        held the GIL beside the window); one edit when it arrives."""
        from hullplanner_app.ui.clean_work import partition_job

        cloud = self.project.cloud
        if cloud is None:
            self.window.show_error("Open a survey or a point cloud first.")
            return
        keep = self.project.layers["keep"]
        if not keep.any():
            self.window.show_error("No points are kept, so there is nothing to partition.")
            return
        keep = keep.copy()  # the worker takes the kept points (the copies are made there)

        def apply(result) -> None:
            labels, names = result
            known = {c.id: c for c in self.project.components}
            for cid, name in sorted(names.items()):
                if cid not in known:
                    self.project.components.append(Component(int(cid), name, PALETTE[int(cid) % len(PALETTE)]))
            layer = self.project.layers["component"].copy()
            layer[keep] = labels
            self.window.record("component", layer, "auto-partition", "Auto partition into components", {})
            self.status.setText(f"Auto partition: {len(names)} components.")

        self.start_edit_job(partition_job, cloud.points, cloud.attributes.get("sensor"), keep, mode="process",
                            what="Auto partition", apply=apply)

    def _assign(self, inside: np.ndarray, kind: str, params: dict) -> None:
        cid = UNASSIGNED if self.unassign.isChecked() else self.selected_id()
        if cid is None:
            self.window.show_error("Select a component first.")
            return
        layer = self.project.layers["component"].copy()
        target = inside & self.window.shown_points()  # kept points of the components shown, as the view draws them
        layer[target] = cid
        name = "no component" if cid == UNASSIGNED else next(c.name for c in self.project.components if c.id == cid)
        self.window.record("component", layer, kind, f"{int(target.sum()):,} points to {name}",
                           dict(params, component=int(cid)))

    def assign_box(self) -> None:
        box = self.window.box
        if not box.active:
            if self.project.cloud is None:
                return
            pts = self.project.cloud.points[self.project.layers["keep"]]
            if len(pts):
                lo, hi = np.percentile(pts, [5, 95], axis=0)
                box.show(lo, hi)
            self.window.statusBar().showMessage("Drag the box round the points, then press Box assign again.", 6000)
            return
        self._assign(box.inside(self.project.cloud.points), "label-box",
                     {"lo": box.bounds[0].tolist(), "hi": box.bounds[1].tolist()})
        box.hide()
