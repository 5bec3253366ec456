"""Autosave keeps the last N versions; a HullPlanner that did not close properly is offered for recovery."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hullplanner_app.core.document import autosave
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.document.project import Project


def _project(n=100):
    project = Project("stern job")
    project.set_cloud(PointCloud(np.random.default_rng(1).normal(size=(n, 3))))
    return project


def test_autosave_keeps_the_last_versions_and_a_clean_exit_leaves_nothing(tmp_path):
    session = autosave.AutosaveSession(tmp_path, keep=3)
    project = _project()
    for i in range(5):
        project.set_layer("keep", [i], False, "crop")
        session.save(project)
    versions = sorted(p.name for p in session.folder.glob("autosave-*"))
    assert versions == ["autosave-000003.hullproj", "autosave-000004.hullproj", "autosave-000005.hullproj"]
    assert autosave.recoverable(tmp_path) == []  # this HullPlanner is still running
    assert project.dirty and project.path is None  # an autosave is not a save
    session.close()
    assert list(tmp_path.iterdir()) == []


def test_the_snapshot_is_the_project_as_it_was_when_taken(tmp_path):
    session = autosave.AutosaveSession(tmp_path)
    project = _project()
    snapshot, info = session.snapshot(project)
    project.set_layer("keep", np.arange(50), False, "crop")  # the operator goes on while the write runs
    path = session.write(snapshot, info)
    assert Project.load(path).layers["keep"].all()
    session.close()


CHILD = textwrap.dedent("""
    import os, sys
    import numpy as np
    from hullplanner_app.core.document import autosave
    from hullplanner_app.core.base.geometry import PointCloud
    from hullplanner_app.core.document.project import Project
    project = Project("crashed job")
    project.path = None
    project.set_cloud(PointCloud(np.zeros((40, 3))))
    session = autosave.AutosaveSession(sys.argv[1], keep=2)
    for i in range(3):
        project.set_layer("keep", [i], False, "crop", f"crop {i}")
        session.save(project)
    os._exit(0)  # dies without closing the session, as a crash would
""")


def test_a_crashed_session_is_offered_with_its_newest_version(tmp_path):
    subprocess.run([sys.executable, "-c", CHILD, str(tmp_path)], check=True, timeout=120)
    found = autosave.recoverable(tmp_path)
    assert len(found) == 1 and found[0].name == "crashed job" and len(found[0].versions) == 2
    assert "crashed job" in found[0].describe()
    project = autosave.recover(found[0])
    assert int((~project.layers["keep"]).sum()) == 3 and len(project.history.edits) == 3
    assert project.dirty and project.path is None
    autosave.discard(found[0])
    assert autosave.recoverable(tmp_path) == []


def test_recovery_falls_back_to_an_older_version_when_the_newest_is_damaged(tmp_path):
    subprocess.run([sys.executable, "-c", CHILD, str(tmp_path)], check=True, timeout=120)
    item = autosave.recoverable(tmp_path)[0]
    item.versions[0].write_bytes(b"not a zip")
    project = autosave.recover(item)
    assert int((~project.layers["keep"]).sum()) == 2
    for v in item.versions:
        v.write_bytes(b"garbage")
    with pytest.raises(InputError, match="none of its 2 autosaved versions can be read"):
        autosave.recover(item)
