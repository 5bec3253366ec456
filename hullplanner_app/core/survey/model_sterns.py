"""Sterns shaped like public CAD models, with the defects real exports have.

The presets (core/survey/stern.py) are closed surfaces in the app's frame, so every
mistake that adds surface over the waterline or the forward cut lands on a true
deck or cap and hides. A CAD model of a ship's stern is not like that: the hull is
an open shell (no deck, open at the waterline, cut off forward), ship length runs
along x, units are often millimetres, the rudder may touch the hull, each
propeller blade may be its own body, and the triangle soup may be non-manifold.
``build_model(name)`` gives each of those cases; ``write_models`` writes them as
the files a user would open (``hullplanner models --out DIR``).

Model frame (the CAD convention): x forward, y to port, z up, z = 0 at the
waterline; x = 0 is the aft end, x = length the forward cut. ``frame="app"``
gives the same geometry in the app's frame (x starboard, y forward, z up).
Dimensions: about 5.5 m long, 7.4 m in beam, 2.7 m from waterline to keel.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.survey.stern import (HULL, PROPELLER, RUDDER, SHAFT, SternParams, _propeller_blade,
                                        _resample_open, _revolve, _rudder, _smoothstep, section_curves)

# the real stern of issue 14: about 5.5 x 7.4 x 2.7 m, a four-blade propeller
OPEN_STERN = SternParams(
    breadth=7.4, length=5.5, depth=2.7, keel_depth=0.12, keel_half_width=0.1, counter_depth_ratio=0.45,
    transom_breadth_ratio=0.72, prop_diameter_ratio=0.62, blades=4, pitch_ratio=0.95, skew_deg=28.0,
    rake_deg=4.0, blade_tip_thickness_m=0.006, blade_chord_ratio=0.34, rudder_chord_ratio=0.34,
    rudder_thickness_ratio=0.2, shaft_radius_ratio=0.03, boss_radius_ratio=0.09, resolution=1.0,
)
RUDDER_GAP_M = 0.05  # between the rudder's top and the hull, unless it touches


@dataclass(frozen=True)
class ModelSpec:
    """One test model: what it is, how it is written, and the unit of its file."""

    description: str
    file: str  # file name written by write_models
    units: str = "m"
    rudder_touches: bool = False
    separate_blades: bool = False
    non_manifold: bool = False


MODELS: dict[str, ModelSpec] = {
    "open-stern": ModelSpec("open hull (no deck, cut forward), x forward, metres", "open-stern.ply"),
    "open-stern-mm": ModelSpec("the open stern in millimetres, as binary STL", "open-stern-mm.stl", units="mm"),
    "rudder-touching": ModelSpec("the open stern with the rudder touching the hull (no gap)",
                                 "rudder-touching.ply", rudder_touches=True),
    "separate-blades": ModelSpec("each propeller blade a separate piece cutting into the hub, as STL",
                                 "separate-blades.stl", separate_blades=True),
    "non-manifold": ModelSpec("duplicated vertices, three faces on an edge, flipped and degenerate faces",
                              "non-manifold.obj", non_manifold=True),
}
COMPONENTS = {HULL: "hull", SHAFT: "shaft", PROPELLER: "propeller", RUDDER: "rudder"}
BLADE_BASE = 10  # component ids of separate blades: 10, 11, ... (the hub stays PROPELLER)


def _open_hull(p: SternParams, skeg_end: float, n_stations: int, n_ring: int) -> TriangleMesh:
    """The afterbody as an open shell in the app's frame: sections from the starboard
    waterline down around the keel to the port waterline, a flat transom aft, and
    nothing over the waterline or across the forward cut."""
    ys = np.linspace(0.0, p.length, n_stations)
    s = ys / p.length
    half_b = 0.5 * p.breadth * (p.transom_breadth_ratio + (1 - p.transom_breadth_ratio) * _smoothstep(s / 0.7))
    bottom_full = p.depth - p.keel_depth
    # counter over the propeller, then the bottom drops to the full draft forward of it
    bottom = p.counter_depth_ratio * p.depth + (bottom_full - p.counter_depth_ratio * p.depth) * _smoothstep(
        (ys - skeg_end + 0.3 * p.depth) / (0.8 * (p.length - skeg_end)))
    exponent = 2.2 + 2.8 * _smoothstep(s / 0.8)  # rounded at the stern, a flat bottom and hard bilge forward
    skeg = _smoothstep((ys - skeg_end) / (0.05 * p.depth))
    fin_depth = (p.depth - bottom) * skeg
    n_fin = n_ring // 5
    n_side = (n_ring - n_fin) // 2
    x_fin = 1.8 * p.keel_half_width
    rings = []
    for k in range(n_stations):
        side, fin, port = section_curves(ys[k], half_b[k], exponent[k], bottom[k], fin_depth[k], x_fin,
                                         p.keel_half_width)
        rings.append(np.vstack([_resample_open(side, n_side + 1)[:-1], _resample_open(fin, n_fin + 1)[:-1],
                                _resample_open(port, n_side + 1)]))
    rings = np.array(rings)  # (S, M, 3), open curves, ends on the waterline
    n_st, m, _ = rings.shape
    i = np.arange(n_st - 1)[:, None] * m
    j = np.arange(m - 1)[None, :]
    a, b_, c, d = i + j, i + j + 1, i + j + m, i + j + 1 + m
    faces = [np.stack([a, b_, c], -1).reshape(-1, 3), np.stack([b_, d, c], -1).reshape(-1, 3)]
    verts = [rings.reshape(-1, 3)]
    # transom: the aft section closed by a row of points along the waterline, fanned from its middle
    first = rings[0]
    n_chord = max(4, int(round(np.linalg.norm(first[-1] - first[0]) / np.linalg.norm(first[1] - first[0]))))
    chord = np.linspace(first[-1], first[0], n_chord + 1)[1:-1]
    centre = np.array([[0.0, 0.0, 0.45 * first[:, 2].min()]])
    base = n_st * m
    verts += [chord, centre]
    loop = np.concatenate([np.arange(m), base + np.arange(len(chord))])
    hub = base + len(chord)
    faces.append(np.stack([np.full(len(loop), hub), np.roll(loop, -1), loop], -1))
    mesh = TriangleMesh(np.vstack(verts), np.vstack(faces))
    # outward: the starboard side's normals point to starboard
    normals, centres = mesh.face_normals(), mesh.vertices[mesh.faces].mean(1)
    starboard = centres[:, 0] > 0.8 * centres[:, 0].max()
    if normals[starboard, 0].mean() < 0:
        mesh.faces = mesh.faces[:, ::-1].copy()
    mesh.face_attributes["component"] = np.full(len(mesh.faces), HULL, np.int32)
    return mesh


def _hull_bottom_z(hull: TriangleMesh, x: float, y: float) -> float:
    """Height of the hull's underside above (x, y): where a ray going up meets it."""
    import open3d as o3d

    from hullplanner_app.core.base.mesh_quality import raycasting_scene

    scene = raycasting_scene(hull)
    ray = o3d.core.Tensor(np.array([[x, y, -50.0, 0.0, 0.0, 1.0]], np.float32))
    return -50.0 + float(scene.cast_rays(ray)["t_hit"].numpy()[0])


