"""Sonar survey simulator over any triangle mesh.

The vehicle flies a detection survey around the hull at a safe stand-off: circuits
at several depths with the sonar facing the hull, then lanes under the keel
looking up, nodding the sonar head in pitch all along. Each frame is ray cast
against the true mesh (open3d's RaycastingScene), so occlusion is real, and turned
into per-beam intensity against range with what makes real data hard: range
noise, speckle, echo strength falling with range and incidence, second returns
beyond the surface, stray returns from the water column and the seafloor, and
navigation drift (points are placed with the drifting navigation pose while the
rays are cast from the true one). Points are then the bins above a threshold.

Two survey layouts: "box" (the presets' calibrated pattern: circuits around the
bounding box, open towards +y) and "fitted" (any mesh, e.g. an open CAD stern in
any horizontal orientation: the forward cut is found on the mesh, circuits keep the
stand-off from the hull itself over the whole draft, and a pilot survey sets the
frame spacing so the hull gets the presets' surface points per square metre).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
import open3d as o3d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh
from hullplanner_app.core.io.fileio import write_cloud, write_mesh
from hullplanner_app.core.survey.stern import build_stern
from hullplanner_app.core.survey.survey import (CLOUD_FILE, GROUND_TRUTH_FILE, MAX_COMPONENTS, NOISE_NAMES, SEAFLOOR,
                                                SECOND_RETURN, SPECKLE, WATER_COLUMN, SonarConfig, Survey,
                                                beam_directions)


@dataclass(frozen=True)
class NoiseModel:
    """Noise levels of the simulated survey (defaults give data like a harbour survey)."""

    range_noise_m: float = 0.02  # standard deviation of each echo's range
    echo_gain: float = 220.0  # intensity of a head-on echo at the reference range
    reference_range_m: float = 2.0
    spreading_exponent: float = 1.0  # echo strength ~ (reference / range) ** exponent
    absorption_per_m: float = 0.03  # two-way exp(-2 a r) loss
    incidence_exponent: float = 1.5  # echo strength ~ cos(incidence) ** exponent
    pulse_sigma_bins: float = 1.0  # echo spread in range
    speckle_shape: float = 4.0  # echo amplitudes are gamma distributed with this shape (mean 1)
    background_mean: float = 4.0  # mean of the exponential background intensity
    speckle_spike_rate: float = 0.0003  # fraction of bins with an isolated bright speckle
    second_return_probability: float = 0.06  # per beam with an echo
    second_return_range_factor: tuple[float, float] = (1.3, 2.0)  # ghost range / true range
    second_return_gain: tuple[float, float] = (0.35, 0.8)
    water_column_rate: float = 0.4  # stray clusters (fish, bubbles) per frame
    seafloor_below_keel_m: float | None = 3.0  # seafloor depth under the lowest point; None: none
    seafloor_gain: float = 2.0
    nav_drift_m_per_sqrt_m: float = 0.003  # position random walk per square-root metre travelled
    nav_heading_drift_deg_per_sqrt_m: float = 0.01

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def clean(cls) -> "NoiseModel":
        """No noise at all (for tests that need the bare geometry)."""
        return cls(range_noise_m=0.0, speckle_shape=1e6, background_mean=1e-3, speckle_spike_rate=0.0,
                   second_return_probability=0.0, water_column_rate=0.0, seafloor_below_keel_m=None,
                   nav_drift_m_per_sqrt_m=0.0, nav_heading_drift_deg_per_sqrt_m=0.0)


@dataclass(frozen=True)
class SurveyPattern:
    """Where the vehicle flies and how the sonar head nods."""

    standoff_m: float = 2.5  # horizontal clearance from the hull's bounding box
    depth_spacing_m: float = 0.7  # between circuits
    frame_spacing_m: float = 0.074  # along the track
    pitch_min_deg: float = -40.0
    pitch_max_deg: float = 75.0
    pitch_period_frames: int = 36
    lane_spacing_m: float = 1.2  # under-keel lanes
    lane_pitch_deg: tuple[float, float] = (40.0, 140.0)
    closed_loop: bool = False  # False: a U around the stern, open at the forward cut
    speed_m_s: float = 0.25
    waterline_z: float | None = None  # None: the top of the mesh
    # "box": circuits around the bounding box, open towards +y (the presets' pattern);
    # "fitted": circuits that follow the hull's outline at each depth, open towards the
    # forward cut found on the mesh (any horizontal orientation), lanes across its bottom
    layout: str = "box"

    def to_dict(self) -> dict:
        return asdict(self)


PRESET_PATTERNS: dict[str, SurveyPattern] = {
    # frame spacing chosen so that the cleaned, 10 %-sub-sampled clouds come near the
    # published sizes: about 21,000 (Nantucket) and 108,000 (Curtiss) points
    "nantucket": SurveyPattern(),
    "curtiss": SurveyPattern(frame_spacing_m=0.055),
}


@dataclass
class SimulatedSurvey:
    survey: Survey
    cloud: PointCloud
    ground_truth: TriangleMesh
    seconds: float = 0.0
    figures: dict = field(default_factory=dict)


def _track_along(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a polyline (K, 2 or 3) at a fixed spacing."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    t = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.arange(0.0, t[-1] + 1e-9, spacing)
    return np.stack([np.interp(u, t, points[:, k]) for k in range(points.shape[1])], -1)


def _offset_rectangle(lo: np.ndarray, hi: np.ndarray, s: float, closed: bool) -> np.ndarray:
    """The rectangle [lo, hi] in x-y offset outward by s with round corners: from the
    forward port end, aft, around the stern and forward along starboard."""
    arc = np.linspace(0, np.pi / 2, 12)
    pts = [[lo[0] - s, hi[1]], [lo[0] - s, lo[1]]]
    pts += list(np.stack([lo[0] - s * np.cos(arc), lo[1] - s * np.sin(arc)], -1))
    pts += list(np.stack([hi[0] + s * np.sin(arc), lo[1] - s * np.cos(arc)], -1))
    pts += [[hi[0] + s, hi[1]]]
    if closed:
        pts += list(np.stack([hi[0] + s * np.cos(arc), hi[1] + s * np.sin(arc)], -1))
        pts += list(np.stack([lo[0] - s * np.sin(arc), hi[1] + s * np.cos(arc)], -1))
        pts += [[lo[0] - s, hi[1]]]
    return np.array(pts, dtype=float)


def survey_track(mesh: TriangleMesh, pattern: SurveyPattern) -> dict[str, np.ndarray]:
    """Vehicle positions, headings, sonar pitch and times of every frame."""
    if pattern.layout == "fitted":
        return fitted_track(mesh, pattern)
    if pattern.layout != "box":
        raise InputError(f"the survey layout {pattern.layout!r} is not 'box' or 'fitted'")
    lo, hi = mesh.bounds()
    top = hi[2] if pattern.waterline_z is None else pattern.waterline_z
    s = pattern.standoff_m
    ring = _track_along(_offset_rectangle(lo, hi, s, pattern.closed_loop), pattern.frame_spacing_m)
    # look at the nearest point of the hull's footprint
    target = np.clip(ring, lo[:2], hi[:2])
    look = target - ring
    ring_yaw = np.arctan2(look[:, 1], look[:, 0])
    depths = np.arange(top - 0.5 * pattern.depth_spacing_m, lo[2] - 0.3, -pattern.depth_spacing_m)
    pos, yaw, kind = [], [], []
    for i, z in enumerate(depths):
        order = slice(None) if i % 2 == 0 else slice(None, None, -1)
        pos.append(np.column_stack([ring[order], np.full(len(ring), z)]))
        yaw.append(ring_yaw[order])
        kind.append(np.zeros(len(ring), int))
    # lanes under the keel, looking up
    z_lane = lo[2] - s
    xs = np.arange(lo[0] + 0.5 * pattern.lane_spacing_m, hi[0], pattern.lane_spacing_m)
    for i, x in enumerate(xs):
        line = np.array([[x, hi[1], z_lane], [x, lo[1] - 0.6 * s, z_lane]])
        if i % 2:
            line = line[::-1]
        track = _track_along(line, pattern.frame_spacing_m)
        pos.append(track)
        yaw.append(np.full(len(track), -np.pi / 2 if i % 2 == 0 else np.pi / 2))
        kind.append(np.ones(len(track), int))
    return _nodding(pattern, np.vstack(pos), np.concatenate(yaw), np.concatenate(kind))


def mesh_components(mesh: TriangleMesh) -> tuple[np.ndarray, dict[int, str]]:
    """Component id per face: the mesh's own labels, or its connected pieces
    (largest area first) for a mesh that carries none."""
    if "component" in mesh.face_attributes and mesh.component_names:
        return mesh.face_attributes["component"].astype(np.int32), dict(mesh.component_names)
    nf, nv = len(mesh.faces), len(mesh.vertices)
    rows = np.repeat(np.arange(nf), 3)
    graph = coo_matrix((np.ones(3 * nf), (rows, mesh.faces.ravel())), shape=(nf, nv)).tocsr()
    adjacency = graph @ graph.T
    n, labels = connected_components(adjacency, directed=False)
    area = np.bincount(labels, weights=mesh.face_areas(), minlength=n)
    rank = np.empty(n, int)
    rank[np.argsort(-area)] = np.arange(n)
    comp = np.minimum(rank[labels], MAX_COMPONENTS - 1).astype(np.int32)
    names = {i: f"piece {i + 1}" for i in range(min(n, MAX_COMPONENTS))}
    if n > MAX_COMPONENTS:
        names[MAX_COMPONENTS - 1] = f"pieces {MAX_COMPONENTS} to {n}"
    return comp, names


class _Scene:
    def __init__(self, mesh: TriangleMesh):
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                                 o3d.core.Tensor(mesh.faces.astype(np.uint32)))

    def distance(self, points: np.ndarray) -> np.ndarray:
        return self.scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy().astype(np.float64)

    def closest(self, points: np.ndarray) -> np.ndarray:
        ans = self.scene.compute_closest_points(o3d.core.Tensor(points.astype(np.float32)))
        return ans["points"].numpy().astype(np.float64)

    def cast(self, origins: np.ndarray, dirs: np.ndarray):
        rays = np.hstack([origins, dirs]).astype(np.float32)
        ans = self.scene.cast_rays(o3d.core.Tensor(rays))
        return ans["t_hit"].numpy(), ans["primitive_ids"].numpy(), ans["primitive_normals"].numpy()


def simulate(mesh: TriangleMesh, sonar: SonarConfig = SonarConfig(), noise: NoiseModel = NoiseModel(),
             pattern: SurveyPattern = SurveyPattern(), seed: int = 0, min_intensity: int = 35,
             progress: Callable[[float], None] | None = None, chunk_frames: int = 128) -> SimulatedSurvey:
    """Fly the survey over ``mesh`` and return the frames, the fused raw cloud and the truth."""
    if len(mesh.faces) == 0:
        raise InputError("the mesh holds no faces, so there is nothing to survey")
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    comp_of_face, comp_names = mesh_components(mesh)
    track = survey_track(mesh, pattern)
    n_frames = len(track["yaw"])
    # navigation drift: a random walk in position and heading over distance travelled
    step = np.sqrt(np.diff(track["distance"], prepend=0.0))
    drift = np.cumsum(rng.normal(0, 1, (n_frames, 3)) * (noise.nav_drift_m_per_sqrt_m * step)[:, None], axis=0)
    yaw_drift = np.cumsum(rng.normal(0, 1, n_frames) * np.radians(noise.nav_heading_drift_deg_per_sqrt_m) * step)
    true_pose = np.column_stack([track["position"], track["yaw"]])
    nav_pose = true_pose + np.column_stack([drift, yaw_drift])

    scene = _Scene(mesh)
    lo, _ = mesh.bounds()
    floor_z = None if noise.seafloor_below_keel_m is None else lo[2] - noise.seafloor_below_keel_m
    azim = sonar.beam_azimuths()
    elev = np.radians(sonar.vertical_beam_deg) * np.array([-0.4, 0.0, 0.4])
    sub_w = np.array([0.3, 0.4, 0.3])
    nb, nk = sonar.n_beams, sonar.n_bins
    intensity = np.empty((n_frames, nb, nk), np.uint8)
    labels = np.empty((n_frames, nb, nk), np.uint8)
    for start in range(0, n_frames, chunk_frames):
        stop = min(start + chunk_frames, n_frames)
        intensity[start:stop], labels[start:stop] = _render_frames(
            rng, scene, comp_of_face, true_pose[start:stop], track["pitch"][start:stop],
            azim, elev, sub_w, sonar, noise, floor_z)
        if progress:
            progress(stop / n_frames)

    truth_names = {**{int(k): v for k, v in comp_names.items()}, **NOISE_NAMES}
    survey = Survey(sonar, track["time_s"], nav_pose, track["pitch"], intensity, true_pose, {
        "truth_names": {str(k): v for k, v in truth_names.items()},
        "noise": noise.to_dict(), "pattern": pattern.to_dict(), "seed": seed, "min_intensity": min_intensity,
    })
    cloud = survey.extract_points(min_intensity)
    cloud.attributes["truth"] = labels[cloud.attributes["frame"], cloud.attributes["beam"], cloud.attributes["bin"]]
    cloud.truth_names = truth_names
    truth = TriangleMesh(mesh.vertices, mesh.faces, face_attributes={"component": comp_of_face},
                         component_names={int(k): v for k, v in comp_names.items()})
    result = SimulatedSurvey(survey, cloud, truth, time.perf_counter() - started)
    result.figures = survey_figures(result)
    return result


def _render_frames(rng, scene: _Scene, comp_of_face, pose, pitch, azim, elev, sub_w, sonar: SonarConfig,
                   noise: NoiseModel, floor_z):
    """Intensity (F, beams, bins) and the dominant source label of every bin."""
    nf, nb, nk, ns = len(pose), len(azim), sonar.n_bins, len(elev)
    dirs = beam_directions(pose[:, 3, None, None], pitch[:, None, None], azim[None, :, None], elev[None, None, :])
    origins = np.broadcast_to(pose[:, None, None, :3], dirs.shape)
    t_hit, prim, normals = scene.cast(origins.reshape(-1, 3), dirs.reshape(-1, 3))
    t_hit = t_hit.reshape(nf, nb, ns).astype(np.float64)
    cos_inc = np.abs(np.einsum("ijkl,ijkl->ijk", normals.reshape(nf, nb, ns, 3), dirs))
    label = np.where(np.isfinite(t_hit), comp_of_face[np.minimum(prim, len(comp_of_face) - 1)].reshape(nf, nb, ns), 0)
    gain = np.full_like(t_hit, 1.0)
    if floor_z is not None:
        dz = dirs[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t_floor = np.where(dz < -1e-6, (floor_z - origins[..., 2]) / dz, np.inf)
        floor = t_floor < t_hit
        t_hit = np.where(floor, t_floor, t_hit)
        cos_inc = np.where(floor, np.abs(dz), cos_inc)
        label = np.where(floor, SEAFLOOR, label)
        gain = np.where(floor, noise.seafloor_gain, gain)

    r = t_hit + rng.normal(0.0, noise.range_noise_m, t_hit.shape) if noise.range_noise_m > 0 else t_hit
    seen = np.isfinite(r) & (r > sonar.range_min_m) & (r < sonar.range_max_m)
    r_safe = np.where(seen, r, sonar.range_min_m + 1.0)
    amp = (noise.echo_gain * gain * sub_w * np.clip(cos_inc, 0, 1) ** noise.incidence_exponent
           * (noise.reference_range_m / r_safe) ** noise.spreading_exponent
           * np.exp(-2 * noise.absorption_per_m * (r_safe - noise.reference_range_m)))
    amp *= rng.gamma(noise.speckle_shape, 1.0 / noise.speckle_shape, amp.shape)
    frame_i, beam_i = np.broadcast_arrays(np.arange(nf)[:, None, None], np.arange(nb)[None, :, None], r)[:2]
    echo_f, echo_b, echo_r, echo_a, echo_l = (a[seen] for a in (frame_i, beam_i, r, amp, label))

    # second returns: a weaker ghost further along the same beam, beyond the surface
    beam_amp = np.where(seen, amp, 0).sum(-1)
    beam_r = np.where(seen, r, 0).sum(-1) / np.maximum(seen.sum(-1), 1)
    ghost = (beam_amp > 0) & (rng.random((nf, nb)) < noise.second_return_probability)
    gf, gb = np.nonzero(ghost)
    gr = beam_r[gf, gb] * rng.uniform(*noise.second_return_range_factor, len(gf))
    ga = beam_amp[gf, gb] * rng.uniform(*noise.second_return_gain, len(gf))
    # stray returns in the water column: small clusters over a few beams and bins
    n_clusters = rng.poisson(noise.water_column_rate * nf)
    cf = rng.integers(0, nf, n_clusters)
    cb = rng.integers(0, nb, n_clusters)
    cr = rng.uniform(sonar.range_min_m, sonar.range_max_m, n_clusters)
    width = rng.integers(1, 4, n_clusters)
    wf = np.repeat(cf, width)
    wb = np.clip(np.repeat(cb, width) + np.concatenate([np.arange(w) for w in width]) if n_clusters else cb, 0, nb - 1)
    wr = np.repeat(cr, width) + rng.normal(0, 0.03, len(wf))
    wa = rng.uniform(60, 200, len(wf))

    ef = np.concatenate([echo_f, gf, wf])
    eb = np.concatenate([echo_b, gb, wb])
    er = np.concatenate([echo_r, gr, wr])
    ea = np.concatenate([echo_a, ga, wa])
    el = np.concatenate([echo_l, np.full(len(gf), SECOND_RETURN), np.full(len(wf), WATER_COLUMN)]).astype(np.uint8)

    size = nf * nb * nk
    centre = (er - sonar.range_min_m) / sonar.bin_size_m - 0.5
    offsets = np.arange(-3, 4)
    bins = np.floor(centre)[:, None].astype(np.int64) + offsets[None, :]
    weight = np.exp(-0.5 * ((bins - centre[:, None]) / noise.pulse_sigma_bins) ** 2)
    ok = (bins >= 0) & (bins < nk)
    flat = ((ef * nb + eb)[:, None] * nk + bins)[ok]
    contrib = (ea[:, None] * weight)[ok]
    lab = np.broadcast_to(el[:, None], bins.shape)[ok]
    # the image is background speckle plus the echoes, built in place in float32
    image = rng.standard_exponential(size, dtype=np.float32)
    image *= noise.background_mean
    n_spikes = rng.binomial(size, noise.speckle_spike_rate) if noise.speckle_spike_rate > 0 else 0
    spikes = rng.integers(0, size, n_spikes)
    image[spikes] += rng.uniform(45, 160, n_spikes).astype(np.float32)
    # a bin's label is its strongest echo's, unless the speckle there is stronger
    order = np.lexsort((contrib, flat))
    last = np.flatnonzero(np.diff(flat[order], append=-1))
    strongest = order[last]
    label_out = np.full(size, SPECKLE, np.uint8)
    wins = contrib[strongest] >= image[flat[strongest]]
    label_out[flat[strongest][wins]] = lab[strongest][wins]
    np.add.at(image, flat, contrib.astype(np.float32))
    np.minimum(image, 255.0, out=image)
    image += 0.5  # round to the nearest integer when truncated below
    image = image.astype(np.uint8)
    return image.reshape(nf, nb, nk), label_out.reshape(nf, nb, nk)


def survey_figures(result: SimulatedSurvey) -> dict:
    cloud, truth = result.cloud, result.ground_truth
    lo, hi = truth.bounds()
    clo, chi = cloud.bounds()
    labels = cloud.attributes["truth"]
    noise = labels >= SPECKLE
    kinds = {name.split(":", 1)[1]: int((labels == code).sum()) for code, name in NOISE_NAMES.items()}
    per_component = {name: int((labels == code).sum()) for code, name in truth.component_names.items()}
    return {
        "points": int(len(cloud)),
        "frames": int(result.survey.n_frames),
        "bbox_m": [round(float(v), 3) for v in hi - lo],
        "cloud_bbox_m": [round(float(v), 3) for v in chi - clo],
        "noise_fraction": round(float(noise.mean()) if len(cloud) else 0.0, 4),
        "noise_points": kinds,
        "surface_points": int((~noise).sum()),
        "points_per_component": per_component,
        "ground_truth_triangles": int(truth.n_triangles),
        "survey_time_s": round(float(result.survey.time_s[-1]), 1) if result.survey.n_frames else 0.0,
        "seconds": round(result.seconds, 2),
    }


def save_simulation(result: SimulatedSurvey, out: str | Path, compress: bool = False) -> Path:
    """Write the survey folder: survey.json, frames.npz, cloud.ply, ground_truth.ply."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_cloud(out / CLOUD_FILE, result.cloud)
    write_mesh(out / GROUND_TRUTH_FILE, result.ground_truth)
    return result.survey.save(out, {"cloud": CLOUD_FILE, "ground_truth": GROUND_TRUTH_FILE,
                                    "figures": result.figures}, compress=compress)


