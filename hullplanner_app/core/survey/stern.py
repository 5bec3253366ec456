"""Parametric ship sterns: hull afterbody, shaft with boss, propeller, rudder.

There is no public sonar data of ship hulls, so the app builds its own test
geometry. Every part is a closed triangle surface (a loft of closed rings with
end caps), so ray casting against it is exact; parts may overlap where they join.

Hull frame: x to starboard, y forward, z up, z = 0 at the waterline; y = 0 is
the aft end of the surveyed stern and y = ``length`` the forward cut.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from hullplanner_app.core.base.geometry import TriangleMesh

HULL, SHAFT, PROPELLER, RUDDER = 0, 1, 2, 3
COMPONENT_NAMES = {HULL: "hull", SHAFT: "shaft", PROPELLER: "propeller", RUDDER: "rudder"}


@dataclass(frozen=True)
class SternParams:
    """Dimensions in metres, angles in degrees. Defaults give the Nantucket scale."""

    breadth: float = 6.3  # x extent of the surveyed stern
    length: float = 6.9  # y extent
    depth: float = 4.4  # z extent: waterline to keel
    keel_depth: float = 0.3  # keel bar below the hull bottom
    keel_half_width: float = 0.16
    counter_depth_ratio: float = 0.38  # hull bottom at the stern, as a fraction of depth
    transom_breadth_ratio: float = 0.55
    prop_diameter_ratio: float = 0.46  # propeller diameter / depth
    blades: int = 4
    pitch_ratio: float = 0.9  # pitch / diameter
    skew_deg: float = 25.0
    rake_deg: float = 6.0
    blade_root_thickness_ratio: float = 0.035  # of propeller diameter
    blade_tip_thickness_m: float = 0.008
    blade_chord_ratio: float = 0.32  # widest chord / diameter
    rudder_chord_ratio: float = 0.27  # of depth
    rudder_thickness_ratio: float = 0.18
    shaft_radius_ratio: float = 0.022  # of depth
    boss_radius_ratio: float = 0.075
    resolution: float = 1.0  # >1 gives a finer mesh

    def scaled(self, **changes) -> "SternParams":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, SternParams] = {
    # Nantucket Lightship stern: 6.3 x 6.9 x 4.4 m (method.md section 7)
    "nantucket": SternParams(),
    # SS Curtiss stern: 7.9 x 15.3 x 8.7 m, a larger five-bladed ship
    "curtiss": SternParams(
        breadth=7.9, length=15.3, depth=8.7, keel_depth=0.45, keel_half_width=0.22,
        counter_depth_ratio=0.42, transom_breadth_ratio=0.5, prop_diameter_ratio=0.5, blades=5,
        skew_deg=30.0, blade_tip_thickness_m=0.012, rudder_chord_ratio=0.3, resolution=1.4,
    ),
}


def _smoothstep(t: np.ndarray | float) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def loft(rings: np.ndarray, cap_start: bool = True, cap_end: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate a tube through closed rings (S, M, 3), closing the ends with fans.

    Faces are wound so that, when the rings run counter-clockwise seen from the
    start cap looking along the tube, normals point outward.
    """
    s, m, _ = rings.shape
    verts = [rings.reshape(-1, 3)]
    i = np.arange(s - 1)[:, None] * m
    j = np.arange(m)[None, :]
    a = i + j
    b = i + (j + 1) % m
    c = a + m
    d = b + m
    faces = [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
    n = s * m
    for cap, ring_index, flip in ((cap_start, 0, True), (cap_end, s - 1, False)):
        if not cap:
            continue
        verts.append(rings[ring_index].mean(axis=0, keepdims=True))
        ring = ring_index * m + np.arange(m)
        tri = np.stack([np.full(m, n), np.roll(ring, -1), ring], -1)
        faces.append(tri[:, ::-1] if flip else tri)
        n += 1
    return np.vstack(verts), np.vstack(faces)


def _part(rings: np.ndarray, component: int) -> TriangleMesh:
    v, f = loft(rings)
    mesh = TriangleMesh(v, f, face_attributes={"component": np.full(len(f), component, np.int32)})
    # Orient outward: the signed volume of a closed surface is positive when it is.
    tri = mesh.vertices[mesh.faces]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()
    if volume < 0:
        mesh.faces = mesh.faces[:, ::-1].copy()
    return mesh


def _resample_open(line: np.ndarray, m: int) -> np.ndarray:
    """m points evenly spaced by arc length along a polyline (K, 3), ends included."""
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    t = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, t[-1], m)
    return np.stack([np.interp(u, t, line[:, k]) for k in range(3)], -1)