def build_open_stern(p: SternParams = OPEN_STERN, rudder_touches: bool = False,
                     separate_blades: bool = False) -> TriangleMesh:
    """The open stern in the app's frame with a ``component`` id per face."""
    res = p.resolution
    radius = 0.5 * p.prop_diameter_ratio * p.depth
    z_s = -p.depth + radius + 0.06 * p.depth  # shaft line: blade tips clear the keel line
    rudder_chord = p.rudder_chord_ratio * p.depth
    y_te = 0.02 * p.length
    y_rudder_le = y_te + rudder_chord
    y_p = y_rudder_le + 0.1 * p.depth + 0.15 * radius
    hub_r = 0.2 * radius
    hub_len = 0.45 * radius
    skeg_end = y_p + hub_len + 0.1 * p.depth
    hull = _open_hull(p, skeg_end, int(110 * res), int(170 * res))
    boss_r, shaft_r = p.boss_radius_ratio * p.depth, p.shaft_radius_ratio * p.depth
    boss_y = np.linspace(skeg_end, skeg_end + 0.2 * p.depth, 12)
    boss_profile = boss_r * (0.55 + 0.45 * np.sqrt(np.clip((boss_y - skeg_end) / (0.05 * p.depth), 0, 1)))
    shaft_y = np.linspace(y_p, skeg_end + 0.02 * p.depth, 6)
    shaft = TriangleMesh.concatenate([_revolve(boss_y, boss_profile, z_s, int(40 * res), SHAFT),
                                      _revolve(shaft_y, np.full(6, shaft_r), z_s, int(28 * res), SHAFT)])
    hub_y = np.linspace(y_p - 0.75 * hub_len, y_p + 0.5 * hub_len, 14)
    hub_profile = hub_r * np.sqrt(np.clip(1 - ((hub_y - (y_p - 0.05 * hub_len)) / (0.7 * hub_len)) ** 2, 0.0, 1))
    hub_profile = np.maximum(np.where(hub_y > y_p - 0.05 * hub_len, hub_r, hub_profile), 0.04 * hub_r)
    hub = _revolve(hub_y, hub_profile, z_s, int(36 * res), PROPELLER)
    blades = [_propeller_blade(p, radius, hub_r, y_p, z_s, 2 * np.pi * b / p.blades + np.pi / p.blades,
                               int(36 * res), int(26 * res)) for b in range(p.blades)]
    if separate_blades:
        for k, blade in enumerate(blades):
            blade.face_attributes["component"][:] = BLADE_BASE + k
    # the rudder's top: a gap under the counter, or touching it (a few cm into the hull)
    top_hull = _hull_bottom_z(hull, 0.0, y_te + 0.5 * rudder_chord)
    z_top = top_hull + 0.03 if rudder_touches else top_hull - RUDDER_GAP_M
    rudder = _rudder(p, y_rudder_le, z_top, -p.depth + 0.06 * p.depth, int(40 * res), int(34 * res))
    mesh = TriangleMesh.concatenate([hull, shaft, hub, *blades, rudder])
    names = dict(COMPONENTS)
    if separate_blades:
        names[PROPELLER] = "hub"
        names.update({BLADE_BASE + k: f"blade {k + 1}" for k in range(p.blades)})
    mesh.component_names = names
    return mesh


