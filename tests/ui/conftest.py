"""GUI tests run under Xvfb (pytest-xvfb) with a real 3-D view."""

from __future__ import annotations

from pathlib import Path

import pytest

SAMPLE = Path(__file__).resolve().parents[2] / "resources" / "sample_survey" / "survey.json"


@pytest.fixture(autouse=True)
def isolated_settings(tmp_path, monkeypatch):
    monkeypatch.setenv("HULLPLANNER_SETTINGS_DIR", str(tmp_path / "settings"))


@pytest.fixture(autouse=True)
def no_unexpected_dialogs(monkeypatch):
    """A modal box nobody answers would hang the run: fail instead. Tests that
    expect a dialog patch it again."""
    from PySide6 import QtWidgets

    def unexpected(*args, **kwargs):
        raise AssertionError(f"unexpected dialog: {args[1:3]}")

    for name in ("critical", "warning", "question", "information", "about"):
        monkeypatch.setattr(QtWidgets.QMessageBox, name, unexpected)


@pytest.fixture
def window(qtbot):
    from hullplanner_app.ui.main_window import MainWindow

    win = MainWindow()
    win.show()
    qtbot.waitExposed(win)
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    yield win
    win.project.dirty = False  # no save prompt while the test tears down
    win.close()


def open_and_wait(qtbot, window, path):
    window.open_path(path)
    qtbot.waitUntil(lambda: window.settled, timeout=60000)


@pytest.fixture(autouse=True)
def import_dialog_takes_its_defaults(monkeypatch):
    """Opening a cloud or mesh file asks its units and axes; unless a test answers the
    dialog itself, it takes the defaults (what Enter does), so no modal dialog waits."""

    from hullplanner_app.ui.widgets.interchange import ImportDialog

    def press_ok(self):
        self.accept()
        return self.result()

    monkeypatch.setattr(ImportDialog, "exec", press_ok)


def simplified_stern(triangles: int):
    """The Nantucket stern's true surface, simplified to about ``triangles`` triangles
    (a small final mesh for the GUI tests)."""
    import numpy as np
    import open3d as o3d

    from hullplanner_app.core.base.geometry import TriangleMesh
    from hullplanner_app.core.survey.stern import build_stern

    stern = build_stern("nantucket")
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(stern.vertices),
                                  o3d.utility.Vector3iVector(stern.faces.astype(np.int32)))
    m = m.simplify_quadric_decimation(triangles)
    return TriangleMesh(np.asarray(m.vertices), np.asarray(m.triangles))


def report_gui_stalls(terminalreporter) -> None:
    """The longest GUI stall of each test that watched the event loop (test_jobs.py's
    ``watch``: jobs run at the sample's scale through the window's buttons), reported,
    not asserted (benchmarks/bench_gui.py measures them at preset scale). Called by
    tests/conftest.py's terminal summary: under pytest-xdist the controller never loads
    this file."""
    rows = []
    for reports in terminalreporter.stats.values():
        for report in reports:
            if getattr(report, "when", None) != "teardown":
                continue
            for name, value in getattr(report, "user_properties", ()):
                if name == "gui_stall":
                    rows.append((report.nodeid.split("::")[-1], value))
    if rows:
        terminalreporter.section("GUI stalls while the jobs ran (ui/watchdog.StallWatch, 10 ms ticks)")
        for test, v in sorted(rows):
            terminalreporter.line(f"{test}: longest stall {v['longest_ms']:.0f} ms (GUI thread's own CPU in it "
                                  f"{v['gui_cpu_ms']:.0f} ms), {v['over_100ms']} over 100 ms, {v['ticks']} ticks")
