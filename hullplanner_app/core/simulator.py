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
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import open3d as o3d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from hullplanner_app.core.errors import InputError
from hullplanner_app.core.geometry import PointCloud, TriangleMesh
from hullplanner_app.core.survey import (CLOUD_FILE, GROUND_TRUTH_FILE, MAX_COMPONENTS, NOISE_NAMES, SEAFLOOR,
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
    pos_a, yaw_a, kind_a = np.vstack(pos), np.concatenate(yaw), np.concatenate(kind)
    # the sonar head nods: a triangle wave in pitch, its range set by the pass kind
    phase = (np.arange(len(pos_a)) % pattern.pitch_period_frames) / pattern.pitch_period_frames
    tri = 1 - np.abs(2 * phase - 1)
    lo_p = np.where(kind_a == 0, pattern.pitch_min_deg, pattern.lane_pitch_deg[0])
    hi_p = np.where(kind_a == 0, pattern.pitch_max_deg, pattern.lane_pitch_deg[1])
    pitch = np.radians(lo_p + (hi_p - lo_p) * tri)
    step = np.concatenate([[0.0], np.linalg.norm(np.diff(pos_a, axis=0), axis=1)])
    return {"position": pos_a, "yaw": yaw_a, "pitch": pitch,
            "distance": np.cumsum(step), "time_s": np.cumsum(step) / pattern.speed_m_s}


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
    n_sub = 3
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
    from hullplanner_app.core.fileio import write_cloud, write_mesh

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_cloud(out / CLOUD_FILE, result.cloud)
    write_mesh(out / GROUND_TRUTH_FILE, result.ground_truth)
    return result.survey.save(out, {"cloud": CLOUD_FILE, "ground_truth": GROUND_TRUTH_FILE,
                                    "figures": result.figures}, compress=compress)
