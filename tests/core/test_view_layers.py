"""The 3-D view's layer looks kept with a project (core/document/results.py)."""

from __future__ import annotations

from hullplanner_app.core.document.project import Project
from hullplanner_app.core.document.results import VIEW_LAYERS, store_view_layers, view_layers


def test_layer_looks_round_trip_through_a_saved_project(tmp_path):
    project = Project()
    assert view_layers(project) == {}
    looks = {"cloud": {"visible": False, "opacity": 1.0}, "final mesh": {"visible": True, "opacity": 0.4}}
    assert store_view_layers(project, looks)
    assert not store_view_layers(project, looks)  # the same looks again change nothing
    path = project.save(tmp_path / "looks.hullproj")
    assert view_layers(Project.load(path)) == looks


def test_damaged_looks_are_left_out_and_opacity_clamped():
    project = Project()
    project.results[VIEW_LAYERS] = {"meta": {"layers": {"cloud": "nonsense", "tour": {"opacity": 3},
                                                         "mesh": {"opacity": "x"}}}, "arrays": {}}
    assert view_layers(project) == {"tour": {"visible": True, "opacity": 1.0}}
