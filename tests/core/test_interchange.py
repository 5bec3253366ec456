"""Clouds and meshes to and from the other tools (issue 13, sections 2 and 3's import transform).

Files are written with the other tools' own libraries (laspy, pye57, open3d) and read
through the app's reader and CLI; exports are read back with those libraries.
"""

from __future__ import annotations

import json
import types

import laspy
import numpy as np
import open3d as o3d
import pytest

from hullplanner_app.cli import main
from hullplanner_app.core.document.documents import open_document
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.io.fileio import read_any, read_cloud, read_mesh, write_cloud, write_mesh
from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh
from hullplanner_app.core.io.import_transform import ImportTransform, parse_axes, parse_matrix, suggest_units
from hullplanner_app.core.document.project import Project
from hullplanner_app.core.document.results import COMPONENT_PREFIX, FINAL_MESH


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _points(n=300, seed=0):
    return np.random.default_rng(seed).normal(size=(n, 3)) * [3.0, 8.0, 2.0] + [0.0, 0.0, -5.0]


def _box_mesh(size=(2.0, 6.0, 1.0), at=(0.0, 0.0, -3.0)) -> TriangleMesh:
    box = o3d.geometry.TriangleMesh.create_box(*size)
    box.translate(np.array(at) - np.array(size) / 2)
    return TriangleMesh(np.asarray(box.vertices), np.asarray(box.triangles))


