"""``hullplanner --self-test`` from the source tree: the check `make package` runs on the bundle.

The bundle itself is not built here (minutes, gigabytes); these tests make sure the
self-test it runs passes on a working installation, leaves nothing behind, and turns
a broken step into one sentence and exit status 1 instead of a hang.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hullplanner_app.ui import selftest

pytestmark = pytest.mark.gui

ROOT = Path(__file__).resolve().parents[2]


def _child_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    """A fresh home, temp and working folder, so whatever the self-test writes can be seen."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("XDG_", "HULLPLANNER_", "MPL", "NUMBA_")) and k != "PYTEST_CURRENT_TEST"}
    for name in ("home", "tmp", "cwd"):
        (tmp_path / name).mkdir()
    env.update(HOME=str(tmp_path / "home"), TMPDIR=str(tmp_path / "tmp"), PYTHONPATH=str(ROOT), **extra)
    return env


def _files_under(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.package  # the whole sample meshed and planned, as `make package` runs it in the bundle: minutes
def test_self_test_passes_and_leaves_nothing_behind(tmp_path):
    env = _child_env(tmp_path)
    sample_before = {p.name: p.stat().st_mtime_ns for p in (ROOT / "resources" / "sample_survey").iterdir()}
    run = subprocess.run([sys.executable, "-m", "hullplanner_app", "--self-test"], cwd=tmp_path / "cwd", env=env,
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout + run.stderr
    lines = run.stdout.splitlines()
    for step in ("open the sample survey", "auto clean", "auto partition", "mesh", "plan", "draw the 3-D view",
                 "export the HAUV mission"):
        assert any(line.strip().startswith(step) for line in lines), (step, run.stdout)
    assert "one closed mesh" in run.stdout
    assert f"{selftest.PLAN_VIEWS} stations" in run.stdout
    assert lines[-1].startswith("Self-test passed in ")
    # nothing in the home folder (settings, caches), the temp folder or where it was started
    for name in ("home", "tmp", "cwd"):
        assert _files_under(tmp_path / name) == [], name
    assert {p.name: p.stat().st_mtime_ns for p in (ROOT / "resources" / "sample_survey").iterdir()} == sample_before


def test_no_display_and_no_xvfb_is_one_sentence(tmp_path):
    env = _child_env(tmp_path, PATH=str(Path(sys.executable).parent))  # no xvfb-run on this PATH
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    run = subprocess.run([sys.executable, "-m", "hullplanner_app", "--self-test"], cwd=tmp_path / "cwd", env=env,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1
    assert run.stderr.strip().count("\n") == 0 and "no display and no xvfb-run" in run.stderr, run.stderr
    assert "Traceback" not in run.stderr


def test_a_dialog_in_a_step_fails_the_test_with_its_text(qapp, monkeypatch):
    """A message box nobody can answer must not hang the self-test: it fails with the box's words."""
    from PySide6 import QtWidgets

    from hullplanner_app.ui.panels.cleaning_panel import CleaningPanel

    def broken_auto_clean(panel):
        QtWidgets.QMessageBox(QtWidgets.QMessageBox.Critical, "HullPlanner", "The disk is full.",
                              parent=panel.window).exec()

    monkeypatch.setattr(CleaningPanel, "apply_auto", broken_auto_clean)
    lines: list[str] = []
    with pytest.raises(selftest.SelfTestFailed, match="auto clean.*The disk is full"):
        selftest.run_self_test(report=lines.append)
    assert any(line.strip().startswith("open the sample survey") for line in lines)
    assert not any("passed" in line for line in lines)
    assert not any(isinstance(w, QtWidgets.QMainWindow) and w.isVisible() for w in qapp.topLevelWidgets())
