"""Meshing (method.md section 2): sub-sampling, normals, duplication, Poisson per
component, the closed final mesh, and the quality figures."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.mesh_quality import distance_to, mesh_quality, mesh_topology, sample_surface
from hullplanner_app.core.meshing.meshing import (Cancelled, ComponentSettings, MeshSettings, duplicate_far_side,
                                          estimate_normals, even_subsample, mesh_component, merge_and_close,
                                          poisson, reconstruct, signed_volume)

FAST = MeshSettings(default=ComponentSettings(subsample=0.5, depth=7), per_component={}, final_depth=8,
                    final_cell_m=None)


def _sphere_points(n, radius=0.5, centre=(0.0, 0.0, 0.0), noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = np.asarray(centre) + radius * d + rng.normal(0, noise, (n, 3)) if noise else np.asarray(centre) + radius * d
    return p, np.asarray(centre) + 2.5 * radius * d  # points, sensor positions outside


def _box_points(n, lo, hi, skip_top=True, noise=0.0, seed=1):
    """Points on the faces of an axis-aligned box (not its top face), and sensors
    1 m out along each face's normal."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    rng = np.random.default_rng(seed)
    faces = [(a, s) for a in range(3) for s in (0, 1) if not (skip_top and a == 2 and s == 1)]
    size = hi - lo
    area = np.array([np.prod(np.delete(size, a)) for a, _ in faces])
    which = rng.choice(len(faces), n, p=area / area.sum())
    p = lo + rng.random((n, 3)) * size
    nrm = np.zeros((n, 3))
    for k, (a, s) in enumerate(faces):
        m = which == k
        p[m, a] = hi[a] if s else lo[a]
        nrm[m, a] = 1.0 if s else -1.0
    p += rng.normal(0, noise, p.shape) if noise else 0
    return p, p + nrm


@pytest.fixture(scope="module")
def ball_and_fin():
    """A ball (component 0) with a thin fin (component 1, 4 cm thick) under it."""
    ball, ball_s = _sphere_points(24000, noise=0.002)
    fin, fin_s = _box_points(8000, (-0.2, -0.02, -0.85), (0.2, 0.02, -0.42), noise=0.002)
    points = np.vstack([ball, fin])
    sensor = np.vstack([ball_s, fin_s])
    labels = np.r_[np.zeros(len(ball), int), np.ones(len(fin), int)]
    progress = []
    final, parts = reconstruct(points, sensor, labels, {0: "ball", 1: "fin"}, FAST,
                               progress=lambda f, m: progress.append((f, m)))
    return points, sensor, labels, final, parts, progress


# ---------------------------------------------------------------- sub-sampling


def test_even_subsample_honours_the_fraction_and_is_even():
    rng = np.random.default_rng(3)
    # uneven density: a dense patch on a sparse plane, as near a sonar's track
    sparse = np.column_stack([rng.random((20000, 2)) * 4, np.zeros(20000)])
    dense = np.column_stack([1 + rng.random((30000, 2)) * 0.8, np.zeros(30000)])
    points = np.vstack([sparse, dense])
    for fraction in (0.05, 0.1, 0.3):
        idx = even_subsample(points, fraction, seed=0)
        assert abs(len(idx) - fraction * len(points)) <= 0.03 * fraction * len(points)
        assert len(np.unique(idx)) == len(idx) and np.all(np.diff(idx) > 0)
    idx = even_subsample(points, 0.1)
    rand = rng.choice(len(points), len(idx), replace=False)

    def spread(sel):
        d, _ = cKDTree(points[sel]).query(points[sel], k=2)
        return np.std(d[:, 1]) / np.mean(d[:, 1])

    assert spread(idx) < 0.6 * spread(rand)
    # everything kept at fraction 1, and indices let attributes follow
    assert len(even_subsample(points, 1.0)) == len(points)
    with pytest.raises(InputError):
        even_subsample(points, 0.0)


