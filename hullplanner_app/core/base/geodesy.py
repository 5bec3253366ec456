"""Hull frame to latitude, longitude and depth (WGS84).

The hull frame (x starboard, y forward, z up, z = 0 the waterline) is turned
by the ship's heading (the true bearing of the hull's +y axis, degrees
clockwise from north) into east and north, and those are laid on the exact
local tangent plane (ENU) of the WGS84 ellipsoid at the geodetic origin, then
projected to latitude and longitude through Earth-centred coordinates.

Why the exact plane and not the flat-earth formula ``dlat = north / M``,
``dlon = east / (N cos lat)`` (M, N the radii of curvature at the origin):
at 100 m the two differ by 0.9 mm at 45 degrees latitude, 1.6 mm at 60 and
3.4 mm at 75 (benchmarks/bench_export.py), and the flat formula leaves open
which latitude its cosine belongs to; the tangent plane is defined exactly and
inverts exactly (to micrometres).

Depth is measured from the sea surface, not from the tangent plane (a depth
sensor reads pressure, which follows the curved surface): depth = origin depth
minus z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hullplanner_app.core.base.errors import InputError

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def meridian_radius_m(lat_deg: float) -> float:
    """Radius of curvature along the meridian (north-south) at ``lat_deg``."""
    s = math.sin(math.radians(lat_deg))
    return WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s * s) ** 1.5


def prime_vertical_radius_m(lat_deg: float) -> float:
    """Radius of curvature in the prime vertical (east-west) at ``lat_deg``."""
    s = math.sin(math.radians(lat_deg))
    return WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)


@dataclass(frozen=True)
class GeoOrigin:
    """Where the hull frame sits on the Earth.

    ``lat_deg``, ``lon_deg``: WGS84 position of the hull frame's origin;
    ``depth_m``: its depth below the sea surface (0 when the origin is on the
    waterline, as in the stern models); ``ship_heading_deg``: true bearing of
    the hull's +y (forward) axis, degrees clockwise from north.
    """

    lat_deg: float
    lon_deg: float
    depth_m: float = 0.0
    ship_heading_deg: float = 0.0

    def __post_init__(self):
        for name in ("lat_deg", "lon_deg", "depth_m", "ship_heading_deg"):
            if not math.isfinite(getattr(self, name)):
                raise InputError(f"the geodetic origin's {name} must be a finite number")
        if not -90.0 < self.lat_deg < 90.0:
            raise InputError(f"the origin latitude must lie strictly between -90 and 90 degrees, not {self.lat_deg:g}")
        if not -180.0 <= self.lon_deg <= 360.0:
            raise InputError(f"the origin longitude must lie between -180 and 180 degrees, not {self.lon_deg:g}")

    # -- hull <-> east/north ------------------------------------------------
    def hull_to_east_north(self, xy_m) -> np.ndarray:
        """(n, 2) hull x (starboard), y (forward) -> (n, 2) east, north metres."""
        xy = np.atleast_2d(np.asarray(xy_m, np.float64))
        h = math.radians(self.ship_heading_deg)
        c, s = math.cos(h), math.sin(h)
        return np.column_stack([xy[:, 0] * c + xy[:, 1] * s, -xy[:, 0] * s + xy[:, 1] * c])

    def east_north_to_hull(self, en_m) -> np.ndarray:
        en = np.atleast_2d(np.asarray(en_m, np.float64))
        h = math.radians(self.ship_heading_deg)
        c, s = math.cos(h), math.sin(h)
        return np.column_stack([en[:, 0] * c - en[:, 1] * s, en[:, 0] * s + en[:, 1] * c])

    def compass_heading_deg(self, hull_heading_rad) -> np.ndarray:
        """True compass heading (0 north, clockwise, [0, 360)) of a hull-frame
        heading (radians from +x toward +y, the app's convention)."""
        return np.mod(self.ship_heading_deg + 90.0 - np.degrees(np.asarray(hull_heading_rad, np.float64)), 360.0)

    def hull_heading_rad(self, compass_deg) -> np.ndarray:
        """Inverse of ``compass_heading_deg``, wrapped to (-pi, pi]."""
        h = np.radians(self.ship_heading_deg + 90.0 - np.asarray(compass_deg, np.float64))
        return np.arctan2(np.sin(h), np.cos(h))

    # -- east/north <-> latitude/longitude ----------------------------------
    def _ecef_origin(self):
        lat, lon = math.radians(self.lat_deg), math.radians(self.lon_deg)
        n = prime_vertical_radius_m(self.lat_deg)
        p0 = np.array([n * math.cos(lat) * math.cos(lon), n * math.cos(lat) * math.sin(lon),
                       n * (1.0 - WGS84_E2) * math.sin(lat)])
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        east = np.array([-so, co, 0.0])
        north = np.array([-sl * co, -sl * so, cl])
        up = np.array([cl * co, cl * so, sl])
        return p0, east, north, up

    def east_north_to_lat_lon(self, en_m) -> np.ndarray:
        """(n, 2) east, north metres on the origin's tangent plane -> (n, 2)
        latitude, longitude degrees of the points below them on the ellipsoid."""
        en = np.atleast_2d(np.asarray(en_m, np.float64))
        p0, east, north, _up = self._ecef_origin()
        p = p0 + en[:, :1] * east + en[:, 1:2] * north
        lat, lon = _ecef_to_lat_lon(p)
        return np.column_stack([lat, lon])

    def lat_lon_to_east_north(self, lat_lon_deg) -> np.ndarray:
        """Inverse of ``east_north_to_lat_lon`` (the point on the ellipsoid,
        expressed on the tangent plane along the origin's vertical)."""
        ll = np.atleast_2d(np.asarray(lat_lon_deg, np.float64))
        p0, east, north, up = self._ecef_origin()
        en = np.zeros((len(ll), 2))
        h = np.zeros(len(ll))  # height of the tangent point above the ellipsoid, refined below
        for _ in range(3):
            d = _lat_lon_h_to_ecef(ll[:, 0], ll[:, 1], h) - p0
            en = np.column_stack([d @ east, d @ north])
            u = d @ up
            h = h - u  # move along the local normal until the point is on the plane (u = 0)
        return en

    # -- hull <-> geodetic ----------------------------------------------------
    def hull_to_geodetic(self, xyz_m) -> np.ndarray:
        """(n, 3) hull x, y, z metres -> (n, 3) latitude deg, longitude deg, depth m."""
        xyz = np.atleast_2d(np.asarray(xyz_m, np.float64))
        ll = self.east_north_to_lat_lon(self.hull_to_east_north(xyz[:, :2]))
        return np.column_stack([ll, self.depth_m - xyz[:, 2]])

    def geodetic_to_hull(self, lat_lon_depth) -> np.ndarray:
        g = np.atleast_2d(np.asarray(lat_lon_depth, np.float64))
        xy = self.east_north_to_hull(self.lat_lon_to_east_north(g[:, :2]))
        return np.column_stack([xy, self.depth_m - g[:, 2]])

    def to_dict(self) -> dict:
        return {"lat_deg": self.lat_deg, "lon_deg": self.lon_deg, "depth_m": self.depth_m,
                "ship_heading_deg": self.ship_heading_deg}


def _lat_lon_h_to_ecef(lat_deg, lon_deg, h_m) -> np.ndarray:
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    s = np.sin(lat)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * s * s)
    return np.column_stack([(n + h_m) * np.cos(lat) * np.cos(lon), (n + h_m) * np.cos(lat) * np.sin(lon),
                            (n * (1.0 - WGS84_E2) + h_m) * s])


