"""The table of bad inputs (issue 8): every case, how to make it, and what the user sees.

One list, ``CASES``, drives both tests/core/test_bad_inputs.py (each row is run
through the CLI and must exit as stated with one sentence naming the file) and
docs/bad_inputs.md, whose sentences are captured from real runs, never typed in.
Regenerate the document after changing a message:

    PYTHONPATH=. python -m tests.bad_inputs            # writes docs/bad_inputs.md
    PYTHONPATH=. python -m tests.bad_inputs --check    # exits 1 if the document is stale

Each case builds its bad input in a scratch folder (small files: a 1 m sphere,
400 points) and runs ``hullplanner_app.cli.main`` in that folder, so the file
names in the sentences are the short relative ones a user would type.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "bad_inputs.md"

GUI_OPEN = "File > Open or a drop: a message box with the same sentence; the open project is kept"
GUI_OPEN_WARN = "File > Open: the file opens, then a warning box with the same sentence"
GUI_NONE = "not reachable from the GUI (the panels write no such file)"
GUI_IMPORT = "File > Import Recording…: the dialog's status line shows the same sentence; nothing is written"


# ----------------------------------------------------------------------------- small inputs


def _sphere():
    import open3d as o3d

    from hullplanner_app.core.base.geometry import TriangleMesh

    m = o3d.geometry.TriangleMesh.create_sphere(1.0, 10)
    m.translate((0.0, 0.0, -4.0))
    return TriangleMesh(np.asarray(m.vertices), np.asarray(m.triangles))


def _points(n: int = 400, seed: int = 0) -> np.ndarray:
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1)[:, None] + [0.0, 0.0, -4.0]


def _cloud(points: np.ndarray):
    from hullplanner_app.core.base.geometry import PointCloud

    sensor = (points + [0.0, 0.0, -3.0]).astype(np.float32)  # the sonar below the points
    return PointCloud(points, {"sensor": sensor})


class Scratch:
    """A folder of inputs, each made once on first use (cases share them)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def path(self, name: str) -> Path:
        return self.folder / name

    def made(self, name: str, make: Callable[[Path], None]) -> str:
        target = self.path(name)
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            make(target)
        return name

    # the good inputs the bad ones are made from
    def sphere(self) -> str:
        from hullplanner_app.core.io.fileio import write_mesh

        return self.made("sphere.ply", lambda p: write_mesh(p, _sphere()))

    def cloud(self) -> str:
        from hullplanner_app.core.io.fileio import write_cloud

        return self.made("cloud.ply", lambda p: write_cloud(p, _cloud(_points())))

    def a_file(self) -> str:
        """A plain file where an output folder is expected."""
        return self.made("notes.txt", lambda p: p.write_text("a file, not a folder\n"))

    def project(self) -> str:
        from hullplanner_app.core.document.project import Project

        def make(p):
            project = Project("job")
            project.set_cloud(_cloud(_points()))
            project.save(p)

        return self.made("job.hullproj", make)

    def mission(self) -> str:
        from hullplanner_app.cli import main

        def make(p):
            with _quiet():
                assert main(["plan", str(self.path(self.sphere())), "--views", "3", "--method", "coverage",
                             "-o", str(p)]) == 0

        return self.made("mission.json", make)


@contextlib.contextmanager
def _quiet():
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        yield


# ----------------------------------------------------------------------------- builders of bad inputs


def _bytes(name: str, data: bytes):
    return lambda s: s.made(name, lambda p: p.write_bytes(data))


def _text(name: str, text: str):
    return lambda s: s.made(name, lambda p: p.write_text(text))


