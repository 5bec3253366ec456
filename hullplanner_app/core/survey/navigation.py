"""Navigation drift correction: align the survey's passes to each other.

The vehicle places every frame with its dead-reckoned pose (DVL + IMU), which
drifts as a random walk over the distance travelled. Frames close in time share
almost the same error, frames far apart do not, so the same hull plating seen
on two circuits appears twice, a few centimetres apart. Meshing such a cloud
blurs the surface by the drift, not by the sonar's range noise.

The correction cuts the track into pieces of a few metres, gives each piece an
unknown correction (a translation and a heading change about the piece's
centre), and solves for all corrections at once: the distances from one
piece's points to the local planes of another piece's own points must vanish
(robustly weighted, one observation per cell of overlap), while the
corrections follow the random-walk prior of the navigation (neighbouring
pieces differ by about drift * sqrt(length), each by about drift * sqrt(track
since the start)). Correspondences are found again after each solve, as in
ICP. The points are then moved with the correction interpolated along the
track, frame by frame.

Only the relative geometry of the passes is observable: a drift that moves
every pass the same way (the start fix itself) cannot be seen in the data and
is left alone. A correction the drift model cannot explain (a piece moved by
more than ``max_drift_sigmas`` times the drift expected over the track), or one
that does not lower the mismatch between the passes, is rejected with a
sentence that says so (InputError: `clean` reports it as skipped).

Measured (benchmarks/bench_alignment.py, mean distance of the points to the hull,
navigated -> aligned, with the true poses; the true poses less their common drift,
which no data show, in brackets): Nantucket with drift 2.88 -> 2.83 cm (2.50; 2.70),
without drift 2.50 (rejected: no lower mismatch); the CAD-like open stern with drift
3.34 -> 3.14 cm (2.74; 3.26), without drift 2.74 -> 2.80 cm. The solve this replaced
(point-to-point pairs in the mixed cloud, Cauchy weights, every pair an independent
observation, the first piece fixed) gave 2.67, 3.07, 5.20 and 5.08 cm.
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
    robust_scale_m: float = 0.03  # Geman-McClure weight scale, about the range noise
    sample_points: int = 60000  # points used to estimate the corrections
    iterations: int = 20
    plane_neighbours: int = 20  # a piece's own points that make its local plane
    cell_m: float = 0.25  # pairs in one cell (and pair of pieces) count as one observation
    max_drift_sigmas: float = 4.0  # a correction beyond this many times the expected drift is rejected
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


def _rotate(rel: np.ndarray, turn: np.ndarray) -> np.ndarray:
    c, s = np.cos(turn), np.sin(turn)
    return np.column_stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1], rel[:, 2]])


def _local_planes(own: np.ndarray, own_sensor: np.ndarray, tree: cKDTree, query: np.ndarray, k: int,
                  radius: float, query_view: np.ndarray):
    """The plane of one piece's own points around each query point (all in that piece's frame):
    centroid (M, 3), unit normal facing the piece's sonar (M, 3), and whether the plane is
    usable: k points within ``radius``, flat, and seen from the same side as the query point
    (a point on the far face of a rudder or blade is not the same surface)."""
    dist, idx = tree.query(query, k=k, distance_upper_bound=radius, workers=-1)
    full = np.isfinite(dist).all(axis=1)
    idx = np.where(np.isfinite(dist), idx, 0)
    near = own[idx]
    centre = near.mean(axis=1)
    spread = near - centre[:, None]
    value, vector = np.linalg.eigh(np.einsum("mki,mkj->mij", spread, spread) / k)
    normal = vector[:, :, 0]
    flip = np.einsum("ij,ij->i", normal, own_sensor[idx].mean(axis=1) - centre) < 0
    normal[flip] *= -1
    flat = value[:, 0] < 0.3 * value[:, 1]
    same_side = np.einsum("ij,ij->i", normal, query_view) > 0
    return centre, normal, full & flat & same_side


def correct_drift(points: np.ndarray, frame: np.ndarray, sensor: np.ndarray,
                  settings: DriftSettings = DriftSettings(),
                  progress: Callable[[float], None] | None = None,
                  cancel: Callable[[], bool] | None = None) -> DriftCorrection:
    """Estimate the drift correction of every frame from the overlap of the passes.

    ``points`` (N, 3) metres, ``frame`` (N,) the sonar frame of each point and
    ``sensor`` (N, 3) the navigation position of that frame (the survey's
    per-point attributes ``frame`` and ``sensor``).

    Each sampled point is compared with the local plane of another piece's own
    points (centroid and normal of its ``plane_neighbours`` nearest, all the
    piece's points), not with one noisy point of the mixed cloud. Pairs that
    share a cell of ``cell_m`` and a pair of pieces share their planes, so they
    count as one observation together; without this the tens of thousands of
    correlated pairs outweigh the navigation's prior by orders of magnitude and
    the solve slides the passes along the hull by their noise (measured: 8 cm of
    shift on a survey without any drift). Besides the random walk between
    neighbouring pieces, each piece's correction has the navigation's own prior,
    N(0, drift^2 * track since the start): the data see only how the passes sit
    relative to each other, so a common slide of all of them is left to the prior.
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

    all_piece = piece_of_frame[np.searchsorted(frames, frame)]
    centres = np.zeros((n_pieces, 3))
    np.add.at(centres, all_piece, sensor)
    centres /= np.maximum(np.bincount(all_piece, minlength=n_pieces), 1)[:, None]
    by_piece = np.argsort(all_piece, kind="stable")  # one pass, not one mask per piece
    split = np.searchsorted(all_piece[by_piece], np.arange(1, n_pieces))
    own = np.split(points[by_piece], split)
    own_sensor = np.split(sensor[by_piece], split)
    trees = [cKDTree(p) if len(p) >= settings.plane_neighbours else None for p in own]
    rng = np.random.default_rng(settings.seed)
    pick = rng.choice(len(points), min(settings.sample_points, len(points)), replace=False)
    pts, sen, piece = points[pick], sensor[pick], all_piece[pick]

    shift = np.zeros((n_pieces, 3))
    turn = np.zeros(n_pieces)
    # random-walk prior between neighbouring pieces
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
    # the navigation's own model of each piece: its drift since the survey's start, N(0, drift^2 * track)
    since_start = np.sqrt(np.maximum(np.nan_to_num(piece_track, nan=0.0), settings.piece_length_m))
    for k in range(n_pieces):
        for d in range(4):
            sigma = settings.drift_m_per_sqrt_m if d < 3 else np.radians(settings.heading_drift_deg_per_sqrt_m)
            prior_rows.append(row)
            prior_cols.append(4 * k + d)
            prior_vals.append(1.0 / (sigma * since_start[k]))
            row += 1
    prior = sp.csr_matrix((prior_vals, (prior_rows, prior_cols)), shape=(row, n_unknown))
    prior_ata = (prior.T @ prior).tocsc()

    pairs_used = cells_used = 0
    rms_before = rms_after = None
    for it in range(settings.iterations):
        if cancel is not None and cancel():
            raise Cancelled()
        moved = _rotate(pts - centres[piece], turn[piece]) + centres[piece] + shift[piece]
        view = _rotate(sen - pts, turn[piece])  # toward the point's own sonar, in the world
        tree = cKDTree(moved, balanced_tree=False)
        dist, idx = tree.query(moved, k=12, distance_upper_bound=settings.max_pair_distance_m, workers=-1)
        valid = np.isfinite(dist)
        idx = np.where(valid, idx, 0)
        other = valid & (piece[idx] != piece[:, None])
        has = other.any(axis=1)
        src = np.nonzero(has)[0]
        b = piece[idx[src, np.argmax(other, axis=1)[src]]]
        order = np.argsort(b, kind="stable")
        src, b = src[order], b[order]
        bounds = np.searchsorted(b, np.arange(n_pieces + 1))
        centre_w, normal_w = np.zeros((len(src), 3)), np.zeros((len(src), 3))
        usable = np.zeros(len(src), bool)
        for k in range(n_pieces):
            lo, hi = bounds[k], bounds[k + 1]
            if hi == lo or trees[k] is None:
                continue
            # the query in piece k's navigation frame, where its own points and tree are
            query = _rotate(moved[src[lo:hi]] - shift[k] - centres[k], -turn[k]) + centres[k]
            c, n, ok = _local_planes(own[k], own_sensor[k], trees[k], query, settings.plane_neighbours,
                                     settings.max_pair_distance_m, _rotate(view[src[lo:hi]], -turn[k]))
            centre_w[lo:hi] = _rotate(c - centres[k], turn[k]) + centres[k] + shift[k]
            normal_w[lo:hi] = _rotate(n, turn[k])
            usable[lo:hi] = ok
        src, b, centre_w, n = src[usable], b[usable], centre_w[usable], normal_w[usable]
        if len(src) < 50:
            break
        a = piece[src]
        r = np.einsum("ij,ij->i", moved[src] - centre_w, n)
        # Geman-McClure: a pair farther than a few range noises is another surface within reach (a
        # rudder by the hull, a blade's root) and must not pull; Cauchy's weight let such pairs slide the
        # passes (on a survey without drift: 2.90 cm from the hull with Cauchy, 2.82 with this, 2.74 true)
        w = 1.0 / (1.0 + (r / settings.robust_scale_m) ** 2) ** 2
        rms = float(np.sqrt(np.mean(r ** 2)))
        if rms_before is None:
            rms_before = rms
        rms_after = rms
        # one observation per cell and pair of pieces: its pairs share the same planes
        cell = np.floor(moved[src] / settings.cell_m).astype(np.int64)
        key = np.column_stack([cell, np.minimum(a, b), np.maximum(a, b)])
        _, inverse, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        ca, cb = centres[a] + shift[a], centres[b] + shift[b]
        za = np.column_stack([-(moved[src, 1] - ca[:, 1]), moved[src, 0] - ca[:, 0]])
        zb = np.column_stack([-(centre_w[:, 1] - cb[:, 1]), centre_w[:, 0] - cb[:, 0]])
        ja = np.column_stack([n, n[:, 0] * za[:, 0] + n[:, 1] * za[:, 1]])
        jb = -np.column_stack([n, n[:, 0] * zb[:, 0] + n[:, 1] * zb[:, 1]])
        m = len(src)
        rows = np.repeat(np.arange(m), 8)
        cols = np.column_stack([4 * a[:, None] + np.arange(4), 4 * b[:, None] + np.arange(4)]).ravel()
        sw = np.sqrt(w / count[inverse.ravel()]) / settings.robust_scale_m
        vals = (np.column_stack([ja, jb]) * sw[:, None]).ravel()
        jac = sp.csr_matrix((vals, (rows, cols)), shape=(m, n_unknown))
        current = np.column_stack([shift, turn]).ravel()
        lhs = (jac.T @ jac).tocsc() + prior_ata
        rhs = -(jac.T @ (r * sw)) - prior_ata @ current
        delta = spsolve(lhs, rhs)
        shift += delta.reshape(-1, 4)[:, :3]
        turn += delta.reshape(-1, 4)[:, 3]
        pairs_used, cells_used = m, len(count)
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
    # the navigation's own drift model bounds what a correction can be: one far beyond it
    # (or one that does not lower the mismatch) is a fit to something else, not drift
    expected = settings.drift_m_per_sqrt_m * np.sqrt(max(float(track[-1]), settings.piece_length_m))
    largest = float(np.linalg.norm(shift - shift.mean(axis=0), axis=1).max())
    figures = {
        "pieces": n_pieces, "track_m": round(float(track[-1]), 1), "pairs": int(pairs_used),
        "cells": int(cells_used), "iterations": it + 1,
        "pair_rms_before_m": None if rms_before is None else round(rms_before, 4),
        "pair_rms_after_m": None if rms_after is None else round(rms_after, 4),
        "max_shift_m": round(float(np.linalg.norm(frame_shift, axis=1).max()), 4),
        "max_turn_deg": round(float(np.degrees(np.abs(frame_turn).max())), 3),
        "expected_drift_m": round(expected, 4),
        "seconds": round(time.perf_counter() - started, 2),
    }
    if rms_before is not None and rms_after >= rms_before:
        raise InputError(f"the alignment was rejected: it did not lower the mismatch between the passes "
                         f"({100 * rms_before:.1f} -> {100 * rms_after:.1f} cm), so the navigation was kept")
    if largest > settings.max_drift_sigmas * expected:
        raise InputError(f"the alignment was rejected: it would move a piece of track by {100 * largest:.1f} cm, more "
                         f"than {settings.max_drift_sigmas:g} times the {100 * expected:.1f} cm the navigation drifts "
                         f"over {track[-1]:.0f} m, so the navigation was kept")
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