def test_even_subsample_means_average_the_range_noise():
    """The voxel means mesh_component uses lie closer to the surface than the kept
    points themselves: the average of about ten noisy echoes each."""
    rng = np.random.default_rng(5)
    points = np.column_stack([rng.random((40000, 2)) * 4, rng.normal(0, 0.02, 40000)])
    idx, means = even_subsample(points, 0.1, seed=0, return_means=True)
    np.testing.assert_array_equal(idx, even_subsample(points, 0.1, seed=0))
    assert means.shape == (len(idx), 3)
    assert np.abs(means[:, 2]).mean() < 0.7 * np.abs(points[idx, 2]).mean()  # measured 0.57 (cubic voxels slice the noise)
    # each mean is that of the points in the kept point's neighbourhood, not of far ones
    assert np.linalg.norm(means[:, :2] - points[idx, :2], axis=1).max() < 0.2
    small_idx, small_means = even_subsample(points[:5], 1.0, return_means=True)
    np.testing.assert_array_equal(small_means, points[:5])


# ---------------------------------------------------------------- normals


def test_normals_face_the_sensor():
    p, sensor = _sphere_points(3000, noise=0.001)
    n = estimate_normals(p, sensor, 24)
    assert np.all(np.einsum("ij,ij->i", n, sensor - p) > 0)
    radial = p / np.linalg.norm(p, axis=1, keepdims=True)
    assert np.mean(np.einsum("ij,ij->i", n, radial)) > 0.98
    # a sensor inside (looking out from the middle) flips them all
    n_in = estimate_normals(p, np.zeros_like(p), 24)
    assert np.all(np.einsum("ij,ij->i", n_in, radial) < 0)


# ---------------------------------------------------------------- duplication


def test_duplicating_the_far_side_closes_a_one_sided_plate():
    rng = np.random.default_rng(4)
    n = 6000
    p = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.25, 0.25, n), rng.normal(0, 0.001, n)])
    sensor = p + np.array([0.0, 0.0, 1.0])
    one_side = mesh_component(p, sensor, ComponentSettings(subsample=1.0, depth=8), "plate")
    closed = mesh_component(p, sensor, ComponentSettings(subsample=1.0, depth=8, duplicate_far_side=True), "plate")
    t_open = mesh_topology(one_side.vertices, one_side.faces, self_intersection=False)
    t_closed = mesh_topology(closed.vertices, closed.faces, self_intersection=False)
    assert t_open["boundary_edges"] > 0  # an open sheet (or blob) without duplication
    assert t_closed["closed"] and t_closed["pieces"] == 1
    area = closed.face_areas().sum()
    assert 0.9 * 2 * 0.5 < area < 1.25 * 2 * 0.5
    plate = TriangleMesh(np.array([[-0.5, -0.25, 0], [0.5, -0.25, 0], [0.5, 0.25, 0], [-0.5, 0.25, 0]]),
                         np.array([[0, 1, 2], [0, 2, 3]]))
    assert np.quantile(distance_to(plate, closed.vertices), 0.99) < 0.03
    assert signed_volume(closed) > 0
    q, nq = duplicate_far_side(p[:3], np.tile([0, 0, 1.0], (3, 1)), 0.02)
    np.testing.assert_allclose(q[3:], p[:3] - [0, 0, 0.02])
    np.testing.assert_allclose(nq[3:], np.tile([0, 0, -1.0], (3, 1)))


# ---------------------------------------------------------------- refusals and cancel


def test_too_few_points_is_refused():
    p, s = _sphere_points(500)
    labels = np.r_[np.zeros(488, int), np.ones(12, int)]
    need = max(FAST.min_points, FAST.points_needed("x"))  # what the sub-sampling leaves must still mesh
    assert need > 12
    with pytest.raises(InputError, match=rf"(?i)component 'x' has only 12 points; at least {need} are needed to mesh it"):
        reconstruct(p, s, labels, {0: "ball", 1: "x"}, FAST)
    with pytest.raises(InputError, match="produced no surface"):
        poisson(np.zeros((2, 3)), np.zeros((2, 3)), 6, 0.0, "x")


def test_cancel_raises_cancelled():
    p, s = _sphere_points(2000)
    labels = np.zeros(len(p), int)
    with pytest.raises(Cancelled):
        reconstruct(p, s, labels, {0: "ball"}, FAST, cancel=lambda: True)
    calls = []

    def later():  # cancel after the component, during the merge
        calls.append(1)
        return len(calls) > 2

    with pytest.raises(Cancelled):
        reconstruct(p, s, labels, {0: "ball"}, FAST, cancel=later)


