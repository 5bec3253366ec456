"""Selection rules: distinct picks, the coverage rule's first pick, stops, cost-awareness,
lazy exact-gain greedy against plain greedy, and fitting alpha."""

from __future__ import annotations


import numpy as np
import pytest
from scipy import sparse

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.planning.roadmap import Roadmap, RoadmapSettings, build_roadmap
from hullplanner_app.core.planning.view_selection import (RULES, MissionCost, SightingModel, fit_alpha, select_views,
                                                 sighting_variance)
from hullplanner_app.core.planning.views import SonarViewModel
from tests.core.planning_fixtures import exact_gp_variance, sphere


@pytest.fixture(scope="module")
def ball():
    mesh = sphere(1.0, (0, 0, -5), 8)
    return mesh, build_roadmap(mesh, settings=RoadmapSettings(redundancy=4, seed=11))


def _synthetic(positions, seen_lists, n_faces, areas=None) -> Roadmap:
    m = len(positions)
    rows = np.repeat(np.arange(m), [len(s) for s in seen_lists])
    cols = np.concatenate(seen_lists)
    seen = sparse.csr_matrix((np.ones(len(cols), bool), (rows, cols)), shape=(m, n_faces))
    views = np.column_stack([np.asarray(positions, float), np.zeros(m)])
    areas = np.ones(n_faces) if areas is None else np.asarray(areas, float)
    return Roadmap(views, seen, np.asarray(seen.sum(axis=0)).ravel(), 1, SonarViewModel(), RoadmapSettings(),
                   areas, np.zeros((n_faces, 3)))


def _gp_variance_fn(mesh, points_per_face: int = 2, seed: int = 0):
    """Exact GP variance at face centroids given the faces seen (each sighting adds
    ``points_per_face`` points on the face)."""
    rng = np.random.default_rng(seed)
    tri = mesh.vertices[mesh.faces]
    centroids, normals = tri.mean(axis=1), mesh.face_normals()
    layers = []
    for _ in range(4):
        w = rng.dirichlet(np.ones(3), size=(len(tri), points_per_face))
        layers.append(np.einsum("fpk,fkd->fpd", w, tri))

    def fn(counts, faces=None):
        pts, nrm = [], []
        for j, layer in enumerate(layers):
            f = np.flatnonzero(counts > j)
            pts.append(layer[f].reshape(-1, 3))
            nrm.append(np.repeat(normals[f], points_per_face, axis=0))
        q = slice(None) if faces is None else faces
        return exact_gp_variance(np.vstack(pts), np.vstack(nrm), centroids[q], normals[q])
    return fn


@pytest.mark.parametrize("rule", [r for r in RULES if r != "exact-gain"])
def test_every_rule_picks_distinct_views_and_skips_excluded_and_chosen(ball, rule):
    mesh, roadmap = ball
    exclude, chosen = [0, 1, 2], [3]
    sel = select_views(roadmap, rule, n_views=12, exclude=exclude, chosen=chosen, seed=1)
    assert len(sel.order) == 12  # the ball's roadmap has 31 views, so every rule can pick 12
    assert len(set(sel.order.tolist())) == len(sel.order)
    assert not set(sel.order.tolist()) & {0, 1, 2, 3}
    assert (np.diff(sel.mission_time_s) > 0).all()
    assert sorted(sel.tour.tolist()) == list(range(len(sel.order)))
    assert sorted(sel.info["tour_roadmap_ids"]) == sorted(sel.order.tolist() + chosen)


def test_coverage_rule_picks_the_view_seeing_most_area_first(ball):
    mesh, roadmap = ball
    area_seen = roadmap.seen.astype(float) @ mesh.face_areas()
    sel = select_views(roadmap, "coverage", n_views=3)
    assert sel.order[0] == int(np.argmax(area_seen))
    assert sel.gains[0] == pytest.approx(area_seen.max())


def test_coverage_rule_stops_at_full_coverage(ball):
    mesh, roadmap = ball
    sel = select_views(roadmap, "coverage")
    seen = np.asarray(roadmap.seen[sel.order].sum(axis=0)).ravel() > 0
    assert seen.all()
    assert sel.stop_reason == "no new area"
    assert len(sel.order) < roadmap.n_views
    # other rules go on after full coverage
    assert len(select_views(roadmap, "uncertainty", n_views=len(sel.order) + 5).order) == len(sel.order) + 5


