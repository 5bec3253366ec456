"""The job's site (water surface, seafloor, georeference) and an imported model as
the project's model: where they are kept, what they bound, and what reads them."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hullplanner_app.core.document import workflow
from hullplanner_app.core.document import results
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.mission.mission import Mission, read_mission
from hullplanner_app.core.planning.planner import PlanSettings
from hullplanner_app.core.document.project import Project
from hullplanner_app.core.survey.site import Site, bow_heading_deg
from hullplanner_app.core.document.results import site_of, store_site
from tests.core.planning_fixtures import sphere


def test_site_levels_georeference_and_depth():
    site = Site(surface_z_m=2.0, seafloor_z_m=-10.0, lat_deg=42.36, lon_deg=-71.05, ship_heading_deg=400.0)
    origin = site.origin()
    assert origin.depth_m == 2.0 and origin.ship_heading_deg == pytest.approx(40.0)  # the origin is 2 m down
    assert site.depth_m(-3.0) == 5.0
    assert Site.from_dict(json.loads(json.dumps(site.to_dict()))) == site
    assert Site().origin() is None and "not georeferenced" in Site().describe()
    with pytest.raises(InputError, match="more than 1 m below"):
        Site(surface_z_m=0.0, seafloor_z_m=-0.5)
    with pytest.raises(InputError, match="both the origin latitude and longitude"):
        Site(lat_deg=10.0)
    with pytest.raises(InputError, match="latitude"):
        Site(lat_deg=95.0, lon_deg=0.0)
    # bearings from the bow: +y is 0, +x (starboard) is 90, -x (port) 270
    assert np.allclose(bow_heading_deg([math.pi / 2, 0.0, math.pi]), [0.0, 90.0, 270.0])


def test_plan_settings_take_the_levels_and_read_the_old_name():
    s = PlanSettings.from_dict({"rule": "coverage", "n_views": 3, "water_surface_z_m": -1.0})
    assert s.surface_z_m == -1.0 and s.roadmap_settings().water_surface_z_m == -1.0
    assert PlanSettings(rule="coverage", n_views=3, seafloor_z_m=-9.0).roadmap_settings().seafloor_z_m == -9.0
    with pytest.raises(InputError, match="seafloor"):
        PlanSettings(rule="coverage", n_views=3, surface_z_m=0.0, seafloor_z_m=0.5)


def test_surface_and_seafloor_bound_the_views_and_the_free_space():
    from hullplanner_app.core.planning.paths import ClearanceChecker
    from hullplanner_app.core.planning.roadmap import build_roadmap

    mesh = sphere(1.0, (0.0, 0.0, -5.0), 8)
    settings = PlanSettings(rule="coverage", n_views=3, surface_z_m=-2.0, seafloor_z_m=-8.0, redundancy=2)
    road = build_roadmap(mesh, settings.view_model(), settings.roadmap_settings())
    z = road.views[:, 2]
    assert len(z) > 10
    assert z.max() <= -2.5 + 1e-9 and z.min() >= -7.5 - 1e-9  # half a metre from each
    assert z.max() > -3.5  # the surface, not the mesh, is what stops them above
    checker = ClearanceChecker(mesh, 1.0, surface_z_m=-2.0, seafloor_z_m=-8.0)
    assert checker.why_not_free([0.0, 3.0, -1.0]) == "is above the water surface (z = -2 m)"
    assert checker.why_not_free([0.0, 3.0, -8.5]) == "is below the seafloor (z = -8 m)"
    assert checker.why_not_free([0.0, 3.0, -5.0]) is None


def _cloud_project() -> Project:
    rng = np.random.default_rng(0)
    project = Project("job")
    project.set_cloud(PointCloud(rng.normal(size=(200, 3)) + [0, 0, -5]))
    return project


def test_an_imported_model_is_the_model_and_does_not_go_stale_on_a_crop():
    project = _cloud_project()
    results.store_imported_model(project, sphere(), "/data/hull.stl")
    states = {s.step: s for s in workflow.step_states(project)}
    assert states["mesh"].status == "done" and states["mesh"].detail == "Model imported from hull.stl."
    assert states["uncertainty"].status == "ready"  # with a cloud as well, the GP runs on it
    project.set_layer("keep", np.arange(50), False, "crop")
    assert {s.step: s for s in workflow.step_states(project)}["mesh"].status == "done"
    # meshing the survey later replaces it and says so
    results.store_meshing(project, sphere(2.0), {}, {}, {"final": {}}, results.inputs_for(project, results.MESHING))
    assert results.model_origin(project)["origin"] == "meshed"
    assert "Meshed from 150 kept points" in {s.step: s for s in workflow.step_states(project)}["mesh"].detail
    # a model without a survey: the uncertainty waits, and says why in one sentence
    alone = Project("model")
    results.store_imported_model(alone, sphere(), "hull.obj")
    states = {s.step: s for s in workflow.step_states(alone)}
    assert states["uncertainty"].detail == workflow.NO_SURVEY_SENTENCE and states["plan"].status == "ready"


def _planned(tmp_path, **site) -> Project:
    from hullplanner_app.core.planning.tour import Tour

    project = Project("job")
    results.store_imported_model(project, sphere(), "hull.stl")
    stations = np.array([[3.0, 0.0, -4.0], [0.0, 3.0, -4.5], [-3.0, 0.0, -4.0]])
    legs = [np.stack([stations[i], stations[(i + 1) % 3]]) for i in range(3)]
    tour = Tour(stations, np.arange(3), legs, np.array([np.linalg.norm(leg[1] - leg[0]) for leg in legs]), [], [], 1, True, {})
    mission = Mission.from_tour(tour, [math.pi, -math.pi / 2, 0.0])
    if site:
        store_site(project, Site(**site))
    results.store_plan(project, mission.to_dict(), {}, {}, {}, results.inputs_for(project, results.PLAN))
    return project


def test_a_project_exports_with_its_stored_origin(tmp_path):
    project = _planned(tmp_path, surface_z_m=1.0, lat_deg=10.0, lon_deg=20.0, ship_heading_deg=90.0)
    path = project.save(tmp_path / "job.hullproj")
    mission = read_mission(path)  # the plan lives under results["plan"]
    assert mission.origin.lat_deg == 10.0 and mission.origin.depth_m == 1.0 and mission.surface_z_m == 1.0
    # station 0 looks toward -x (port); the bow points east, so port is north
    assert mission.compass_headings_deg()[0] == pytest.approx(0.0)
    doc = mission.to_dict()
    assert doc["items"][0]["depth_m"] == pytest.approx(5.0) and doc["items"][0]["bow_heading_deg"] == 270.0
    # a new georeference makes the exported files out of date
    results.record_export(project, tmp_path / "m.csv", "csv")
    assert {s.step: s for s in workflow.step_states(project)}["export"].status == "done"
    store_site(project, Site(surface_z_m=1.0, lat_deg=10.5, lon_deg=20.0, ship_heading_deg=90.0))
    assert {s.step: s for s in workflow.step_states(project)}["export"].status == "stale"


def test_water_levels_other_than_the_plans_make_it_stale(tmp_path):
    project = _planned(tmp_path)
    assert {s.step: s for s in workflow.step_states(project)}["plan"].status == "done"
    store_site(project, site_of(project))  # the defaults, written down: nothing changes
    assert {s.step: s for s in workflow.step_states(project)}["plan"].status == "done"
    store_site(project, Site(surface_z_m=-1.0))
    assert {s.step: s for s in workflow.step_states(project)}["plan"].status == "stale"


def test_an_edited_unchecked_plan_is_not_exported(tmp_path):
    project = _planned(tmp_path)
    meta = dict(project.results["plan"]["meta"], unchecked_legs=[[0, 1]])
    project.replace_result_meta("plan", meta, "plan", "edit")
    with pytest.raises(InputError, match="re-solve the tour"):
        read_mission(project.save(tmp_path / "edited.hullproj"))


def test_csv_and_report_give_depth_from_the_surface_and_headings_from_the_bow(tmp_path):
    from hullplanner_app.core.mission.export import csv_text, read_csv, route
    from hullplanner_app.core.mission.report import report_html

    project = _planned(tmp_path, surface_z_m=2.0)
    mission = read_mission(project.save(tmp_path / "job.hullproj"))
    (tmp_path / "m.csv").write_text(csv_text(mission))
    rows = read_csv(tmp_path / "m.csv")
    assert rows[0]["depth"] == pytest.approx(6.0) and rows[0]["bow_heading_deg"] == pytest.approx(270.0)
    assert rows[0]["compass_deg"] is None  # not georeferenced
    text = report_html(mission)
    assert "heading (° clockwise from the bow)" in text and "depth (m)" in text and "z (m)" not in text
    assert route(mission)[0].heading_label_deg == pytest.approx(270.0)


def test_waypoint_edits_keep_the_water_levels():
    from hullplanner_app.core.planning.plan_edit import add_station, delete_station

    mission = Mission.from_dict(_planned(None).results["plan"]["meta"]["mission"])
    mission = Mission.from_dict(dict(mission.to_dict(), hull_frame=dict(mission.to_dict()["hull_frame"],
                                                                      waterline_z_m=1.5, seafloor_z_m=-9.0)))
    assert (mission.surface_z_m, mission.seafloor_z_m) == (1.5, -9.0)
    edited, _ = delete_station(mission, 1)
    assert (edited.surface_z_m, edited.seafloor_z_m) == (1.5, -9.0)
    added, _, _ = add_station(edited, np.array([0.0, -3.0, -4.0]), 0.0)
    assert added.to_dict()["hull_frame"]["waterline_z_m"] == 1.5