def _ecef_to_lat_lon(p: np.ndarray):
    """Geodetic latitude and longitude (degrees) of Earth-centred points; a
    fixed-point iteration that converges to below 1e-12 rad in a few steps
    for points near the surface."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    r = np.hypot(x, y)
    lon = np.arctan2(y, x)
    lat = np.arctan2(z, r * (1.0 - WGS84_E2))
    for _ in range(8):
        s = np.sin(lat)
        n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * s * s)
        lat = np.arctan2(z + WGS84_E2 * n * s, r)
    return np.degrees(lat), np.degrees(lon)


def parse_origin(text: str, ship_heading_deg: float | None = None) -> GeoOrigin:
    """``LAT,LON[,DEPTH]`` (degrees, degrees, metres) as given to --origin."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"--origin must be LAT,LON,DEPTH in degrees and metres, not {text!r}") from None
    if len(values) not in (2, 3):
        raise InputError(f"--origin must be LAT,LON,DEPTH in degrees and metres, not {text!r}")
    if ship_heading_deg is not None and not math.isfinite(ship_heading_deg):
        raise InputError("--ship-heading must be a finite number of degrees")
    return GeoOrigin(values[0], values[1], values[2] if len(values) == 3 else 0.0,
                     float(ship_heading_deg or 0.0) % 360.0)