def surveyable_faces(mesh: TriangleMesh, waterline_z: float | None = None, tol_m: float = 0.01) -> np.ndarray:
    """Faces a survey from the water can see: all but a deck lying on the waterline and a
    cap across a forward cut (flat faces on the bounding box's forward side, for the
    presets' closed sterns). Open models keep every face."""
    lo, hi = mesh.bounds()
    top = hi[2] if waterline_z is None else waterline_z
    tri = mesh.vertices[mesh.faces]
    normal = mesh.face_normals()
    deck = (np.abs(tri[..., 2] - top).max(1) < tol_m) & (np.abs(normal[:, 2]) > 0.99)
    forward = survey_frame(mesh).forward
    along = tri @ forward
    cut_at = (mesh.vertices @ forward).max()
    cap = (np.abs(along - cut_at).max(1) < tol_m) & (np.abs(normal @ forward) > 0.99)
    return ~(deck | cap)


def coverage_density(mesh: TriangleMesh, points: np.ndarray, components: np.ndarray | None = None,
                     names: dict[int, str] | None = None, within_m: float = 0.05,
                     sample_spacing_m: float = 0.02, seed: int = 0) -> dict:
    """How densely ``points`` (surface points of a survey) cover the mesh's surveyable surface.

    ``points_per_m2``: points per square metre of surveyable true surface (all of it, one
    side); ``area_within_pct``: percent of that area within ``within_m`` of a point,
    measured on samples spread evenly over the faces (one per ``sample_spacing_m`` squared);
    both also per component.
    """
    from scipy.spatial import cKDTree

    keep = surveyable_faces(mesh)
    area = mesh.face_areas() * keep
    rng = np.random.default_rng(seed)
    counts = rng.poisson(area / sample_spacing_m**2)
    face = np.repeat(np.arange(len(mesh.faces)), counts)
    r1, r2 = rng.random(len(face)), rng.random(len(face))
    s = np.sqrt(r1)
    tri = mesh.vertices[mesh.faces[face]]
    samples = (1 - s)[:, None] * tri[:, 0] + (s * (1 - r2))[:, None] * tri[:, 1] + (s * r2)[:, None] * tri[:, 2]
    if len(points):
        dist, _ = cKDTree(points).query(samples, distance_upper_bound=within_m)
        near = np.isfinite(dist)
    else:
        near = np.zeros(len(samples), bool)
    comp = np.zeros(len(mesh.faces), np.int32) if components is None else components
    names = names or {0: "all"}
    out = {"surface_points": int(len(points)), "surveyable_area_m2": round(float(area.sum()), 3),
           "points_per_m2": round(len(points) / max(area.sum(), 1e-9), 1),
           "area_within_pct": round(100 * float(near.mean()) if len(near) else 0.0, 2),
           "within_m": within_m, "per_component": {}}
    sample_comp = comp[face]
    for code, name in names.items():
        mine = sample_comp == code
        a = float(area[comp == code].sum())
        if a <= 0:
            continue
        out["per_component"][name] = {"area_m2": round(a, 3),
                                      "area_within_pct": round(100 * float(near[mine].mean()) if mine.any() else 0.0, 2)}
    return out


