"""Cleaning masks: each filter on hand-made clouds where the right answer is known,
the polygon selection through a known camera, and the automatic chain on a survey."""

from __future__ import annotations

import numpy as np
import pytest

from hullplanner_app.core.cleaning import cleaning as C
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud


# -- hand-made sonar beams ---------------------------------------------------------
def _beam_cloud(beams: list[list[tuple[float, int]]]) -> PointCloud:
    """One frame, sonar at the origin, beam b along a direction of its own; each beam
    is a list of (range m, intensity) echoes."""
    pts, inten, frame, beam = [], [], [], []
    for b, echoes in enumerate(beams):
        angle = 0.05 * b
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        for r, i in echoes:
            pts.append(r * direction)
            inten.append(i)
            frame.append(0)
            beam.append(b)
    n = len(pts)
    return PointCloud(np.array(pts), {
        "intensity": np.array(inten, np.uint8), "frame": np.array(frame, np.int32),
        "beam": np.array(beam, np.int16), "sensor": np.zeros((n, 3), np.float32)})


def _echo(r: float, peak: int, bin_m: float = 0.035) -> list[tuple[float, int]]:
    """A real echo: three neighbouring range bins."""
    return [(r - bin_m, int(0.6 * peak)), (r, peak), (r + bin_m, int(0.6 * peak))]


def test_threshold_mask_keeps_points_at_or_above_the_threshold():
    assert C.threshold_mask(np.array([10, 35, 36, 200], np.uint8), 35).tolist() == [False, True, True, True]


def test_second_return_filter_keeps_the_surface_echo_and_drops_the_ghost_behind_it():
    surface, ghost = _echo(3.0, 120), _echo(4.0, 90)
    cloud = _beam_cloud([surface + ghost])
    keep = C.second_return_mask(cloud, strong_intensity=60, before_m=0.3, after_m=0.3)
    assert keep.tolist() == [True] * 3 + [False] * 3


def test_second_return_filter_is_not_fooled_by_a_lone_bright_speckle_in_front():
    # beam 0: a single-bin speckle spike 1 m in front of the hull echo
    cloud = _beam_cloud([[(2.0, 150)] + _echo(3.0, 100)])
    keep = C.second_return_mask(cloud, strong_intensity=60)
    assert keep.tolist() == [False, True, True, True]
    # without the echo-support check the spike is taken for the surface and the hull is cut
    naive = C.second_return_mask(cloud, strong_intensity=60, echo_support_m=None)
    assert naive.tolist() == [True, False, False, False]


def test_second_return_filter_leaves_beams_without_a_strong_echo_alone():
    cloud = _beam_cloud([_echo(3.0, 50) + _echo(5.0, 50), _echo(2.0, 120) + _echo(3.5, 100)])
    keep = C.second_return_mask(cloud, strong_intensity=60)
    assert keep[:6].all()  # beam 0: nothing strong, everything stays
    assert keep[6:9].all() and not keep[9:].any()  # beam 1: the first strong echo wins


def test_second_return_filter_only_uses_points_still_kept():
    cloud = _beam_cloud([_echo(3.0, 120) + _echo(4.0, 90)])
    before = np.array([False] * 3 + [True] * 3)  # the surface echo was removed by hand
    keep = C.second_return_mask(cloud, before, strong_intensity=60)
    assert keep.tolist() == before.tolist()  # the ghost is now the first echo; removed stay removed


def test_second_return_filter_needs_frame_and_beam_indices():
    cloud = _beam_cloud([_echo(3.0, 120)])
    del cloud.attributes["beam"]
    with pytest.raises(InputError, match="no frame and beam indices, so the second-return filter cannot run"):
        C.second_return_mask(cloud)
    cloud = _beam_cloud([_echo(3.0, 120)])
    del cloud.attributes["sensor"]
    with pytest.raises(InputError, match="sonar positions"):
        C.second_return_mask(cloud)


# -- neighbourhood filters ------------------------------------------------------------
def _plate(n_side: int = 40, spacing: float = 0.02) -> np.ndarray:
    g = np.arange(n_side) * spacing
    x, y = np.meshgrid(g, g)
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def test_statistical_filter_drops_far_points_and_keeps_the_surface():
    plate = _plate()
    strays = np.array([[0.4, 0.4, 0.5], [2.0, 0.0, 0.0], [0.1, 0.3, -0.4]])
    keep = C.statistical_outlier_mask(np.vstack([plate, strays]), k=8, std_ratio=2.0)
    assert keep[:len(plate)].all()
    assert not keep[len(plate):].any()


