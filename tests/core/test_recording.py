"""hullplanner import: ROS bags written with rosbags' own writers from a simulated
survey give the simulator's cloud back; the survey's full 6-DOF form."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from hullplanner_app.cli import main
from hullplanner_app.core.survey.bag_writer import BagLayout, write_survey_bag
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.survey.recording import ImportSettings, mount_from_state, to_intensity
from hullplanner_app.core.document.recording_import import write_import
from hullplanner_app.core.survey.survey import Survey, compact_rotations

N = 60
FRAMES = slice(0, N)  # of the small survey: each bag a few megabytes
THRESHOLD = 35


def _run(capsys, *argv):
    capsys.readouterr()
    code = main([*map(str, argv), "--json"])
    captured = capsys.readouterr()
    return code, (json.loads(captured.out) if code == 0 else None), captured.err


def _same_cloud(expected, got, tol=1e-3):
    """Same points (within tol, metres), in the same order, with the same attributes."""
    assert len(got) == len(expected) > 1000
    for key in ("frame", "beam", "bin", "intensity"):
        np.testing.assert_array_equal(got.attributes[key], expected.attributes[key])
    assert np.abs(got.points - expected.points).max() < tol
    assert np.abs(got.attributes["sensor"] - expected.attributes["sensor"]).max() < tol


def test_ros1_bag_with_navigation_at_each_ping_gives_the_simulators_cloud(small_survey, tmp_path, capsys):
    code, figures, err = _run(capsys, "import", _bag(small_survey, tmp_path / "s.bag", BagLayout()), "-o",
                              tmp_path / "imported", "--min-intensity", THRESHOLD)
    assert code == 0, err
    sim = small_survey.cloud
    expected = sim.subset(sim.attributes["frame"] < N)
    got = Survey.load(tmp_path / "imported").extract_points(THRESHOLD)
    _same_cloud(expected, got)
    assert figures["frames"] == N and figures["points"] == len(expected) and figures["dropped_pings"] == 0
    assert figures["topics"] == {"sonar": "/sonar/image", "navigation": "/nav/odom", "mount": "/tf_static and /tf"}
    geometry = figures["sonar_geometry"]
    sonar = small_survey.survey.sonar
    assert geometry["beams"] == sonar.n_beams and geometry["bins"] == sonar.n_bins
    assert geometry["horizontal_fov_deg"] == pytest.approx(sonar.fov_deg, abs=1e-4)
    assert geometry["vertical_beam_deg"] == pytest.approx(sonar.vertical_beam_deg, abs=1e-4)
    assert geometry["range_window_m"] == pytest.approx([sonar.range_min_m, sonar.range_max_m], abs=1e-4)


@pytest.mark.parametrize("storage, nav, period, dtype, big", [
    ("sqlite3", "odometry", 1.3, "uint16", True),
    ("mcap", "pose", 0.7, "float32", False),
    ("ros1", "pose", 3.1, "uint8", False),
])
def test_navigation_at_its_own_rate_is_interpolated_at_the_pings(small_survey, tmp_path, capsys, storage, nav,
                                                                  period, dtype, big):
    layout = BagLayout(storage=storage, nav_type=nav, nav_period_s=period, image_dtype=dtype, big_endian=big,
                       nav_topic="/ins/pose")
    bag = tmp_path / ("s.bag" if storage == "ros1" else "bag")
    expected_survey = write_survey_bag(small_survey.survey, bag, layout, frames=FRAMES)
    # interpolation matters: the ping poses are not the navigation samples
    moved = np.abs(expected_survey.nav_pose[:, :3] - small_survey.survey.nav_pose[FRAMES, :3]).max()
    assert moved > 0.01
    code, figures, err = _run(capsys, "import", bag, "-o", tmp_path / "imported", "--min-intensity", THRESHOLD)
    assert code == 0, err
    got = Survey.load(tmp_path / "imported").extract_points(THRESHOLD)
    _same_cloud(expected_survey.extract_points(THRESHOLD), got)
    assert figures["topics"]["navigation"] == "/ins/pose"


def _bag(result, path, layout):
    write_survey_bag(result.survey, path, layout, frames=FRAMES)
    return path


def test_mount_given_on_the_command_line_instead_of_tf(small_survey, tmp_path, capsys):
    """A bag without TF: --mount places the sonar (a fixed 20 degree downward tilt)."""
    survey = replace(small_survey.survey, pitch_rad=np.full(small_survey.survey.n_frames, np.radians(-20.0)))
    layout = BagLayout(tilt_in_tf=False, mount_xyz=(0.5, -0.1, -0.3), nav_period_s=0.9)
    expected = write_survey_bag(survey, tmp_path / "m.bag", layout, frames=FRAMES)
    code, _, err = _run(capsys, "import", tmp_path / "m.bag", "-o", tmp_path / "no-mount")
    assert code == 2 and "no transform from the navigation's body frame 'base_link' to the sonar frame" in err
    assert not (tmp_path / "no-mount").exists()
    code, figures, err = _run(capsys, "import", tmp_path / "m.bag", "-o", tmp_path / "imported",
                              "--mount", "0.5,-0.1,-0.3,0,20,0")
    assert code == 0, err
    assert figures["topics"]["mount"] == "--mount"
    _same_cloud(expected.extract_points(THRESHOLD), Survey.load(tmp_path / "imported").extract_points(THRESHOLD))


def test_time_window_drops_and_counts_pings(small_survey, tmp_path, capsys):
    bag = _bag(small_survey, tmp_path / "s.bag", BagLayout())
    t = small_survey.survey.time_s
    start, end = t[10] + 0.1, t[50] + 0.1  # seconds from the recording's start (1 ms before the first ping)
    code, figures, err = _run(capsys, "import", bag, "-o", tmp_path / "window", "--start", start, "--end", end)
    assert code == 0, err
    assert figures["frames"] == 40 and figures["pings"] == N
    assert figures["dropped"]["outside_time_window"] == N - 40 == figures["dropped_pings"]
    frames = Survey.load(tmp_path / "window")
    assert frames.time_s[0] == 0.0 and frames.n_frames == 40
    assert "pings were dropped" in err


def test_imported_survey_cleans_and_plans_with_the_sonar_that_flew(small_survey, tmp_path, capsys):
    """clean runs on an imported survey (second-return filter on its frame/beam/sensor
    attributes), and a project of it gives the planner the sonar's range and fan."""
    from hullplanner_app.core.planning.planner import survey_sonar_defaults
    from hullplanner_app.core.document.project import Project

    bag = _bag(small_survey, tmp_path / "s.bag", BagLayout())
    assert _run(capsys, "import", bag, "-o", tmp_path / "imported")[0] == 0
    code, figures, err = _run(capsys, "clean", tmp_path / "imported", "-o", tmp_path / "clean.ply", "--no-align")
    assert code == 0, err
    steps = {s["step"]: s["removed"] for s in figures["steps"]}
    assert steps["second_return"] > 0 and figures["points_kept"] < figures["points_in"]

    code, figures, err = _run(capsys, "import", bag, "-o", tmp_path / "job.hullproj")
    assert code == 0, err
    project = Project.load(tmp_path / "job.hullproj")
    assert project.survey.full_form and len(project.cloud) == figures["points"]
    sonar = small_survey.survey.sonar
    defaults = survey_sonar_defaults(project)
    assert defaults["heading_span_deg"] == pytest.approx(sonar.fov_deg, abs=1e-3)
    assert defaults["min_range_m"] == pytest.approx(sonar.bin_ranges()[0], abs=1e-4)
    assert defaults["max_range_m"] == pytest.approx(sonar.bin_ranges()[-1], abs=1e-4)
    _same_cloud(Survey.load(tmp_path / "imported").extract_points(THRESHOLD), project.survey.extract_points(THRESHOLD))