def test_budget_and_threshold_stops(ball):
    mesh, roadmap = ball
    cost = MissionCost(scan_s=5.0, speed_m_s=0.25)
    for rule in ("coverage", "uncertainty", "random", "cost-aware"):
        sel = select_views(roadmap, rule, budget_s=120.0, cost=cost)
        assert sel.mission_time_s[-1] <= 120.0
        assert sel.stop_reason in ("mission-time budget", "no new area")
        # the mission time is the scans plus the closed insertion tour at the speed
        assert sel.mission_time_s[-1] == pytest.approx(5.0 * len(sel.order) + sel.tour_length_m / 0.25)
    everything = select_views(roadmap, "uncertainty")
    early = select_views(roadmap, "uncertainty", min_gain_fraction=0.05)
    assert early.stop_reason == "expected reduction below threshold"
    assert 0 < len(early.order) < len(everything.order)
    assert (early.gains >= 0.05 * mesh.face_areas().sum()).all()


def test_uncertainty_rule_prefers_uncertain_faces():
    # two views see disjoint faces of equal area; the second view's faces are far more uncertain
    roadmap = _synthetic([[0, 0, -3], [1, 0, -3]], [np.array([0, 1, 2]), np.array([3, 4, 5])], 6)
    variance = np.array([0.1, 0.1, 0.1, 1.0, 1.0, 1.0])
    assert select_views(roadmap, "uncertainty", variance, n_views=1).order[0] == 1
    assert select_views(roadmap, "coverage", variance, n_views=1).order[0] == 0  # a tie: area only


def test_cost_aware_rule_weighs_travel():
    # view 1 is next to view 0 and sees a little less than view 2, which is 60 m away
    positions = [[0, 0, -3], [2, 0, -3], [60, 0, -3]]
    seen = [np.arange(0, 10), np.arange(10, 19), np.arange(20, 30)]
    roadmap = _synthetic(positions, seen, 30)
    uncertainty = select_views(roadmap, "uncertainty", n_views=2, chosen=[0])
    cost_aware = select_views(roadmap, "cost-aware", n_views=2, chosen=[0])
    assert uncertainty.order[0] == 2
    assert cost_aware.order[0] == 1
    # per mission second, the cost-aware plan expects more
    assert cost_aware.expected_reduction_pct[0] / cost_aware.mission_time_s[0] > \
        uncertainty.expected_reduction_pct[0] / uncertainty.mission_time_s[0]
    # under a budget the far view never fits, and the cost-aware rule still picks what does
    tight = select_views(roadmap, "cost-aware", budget_s=60.0, chosen=[0])
    assert tight.order.tolist() == [1]


def test_lazy_exact_gain_greedy_equals_plain_greedy():
    mesh = sphere(1.0, (0, 0, -5), 4)
    roadmap = build_roadmap(mesh, settings=RoadmapSettings(redundancy=3, seed=2))
    fn = _gp_variance_fn(mesh, points_per_face=1)
    plain = select_views(roadmap, "exact-gain", n_views=6, variance_fn=fn, lazy=False)
    lazy = select_views(roadmap, "exact-gain", n_views=6, variance_fn=fn, lazy=True)
    np.testing.assert_array_equal(lazy.order, plain.order)
    np.testing.assert_allclose(lazy.gains, plain.gains, rtol=1e-9)
    # lazy evaluation re-evaluates fewer candidates than the plain m per round
    assert lazy.info["gain_evaluations"] < sum(roadmap.n_views - k for k in range(6))
    # gains shrink: variance reduction is submodular along the greedy sequence
    assert (np.diff(lazy.gains) <= 1e-9).all()
    # the exact rule's expected reduction is the true one
    counts = np.asarray(roadmap.seen[lazy.order].sum(axis=0)).ravel()
    areas = mesh.face_areas()
    j0 = (areas * fn(np.zeros_like(counts))).sum()
    j = (areas * fn(counts)).sum()
    assert lazy.expected_reduction_pct[-1] == pytest.approx(100 * (1 - j / j0))


def test_exact_gain_with_local_updates_matches_global_for_a_local_variance():
    # a variance that only depends on a face's own sightings: local updates lose nothing
    mesh = sphere(1.0, (0, 0, -5), 6)
    roadmap = build_roadmap(mesh, settings=RoadmapSettings(redundancy=3, seed=3))
    var0 = np.random.default_rng(0).uniform(0.5, 1.5, mesh.n_triangles)
    calls = []

    def fn(counts, faces=None):
        calls.append(mesh.n_triangles if faces is None else len(faces))
        v = var0 / (1.0 + counts)
        return v if faces is None else v[faces]

    full = select_views(roadmap, "exact-gain", n_views=5, variance_fn=fn)
    n_full = list(calls)
    calls.clear()
    local = select_views(roadmap, "exact-gain", n_views=5, variance_fn=fn, influence_radius_m=0.3)
    np.testing.assert_array_equal(full.order, local.order)
    np.testing.assert_allclose(full.gains, local.gains, rtol=1e-9)
    assert np.mean(calls[1:]) < 0.7 * np.mean(n_full[1:])  # each evaluation asks for fewer faces