def test_label_minus_one_is_ignored_and_settings_round_trip():
    settings = MeshSettings(per_component={"rudder": ComponentSettings(duplicate_far_side=True, offset_m=0.03)},
                            subdivide_edge_m=0.05)
    again = MeshSettings.from_dict(settings.to_dict())
    assert again == settings and again.settings_for("rudder").offset_m == 0.03
    assert again.settings_for("hull") == again.default
    with pytest.raises(InputError):
        ComponentSettings.from_dict({"depht": 9})
    with pytest.raises(InputError):
        ComponentSettings(subsample=1.5)
    pickle.dumps((reconstruct, merge_and_close, settings, Cancelled))  # a spawn worker can run them


# ---------------------------------------------------------------- the final mesh


def test_final_mesh_is_one_closed_outward_manifold_piece(ball_and_fin):
    points, sensor, labels, final, parts, progress = ball_and_fin
    topo = mesh_topology(final.vertices, final.faces)
    assert topo["watertight"] and topo["pieces"] == 1 and topo["self_intersections"] == 0
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(final.vertices),
                                  o3d.utility.Vector3iVector(final.faces.astype(np.int32)))
    assert m.is_edge_manifold(allow_boundary_edges=False) and m.is_vertex_manifold()
    if final.n_triangles < 60000:  # open3d's own test is quadratic
        assert m.is_watertight()
    assert signed_volume(final) > 0
    # normals at the measured points face their sensors
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(final.vertices.astype(np.float32)),
                        o3d.core.Tensor(final.faces.astype(np.uint32)))
    ans = scene.compute_closest_points(o3d.core.Tensor(points.astype(np.float32)))
    fn = final.face_normals()[ans["primitive_ids"].numpy()]
    assert np.mean(np.einsum("ij,ij->i", fn, sensor - points) > 0) > 0.97
    # the thin fin survived, close to its data
    fin = points[labels == 1]
    assert np.quantile(distance_to(final, fin), 0.95) < 0.01
    assert set(parts) == {"ball", "fin"}
    assert [f for f, _ in progress] == sorted(f for f, _ in progress) and progress[-1][0] == 1.0


def test_vertex_component_labels_are_transferred(ball_and_fin):
    points, sensor, labels, final, parts, _ = ball_and_fin
    comp = final.vertex_attributes["component"]
    assert comp.dtype == np.int16 and len(comp) == len(final.vertices)
    assert final.component_names == {0: "ball", 1: "fin"}
    on_fin = (np.abs(final.vertices[:, 1]) < 0.05) & (final.vertices[:, 2] < -0.55)
    on_ball = final.vertices[:, 2] > 0
    assert np.mean(comp[on_fin] == 1) > 0.99 and np.mean(comp[on_ball] == 0) > 0.99


def test_subdivision_reaches_the_target_edge():
    p, s = _sphere_points(6000)
    labels = np.zeros(len(p), int)
    coarse = replace(FAST, final_depth=6)
    plain, _ = reconstruct(p, s, labels, {0: "ball"}, coarse)
    fine, _ = reconstruct(p, s, labels, {0: "ball"}, replace(coarse, subdivide_edge_m=0.01))

    def mean_edge(m):
        v = m.vertices[m.faces]
        return np.linalg.norm(v[:, [1, 2, 0]] - v, axis=2).mean()

    assert mean_edge(plain) > 0.01 >= mean_edge(fine)
    assert mesh_topology(fine.vertices, fine.faces, self_intersection=False)["watertight"]


# ---------------------------------------------------------------- quality figures


def _ball_truth(radius=1.0):
    m = o3d.geometry.TriangleMesh.create_sphere(radius, resolution=60)
    mesh = TriangleMesh(np.asarray(m.vertices), np.asarray(m.triangles))
    mesh.face_attributes["component"] = np.zeros(mesh.n_triangles, np.int32)
    mesh.component_names = {0: "ball"}
    return mesh