def survey_coverage(result: SimulatedSurvey, within_m: float = 0.05) -> dict:
    """coverage_density of a simulated survey: its surface points (truth labels) on its truth.

    The points are placed with the vehicle's true pose (range noise and bins kept), so the
    figure says what the survey saw; navigation drift is the reconstruction's problem and
    would otherwise make a thin part's figure depend on which way the drift happened to go.
    """
    cloud, survey = result.cloud, result.survey
    surface = cloud.attributes["truth"] < SPECKLE
    f, b, k = (cloud.attributes[key][surface].astype(np.int64) for key in ("frame", "beam", "bin"))
    pose = survey.true_pose[f]
    dirs = beam_directions(pose[:, 3], survey.pitch_rad[f], survey.sonar.beam_azimuths()[b])
    points = pose[:, :3] + survey.sonar.bin_ranges()[k][:, None] * dirs
    truth = result.ground_truth
    return coverage_density(truth, points, truth.face_attributes["component"], truth.component_names, within_m)


# ----------------------------------------------------------------------------- the fitted pattern


@dataclass(frozen=True)
class SurveyFrame:
    """Which way a mesh faces: ``forward`` is a horizontal unit vector towards its forward
    cut, ``cut_found`` says whether a cut (open boundary or flat cap) was found there."""

    forward: np.ndarray
    cut_found: bool
    waterline_z: float