def test_fit_alpha_recovers_the_shortcut_length_scale():
    mesh = sphere(1.0, (0, 0, -5), 6)
    roadmap = build_roadmap(mesh, settings=RoadmapSettings(redundancy=4, seed=4))
    var0 = np.linspace(0.5, 1.5, mesh.n_triangles)

    def fn(counts, faces=None):  # exactly the shortcut's model, with alpha 2.5
        v = var0 * np.exp(-counts / 2.5)
        return v if faces is None else v[faces]

    alpha, info = fit_alpha(roadmap, fn, runs=2, steps=8)
    assert alpha == pytest.approx(2.5, rel=1e-3)
    assert info["r2"] > 0.999


def test_bad_selection_input():
    roadmap = _synthetic([[0, 0, -3]], [np.array([0])], 1)
    with pytest.raises(InputError, match="nknown selection rule"):
        select_views(roadmap, "greedy")
    with pytest.raises(InputError, match="variance function"):
        select_views(roadmap, "exact-gain")
    with pytest.raises(InputError, match="budget"):
        select_views(roadmap, "coverage", budget_s=-1)


def test_plan_views_takes_vertex_variance_and_a_budget():
    from hullplanner_app.core.planning.view_selection import plan_views

    mesh = sphere(1.0, (0, 0, -5), 6)
    vertex_variance = np.where(mesh.vertices[:, 0] > 0, 1.0, 0.1)  # the +x half is uncertain
    roadmap, sel = plan_views(mesh, "uncertainty", vertex_variance, budget_s=60.0,
                              roadmap_settings=RoadmapSettings(seed=1))
    assert sel.mission_time_s[-1] <= 60.0
    assert roadmap.views[sel.order[0], 0] > 0  # it starts on the uncertain side
    with pytest.raises(InputError, match="variance has"):
        plan_views(mesh, "uncertainty", np.ones(5), roadmap=roadmap)


def test_cost_aware_picks_the_cheaper_view_when_gains_are_equal():
    # views 1 and 2 see the same area at the same variance; view 1 is 3 m from the chosen view, view 2 is 8 m
    roadmap = _synthetic([[0, 0, -3], [3, 0, -3], [0, 8, -3]], [np.arange(0, 10), np.arange(10, 20), np.arange(20, 30)],
                         30)
    variance = np.r_[np.full(10, 0.5), np.full(20, 0.2)]
    sel = select_views(roadmap, "cost-aware", variance, n_views=1, chosen=[0])
    assert sel.order.tolist() == [1]
    # with the travel cost of the current tour, not just the scan time
    assert sel.mission_time_s[0] == pytest.approx(2 * 5.0 + 2 * 3.0 / 0.25)


def test_cost_aware_gp_sighting_model_prefers_an_unseen_face_to_a_revisit():
    # view 1 re-sees the uncertain faces view 0 saw; view 2 sees new faces that the survey knows well
    roadmap = _synthetic([[0, 0, -3], [2, 0, -3], [-2, 0, -3]],
                         [np.arange(0, 10), np.arange(0, 10), np.arange(10, 20)], 20)
    areas = np.ones(20)
    precision = np.full(20, 1000.0)  # a sighting leaves a variance of about 1e-3

    def model(variance):
        return SightingModel(areas * (variance - sighting_variance(variance, precision, 1)), precision)

    known = np.r_[np.ones(10), np.full(10, 0.01)]
    # the published shortcut at alpha 1: a face seen once keeps e^-1 of its value, so it revisits
    assert select_views(roadmap, "uncertainty", known, n_views=1, chosen=[0], alpha=1.0).order.tolist() == [1]
    # the GP's sighting model: after one sighting the uncertain faces are at the floor, and new faces pay more
    assert select_views(roadmap, "cost-aware", known, n_views=1, chosen=[0], coverage_weight=0.0,
                        sighting=model(known)).order.tolist() == [2]
    # when the new faces are already at the floor the model revisits; the coverage weight still covers
    floor = np.r_[np.ones(10), np.full(10, 1e-4)]
    assert select_views(roadmap, "cost-aware", floor, n_views=1, chosen=[0], coverage_weight=0.0,
                        sighting=model(floor)).order.tolist() == [1]
    assert select_views(roadmap, "cost-aware", floor, n_views=1, chosen=[0], coverage_weight=1.0,
                        sighting=model(floor)).order.tolist() == [2]
    with pytest.raises(InputError, match="coverage weight"):
        select_views(roadmap, "cost-aware", known, coverage_weight=1.5)


