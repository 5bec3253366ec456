"""The site fields: water surface and seafloor levels, and the georeference (origin
latitude and longitude, ship heading) of the hull frame, as one core.survey.site.Site
kept with the project (core/document/results.py store_site / site_of).

The Planner panel places the fields in its forms (the levels with the plan's settings,
the georeference with the export); this object owns what they mean: reading them as a
Site (one sentence naming a bad field), storing it in the project when a field is
finished, and filling them from the project's site when it changed (another project,
an undo, the CLI).
"""

from __future__ import annotations

import html

from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document.results import site_of, store_site
from hullplanner_app.core.survey.site import Site
from hullplanner_app.ui.widgets.spin import dspin

NO_SEAFLOOR = -10000.0  # the seafloor box's "none"


class SiteFields(QtCore.QObject):
    """The site's widgets and their meaning. ``stored`` is emitted after the fields
    changed the project's site."""

    stored = QtCore.Signal()
    problem: str | None = None  # why the fields describe no site (after store())

    def __init__(self, project_of, surface_z_m: float = 0.0, parent=None):
        """``project_of()`` gives the project the fields belong to now."""
        super().__init__(parent)
        self._project_of = project_of
        self.surface_z = dspin(surface_z_m, -1000.0, 1000.0, 0.5, 2, " m",
                                "Height of the water surface in the model's frame (z up): no station lies above it "
                                "(less half a metre), depths are measured from it, and the hull frame's origin lies "
                                "this far below it. Saved with the project.")
        self.seafloor_z = dspin(NO_SEAFLOOR, NO_SEAFLOOR, 1000.0, 0.5, 2, " m",
                                 "Height of the seafloor in the model's frame, if the vehicle must keep above one "
                                 "(plus half a metre); 'none' for open water below the hull. Saved with the project.",
                                 special="none")
        for box in (self.surface_z, self.seafloor_z):
            box.setKeyboardTracking(False)  # kept when typed in full (Enter, leaving the box) or stepped
            box.valueChanged.connect(lambda *_: self.store())
        self.origin_lat = QtWidgets.QLineEdit()
        self.origin_lat.setPlaceholderText("e.g. 42.3601 (not set)")
        self.origin_lon = QtWidgets.QLineEdit()
        self.origin_lon.setPlaceholderText("e.g. -71.0500 (not set)")
        self.origin_depth = QtWidgets.QLineEdit()
        self.origin_depth.setReadOnly(True)
        self.ship_heading = QtWidgets.QLineEdit()
        self.ship_heading.setPlaceholderText("true bearing of the bow, degrees")
        self.georeference_rows = (
            (self.origin_lat, "Origin latitude", "WGS84 latitude of the hull frame's origin, degrees; saved with "
                                                 "the project and used by every export"),
            (self.origin_lon, "Origin longitude", "WGS84 longitude of the hull frame's origin, degrees"),
            (self.origin_depth, "Origin depth", "Depth of the hull frame's origin below the surface: the water "
                                                "surface level set above (one fact, so it cannot disagree)"),
            (self.ship_heading, "Ship heading", "True bearing of the ship's bow (the hull's +y axis), degrees "
                                                "clockwise from north"))
        for edit, _label, tip in self.georeference_rows:
            edit.setToolTip(tip)
        for edit in (self.origin_lat, self.origin_lon, self.ship_heading):
            edit.editingFinished.connect(self.store)
        self.label = QtWidgets.QLabel("")
        self.label.setWordWrap(True)
        self.label.setToolTip("Where the job is: kept with the project, so every export uses it")
        self._loaded = None  # (project, Site) last shown in or taken from the fields
        self._loading = False

    def seafloor_value(self) -> float | None:
        value = self.seafloor_z.value()
        return None if value <= NO_SEAFLOOR else value

    def site(self) -> Site:
        """The Site the fields describe; InputError naming the bad field."""
        texts = [e.text().strip() for e in (self.origin_lat, self.origin_lon, self.ship_heading)]
        values: list = []
        for text, name in zip(texts, ("origin latitude", "origin longitude", "ship heading")):
            try:
                values.append(float(text) if text else None)
            except ValueError:
                raise InputError(f"the {name} must be a number, not {text!r}") from None
        lat, lon, heading = values
        if (lat is None) != (lon is None):
            raise InputError("the origin latitude and longitude are both needed to place the mission on the Earth")
        if lat is not None and heading is None:
            raise InputError("the ship heading is needed to place the mission on the Earth")
        return Site(self.surface_z.value(), self.seafloor_value(), lat, lon, (heading or 0.0) % 360.0)

    def store(self) -> bool:
        """The fields into the project; False, with the reason shown under the fields,
        when they do not describe a site."""
        if self._loading:
            return True
        try:
            site = self.site()
        except InputError as exc:
            self.problem = str(exc)
            self.label.setText(f"<span style='color:#c04000'>{html.escape(self.problem)}</span>")
            return False
        self.problem = None
        project = self._project_of()
        self._loaded = (project, site)
        self.show(site)
        if store_site(project, site):
            self.stored.emit()
        return True

    def show(self, site: Site) -> None:
        self.origin_depth.setText(f"{site.surface_z_m:g} m (the water surface level)")
        self.label.setText(html.escape(site.describe()[:1].upper() + site.describe()[1:]) + ".")

    def load(self) -> None:
        """Fill the fields from the project's site when it changed."""
        project = self._project_of()
        try:
            site = site_of(project)
        except InputError:
            return
        if self._loaded is not None and self._loaded[0] is project and self._loaded[1] == site:
            return
        self._loading = True
        try:
            self.surface_z.setValue(site.surface_z_m)
            self.seafloor_z.setValue(NO_SEAFLOOR if site.seafloor_z_m is None else site.seafloor_z_m)
            for edit, value in ((self.origin_lat, site.lat_deg), (self.origin_lon, site.lon_deg),
                                (self.ship_heading, site.ship_heading_deg if site.georeferenced else None)):
                edit.setText("" if value is None else f"{value:.8g}")
        finally:
            self._loading = False
        self._loaded = (project, site)
        self.show(site)