def survey_frame(mesh: TriangleMesh, waterline_z: float | None = None) -> SurveyFrame:
    """Find the forward cut of a stern in any horizontal orientation (z up): the side of the
    bounding box (+-x, +-y) holding the most open boundary (an open CAD export) or the
    largest flat cap (a closed stern); +y, the app's forward, when there is neither."""
    lo, hi = mesh.bounds()
    top = hi[2] if waterline_z is None else waterline_z
    tol = 2e-3 * float(np.max(hi - lo)) + 1e-9
    f = mesh.faces[mesh.faces[:, 0] != mesh.faces[:, 1]]
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    e = e[e[:, 0] != e[:, 1]]
    key, count = np.unique(e[:, 0] * len(mesh.vertices) + e[:, 1], return_counts=True)
    once = key[count == 1]
    boundary = mesh.vertices[np.stack([once // len(mesh.vertices), once % len(mesh.vertices)], -1)]  # (E, 2, 3)
    blen = np.linalg.norm(boundary[:, 1] - boundary[:, 0], axis=1)
    tri = mesh.vertices[mesh.faces]
    normal, area = mesh.face_normals(), mesh.face_areas()
    sides = [np.array(v, float) for v in ((0, 1, 0), (1, 0, 0), (0, -1, 0), (-1, 0, 0))]
    open_len, cap_area = [], []
    for d in sides:
        plane = (mesh.vertices @ d).max()
        open_len.append(float(blen[(np.abs(boundary @ d - plane) < tol).all(1)].sum()))
        on_face = (np.abs(tri @ d - plane) < tol).all(1) & (np.abs(normal @ d) > 0.99)
        cap_area.append(float(area[on_face].sum()))
    # an open cut beats any cap (a transom is a cap too); the largest cap next; else +y
    score = open_len if max(open_len) > 0 else cap_area
    k = int(np.argmax(score))
    if score[k] <= 0:
        return SurveyFrame(np.array([0.0, 1.0, 0.0]), False, float(top))
    return SurveyFrame(sides[k], True, float(top))


def _surface_samples(mesh: TriangleMesh, spacing_m: float, seed: int = 0) -> np.ndarray:
    """The vertices and points spread over the faces, about one per spacing squared."""
    rng = np.random.default_rng(seed)
    counts = rng.poisson(mesh.face_areas() / spacing_m**2)
    face = np.repeat(np.arange(len(mesh.faces)), counts)
    r1, r2 = rng.random(len(face)), rng.random(len(face))
    s = np.sqrt(r1)
    tri = mesh.vertices[mesh.faces[face]]
    inside = (1 - s)[:, None] * tri[:, 0] + (s * (1 - r2))[:, None] * tri[:, 1] + (s * r2)[:, None] * tri[:, 2]
    return np.vstack([mesh.vertices, inside])


def _standoff_outline(samples: np.ndarray, basis: np.ndarray, z: float, slab: float,
                      s: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The outer curve, in the horizontal plane at depth z, at 3-D distance s from the
    surface ``samples`` (the hull above and below the vehicle counts as it comes nearer),
    and outside the footprint of the samples within ``slab`` of z (filled from side to side
    at every station, so an open shell is solid); counter-clockwise in (across, along),
    with the horizontal unit direction from each curve point to the nearest sample."""
    import contourpy
    from scipy.ndimage import distance_transform_edt
    from scipy.spatial import cKDTree

    dz = np.abs(samples[:, 2] - z)
    near = dz < s
    if near.sum() < 3:
        return None
    uv = samples[:, :2] @ basis.T
    lo, hi = uv[near].min(0), uv[near].max(0)
    cell = max(0.04, float((hi - lo).max() + 2 * s) / 250)
    origin = lo - s - 3 * cell
    shape = np.ceil((hi - origin + s + 3 * cell) / cell).astype(int) + 1
    ij = np.floor((uv - origin) / cell).astype(int)
    # clearance: for samples at height dz the vehicle keeps sqrt(s^2 - dz^2) horizontally;
    # samples binned by dz, each bin with the radius of its nearest height
    edges = np.linspace(0.0, s, 7)
    margin = np.full(shape, np.inf)
    for k in range(len(edges) - 1):
        mine = near & (dz >= edges[k]) & (dz < edges[k + 1])
        occupied = np.zeros(shape, bool)
        occupied[ij[mine, 0], ij[mine, 1]] = True
        if k == 0:  # the footprint at the vehicle's depth, solid
            solid = np.zeros(shape, bool)
            flat = dz < slab
            solid[ij[flat, 0], ij[flat, 1]] = True
            rows = np.flatnonzero(solid.any(0))
            first = np.argmax(solid[:, rows], axis=0)
            last = shape[0] - 1 - np.argmax(solid[::-1, rows], axis=0)
            across = np.arange(shape[0])[:, None]
            solid[:, rows] = (across >= first) & (across <= last)
            occupied |= solid
        if not occupied.any():
            continue
        radius = np.sqrt(max(s**2 - edges[k] ** 2, 0.0))
        margin = np.minimum(margin, distance_transform_edt(~occupied) * cell - radius + s)
    margin[~np.isfinite(margin)] = 10 * s
    lines = contourpy.contour_generator(z=margin, line_type="Separate").lines(s)
    closed = [ln for ln in lines if len(ln) > 8 and np.allclose(ln[0], ln[-1])]
    if not closed:
        return None
    line = max(closed, key=len)[:-1][:, ::-1]  # contourpy gives (column, row) = (along, across) indices
    ring = origin + line * cell
    x, y = ring[:, 0], ring[:, 1]
    if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:
        ring = ring[::-1]
    tree = cKDTree(samples[near])
    _, idx = tree.query(np.column_stack([ring @ basis, np.full(len(ring), z)]))
    look = uv[near][idx] - ring
    # smooth the heading over about a metre of track so that it does not jump at hollows
    seg = np.linalg.norm(np.diff(ring, axis=0, append=ring[:1]), axis=1)
    width = max(1, int(round(0.5 / max(seg.mean(), 1e-9))))
    kernel = np.ones(2 * width + 1)
    look = np.stack([np.convolve(np.pad(look[:, c], width, mode="wrap"), kernel, "valid") for c in range(2)], -1)
    look /= np.maximum(np.linalg.norm(look, axis=1, keepdims=True), 1e-12)
    return ring, look


def fitted_track(mesh: TriangleMesh, pattern: SurveyPattern) -> dict[str, np.ndarray]:
    """Circuits that keep the stand-off from the hull's own outline at each depth (as a
    hull-relative vehicle flies), evenly spread over the whole draft, then lanes under the
    keel across the hull's real bottom, in the frame of the forward cut found on the mesh."""
    frame = survey_frame(mesh, pattern.waterline_z)
    fwd = frame.forward[:2]
    side = np.array([fwd[1], -fwd[0]])
    basis = np.stack([side, fwd])  # rows: across (starboard for +y forward), along
    v = mesh.vertices
    lo, hi = mesh.bounds()
    samples = _surface_samples(mesh, max(0.04, float((hi - lo).max()) / 200))
    uv = samples[:, :2] @ basis.T  # (across, along)
    top, bottom = frame.waterline_z, float(v[:, 2].min())
    s = pattern.standoff_m
    cut = (v[:, :2] @ fwd).max()
    draft = top - bottom
    n_depths = max(1, int(np.ceil(draft / pattern.depth_spacing_m)))
    depths = top - (np.arange(n_depths) + 0.5) * draft / n_depths
    slab = 0.5 * draft / n_depths  # the footprint the vehicle stays outside at its depth
    pos, yaw, kind = [], [], []
    for i, z in enumerate(depths):
        outline = _standoff_outline(samples, basis, z, slab, s)
        if outline is None:
            continue
        ring, look = outline
        if not pattern.closed_loop:
            inside = ring[:, 1] <= cut
            if not inside.all():  # start just after the gap at the cut, on the port side, and go round aft
                start = np.flatnonzero(~inside & np.roll(inside, -1))[0] + 1
                order = np.roll(np.arange(len(ring)), -start)
                order = order[inside[order]]
                ring, look = ring[order], look[order]
                ring = np.vstack([[ring[0, 0], cut], ring, [ring[-1, 0], cut]])  # end on the cut's plane
                look = np.vstack([look[:1], look, look[-1:]])
        else:
            ring, look = np.vstack([ring, ring[:1]]), np.vstack([look, look[:1]])
        seg = np.linalg.norm(np.diff(ring, axis=0), axis=1)
        t = np.concatenate([[0.0], np.cumsum(seg)])
        u = np.arange(0.0, t[-1] + 1e-9, pattern.frame_spacing_m)
        track = np.stack([np.interp(u, t, ring[:, k]) for k in range(2)], -1)
        heading = np.stack([np.interp(u, t, look[:, k]) for k in range(2)], -1)
        if i % 2:
            track, heading = track[::-1], heading[::-1]
        world, look_w = track @ basis, heading @ basis
        pos.append(np.column_stack([world, np.full(len(world), z)]))
        yaw.append(np.arctan2(look_w[:, 1], look_w[:, 0]))
        kind.append(np.zeros(len(world), int))
    # lanes under the keel along the ship, spread across the beam of its lower half
    z_lane = bottom - s
    low = samples[:, 2] < bottom + 0.5 * draft
    w_lo, w_hi = uv[low, 0].min(), uv[low, 0].max()
    n_lanes = max(1, int(np.ceil((w_hi - w_lo) / pattern.lane_spacing_m)))
    ws = w_lo + (np.arange(n_lanes) + 0.5) * (w_hi - w_lo) / n_lanes
    aft = uv[:, 1].min() - 0.6 * s
    for i, w in enumerate(ws):
        line = np.array([[w, cut], [w, aft]])
        heading = -fwd
        if i % 2:
            line, heading = line[::-1], fwd
        track = _track_along(line, pattern.frame_spacing_m) @ basis
        pos.append(np.column_stack([track, np.full(len(track), z_lane)]))
        yaw.append(np.full(len(track), np.arctan2(heading[1], heading[0])))
        kind.append(np.ones(len(track), int))
    return _nodding(pattern, np.vstack(pos), np.concatenate(yaw), np.concatenate(kind))


def _nodding(pattern: SurveyPattern, pos_a, yaw_a, kind_a) -> dict[str, np.ndarray]:
    """The sonar head nods: a triangle wave in pitch, its range set by the pass kind."""
    phase = (np.arange(len(pos_a)) % pattern.pitch_period_frames) / pattern.pitch_period_frames
    tri = 1 - np.abs(2 * phase - 1)
    lo_p = np.where(kind_a == 0, pattern.pitch_min_deg, pattern.lane_pitch_deg[0])
    hi_p = np.where(kind_a == 0, pattern.pitch_max_deg, pattern.lane_pitch_deg[1])
    pitch = np.radians(lo_p + (hi_p - lo_p) * tri)
    step = np.concatenate([[0.0], np.linalg.norm(np.diff(pos_a, axis=0), axis=1)])
    return {"position": pos_a, "yaw": yaw_a, "pitch": pitch,
            "distance": np.cumsum(step), "time_s": np.cumsum(step) / pattern.speed_m_s}


_REFERENCE_DENSITY: dict[tuple, float] = {}
PILOT_FRAME_FACTOR = 8  # the pilot survey flies one frame in this many


def _pilot_density(mesh: TriangleMesh, pattern: SurveyPattern, sonar: SonarConfig, noise: NoiseModel,
                   min_intensity: int) -> float:
    """Surface points per square metre of surveyable surface of a pilot survey flown with
    one frame in PILOT_FRAME_FACTOR, scaled back to the full frame count."""
    probe = replace(pattern, frame_spacing_m=PILOT_FRAME_FACTOR * pattern.frame_spacing_m)
    result = simulate(mesh, sonar, noise, probe, seed=0, min_intensity=min_intensity)
    density = survey_coverage(result)["points_per_m2"]
    return PILOT_FRAME_FACTOR * density


def reference_density(preset: str = "nantucket", sonar: SonarConfig = SonarConfig(),
                      noise: NoiseModel = NoiseModel(), min_intensity: int = 35) -> float:
    """Surface points per square metre that the preset's own survey gives (measured by a
    pilot survey, once per process and settings)."""
    key = (preset, sonar, noise, min_intensity)
    if key not in _REFERENCE_DENSITY:
        _REFERENCE_DENSITY[key] = _pilot_density(build_stern(preset), PRESET_PATTERNS[preset], sonar, noise,
                                                 min_intensity)
    return _REFERENCE_DENSITY[key]


def fitted_pattern(mesh: TriangleMesh, base: SurveyPattern | None = None, sonar: SonarConfig = SonarConfig(),
                   noise: NoiseModel = NoiseModel(), min_intensity: int = 35,
                   reference: str | None = "nantucket", target_points_per_m2: float | None = None) -> SurveyPattern:
    """The fitted survey of any mesh. With a ``reference`` preset (or an explicit target), its
    frame spacing is set from a pilot survey of this hull so that the hull is covered as
    densely as the preset is by its own survey (surface points per m2 of surveyable surface)."""
    pattern = replace(base or SurveyPattern(), layout="fitted")
    if reference is None and target_points_per_m2 is None:
        return pattern
    have = _pilot_density(mesh, pattern, sonar, noise, min_intensity)
    if have <= 0:
        return pattern
    target = target_points_per_m2 or reference_density(reference, sonar, noise, min_intensity)
    spacing = pattern.frame_spacing_m * have / target
    return replace(pattern, frame_spacing_m=float(np.clip(spacing, 0.005, 1.0)))
