"""The mission's stations as a table an operator reads and edits, as QGroundControl's
mission list: visiting order, position, depth below the water surface, heading
(compass degrees true when the project is georeferenced, else clockwise from the
bow), hover (dwell) time, the leg to the next station and the arrival time.

x, y, depth, heading and dwell are typed in place (double-click, F2 or Enter on a
cell); the table does not change its own rows but emits ``edited(row, field,
value)`` in the units the column shows, and the Planner panel applies the edit
to the mission (one undo step, checked against the clearance) and refills the
table. Rows are selected whole; the selection survives a refill."""

from __future__ import annotations

import math

from PySide6 import QtCore, QtGui, QtWidgets

from hullplanner_app.core.survey.site import Site, shown_heading_deg

COLUMNS = ("#", "x (m)", "y (m)", "Depth (m)", "Heading (° true)", "Dwell (s)", "Leg (m)", "Arrival (s)")
HEADING_FROM_BOW = "Heading (° from bow, clockwise)"  # the heading column without a georeference
HEADING_COLUMN = 4
FIELDS = {1: "x", 2: "y", 3: "depth", 4: "heading", 5: "dwell"}  # the columns one may type in
TIPS = {0: "Visiting order; station 1 is where the vehicle starts (the launch) and the tour ends",
        1: "Hull frame x, metres to starboard of the hull's origin (type to move the station)",
        2: "Hull frame y, metres forward of the hull's origin (type to move the station)",
        3: "Depth below the water surface, metres (type to move the station up or down)",
        4: "The way the sonar looks: degrees true (clockwise from north) when the project is georeferenced, "
           "else degrees clockwise from the bow (type to turn the station)",
        5: "Hover time at the station while the sonar sweeps (the QGroundControl waypoint's hold time)",
        6: "Length of the transit to the next station, around the hull where the straight line is blocked",
        7: "Expected time of arrival from the mission start, seconds"}


class _NumberDelegate(QtWidgets.QStyledItemDelegate):
    """A line edit that takes a number (dot decimal) and hands it to the table's
    ``edited`` signal instead of writing the cell: the panel decides."""

    def __init__(self, table: "WaypointTable"):
        super().__init__(table)
        self.table = table

    def createEditor(self, parent, option, index):  # noqa: N802 (Qt's name)
        editor = QtWidgets.QLineEdit(parent)
        validator = QtGui.QDoubleValidator(-1e6, 1e6, 4, editor)
        validator.setLocale(QtCore.QLocale.c())
        validator.setNotation(QtGui.QDoubleValidator.StandardNotation)
        editor.setValidator(validator)
        editor.setAlignment(QtCore.Qt.AlignRight | QtCore.Qt.AlignVCenter)
        return editor

    def setEditorData(self, editor, index):  # noqa: N802 (Qt's name)
        editor.setText(index.data() or "")
        editor.selectAll()

    def setModelData(self, editor, model, index):  # noqa: N802 (Qt's name)
        text = editor.text().strip()
        try:
            value = float(text)
        except ValueError:
            return
        if text != (index.data() or "") and math.isfinite(value):
            self.table.edited.emit(index.row(), FIELDS[index.column()], value)


