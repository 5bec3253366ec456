"""`hullplanner plan` on any hull model (an open stern from CAD), with the water
levels and the georeference, and `export` from the project it saves."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hullplanner_app.cli import main
from hullplanner_app.core.io.fileio import write_mesh
from tests.core.planning_fixtures import open_stern, sphere


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def open_model(tmp_path_factory):
    opened, closed = open_stern()
    path = tmp_path_factory.mktemp("cli") / "open_stern.ply"
    write_mesh(path, opened)
    return path, closed


@pytest.mark.slow
def test_plan_on_an_open_stern_keeps_the_site_and_export_reuses_it(capsys, tmp_path, open_model):
    from hullplanner_app.core.mission.mission import Mission
    from hullplanner_app.core.document.project import Project
    from hullplanner_app.core.planning.solids import Solids

    path, closed = open_model
    code, out, err = _run(capsys, "plan", path, "--method", "coverage", "--views", "4", "--redundancy", "1",
                          "--seafloor-z", "-6", "--origin", "42.36,-71.05,0.2", "--ship-heading", "300",
                          "-o", tmp_path / "m.json", "--project-out", tmp_path / "job.hullproj", "--json")
    assert code == 0, err
    figures = json.loads(out)
    assert figures["views"] == 4 and figures["georeferenced"]
    assert figures["roadmap"]["mesh_pieces"]["mirrored"] == 1  # the open hull, closed in the surface
    assert figures["site"]["surface_z_m"] == 0.2  # the origin's depth is the surface level
    mission = Mission.read(tmp_path / "m.json")
    xyz = np.array([s.position_m for s in mission.stations])
    assert not Solids(closed.vertices, closed.faces).inside(xyz).any()
    assert xyz[:, 2].max() <= 0.2 - 0.5 + 1e-9 and xyz[:, 2].min() >= -6 + 0.5 - 1e-9
    assert mission.origin.ship_heading_deg == 300.0 and mission.surface_z_m == 0.2
    project = Project.load(tmp_path / "job.hullproj")
    assert project.results["meshing"]["meta"]["origin"] == "imported"
    assert project.results["site"]["meta"]["lat_deg"] == 42.36
    code, out, err = _run(capsys, "info", tmp_path / "job.hullproj", "--json")
    info = json.loads(out)
    assert info["model"] == "Model imported from open_stern.ply." and info["site"]["ship_heading_deg"] == 300.0
    # export from the project: no --origin, no --ship-heading
    code, out, err = _run(capsys, "export", tmp_path / "job.hullproj", "--format", "csv", "-o", tmp_path / "m.csv",
                          "--json")
    assert code == 0, err and json.loads(out)["georeferenced"]
    header, first = (tmp_path / "m.csv").read_text().splitlines()[:2]
    row = dict(zip(header.split(","), first.split(",")))
    assert abs(float(row["lat"]) - 42.36) < 1e-3 and row["compass_deg"] != ""
    assert float(row["depth"]) == pytest.approx(0.2 - float(row["z"]), abs=1e-3)
    # plan on the project again: its site is the default, flags override it
    code, out, err = _run(capsys, "plan", tmp_path / "job.hullproj", "--method", "random", "--views", "2",
                          "--redundancy", "1", "--ship-heading", "10", "-o", tmp_path / "m2.json", "--json")
    assert code == 0, err
    site = json.loads(out)["site"]
    assert (site["lat_deg"], site["ship_heading_deg"], site["seafloor_z_m"]) == (42.36, 10.0, -6.0)


def test_plan_a_model_without_variance_by_an_uncertainty_rule_says_what_to_do(capsys, tmp_path):
    path = tmp_path / "hull.stl"
    write_mesh(path, sphere())
    code, out, err = _run(capsys, "plan", path, "--views", "3", "-o", tmp_path / "m.json")
    assert code == 2 and out == ""
    assert err.strip().startswith(f"{path}: has no variance, and the uncertainty rule plans by the variance")
    assert "--method coverage or random" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.json").exists()


@pytest.mark.parametrize("args, sentence", [
    (["--origin", "1,2,3", "--surface-z", "0", "--ship-heading", "0"], "they are the same fact"),
    (["--origin", "1,2"], "--origin needs --ship-heading"),
    (["--ship-heading", "20"], "--ship-heading needs --origin"),
    (["--surface-z", "0", "--seafloor-z", "-0.5"], "must lie more than 1 m below the water surface"),
])
def test_bad_site_options_are_one_sentence(capsys, tmp_path, args, sentence):
    path = tmp_path / "hull.stl"
    write_mesh(path, sphere())
    code, out, err = _run(capsys, "plan", path, "--method", "coverage", "--views", "3", "-o", tmp_path / "m.json",
                          *args)
    assert code == 2 and sentence in err and len(err.strip().splitlines()) == 1


def test_tour_keeps_above_the_seafloor(capsys, tmp_path):
    path = tmp_path / "hull.stl"
    write_mesh(path, sphere(1.0, (0, 0, -5)))
    stations = tmp_path / "s.csv"
    stations.write_text("x,y,z\n3,0,-5\n0,3,-9\n")
    code, out, err = _run(capsys, "tour", path, stations, "--surface-z", "-1", "--seafloor-z", "-8")
    assert code == 2 and "below the seafloor (z = -8 m)" in err
