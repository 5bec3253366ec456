"""Automatic partition: thin parts (seen from both sides) apart from the hull."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hullplanner_app.core.cleaning import components as P
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document.project import DEFAULT_COMPONENTS


def _sphere(radius: float, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Points on a sphere seen from outside: each from a sonar 2.5 m off the surface."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5 ** 0.5) * i
    normal = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    pts = radius * normal + rng.normal(0, 0.01, (n, 3))
    sensor = pts + 2.5 * normal + rng.normal(0, 0.3, (n, 3))
    return pts, sensor


def _plate_pair(gap: float, size: tuple[float, float], top_z: float, per_m2: float, rng):
    """A thin plate in the y-z plane: two faces ``gap`` apart, each seen from its own side."""
    height, width = size
    n = int(per_m2 * height * width)
    pts, sensor = [], []
    for side in (-1, 1):
        p = np.column_stack([np.full(n, side * gap / 2), rng.uniform(-width / 2, width / 2, n),
                             rng.uniform(top_z - height, top_z, n)])
        p[:, 0] += rng.normal(0, 0.005, n)
        s = p + np.column_stack([np.full(n, side * 2.5), rng.normal(0, 0.5, n), rng.normal(0, 0.5, n)])
        pts.append(p)
        sensor.append(s)
    return np.vstack(pts), np.vstack(sensor)


@pytest.fixture(scope="module")
def sphere_and_plate():
    rng = np.random.default_rng(3)
    sphere, s_sensor = _sphere(2.0, 40_000, rng)
    # a plate 5 cm thick hanging from the bottom of the sphere, like a rudder under a hull
    plate, p_sensor = _plate_pair(0.05, (1.8, 1.2), -1.9, 1500, rng)
    pts = np.vstack([sphere, plate])
    sensor = np.vstack([s_sensor, p_sensor])
    is_plate = np.r_[np.zeros(len(sphere), bool), np.ones(len(plate), bool)]
    return pts, sensor, is_plate


def test_auto_partition_separates_a_thin_plate_from_a_big_sphere(sphere_and_plate):
    pts, sensor, is_plate = sphere_and_plate
    labels, names = P.auto_partition(pts, sensor)
    assert labels.dtype == np.int16 and len(labels) == len(pts)
    assert (labels >= 0).all()  # every point gets a component
    assert (labels[~is_plate] == P.HULL).mean() > 0.98
    plate_ids, counts = np.unique(labels[is_plate], return_counts=True)
    plate_id = plate_ids[np.argmax(counts)]
    assert plate_id != P.HULL
    assert counts.max() / is_plate.sum() > 0.9
    # a flat plate hanging from the hull by one edge is named a rudder, with the project's id
    assert plate_id == P.RUDDER and names[plate_id] == "rudder" and names[P.HULL] == "hull"


def test_a_surface_seen_from_one_side_only_is_not_thin(sphere_and_plate):
    pts, sensor, is_plate = sphere_and_plate
    thin, _ = P.thin_flags(pts, sensor, thin_m=0.25)
    away = ~is_plate & (pts[:, 2] > -1.5)  # the sphere away from where the plate hangs
    assert thin[away].mean() < 0.005
    assert thin[is_plate].mean() > 0.9


def test_a_face_seen_from_one_side_is_thin_when_water_was_seen_behind_it():
    rng = np.random.default_rng(4)
    plate, sensor = _plate_pair(0.05, (1.8, 1.2), -1.9, 1500, rng)
    face = plate[:, 0] < 0  # only the port face was measured
    alone, _ = P.thin_flags(plate[face], sensor[face], thin_m=0.25)
    assert alone.mean() < 0.1  # nothing tells it from the skin of a solid
    # rays to a wall just aft of the plate passed through the water behind it
    n = 4000
    wall = np.column_stack([rng.uniform(0.05, 0.4, n), np.full(n, -1.0), rng.uniform(-3.7, -1.9, n)])
    wall_sensor = wall + np.column_stack([rng.normal(0, 0.02, n), np.full(n, 4.0), rng.normal(0, 0.2, n)])
    thin, _ = P.thin_flags(np.vstack([plate[face], wall]), np.vstack([sensor[face], wall_sensor]), thin_m=0.25)
    assert thin[:face.sum()].mean() > 0.8


def test_default_names_match_the_project_defaults():
    for i, (name, _) in enumerate(DEFAULT_COMPONENTS):
        assert P.DEFAULT_NAMES[i] == name
    assert (P.HULL, P.SHAFT, P.PROPELLER, P.RUDDER) == (0, 1, 2, 3)


def test_auto_partition_needs_sonar_positions(sphere_and_plate):
    pts, sensor, _ = sphere_and_plate
    with pytest.raises(InputError, match="no sonar positions"):
        P.auto_partition(pts)
    with pytest.raises(InputError, match="rows"):
        P.auto_partition(pts, sensor[:10])
    labels, names = P.auto_partition(np.zeros((0, 3)), np.zeros((0, 3)))
    assert len(labels) == 0 and names == {}


def test_partition_agreement_by_hand():
    truth = np.array([0, 0, 0, 3, 3, 2])
    labels = np.array([0, 0, 5, 5, 5, 0])  # component 5 is mostly rudder, 0 mostly hull
    ag = P.partition_agreement(truth, labels)
    assert ag[0] == pytest.approx(2 / 3) and ag[3] == 1.0 and ag[2] == 0.0
    assert ag["overall"] == pytest.approx(4 / 6)


def test_auto_partition_finds_rudder_and_propeller_on_a_simulated_stern():
    from hullplanner_app.core.cleaning.cleaning import auto_clean
    from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, simulate
    from hullplanner_app.core.survey.stern import build_stern

    pattern = replace(PRESET_PATTERNS["nantucket"], frame_spacing_m=0.15)
    cloud = simulate(build_stern("nantucket"), pattern=pattern, seed=7).cloud
    kept = cloud.subset(auto_clean(cloud)[-1].keep)
    labels, names = P.auto_partition(kept)  # the cloud's own sensor attribute
    truth = kept.attributes["truth"]
    surface = truth < 200
    ag = P.partition_agreement(truth[surface], labels[surface])
    assert ag[0] > 0.98 and ag[2] > 0.9 and ag[3] > 0.9
    assert names.get(P.RUDDER) == "rudder" and names.get(P.PROPELLER) == "propeller"
    # the rudder mostly carries the rudder id, the propeller the propeller id
    assert (labels[truth == 3] == P.RUDDER).mean() > 0.7
    assert (labels[truth == 2] == P.PROPELLER).mean() > 0.9


def test_a_fin_along_the_hull_joins_the_hull():
    """A thin plate attached along its whole length under a flat bottom (a skeg, a
    keel bar) meshes with the hull: no part of its own; the same plate hanging by
    one end is a rudder."""
    rng = np.random.default_rng(6)
    n = 60_000
    bottom = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.normal(0, 0.005, n)])
    keep = ~((np.abs(bottom[:, 0]) < 0.03) & (np.abs(bottom[:, 1]) < 1.0))  # where the fin meets it
    bottom = bottom[keep]
    b_sensor = bottom + np.column_stack([rng.normal(0, 0.5, len(bottom)), rng.normal(0, 0.5, len(bottom)),
                                         np.full(len(bottom), -2.5)])
    for size, is_fin in (((0.3, 2.0), True), ((1.2, 0.4), False)):  # (height, length along the bottom)
        plate, p_sensor = _plate_pair(0.05, size, 0.0, 2500, rng)
        pts, sensor = np.vstack([bottom, plate]), np.vstack([b_sensor, p_sensor])
        labels, names = P.auto_partition(pts, sensor)
        on_plate = labels[len(bottom):]
        if is_fin:
            assert (on_plate == P.HULL).mean() > 0.9 and set(names) == {P.HULL}
        else:
            assert (on_plate == P.RUDDER).mean() > 0.9 and names[P.RUDDER] == "rudder"
        assert (labels[:len(bottom)] == P.HULL).mean() > 0.98


@pytest.fixture(scope="module")
def cad_stern():
    """The CAD-like open stern (issue 14) and the fitted survey `simulate --model open-stern` flies."""
    from hullplanner_app.core.survey.model_sterns import build_model
    from hullplanner_app.core.survey.simulator import NoiseModel, SurveyPattern, fitted_pattern

    truth = build_model("open-stern", frame="app")
    return truth, fitted_pattern(truth, SurveyPattern(), noise=NoiseModel())


@pytest.fixture(scope="module")
def sparse_cad_survey(cad_stern):
    """The CAD-like open stern (issue 14) surveyed with a third of the frames, as
    bench_fidelity does, cleaned by the truth labels: points, sensor, truth."""
    from hullplanner_app.core.survey.simulator import simulate

    truth, pattern = cad_stern
    pattern = replace(pattern, frame_spacing_m=pattern.frame_spacing_m / 0.34)
    cloud = simulate(truth, pattern=pattern, seed=6).cloud
    surface = cloud.attributes["truth"] < 200
    return cloud.points[surface], cloud.attributes["sensor"][surface], cloud.attributes["truth"][surface]


def test_auto_partition_of_a_sparse_survey_of_the_open_cad_stern(sparse_cad_survey):
    """The sweeps lie farther apart than the working voxels, so the flat bottom's
    sweeps are sampled as separate lines. Before, it came out as a "rudder" of
    7,602 hull points and twelve hull "parts", and the propeller and rudder as
    "part 1" and "part 2"; now exactly hull, propeller and rudder."""
    points, sensor, t = sparse_cad_survey
    labels, names = P.auto_partition(points, sensor)
    assert names == {P.HULL: "hull", P.PROPELLER: "propeller", P.RUDDER: "rudder"}
    assert (labels[t == 0] == P.HULL).mean() > 0.99
    assert (labels[t == 2] == P.PROPELLER).mean() > 0.9
    assert (labels[t == 3] == P.RUDDER).mean() > 0.9


def test_auto_partition_does_not_depend_on_the_axes_or_the_unit(sparse_cad_survey):
    """The same survey with ship length along x (the CAD convention), and tilted 20
    degrees about x in millimetres: the same parts. (On a grid, connectivity depended
    on where the grid fell: turned x forward, the skeg joined the propeller through
    the boss. Tilted, the box along the axes was larger, so thin_m was; one stray
    point 14 cm from the hub joined the rudder to the propeller, which then went to the
    hull as a fin; and a blade's tip, seen from one side, was a piece of hull.)"""
    points, sensor, t = sparse_cad_survey
    x_forward = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    for transform in (lambda v: v @ x_forward.T, lambda v: 1000.0 * v @ tilt.T):  # measured 0.94 / 0.94 / 0.95
        labels, names = P.auto_partition(transform(points), transform(sensor))
        assert names == {P.HULL: "hull", P.PROPELLER: "propeller", P.RUDDER: "rudder"}
        assert (labels[t == 0] == P.HULL).mean() > 0.99
        assert (labels[t == 2] == P.PROPELLER).mean() > 0.9
        assert (labels[t == 3] == P.RUDDER).mean() > 0.9


def test_auto_partition_of_the_open_cad_stern_at_the_default_density(cad_stern):
    """The CLI's default survey (frames 8.6 cm apart) of the open CAD stern, cleaned
    by the truth labels, with no navigation drift (what `clean`'s alignment aims
    at). The propeller's hub ends 11 cm from the rudder's leading edge, under the
    link distance (15 cm): half the rudder fused with the propeller and the other
    half, cut off by a gap between sweeps, joined it, so the rudder was labelled
    propeller (bench_fidelity: hull and propeller only). Linked at twice the
    measured node spacing the rudder's bands come apart from the propeller and are
    taken out as one plate; the rudder, touching a hub node at mid-height, is not a
    fin (a fin is held at both ends of its length). Measured: hull 100 %, propeller
    84 % (its top blade, seen from one side only under the counter, is hull),
    rudder 92 %; before: hull and propeller only, the rudder in the propeller."""
    from hullplanner_app.core.survey.simulator import NoiseModel, simulate

    truth, pattern = cad_stern
    still = replace(NoiseModel(), nav_drift_m_per_sqrt_m=0.0, nav_heading_drift_deg_per_sqrt_m=0.0)
    cloud = simulate(truth, pattern=pattern, noise=still, seed=6).cloud
    surface = cloud.attributes["truth"] < 200
    t = cloud.attributes["truth"][surface]
    labels, names = P.auto_partition(cloud.points[surface], cloud.attributes["sensor"][surface])
    assert names == {P.HULL: "hull", P.PROPELLER: "propeller", P.RUDDER: "rudder"}
    assert (labels[t == 0] == P.HULL).mean() > 0.99
    assert (labels[t == 2] == P.PROPELLER).mean() > 0.75
    assert (labels[t == 3] == P.RUDDER).mean() > 0.85
