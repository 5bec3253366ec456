"""GPIS uncertainty: the approximations against the exact GP, and what an operator sees."""

from __future__ import annotations

import numpy as np
import pytest

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.errors import Cancelled
from hullplanner_app.core.uncertainty.gpis import (GPISettings, UncertaintyModel, nearest_face_normals,
                                       predict_points, vertex_areas, vertex_normals)

TOL = 1e-9  # round-off allowance on variances of order 1e-3..1


def _wavy_sheet(n: int, seed: int, extent=(3.0, 2.0)) -> tuple[np.ndarray, np.ndarray]:
    """Points on z = 0.3 sin(2x) cos(3y) with their unit normals (a curved plate)."""
    rng = np.random.default_rng(seed)
    x = rng.random(n) * extent[0]
    y = rng.random(n) * extent[1]
    z = 0.3 * np.sin(2 * x) * np.cos(3 * y)
    grad = np.stack([-0.6 * np.cos(2 * x) * np.cos(3 * y), 0.9 * np.sin(2 * x) * np.sin(3 * y), np.ones(n)], 1)
    return np.stack([x, y, z], 1), grad / np.linalg.norm(grad, axis=1, keepdims=True)


def _grid_mesh(nx: int, ny: int, size=(3.0, 2.0)) -> TriangleMesh:
    xs, ys = np.meshgrid(np.linspace(0, size[0], nx), np.linspace(0, size[1], ny), indexing="ij")
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], 1)
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return TriangleMesh(v, faces)


@pytest.fixture(scope="module")
def sheet():
    train, tn = _wavy_sheet(2000, 1)
    query, qn = _wavy_sheet(300, 2)
    return train, tn, query, qn