class WaypointTable(QtWidgets.QTableWidget):
    """``edited(row, field, value)``: the operator typed ``value`` into ``field`` (x, y,
    depth in metres; heading in the column's degrees; dwell in seconds) of row ``row``;
    ``dropped(row, place)``: the operator dragged row ``row`` onto row ``place``."""

    edited = QtCore.Signal(int, str, float)
    dropped = QtCore.Signal(int, int)  # a row dragged onto another: (row, the place it should take)

    def __init__(self, parent=None):
        super().__init__(0, len(COLUMNS), parent)
        self.setHorizontalHeaderLabels(COLUMNS)
        for c, tip in TIPS.items():
            self.horizontalHeaderItem(c).setToolTip(tip)
        self.verticalHeader().setVisible(False)
        header = self.horizontalHeader()  # long names wrap to two lines instead of widening the table
        header.setDefaultAlignment(QtCore.Qt.AlignCenter | QtCore.Qt.TextWordWrap)
        header.setMinimumHeight(2 * header.fontMetrics().height() + 10)
        self.setEditTriggers(QtWidgets.QAbstractItemView.DoubleClicked | QtWidgets.QAbstractItemView.EditKeyPressed
                             | QtWidgets.QAbstractItemView.SelectedClicked)
        self.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectRows)
        delegate = _NumberDelegate(self)
        for c in FIELDS:
            self.setItemDelegateForColumn(c, delegate)
        # drag a row onto another to visit it there (the panel moves it; the table keeps its rows)
        self.setDragEnabled(True)
        self.setAcceptDrops(True)
        self.viewport().setAcceptDrops(True)
        self.setDragDropMode(QtWidgets.QAbstractItemView.InternalMove)
        self.setDragDropOverwriteMode(False)
        self.setDropIndicatorShown(True)
        self.setMinimumHeight(240)
        self.setToolTip("Stations in visiting order: double-click (or F2) x, y, depth, heading or dwell to type a "
                        "new value; drag a row onto another to visit it there; leg is the transit to the next station (around the hull where the straight "
                        "line is blocked), arrival the time from the mission start")

    def selected_rows(self) -> set[int]:
        return {i.row() for i in self.selectedIndexes()}

    def keyPressEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        """Enter on a cell starts typing in it, as in a spreadsheet."""
        if event.key() in (QtCore.Qt.Key_Return, QtCore.Qt.Key_Enter) and self.state() != QtWidgets.QAbstractItemView.State.EditingState:
            item = self.currentItem()
            if item is not None and item.column() in FIELDS:
                self.editItem(item)
                return
        super().keyPressEvent(event)

    def _own_rows(self, event) -> bool:
        """A drag of this table's rows: Qt's drag loop names the table as the source; a
        drop delivered without that loop (the GUI test sends the events) names none."""
        return event.source() in (None, self) and event.mimeData().hasFormat(self.model().mimeTypes()[0])

    def dragEnterEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        super().dragEnterEvent(event)
        if not event.isAccepted() and self._own_rows(event):
            event.accept()

    def dragMoveEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        super().dragMoveEvent(event)
        if not event.isAccepted() and self._own_rows(event):
            event.accept()

    def dropEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        """A row dropped on row ``place`` (below the last row: the end) asks for
        ``dropped(row, place)``; nothing is moved here (a copy action, so the drag
        does not clear the source row either)."""
        if not self._own_rows(event):
            event.ignore()
            return
        rows = sorted(self.selected_rows())
        event.setDropAction(QtCore.Qt.CopyAction)
        event.accept()
        if len(rows) != 1:
            return
        index = self.indexAt(event.position().toPoint())
        place = index.row() if index.isValid() else self.rowCount() - 1
        if place != rows[0]:
            self.dropped.emit(rows[0], place)

    def select_rows(self, rows, current: int | None = None) -> None:
        """Select ``rows`` (the others not), the current cell on row ``current`` (keeping its column)."""
        column = max(self.currentColumn(), 0)
        self.clearSelection()
        model, flags = self.selectionModel(), QtCore.QItemSelectionModel
        selection = QtCore.QItemSelection()
        for r in sorted(rows):
            if 0 <= r < self.rowCount():
                selection.select(self.model().index(r, 0), self.model().index(r, self.columnCount() - 1))
        if current is not None and 0 <= current < self.rowCount():
            model.setCurrentIndex(self.model().index(current, column), flags.NoUpdate)
        model.select(selection, flags.Select)

    def _two_lines(self, text: str) -> int:
        """The width in pixels that sets ``text`` in the header on two lines."""
        metrics, words = self.horizontalHeader().fontMetrics(), text.split()
        return min(max(metrics.horizontalAdvance(" ".join(words[:k])), metrics.horizontalAdvance(" ".join(words[k:])))
                   for k in range(1, len(words) + 1)) + 18

    def show_mission(self, mission, site: Site) -> None:
        """Fill the rows from ``mission`` (None: empty) as seen from ``site``, keeping the selection."""
        stations = [] if mission is None else mission.stations
        legs = {} if mission is None else {leg.from_station: leg for leg in mission.legs}
        selected, current = self.selected_rows(), self.currentRow()
        origin = site.origin()
        self.horizontalHeaderItem(HEADING_COLUMN).setText(COLUMNS[HEADING_COLUMN] if origin is not None
                                                          else HEADING_FROM_BOW)
        shown = shown_heading_deg([s.heading_rad for s in stations], site)
        self.blockSignals(True)
        self.setRowCount(len(stations))
        for r, s in enumerate(stations):
            leg = legs.get(s.index)
            values = (f"{r + 1}", f"{s.position_m[0]:.2f}", f"{s.position_m[1]:.2f}",
                      f"{site.depth_m(s.position_m[2]):.2f}", f"{shown[r]:.1f}", f"{s.dwell_s:g}",
                      "" if leg is None else f"{leg.length_m:.2f}", f"{s.arrival_s:.1f}")
            for c, text in enumerate(values):
                item = QtWidgets.QTableWidgetItem(text)
                item.setTextAlignment(QtCore.Qt.AlignRight | QtCore.Qt.AlignVCenter)
                if c not in FIELDS:
                    item.setFlags(item.flags() & ~QtCore.Qt.ItemIsEditable)
                self.setItem(r, c, item)
        self.resizeColumnsToContents()
        self.setColumnWidth(HEADING_COLUMN, max(self.sizeHintForColumn(HEADING_COLUMN), self._two_lines(
            self.horizontalHeaderItem(HEADING_COLUMN).text()), 64))
        self.select_rows(selected, current if current >= 0 else None)
        self.blockSignals(False)
