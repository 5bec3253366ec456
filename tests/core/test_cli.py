"""The CLI contract: --json prints one object; bad input exits 2 with one sentence."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from hullplanner_app.cli import main
from hullplanner_app.core.io.fileio import write_mesh
from hullplanner_app.core.survey.stern import build_stern


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_preset_json(capsys, tmp_path):
    code, out, err = _run(capsys, "simulate", "--preset", "nantucket", "--seed", "2", "--density", "0.1",
                          "--out", str(tmp_path / "s"), "--json")
    assert code == 0, err
    fig = json.loads(out)
    for key in ("points", "frames", "bbox_m", "noise_fraction", "ground_truth_triangles"):
        assert key in fig
    assert fig["bbox_m"] == [6.3, 6.9, 4.4] and fig["points"] > 1000
    assert {p.name for p in (tmp_path / "s").iterdir()} >= {"survey.json", "frames.npz", "cloud.ply", "ground_truth.ply"}
    # the same seed gives the same files
    code, out2, _ = _run(capsys, "simulate", "--preset", "nantucket", "--seed", "2", "--density", "0.1",
                         "--out", str(tmp_path / "t"), "--json")
    assert (tmp_path / "s" / "cloud.ply").read_bytes() == (tmp_path / "t" / "cloud.ply").read_bytes()
    assert json.loads(out2)["points"] == fig["points"]


def test_simulate_any_mesh_in_millimetres(capsys, tmp_path):
    mesh = build_stern("nantucket")
    mesh.vertices *= 1000.0
    write_mesh(tmp_path / "stern_mm.stl", mesh)
    code, out, err = _run(capsys, "simulate", "--mesh", str(tmp_path / "stern_mm.stl"), "--units", "mm",
                          "--density", "0.1", "--out", str(tmp_path / "o"), "--json")
    assert code == 0, err
    fig = json.loads(out)
    np.testing.assert_allclose(fig["bbox_m"], [6.3, 6.9, 4.4], atol=0.01)


@pytest.mark.parametrize("argv, fragment", [
    (["simulate", "--mesh", "nowhere.ply", "--out", "x"], "nowhere.ply: does not exist"),
    (["simulate", "--preset", "nantucket", "--density", "0", "--out", "x"], "--density"),
    (["info", "missing.hullproj"], "missing.hullproj: does not exist"),
    (["simulate", "--preset", "nantucket", "--noise", "loudness=3", "--out", "x"], "not NAME=VALUE"),
    (["simulate", "--preset", "nantucket", "--noise", "range_noise_m=abc", "--out", "x"], "needs a number"),
])
def test_bad_input_exits_2_with_one_sentence(capsys, tmp_path, monkeypatch, argv, fragment):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert fragment in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_noise_levels_can_be_changed(capsys, tmp_path):
    base = ["simulate", "--preset", "nantucket", "--density", "0.1", "--json"]
    _, quiet, _ = _run(capsys, *base, "--out", str(tmp_path / "a"), "--noise", "speckle_spike_rate=0",
                       "--noise", "water_column_rate=0", "--noise", "second_return_probability=0")
    _, loud, _ = _run(capsys, *base, "--out", str(tmp_path / "b"), "--noise", "speckle_spike_rate=0.003")
    quiet, loud = json.loads(quiet), json.loads(loud)
    assert quiet["noise_points"]["water-column"] == 0 and quiet["noise_points"]["second-return"] == 0
    assert loud["noise_points"]["speckle"] > 3 * quiet["noise_points"]["speckle"]
    manifest = json.loads((tmp_path / "b" / "survey.json").read_text())
    assert manifest["noise"]["speckle_spike_rate"] == 0.003


def test_garbage_mesh_exits_2(capsys, tmp_path):
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"\x01\x02garbage" * 7)
    code, _, err = _run(capsys, "simulate", "--mesh", str(bad), "--out", str(tmp_path / "o"))
    assert code == 2 and "broken.stl" in err and len(err.strip().splitlines()) == 1


def test_info_describes_a_survey(capsys, small_survey_folder, small_survey):
    code, out, err = _run(capsys, "info", str(small_survey_folder / "survey.json"), "--json")
    assert code == 0, err
    fig = json.loads(out)
    assert fig["kind"] == "survey" and fig["points"] == len(small_survey.cloud)
    assert fig["frames"] == small_survey.survey.n_frames


def test_module_entry_point_runs():
    res = subprocess.run([sys.executable, "-m", "hullplanner_app", "--version"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0 and res.stdout.startswith("hullplanner ")


def test_core_never_imports_qt():
    code = ("import sys, pkgutil, importlib, hullplanner_app.core as c\n"
            "for m in pkgutil.iter_modules(c.__path__): importlib.import_module('hullplanner_app.core.' + m.name)\n"
            "import hullplanner_app.cli\n"
            "bad = [m for m in sys.modules if m.startswith(('PySide6', 'pyvistaqt', 'hullplanner_app.ui'))]\n"
            "print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


def test_clean_with_defaults_reports_noise_scores_and_keeps_attributes(capsys, small_survey_folder, tmp_path):
    from hullplanner_app.core.io.fileio import read_cloud

    out = tmp_path / "clean.ply"
    code, text, err = _run(capsys, "clean", str(small_survey_folder / "survey.json"), "-o", str(out), "--json")
    assert code == 0, err
    fig = json.loads(text)
    assert fig["points_kept"] < fig["points_in"]
    assert fig["noise_precision"] > 0.8 and fig["noise_recall"] > 0.8
    cleaned = read_cloud(out)
    assert len(cleaned) == fig["points_kept"]
    assert {"intensity", "frame", "beam", "bin", "sensor", "truth"} <= set(cleaned.attributes)


def test_clean_into_a_project_keeps_each_step_as_an_edit(capsys, small_survey_folder, tmp_path):
    from hullplanner_app.core.document.project import Project

    out = tmp_path / "job.hullproj"
    code, text, err = _run(capsys, "clean", str(small_survey_folder), "-o", str(out),
                           "--crop-box=-10,-10,-10,10,10,-1", "--no-outliers", "--json")
    assert code == 0, err
    project = Project.load(out)
    kinds = [e.kind for e in project.history.edits]
    assert kinds[0] == "box" and "statistical" not in kinds and len(kinds) >= 3
    assert project.cloud.points[project.layers["keep"]][:, 2].max() <= -1
    assert int(project.layers["keep"].sum()) == json.loads(text)["points_kept"]


@pytest.mark.parametrize("option", [["--outliers", "16"], ["--crop-box", "1,2,3"], ["--frames", "a:b"], ["--radius", "-1"]])
def test_clean_bad_options_exit_2(capsys, small_survey_folder, tmp_path, option):
    code, _, err = _run(capsys, "clean", str(small_survey_folder), "-o", str(tmp_path / "c.ply"), *option)
    assert code == 2 and len(err.strip().splitlines()) == 1


def test_mesh_truth_components_against_ground_truth(capsys, tmp_path):
    """`clean` then `mesh --components truth --ground-truth` on a simulated Nantucket survey, as a
    user runs them: the JSON figures, the files, and what the mesh must be (closed, one piece, its
    thin parts recovered, simplified to its budget). One CLI run for what two tests checked on two
    surveys (this one and tests/core/test_meshing.py's simulated Nantucket, which called
    reconstruct itself): 30 s + 38 s before."""
    from hullplanner_app.core.io.fileio import read_cloud, read_mesh
    from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, save_simulation, simulate

    # sparse frames, the sonar nodding as often per metre as in the preset
    pattern = replace(PRESET_PATTERNS["nantucket"], frame_spacing_m=0.2, pitch_period_frames=13)
    survey = tmp_path / "survey"
    save_simulation(simulate(build_stern("nantucket"), pattern=pattern, seed=7), survey)
    cleaned = tmp_path / "clean.ply"
    assert _run(capsys, "clean", str(survey), "-o", str(cleaned))[0] == 0
    out = tmp_path / "final.ply"
    code, text, err = _run(capsys, "mesh", str(cleaned), "-o", str(out), "--components", "truth",
                           "--ground-truth", str(survey / "ground_truth.ply"),
                           "--components-out", str(tmp_path / "parts"), "--json")
    assert code == 0, err
    fig = json.loads(text)
    for key in ("triangles", "watertight", "manifold", "pieces", "mean_error_m", "p95_error_m"):
        assert key in fig
    assert fig["watertight"] and fig["manifold"] and fig["pieces"] == 1 and fig["volume_m3"] > 0
    assert set(fig["recovered_fraction"]) >= {"overall", "hull", "propeller", "rudder"}
    # the junctions of propeller, shaft and rudder with the hull are not seen in this sparse
    # survey, so they are welded (stage_seconds["welds"])
    assert fig["recovered_fraction"]["propeller"] > 0.90
    assert fig["recovered_fraction"]["rudder"] > 0.90
    assert fig["p95_error_m"] < 0.12
    assert fig["stage_seconds"]["dropped_area_m2"] < 0.5
    final = read_mesh(out)
    assert final.n_triangles == fig["triangles"]
    assert set(np.unique(final.vertex_attributes["component"])) == {0, 1, 2, 3}
    # what was invented (the deck and forward-cut caps at least), by kind, and the error both ways on the rest
    origin = final.face_attributes["origin"]
    invented = fig["invented_area_m2"]
    assert set(invented) == {"cap", "weld", "hole", "gap", "total"} and invented["cap"] > 1.0
    assert abs(invented["total"] - final.face_areas()[origin != 0].sum()) < 0.01
    assert fig["mean_error_m"] == max(fig["truth_to_mesh_mean_m"], fig["mesh_to_truth_mean_m"])
    assert fig["p95_error_m"] == max(fig["truth_to_mesh_p95_m"], fig["mesh_to_truth_p95_m"])
    # simplified to about the published density (0.2 triangles per cleaned point, but at least
    # 250 per square metre for this sparse survey), still closed
    target = max(0.2 * len(read_cloud(cleaned)), 250 * final.face_areas().sum())
    assert fig["simplification"]["reached"] and final.n_triangles <= 1.05 * target
    assert {p.stem for p in (tmp_path / "parts").iterdir()} >= {"hull", "propeller", "rudder"}


def test_mesh_refuses_a_component_file_of_the_wrong_length(capsys, small_survey_folder, tmp_path):
    labels = tmp_path / "labels.npy"
    np.save(labels, np.zeros(5, dtype=np.int32))
    code, _, err = _run(capsys, "mesh", str(small_survey_folder), "-o", str(tmp_path / "m.ply"), "--components", str(labels))
    assert code == 2 and "one whole number per point" in err