def test_local_gp_never_understates_the_exact_variance(sheet):
    """The stated bound of the local approximation: var_exact <= var_local; and with
    k >= N it is the exact GP."""
    train, tn, query, qn = sheet
    s = GPISettings()
    m_exact, v_exact = predict_points(train, tn, query, qn, s, "exact")
    m_local, v_local = predict_points(train, tn, query, qn, s, "local")
    assert np.all(v_exact <= v_local + TOL)
    assert np.median(v_local - v_exact) > 1e-4  # k = 100 of 2,000 points is a real approximation
    few, fn = train[:300], tn[:300]
    m_small, v_small = predict_points(few, fn, query[:40], qn[:40], s, "exact")
    m_all, v_all = predict_points(few, fn, query[:40], qn[:40], GPISettings(k=300), "local")
    np.testing.assert_allclose(v_all, v_small, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(m_all, m_small, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("group_size", [4, 16, 64])
def test_fast_path_lies_between_exact_and_per_point_local(sheet, group_size):
    """The fast path's bound: var_exact <= var_fast <= var_local at every query."""
    train, tn, query, qn = sheet
    s = GPISettings(group_size=group_size)
    _, v_exact = predict_points(train, tn, query, qn, s, "exact")
    _, v_local = predict_points(train, tn, query, qn, s, "local")
    m_fast, v_fast = predict_points(train, tn, query, qn, s, "fast")
    assert np.all(v_exact <= v_fast + TOL)
    assert np.all(v_fast <= v_local + TOL)
    assert np.isfinite(m_fast).all()


def _wavy_mesh(nx: int, ny: int, size=(3.0, 2.0)) -> TriangleMesh:
    grid = _grid_mesh(nx, ny, size)
    v = grid.vertices.copy()
    v[:, 2] = 0.3 * np.sin(2 * v[:, 0]) * np.cos(3 * v[:, 1])
    return TriangleMesh(v, grid.faces)


@pytest.fixture(scope="module")
def surveyed_plate():
    """A curved plate meshed at 8 cm-class spacing (231 vertices) and measured as a
    survey measures it: ten points per vertex with 2 cm of range noise, denser in
    one half, training normals from the mesh, as the CLI and the panel get them."""
    mesh = _wavy_mesh(21, 11)
    rng = np.random.default_rng(11)
    pts, _ = _wavy_sheet(2300, 12)
    pts = pts[(pts[:, 0] < 1.5) | (rng.random(len(pts)) < 0.3)]  # the right half sparser
    pts[:, 2] += rng.normal(0.0, 0.02, len(pts))
    return mesh, pts


@pytest.mark.parametrize("points_per_vertex", [0.0, 1.0])
def test_bound_holds_both_ways_on_a_surveyed_mesh(surveyed_plate, points_per_vertex):
    """exact <= fast <= local at every vertex, on the user's path (UncertaintyModel.predict),
    with every point and with the merged observations (the bound is for the GP over
    the observations used; exact is computable at this size)."""
    mesh, pts = surveyed_plate
    model = UncertaintyModel(mesh, pts)
    s = GPISettings(points_per_vertex=points_per_vertex)
    exact = model.predict(s, method="exact")
    fast = model.predict(s)
    local = model.predict(s, method="local")
    assert exact.points_used == fast.points_used == local.points_used
    assert np.all(exact.variance <= fast.variance + TOL)
    assert np.all(fast.variance <= local.variance + TOL)
    # and the approximation is real here: local is measurably above exact
    assert np.median(local.variance - exact.variance) > 1e-5
    if points_per_vertex:
        # the groups share factorisations on the sub-sample: fast is strictly tighter somewhere
        assert np.mean(fast.variance < local.variance - 1e-7) > 0.2
        assert fast.points_used < 0.3 * len(pts)


def test_single_precision_is_near_double_and_keeps_the_bound_to_its_round_off(surveyed_plate):
    """precision="single" runs the factorisations in float32: the variances stay within
    2 % of double precision and the bound exact <= fast <= local holds to that."""
    mesh, pts = surveyed_plate
    model = UncertaintyModel(mesh, pts)
    double = model.predict(GPISettings())
    single = model.predict(GPISettings(precision="single"))
    exact = model.predict(GPISettings(), method="exact")
    local = model.predict(GPISettings(), method="local")
    rel = np.abs(single.variance - double.variance) / double.variance
    assert 0 < rel.max() < 2e-2  # it did run in float32, and near double
    assert np.all(exact.variance <= single.variance * (1 + 2e-2) + TOL)
    assert np.all(single.variance <= local.variance * (1 + 2e-2) + TOL)
    np.testing.assert_allclose(single.mean, double.mean, atol=1e-3)
    assert single.settings.to_dict()["precision"] == "single"
    with pytest.raises(InputError, match="precision"):
        model.predict(GPISettings(precision="half"))


def test_merged_observations_keep_the_measurements_and_sparse_points():
    """Dense parts become one observation per bin standing for its points (counts add
    up to the cloud), a sparse part keeps its points, and the two faces of a thin
    plate never merge."""
    from scipy.spatial import cKDTree

    from hullplanner_app.core.uncertainty.gpis import merge_observations

    rng = np.random.default_rng(2)
    dense = np.column_stack([rng.random((20000, 2)) * [2.0, 2.0], np.zeros(20000)])
    sparse = np.column_stack([rng.random((100, 2)) * [2.0, 2.0] + [2.0, 0.0], np.zeros(100)])
    pts = np.vstack([dense, sparse])
    centres, counts = merge_observations(pts, 1000, area_m2=8.0)
    assert 900 <= len(centres) <= 1100 and counts.sum() == len(pts)
    right = centres[:, 0] > 2.0
    assert right.sum() >= 95 and np.all(counts[right] <= 2)  # the sparse half: (nearly) every point its own
    assert counts[~right].mean() > 15
    d, _ = cKDTree(centres).query(dense)  # the bins tile the surface: every point is near an observation
    assert d.max() < 1.8 * np.sqrt(8.0 / 1000)
    # a plate 1 cm thick measured on both faces: with sides, no bin holds both faces
    both = np.vstack([dense[:5000] + [0.0, 0.0, 0.005], dense[5000:10000] - [0.0, 0.0, 0.005]])
    centres, counts = merge_observations(both, 400, area_m2=8.0, sides=np.repeat([4, 5], 5000))
    assert np.all(np.abs(np.abs(centres[:, 2]) - 0.005) < 1e-12)
    kept, ones = merge_observations(pts, len(pts) + 5)
    assert len(kept) == len(pts) and np.all(ones == 1)


def test_merged_cloud_variance_stays_near_the_full_clouds(surveyed_plate):
    """The stated effect of the default (observations merged to about one per vertex):
    on this surveyed plate the variance stays within tens of per cent of the
    full-cloud local GP's, keeps its pattern, and the sparse half stays more uncertain
    than the dense half."""
    mesh, pts = surveyed_plate
    model = UncertaintyModel(mesh, pts)
    full = model.predict(GPISettings(points_per_vertex=0))
    merged = model.predict(GPISettings())
    assert full.points_used == len(pts) and merged.points_used < 0.3 * len(pts)
    ratio = merged.variance / full.variance
    print(f"merged / full variance: median {np.median(ratio):.2f}, 10-90 % {np.percentile(ratio, [10, 90])}")
    assert 0.7 < np.median(ratio) < 1.5
    assert np.corrcoef(np.log(merged.variance), np.log(full.variance))[0, 1] > 0.8
    x = mesh.vertices[:, 0]
    contrast = [np.median(r.variance[(x > 1.8) & (x < 2.7)]) / np.median(r.variance[(x > 0.3) & (x < 1.2)])
                for r in (full, merged)]
    print(f"sparse / dense half: full cloud {contrast[0]:.2f}, merged {contrast[1]:.2f}")
    assert contrast[0] > 1.1 and contrast[1] > 1.1


@pytest.mark.parametrize("group_size", [4, 16, 64])
def test_one_search_per_group_finds_every_members_k_nearest(sheet, group_size, monkeypatch):
    """The fast path searches once per group (candidates around the group's centre)
    and keeps a member's neighbours only where no nearer point can lie outside the
    candidates; groups that fail search again with twice the candidates, then per
    member. Every member ends with exactly the KD-tree's own k nearest, on all three
    paths (300 scattered queries: groups are wide against the neighbourhoods), with
    the member-candidate distances computed a few groups at a time (a small step here,
    so that every search takes several)."""
    from scipy.spatial import cKDTree

    from hullplanner_app.core.uncertainty import gpis

    monkeypatch.setattr(gpis, "_NEAR_CHUNK", 3 * 316 * group_size)  # two or three groups per step

    train, tn, query, qn = sheet
    s = GPISettings(group_size=group_size)
    x, q = gpis.weighted_inputs(train, tn, s), gpis.weighted_inputs(query, qn, s)
    tree = cKDTree(x)
    block = gpis.query_groups(q, group_size)
    found = gpis._group_neighbours(tree, x, q, block, s.k, 1)
    seen = []
    for rows, cand, near in found:
        members = block[rows][block[rows] >= 0]
        owner = np.repeat(np.arange(len(rows)), (block[rows] >= 0).sum(1))
        _, truth = tree.query(q[members], k=s.k)
        for i in range(len(members)):
            assert set(cand[owner[i]][near[i]]) == set(truth[i])
        seen.extend(members)
    assert sorted(seen) == sorted(block[block >= 0])
    if group_size == 4:
        assert len(found) == 3  # the first search, the second with twice the candidates, per member


def test_fast_path_bound_holds_with_ties_on_a_grid():
    """Points on a regular grid put many neighbours at exactly the same distance: the
    group search keeps every point tied at the k-th place, so the union still holds
    each member's own k nearest and exact <= fast <= local holds."""
    xs, ys = np.meshgrid(np.arange(40) * 0.05, np.arange(30) * 0.05, indexing="ij")
    train = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], 1)
    normals = np.tile([0.0, 0.0, 1.0], (len(train), 1))
    query = np.vstack([train[::7], train[::11] + [0.025, 0.025, 0.0]])
    qn = np.tile([0.0, 0.0, 1.0], (len(query), 1))
    for group_size in (4, 16):
        s = GPISettings(group_size=group_size, w_space=4.0)
        _, v_exact = predict_points(train, normals, query, qn, s, "exact")
        _, v_fast = predict_points(train, normals, query, qn, s, "fast")
        _, v_local = predict_points(train, normals, query, qn, s, "local")
        assert np.all(v_exact <= v_fast + TOL)
        assert np.all(v_fast <= v_local + TOL)
        assert np.mean(v_fast < v_local - 1e-9) > 0.2  # and the groups share: tighter than local


