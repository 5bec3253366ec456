"""The layer list: every layer the 3-D view draws, with its visibility and opacity, kept
with the project (core/document/results.py view_layers / store_view_layers), as
CloudCompare's DB tree and napari's layer list have it."""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.document.results import store_view_layers, view_layers

NAMES = {"cloud": "Points (kept)", "removed points": "Points (removed)", "ground truth": "Ground truth (simulated)"}


def layer_title(name: str) -> str:
    return NAMES.get(name, name[:1].upper() + name[1:])


class LayerList(QtWidgets.QWidget):
    """One row per layer of ``window.viewport``: a check box (shown) and an opacity in per cent."""

    def __init__(self, window, parent=None):
        super().__init__(parent)
        self.window = window
        self.viewport = window.viewport
        layout = QtWidgets.QVBoxLayout(self)
        self.table = QtWidgets.QTableWidget(0, 2)
        self.table.setHorizontalHeaderLabels(["Layer", "Opacity"])
        self.table.horizontalHeader().setSectionResizeMode(0, QtWidgets.QHeaderView.Stretch)
        self.table.verticalHeader().hide()
        self.table.setSelectionMode(QtWidgets.QAbstractItemView.NoSelection)
        self.table.setToolTip("Tick a layer to show it; its opacity scales the layer's own. Saved with the project")
        self.table.itemChanged.connect(self._ticked)
        layout.addWidget(self.table)
        note = QtWidgets.QLabel("Hidden layers are left out of Reset View and the standard views' framing.")
        note.setWordWrap(True)
        layout.addWidget(note)
        self.names: list[str] = []
        self._pending = False
        self.viewport.layers_changed.connect(self._rebuild_soon)
        self.viewport.styles_changed.connect(self._sync_ticks)  # a layer shown or hidden elsewhere (a panel's box)

    def set_project(self, project) -> None:
        """The project's stored looks onto the view."""
        self.viewport.styles = view_layers(project)
        self.names = []  # the same layers may look different now
        self.viewport.plotter.render()
        self._rebuild_soon()

    def _rebuild_soon(self) -> None:
        if not self._pending:  # one rebuild for the many layers a refresh redraws
            self._pending = True
            QtCore.QTimer.singleShot(0, self.rebuild)

    def rebuild(self) -> None:
        self._pending = False
        names = list(self.viewport.actors)
        if names == self.names and self.table.rowCount() == len(names):
            return
        self.names = names
        self.table.blockSignals(True)
        self.table.setRowCount(len(names))
        for row, name in enumerate(names):
            style = self.viewport.style_of(name)
            item = QtWidgets.QTableWidgetItem(layer_title(name))
            item.setData(QtCore.Qt.UserRole, name)
            item.setFlags(QtCore.Qt.ItemIsEnabled | QtCore.Qt.ItemIsUserCheckable)
            item.setCheckState(QtCore.Qt.Checked if style.get("visible", True) else QtCore.Qt.Unchecked)
            self.table.setItem(row, 0, item)
            box = QtWidgets.QSpinBox()
            box.setRange(0, 100)
            box.setSuffix(" %")
            box.setValue(round(100 * style.get("opacity", 1.0)))
            box.setKeyboardTracking(False)
            box.setToolTip(f"Opacity of {layer_title(name)}, per cent of its own")
            box.valueChanged.connect(lambda value, n=name: self.set_opacity(n, value / 100))
            self.table.setCellWidget(row, 1, box)
        self.table.blockSignals(False)

    def _sync_ticks(self) -> None:
        """The rows' ticks as the view's styles have them now."""
        self.table.blockSignals(True)
        for row in range(self.table.rowCount()):
            item = self.table.item(row, 0)
            if item is not None:
                shown = self.viewport.style_of(item.data(QtCore.Qt.UserRole)).get("visible", True)
                state = QtCore.Qt.Checked if shown else QtCore.Qt.Unchecked
                if item.checkState() != state:
                    item.setCheckState(state)
        self.table.blockSignals(False)

    def _ticked(self, item) -> None:
        self.set_visible(item.data(QtCore.Qt.UserRole), item.checkState() == QtCore.Qt.Checked)

    def set_visible(self, name: str, visible: bool) -> None:
        self.viewport.set_style(name, visible=visible)
        self._store()

    def set_opacity(self, name: str, opacity: float) -> None:
        self.viewport.set_style(name, opacity=opacity)
        self._store()

    def _store(self) -> None:
        if store_view_layers(self.window.project, self.viewport.styles):
            self.window._update_title()  # unsaved: the looks are saved with the project
