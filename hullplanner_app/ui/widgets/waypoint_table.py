"""The mission's stations as a table an operator reads: visiting order, position, depth
below the water surface, heading (compass degrees true when the project is
georeferenced, else clockwise from the bow), the leg to the next station and the
arrival time. Rows are selected whole; the selection survives a refill."""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.survey.site import Site, bow_heading_deg

COLUMNS = ("#", "x (m)", "y (m)", "Depth (m)", "Heading (° true)", "Leg (m)", "Arrival (s)")
HEADING_FROM_BOW = "Heading (° from bow, clockwise)"  # the heading column without a georeference


class WaypointTable(QtWidgets.QTableWidget):
    def __init__(self, parent=None):
        super().__init__(0, len(COLUMNS), parent)
        self.setHorizontalHeaderLabels(COLUMNS)
        self.verticalHeader().setVisible(False)
        self.setEditTriggers(QtWidgets.QAbstractItemView.NoEditTriggers)
        self.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectRows)
        self.setMinimumHeight(240)
        self.setToolTip("Stations in visiting order: leg is the transit to the next station (around the hull "
                        "where the straight line is blocked), arrival the time from the mission start")

    def selected_rows(self) -> set[int]:
        return {i.row() for i in self.selectedIndexes()}

    def show_mission(self, mission, site: Site) -> None:
        """Fill the rows from ``mission`` (None: empty) as seen from ``site``, keeping the selection."""
        stations = [] if mission is None else mission.stations
        legs = {} if mission is None else {leg.from_station: leg for leg in mission.legs}
        selected = self.selected_rows()
        origin = site.origin()
        self.horizontalHeaderItem(4).setText(COLUMNS[4] if origin is not None else HEADING_FROM_BOW)
        headings = np.array([s.heading_rad for s in stations])
        shown = origin.compass_heading_deg(headings) if origin is not None else bow_heading_deg(headings)
        self.blockSignals(True)
        self.setRowCount(len(stations))
        for r, s in enumerate(stations):
            leg = legs.get(s.index)
            values = (f"{r + 1}", f"{s.position_m[0]:.2f}", f"{s.position_m[1]:.2f}",
                      f"{site.depth_m(s.position_m[2]):.2f}", f"{shown[r] % 360:.1f}",
                      "" if leg is None else f"{leg.length_m:.2f}", f"{s.arrival_s:.1f}")
            for c, text in enumerate(values):
                item = QtWidgets.QTableWidgetItem(text)
                item.setTextAlignment(QtCore.Qt.AlignRight | QtCore.Qt.AlignVCenter)
                self.setItem(r, c, item)
        self.resizeColumnsToContents()
        self.clearSelection()
        for r in selected:
            if r < len(stations):
                self.selectRow(r)
        self.blockSignals(False)
