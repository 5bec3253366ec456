"""The redundant roadmap: feasibility of its views, redundancy, unseeable faces, seeds."""

from __future__ import annotations

import numpy as np
import pytest

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.mesh_quality import distance_to, to_open3d
from hullplanner_app.core.planning.roadmap import Roadmap, RoadmapSettings, build_roadmap
from hullplanner_app.core.survey.stern import build_stern
from hullplanner_app.core.planning.views import visibility_matrix
from tests.core.planning_fixtures import box, from_open3d, plate, sphere


@pytest.fixture(scope="module")
def small_stern() -> TriangleMesh:
    """The Nantucket stern decimated to 6,000 triangles."""
    return from_open3d(to_open3d(build_stern("nantucket")).simplify_quadric_decimation(6000))


def _check_feasible(roadmap: Roadmap, mesh: TriangleMesh, settings: RoadmapSettings):
    views = roadmap.views
    assert len(views) > 0
    assert (distance_to(mesh, views[:, :3]) >= settings.clearance_m - 1e-4).all()
    if settings.water_surface_z_m is not None:
        assert (views[:, 2] <= settings.water_surface_z_m - settings.surface_margin_m + 1e-9).all()
    lo, hi = mesh.bounds()
    assert (views[:, :3] >= lo - 4.0 - 1e-9).all() and (views[:, :3] <= hi + 4.0 + 1e-9).all()


def test_roadmap_sees_every_face_of_a_sphere_r_times():
    mesh = sphere(1.0, (0, 0, -5), 10)
    settings = RoadmapSettings(redundancy=4, seed=3)
    roadmap = build_roadmap(mesh, settings=settings)
    assert roadmap.counts.min() >= 4
    assert roadmap.unseeable_report()["faces"] == 0
    _check_feasible(roadmap, mesh, settings)
    # the stored matrix is what the view model says these views see
    np.testing.assert_array_equal(roadmap.seen.toarray(), visibility_matrix(roadmap.views, mesh).toarray())


def test_same_seed_same_roadmap_other_seed_other_views():
    mesh = sphere(1.0, (0, 0, -5), 8)
    a = build_roadmap(mesh, settings=RoadmapSettings(seed=7))
    b = build_roadmap(mesh, settings=RoadmapSettings(seed=7))
    c = build_roadmap(mesh, settings=RoadmapSettings(seed=8))
    np.testing.assert_array_equal(a.views, b.views)
    assert a.views.shape != c.views.shape or not np.allclose(a.views, c.views)


def test_faces_inside_a_closed_box_are_reported_not_raised():
    outer = box(3.0, (0, 0, -6))
    inner = box(0.5, (0, 0, -6))
    mesh = TriangleMesh.concatenate([outer, inner])
    roadmap = build_roadmap(mesh, settings=RoadmapSettings(redundancy=2, seed=1))
    report = roadmap.unseeable_report()
    inside = np.arange(outer.n_triangles, mesh.n_triangles)
    np.testing.assert_array_equal(roadmap.unseeable, inside)
    assert report["faces"] == 12
    assert report["area_m2"] == pytest.approx(6 * 0.25, rel=1e-6)
    np.testing.assert_allclose(report["bbox_min_m"], [-0.25 + 0.0, -0.25, -6.25], atol=0.2)
    assert (roadmap.counts[: outer.n_triangles] >= 2).all()
    # no station inside the outer box
    assert (np.abs(roadmap.views[:, :3] - [0, 0, -6]).max(axis=1) > 1.5).all()


def test_stern_roadmap_reaches_redundancy_below_the_waterline(small_stern):
    settings = RoadmapSettings(redundancy=3, seed=2)
    roadmap = build_roadmap(small_stern, settings=settings)
    _check_feasible(roadmap, small_stern, settings)
    seeable = roadmap.counts > 0
    areas = small_stern.face_areas()
    # everything some view sees is seen r times (nearly all of it)
    assert areas[roadmap.counts >= 3].sum() >= 0.99 * areas[seeable].sum()
    # what no view sees is the deck at the waterline or inside the hull, not the wetted surface
    centroids = small_stern.vertices[small_stern.faces].mean(axis=1)
    unseen = roadmap.unseeable
    deck = centroids[unseen, 2] > -0.05
    wetted = (centroids[:, 2] < -0.6)
    assert areas[unseen[~deck]].sum() < 0.05 * areas[wetted].sum()
    assert roadmap.unseeable_report()["area_m2"] > 0  # the deck is reported


def test_an_open_plate_is_seen_from_both_sides():
    mesh = plate((0, 0, -5), normal_axis=1, half_m=1.0, n=6)
    roadmap = build_roadmap(mesh, settings=RoadmapSettings(redundancy=3, seed=4))
    assert roadmap.counts.min() >= 3
    assert (roadmap.views[:, 1] > 0).any() and (roadmap.views[:, 1] < 0).any()


def test_seafloor_and_surface_bound_the_stations():
    mesh = sphere(1.0, (0, 0, -4), 8)
    settings = RoadmapSettings(seafloor_z_m=-7.0, seed=5)
    roadmap = build_roadmap(mesh, settings=settings)
    assert (roadmap.views[:, 2] >= -6.5 - 1e-9).all() and (roadmap.views[:, 2] <= -0.5 + 1e-9).all()
    assert roadmap.counts.min() >= settings.redundancy


def test_millimetre_mesh_scaled_to_metres():
    mm = sphere(600.0, (0, 0, -4000), 8)  # a 1.2 m ball modelled in millimetres
    metres = TriangleMesh(mm.vertices / 1000.0, mm.faces)
    roadmap = build_roadmap(metres, settings=RoadmapSettings(seed=6, clearance_m=0.5))
    assert roadmap.counts.min() >= 3




def test_bad_settings_are_input_errors():
    with pytest.raises(InputError, match="redundancy"):
        RoadmapSettings(redundancy=0)
    with pytest.raises(InputError, match="clearance"):
        RoadmapSettings(clearance_m=-1)
