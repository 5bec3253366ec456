"""The survey simulator: scales, reproducibility, truth labels, and its files."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest

from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, NoiseModel, SurveyPattern, mesh_components, simulate
from hullplanner_app.core.survey.stern import COMPONENT_NAMES, PRESETS, build_stern
from hullplanner_app.core.survey.survey import NOISE_NAMES, SECOND_RETURN, SPECKLE, Survey


def _distance_to(mesh: TriangleMesh, points: np.ndarray) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


@pytest.mark.parametrize("preset, extent", [("nantucket", (6.3, 6.9, 4.4)), ("curtiss", (7.9, 15.3, 8.7))])
def test_presets_match_published_bounding_boxes(preset, extent):
    mesh = build_stern(preset)
    lo, hi = mesh.bounds()
    np.testing.assert_allclose(hi - lo, extent, atol=0.01)
    assert set(np.unique(mesh.face_attributes["component"])) == set(COMPONENT_NAMES)


def test_every_stern_part_is_a_closed_surface():
    mesh = build_stern("nantucket")
    for comp in COMPONENT_NAMES:
        faces = mesh.faces[mesh.face_attributes["component"] == comp]
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        forward = set(map(tuple, edges))
        # every directed edge has its reverse: closed and consistently oriented
        assert all((b, a) in forward for a, b in forward), COMPONENT_NAMES[comp]
    # outward orientation: positive enclosed volume
    tri = mesh.vertices[mesh.faces]
    assert np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() > 0


def test_propeller_blades_are_thin_and_counted():
    params = PRESETS["nantucket"].scaled(blades=5)
    mesh = build_stern(params)
    prop = mesh.faces[mesh.face_attributes["component"] == 2]
    sub = TriangleMesh(mesh.vertices, prop)
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(sub.vertices)
    rows = np.repeat(np.arange(len(prop)), 3)
    inc = sp.coo_matrix((np.ones(len(rows)), (rows, prop.ravel())), shape=(len(prop), n)).tocsr()
    pieces, piece = connected_components(inc @ inc.T, directed=False)
    assert pieces == 1 + 5  # hub and five blades
    tri = mesh.vertices[prop]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face_piece = piece  # one label per face
    thickness = []
    for k in range(pieces):
        v, a = volume[face_piece == k].sum(), area[face_piece == k].sum()
        assert v > 0
        thickness.append(2 * v / a)  # mean thickness of a thin closed shell
    # five blades a few centimetres thick on average, and the bulky hub
    assert sum(t < 0.04 for t in thickness) == 5
    assert max(thickness) > 0.1


def test_same_seed_gives_same_survey_and_other_seed_differs(small_survey):
    pattern = replace(PRESET_PATTERNS["nantucket"], frame_spacing_m=0.6)
    again = simulate(build_stern("nantucket"), pattern=pattern, seed=5)
    np.testing.assert_array_equal(again.survey.intensity, small_survey.survey.intensity)
    np.testing.assert_array_equal(again.cloud.points, small_survey.cloud.points)
    other = simulate(build_stern("nantucket"), pattern=pattern, seed=6)
    assert not np.array_equal(other.survey.intensity, small_survey.survey.intensity)


def test_survey_figures_and_noise_fraction(small_survey):
    fig = small_survey.figures
    assert fig["bbox_m"] == [6.3, 6.9, 4.4]
    assert fig["frames"] == small_survey.survey.n_frames > 100
    assert 0.05 < fig["noise_fraction"] < 0.5
    assert all(fig["noise_points"][name.split(":")[1]] > 0 for name in NOISE_NAMES.values())
    assert all(fig["points_per_component"][name] > 0 for name in COMPONENT_NAMES.values())


def test_noise_is_off_the_surface_and_surface_points_are_on_it(small_survey):
    cloud, truth = small_survey.cloud, small_survey.ground_truth
    labels = cloud.attributes["truth"]
    d = _distance_to(truth, cloud.points)
    surface = labels < SPECKLE
    # surface echoes: range noise, bin size and navigation drift of a few centimetres
    assert np.median(d[surface]) < 0.06
    assert np.percentile(d[surface], 95) < 0.2
    # second returns lie beyond the surface, the other noise mostly far off it
    assert np.median(d[labels == SECOND_RETURN]) > 0.3
    noise = labels >= SPECKLE
    assert np.median(d[noise]) > 0.5
    assert np.mean(d[noise] > 0.1) > 0.8


def test_surface_points_carry_the_component_they_hit(small_survey):
    cloud, truth = small_survey.cloud, small_survey.ground_truth
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(truth.vertices.astype(np.float32)), o3d.core.Tensor(truth.faces.astype(np.uint32)))
    labels = cloud.attributes["truth"]
    pts = cloud.points[labels < SPECKLE]
    nearest = scene.compute_closest_points(o3d.core.Tensor(pts.astype(np.float32)))["primitive_ids"].numpy()
    agree = truth.face_attributes["component"][nearest] == labels[labels < SPECKLE]
    assert agree.mean() > 0.95


def test_intensity_falls_with_range_and_incidence():
    noise = replace(NoiseModel.clean(), background_mean=1e-3)
    pattern = replace(PRESET_PATTERNS["nantucket"], frame_spacing_m=0.8)
    result = simulate(build_stern("nantucket"), noise=noise, pattern=pattern, seed=1, min_intensity=20)
    cloud = result.cloud
    rng = np.linalg.norm(cloud.points - cloud.attributes["sensor"], axis=1)
    intensity = cloud.attributes["intensity"].astype(float)
    near, far = intensity[rng < 3.0].mean(), intensity[rng > 5.0].mean()
    assert near > 1.3 * far
    # without noise there are no noise labels at all
    assert np.all(cloud.attributes["truth"] < SPECKLE)


def test_points_are_the_thresholded_frames(small_survey):
    survey = small_survey.survey
    above = int((survey.intensity >= survey.meta["min_intensity"]).sum())
    assert above == len(small_survey.cloud)
    strict = survey.extract_points(120)
    assert 0 < len(strict) < len(small_survey.cloud)
    assert strict.attributes["intensity"].min() >= 120


def test_navigation_drift_moves_points_off_the_truth():
    pattern = replace(PRESET_PATTERNS["nantucket"], frame_spacing_m=0.8)
    clean = simulate(build_stern("nantucket"), noise=NoiseModel.clean(), pattern=pattern, seed=2)
    drift = simulate(build_stern("nantucket"), noise=replace(NoiseModel.clean(), nav_drift_m_per_sqrt_m=0.02),
                     pattern=pattern, seed=2)
    gap = np.abs(drift.survey.nav_pose[:, :3] - drift.survey.true_pose[:, :3]).max()
    assert np.abs(clean.survey.nav_pose - clean.survey.true_pose).max() == 0
    assert gap > 0.05
    d_clean = np.median(_distance_to(clean.ground_truth, clean.cloud.points))
    d_drift = np.median(_distance_to(drift.ground_truth, drift.cloud.points))
    assert d_drift > d_clean + 0.01


def test_any_mesh_is_surveyed_with_connected_pieces_as_components():
    box1 = o3d.geometry.TriangleMesh.create_box(2.0, 3.0, 1.5).translate((-1, 0, -3))
    box2 = o3d.geometry.TriangleMesh.create_sphere(0.5).translate((0, -1.5, -2.0))
    meshes = [TriangleMesh(np.asarray(b.vertices), np.asarray(b.triangles)) for b in (box1, box2)]
    mesh = TriangleMesh.concatenate(meshes)
    comp, names = mesh_components(mesh)
    assert len(names) == 2 and set(np.unique(comp)) == {0, 1}
    result = simulate(mesh, pattern=SurveyPattern(frame_spacing_m=0.3, closed_loop=True), seed=0)
    labels = result.cloud.attributes["truth"]
    assert (labels == 0).sum() > 100 and (labels == 1).sum() > 10
    assert result.cloud.truth_names[0] == "piece 1"


def test_survey_folder_round_trip(small_survey, small_survey_folder):
    manifest = json.loads((small_survey_folder / "survey.json").read_text())
    assert manifest["format"] == "hullplanner-survey" and manifest["frames"] == small_survey.survey.n_frames
    loaded = Survey.load(small_survey_folder)
    np.testing.assert_array_equal(loaded.intensity, small_survey.survey.intensity)
    np.testing.assert_allclose(loaded.nav_pose, small_survey.survey.nav_pose)
    assert (small_survey_folder / "cloud.ply").stat().st_size > 0
    assert (small_survey_folder / "ground_truth.ply").stat().st_size > 0