def test_list_shows_topics_types_counts_and_spans(small_survey, tmp_path, capsys):
    bag = _bag(small_survey, tmp_path / "s.bag", BagLayout(nav_period_s=1.0))
    code, figures, err = _run(capsys, "import", bag, "--list")
    assert code == 0, err
    topics = {t["topic"]: t for t in figures["topics"]}
    assert topics["/sonar/image"]["type"] == "marine_acoustic_msgs/msg/ProjectedSonarImage"
    assert topics["/sonar/image"]["count"] == N and topics["/sonar/image"]["role"] == "sonar"
    assert topics["/nav/odom"]["role"] == "navigation" and topics["/tf_static"]["count"] == 1
    span = small_survey.survey.time_s[N - 1] - small_survey.survey.time_s[0]
    assert topics["/sonar/image"]["end_s"] - topics["/sonar/image"]["start_s"] == pytest.approx(span, abs=1e-3)


def test_a_failed_import_writes_nothing(small_survey, tmp_path):
    bag = _bag(small_survey, tmp_path / "s.bag", BagLayout())
    with pytest.raises(InputError, match="30.0 m from the vehicle"):
        write_import(bag, tmp_path / "out", ImportSettings(mount=mount_from_state(30, 0, 0, 0, 0, 0)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.bag"]  # no OUT, no hidden work folder


def test_chunks_bound_the_memory_and_change_nothing(small_survey, tmp_path):
    bag = _bag(small_survey, tmp_path / "s.bag", BagLayout(nav_period_s=1.7))
    one = write_import(bag, tmp_path / "a", ImportSettings(chunk_pings=7))
    many = write_import(bag, tmp_path / "b", ImportSettings(chunk_pings=1000))
    assert one["points"] == many["points"]
    a, b = Survey.load(tmp_path / "a"), Survey.load(tmp_path / "b")
    assert isinstance(a.intensity, np.memmap)  # read back from disk, not held in memory
    np.testing.assert_array_equal(np.asarray(a.intensity), np.asarray(b.intensity))
    np.testing.assert_allclose(a.sonar_pose, b.sonar_pose)


def test_compact_and_full_form_extract_the_same_points(small_survey):
    """The simulator's compact frames and their 6-DOF form are one geometry."""
    from scipy.spatial.transform import Rotation

    s = small_survey.survey
    idx = np.arange(s.n_frames)
    quat = Rotation.from_matrix(compact_rotations(s.nav_pose[:, 3], s.pitch_rad)).as_quat()
    full = replace(s, sonar_pose=np.column_stack([s.nav_pose[:, :3], quat]), beam_vectors=s.beam_unit_vectors(),
                   bin_ranges_m=s.ranges_m())
    a, b = s.extract_points(60, idx[:80]), full.extract_points(60, idx[:80])
    assert len(a) > 1000
    np.testing.assert_allclose(a.points, b.points, atol=1e-9)
    # and the compact form still matches the simulator's beam geometry (beam_directions)
    from hullplanner_app.core.survey.survey import beam_directions

    f, beam, k = a.attributes["frame"], a.attributes["beam"], a.attributes["bin"]
    dirs = beam_directions(s.nav_pose[f, 3], s.pitch_rad[f], s.sonar.beam_azimuths()[beam])
    np.testing.assert_allclose(a.points, s.nav_pose[f, :3] + s.sonar.bin_ranges()[k][:, None] * dirs, atol=1e-9)


def test_full_form_survey_folder_round_trip(small_survey, tmp_path):
    s = small_survey.survey
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (s.n_frames, 1))
    full = replace(s, sonar_pose=np.column_stack([s.nav_pose[:, :3], quat]), beam_vectors=s.beam_unit_vectors(),
                   bin_ranges_m=s.ranges_m() + 0.01)
    full.save(tmp_path / "v2", separate_intensity=True)
    manifest = json.loads((tmp_path / "v2" / "survey.json").read_text())
    assert manifest["version"] == 2 and manifest["intensity_file"] == "intensity.npy"
    back = Survey.load(tmp_path / "v2")
    np.testing.assert_array_equal(back.sonar_pose, full.sonar_pose)
    np.testing.assert_array_equal(back.bin_ranges_m, full.bin_ranges_m)
    assert back.extract_points(60, np.arange(40)).points == pytest.approx(full.extract_points(60, np.arange(40)).points)
    s.save(tmp_path / "v1")  # a compact survey keeps the version older HullPlanners read
    assert json.loads((tmp_path / "v1" / "survey.json").read_text())["version"] == 1


class _Image:
    def __init__(self, values, code, big=False, beams=2):
        dtype = np.dtype(values.dtype).newbyteorder(">" if big else "<")
        self.data = np.frombuffer(values.astype(dtype).tobytes(), np.uint8)
        self.dtype, self.is_bigendian, self.beam_count = code, big, beams


@pytest.mark.parametrize("values, code, big, full_scale, expected", [
    (np.array([0, 255, 17, 200], np.uint8), 0, False, None, [[0, 17], [255, 200]]),
    (np.array([0, 65535, 256 * 17 + 5, 51400], np.uint16), 2, True, None, [[0, 17], [255, 200]]),
    (np.array([-5, 127, 10, 64], np.int8), 1, False, None, [[0, 20], [255, 129]]),
    (np.array([0.0, 1.0, 0.5, 2.0], np.float32), 8, False, None, [[0, 128], [255, 255]]),
    (np.array([0, 4095, 2048, 100], np.uint16), 2, False, 4095.0, [[0, 128], [255, 6]]),
])
def test_image_data_types_on_the_0_255_scale(values, code, big, full_scale, expected):
    np.testing.assert_array_equal(to_intensity(_Image(values, code, big), full_scale=full_scale), expected)


def test_image_whose_bytes_do_not_make_whole_beams_is_refused():
    with pytest.raises(InputError, match="do not make 3 beams"):
        to_intensity(_Image(np.arange(4, dtype=np.uint8), 0, beams=3))


def test_pose_navigation_without_tf_needs_the_mount(small_survey, tmp_path, capsys):
    """PoseStamped names no body frame: without TF the mount is unknown, never assumed."""
    bag = _bag(small_survey, tmp_path / "p.bag", BagLayout(nav_type="pose", tilt_in_tf=False))
    code, _, err = _run(capsys, "import", bag, "-o", tmp_path / "out")
    assert code == 2 and "no transform from the vehicle's body frame to the sonar frame 'sonar'" in err
    assert "--mount" in err and not (tmp_path / "out").exists()
