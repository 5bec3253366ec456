"""The survey of an arbitrary mesh: any orientation, open models, and as dense as the presets."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest

from hullplanner_app.cli import main
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.survey.model_sterns import MODELS
from hullplanner_app.core.survey.model_sterns import build_model as _build_model
from hullplanner_app.core.survey.simulator import (PRESET_PATTERNS, NoiseModel, SurveyPattern, fitted_pattern, mesh_components,
                                            simulate, survey_coverage, survey_frame, survey_track)
from hullplanner_app.core.survey.stern import build_stern
from hullplanner_app.core.survey.survey import SPECKLE

FAST = SurveyPattern(layout="fitted", frame_spacing_m=0.35)
_BUILT: dict[tuple[str, str], TriangleMesh] = {}


def build_model(name: str, frame: str = "model") -> TriangleMesh:
    """model_sterns.build_model, built once per test process (the tests only read it)."""
    if (name, frame) not in _BUILT:
        _BUILT[name, frame] = _build_model(name, frame)
    return _BUILT[name, frame]


def _turned(mesh: TriangleMesh, quarter_turns: int) -> TriangleMesh:
    c, s = np.round(np.cos(quarter_turns * np.pi / 2)), np.round(np.sin(quarter_turns * np.pi / 2))
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return TriangleMesh(mesh.vertices @ rot.T, mesh.faces, face_attributes=dict(mesh.face_attributes),
                        component_names=dict(mesh.component_names))


@pytest.mark.parametrize("turns", [0, 1, 2, 3])
def test_forward_cut_is_found_in_any_horizontal_orientation(turns):
    model = _turned(build_model("open-stern", frame="app"), turns)  # app frame: forward +y
    expected = _turned(TriangleMesh(np.array([[0, 1.0, 0]]), np.zeros((0, 3))), turns).vertices[0]
    frame = survey_frame(model)
    assert frame.cut_found
    np.testing.assert_allclose(frame.forward, expected, atol=1e-9)


def test_presets_forward_is_their_cap_not_the_transom():
    for preset in ("nantucket", "curtiss"):
        np.testing.assert_allclose(survey_frame(build_stern(preset)).forward, [0, 1, 0])


def _distance(mesh: TriangleMesh, points: np.ndarray) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def test_fitted_track_keeps_the_standoff_covers_the_draft_and_stays_aft_of_the_cut():
    mesh = build_model("open-stern")  # x forward
    pattern = replace(FAST, standoff_m=2.0)
    track = survey_track(mesh, pattern)
    pos = track["position"]
    # a cell of the outline grid and the height bins are all it may come closer by
    assert _distance(mesh, pos).min() > 2.0 - 0.1
    lo, hi = mesh.bounds()
    assert pos[:, 0].max() <= hi[0] + 1e-6  # nothing forward of the cut: the U is open there
    circuits = np.unique(np.round(pos[pos[:, 2] > lo[2], 2], 3))
    assert circuits.max() > -0.6 and circuits.min() < lo[2] + 0.6  # the whole draft
    # the circuits stay near the hull: within the stand-off plus the slab's overhang
    assert np.percentile(_distance(mesh, pos[pos[:, 2] > lo[2]]), 50) < 2.0 + 0.6
    # the sonar faces the hull: most headings point at the mesh within the range window
    look = np.column_stack([np.cos(track["yaw"]), np.sin(track["yaw"]), np.zeros(len(pos))])
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    circuit = pos[:, 2] > lo[2]
    t = scene.cast_rays(o3d.core.Tensor(np.hstack([pos, look])[circuit].astype(np.float32)))["t_hit"].numpy()
    assert (t < 10.0).mean() > 0.8


@pytest.mark.parametrize("name", list(MODELS))
def test_every_model_is_surveyed_with_points_on_every_piece(name):
    mesh = build_model(name)
    unlabelled = TriangleMesh(mesh.vertices, mesh.faces)  # as read from an STL: connected pieces
    result = simulate(unlabelled, noise=NoiseModel.clean(), pattern=FAST, seed=1)
    comps, names = mesh_components(unlabelled)
    per = result.figures["points_per_component"]
    areas = np.bincount(comps, weights=unlabelled.face_areas(), minlength=len(names))
    big = [piece for code, piece in names.items() if areas[code] > 0.05]
    assert len(big) >= 8  # hull, boss, shaft, hub, blades, rudder (the soup's pieces are tiny)
    for piece in big:
        assert per[piece] > 0, piece


def test_survey_is_the_same_whichever_way_the_model_faces():
    mesh = build_model("open-stern")
    a = survey_coverage(simulate(mesh, noise=NoiseModel.clean(), pattern=FAST, seed=0))
    b = survey_coverage(simulate(_turned(mesh, 1), noise=NoiseModel.clean(), pattern=FAST, seed=0))
    assert b["points_per_m2"] == pytest.approx(a["points_per_m2"], rel=0.05)
    assert b["area_within_pct"] == pytest.approx(a["area_within_pct"], abs=2.0)


def test_fitted_survey_covers_an_open_stern_as_densely_as_the_preset_is_covered():
    # small scale: the preset's own survey with a frame in eight, and the fitted pattern aimed at it
    coarse = replace(PRESET_PATTERNS["nantucket"], frame_spacing_m=8 * PRESET_PATTERNS["nantucket"].frame_spacing_m)
    target = survey_coverage(simulate(build_stern("nantucket"), pattern=coarse, seed=0))
    mesh = build_model("open-stern")
    old = survey_coverage(simulate(mesh, pattern=replace(coarse, layout="box"), seed=0))
    pattern = fitted_pattern(mesh, SurveyPattern(frame_spacing_m=0.15), target_points_per_m2=target["points_per_m2"])
    got = survey_coverage(simulate(mesh, pattern=pattern, seed=0))
    assert got["points_per_m2"] == pytest.approx(target["points_per_m2"], rel=0.2)
    # and it covers more of the surface than the bounding-box pattern at the same density
    assert got["area_within_pct"] > old["area_within_pct"] * old["points_per_m2"] / got["points_per_m2"] - 1
    assert got["per_component"]["rudder"]["area_within_pct"] > 0.5 * target["per_component"]["rudder"]["area_within_pct"]


def test_simulate_cli_reads_a_mm_model_and_reports_coverage(tmp_path, capsys):
    assert main(["models", "--out", str(tmp_path / "m"), "--name", "open-stern-mm"]) == 0
    capsys.readouterr()
    code = main(["simulate", "--mesh", str(tmp_path / "m" / "open-stern-mm.stl"), "--units", "mm", "--density", "0.15",
                 "--no-noise", "--out", str(tmp_path / "s"), "--json"])
    assert code == 0
    figures = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(figures["bbox_m"], [5.5, 7.4, 2.7], atol=0.05)
    assert figures["coverage"]["points_per_m2"] > 0 and figures["surface_points"] > 1000
    survey = json.loads((tmp_path / "s" / "survey.json").read_text())
    assert survey["pattern"]["layout"] == "fitted"


def test_simulate_model_option_surveys_in_the_app_frame(tmp_path, capsys):
    code = main(["simulate", "--model", "separate-blades", "--density", "0.15", "--no-noise", "--out", str(tmp_path),
                 "--json"])
    assert code == 0
    figures = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(figures["bbox_m"], [7.4, 5.5, 2.7], atol=0.05)  # beam along x, length along y
    assert {f"blade {k}" for k in range(1, 5)} <= set(figures["points_per_component"])
    assert all(n > 0 for n in figures["points_per_component"].values())


def test_surface_points_only_count_towards_coverage():
    mesh = build_model("open-stern")
    result = simulate(mesh, pattern=FAST, seed=3)
    cov = survey_coverage(result)
    assert cov["surface_points"] == int((result.cloud.attributes["truth"] < SPECKLE).sum())
    assert 0 < cov["area_within_pct"] < 100


def test_non_manifold_model_goes_through_simulate_and_clean(tmp_path, capsys):
    assert main(["models", "--out", str(tmp_path / "m"), "--name", "non-manifold"]) == 0
    capsys.readouterr()
    survey = tmp_path / "s"
    assert main(["simulate", "--mesh", str(tmp_path / "m" / "non-manifold.obj"), "--density", "0.15", "--no-noise",
                 "--out", str(survey), "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["surface_points"] > 1000
    assert main(["clean", str(survey / "survey.json"), "-o", str(tmp_path / "clean.ply"), "--json"]) == 0
    cleaned = json.loads(capsys.readouterr().out)
    assert 0.9 * figures["points"] < cleaned["points_kept"] <= figures["points"]  # a noise-free survey keeps its points