def test_bounded_nearest_search_is_the_plain_nearest_search():
    """nearest_indices bounds its first search to 2 x the given scale; points beyond
    it search again: the answer is the plain nearest target everywhere."""
    from scipy.spatial import cKDTree

    from hullplanner_app.core.uncertainty.gpis import nearest_indices

    rng = np.random.default_rng(5)
    targets = rng.random((500, 3))
    points = np.vstack([rng.random((2000, 3)), rng.random((50, 3)) * 10 + 5])  # some far from every target
    got = nearest_indices(targets, points, 0.01)
    np.testing.assert_array_equal(got, cKDTree(targets).query(points)[1])


def test_group_of_one_is_the_per_point_local_gp(sheet):
    train, tn, query, qn = sheet
    m_local, v_local = predict_points(train, tn, query, qn, GPISettings(), "local")
    m_fast, v_fast = predict_points(train, tn, query, qn, GPISettings(group_size=1), "fast")
    np.testing.assert_allclose(v_fast, v_local, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m_fast, m_local, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("method", ["exact", "local", "fast"])
def test_normal_weight_zero_is_the_plain_spatial_gp(sheet, method):
    train, tn, query, qn = sheet
    m_aug, v_aug = predict_points(train, tn, query, qn, GPISettings(w_normal=0.0), method)
    m_xyz, v_xyz = predict_points(train, None, query, None, GPISettings(augmented=False), method)
    np.testing.assert_allclose(v_aug, v_xyz, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m_aug, m_xyz, rtol=1e-9, atol=1e-12)
    # and the normals matter once they have weight
    _, v_n = predict_points(train, tn, query, qn, GPISettings(w_normal=1.0), method)
    assert np.median(v_n / v_xyz) > 1.3


def test_per_dimension_weights_replace_the_two_controls(sheet):
    train, tn, query, qn = sheet
    _, v_two = predict_points(train, tn, query, qn, GPISettings(w_space=2.0, w_normal=0.5), "fast")
    _, v_dims = predict_points(train, tn, query, qn, GPISettings(weights=(2, 2, 2, 0.5, 0.5, 0.5)), "fast")
    np.testing.assert_allclose(v_dims, v_two, rtol=1e-12)
    with pytest.raises(InputError, match="6 numbers"):
        GPISettings(weights=(1, 1, 1)).validate()


def test_prior_mean_is_outside_far_from_the_data_and_zero_on_it(sheet):
    train, tn, query, qn = sheet
    far = query + np.array([0.0, 0.0, 5.0])
    m_far, v_far = predict_points(train, tn, far, qn, GPISettings(), "fast")
    m_on, v_on = predict_points(train, tn, query, qn, GPISettings(), "fast")
    assert np.all(m_far > 0.9) and np.all(np.abs(m_on) < 0.1)
    assert v_far.min() > 0.9 > 0.1 > v_on.max()


def test_sparser_regions_are_more_uncertain():
    """Half a plate measured densely, half sparsely: the sparse half has higher variance."""
    rng = np.random.default_rng(3)
    dense = rng.random((2000, 2)) * [1.5, 2.0]
    sparse = rng.random((200, 2)) * [1.5, 2.0] + [1.5, 0.0]
    xy = np.vstack([dense, sparse])
    train = np.column_stack([xy, np.zeros(len(xy))])
    normals = np.tile([0.0, 0.0, 1.0], (len(train), 1))
    mesh = _grid_mesh(31, 21)
    model = UncertaintyModel(mesh, train, normals)
    result = model.predict(GPISettings())
    x = mesh.vertices[:, 0]
    inner = (mesh.vertices[:, 1] > 0.2) & (mesh.vertices[:, 1] < 1.8)
    v_dense = result.variance[inner & (x > 0.2) & (x < 1.3)].mean()
    v_sparse = result.variance[inner & (x > 1.7) & (x < 2.8)].mean()
    assert v_sparse > 1.8 * v_dense


@pytest.fixture(scope="module")
def stern_sample():
    """Points on the Nantucket truth, and query vertices of every component."""
    from hullplanner_app.core.base.mesh_quality import sample_surface
    from hullplanner_app.core.survey.stern import build_stern

    truth = build_stern("nantucket")
    pts, face = sample_surface(truth, 6000, seed=4)
    comp_face = truth.face_attributes["component"]
    vcomp = np.full(len(truth.vertices), -1)
    vcomp[truth.faces.ravel()] = np.repeat(comp_face, 3)
    rng = np.random.default_rng(5)
    pick = np.concatenate([rng.choice(np.flatnonzero(vcomp == c), 400, replace=False) for c in range(4)])
    return truth, pts, nearest_face_normals(truth, pts), pick, vcomp[pick]


def test_propeller_is_more_uncertain_than_hull_plating_with_augmented_inputs(stern_sample):
    truth, pts, normals, pick, comp = stern_sample
    qn = vertex_normals(truth)[pick]
    _, var = predict_points(pts, normals, truth.vertices[pick], qn, GPISettings(), "fast")
    nv = (var - var.min()) / (var.max() - var.min())
    ratio = nv[comp == 2].mean() / nv[comp == 0].mean()
    print(f"propeller / hull mean normalized variance: {ratio:.2f}")
    assert ratio > 2.0


def test_cancel_stops_between_chunks(sheet):
    train, tn, query, qn = sheet
    seen = []
    calls = iter(range(1000))
    with pytest.raises(Cancelled):
        predict_points(train, tn, np.tile(query, (20, 1)), np.tile(qn, (20, 1)), GPISettings(group_size=1),
                       "local", cancel=lambda: next(calls) >= 2, progress=seen.append, workers=1)
    assert seen and max(seen) < 0.5


def test_fast_path_in_blocks_is_the_same_and_cancels_between_them(sheet, monkeypatch):
    """Big meshes run in blocks of queries (bounded memory, a cancel check between
    neighbour searches): the same numbers as one block, progress in order."""
    from hullplanner_app.core.uncertainty import gpis

    train, tn, query, qn = sheet
    m_one, v_one = predict_points(train, tn, query, qn, GPISettings(), "fast")
    monkeypatch.setattr(gpis, "_BLOCK_QUERIES", 48)
    seen = []
    # one worker: a report per block (two threads may finish two blocks between reports)
    m_blocks, v_blocks = predict_points(train, tn, query, qn, GPISettings(), "fast", progress=seen.append, workers=1)
    np.testing.assert_allclose(v_blocks, v_one, rtol=1e-9, atol=1e-14)  # chunks batch differently: round-off
    np.testing.assert_allclose(m_blocks, m_one, rtol=1e-9, atol=1e-12)
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0) and len(seen) > 5
    calls = iter(range(1000))
    with pytest.raises(Cancelled):
        predict_points(train, tn, query, qn, GPISettings(), "fast", cancel=lambda: next(calls) >= 1, workers=1)


