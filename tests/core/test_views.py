"""The sonar view model: range window, heading sector, pitch sweep, incidence and occlusion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.planning.views import SonarViewModel, Viewpoint, visibility_matrix, visible_faces
from tests.core.planning_fixtures import plate

FORWARD = math.pi / 2  # heading along +y


def test_plate_in_front_is_seen_and_behind_is_not():
    mesh = plate((0, 2.5, -3))  # 1 m square, 2.5 m ahead along +y
    assert len(visible_faces(Viewpoint(0, 0, -3, FORWARD), mesh)) == mesh.n_triangles
    assert len(visible_faces(Viewpoint(0, 0, -3, -FORWARD), mesh)) == 0


def test_a_nearer_plate_occludes_the_one_behind_it():
    far = plate((0, 3.0, -3), half_m=0.5)
    near = plate((0, 1.8, -3), half_m=0.2, n=2)  # hides the middle of the far plate only
    mesh = TriangleMesh.concatenate([far, near])
    seen = visible_faces(Viewpoint(0, 0, -3, FORWARD), mesh)
    far_seen = seen[seen < far.n_triangles]
    assert set(range(far.n_triangles, mesh.n_triangles)) <= set(seen)  # the near plate is seen whole
    assert 0 < len(far_seen) < far.n_triangles  # the far one only around the occluder
    centroids = far.vertices[far.faces].mean(axis=1)
    hidden = np.setdiff1d(np.arange(far.n_triangles), far_seen)
    # what is hidden lies behind the occluder, as seen from the station
    shadow = np.abs(centroids[hidden][:, [0, 2]] - [0, -3]).max(axis=1) <= 0.2 * 3.0 / 1.8 + 0.15
    assert shadow.all()
    # without the occluder the whole far plate is seen
    assert len(visible_faces(Viewpoint(0, 0, -3, FORWARD), far)) == far.n_triangles


@pytest.mark.parametrize("distance_m, expected", [(0.6, 0), (2.5, 1), (3.9, 1), (4.6, 0)])
def test_range_window(distance_m, expected):
    mesh = plate((0, distance_m, -3), half_m=0.05, n=1)
    seen = visible_faces(Viewpoint(0, 0, -3, FORWARD), mesh)
    assert (len(seen) == mesh.n_triangles) == bool(expected)


def test_range_window_is_a_parameter():
    mesh = plate((0, 5.5, -3), half_m=0.05, n=1)
    view = Viewpoint(0, 0, -3, FORWARD)
    assert len(visible_faces(view, mesh)) == 0
    assert len(visible_faces(view, mesh, SonarViewModel(min_range_m=2, max_range_m=6))) == mesh.n_triangles


def test_heading_sector_is_thirty_degrees_wide():
    view = Viewpoint(0, 0, -3, FORWARD)
    for angle_deg, seen in [(0, True), (12, True), (18, False), (90, False)]:
        a = math.radians(angle_deg)
        mesh = plate((3 * math.sin(a), 3 * math.cos(a), -3), half_m=0.02, n=1)
        assert (len(visible_faces(view, mesh)) == 2) == seen, angle_deg


def test_pitch_sweep_reaches_straight_down_and_up_at_any_heading():
    def triangle(z):  # one horizontal triangle centred exactly on the vertical through the station
        corners = np.array([[0.1, 0, 0], [-0.05, 0.0866, 0], [-0.05, -0.0866, 0]]) + [0, 0, z]
        return TriangleMesh(corners, np.array([[0, 1, 2]]))

    below, above = triangle(-6.0), triangle(-1.0)  # 3 m under the station, 2 m over it
    for heading in np.linspace(-math.pi, math.pi, 7):
        assert len(visible_faces(Viewpoint(0, 0, -3, heading), below)) == 1
        assert len(visible_faces(Viewpoint(0, 0, -3, heading), above)) == 1
    # lower in front of the vehicle but beside the fan: not seen, however steep
    beside = plate((1.0, 0.5, -6), normal_axis=2, half_m=0.02, n=1)
    assert len(visible_faces(Viewpoint(0, 0, -3, FORWARD), beside)) == 0
    # a 90-degree sweep (+-45) no longer reaches straight down
    model = SonarViewModel(pitch_sweep_rad=math.radians(90))
    assert len(visible_faces(Viewpoint(0, 0, -3, FORWARD), below, model)) == 0


def test_maximum_incidence_angle():
    mesh = plate((0, 2.5, -3), half_m=0.05, n=1)
    tilt = math.radians(70)  # rotate the plate about z so the ray meets it 70 degrees from its normal
    c = np.array([0, 2.5, -3])
    rot = np.array([[math.cos(tilt), -math.sin(tilt), 0], [math.sin(tilt), math.cos(tilt), 0], [0, 0, 1]])
    tilted = TriangleMesh((mesh.vertices - c) @ rot.T + c, mesh.faces)
    view = Viewpoint(0, 0, -3, FORWARD)
    assert len(visible_faces(view, tilted)) == 2
    assert len(visible_faces(view, tilted, SonarViewModel(max_incidence_rad=math.radians(60)))) == 0
    assert len(visible_faces(view, tilted, SonarViewModel(max_incidence_rad=math.radians(75)))) == 2


def test_batched_matrix_matches_single_views():
    mesh = TriangleMesh.concatenate([plate((0, 2.5, -3)), plate((2.5, 0, -3), normal_axis=0)])
    views = [Viewpoint(0, 0, -3, FORWARD), Viewpoint(0, 0, -3, 0.0), Viewpoint(0, 0, -3, math.pi)]
    matrix = visibility_matrix(views, mesh)
    assert matrix.shape == (3, mesh.n_triangles)
    for i, v in enumerate(views):
        np.testing.assert_array_equal(matrix[i].indices, visible_faces(v, mesh))
    assert matrix[0].nnz == 32 and matrix[1].nnz == 32 and matrix[2].nnz == 0


def test_bad_views_and_models_are_input_errors():
    mesh = plate((0, 2.5, -3))
    with pytest.raises(InputError, match="x, y, z, heading"):
        visibility_matrix(np.zeros((2, 3)), mesh)
    with pytest.raises(InputError, match="range window"):
        SonarViewModel(min_range_m=4, max_range_m=1)
