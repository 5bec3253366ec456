"""The alignment's control cases on a small synthetic survey (seconds, no simulator):
passes without drift stay where they are, drifted passes move back toward the truth,
and a correction the drift model cannot explain is refused in one sentence."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.survey.navigation import DriftSettings, correct_drift

AXES = np.array([1.6, 2.2, 1.2])  # an ellipsoid: curved every way, so every direction is constrained


def _distance(points: np.ndarray) -> np.ndarray:
    """Distance to the ellipsoid, to first order (exact enough within centimetres of it)."""
    q = points / AXES
    f = (q ** 2).sum(axis=1) - 1.0
    return np.abs(f) / np.linalg.norm(2 * q / AXES, axis=1)


def _survey(drift_m_per_sqrt_m: float, seed: int = 3):
    """Three circuits around the ellipsoid, a frame every 8 cm, each frame seeing 12
    places of the surface within 3 m that face it, with 2 cm of range noise along the
    beam; points and sonar placed with the drifted navigation."""
    rng = np.random.default_rng(seed)
    sensor = np.vstack([np.column_stack([3.6 * np.cos(t), 4.4 * np.sin(t), np.full_like(t, z)])
                        for z in (-0.6, 0.0, 0.6) for t in [np.arange(0, 2 * np.pi, 0.08 / 4.0)]])
    steps = np.concatenate([[0.0], np.linalg.norm(np.diff(sensor, axis=0), axis=1)])
    walk = np.cumsum(rng.normal(size=(len(sensor), 3)) * drift_m_per_sqrt_m * np.sqrt(steps)[:, None], axis=0)
    v = rng.normal(size=(len(sensor), 400, 3))
    surf = v / np.linalg.norm(v, axis=2)[..., None] * AXES
    normal = surf / AXES ** 2
    normal /= np.linalg.norm(normal, axis=2)[..., None]
    beam = surf - sensor[:, None]
    rng_m = np.linalg.norm(beam, axis=2)
    facing = (np.einsum("fki,fki->fk", normal, -beam) > 0.3 * rng_m) & (rng_m < 3.0)
    rank = np.cumsum(facing, axis=1)
    use = facing & (rank <= 12)
    f, k = np.nonzero(use)
    measured = sensor[f] + beam[f, k] / rng_m[f, k, None] * (rng_m[f, k] + rng.normal(0, 0.02, len(f)))[:, None]
    return measured - walk[f], f, sensor[f] - walk[f]


SETTINGS = replace(DriftSettings(), sample_points=12_000, iterations=8)


def test_passes_without_drift_stay_on_the_surface():
    points, frame, sensor = _survey(0.0)
    before = _distance(points).mean()
    try:
        moved = correct_drift(points, frame, sensor, SETTINGS).apply(points, frame, sensor)
    except InputError as exc:  # the safety net may keep the navigation: then nothing moved
        assert "rejected" in exc.problem
        return
    assert _distance(moved).mean() < before + 0.002, (before, _distance(moved).mean())


def test_drifted_passes_move_back_toward_the_surface():
    points, frame, sensor = _survey(0.006)
    before = _distance(points).mean()
    correction = correct_drift(points, frame, sensor, replace(SETTINGS, drift_m_per_sqrt_m=0.006))
    after = _distance(correction.apply(points, frame, sensor)).mean()
    assert after < before - 0.002, (before, after, correction.figures)
    assert correction.figures["pair_rms_after_m"] < correction.figures["pair_rms_before_m"]


def test_a_correction_the_drift_model_cannot_explain_is_refused():
    points, frame, sensor = _survey(0.006)
    with pytest.raises(InputError, match="alignment was rejected: it would move a piece of track by"):
        correct_drift(points, frame, sensor, replace(SETTINGS, drift_m_per_sqrt_m=0.006, max_drift_sigmas=0.05,
                                                     iterations=2))
