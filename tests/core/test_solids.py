"""Open models: the holes of a hull without a deck or with a forward cut are
capped, so nothing inside it counts as free space (core/planning/solids.py)."""

from __future__ import annotations

import numpy as np
import pytest

from hullplanner_app.core.planning.paths import ClearanceChecker
from hullplanner_app.core.planning.solids import Solids, boundary_edges
from tests.core.planning_fixtures import open_stern, plate


@pytest.fixture(scope="module")
def sterns():
    return open_stern()


def test_the_open_stern_is_open(sterns):
    opened, closed = sterns
    assert len(boundary_edges(opened.faces, len(opened.vertices))) > 50
    assert len(boundary_edges(closed.faces, len(closed.vertices))) == 0


@pytest.mark.parametrize("lift_m", [0.0, 1.5, -0.7])  # deck cut at, above or below the water surface
def test_inside_an_open_hull_is_inside(sterns, lift_m):
    """Random points in the stern's box: the open model's inside test agrees with
    the closed model's (every point inside the closed hull is inside the open one),
    wherever the model was cut."""
    from hullplanner_app.core.base.geometry import TriangleMesh

    opened, closed = sterns
    up = np.array([0.0, 0.0, lift_m])
    opened, closed = (TriangleMesh(m.vertices + up, m.faces) for m in (opened, closed))
    rng = np.random.default_rng(0)
    lo, hi = closed.bounds()
    points = rng.uniform(lo, hi - [0, 0, 0.05], size=(3000, 3))
    truth = Solids(closed.vertices, closed.faces).inside(points)
    solids = Solids(opened.vertices, opened.faces)
    assert solids.info["mirrored"] == 1 and solids.info["capped"] >= 1
    found = solids.inside(points)
    assert truth.sum() > 500
    assert np.mean(found == truth) > 0.99
    assert not (truth & ~found).any()  # no point inside the hull is called free


def test_a_ray_test_alone_would_let_stations_in(sterns):
    """Why the caps: without them, points inside the open hull are far from the
    mesh and reachable through the missing deck (the old test found nothing inside)."""
    opened, closed = sterns
    inside_point = np.array([[0.0, 4.5, -1.5]])
    assert Solids(closed.vertices, closed.faces).inside(inside_point)[0]
    checker = ClearanceChecker(opened, 1.0, surface_z_m=0.5)  # the model cut below the surface, as from CAD
    assert not checker.points_free(inside_point)[0]
    assert checker.why_not_free(inside_point[0]) == "is inside the mesh (inside the hull)"
    # the forward opening is capped: nothing gets in ahead of the cut either
    assert checker.distance([[0.0, 7.4, -1.5]])[0] < 0.6


def test_a_plate_stays_a_sheet():
    solids = Solids(*(lambda m: (m.vertices, m.faces))(plate((0, 0, -3))))
    assert solids.info["sheets"] == 1 and solids.n_cap_faces == 0
    assert not solids.inside([[0.0, 0.01, -3.0]]).any()


def test_a_forward_cut_alone_is_capped_in_its_plane(sterns):
    from hullplanner_app.core.base.geometry import TriangleMesh
    from hullplanner_app.core.survey.stern import PRESETS

    _, closed = sterns
    tri = closed.vertices[closed.faces]
    forward = np.all(np.abs(tri[:, :, 1] - PRESETS["nantucket"].length) < 1e-9, axis=1)
    cut = TriangleMesh(closed.vertices, closed.faces[~forward])
    solids = Solids(cut.vertices, cut.faces)
    assert solids.info["holes"] == 1
    rng = np.random.default_rng(1)
    lo, hi = closed.bounds()
    points = rng.uniform(lo, hi, size=(2000, 3))
    assert np.mean(solids.inside(points) == Solids(closed.vertices, closed.faces).inside(points)) > 0.99


def test_a_model_in_many_pieces_some_open():
    """200 separate boxes (a model exported part by part), every fifth with a face
    missing: each is solid, and they share a handful of scenes, not 200."""
    from hullplanner_app.core.base.geometry import TriangleMesh
    from tests.core.planning_fixtures import box

    parts, centres = [], []
    for k in range(200):
        centre = np.array([2.0 * (k % 10), 2.0 * (k // 10 % 10), -3.0 - 2.0 * (k // 100)])
        b = box(1.0, centre)
        if k % 5 == 0:
            b = TriangleMesh(b.vertices, b.faces[2:])  # one side open
        parts.append(b)
        centres.append(centre)
    mesh = TriangleMesh.concatenate(parts)
    solids = Solids(mesh.vertices, mesh.faces)
    assert solids.info["pieces"] == 200 and solids.info["capped"] == 40 and len(solids._scenes) <= 2
    centres = np.array(centres)
    assert solids.inside(centres).all()
    assert not solids.inside(centres + [1.0, 1.0, 0.0]).any()  # between the boxes