def section_curves(y: float, half_breadth: float, exponent: float, bottom: float, fin_depth: float, x_fin: float,
                   keel_half_width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One hull section at station ``y`` as three open curves (metres): the starboard
    side from the waterline down the superellipse to the keel bar, the keel or skeg
    bar across the centreline, and the port side mirrored from starboard."""
    t = np.linspace(0.0, np.pi / 2, 4000)
    xs = half_breadth * np.cos(t) ** (2 / exponent)
    zs = -bottom * np.sin(t) ** (2 / exponent)
    keep = xs >= x_fin
    xs, zs = xs[keep], zs[keep]
    side = np.stack([xs, np.full_like(xs, y), zs], -1)  # starboard, waterline down
    xf = np.linspace(x_fin, -x_fin, 1200)
    zf = (-bottom * np.clip(1 - np.abs(xf / half_breadth) ** exponent, 0, 1) ** (1 / exponent)
          - fin_depth * np.exp(-(xf / keel_half_width) ** 8))
    fin = np.stack([xf, np.full_like(xf, y), zf], -1)
    port = side[::-1] * np.array([-1.0, 1.0, 1.0])
    return side, fin, port


def _hull(p: SternParams, y0: float, skeg_end: float, n_stations: int, n_ring: int) -> TriangleMesh:
    """Hull afterbody: superellipse sections with a rounded bilge, a keel bar that
    deepens into a centreline skeg forward of the propeller, a deck at the waterline."""
    ys = np.linspace(y0, p.length, n_stations)
    s = (ys - y0) / (p.length - y0)
    half_b = 0.5 * p.breadth * (p.transom_breadth_ratio + (1 - p.transom_breadth_ratio) * _smoothstep(s / 0.75))
    bottom_full = p.depth - p.keel_depth
    bottom = p.counter_depth_ratio * p.depth + (bottom_full - p.counter_depth_ratio * p.depth) * _smoothstep(
        (ys - skeg_end + 0.25 * p.depth) / (0.9 * (p.length - skeg_end)))
    exponent = 1.8 + 1.4 * _smoothstep(s / 0.8)
    # keel (forward) and skeg (above the keel line, forward of the shaft boss) down to -depth
    skeg = _smoothstep((ys - skeg_end) / (0.04 * p.depth))
    fin_depth = (p.depth - bottom) * skeg
    # Each ring is built from four pieces with fixed point counts (port side, keel or
    # skeg, starboard side, deck), each evenly spaced along its length, so that
    # neighbouring rings correspond point by point while the skeg grows.
    n_fin, n_deck = n_ring // 4, n_ring // 6
    n_side = (n_ring - n_fin - n_deck) // 2
    n_deck = n_ring - n_fin - 2 * n_side
    x_fin = 1.8 * p.keel_half_width
    rings = []
    for k in range(n_stations):
        b = half_b[k]
        side, fin, port = section_curves(ys[k], b, exponent[k], bottom[k], fin_depth[k], x_fin, p.keel_half_width)
        deck_x = np.linspace(-b, b, 200)
        deck = np.stack([deck_x, np.full_like(deck_x, ys[k]), np.zeros_like(deck_x)], -1)
        rings.append(np.vstack([
            _resample_open(side, n_side + 1)[:-1], _resample_open(fin, n_fin + 1)[:-1],
            _resample_open(port, n_side + 1)[:-1], _resample_open(deck, n_deck + 1)[:-1],
        ]))
    return _part(np.array(rings), HULL)


def _revolve(ys: np.ndarray, radii: np.ndarray, axis_z: float, n_around: int, component: int) -> TriangleMesh:
    """A body of revolution about the line x = 0, z = axis_z (the shaft line)."""
    a = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    rings = np.stack([
        np.outer(radii, np.sin(a)),
        np.repeat(ys[:, None], n_around, 1),
        axis_z + np.outer(radii, np.cos(a)),
    ], -1)
    return _part(rings, component)


def _naca_half_thickness(u: np.ndarray, thickness: np.ndarray | float) -> np.ndarray:
    """NACA 4-digit half thickness (absolute, metres) with a closed trailing edge."""
    u = np.clip(u, 0.0, 1.0)
    return 5 * thickness * (0.2969 * np.sqrt(u) - 0.1260 * u - 0.3516 * u**2 + 0.2843 * u**3 - 0.1036 * u**4)


def _foil_loop(n_chord: int) -> tuple[np.ndarray, np.ndarray]:
    """Chord positions u (0 leading edge .. 1 trailing edge) and side signs for a
    closed foil contour: upper side forward to aft, lower side aft to forward."""
    beta = np.linspace(0, np.pi, n_chord)
    u = 0.5 * (1 - np.cos(beta))  # cosine spacing: fine at both edges
    uu = np.concatenate([u, u[-2:0:-1]])
    side = np.concatenate([np.ones(n_chord), -np.ones(n_chord - 2)])
    return uu, side


def _propeller_blade(p: SternParams, radius: float, hub_r: float, y_p: float, z_s: float,
                     angle0: float, n_radial: int, n_chord: int) -> TriangleMesh:
    """One twisted, skewed, raked blade with thin foil sections (closed at root and tip)."""
    rho = np.linspace(0.0, 1.0, n_radial)
    r = 0.85 * hub_r + (radius - 0.85 * hub_r) * rho
    dia = 2 * radius
    chord = p.blade_chord_ratio * dia * (0.62 + 0.9 * rho - 0.95 * rho**2) * np.sqrt(np.clip(1 - rho**2.2, 0.06, 1))
    thick = p.blade_root_thickness_ratio * dia * (1 - rho) + p.blade_tip_thickness_m * rho
    pitch = p.pitch_ratio * dia
    phi = np.arctan(pitch / (2 * np.pi * r))  # pitch angle: steep at the root, flat at the tip
    skew = np.radians(p.skew_deg) * rho**2
    rake = np.tan(np.radians(p.rake_deg)) * (r - r[0])
    uu, side = _foil_loop(n_chord)
    rings = []
    for k in range(n_radial):
        sc = (uu - 0.45) * chord[k]  # chordwise from the reference line, leading edge negative
        n = side * _naca_half_thickness(uu, thick[k] / 1.0)
        a = -sc * np.cos(phi[k]) - n * np.sin(phi[k])  # arc length around the shaft
        ax = sc * np.sin(phi[k]) - n * np.cos(phi[k])  # along the shaft (y)
        theta = angle0 - skew[k] + a / r[k]
        rings.append(np.stack([r[k] * np.sin(theta), y_p + ax - rake[k], z_s + r[k] * np.cos(theta)], -1))
    return _part(np.array(rings), PROPELLER)


def _rudder(p: SternParams, y_le: float, z_top: float, z_bot: float, n_span: int, n_chord: int) -> TriangleMesh:
    chord0 = p.rudder_chord_ratio * p.depth
    zs = np.linspace(z_bot, z_top, n_span)
    taper = 0.82 + 0.18 * (zs - z_bot) / (z_top - z_bot)
    uu, side = _foil_loop(n_chord)
    rings = []
    for k in range(n_span):
        c = chord0 * taper[k]
        x = side * _naca_half_thickness(uu, p.rudder_thickness_ratio * c)
        rings.append(np.stack([x, y_le - uu * c, np.full_like(uu, zs[k])], -1))
    return _part(np.array(rings), RUDDER)


def build_stern(params: SternParams | str = "nantucket") -> TriangleMesh:
    """The ground-truth stern as one mesh with a ``component`` id per face."""
    p = PRESETS[params] if isinstance(params, str) else params
    res = p.resolution
    radius = 0.5 * p.prop_diameter_ratio * p.depth
    z_s = -p.depth + radius + 0.08 * p.depth  # shaft line: blade tips clear the keel line
    rudder_chord = p.rudder_chord_ratio * p.depth
    y_te = 0.02 * p.length  # rudder trailing edge: the aft end of the bounding box
    y_rudder_le = y_te + rudder_chord
    y_p = y_rudder_le + 0.12 * p.depth + 0.15 * radius  # propeller disc
    hub_r = 0.19 * radius
    hub_len = 0.42 * radius
    skeg_end = y_p + hub_len + 0.12 * p.depth  # where the shaft leaves the boss
    boss_r = p.boss_radius_ratio * p.depth
    shaft_r = p.shaft_radius_ratio * p.depth

    parts = [_hull(p, 0.0, skeg_end, int(150 * res), int(220 * res))]
    boss_y = np.linspace(skeg_end, skeg_end + 0.16 * p.depth, 12)
    boss_profile = boss_r * (0.55 + 0.45 * np.sqrt(np.clip((boss_y - skeg_end) / (0.05 * p.depth), 0, 1)))
    shaft_y = np.linspace(y_p, skeg_end + 0.02 * p.depth, 6)
    parts.append(TriangleMesh.concatenate([
        _revolve(boss_y, boss_profile, z_s, int(40 * res), SHAFT),
        _revolve(shaft_y, np.full(6, shaft_r), z_s, int(28 * res), SHAFT),
    ]))
    hub_y = np.linspace(y_p - 0.75 * hub_len, y_p + 0.5 * hub_len, 14)
    hub_profile = hub_r * np.sqrt(np.clip(1 - ((hub_y - (y_p - 0.05 * hub_len)) / (0.7 * hub_len)) ** 2, 0.0, 1))
    hub_profile = np.maximum(np.where(hub_y > y_p - 0.05 * hub_len, hub_r, hub_profile), 0.04 * hub_r)
    blades = [_propeller_blade(p, radius, hub_r, y_p, z_s, 2 * np.pi * b / p.blades, int(36 * res), int(26 * res))
              for b in range(p.blades)]
    parts.append(TriangleMesh.concatenate([_revolve(hub_y, hub_profile, z_s, int(36 * res), PROPELLER)] + blades))
    z_top_rudder = -0.85 * p.counter_depth_ratio * p.depth  # buried in the counter
    parts.append(_rudder(p, y_rudder_le, z_top_rudder, -p.depth + 0.07 * p.depth, int(40 * res), int(34 * res)))
    mesh = TriangleMesh.concatenate(parts)
    mesh.component_names = dict(COMPONENT_NAMES)
    return mesh
