"""Navigation drift correction: the passes of a drifting survey line up again."""

from __future__ import annotations

import numpy as np
import pytest

from hullplanner_app.core.base.errors import Cancelled, InputError
from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.base.mesh_quality import distance_to
from hullplanner_app.core.survey.navigation import ALIGN_LABEL, DriftSettings, correct_drift, drift_corrected_points
from hullplanner_app.core.document.project import Project


@pytest.fixture(scope="module")
def drifting_survey():
    """The Nantucket preset survey (default drift), at its full frame density."""
    from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, simulate
    from hullplanner_app.core.survey.stern import build_stern

    return simulate(build_stern("nantucket"), pattern=PRESET_PATTERNS["nantucket"], seed=1)


def _surface(sim):
    cloud = sim.cloud
    return cloud.attributes["truth"] < 200


@pytest.fixture(scope="module")
def aligned(drifting_survey):
    """The drifting survey aligned once, as drift_corrected_points (the Align step,
    `clean`) aligns it: estimated on the surface points, applied to every point.
    The alignment is the slow part, so the tests below share it."""
    cloud, surface = drifting_survey.cloud, _surface(drifting_survey)
    frame, sensor = cloud.attributes["frame"], cloud.attributes["sensor"]
    correction = correct_drift(cloud.points[surface], frame[surface], sensor[surface], DriftSettings())
    return correction.apply(cloud.points, frame, sensor), correction.figures, correction


def test_alignment_brings_points_back_to_the_hull(drifting_survey, aligned):
    sim = drifting_survey
    surface = _surface(sim)
    cloud = sim.cloud
    moved, figures, correction = aligned
    before = distance_to(sim.ground_truth, cloud.points[surface]).mean()
    after = distance_to(sim.ground_truth, moved[surface]).mean()
    assert after < 0.95 * before, (before, after, figures)
    assert figures["pair_rms_after_m"] < figures["pair_rms_before_m"]
    # the estimated shift follows the true drift of the frames
    frames = np.unique(cloud.attributes["frame"][surface])
    survey = sim.survey
    true_shift = survey.true_pose[frames, :3] - survey.nav_pose[frames, :3]
    assert np.array_equal(correction.frames, frames)
    assert np.corrcoef(true_shift[:, 0], correction.shift_m[:, 0])[0, 1] > 0.5


def test_a_cloud_without_frames_is_refused_in_one_sentence():
    cloud = PointCloud(np.random.default_rng(0).normal(size=(500, 3)))
    with pytest.raises(InputError, match="no per-point frame or sensor"):
        drift_corrected_points(cloud)


def test_a_sparse_survey_is_not_aligned(small_survey):
    cloud = small_survey.cloud
    with pytest.raises(InputError, match="frames are 0.6. m apart"):
        drift_corrected_points(cloud)


def test_cancel_stops_the_alignment(drifting_survey):
    cloud = drifting_survey.cloud
    with pytest.raises(Cancelled):
        correct_drift(cloud.points, cloud.attributes["frame"], cloud.attributes["sensor"], cancel=lambda: True)


def test_alignment_is_an_edit_that_undoes_and_survives_saving(drifting_survey, aligned, tmp_path):
    project = Project("drift")
    project.set_cloud(PointCloud(drifting_survey.cloud.points.copy(), dict(drifting_survey.cloud.attributes)))
    original = project.cloud.points.copy()
    moved, figures, _ = aligned
    edit = project.replace_layer("points", moved, "align", ALIGN_LABEL, figures)
    assert edit is not None and edit.label == ALIGN_LABEL
    assert np.allclose(project.cloud.points, moved) and np.allclose(project.kept_cloud().points, moved)
    path = project.save(tmp_path / "aligned.hullproj")
    again = Project.load(path)
    assert np.allclose(again.cloud.points, moved)
    again.undo()
    assert np.allclose(again.cloud.points, original)
    again.redo()
    assert np.allclose(again.cloud.points, moved)
