"""Where the job is: the water surface, the seafloor and the georeference, kept with the project.

One record per project (core/document/results.py: ``site_of``, ``store_site``), set in the
Planner panel or by ``hullplanner plan --surface-z --seafloor-z --origin
--ship-heading``, saved with the project, and read by every plan and export,
so nobody types the origin twice.

Heights are in the hull frame (z up, metres). The hull frame's origin lies
``surface_z_m`` below the water surface, so that is the georeference's origin
depth too: one fact, never two numbers that could disagree. Depth below the
surface of a point at height z is ``surface_z_m - z``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geodesy import GeoOrigin

@dataclass(frozen=True)
class Site:
    """The water levels and where the hull frame sits on the Earth.

    ``surface_z_m``: the water surface; ``seafloor_z_m``: the seafloor, None
    when the vehicle need not keep above one; ``lat_deg``, ``lon_deg``: WGS84
    position of the hull frame's origin (None: not georeferenced);
    ``ship_heading_deg``: true bearing of the hull's +y (forward) axis.
    """

    surface_z_m: float = 0.0
    seafloor_z_m: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    ship_heading_deg: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.surface_z_m, (int, float)) and math.isfinite(self.surface_z_m)):
            raise InputError("the water surface level must be a finite height in metres")
        if self.seafloor_z_m is not None and not math.isfinite(self.seafloor_z_m):
            raise InputError("the seafloor level must be a finite height in metres")
        if self.seafloor_z_m is not None and self.seafloor_z_m >= self.surface_z_m - 1.0:
            raise InputError(f"the seafloor (z = {self.seafloor_z_m:g} m) must lie more than 1 m below the water "
                             f"surface (z = {self.surface_z_m:g} m): the vehicle keeps half a metre from each")
        if (self.lat_deg is None) != (self.lon_deg is None):
            raise InputError("the georeference needs both the origin latitude and longitude")
        if not math.isfinite(self.ship_heading_deg):
            raise InputError("the ship heading must be a finite number of degrees")
        self.origin()  # checks the latitude and longitude

    @property
    def georeferenced(self) -> bool:
        return self.lat_deg is not None

    def origin(self) -> GeoOrigin | None:
        """The hull frame's place on the Earth (its depth: the surface level), or None."""
        if self.lat_deg is None:
            return None
        return GeoOrigin(float(self.lat_deg), float(self.lon_deg), float(self.surface_z_m),
                         float(self.ship_heading_deg) % 360.0)

    def with_origin(self, origin: GeoOrigin | None) -> "Site":
        """This site placed at ``origin`` (whose depth sets the surface level), or un-georeferenced."""
        if origin is None:
            return replace(self, lat_deg=None, lon_deg=None)
        return replace(self, lat_deg=origin.lat_deg, lon_deg=origin.lon_deg, ship_heading_deg=origin.ship_heading_deg,
                       surface_z_m=origin.depth_m)

    def depth_m(self, z_m):
        """Depth below the water surface (metres, positive down) of heights ``z_m``."""
        return self.surface_z_m - z_m

    def levels(self) -> dict:
        """The PlanSettings fields this site sets."""
        return {"surface_z_m": self.surface_z_m, "seafloor_z_m": self.seafloor_z_m}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict | None) -> "Site":
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in dict(data or {}).items() if k in known}
        try:
            return cls(**values)
        except TypeError as exc:
            raise InputError(f"the stored site is damaged ({exc})") from None

    def describe(self) -> str:
        """One line for the Planner panel and the reports."""
        water = f"water surface at z = {self.surface_z_m:g} m"
        floor = "no seafloor limit" if self.seafloor_z_m is None else f"seafloor at z = {self.seafloor_z_m:g} m"
        if not self.georeferenced:
            return f"{water}, {floor}; not georeferenced (headings from the bow)"
        return (f"{water}, {floor}; origin {self.lat_deg:.7f}, {self.lon_deg:.7f} at depth {self.surface_z_m:g} m, "
                f"ship heading {self.ship_heading_deg % 360:g}° true")


def bow_heading_deg(hull_heading_rad):
    """A hull-frame heading (radians from +x toward +y) as degrees clockwise from
    the bow (+y), in [0, 360): the compass heading of a ship heading due north."""
    import numpy as np

    return np.mod(90.0 - np.degrees(np.asarray(hull_heading_rad, np.float64)), 360.0)


def shown_heading_deg(heading_rad, site: "Site"):
    """Hull-frame headings (radians from +x toward +y) as a planner reads them: compass
    degrees true when ``site`` is georeferenced, else degrees clockwise from the bow."""
    import numpy as np

    origin = site.origin()
    headings = np.asarray(heading_rad, np.float64)
    shown = origin.compass_heading_deg(headings) if origin is not None else bow_heading_deg(headings)
    return np.mod(shown, 360.0)


def typed_heading_rad(shown_deg: float, site: "Site") -> float:
    """The inverse of :func:`shown_heading_deg`: a typed heading back to the hull frame."""
    import math

    origin = site.origin()
    if origin is not None:
        return float(origin.hull_heading_rad(shown_deg))
    return math.remainder(math.radians(90.0 - shown_deg), 2 * math.pi)