def test_progress_reaches_one(sheet):
    train, tn, query, qn = sheet
    seen = []
    predict_points(train, tn, query, qn, GPISettings(), "fast", progress=seen.append, workers=2)
    assert seen[-1] == 1.0 and seen == sorted(seen)


def test_fewer_points_than_k_uses_all_and_no_points_is_refused():
    mesh = _grid_mesh(6, 5)
    pts = mesh.vertices[::3] + [0.0, 0.0, 0.01]
    result = UncertaintyModel(mesh, pts).predict(GPISettings(k=100))
    exact = UncertaintyModel(mesh, pts).predict(GPISettings(k=100), method="exact")
    np.testing.assert_allclose(result.variance, exact.variance, rtol=1e-7, atol=1e-12)
    with pytest.raises(InputError, match="at least one measured point"):
        UncertaintyModel(mesh, np.zeros((0, 3)))
    with pytest.raises(InputError, match="GP setting sn must be a positive"):
        UncertaintyModel(mesh, pts).predict(GPISettings(sn=0.0))


def test_objective_is_the_area_weighted_integral_of_variance():
    mesh = _grid_mesh(11, 9)
    assert vertex_areas(mesh).sum() == pytest.approx(6.0)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.random((300, 2)) * [1.0, 2.0], np.zeros(300)])  # only the left third seen
    result = UncertaintyModel(mesh, pts).predict(GPISettings())
    assert result.j_avg == pytest.approx(float(result.variance @ vertex_areas(mesh)))
    assert result.j_max == pytest.approx(result.variance.max())
    assert result.mean_variance == pytest.approx(result.j_avg / 6.0)
    assert result.variance_normalized.min() == 0.0 and result.variance_normalized.max() == 1.0
    # the unseen right edge is where the maximum is
    assert mesh.vertices[np.argmax(result.variance), 0] > 2.5


