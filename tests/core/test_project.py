"""The project document: edits with undo and redo, save and load, refusal of bad files."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh
from hullplanner_app.core.document.project import MANIFEST, PROJECT_VERSION, Project


@pytest.fixture
def project(small_survey_folder):
    return Project.from_survey_folder(small_survey_folder)


def test_survey_folder_becomes_a_project(project, small_survey):
    assert len(project.cloud) == len(small_survey.cloud)
    assert project.survey.n_frames == small_survey.survey.n_frames
    assert project.ground_truth.n_triangles == small_survey.ground_truth.n_triangles
    assert project.layers["keep"].all() and (project.layers["component"] == -1).all()
    assert project.cloud.truth_names[0] == "hull"
    assert not project.dirty  # nothing to lose yet


def test_edits_undo_and_redo(project):
    n = len(project.cloud)
    first = project.set_layer("keep", np.arange(10), False, "crop", "removed 10 points")
    assert first is not None and project.layers["keep"].sum() == n - 10
    project.set_layer("keep", np.arange(5, 20), False, "crop")
    assert project.layers["keep"].sum() == n - 20
    assert project.set_layer("keep", np.arange(5), False, "crop") is None  # changes nothing: no history entry
    assert len(project.history.edits) == 2
    project.undo()
    assert project.layers["keep"].sum() == n - 10
    project.undo()
    assert project.layers["keep"].all()
    assert project.undo() is None
    project.redo()
    assert project.layers["keep"].sum() == n - 10
    # a new edit after an undo drops the redo branch
    project.set_layer("component", np.arange(100), 2, "label")
    assert not project.history.can_redo and len(project.history.edits) == 2


def test_save_and_load_round_trip_keeps_everything(project, tmp_path):
    project.set_layer("keep", np.arange(0, 50), False, "crop", "first crop", {"box": [0, 1, 0, 1, 0, 1]})
    project.set_layer("component", np.arange(100, 400), 3, "label", "rudder")
    project.undo()  # history with a redo step
    project.meshes["hull"] = TriangleMesh(np.eye(3), [[0, 1, 2]], face_attributes={"component": np.array([0])})
    project.results["uncertainty"] = {"meta": {"w_space": 1.0}, "arrays": {"variance": np.linspace(0, 1, 7)}}
    path = project.save(tmp_path / "job")
    assert path.name == "job.hullproj" and not project.dirty
    back = Project.load(path)
    np.testing.assert_array_equal(back.cloud.points, project.cloud.points)
    for key, value in project.cloud.attributes.items():
        np.testing.assert_array_equal(back.cloud.attributes[key], value)
        assert back.cloud.attributes[key].dtype == value.dtype
    np.testing.assert_array_equal(back.layers["keep"], project.layers["keep"])
    np.testing.assert_array_equal(back.layers["component"], project.layers["component"])
    assert back.history.position == 1 and len(back.history.edits) == 2
    assert back.history.edits[0].params == {"box": [0, 1, 0, 1, 0, 1]}
    back.redo()  # the saved redo step still works
    assert (back.layers["component"][100:400] == 3).all()
    np.testing.assert_array_equal(back.survey.intensity, project.survey.intensity)
    np.testing.assert_array_equal(back.meshes["hull"].faces, [[0, 1, 2]])
    np.testing.assert_array_equal(back.results["uncertainty"]["arrays"]["variance"], np.linspace(0, 1, 7))
    assert back.ground_truth.n_triangles == project.ground_truth.n_triangles
    assert [c.name for c in back.components] == ["hull", "shaft", "propeller", "rudder"]


def _small_project(tmp_path):
    p = Project("tiny")
    p.set_cloud(PointCloud(np.random.default_rng(0).normal(size=(50, 3)), {"intensity": np.arange(50, dtype=np.uint8)}))
    return p, p.save(tmp_path / "tiny.hullproj")


def _rewrite(path, change):
    with zipfile.ZipFile(path) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    manifest = json.loads(entries[MANIFEST])
    change(manifest, entries)
    entries[MANIFEST] = json.dumps(manifest).encode()
    with zipfile.ZipFile(path, "w") as z:
        for name, data in entries.items():
            z.writestr(name, data)


def test_newer_project_is_refused_with_a_clear_message(tmp_path):
    _, path = _small_project(tmp_path)
    _rewrite(path, lambda m, e: m.update(version=PROJECT_VERSION + 1))
    with pytest.raises(InputError, match="newer HullPlanner") as err:
        Project.load(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize("damage, message", [
    (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "not a HullPlanner project|damaged"),
    (lambda p: p.write_bytes(b"\x00garbage" * 100), "not a HullPlanner project"),
    (lambda p: p.write_text("{}"), "not a HullPlanner project"),
])
def test_damaged_project_is_refused(tmp_path, damage, message):
    _, path = _small_project(tmp_path)
    damage(path)
    with pytest.raises(InputError, match=message):
        Project.load(path)


def test_corrupted_array_is_refused(tmp_path):
    _, path = _small_project(tmp_path)

    def corrupt(manifest, entries):
        entries["cloud/points.npy"] = entries["cloud/points.npy"][:60]

    _rewrite(path, corrupt)
    with pytest.raises(InputError, match="damaged"):
        Project.load(path)


def test_manifest_pointing_outside_the_archive_is_refused(tmp_path):
    _, path = _small_project(tmp_path)
    _rewrite(path, lambda m, e: m["cloud"].update(points="../../etc/passwd"))
    with pytest.raises(InputError, match="outside the project"):
        Project.load(path)


def test_pickled_arrays_are_never_loaded(tmp_path):
    import io

    _, path = _small_project(tmp_path)

    def plant(manifest, entries):
        buf = io.BytesIO()
        np.save(buf, np.array([{"evil": 1}], dtype=object), allow_pickle=True)
        entries["cloud/points.npy"] = buf.getvalue()

    _rewrite(path, plant)
    with pytest.raises(InputError, match="holds Python objects in cloud/points.npy, which are never loaded"):
        Project.load(path)


def test_failed_save_leaves_the_previous_file_intact(tmp_path, monkeypatch):
    project, path = _small_project(tmp_path)
    before = path.read_bytes()
    project.set_layer("keep", np.arange(10), False, "crop")

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np.lib.format, "write_array", boom)
    with pytest.raises(RuntimeError):
        project.save(path)
    assert path.read_bytes() == before
    assert not list(tmp_path.glob("*.part"))
    assert project.dirty  # the edit is still unsaved


def test_killing_the_writer_mid_save_leaves_the_previous_project(tmp_path):
    """A project being saved is killed (SIGKILL) part-way: the file on disk is still
    the previous, complete version."""
    import signal
    import subprocess
    import sys
    import textwrap
    import time

    target = tmp_path / "job.hullproj"
    first = Project("first")
    first.set_cloud(PointCloud(np.zeros((10, 3))))
    first.save(target)
    before = target.read_bytes()
    script = textwrap.dedent(f"""
        import numpy as np, sys
        from hullplanner_app.core.base.geometry import PointCloud
        from hullplanner_app.core.document.project import Project
        p = Project("second")
        p.set_cloud(PointCloud(np.random.default_rng(0).normal(size=(3_000_000, 3))))
        print("saving", flush=True)
        while True:
            p.save({str(target)!r})
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "saving"
    # kill it while a temporary file is being written beside the project
    deadline = time.time() + 60
    while time.time() < deadline and not list(tmp_path.glob(".job.hullproj.*.part")):
        time.sleep(0.005)
    assert list(tmp_path.glob(".job.hullproj.*.part")), "the writer never started a temporary file"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    loaded = Project.load(target)  # complete, whichever version it is
    if target.read_bytes() == before:
        assert loaded.name == "first"
    else:  # the kill came after a rename: then it is the whole second version
        assert loaded.name == "second" and len(loaded.cloud) == 3_000_000
