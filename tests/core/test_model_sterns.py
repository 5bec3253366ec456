"""The CAD-like test sterns: each file has the defect it claims and the app reads it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from hullplanner_app.cli import main
from hullplanner_app.core.io.fileio import read_any, read_mesh
from hullplanner_app.core.survey.model_sterns import (BLADE_BASE, MODELS, RUDDER_GAP_M, build_model, build_open_stern,
                                               write_models)
from hullplanner_app.core.survey.stern import HULL, RUDDER


def _edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges and how many faces hold each."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0, return_counts=True)


def _pieces(faces: np.ndarray, n_vertices: int) -> int:
    rows = np.repeat(np.arange(len(faces)), 3)
    inc = sp.coo_matrix((np.ones(len(rows)), (rows, faces.ravel())), shape=(len(faces), n_vertices)).tocsr()
    return connected_components(inc @ inc.T, directed=False)[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("models")
    assert main(["models", "--out", str(out), "--json"]) == 0
    return {name: out / spec.file for name, spec in MODELS.items()}


def test_open_stern_is_open_only_at_the_waterline_and_the_forward_cut():
    mesh = build_model("open-stern")
    lo, hi = mesh.bounds()
    np.testing.assert_allclose(hi - lo, (5.5, 7.4, 2.7), atol=0.05)  # x forward: length, beam, depth
    edges, count = _edges(mesh.faces)
    assert count.max() == 2
    ends = mesh.vertices[edges[count == 1]]  # (E, 2, 3)
    at_waterline = np.abs(ends[..., 2]).max(1) < 1e-9
    at_cut = np.abs(ends[..., 0] - hi[0]).max(1) < 1e-9
    assert at_waterline.sum() > 100 and at_cut.sum() > 100
    assert (at_waterline | at_cut).all()  # no other holes
    assert hi[2] <= 1e-9  # nothing above the waterline: no deck
    # the boundary is the hull's: every other part is closed
    comp = mesh.face_attributes["component"]
    for c in np.unique(comp[comp != HULL]):
        _, n = _edges(mesh.faces[comp == c])
        assert (n == 2).all()


def test_the_model_is_x_forward_with_the_rudder_aft():
    mesh = build_model("open-stern")
    comp = mesh.face_attributes["component"]
    rudder = mesh.vertices[np.unique(mesh.faces[comp == RUDDER])]
    lo, hi = mesh.bounds()
    assert rudder[:, 0].max() < lo[0] + 0.25 * (hi[0] - lo[0])
    app = build_model("open-stern", frame="app")
    alo, ahi = app.bounds()
    np.testing.assert_allclose(ahi - alo, (7.4, 5.5, 2.7), atol=0.05)


def _rudder_clearance(mesh) -> float:
    """Vertical gap from the rudder's top to the hull above it (negative: it cuts into the hull)."""
    import open3d as o3d

    comp = mesh.face_attributes["component"]
    hull = mesh.faces[comp == HULL]
    top = mesh.vertices[np.unique(mesh.faces[comp == RUDDER])]
    top = top[top[:, 2] > top[:, 2].max() - 1e-6]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(hull.astype(np.uint32)))
    rays = np.hstack([top - [0, 0, 1.0], np.tile([0, 0, 1.0], (len(top), 1))]).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy() - 1.0
    return float(np.min(hit))


def test_rudder_has_a_gap_or_touches_the_hull():
    assert _rudder_clearance(build_open_stern()) == pytest.approx(RUDDER_GAP_M, abs=0.02)
    assert _rudder_clearance(build_open_stern(rudder_touches=True)) <= 0.0


def test_separate_blades_are_separate_pieces_cutting_into_the_hub(files):
    mesh = read_mesh(files["separate-blades"])  # an STL: no labels, only geometry
    # hull, boss, shaft, hub, four blades, rudder
    assert _pieces(mesh.faces, len(mesh.vertices)) == 9
    labelled = build_model("separate-blades")
    names = labelled.component_names
    assert {names[BLADE_BASE + k] for k in range(4)} == {"blade 1", "blade 2", "blade 3", "blade 4"}
    # each blade's root lies inside the hub (they intersect, not merely touch)
    comp = labelled.face_attributes["component"]
    hub = labelled.vertices[np.unique(labelled.faces[comp == 2])]
    axis = hub.mean(0)
    for k in range(4):
        blade = labelled.vertices[np.unique(labelled.faces[comp == BLADE_BASE + k])]
        radial = np.linalg.norm((blade - axis)[:, [1, 2]], axis=1)
        hub_r = np.linalg.norm((hub - axis)[:, [1, 2]], axis=1).max()
        assert radial.min() < hub_r


def test_mm_file_reads_in_thousands_and_in_metres_with_units(files):
    raw = read_mesh(files["open-stern-mm"])
    lo, hi = raw.bounds()
    assert 5000 < (hi - lo).max() < 8000
    metres = read_mesh(files["open-stern-mm"], units="mm")
    lo, hi = metres.bounds()
    np.testing.assert_allclose(hi - lo, (5.5, 7.4, 2.7), atol=0.05)


def test_non_manifold_file_has_the_defects(files):
    mesh = read_mesh(files["non-manifold"])
    f, v = mesh.faces, mesh.vertices
    _, count = _edges(f)
    assert count.max() >= 3  # three faces on one edge
    _, first = np.unique(v, axis=0, return_index=True)
    assert len(first) < len(v)  # duplicated vertices
    area = mesh.face_areas()
    assert (area < 1e-12).sum() >= 2  # degenerate faces
    # flipped faces: some directed edge appears twice in the same direction
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    directed = directed[directed[:, 0] != directed[:, 1]]
    _, dcount = np.unique(directed, axis=0, return_counts=True)
    assert dcount.max() >= 2


@pytest.mark.parametrize("name", list(MODELS))
def test_the_app_reads_every_model_file(files, name):
    kind, mesh = read_any(files[name], units=MODELS[name].units)
    assert kind == "mesh" and len(mesh.faces) > 30000
    lo, hi = mesh.bounds()
    np.testing.assert_allclose(hi - lo, (5.5, 7.4, 2.7), atol=0.05)


def test_models_command_reports_each_file(tmp_path, capsys):
    assert main(["models", "--out", str(tmp_path), "--name", "open-stern-mm", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    fig = figures["models"]["open-stern-mm"]
    assert fig["units"] == "mm" and (tmp_path / "open-stern-mm.stl").is_file()
    assert fig["extent"][0] == pytest.approx(5500, abs=50)


def test_write_models_keeps_labels_in_ply(tmp_path):
    write_models(tmp_path, ["open-stern"])
    mesh = read_mesh(tmp_path / "open-stern.ply")
    assert set(mesh.component_names.values()) == {"hull", "shaft", "propeller", "rudder"}