def test_vertex_normals_are_area_weighted_and_unit():
    mesh = _grid_mesh(4, 4)
    n = vertex_normals(mesh)
    np.testing.assert_allclose(n, np.tile([0, 0, 1.0], (len(n), 1)), atol=1e-12)


def test_coarse_preview_looks_like_the_full_result(stern_sample):
    from hullplanner_app.core.base.mesh_quality import to_open3d

    truth, pts, normals, _, _ = stern_sample
    small = to_open3d(truth).simplify_quadric_decimation(6000)
    mesh = TriangleMesh(np.asarray(small.vertices), np.asarray(small.triangles))
    model = UncertaintyModel(mesh, pts)
    full = model.predict(GPISettings())
    preview = model.predict(GPISettings(), coarse=True)
    assert preview.coarse and len(preview.variance) == len(full.variance)
    rho = np.corrcoef(np.log(preview.variance), np.log(full.variance))[0, 1]
    assert rho > 0.8


# -- CLI and project ---------------------------------------------------------------
@pytest.fixture(scope="module")
def cli_inputs(small_survey, tmp_path_factory):
    """A small decimated truth mesh and the surface points of a sparse simulated survey."""
    from hullplanner_app.core.io.fileio import write_cloud, write_mesh
    from hullplanner_app.core.base.mesh_quality import to_open3d

    folder = tmp_path_factory.mktemp("gpis_cli")
    small = to_open3d(small_survey.ground_truth).simplify_quadric_decimation(5000)
    mesh = TriangleMesh(np.asarray(small.vertices), np.asarray(small.triangles))
    write_mesh(folder / "mesh.ply", mesh)
    cloud = small_survey.cloud
    surface = np.flatnonzero(cloud.attributes["truth"] < 200)
    pick = np.random.default_rng(0).choice(surface, min(4000, len(surface)), replace=False)
    write_cloud(folder / "cloud.ply", cloud.subset(np.sort(pick)))
    return folder, mesh