def test_radius_filter_counts_neighbours_within_the_radius():
    line = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [5.0, 0, 0]])
    assert C.radius_outlier_mask(line, 0.1, 1).tolist() == [True, True, True, False]
    assert C.radius_outlier_mask(line, 0.1, 2).tolist() == [False, True, False, False]
    assert not C.radius_outlier_mask(line, 0.05, 1).any()
    with pytest.raises(InputError):
        C.radius_outlier_mask(line, 0.0, 1)


def test_cluster_filter_keeps_the_ship_and_what_is_near_it_but_drops_the_seafloor():
    hull = _plate(50)
    near = _plate(10) + [0.3, 0.3, -0.3]  # a part 0.3 m below the hull plate
    floor = _plate(30) + [0.0, 0.0, -3.0]  # 3 m below
    keep = C.largest_cluster_mask(np.vstack([hull, near, floor]), gap_m=1.0)
    assert keep[:len(hull) + len(near)].all()
    assert not keep[len(hull) + len(near):].any()


def test_frame_range_and_box_masks():
    cloud = PointCloud(np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2]]), {"frame": np.array([3, 4, 5], np.int32)})
    assert C.frame_range_mask(cloud, 4, 5).tolist() == [False, True, True]
    assert C.box_mask(cloud.points, [1.5, 1.5, 1.5], [0, 0, 0]).tolist() == [True, True, False]  # bounds included
    with pytest.raises(InputError, match="no frame indices"):
        C.frame_range_mask(PointCloud(np.zeros((2, 3))), 0, 1)


