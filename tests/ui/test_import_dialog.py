"""File > Import Recording…: a ROS bag imported through the dialog, as a person does it."""

from __future__ import annotations

import os

import numpy as np
from PySide6 import QtCore

from hullplanner_app.core.survey.bag_writer import BagLayout, write_survey_bag


def _bag(small_survey, path, frames=40, **layout):
    write_survey_bag(small_survey.survey, path, BagLayout(**layout), frames=slice(0, frames))
    return path


def test_import_a_bag_through_the_dialog(qtbot, window, small_survey, tmp_path):
    bag = _bag(small_survey, tmp_path / "dive", storage="mcap", nav_period_s=1.1, nav_topic="/ins/odom")
    window.import_action.trigger()  # File > Import Recording… (Ctrl+I)
    dialog = window.import_dialog
    assert dialog.isVisible()
    dialog.recording.setFocus()
    qtbot.keyClicks(dialog.recording, str(bag))
    qtbot.keyClick(dialog.recording, QtCore.Qt.Key_Return)  # lists the topics in a worker
    qtbot.waitUntil(lambda: dialog.table.rowCount() == 4, timeout=60000)
    rows = {dialog.table.item(i, 0).text(): dialog.table.item(i, 1).text() for i in range(4)}
    assert rows["/sonar/image"] == "marine_acoustic_msgs/msg/ProjectedSonarImage"
    assert rows["/ins/odom"] == "nav_msgs/msg/Odometry"
    assert dialog.sonar_topic.currentData() == "/sonar/image" and dialog.nav_topic.currentData() == "/ins/odom"
    assert dialog.out.text() == str(tmp_path / "dive-survey")
    dialog.threshold.selectAll()
    qtbot.keyClicks(dialog.threshold, "60")
    if os.environ.get("HULLPLANNER_SHOTS"):
        dialog.grab().save(os.path.join(os.environ["HULLPLANNER_SHOTS"], "import-dialog.png"))
    qtbot.mouseClick(dialog.import_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: window.project.survey is not None and window.settled, timeout=120000)
    survey = window.project.survey
    assert survey.full_form and survey.n_frames == 40
    expected = small_survey.cloud.attributes["frame"] < 40
    strong = small_survey.cloud.attributes["intensity"] >= 60
    assert len(window.project.cloud) == int((expected & strong).sum())
    np.testing.assert_allclose(np.sort(window.project.cloud.points[:, 2]),
                               np.sort(small_survey.cloud.points[expected & strong][:, 2]), atol=1e-3)
    assert window.planner_panel.max_range.value() == round(survey.ranges_m()[-1], 2)  # the sonar that flew
    if os.environ.get("HULLPLANNER_SHOTS"):
        window.grab().save(os.path.join(os.environ["HULLPLANNER_SHOTS"], "imported-survey.png"))


def test_cancel_leaves_nothing_behind(qtbot, window, small_survey, tmp_path):
    folder = tmp_path / "recordings"
    folder.mkdir()
    bag = _bag(small_survey, folder / "dive.bag", frames=120)
    dialog = window.import_recording(str(bag))
    qtbot.waitUntil(lambda: dialog.import_button.isEnabled(), timeout=60000)
    qtbot.mouseClick(dialog.import_button, QtCore.Qt.LeftButton)
    assert dialog.cancel_button.isEnabled() and not dialog.import_button.isEnabled()
    (folder / ".dive-survey.x1y2.part").mkdir()  # what a worker killed half-way leaves (its work folder)
    qtbot.mouseClick(dialog.cancel_button, QtCore.Qt.LeftButton)
    assert "Cancelled" in dialog.status.text()
    assert sorted(p.name for p in folder.iterdir()) == ["dive.bag"]  # no survey, no half-written work folder
    assert window.project.survey is None
    dialog.reject()  # Close


def test_a_bag_without_navigation_says_so_in_the_dialog(qtbot, window, small_survey, tmp_path):
    bag = _bag(small_survey, tmp_path / "sonar-only.bag", frames=5, with_nav=False)
    dialog = window.import_recording(str(bag))
    qtbot.waitUntil(lambda: dialog.table.rowCount() > 0, timeout=60000)
    assert not dialog.import_button.isEnabled()
    assert "no navigation topic" in dialog.status.text()
    qtbot.keyClick(dialog, QtCore.Qt.Key_Escape)  # closes the dialog
    assert not dialog.isVisible()