def test_cli_uncertainty_json_and_mesh_with_variance(capsys, cli_inputs):
    import json

    from hullplanner_app.cli import main
    from hullplanner_app.core.io.fileio import read_mesh

    folder, mesh = cli_inputs
    out = folder / "variance.ply"
    code = main(["uncertainty", str(folder / "mesh.ply"), str(folder / "cloud.ply"), "-o", str(out), "--json"])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    fig = json.loads(stdout)
    assert fig["vertices"] == len(mesh.vertices) and fig["seconds"] > 0
    assert 0 < fig["j_avg"] and 0 < fig["j_max"] <= 1.0
    assert set(fig["per_component"]) == {"hull", "shaft", "propeller", "rudder"}
    assert all(0 <= v <= 1 for v in fig["per_component"].values())
    back = read_mesh(out)
    assert back.vertex_attributes["variance"].max() == pytest.approx(fig["j_max"], rel=1e-5)
    assert back.vertex_attributes["variance_normalized"].max() == pytest.approx(1.0)
    # the normal weight is the operator's control: turning it off changes the figures
    code = main(["uncertainty", str(folder / "mesh.ply"), str(folder / "cloud.ply"), "-o", str(out), "--json",
                 "--no-augment", "--k", "50"])
    fig2 = json.loads(capsys.readouterr()[0])
    assert code == 0 and fig2["settings"]["augmented"] is False and fig2["j_avg"] != fig["j_avg"]
    # single precision: the same figures to its round-off
    code = main(["uncertainty", str(folder / "mesh.ply"), str(folder / "cloud.ply"), "-o", str(out), "--json",
                 "--precision", "single"])
    fig3 = json.loads(capsys.readouterr()[0])
    assert code == 0 and fig3["settings"]["precision"] == "single"
    assert fig3["j_avg"] == pytest.approx(fig["j_avg"], rel=1e-2)


