"""Every bad input of issue 8 through the CLI: exit 2 and one sentence naming the
file (or exit 0 with one warning line), and the few failures the CLI cannot make
(a disk that fills, open3d's Poisson on coincident points) through the core.

The rows live in tests/bad_inputs.py, which also writes docs/bad_inputs.md."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from hullplanner_app.core.base.errors import InputError
from tests import bad_inputs
from tests.bad_inputs import CASES, Scratch, run_case


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return Scratch(tmp_path_factory.mktemp("bad-inputs"))


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_gives_one_sentence_naming_the_file(scratch, case):
    out = run_case(case, scratch)
    lines = out.stderr.splitlines()
    assert out.code == case.code, out.stderr
    assert len(lines) == 1, f"expected one line on stderr, got:\n{out.stderr}"
    sentence = lines[0]
    assert "Traceback" not in sentence and "internal error" not in sentence
    assert case.names in sentence and case.expect in sentence, sentence
    assert sentence.endswith(".")
    if case.code == 0:  # a warning: the command went on
        assert sentence.startswith(f"Warning: {case.names}: ")
    else:  # a refusal: the file first, then what is wrong with it
        assert sentence.startswith(f"{case.names}: ")


def test_the_table_in_docs_is_what_the_cli_prints_today():
    """docs/bad_inputs.md shows real sentences: a changed message without a
    regenerated document fails here (regenerate: python -m tests.bad_inputs)."""
    assert bad_inputs.main(["--check"]) == 0


def test_json_output_carries_the_warnings(scratch, capsys, monkeypatch):
    import json

    from hullplanner_app.cli import main

    case = next(c for c in CASES if c.id == "gp-fewer-points-than-k")
    monkeypatch.chdir(scratch.folder)
    argv = case.argv(scratch) + ["--json"]
    capsys.readouterr()
    assert main(argv) == 0
    figures = json.loads(capsys.readouterr().out)
    assert len(figures["warnings"]) == 1 and "k is 100" in figures["warnings"][0]
    assert "k is 100" in figures["warning"]  # the uncertainty figures say it too


def test_a_disk_that_fills_during_a_write_keeps_the_old_file(tmp_path, monkeypatch):
    from hullplanner_app.core.base import atomic

    target = tmp_path / "mission.json"
    target.write_text("the previous mission\n")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "fsync", full)
    with pytest.raises(InputError) as info:
        with atomic.atomic_write(target, "w") as handle:
            handle.write("a new mission that does not fit\n")
    assert str(info.value) == f"{target}: cannot be written (No space left on device)."
    assert target.read_text() == "the previous mission\n"
    assert [p.name for p in tmp_path.iterdir()] == ["mission.json"]  # no half-written file left beside it


def test_poisson_on_coincident_points_is_refused_instead_of_crashing():
    """open3d's Poisson kills the process (SIGSEGV) on points that all coincide;
    if the guard went, this test would take the test run down with it."""
    from hullplanner_app.core.meshing.meshing import poisson

    points = np.repeat([[1.0, 2.0, -3.0]], 50, axis=0)
    normals = np.tile([0.0, 0.0, 1.0], (50, 1))
    with pytest.raises(InputError, match=r"produced no surface: its 50 points all lie at one place, \(1.00, 2.00, -3.00\) m"):
        poisson(points, normals, 6, 0.0, "rudder")


def test_gp_with_fewer_points_than_k_is_the_exact_gp_with_a_warning():
    """Why k is clamped, not refused: with k at least the cloud's size every vertex
    conditions on all points, which is the exact GP, so the answer is the best one."""
    from hullplanner_app.core.uncertainty.gpis import GPISettings, UncertaintyModel

    from tests.bad_inputs import _points, _sphere

    model = UncertaintyModel(_sphere(), _points(20))
    fast = model.predict(GPISettings(k=100))
    exact = model.predict(GPISettings(k=100), method="exact")
    assert "k is 100 but the cloud has only 20 measured points" in fast.warning
    assert exact.warning is None
    np.testing.assert_allclose(fast.variance, exact.variance, rtol=1e-6, atol=1e-9)
    assert model.predict(GPISettings(k=20)).warning is None


def test_survey_files_named_outside_the_folder_are_never_read(tmp_path, monkeypatch):
    """Path traversal: the refusal comes before any read of the named file."""
    from hullplanner_app.core.io import fileio
    from hullplanner_app.core.document.project import Project

    case = next(c for c in CASES if c.id == "survey-cloud-outside")
    scratch = Scratch(tmp_path)
    manifest = scratch.path(case.argv(scratch)[1])
    (tmp_path / "cloud.ply").write_bytes(b"ply\n")  # the file the manifest points at exists
    read = []
    monkeypatch.setattr(fileio, "read_cloud", lambda *a, **k: read.append(a))
    with pytest.raises(InputError, match="names a file outside its folder"):
        Project.from_survey_folder(manifest)
    assert read == []


def test_unseeable_sentence_says_where():
    from hullplanner_app.core.planning.roadmap import unseeable_sentence

    assert unseeable_sentence({"faces": 0}) is None
    text = unseeable_sentence({"faces": 1, "area_m2": 0.25, "area_pct": 1.5, "bbox_min_m": [0, 1, -2],
                               "bbox_max_m": [0.5, 1.5, -1], "places_m": [[0.25, 1.25, -1.5]]})
    assert text.startswith("1 face (0.25 m², 1.5 % of the area) cannot be seen")
    assert "(0.00, 1.00, -2.00) m to (0.50, 1.50, -1.00) m" in text and "most at (0.25, 1.25, -1.50) m" in text


def test_a_read_only_folder_is_named(tmp_path, monkeypatch):
    """The table's runs are as root, for whom every folder is writable: a read-only
    folder (a write-protected card, another user's folder) is checked through os.access."""
    from hullplanner_app.core.base import atomic
    from hullplanner_app.core.io.fileio import write_mesh
    from tests.bad_inputs import _sphere

    monkeypatch.setattr(atomic.os, "access", lambda path, mode: False)
    with pytest.raises(InputError) as info:
        write_mesh(tmp_path / "hull.ply", _sphere())
    assert str(info.value) == f"{tmp_path / 'hull.ply'}: cannot be written because the folder {tmp_path} is not writable."
    with pytest.raises(InputError, match="evaluation: is not writable"):
        atomic.make_folder(tmp_path / "evaluation")