def test_sighting_model_gains_and_bad_input():
    variance = np.array([1.0, 0.1, 0.01])
    areas = np.array([1.0, 2.0, 0.5])
    model = SightingModel.from_variance(areas, variance)
    beta = model.precision
    np.testing.assert_allclose(model.gains(areas, variance, np.zeros(3, int)),
                               areas * (variance - variance / (1 + variance * beta)))
    two = np.full(3, 2)
    np.testing.assert_allclose(model.gains(areas, variance, two),
                               areas * (sighting_variance(variance, beta, 2) - sighting_variance(variance, beta, 3)))
    # more sightings never remove more than fewer did (diminishing returns)
    assert (model.gains(areas, variance, two) < model.gains(areas, variance, np.ones(3, int))).all()
    with pytest.raises(InputError, match="not negative"):
        SightingModel(np.array([1.0, -1.0]), np.ones(2))
    roadmap = _synthetic([[0, 0, -3]], [np.array([0])], 1)
    with pytest.raises(InputError, match="sighting model has 3 faces"):
        select_views(roadmap, "cost-aware", np.ones(1), n_views=1, sighting=model)


def test_variance_floor_stops_the_uncertainty_rule_leaving_well_surveyed_faces_to_the_end():
    # view 0 sees ten faces the survey measured to 1e-4; view 1 sees three faces at 2e-3: both are
    # below the GP's noise variance sn^2 = 0.01, where one more sonar look cannot tell them apart
    roadmap = _synthetic([[0, 0, -3], [1, 0, -3]], [np.arange(0, 10), np.arange(10, 13)], 13)
    variance = np.r_[np.full(10, 1e-4), np.full(3, 2e-3)]
    raw = select_views(roadmap, "uncertainty", variance, n_views=1, alpha=0.05, variance_floor=0.0)
    assert raw.order.tolist() == [1]  # the raw variance ranks the three faces first
    floored = select_views(roadmap, "uncertainty", variance, n_views=1, alpha=0.05)  # default floor: sn^2
    assert floored.order.tolist() == [0]  # at the floor the rule covers the most area
    assert floored.info["variance_floor"] == pytest.approx(0.01)
    # above the floor the variance still decides
    uncertain = np.r_[np.full(10, 0.02), np.full(3, 0.5)]
    assert select_views(roadmap, "uncertainty", uncertain, n_views=1, alpha=0.05).order.tolist() == [1]
    with pytest.raises(InputError, match="variance floor"):
        select_views(roadmap, "uncertainty", variance, variance_floor=-1.0)


def test_cost_aware_travel_sharing_covers_a_far_patch_in_one_trip():
    # from the start view 0: 20 m east a lone view sees a small patch (6 faces); 20 m west two views
    # 0.5 m apart each see half of a larger patch (10 faces)
    positions = [[0, 0, -3], [20, 0, -3], [-20, 0, -3], [-20.5, 0, -3]]
    seen = [np.arange(0, 2), np.arange(2, 8), np.arange(8, 13), np.arange(13, 18)]
    roadmap = _synthetic(positions, seen, 18)
    for v, faces in enumerate(seen):  # each patch 2 m below the views that see it
        roadmap.face_centroids[faces] = np.add(positions[v], [0, 0, -2])
    plain = select_views(roadmap, "cost-aware", n_views=2, chosen=[0], share_radius_m=None)
    shared = select_views(roadmap, "cost-aware", n_views=2, chosen=[0])  # default: 4 m
    assert plain.order.tolist()[0] == 1  # the bigger single view, though the trip serves nobody else
    assert shared.order.tolist() == [2, 3]  # the trip west is paid once by the two views of the patch
    area = roadmap.face_areas

    def covered_per_second(sel):
        seen_faces = np.unique(np.concatenate([seen[v] for v in sel.order]))
        return area[seen_faces].sum() / sel.mission_time_s[-1]
    assert covered_per_second(shared) > 1.5 * covered_per_second(plain)
    with pytest.raises(InputError, match="travel-sharing radius"):
        select_views(roadmap, "cost-aware", share_radius_m=0.0)