def to_model_frame(mesh: TriangleMesh) -> TriangleMesh:
    """App frame (x starboard, y forward) to the CAD frame (x forward, y port): a rotation
    about z, so orientation and face winding are kept."""
    v = mesh.vertices
    out = TriangleMesh(np.column_stack([v[:, 1], -v[:, 0], v[:, 2]]), mesh.faces.copy(),
                       dict(mesh.vertex_attributes), dict(mesh.face_attributes), dict(mesh.component_names))
    return out


def make_non_manifold(mesh: TriangleMesh, seed: int = 0) -> TriangleMesh:
    """The defects of a careless export, added to a clean mesh:

    - duplicated vertices: the rudder's faces get their own copies of every vertex (a soup);
    - three faces on one edge: a fin triangle on a hull edge, and a T-junction where a
      vertex sits on the middle of that edge;
    - flipped faces: one in 50 of the hull's faces wound the other way;
    - degenerate faces: faces with a repeated vertex and zero-area faces of collinear vertices.
    """
    rng = np.random.default_rng(seed)
    v = mesh.vertices.copy()
    f = mesh.faces.copy()
    comp = mesh.face_attributes["component"].copy()
    # duplicated vertices (rudder as a triangle soup)
    rud = np.flatnonzero(comp == RUDDER)
    soup = v[f[rud]].reshape(-1, 3)
    f[rud] = len(v) + np.arange(3 * len(rud)).reshape(-1, 3)
    v = np.vstack([v, soup])
    # flipped faces on the hull
    hull = np.flatnonzero(comp == HULL)
    flip = rng.choice(hull, len(hull) // 50, replace=False)
    f[flip] = f[flip][:, ::-1]
    # three faces on one edge: a fin on an interior hull edge, with a T-junction on it
    face = f[hull[len(hull) // 2]]
    a, b = face[0], face[1]
    normal = np.cross(v[face[1]] - v[face[0]], v[face[2]] - v[face[0]])
    normal /= np.linalg.norm(normal)
    mid = 0.5 * (v[a] + v[b])
    tip = mid + 0.15 * normal
    n0 = len(v)
    v = np.vstack([v, [tip, mid + 0.05 * normal]])
    extra = [[a, b, n0],  # the third face on edge (a, b)
             [a, n0 + 1, n0]]  # a T-junction: its vertex n0 + 1 lies inside the fin's face
    # degenerate faces: a repeated vertex, and three collinear vertices
    c = f[hull[10]]
    n1 = len(v)
    v = np.vstack([v, [0.5 * (v[c[0]] + v[c[1]])]])
    extra += [[c[0], c[0], c[1]], [c[0], n1, c[1]]]
    f = np.vstack([f, extra])
    comp = np.concatenate([comp, np.full(len(extra), HULL, np.int32)])
    return TriangleMesh(v, f, face_attributes={"component": comp}, component_names=dict(mesh.component_names))


def build_model(name: str, frame: str = "model") -> TriangleMesh:
    """One of ``MODELS`` in metres; ``frame`` "model" (x forward, as the file) or "app"."""
    if name not in MODELS:
        raise KeyError(f"unknown model {name!r}; the models are {', '.join(MODELS)}")
    spec = MODELS[name]
    mesh = build_open_stern(rudder_touches=spec.rudder_touches, separate_blades=spec.separate_blades)
    if spec.non_manifold:
        mesh = make_non_manifold(mesh)
    return to_model_frame(mesh) if frame == "model" else mesh


def write_models(out: str | Path, names: list[str] | None = None) -> dict[str, dict]:
    """Write the models as files (each in its spec's unit and format); figures per file."""
    from hullplanner_app.core.io.fileio import write_mesh
    from hullplanner_app.core.io.import_transform import UNITS

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = {}
    for name in names or list(MODELS):
        spec = MODELS[name]
        mesh = build_model(name)
        scale = 1.0 / UNITS[spec.units]
        if scale != 1.0:
            mesh.vertices = mesh.vertices * scale
        path = out / spec.file
        write_mesh(path, mesh)
        lo, hi = mesh.bounds()
        figures[name] = {"file": str(path), "units": spec.units, "axes": "x forward, z up",
                         "triangles": int(len(mesh.faces)), "extent": [round(float(x), 3) for x in hi - lo],
                         "description": spec.description}
    return figures