# -- polygon selection through a camera ---------------------------------------------------
def _perspective_camera(eye, target, fov_deg: float, aspect: float, near=0.1, far=100.0) -> np.ndarray:
    """OpenGL/VTK convention: clip = P @ V @ [x, y, z, 1], camera looking down -z."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = right, up, -forward
    view[:3, 3] = -view[:3, :3] @ eye
    f = 1.0 / np.tan(np.radians(fov_deg) / 2)
    proj = np.zeros((4, 4))
    proj[0, 0], proj[1, 1] = f / aspect, f
    proj[2, 2], proj[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    proj[3, 2] = -1.0
    return proj @ view


def test_polygon_mask_projects_points_through_a_known_perspective_camera():
    w, h = 800, 600
    m = _perspective_camera([0, 0, 5], [0, 0, 0], 90.0, w / h)
    pts = np.array([
        [0.0, 0.0, 0.0],    # screen centre (400, 300)
        [1.0, 1.0, 0.0],    # ndc (0.15, 0.2) -> pixel (460, 240): up and right
        [-1.0, -1.0, 0.0],  # pixel (340, 360)
        [0.0, 0.0, 10.0],   # behind the camera
        [100.0, 0.0, 0.0],  # far outside the view
    ])
    px, visible = C.project_to_pixels(pts, m, w, h)
    assert np.allclose(px[:3], [[400, 300], [460, 240], [340, 360]])
    assert visible.tolist() == [True, True, True, False, False]
    box = np.array([[420, 200], [500, 200], [500, 280], [420, 280]])  # around pixel (460, 240)
    assert C.polygon_mask(pts, m, w, h, box).tolist() == [False, True, False, False, False]
    whole = np.array([[-1e4, -1e4], [1e4, -1e4], [1e4, 1e4], [-1e4, 1e4]])
    # a point behind the camera never counts, even when its projection falls inside the polygon
    assert C.polygon_mask(pts, m, w, h, whole).tolist() == [True, True, True, False, False]


def test_polygon_mask_uses_the_even_odd_rule_for_concave_polygons():
    w = h = 100
    m = _perspective_camera([0, 0, 5], [0, 0, 0], 90.0, 1.0)
    # a U shape: the notch in the middle is outside
    u_shape = np.array([[10, 10], [90, 10], [90, 90], [60, 90], [60, 30], [40, 30], [40, 90], [10, 90]])
    # pixels (25, 50) left arm, (50, 60) notch, (75, 50) right arm; pixel -> world at z = 0: x = (px/50 - 1) * 5

    def world(px, py):
        return [(px / 50 - 1) * 5, (1 - py / 50) * 5, 0.0]

    pts = np.array([world(25, 50), world(50, 60), world(75, 50)])
    assert C.polygon_mask(pts, m, w, h, u_shape).tolist() == [True, False, True]


# -- settings and scores ------------------------------------------------------------------
def test_clean_settings_round_trip_and_refuse_bad_values():
    s = C.CleanSettings(radius_m=0.2, cluster=False)
    assert C.CleanSettings.from_dict(s.to_dict()) == s
    assert C.CleanSettings.from_dict({"min_neighbours": "12", "unknown": 1}).min_neighbours == 12
    with pytest.raises(InputError):
        C.CleanSettings.from_dict({"radius_m": "wide"})
    with pytest.raises(InputError):
        C.CleanSettings(min_intensity=300)


def test_noise_scores_by_hand_and_without_anything_to_divide():
    truth = np.array([0, 0, 3, 200, 201, 203])
    keep = np.array([True, False, True, False, False, True])
    s = C.noise_scores(truth, keep)
    assert s["noise_points"] == 3 and s["removed_points"] == 3 and s["noise_removed"] == 2
    assert s["noise_precision"] == pytest.approx(2 / 3)
    assert s["noise_recall"] == pytest.approx(2 / 3)
    assert s["surface_lost"] == pytest.approx(1 / 3)
    nothing = C.noise_scores(np.array([0, 1]), np.array([True, True]))
    assert nothing["noise_precision"] is None and nothing["noise_recall"] == 1.0 and nothing["surface_lost"] == 0.0


def test_intensity_histogram_covers_the_byte_range():
    counts, edges = C.intensity_histogram(np.array([0, 35, 35, 255], np.uint8), bins=64)
    assert counts.sum() == 4 and len(edges) == 65
    assert edges[0] == 0 and edges[-1] == 256


# -- the automatic chain on a simulated survey ----------------------------------------------
def test_auto_clean_beats_thresholding_alone_on_a_simulated_survey(small_survey):
    cloud = small_survey.cloud
    truth = cloud.attributes["truth"]
    steps = C.auto_clean(cloud)
    assert [s.name for s in steps] == ["threshold", "second_return", "radius", "statistical", "cluster"]
    for before, after in zip(steps, steps[1:]):
        assert not (after.keep & ~before.keep).any()  # each step only removes
        removed = int(before.keep.sum() - after.keep.sum())
        assert after.label.endswith(f"removed {removed:,} points")
    final = C.noise_scores(truth, steps[-1].keep)
    best_threshold = max((C.noise_scores(truth, C.threshold_mask(cloud.attributes["intensity"], t))
                          for t in (40, 45, 50, 60, 80)), key=lambda s: s["noise_recall"])
    assert final["noise_recall"] > max(0.85, best_threshold["noise_recall"])
    assert final["noise_precision"] > max(0.85, best_threshold["noise_precision"])
    assert final["surface_lost"] < 0.1
    # the chain never touches the cloud itself
    assert len(cloud) == len(truth)


def test_second_return_filter_removes_ghosts_but_hardly_any_surface(small_survey):
    cloud = small_survey.cloud
    truth = cloud.attributes["truth"]
    keep = C.second_return_mask(cloud)
    ghosts = truth == 201
    assert (~keep[ghosts]).mean() > 0.9
    assert (~keep[truth < 200]).mean() < 0.01


def test_auto_clean_on_a_cloud_without_sonar_indices_skips_the_second_return_filter(small_survey):
    c = small_survey.cloud
    bare = PointCloud(c.points, {"intensity": c.attributes["intensity"]})
    steps = C.auto_clean(bare)
    assert "second_return" not in [s.name for s in steps]
    assert steps[-1].keep.sum() < len(bare)


def test_auto_clean_respects_an_existing_keep_mask(small_survey):
    cloud = small_survey.cloud
    keep = np.ones(len(cloud), bool)
    keep[::2] = False
    steps = C.auto_clean(cloud, keep=keep)
    assert not (steps[-1].keep & ~keep).any()
    with pytest.raises(InputError, match="keep mask"):
        C.auto_clean(cloud, keep=keep[:10])
