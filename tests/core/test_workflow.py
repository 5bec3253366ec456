"""Where the job stands: each step done, stale, ready or waiting, and staleness follows the data."""

from __future__ import annotations

import numpy as np
import pytest

from hullplanner_app.core.document import workflow
from hullplanner_app.core.document import results
from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh
from hullplanner_app.core.document.project import Project


def _states(project):
    return {s.step: s.status for s in workflow.step_states(project)}


def _tetra(scale=1.0):
    v = scale * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    return TriangleMesh(v, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))


@pytest.fixture
def labelled():
    project = Project("job")
    rng = np.random.default_rng(0)
    project.set_cloud(PointCloud(rng.normal(size=(200, 3))))
    project.set_layer("keep", np.arange(10), False, "crop", "Crop 10 points")
    project.set_layer("component", np.arange(200), 0, "label", "All hull")
    return project


def test_an_empty_project_waits_for_a_survey():
    states = _states(Project())
    assert states["survey"] == "ready"
    assert all(states[s] == "waiting" for s in ("clean", "components", "mesh", "uncertainty", "plan", "export"))
    # the marks the step bar and the tabs show: one per state, none that reads as a name cut off ("Mesh …")
    marks = {s.status: s.symbol for s in workflow.step_states(Project())}
    assert marks == {"ready": "•", "waiting": "○"}


def test_a_loaded_survey_is_ready_for_cleaning_and_meshing_waits_for_labels():
    project = Project()
    project.set_cloud(PointCloud(np.zeros((5, 3))))
    states = _states(project)
    assert states["survey"] == "done" and states["clean"] == "ready" and states["components"] == "ready"
    assert states["mesh"] == "waiting"


def test_cropping_after_meshing_makes_the_mesh_and_everything_after_it_stale(labelled):
    project = labelled
    assert _states(project)["mesh"] == "ready"
    results.store_meshing(project, _tetra(), {"hull": _tetra()}, {}, {"final": {}},
                           results.inputs_for(project, results.MESHING))
    project.results[results.UNCERTAINTY] = {
        "meta": {"inputs": results.inputs_for(project, results.UNCERTAINTY)},
        "arrays": {"variance": np.ones(4)}}
    results.store_plan(project, {"stations": [1]}, {}, {}, {}, results.inputs_for(project, results.PLAN))
    results.record_export(project, "/tmp/m.json", "hauv")
    assert [s.status for s in workflow.step_states(project)] == ["done"] * 7

    project.set_layer("keep", np.arange(10, 20), False, "crop", "Crop 10 more")
    states = _states(project)
    assert states["clean"] == "done"
    assert states["mesh"] == "stale" and states["uncertainty"] == "stale"
    assert states["plan"] == "stale" and states["export"] == "stale"  # built on a stale mesh
    assert "component: hull" in project.meshes  # kept and shown, not deleted

    project.undo()  # back to the data the mesh was made from
    assert [s.status for s in workflow.step_states(project)] == ["done"] * 7


def test_a_new_variance_makes_the_plan_stale_and_an_edited_plan_needs_a_new_export(labelled):
    project = labelled
    results.store_meshing(project, _tetra(), {}, {}, {}, results.inputs_for(project, results.MESHING))
    results.store_plan(project, {"stations": [1]}, {}, {}, {}, results.inputs_for(project, results.PLAN))
    results.record_export(project, "/tmp/m.json", "hauv")
    assert _states(project)["export"] == "done"
    project.replace_result_meta(results.PLAN, dict(project.results["plan"]["meta"], mission={"stations": [1, 2]}),
                                "plan", "Added a station")
    states = _states(project)
    assert states["plan"] == "done" and states["export"] == "stale"
    project.results[results.UNCERTAINTY] = {"meta": {}, "arrays": {"variance": np.ones(4)}}
    assert _states(project)["plan"] == "stale"


def test_a_new_mesh_replaces_the_component_meshes_and_states_survive_save_and_load(labelled, tmp_path):
    project = labelled
    project.meshes["component: rudder"] = _tetra()
    results.store_meshing(project, _tetra(2.0), {"hull": _tetra()}, {"depth": 8}, {},
                           results.inputs_for(project, results.MESHING))
    assert sorted(project.meshes) == ["component: hull", "final mesh"]
    project.save(tmp_path / "job.hullproj")
    again = Project.load(tmp_path / "job.hullproj")
    assert _states(again)["mesh"] == "done"
    again.set_layer("component", np.arange(5), 1, "label", "Five to shaft")
    assert _states(again)["mesh"] == "stale"


def test_fingerprints_follow_values_not_objects():
    a = np.arange(12.0).reshape(4, 3)
    assert results.fingerprint(a) == results.fingerprint(a.copy())
    b = a.copy()
    b[0, 0] = 0.5
    assert results.fingerprint(a) != results.fingerprint(b)
    assert results.fingerprint(a.astype(np.float32)) != results.fingerprint(a)