# ----------------------------------------------------------------------------- LAS / LAZ in


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_las_written_by_laspy_reads_with_scaled_coordinates_16_bit_intensity_and_sensor(tmp_path, ext):
    points = _points() + [412_345.0, 5_123_456.0, 0.0]  # UTM-like: needs the header's offset
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets, header.scales = [412_000.0, 5_123_000.0, 0.0], [0.001, 0.001, 0.001]
    header.add_extra_dims([laspy.ExtraBytesParams(name=f"sensor_{a}", type=np.float64) for a in "xyz"])
    las = laspy.LasData(header)
    las.x, las.y, las.z = points.T
    las.intensity = np.linspace(0, 65535, len(points)).astype(np.uint16)
    sensor = points + [0.0, 0.0, -2.0]
    for i, a in enumerate("xyz"):
        las[f"sensor_{a}"] = sensor[:, i]
    las.write(tmp_path / f"scan.{ext}")

    cloud = read_cloud(tmp_path / f"scan.{ext}")
    assert len(cloud) == len(points)
    assert np.abs(cloud.points - points).max() <= 0.0006  # 1 mm quantisation
    intensity = cloud.attributes["intensity"]
    assert intensity.dtype == np.uint8 and intensity[0] == 0 and intensity[-1] == 255
    assert abs(int(intensity[len(points) // 2]) - 128) <= 1
    np.testing.assert_allclose(cloud.attributes["sensor"], sensor, atol=1e-9)


def test_las_with_8_bit_intensity_keeps_it_as_it_is(tmp_path):
    las = laspy.LasData(laspy.LasHeader(point_format=0, version="1.2"))
    points = _points(50)
    las.x, las.y, las.z = points.T
    las.intensity = np.arange(50, dtype=np.uint16) * 5  # 0..245: an 8-bit sensor value
    las.write(tmp_path / "eight.las")
    assert (read_cloud(tmp_path / "eight.las").attributes["intensity"] == np.arange(50) * 5).all()


def test_las_without_intensity_and_with_cloudcompare_scalar_fields(tmp_path):
    """Intensity all 0 means none was recorded (no threshold then removes every point); a
    CloudCompare scalar field name with spaces becomes an attribute name PLY can hold."""
    header = laspy.LasHeader(point_format=0, version="1.2")
    header.add_extra_dims([laspy.ExtraBytesParams(name="Original cloud index", type=np.int32)])
    las = laspy.LasData(header)
    las.x, las.y, las.z = _points(40).T
    las["Original cloud index"] = np.arange(40)
    las.write(tmp_path / "cc.las")
    cloud = read_cloud(tmp_path / "cc.las")
    assert "intensity" not in cloud.attributes
    assert (cloud.attributes["Original_cloud_index"] == np.arange(40)).all()
    write_cloud(tmp_path / "cc.ply", cloud)  # the name is a valid PLY property
    assert (read_cloud(tmp_path / "cc.ply").attributes["Original_cloud_index"] == np.arange(40)).all()


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_cloud_written_as_las_keeps_intensity_sensor_and_attributes(tmp_path, ext):
    points = _points()
    cloud = PointCloud(points, {"intensity": np.arange(300).astype(np.uint8),
                                "sensor": (points + [0, 0, -2]).astype(np.float32),
                                "frame": np.arange(300, dtype=np.int32) // 3})
    write_cloud(tmp_path / f"out.{ext}", cloud)
    las = laspy.read(tmp_path / f"out.{ext}")  # another reader: the file is standard LAS
    assert las.header.point_count == 300
    assert (las.intensity == np.arange(300).astype(np.uint8).astype(np.uint16) * 257).all()
    assert {"sensor_x", "sensor_y", "sensor_z", "frame"} <= set(las.point_format.extra_dimension_names)
    back = read_cloud(tmp_path / f"out.{ext}")
    assert np.abs(back.points - points).max() < 1e-4
    assert (back.attributes["intensity"] == cloud.attributes["intensity"]).all()
    assert (back.attributes["sensor"] == cloud.attributes["sensor"]).all()
    assert (back.attributes["frame"] == cloud.attributes["frame"]).all()


# ----------------------------------------------------------------------------- E57 in


def test_e57_scans_merge_with_their_poses_intensity_limits_and_scanner_positions(tmp_path):
    import pye57

    local = _points(100) * 0.2
    quarter = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]  # 90 degrees about z: (x, y) -> (-y, x)
    limits = types.SimpleNamespace(intensityMinimum=0.0, intensityMaximum=2000.0, xMinimum=-9.0, xMaximum=9.0,
                                   yMinimum=-9.0, yMaximum=9.0, zMinimum=-9.0, zMaximum=9.0)
    e57 = pye57.E57(str(tmp_path / "two.e57"), mode="w")
    e57.write_scan_raw({"cartesianX": local[:, 0], "cartesianY": local[:, 1], "cartesianZ": local[:, 2],
                        "intensity": np.linspace(0.0, 1000.0, 100)},
                       rotation=np.array(quarter), translation=np.array([10.0, 0.0, -2.0]), scan_header=limits)
    e57.write_scan_raw({"cartesianX": local[:, 0], "cartesianY": local[:, 1], "cartesianZ": local[:, 2],
                        "intensity": np.linspace(0.0, 1000.0, 100)},
                       rotation=np.array([1.0, 0.0, 0.0, 0.0]), translation=np.array([0.0, 5.0, -2.0]))
    e57.close()

    kind, cloud = read_any(tmp_path / "two.e57")
    assert kind == "cloud" and len(cloud) == 200
    rotated = np.column_stack([-local[:, 1], local[:, 0], local[:, 2]]) + [10.0, 0.0, -2.0]
    np.testing.assert_allclose(cloud.points[:100], rotated, atol=1e-5)  # single-precision in the file
    np.testing.assert_allclose(cloud.points[100:], local + [0.0, 5.0, -2.0], atol=1e-5)
    np.testing.assert_allclose(cloud.attributes["sensor"][:100], [[10.0, 0.0, -2.0]] * 100)
    np.testing.assert_allclose(cloud.attributes["sensor"][100:], [[0.0, 5.0, -2.0]] * 100)
    intensity = cloud.attributes["intensity"]
    assert intensity[99] == 128  # 1000 of the file's limits 0-2000
    assert intensity[199] == 255  # the second scan has no limits: its own range
    assert (cloud.attributes["scan"] == np.repeat([0, 1], 100)).all()


def test_e57_without_scans_is_one_sentence(tmp_path):
    import pye57

    pye57.E57(str(tmp_path / "none.e57"), mode="w").close()
    with pytest.raises(InputError, match=r"none\.e57: holds no scans"):
        read_cloud(tmp_path / "none.e57")


# ----------------------------------------------------------------------------- the import transform


def test_axes_and_matrix_parse_and_refuse():
    assert parse_axes("x,z") == ("x", "z") and parse_axes("-X, +z") == ("-x", "z")
    for bad in ("x,x", "x,-x", "q,z", "x", "x,y,z", "xy,z"):
        with pytest.raises(InputError, match="--axes needs FORWARD,UP"):
            parse_axes(bad)
    np.testing.assert_array_equal(parse_matrix(",".join(map(str, np.eye(4).ravel()))), np.eye(4))
    with pytest.raises(InputError, match="singular"):
        parse_matrix("0,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1")
    with pytest.raises(InputError, match="16 numbers"):
        parse_matrix("1,2,3")


def test_suggested_units_come_from_the_extent():
    assert suggest_units(_points() * 1000.0) == "mm"
    assert suggest_units(_points()) == "m"


def test_x_forward_millimetre_mesh_becomes_the_y_forward_metre_mesh(tmp_path, capsys):
    """A CAD model: x forward, z up, in millimetres. After --units mm --axes x,z it is
    the hull-frame mesh (y forward, x starboard = CAD's -y) in metres, outward normals kept."""
    hull = _box_mesh(size=(2.0, 6.0, 1.0))  # hull frame: 6 m long along y
    cad = TriangleMesh(np.column_stack([hull.vertices[:, 1], -hull.vertices[:, 0], hull.vertices[:, 2]]) * 1000.0,
                       hull.faces)
    write_mesh(tmp_path / "cad.stl", cad)
    code, out, err = _run(capsys, "export-mesh", tmp_path / "cad.stl", "--units", "mm", "--axes", "x,z",
                          "-o", tmp_path / "hull.ply", "--json")
    assert code == 0, err
    assert json.loads(out)["triangles"] == hull.n_triangles
    back = o3d.io.read_triangle_mesh(str(tmp_path / "hull.ply"))
    lo, hi = np.asarray(back.vertices).min(axis=0), np.asarray(back.vertices).max(axis=0)
    np.testing.assert_allclose(hi - lo, [2.0, 6.0, 1.0], atol=1e-5)  # 6 m along y, forward
    np.testing.assert_allclose(np.asarray(back.vertices), hull.vertices[_vertex_order(back, hull)], atol=1e-5)
    assert _signed_volume(np.asarray(back.vertices), np.asarray(back.triangles)) > 0  # still outward


def _vertex_order(o3d_mesh, mesh):
    got = np.round(np.asarray(o3d_mesh.vertices), 4)
    want = {tuple(v): i for i, v in enumerate(np.round(mesh.vertices, 4))}
    return [want[tuple(v)] for v in got]


def _signed_volume(vertices, faces) -> float:
    v = vertices[faces]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def test_a_mirroring_matrix_reverses_the_winding_and_a_translation_is_in_metres(tmp_path):
    write_mesh(tmp_path / "box.ply", _box_mesh())
    (tmp_path / "mirror.txt").write_text("-1 0 0 0\n0 1 0 0\n0 0 1 0.5\n0 0 0 1\n")  # CloudCompare's layout
    transform = ImportTransform(units="cm", matrix=tuple(parse_matrix(str(tmp_path / "mirror.txt")).ravel()))
    mesh = read_mesh(tmp_path / "box.ply", units=transform)
    box = _box_mesh()
    np.testing.assert_allclose(mesh.vertices, box.vertices * [-0.01, 0.01, 0.01] + [0, 0, 0.5])
    assert _signed_volume(mesh.vertices, mesh.faces) > 0  # mirrored, yet outward


def test_cloud_import_transform_moves_sensor_and_is_recorded_in_the_saved_project(tmp_path):
    points = _points()
    sensor = points + [0.0, 0.0, -2.0]  # the scanner 2 m below each point in the file's frame
    write_cloud(tmp_path / "scan.ply", PointCloud(points * 100.0, {"sensor": (sensor * 100.0).astype(np.float32)}))
    transform = ImportTransform(units="cm", forward="x", up="z",
                                matrix=(1, 0, 0, 0, 0, 1, 0, 2.0, 0, 0, 1, 0, 0, 0, 0, 1))
    doc = open_document(tmp_path / "scan.ply", units=transform)
    expected = np.column_stack([-points[:, 1], points[:, 0], points[:, 2]]) + [0.0, 2.0, 0.0]
    np.testing.assert_allclose(doc.project.cloud.points, expected, atol=1e-9)
    np.testing.assert_allclose(doc.project.cloud.attributes["sensor"], expected + [0, 0, -2.0], atol=1e-4)
    doc.project.save(tmp_path / "job.hullproj")
    record = Project.load(tmp_path / "job.hullproj").source["import_transform"]
    assert record["file"].endswith("scan.ply") and record["units"] == "cm"
    assert (record["forward"], record["up"]) == ("x", "z")
    assert ImportTransform.from_record(record) == transform
    assert np.allclose(np.array(record["affine"]), transform.affine())


def test_info_and_clean_take_the_import_options_from_the_cli(tmp_path, capsys):
    write_cloud(tmp_path / "scan.ply", PointCloud(_points() * 1000.0, {"intensity": np.full(300, 90, np.uint8)}))
    code, out, err = _run(capsys, "info", tmp_path / "scan.ply", "--units", "mm", "--axes=-y,z", "--transform",
                          "1,0,0,0, 0,1,0,0, 0,0,1,-1, 0,0,0,1", "--json")
    assert code == 0, err
    figures = json.loads(out)
    assert figures["import_transform"]["forward"] == "-y"
    assert figures["import_transform"]["matrix"][2][3] == -1.0
    span = np.ptp(_points(), axis=0)
    np.testing.assert_allclose(figures["bbox_m"], span, atol=1e-3)  # -y forward: a half turn, same extent


# ----------------------------------------------------------------------------- exports through the CLI


def _project_with_meshes(tmp_path) -> str:
    points = _points()
    project = Project("job")
    project.set_cloud(PointCloud(points, {"intensity": np.arange(300).astype(np.uint8),
                                          "sensor": (points + [0, 0, -2]).astype(np.float32)}))
    keep = np.ones(300, bool)
    keep[:100] = False
    project.replace_layer("keep", keep, "threshold", "Threshold")
    hull, rudder = _box_mesh(), _box_mesh(size=(0.2, 1.0, 2.0), at=(0.0, -4.0, -3.0))
    project.meshes[COMPONENT_PREFIX + "hull"] = hull
    project.meshes[COMPONENT_PREFIX + "port rudder"] = rudder
    project.meshes[FINAL_MESH] = TriangleMesh.concatenate([hull, rudder])
    return str(project.save(tmp_path / "job.hullproj"))


@pytest.mark.parametrize("ext", ["las", "laz", "ply"])
def test_export_cloud_writes_the_kept_points_with_intensity(tmp_path, capsys, ext):
    project = _project_with_meshes(tmp_path)
    code, out, err = _run(capsys, "export-cloud", project, "-o", tmp_path / f"kept.{ext}", "--json")
    assert code == 0, err
    figures = json.loads(out)
    assert figures["points"] == 200 and figures["points_total"] == 300 and "intensity" in figures["attributes"]
    if ext == "ply":
        back = o3d.io.read_point_cloud(str(tmp_path / "kept.ply"))
        np.testing.assert_allclose(np.asarray(back.points), _points()[100:], atol=1e-12)
    else:
        las = laspy.read(tmp_path / f"kept.{ext}")
        np.testing.assert_allclose(las.xyz, _points()[100:], atol=1e-4)
        assert (las.intensity == np.arange(100, 300).astype(np.uint8).astype(np.uint16) * 257).all()


def test_export_mesh_final_one_component_and_all_components(tmp_path, capsys):
    project = _project_with_meshes(tmp_path)
    code, out, err = _run(capsys, "export-mesh", project, "-o", tmp_path / "final.obj", "--json")
    assert code == 0, err
    figures = json.loads(out)
    assert figures["mesh"] == FINAL_MESH and figures["triangles"] == 24
    assert len(o3d.io.read_triangle_mesh(str(tmp_path / "final.obj")).triangles) == 24

    code, out, err = _run(capsys, "export-mesh", project, "--component", "port rudder", "-o", tmp_path / "r.stl",
                          "--json")
    assert code == 0, err
    rudder = o3d.io.read_triangle_mesh(str(tmp_path / "r.stl"))
    np.testing.assert_allclose(rudder.get_max_bound() - rudder.get_min_bound(), [0.2, 1.0, 2.0], atol=1e-6)

    code, out, err = _run(capsys, "export-mesh", project, "--all-components", tmp_path / "parts", "--format", "stl",
                          "--json")
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "parts").iterdir()) == ["hull.stl", "port_rudder.stl"]
    assert [c["triangles"] for c in json.loads(out)["components"]] == [12, 12]


def test_export_mesh_needs_an_output(tmp_path, capsys):
    code, _, err = _run(capsys, "export-mesh", _project_with_meshes(tmp_path))
    assert code == 2 and "needs -o OUT" in err and len(err.strip().splitlines()) == 1


def test_apply_transformation_is_one_undo_step_that_survives_saving(tmp_path):
    points = _points()
    project = Project("job")
    project.set_cloud(PointCloud(points.copy(), {"sensor": (points + [0, 0, -2]).astype(np.float32)}))
    project.meshes[FINAL_MESH] = _box_mesh()
    turn = np.array([[0.0, -1, 0, 1], [1, 0, 0, 0], [0, 0, 1, -0.5], [0, 0, 0, 1]])
    assert project.apply_transform(np.eye(4)) is None  # the identity is no edit
    project.apply_transform(turn)
    moved = np.column_stack([1.0 - points[:, 1], points[:, 0], points[:, 2] - 0.5])
    np.testing.assert_allclose(project.cloud.points, moved, atol=1e-12)
    np.testing.assert_allclose(project.layers["points"], moved, atol=1e-12)  # the layer is the cloud
    np.testing.assert_allclose(project.meshes[FINAL_MESH].vertices[:, 1], _box_mesh().vertices[:, 0])
    project.save(tmp_path / "job.hullproj")
    again = Project.load(tmp_path / "job.hullproj")
    np.testing.assert_allclose(again.cloud.points, moved, atol=1e-12)
    assert again.undo().kind == "transform"
    np.testing.assert_allclose(again.cloud.points, points, atol=1e-12)
    np.testing.assert_allclose(again.cloud.attributes["sensor"], points + [0, 0, -2], atol=1e-5)
    np.testing.assert_allclose(again.meshes[FINAL_MESH].vertices, _box_mesh().vertices, atol=1e-12)
    again.redo()
    np.testing.assert_allclose(again.cloud.points, moved, atol=1e-12)


def test_the_last_units_win_when_they_fit_the_extent():
    pts = _points() * 500.0  # about 5,000 units long: a 50 m hull in cm or a 5 m model in mm
    assert suggest_units(pts, preferred="cm") == "cm"
    assert suggest_units(pts, preferred="m") == "mm"
    assert suggest_units(_points(), preferred="mm") == "m"  # metres fit, millimetres would not