def _truncated(name: str, write: Callable[[Path], None]):
    def make(p: Path):
        full = p.with_name("full_" + p.name)
        write(full)
        data = full.read_bytes()
        p.write_bytes(data[:len(data) // 2])
        full.unlink()

    return lambda s: s.made(name, make)


def _write_mesh_as(p: Path):
    from hullplanner_app.core.io.fileio import write_mesh

    write_mesh(p, _sphere())


def _write_project_as(p: Path):
    scratch = Scratch(p.parent)
    p.write_bytes(scratch.path(scratch.project()).read_bytes())


def _cloud_file(name: str, points: np.ndarray, sensor: bool = False):
    from hullplanner_app.core.io.fileio import write_cloud
    from hullplanner_app.core.base.geometry import PointCloud

    return lambda s: s.made(name, lambda p: write_cloud(p, _cloud(points) if sensor else PointCloud(points)))


def _project_with(name: str, change: Callable[[dict, zipfile.ZipFile, zipfile.ZipFile], None]):
    """A copy of the good project whose manifest (and entries) ``change`` rewrites."""

    def make(p: Path):
        scratch = Scratch(p.parent)
        good = scratch.path(scratch.project())
        with zipfile.ZipFile(good) as src, zipfile.ZipFile(p, "w") as out:
            manifest = json.loads(src.read("manifest.json"))
            change(manifest, src, out)
            for item in src.infolist():
                if item.filename != "manifest.json" and item.filename not in out.namelist():
                    out.writestr(item, src.read(item))
            out.writestr("manifest.json", json.dumps(manifest))

    return lambda s: s.made(name, make)


def _newer(manifest, src, out):
    manifest["version"] = 99
    manifest["app_version"] = "9.0.0"


def _outside(manifest, src, out):
    manifest["cloud"]["points"] = "../../outside/points.npy"


def _pickled(manifest, src, out):
    payload = np.array([{"code": "print('hello')"}], dtype=object)
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, payload, allow_pickle=True)
    out.writestr(manifest["cloud"]["points"], buffer.getvalue())


def _write_las_as(p: Path):
    from hullplanner_app.core.io.fileio import write_cloud

    write_cloud(p, _cloud(_points()))


def _empty_e57(p: Path):
    """An E57 file with its header but no scan (a scanner export that was cancelled)."""
    import pye57

    pye57.E57(str(p), mode="w").close()


def _survey(name: str, manifest_extra: dict):
    """A tiny survey folder whose survey.json names a file outside the folder."""
    from hullplanner_app.core.survey.survey import SonarConfig, Survey

    def make(p: Path):
        sonar = SonarConfig(n_beams=4, n_bins=8)
        frames = 3
        survey = Survey(sonar, np.arange(frames, dtype=float), np.zeros((frames, 4)), np.zeros(frames),
                        np.zeros((frames, 4, 8), np.uint8))
        survey.save(p.parent, extra_manifest=manifest_extra)

    return lambda s: s.made(f"{name}/survey.json", make)


def _tiny_survey():
    """12 frames of 8 beams x 16 bins, the sonar within 0.3 m of the sphere's centre."""
    from hullplanner_app.core.survey.survey import SonarConfig, Survey

    n = 12
    rng = np.random.default_rng(3)
    intensity = rng.integers(0, 30, (n, 8, 16)).astype(np.uint8)
    intensity[:, :, 9] = 200  # an echo in every beam
    pos = np.column_stack([np.linspace(-0.3, 0.3, n), np.zeros(n), np.full(n, -4.0)])
    return Survey(SonarConfig(n_beams=8, n_bins=16), np.arange(n) * 0.5, np.column_stack([pos, np.zeros(n)]),
                  np.zeros(n), intensity)


def _bag(name: str, **layout):
    """A small ROS 1 bag (or ROS 2 folder: storage=...) of the tiny survey."""
    from hullplanner_app.core.survey.bag_writer import BagLayout, write_survey_bag

    return lambda s: s.made(name, lambda p: write_survey_bag(_tiny_survey(), p, BagLayout(**layout)))


def _vendor_bag(name: str):
    """A bag whose sonar is logged in a vendor's own message, not ProjectedSonarImage."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import get_types_from_msg

    from hullplanner_app.core.survey.recording import typestore

    def make(p: Path):
        store = typestore(ros1=True)
        store.register(get_types_from_msg("uint32 ping_id\nuint8[] data", "acme_sonar/msg/Ping"))
        with Writer(p) as w:
            conn = w.add_connection("/acme/ping", "acme_sonar/msg/Ping", typestore=store)
            msg = store.types["acme_sonar/msg/Ping"](ping_id=1, data=np.zeros(4, np.uint8))
            w.write(conn, 1_700_000_000_000_000_000, store.serialize_ros1(msg, "acme_sonar/msg/Ping"))

    return lambda s: s.made(name, make)


def _truncated_mcap(name: str):
    """A ROS 2 MCAP bag folder whose .mcap file is cut in half."""
    from hullplanner_app.core.survey.bag_writer import BagLayout, write_survey_bag

    def make(p: Path):
        write_survey_bag(_tiny_survey(), p, BagLayout(storage="mcap"))
        data = next(p.glob("*.mcap"))
        data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])

    return lambda s: s.made(name, make)


def _write_bag_as(p: Path):
    from hullplanner_app.core.survey.bag_writer import write_survey_bag

    write_survey_bag(_tiny_survey(), p)


def _labels(name: str, *runs: tuple[int, int]):
    """A .npy of component ids per point: ``runs`` of (id, how many points)."""
    labels = np.concatenate([np.full(n, cid, np.int64) for cid, n in runs])
    return lambda s: s.made(name, lambda p: np.save(p, labels))


def _box_at_surface(s: Scratch) -> str:
    """A 2 m box whose top is 10 cm below the water: no view 0.5 m below the surface sees it."""
    import open3d as o3d

    from hullplanner_app.core.io.fileio import write_mesh
    from hullplanner_app.core.base.geometry import TriangleMesh

    def make(p):
        m = o3d.geometry.TriangleMesh.create_box(2.0, 2.0, 2.0)
        m.translate((-1.0, -1.0, -2.1))
        write_mesh(p, TriangleMesh(np.asarray(m.vertices), np.asarray(m.triangles)))

    return s.made("box.ply", make)


def _wall(s: Scratch) -> str:
    """A 20 m plate across the whole workspace box: nothing joins its two sides."""
    from hullplanner_app.core.io.fileio import write_mesh
    from hullplanner_app.core.base.geometry import TriangleMesh

    def make(p):
        a, b = np.meshgrid(np.linspace(-10, 10, 5), np.linspace(-13, 7, 5), indexing="ij")
        verts = np.c_[a.ravel(), np.zeros(a.size), b.ravel()]
        faces = [[i * 5 + j, i * 5 + j + 5, i * 5 + j + 1] for i in range(4) for j in range(4)]
        faces += [[i * 5 + j + 1, i * 5 + j + 5, i * 5 + j + 6] for i in range(4) for j in range(4)]
        write_mesh(p, TriangleMesh(verts, np.array(faces)))

    return s.made("wall.ply", make)


def _stations(name: str, rows) -> Callable[[Scratch], str]:
    return lambda s: s.made(name, lambda p: np.savetxt(p, np.asarray(rows, float), delimiter=","))


TSP = "NAME: four\nTYPE: TSP\nDIMENSION: 4\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n1 0 0\n2 0 10\n3 10 10\n4 10 0\nEOF\n"
OPEN_FILTERS = ["--no-outliers", "--min-neighbours", "0", "--no-cluster", "--no-second-return"]
WALL_BOX = "--box=-3,-3,-5,3,3,-0.5"


# ----------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Case:
    """One bad input: ``argv(scratch)`` makes it and gives the command line.

    ``names`` must appear in the sentence (the file, or the place); ``expect`` is
    a fragment of it; ``code`` 2 is a refusal, 0 a warning that lets the command run."""

    id: str
    group: str
    what: str
    argv: Callable[[Scratch], list[str]]
    names: str
    expect: str
    gui: str
    code: int = 2


def _c(id, group, what, argv, names, expect, gui, code=2) -> Case:
    return Case(id, group, what, argv, names, expect, gui, code)


READ, STEP, WRITE, SAFE = "Reading files", "Steps that fail on the data", "Writing results", "Project safety"

CASES: list[Case] = [
    # -- reading ---------------------------------------------------------------------------------
    _c("missing-file", READ, "a file that does not exist",
       lambda s: ["info", "nowhere.ply"], "nowhere.ply", "does not exist", GUI_OPEN),
    _c("unknown-extension", READ, "an extension HullPlanner does not read (FARO's own .fls scan)",
       lambda s: ["info", _text("scan.fls", "1 2 3\n")(s)], "scan.fls", "not supported", GUI_OPEN),
    _c("wrong-content", READ, "a PLY file saved with the extension .stl",
       lambda s: ["info", _text("hull.stl", "ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")(s)],
       "hull.stl", "is not an STL file", GUI_OPEN),
    _c("json-as-ply", READ, "a JSON document named .ply",
       lambda s: ["info", _text("cloud_json.ply", '{"points": [[0, 0, 0]]}')(s)], "cloud_json.ply",
       "is not a PLY file", GUI_OPEN),
    _c("truncated-ply", READ, "a binary PLY mesh cut in half (an interrupted copy)",
       lambda s: ["info", _truncated("cut.ply", _write_mesh_as)(s)], "cut.ply", "is truncated",
       GUI_OPEN),
    _c("truncated-obj", READ, "an OBJ mesh cut in the middle of a line",
       lambda s: ["info", _truncated("cut.obj", _write_mesh_as)(s)], "cut.obj", "is not readable",
       GUI_OPEN),
    _c("truncated-stl", READ, "a binary STL cut in half",
       lambda s: ["info", _truncated("cut.stl", _write_mesh_as)(s)], "cut.stl", "is truncated",
       GUI_OPEN),
    _c("truncated-pcd", READ, "a PCD whose header declares more points than it holds",
       lambda s: ["info", _text("cut.pcd", "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                                "WIDTH 10\nHEIGHT 1\nPOINTS 10\nDATA ascii\n1 2 3\n")(s)],
       "cut.pcd", "is truncated", GUI_OPEN),
    _c("corrupt-ply-header", READ, "a PLY header with a damaged element count",
       lambda s: ["info", _text("bad_header.ply", "ply\nformat ascii 1.0\nelement vertex lots\nproperty float x\n"
                                "end_header\n")(s)], "bad_header.ply", "bad_header.ply", GUI_OPEN),
    _c("garbage-ply", READ, "binary garbage with the extension .ply",
       lambda s: ["info", _bytes("garbage.ply", np.random.default_rng(1).bytes(600))(s)], "garbage.ply",
       "is not a PLY file", GUI_OPEN),
    _c("garbage-pcd", READ, "binary garbage with the extension .pcd",
       lambda s: ["info", _bytes("garbage.pcd", np.random.default_rng(2).bytes(600))(s)], "garbage.pcd",
       "is not a PCD file", GUI_OPEN),
    _c("empty-file", READ, "an empty file (0 bytes)",
       lambda s: ["info", _bytes("empty.ply", b"")(s)], "empty.ply", "is empty", GUI_OPEN),
    _c("empty-cloud", READ, "a valid PLY with no points, given to clean",
       lambda s: ["clean", _cloud_file("no_points.ply", np.zeros((0, 3)))(s), "-o", "out.ply"], "no_points.ply",
       "holds no points", GUI_OPEN),
    _c("nan-coordinates", READ, "a cloud with a NaN coordinate",
       lambda s: ["info", _text("nan.xyz", "0 0 -4\n1 0 -4\nnan 1 -4\n")(s)], "nan.xyz", "NaN or infinite",
       GUI_OPEN),
    _c("infinite-coordinates", READ, "a cloud with an infinite coordinate",
       lambda s: ["info", _text("inf.csv", "x,y,z\n0,0,-4\n1,inf,-4\n")(s)], "inf.csv", "NaN or infinite",
       GUI_OPEN),
    _c("millimetres-as-metres", READ, "a cloud in millimetres read as metres (the default)",
       lambda s: ["clean", _cloud_file("cloud_mm.ply", _points() * 1000.0)(s), "-o", "out.ply", *OPEN_FILTERS],
       "cloud_mm.ply", "is it in millimetres? Use --units mm", GUI_OPEN_WARN, code=0),
    _c("metres-as-millimetres", READ, "a cloud in metres read with --units mm",
       lambda s: ["clean", s.cloud(), "--units", "mm", "-o", "out.ply", *OPEN_FILTERS], "cloud.ply",
       "is it in metres? Use --units m", "File > Open: the import dialog suggests the units from the extent; "
       "with the wrong ones chosen, a warning box with the same sentence", code=0),
    _c("truncated-las", READ, "a LAS cloud cut in half",
       lambda s: ["info", _truncated("cut.las", _write_las_as)(s)], "cut.las", "is truncated", GUI_OPEN),
    _c("garbage-las", READ, "binary garbage with the extension .las",
       lambda s: ["info", _bytes("garbage.las", np.random.default_rng(3).bytes(600))(s)], "garbage.las",
       "is not a LAS/LAZ file", GUI_OPEN),
    _c("truncated-laz", READ, "a LAZ (compressed LAS) cloud cut in half",
       lambda s: ["info", _truncated("cut.laz", _write_las_as)(s)], "cut.laz", "its points cannot be decoded",
       GUI_OPEN),
    _c("e57-without-points", READ, "an E57 file that holds no scan",
       lambda s: ["info", s.made("empty_scan.e57", _empty_e57)], "empty_scan.e57", "holds no scans", GUI_OPEN),
    _c("garbage-e57", READ, "binary garbage with the extension .e57",
       lambda s: ["info", _bytes("garbage.e57", np.random.default_rng(4).bytes(2048))(s)], "garbage.e57",
       "is not a readable E57 file", GUI_OPEN),
    _c("unknown-axes", READ, "--axes with an axis that does not exist",
       lambda s: ["info", s.cloud(), "--axes", "x,q"], "cloud.ply", "--axes needs FORWARD,UP",
       "the import dialog offers only the six axes and refuses forward = up"),
    _c("parallel-axes", READ, "--axes with forward and up along the same axis",
       lambda s: ["clean", s.cloud(), "--axes", "x,-x", "-o", "out.ply"], "cloud.ply", "two different axes",
       "the import dialog offers only the six axes and refuses forward = up"),
    _c("transform-file-short", READ, "--transform with a matrix file of 12 numbers (a 3x4 matrix)",
       lambda s: ["info", s.cloud(), "--transform", _text("matrix.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n")(s)],
       "matrix.txt", "holds 12 values", "Import dialog or Edit > Apply Transformation…: the same sentence"),
    _c("transform-not-affine", READ, "--transform whose last row is not 0 0 0 1",
       lambda s: ["info", s.sphere(), "--transform", "1,0,0,0,0,1,0,0,0,0,1,0,0,0,1,1"], "sphere.ply",
       "last row must be 0 0 0 1", "Import dialog or Edit > Apply Transformation…: the same sentence"),
    _c("axes-on-survey", READ, "--axes given with a survey (already in the hull frame)",
       lambda s: ["clean", _survey("survey_c", {})(s), "--axes", "x,z", "-o", "out.ply"], "survey_c/survey.json",
       "takes no --units, --axes or --transform", "the import dialog is not shown for surveys and projects"),
    _c("mesh-without-faces", READ, "a point cloud given where a mesh is needed (plan)",
       lambda s: ["plan", s.cloud(), "--views", "3", "-o", "m.json"], "cloud.ply", "holds no faces",
       "a PLY without faces opens as a cloud (that is what it is)"),
    # -- project safety ---------------------------------------------------------------------------
    _c("newer-project", SAFE, "a project saved by a newer HullPlanner",
       lambda s: ["info", _project_with("newer.hullproj", _newer)(s)], "newer.hullproj", "newer HullPlanner",
       GUI_OPEN),
    _c("damaged-project", SAFE, "a project archive cut in half",
       lambda s: ["clean", _truncated("cut.hullproj", _write_project_as)(s), "-o", "out.ply"], "cut.hullproj", "damaged", GUI_OPEN),
    _c("project-path-traversal", SAFE, "a project manifest naming an entry outside the archive (../../)",
       lambda s: ["info", _project_with("traversal.hullproj", _outside)(s)], "traversal.hullproj",
       "outside the project archive", GUI_OPEN),
    _c("project-pickle", SAFE, "a project array holding a pickle (code that would run on load)",
       lambda s: ["info", _project_with("pickle.hullproj", _pickled)(s)], "pickle.hullproj", "never loaded",
       GUI_OPEN),
    _c("survey-cloud-outside", SAFE, "a survey manifest whose cloud is ../cloud.ply (outside its folder)",
       lambda s: ["info", _survey("survey_a", {"cloud": "../cloud.ply"})(s)], "survey_a/survey.json",
       "outside its folder", GUI_OPEN),
    _c("survey-frames-outside", SAFE, "a survey manifest whose frames file is /etc/frames.npz",
       lambda s: ["info", _survey("survey_b", {"frames_file": "/etc/frames.npz"})(s)], "survey_b/survey.json",
       "outside its folder", GUI_OPEN),
    # -- steps -------------------------------------------------------------------------------------
    _c("crop-removes-everything", STEP, "a crop box beside the cloud: it would remove every point",
       lambda s: ["clean", s.cloud(), "--crop-box", "10,10,10,11,11,11", "-o", "out.ply"], "cloud.ply",
       "would remove every one of the 400 kept points",
       "Cleaning panel, Box or Lasso: a message box with the same kind of sentence; no edit is recorded"),
    _c("filters-remove-everything", STEP, "cleaning filters that remove every point of a sparse cloud",
       lambda s: ["clean", s.cloud(), "--no-outliers", "--no-cluster", "-o", "out.ply"], "cloud.ply",
       "would remove the last 400",
       "Cleaning panel, a filter or Auto clean: a message box with the same kind of sentence; no edit is recorded"),
    _c("too-few-points-component", STEP, "a component (shaft) labelled on only 6 points",
       lambda s: ["mesh", s.cloud(), "--components", _labels("labels.npy", (1, 6), (0, 394))(s), "-o", "mesh.ply"],
       "cloud.ply", "component 'shaft' has only 6 points; at least 10 are needed",
       "Meshing panel, Mesh: a message box with the same sentence at once; no worker starts"),
    _c("poisson-nothing", STEP, "a component (rudder) whose 200 points all lie at one place (a stuck echo)",
       lambda s: ["mesh", _cloud_file("stuck_echo.ply", np.r_[_points(), np.repeat([[0.0, 2.0, -4.0]], 200, 0)],
                                      sensor=True)(s),
                  "--components", _labels("stuck_labels.npy", (0, 400), (3, 200))(s), "-o", "mesh.ply"],
       "stuck_echo.ply", "Poisson reconstruction of 'rudder' can make no surface",
       "Meshing panel, Mesh: a message box with the same sentence at once; no worker starts (this input "
       "used to crash the meshing process inside open3d's Poisson)"),
    _c("gp-fewer-points-than-k", STEP, "a GP with k = 100 neighbours on a cloud of 20 points",
       lambda s: ["uncertainty", s.sphere(), _cloud_file("twenty.ply", _points(20))(s), "-o", "u.ply"],
       "twenty.ply", "so each vertex uses all of them",
       "Uncertainty panel: the result is shown and its status line ends with the same note", code=0),
    _c("unseeable-faces", STEP, "faces no collision-free view can see (a box top 10 cm below the water)",
       lambda s: ["plan", _box_at_surface(s), "--views", "4", "--method", "coverage", "-o", "m.json"],
       "box.ply", "cannot be seen from any collision-free view",
       "Planner panel: the plan is made; the summary shows the same sentence in red", code=0),
    _c("rrt-cannot-connect", STEP, "stations on both sides of a wall that spans the workspace",
       lambda s: ["tour", _wall(s), _stations("two_sides.csv", [[0, -2, -2], [1, -2, -2], [0, 2, -2]])(s),
                  WALL_BOX, "--rrt-time-limit", "0.2", "-o", "tour.json"],
       "two_sides.csv", "no collision-free path joins station",
       "Planner panel, Plan or Re-solve: a message box naming the stations; the plan is unchanged"),
    _c("station-in-hull", STEP, "a station placed on the hull itself",
       lambda s: ["tour", _wall(s), _stations("on_wall.csv", [[0, -2, -2], [0, 0, -2], [0, 2, -2]])(s),
                  WALL_BOX, "-o", "tour.json"], "on_wall.csv", "closer than the clearance",
       "Planner panel: a message box naming the station; the plan is unchanged"),
    _c("station-below-seafloor", STEP, "a station below the seafloor given with --seafloor-z",
       lambda s: ["tour", s.sphere(), _stations("deep.csv", [[3, 0, -4], [0, 3, -9.5], [-3, 0, -4]])(s),
                  "--seafloor-z", "-9", "-o", "tour.json"], "deep.csv", "is below the seafloor (z = -9 m)",
       "Planner panel: no view is sampled below the Seafloor z set there (plus half a metre)"),
    _c("rule-needs-variance", STEP, "plan a hull model by the uncertainty rule without a variance",
       lambda s: ["plan", s.sphere(), "--views", "3", "-o", "m.json"], "sphere.ply",
       "has no variance, and the uncertainty rule plans by the variance",
       "Planner panel: the uncertainty rules are disabled; their tooltip and the note under the rule say why "
       "(no Uncertainty step yet, or a model without survey points)"),
    # -- writing -----------------------------------------------------------------------------------
    _c("write-cloud", WRITE, "clean -o into a folder that does not exist",
       lambda s: ["clean", s.cloud(), "-o", "no_such_folder/clean.ply"], "no_such_folder/clean.ply",
       "its folder does not exist", GUI_NONE),
    _c("write-project", WRITE, "clean -o a project where a file stands in for the folder",
       lambda s: ["clean", s.cloud(), "-o", f"{s.a_file()}/clean.hullproj"], "notes.txt/clean.hullproj",
       "notes.txt is a file, not a folder",
       "File > Save As: a message box with the same sentence; the project stays unsaved (marked modified)"),
    _c("write-mesh", WRITE, "mesh -o a path that is an existing folder",
       lambda s: ["mesh", s.cloud(), "-o", s.made("meshes", lambda p: p.mkdir()), "--components", "auto"],
       "meshes", "is a folder", GUI_NONE),
    _c("write-component-meshes", WRITE, "mesh --components-out a file",
       lambda s: ["mesh", s.cloud(), "-o", "mesh.ply", "--components-out", s.a_file()], "notes.txt",
       "cannot be used as an output folder", GUI_NONE),
    _c("write-uncertainty", WRITE, "uncertainty -o into a folder that does not exist",
       lambda s: ["uncertainty", s.sphere(), s.cloud(), "-o", "no_such_folder/u.ply"], "no_such_folder/u.ply",
       "its folder does not exist", GUI_NONE),
    _c("write-mission", WRITE, "plan -o where a file stands in for the folder",
       lambda s: ["plan", s.sphere(), "--views", "3", "-o", f"{s.a_file()}/mission.json"],
       "notes.txt/mission.json", "is a file, not a folder", GUI_NONE),
    *[_c(f"write-export-{fmt}", WRITE, f"export --format {fmt} into a folder that does not exist",
         (lambda fmt, ext: lambda s: ["export", s.mission(), "--format", fmt, "-o", f"no_such_folder/mission.{ext}",
                                      "--origin", "42.36,-71.05,0", "--ship-heading", "90"])(fmt, ext),
         f"no_such_folder/mission.{ext}", "its folder does not exist",
         "Planner panel, Export…: a message box with the same sentence")
      for fmt, ext in [("hauv", "json"), ("csv", "csv"), ("qgc-wpl", "waypoints"), ("qgc-plan", "plan"),
                       ("html", "html")]],
    _c("export-cloud-format", WRITE, "export-cloud -o a format clouds are not written in",
       lambda s: ["export-cloud", s.project(), "-o", "kept.xyz"], "kept.xyz", "is written as .ply, .las, .laz",
       "File > Export > Kept cloud…: the dialog offers only PLY, LAS and LAZ"),
    _c("export-mesh-unknown-component", WRITE, "export-mesh --component that the project does not hold",
       lambda s: ["export-mesh", s.project(), "--component", "keel", "-o", "keel.ply"], "job.hullproj",
       "has no mesh called 'keel'", "File > Export > Component meshes…: offers the components the project has"),
    _c("write-exported-cloud", WRITE, "export-cloud -o into a folder that does not exist",
       lambda s: ["export-cloud", s.cloud(), "-o", "no_such_folder/kept.las"], "no_such_folder/kept.las",
       "its folder does not exist", "File > Export > Kept cloud…: a message box with the same sentence"),
    _c("write-tour", WRITE, "tour -o where a file stands in for the folder",
       lambda s: ["tour", s.sphere(), _stations("stations.csv", [[3, 0, -4], [0, 3, -4], [-3, 0, -4]])(s),
                  "-o", f"{s.a_file()}/tour.json"], "notes.txt/tour.json", "is a file, not a folder", GUI_NONE),
    _c("write-tsp-tour", WRITE, "tsp --tour-out into a folder that does not exist",
       lambda s: ["tsp", _text("four.tsp", TSP)(s), "--time-limit", "0.1", "--tour-out", "no_such_folder/four.tour"],
       "no_such_folder/four.tour", "its folder does not exist", GUI_NONE),
    _c("write-plots", WRITE, "evaluate --out (curves, plots) under a file",
       lambda s: ["evaluate", s.sphere(), s.cloud(), "--out", f"{s.a_file()}/evaluation"],
       "notes.txt/evaluation", "is a file, not a folder", GUI_NONE),
    _c("write-screenshot", WRITE, "the GUI's --screenshot into a file instead of a folder",
       lambda s: [s.sphere(), "--screenshot", f"{s.a_file()}/window.png"], "notes.txt/window.png",
       "is a file, not a folder",
       "this row is the GUI's own option, refused before the window opens; the menu's Save Screenshot… "
       "shows a message box with the image library's reason"),
    # -- sonar recordings (hullplanner import) -------------------------------------------------------
    _c("import-not-a-bag", READ, "import of a file that is not a ROS bag",
       lambda s: ["import", s.a_file(), "-o", "imported"], "notes.txt", "is not a ROS bag", GUI_IMPORT),
    _c("import-no-sonar", READ, "import of a bag without a sonar image topic",
       lambda s: ["import", _bag("nosonar.bag", with_sonar=False)(s), "-o", "imported"], "nosonar.bag",
       "has no sonar image topic", GUI_IMPORT),
    _c("import-vendor-type", READ, "import of a bag whose sonar is a vendor's own message type",
       lambda s: ["import", _vendor_bag("vendor.bag")(s), "-o", "imported"], "vendor.bag",
       "has no sonar image topic", GUI_IMPORT),
    _c("import-mismatched-type", READ, "import --sonar-topic naming a topic of another type",
       lambda s: ["import", _bag("good.bag")(s), "--sonar-topic", "/nav/odom", "-o", "imported"], "good.bag",
       "not sonar image messages", GUI_IMPORT),
    _c("import-no-nav", READ, "import of a bag without navigation",
       lambda s: ["import", _bag("nonav.bag", with_nav=False)(s), "-o", "imported"], "nonav.bag",
       "has no navigation topic", GUI_IMPORT),
    _c("import-outside-nav", READ, "import of a bag whose navigation ends before the first ping",
       lambda s: ["import", _bag("earlynav.bag", nav_period_s=0.2, nav_until_s=-0.1)(s), "-o", "imported"], "earlynav.bag",
       "outside the time span of the navigation", GUI_IMPORT),
    _c("import-some-outside-nav", READ, "import of a bag whose navigation stops half-way (pings dropped)",
       lambda s: ["import", _bag("halfnav.bag", nav_until_s=2.6)(s), "-o", "imported-half"], "halfnav.bag",
       "pings were dropped (6 outside navigation)", "File > Import Recording…: the status line counts the "
       "dropped pings", code=0),
    _c("import-truncated-bag", READ, "import of a ROS 1 bag cut in half",
       lambda s: ["import", _truncated("cut.bag", _write_bag_as)(s), "-o", "imported"], "cut.bag",
       "truncated or damaged", GUI_IMPORT),
    _c("import-truncated-mcap", READ, "import of a ROS 2 MCAP bag whose data file is cut in half",
       lambda s: ["import", _truncated_mcap("cut_mcap")(s), "-o", "imported"], "cut_mcap",
       "truncated or damaged", GUI_IMPORT),
    _c("import-mount-far", READ, "import --mount 30 m from the vehicle (centimetres typed as metres?)",
       lambda s: ["import", _bag("good.bag")(s), "--mount", "30,0,0,0,0,0", "-o", "imported"], "good.bag",
       "puts the sonar 30.0 m from the vehicle", GUI_IMPORT),
    _c("import-mount-in-hull", READ, "import --hull MESH with the sonar inside that hull",
       lambda s: ["import", _bag("good.bag")(s), "--hull", s.sphere(), "-o", "imported"], "good.bag",
       "puts the sonar inside the hull sphere.ply", GUI_IMPORT),
    _c("write-import", WRITE, "import -o under a file",
       lambda s: ["import", _bag("good.bag")(s), "-o", f"{s.a_file()}/survey"], "notes.txt/survey",
       "is a file, not a folder", GUI_IMPORT),
    _c("write-survey", WRITE, "simulate --out under a file",
       lambda s: ["simulate", "--preset", "nantucket", "--out", f"{s.a_file()}/survey"], "notes.txt/survey",
       "is a file, not a folder", GUI_NONE),
]


# ----------------------------------------------------------------------------- running


@dataclass
class Outcome:
    code: int
    stderr: str
    argv: list[str]


def run_case(case: Case, scratch: Scratch) -> Outcome:
    """Build the case's input and run the CLI in the scratch folder (relative names)."""
    from hullplanner_app.cli import main

    before = Path.cwd()
    os.chdir(scratch.folder)
    try:
        argv = case.argv(scratch)
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            try:
                code = main(list(argv))
            except SystemExit as exc:  # argparse
                code = int(exc.code or 0)
    finally:
        os.chdir(before)
    return Outcome(code, err.getvalue().strip(), list(argv))


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _command(argv: list[str]) -> str:
    return "hullplanner " + " ".join(a if a and " " not in a else repr(a) for a in argv)


def render(outcomes: list[tuple[Case, Outcome]]) -> str:
    lines = ["# Bad inputs and what the user sees", "",
             "Every row was run; the sentences are captured from the CLI, not typed in (issue 8). "
             "A refusal exits with status 2 and prints one sentence on stderr that names the file "
             "(or the step and the place); a warning prints one line starting `Warning:`, the command "
             "goes on and exits 0 (with `--json` the warnings are also in the object's `warnings` list). "
             "The GUI shows the same sentences in a message box and keeps the open project as it was.", "",
             "Regenerate after changing a message (the test `tests/core/test_bad_inputs.py` runs the same rows):", "",
             "```", "PYTHONPATH=. python -m tests.bad_inputs          # rewrites docs/bad_inputs.md",
             "PYTHONPATH=. python -m tests.bad_inputs --check  # fails if this file is stale", "```", ""]
    group = None
    for case, out in outcomes:
        if case.group != group:
            group = case.group
            lines += ["", f"## {group}", "", "| Bad input | Command | Exit | What the CLI prints | GUI |",
                      "|---|---|---|---|---|"]
        lines.append(f"| {_cell(case.what)} | `{_cell(_command(out.argv))}` | {out.code} | {_cell(out.stderr)} "
                     f"| {_cell(case.gui)} |")
    lines += ["", "Also checked elsewhere: random and mutated files of every format (tests/core/test_fileio.py, "
              "Hypothesis), a save killed mid-write (tests/core/test_project.py), a disk that fills during a write "
              "(tests/core/test_bad_inputs.py), a meshing worker that dies (tests/ui/test_cleaning_meshing.py).", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import tempfile

    parser = argparse.ArgumentParser(description="Run every bad input and write docs/bad_inputs.md")
    parser.add_argument("--out", type=Path, default=DOC)
    parser.add_argument("--check", action="store_true", help="only compare with the existing document")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="hullplanner-bad-") as folder:
        scratch = Scratch(Path(folder))
        outcomes = [(case, run_case(case, scratch)) for case in CASES]
    text = render(outcomes)
    if args.check:
        stale = not args.out.exists() or args.out.read_text() != text
        print(f"{args.out} is {'stale' if stale else 'up to date'}")
        return int(stale)
    args.out.write_text(text)
    print(f"wrote {args.out} ({len(outcomes)} bad inputs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