def test_quality_of_a_known_case():
    truth = _ball_truth()
    measured, _ = sample_surface(truth, 20000, seed=3)
    q = mesh_quality(truth, truth, measured)
    assert q["watertight"] and q["manifold"] and q["pieces"] == 1
    assert q["mean_error_m"] < 1e-3 and q["p95_error_m"] < 2e-3
    assert q["recovered_fraction"]["overall"] > 0.999 and q["recovered_fraction"]["ball"] > 0.999
    assert q["unscored_area_m2"] < 0.01
    assert abs(q["area_m2"] - 4 * np.pi) < 0.05
    # the surface 5 cm out along its normals
    grown = TriangleMesh(truth.vertices * 1.05, truth.faces)
    q5 = mesh_quality(grown, truth, measured)
    assert abs(q5["mean_error_m"] - 0.05) < 0.003
    assert q5["recovered_fraction"]["overall"] > 0.999
    q15 = mesh_quality(TriangleMesh(truth.vertices * 1.15, truth.faces), truth, measured)
    assert q15["recovered_fraction"]["overall"] < 0.01
    # only the upper half surveyed: the lower half of the truth is not scored
    upper = measured[measured[:, 2] > 0]
    half = mesh_quality(grown, truth, upper)
    band = 2 * np.pi * 0.10  # seen: within 10 cm of a measured point, so a band below the equator too
    assert abs(half["seen_area_m2"]["overall"] - (2 * np.pi + band)) < 0.2
    assert half["unscored_area_m2"] > 2.0


def test_a_surface_buried_in_another_part_is_not_scored_as_seen():
    """A shaft's boss sunk into the skeg, blade roots in the hub: surface inside another
    part lies near measured points, but no sonar saw it. With the sonar positions the
    quality counts only what was in sight (issue 14: the CAD stern's shaft was 92 %
    recovered because half its truth is buried in the hull)."""
    outer = _ball_truth()
    inner = _ball_truth(0.92)  # 8 cm inside: within the 10 cm "seen" radius of the outer points
    inner.face_attributes["component"][:] = 1
    truth = TriangleMesh.concatenate([outer, inner])
    truth.component_names = {0: "ball", 1: "buried"}
    measured, _ = sample_surface(outer, 8000, seed=3)
    sensor = 2.0 * measured  # 1 m out along the normal
    near = mesh_quality(outer, truth, measured, samples_per_m2=1000, self_intersection=False)
    sight = mesh_quality(outer, truth, measured, samples_per_m2=1000, self_intersection=False, measured_sensor=sensor)
    assert near["seen_area_m2"]["buried"] > 9.0 and near["truth_to_mesh_mean_m"] > 0.03
    assert sight["seen_area_m2"]["buried"] == 0 and sight["recovered_fraction"]["buried"] is None
    assert abs(sight["seen_area_m2"]["ball"] - 4 * np.pi) < 0.05 and sight["truth_to_mesh_mean_m"] < 1e-3


# A simulated Nantucket survey, meshed as a user meshes it (`clean`, then `mesh --components truth
# --ground-truth`), closed with its thin parts recovered and simplified to its budget:
# tests/core/test_cli.py::test_mesh_truth_components_against_ground_truth (one CLI run for the checks
# this file's own run of that survey made).


def test_simplify_keeps_a_closed_mesh_closed_or_leaves_it():
    from hullplanner_app.core.meshing.meshing import simplify_closed

    fine = _ball_truth()
    simple = simplify_closed(fine, 2000)
    assert 1800 <= simple.n_triangles <= 2000 < fine.n_triangles
    topo = mesh_topology(simple.vertices, simple.faces)
    assert topo["watertight"] and topo["pieces"] == 1 and signed_volume(simple) > 0
    assert np.abs(np.linalg.norm(simple.vertices, axis=1) - 1.0).max() < 0.02
    assert simplify_closed(fine, 10 * fine.n_triangles) is fine


def test_unnamed_automatic_parts_take_a_part_entry_when_one_is_given():
    settings = MeshSettings()
    assert settings.settings_for("part 3") == settings.default  # none by default
    assert settings.settings_for("propeller").subsample == 1.0
    thin = ComponentSettings(subsample=1.0, depth=8)
    given = MeshSettings.from_dict({**settings.to_dict(), "per_component": {"part": thin.to_dict()}})
    assert given.settings_for("part 12") == thin and given.settings_for("keel") == given.default
    assert given.settings_for("part") == thin and given.settings_for("parts 3") == given.default
