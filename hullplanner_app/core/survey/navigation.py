"""Navigation drift correction: align the survey's passes to each other.

The vehicle places every frame with its dead-reckoned pose (DVL + IMU), which
drifts as a random walk over the distance travelled. Frames close in time share
almost the same error, frames far apart do not, so the same hull plating seen
on two circuits appears twice, a few centimetres apart. Meshing such a cloud
blurs the surface by the drift, not by the sonar's range noise.

The correction cuts the track into pieces of a few metres, gives each piece an
unknown correction (a translation and a heading change about the piece's
centre), and solves for all corrections at once: point-to-plane distances
between overlapping pieces must vanish (robustly weighted), while the
corrections follow the random-walk prior of the navigation (neighbouring
pieces differ by about drift * sqrt(length)) and the first piece stays where
the survey started. Correspondences are found again after each solve, as in
ICP. The points are then moved with the correction interpolated along the
track, frame by frame.

Only the relative geometry of the passes is observable: a drift that moves
every pass the same way (the start fix itself) cannot be seen in the data and
is left alone.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

from hullplanner_app.core.base.errors import Cancelled, InputError


ALIGN_LABEL = "Align passes (navigation drift)"


@dataclass(frozen=True)
class DriftSettings:
    """How the passes are aligned; defaults suit a DVL-aided hull survey."""

    piece_length_m: float = 6.0  # track length of one piece with one correction
    drift_m_per_sqrt_m: float = 0.003  # expected navigation drift (position random walk)
    heading_drift_deg_per_sqrt_m: float = 0.01
    max_pair_distance_m: float = 0.25  # farther pairs are not the same surface
    robust_scale_m: float = 0.03  # Cauchy weight scale, about the range noise
    sample_points: int = 60000  # points used to estimate the corrections
    iterations: int = 20
    normal_neighbours: int = 16
    max_frame_spacing_m: float = 0.12  # sparser surveys overlap too little to align reliably
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class DriftCorrection:
    """The correction per frame and what it did."""

    frames: np.ndarray  # (F,) frame indices, sorted
    shift_m: np.ndarray  # (F, 3) translation added to the frame's points
    turn_rad: np.ndarray  # (F,) heading change about the frame's sensor position
    figures: dict

    def apply(self, points: np.ndarray, frame: np.ndarray, sensor: np.ndarray) -> np.ndarray:
        """Corrected copies of ``points`` (each point moves with its frame)."""
        row = np.searchsorted(self.frames, frame)
        row = np.clip(row, 0, len(self.frames) - 1)
        known = self.frames[row] == frame
        shift = np.where(known[:, None], self.shift_m[row], 0.0)
        turn = np.where(known, self.turn_rad[row], 0.0)
        rel = np.asarray(points, np.float64) - sensor
        c, s = np.cos(turn), np.sin(turn)
        out = np.empty_like(rel)
        out[:, 0] = c * rel[:, 0] - s * rel[:, 1]
        out[:, 1] = s * rel[:, 0] + c * rel[:, 1]
        out[:, 2] = rel[:, 2]
        return out + sensor + shift


def _normals(points: np.ndarray, k: int) -> np.ndarray:
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(k))
    return np.asarray(pcd.normals)


def _rotate(rel: np.ndarray, turn: np.ndarray) -> np.ndarray:
    c, s = np.cos(turn), np.sin(turn)
    return np.column_stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1], rel[:, 2]])


def correct_drift(points: np.ndarray, frame: np.ndarray, sensor: np.ndarray,
                  settings: DriftSettings = DriftSettings(),
                  progress: Callable[[float], None] | None = None,
                  cancel: Callable[[], bool] | None = None) -> DriftCorrection:
    """Estimate the drift correction of every frame from the overlap of the passes.

    ``points`` (N, 3) metres, ``frame`` (N,) the sonar frame of each point and
    ``sensor`` (N, 3) the navigation position of that frame (the survey's
    per-point attributes ``frame`` and ``sensor``).
    """
    started = time.perf_counter()
    points = np.asarray(points, np.float64)
    frame = np.asarray(frame).astype(np.int64)
    sensor = np.asarray(sensor, np.float64)
    if len(points) < 100:
        raise InputError(f"holds {len(points)} points, too few to align the survey's passes")
    frames, first = np.unique(frame, return_index=True)
    frame_pos = sensor[first]
    steps = np.linalg.norm(np.diff(frame_pos, axis=0), axis=1)
    if len(steps) and np.median(steps) > settings.max_frame_spacing_m:
        raise InputError(f"the survey's frames are {np.median(steps):.2f} m apart along the track; aligning passes "
                         f"needs frames at most {settings.max_frame_spacing_m:.2f} m apart (a denser survey)")
    track = np.concatenate([[0.0], np.cumsum(steps)])
    n_pieces = max(1, int(np.ceil((track[-1] + 1e-9) / settings.piece_length_m)))
    piece_of_frame = np.minimum((track / settings.piece_length_m).astype(int), n_pieces - 1)
    piece_track = np.array([track[piece_of_frame == k].mean() if np.any(piece_of_frame == k) else np.nan
                            for k in range(n_pieces)])
    identity = DriftCorrection(frames, np.zeros((len(frames), 3)), np.zeros(len(frames)),
                               {"pieces": n_pieces, "track_m": round(float(track[-1]), 1)})
    if n_pieces < 2:
        identity.figures.update(seconds=round(time.perf_counter() - started, 2), pairs=0)
        return identity

    rng = np.random.default_rng(settings.seed)
    pick = rng.choice(len(points), min(settings.sample_points, len(points)), replace=False)
    pts, fr, sen = points[pick], frame[pick], sensor[pick]
    piece = piece_of_frame[np.searchsorted(frames, fr)]
    centres = np.zeros((n_pieces, 3))
    np.add.at(centres, piece, sen)
    counts = np.bincount(piece, minlength=n_pieces)
    centres /= np.maximum(counts, 1)[:, None]

    shift = np.zeros((n_pieces, 3))
    turn = np.zeros(n_pieces)
    # random-walk prior between neighbouring pieces, anchor on the first
    step = np.diff(np.nan_to_num(piece_track, nan=0.0))
    step = np.maximum(np.abs(step), settings.piece_length_m * 0.5)
    sig_t = settings.drift_m_per_sqrt_m * np.sqrt(step)
    sig_r = np.radians(settings.heading_drift_deg_per_sqrt_m) * np.sqrt(step)
    n_unknown = 4 * n_pieces
    prior_rows, prior_cols, prior_vals = [], [], []
    row = 0
    for k in range(1, n_pieces):
        for d in range(4):
            w = 1.0 / (sig_t[k - 1] if d < 3 else sig_r[k - 1])
            prior_rows += [row, row]
            prior_cols += [4 * k + d, 4 * (k - 1) + d]
            prior_vals += [w, -w]
            row += 1
    for d in range(4):  # the survey starts at a fix: piece 0 has (almost) no correction
        prior_rows.append(row)
        prior_cols.append(d)
        prior_vals.append(1e3)
        row += 1
    prior = sp.csr_matrix((prior_vals, (prior_rows, prior_cols)), shape=(row, n_unknown))
    prior_ata = (prior.T @ prior).tocsc()

    pairs_used = 0
    rms_before = rms_after = None
    for it in range(settings.iterations):
        if cancel is not None and cancel():
            raise Cancelled()
        moved = _rotate(pts - centres[piece], turn[piece]) + centres[piece] + shift[piece]
        normals = _normals(moved, settings.normal_neighbours)
        tree = cKDTree(moved, balanced_tree=False)
        dist, idx = tree.query(moved, k=12, distance_upper_bound=settings.max_pair_distance_m, workers=-1)
        valid = np.isfinite(dist)
        idx = np.where(valid, idx, 0)
        other = valid & (piece[idx] != piece[:, None])
        has = other.any(axis=1)
        first_other = np.argmax(other, axis=1)
        src = np.nonzero(has)[0]
        dst = idx[src, first_other[src]]
        if len(src) < 50:
            break
        n = normals[dst]
        r = np.einsum("ij,ij->i", moved[src] - moved[dst], n)
        w = 1.0 / (1.0 + (r / settings.robust_scale_m) ** 2)  # Cauchy
        rms = float(np.sqrt(np.mean(r ** 2)))
        if rms_before is None:
            rms_before = rms
        rms_after = rms
        a, b = piece[src], piece[dst]
        za = np.column_stack([-(moved[src, 1] - centres[a, 1]), moved[src, 0] - centres[a, 0]])
        zb = np.column_stack([-(moved[dst, 1] - centres[b, 1]), moved[dst, 0] - centres[b, 0]])
        ja = np.column_stack([n, n[:, 0] * za[:, 0] + n[:, 1] * za[:, 1]])
        jb = -np.column_stack([n, n[:, 0] * zb[:, 0] + n[:, 1] * zb[:, 1]])
        m = len(src)
        rows = np.repeat(np.arange(m), 8)
        cols = np.column_stack([4 * a[:, None] + np.arange(4), 4 * b[:, None] + np.arange(4)]).ravel()
        sw = np.sqrt(w) / settings.robust_scale_m
        vals = (np.column_stack([ja, jb]) * sw[:, None]).ravel()
        jac = sp.csr_matrix((vals, (rows, cols)), shape=(m, n_unknown))
        current = np.column_stack([shift, turn]).ravel()
        lhs = (jac.T @ jac).tocsc() + prior_ata
        rhs = -(jac.T @ (r * sw)) - prior_ata @ current
        delta = spsolve(lhs, rhs)
        shift += delta.reshape(-1, 4)[:, :3]
        turn += delta.reshape(-1, 4)[:, 3]
        pairs_used = m
        if progress is not None:
            progress((it + 1) / settings.iterations)
        if np.abs(delta.reshape(-1, 4)[:, :3]).max() < 2e-4:
            break

    # interpolate along the track so neighbouring frames move smoothly
    ok = np.isfinite(piece_track)
    frame_shift = np.column_stack([np.interp(track, piece_track[ok], shift[ok, d]) for d in range(3)])
    frame_turn = np.interp(track, piece_track[ok], turn[ok])
    # the heading change acts about each piece's centre; about a frame's sensor it is a turn plus a shift
    centre_of_frame = np.column_stack([np.interp(track, piece_track[ok], centres[ok, d]) for d in range(3)])
    lever = frame_pos - centre_of_frame
    frame_shift += _rotate(lever, frame_turn) - lever
    figures = {
        "pieces": n_pieces, "track_m": round(float(track[-1]), 1), "pairs": int(pairs_used),
        "iterations": it + 1,
        "pair_rms_before_m": None if rms_before is None else round(rms_before, 4),
        "pair_rms_after_m": None if rms_after is None else round(rms_after, 4),
        "max_shift_m": round(float(np.linalg.norm(frame_shift, axis=1).max()), 4),
        "max_turn_deg": round(float(np.degrees(np.abs(frame_turn).max())), 3),
        "seconds": round(time.perf_counter() - started, 2),
    }
    return DriftCorrection(frames, frame_shift, frame_turn, figures)


def drift_corrected_points(cloud, keep: np.ndarray | None = None, settings: DriftSettings = DriftSettings(),
                           progress: Callable[[float], None] | None = None,
                           cancel: Callable[[], bool] | None = None) -> tuple[np.ndarray, dict]:
    """All of ``cloud``'s points moved by the correction estimated from the kept ones.

    The estimate uses only kept points (noise and second returns would pull the
    passes together wrongly), but every point moves with its frame, so a crop
    undone later still lines up. Returns (points (N, 3), figures).
    """
    missing = [name for name in ("frame", "sensor") if name not in cloud.attributes]
    if missing:
        raise InputError(f"the cloud has no per-point {' or '.join(missing)}, so its passes cannot be aligned "
                         "(only clouds made from a survey's frames carry them)")
    keep = np.ones(len(cloud), bool) if keep is None else np.asarray(keep, bool)
    frame = np.asarray(cloud.attributes["frame"])
    sensor = np.asarray(cloud.attributes["sensor"], np.float64)
    correction = correct_drift(cloud.points[keep], frame[keep], sensor[keep], settings, progress, cancel)
    return correction.apply(cloud.points, frame, sensor), correction.figures