def test_cli_merges_a_dense_cloud_unless_told_not_to(capsys, tmp_path):
    """A cloud ten times denser than the mesh: by default the GP conditions on about one
    merged observation per vertex (said in the figures), --points-per-vertex 0 on every point."""
    import json

    from hullplanner_app.cli import main
    from hullplanner_app.core.io.fileio import write_cloud, write_mesh
    from hullplanner_app.core.base.geometry import PointCloud

    mesh = _wavy_mesh(21, 11)
    pts, _ = _wavy_sheet(2300, 12)
    write_mesh(tmp_path / "mesh.ply", mesh)
    write_cloud(tmp_path / "cloud.ply", PointCloud(pts))
    args = ["uncertainty", str(tmp_path / "mesh.ply"), str(tmp_path / "cloud.ply"), "-o", str(tmp_path / "v.ply"),
            "--json"]
    assert main(args) == 0
    merged = json.loads(capsys.readouterr()[0])
    assert merged["points"] == 2300 and 0.8 * 231 < merged["points_used"] < 1.2 * 231
    assert merged["settings"]["points_per_vertex"] == 1.0
    assert main(args + ["--points-per-vertex", "0"]) == 0
    every = json.loads(capsys.readouterr()[0])
    assert every["points_used"] == 2300 and every["j_avg"] != merged["j_avg"]
    assert main(args + ["--points-per-vertex", "-1"]) == 2
    err = capsys.readouterr()[1].strip()
    assert "points_per_vertex must be zero" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("extra, fragment", [
    (["--k", "0"], "k must be a whole number"),
    (["--sigma-n", "-1"], "sn must be a positive number"),
    (["--w-normal", "-2"], "w_normal must be zero or a positive number"),
])
def test_cli_uncertainty_bad_settings_exit_2(capsys, cli_inputs, extra, fragment):
    from hullplanner_app.cli import main

    folder, _ = cli_inputs
    code = main(["uncertainty", str(folder / "mesh.ply"), str(folder / "cloud.ply"), "-o",
                 str(folder / "x.ply"), *extra])
    out, err = capsys.readouterr()
    assert code == 2 and fragment in err and err.count("\n") == 1 and "Traceback" not in err


def test_cli_uncertainty_into_a_project_round_trips(capsys, cli_inputs):
    from hullplanner_app.cli import main
    from hullplanner_app.core.uncertainty.gpis import load_result
    from hullplanner_app.core.document.project import Project

    folder, mesh = cli_inputs
    code = main(["uncertainty", str(folder / "mesh.ply"), str(folder / "cloud.ply"), "-o", str(folder / "p.hullproj"),
                 "--w-space", "2", "--json"])
    assert code == 0, capsys.readouterr()[1]
    project = Project.load(folder / "p.hullproj")
    result, mesh_name = load_result(project)
    assert mesh_name == "final mesh" and len(project.meshes[mesh_name].vertices) == len(mesh.vertices)
    assert result.settings.w_space == 2.0 and len(result.variance) == len(mesh.vertices)


def test_project_save_load_keeps_variance_and_settings(tmp_path):
    from hullplanner_app.core.uncertainty.gpis import load_result, store_result
    from hullplanner_app.core.document.project import Project

    mesh = _grid_mesh(9, 7)
    pts = mesh.vertices[::2] + [0.0, 0.0, 0.02]
    settings = GPISettings(w_space=3.0, w_normal=0.25, k=20, sn=0.05)
    result = UncertaintyModel(mesh, pts).predict(settings)
    project = Project("p")
    project.meshes["final mesh"] = mesh
    store_result(project, result)
    project.save(tmp_path / "p.hullproj")
    back, name = load_result(Project.load(tmp_path / "p.hullproj"))
    assert name == "final mesh" and back.settings == settings
    np.testing.assert_array_equal(back.variance, result.variance)
    np.testing.assert_array_equal(back.mean, result.mean)
    assert back.j_avg == result.j_avg and back.j_max == result.j_max
    # values that do not fit the mesh are refused with one sentence
    project.meshes["final mesh"] = _grid_mesh(4, 4)
    with pytest.raises(InputError, match="has 63 values but the mesh"):
        load_result(project)
    assert load_result(Project("empty")) is None
