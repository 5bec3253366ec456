"""Reading and writing clouds and meshes: every format, every writer, every error a user can hit."""

from __future__ import annotations

import io
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.io.fileio import (extent_warning, read_any, read_cloud, read_mesh, write_cloud,
                                         write_mesh)
from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh

# ----------------------------------------------------------------------------- fixtures written by hand

ASCII_PLY = """ply
format ascii 1.0
comment made by hand
comment truth_names {"0": "hull", "1": "rudder"}
comment component_names {"0": "hull", "1": "rudder"}
element vertex 5
property float x
property float y
property float z
property uchar intensity
property double sensor_x
property double sensor_y
property double sensor_z
property float nx
property float ny
property float nz
element face 2
property list uchar int vertex_indices
property int component
end_header
0 0 0 10 0 0 5 0 0 1
1 0 0 20 1 0 5 0 0 1
1 1 0 30 1 1 5 0 0 1
0 1 0 40 0 1 5 0 0 1
2 2 1 50 2 2 5 0 1 0
4 0 1 2 3 1
3 1 2 4 0
"""

OBJ = """# exported by hand
mtllib hull.mtl
o hull
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0 1.0
vt 0 0
vt 1 0
vn 0 0 1
usemtl steel
s off
f 1/1/1 2/2/1 3/1/1 4//1
v 0 0 1
f -1 1 2
l 1 2
"""

ASCII_STL = """solid part
facet normal 0 0 1
 outer loop
  vertex 0 0 0
  vertex 1 0 0
  vertex 1 1 0
 endloop
endfacet
facet normal 0 0 1
 outer loop
  vertex 0 0 0
  vertex 1 1 0
  vertex 0 1 0
 endloop
endfacet
endsolid part
"""

OFF = """OFF
# a quad and a triangle
5 2 0
0 0 0
1 0 0
1 1 0
0 1 0
0 0 1
4 0 1 2 3
3 0 1 4
"""

PCD_HEAD = """# .PCD v0.7 - Point Cloud Data file format
VERSION 0.7
FIELDS {fields}
SIZE {sizes}
TYPE {types}
COUNT {counts}
WIDTH {n}
HEIGHT 1
VIEWPOINT 0 0 0 1 0 0 0
POINTS {n}
DATA {data}
"""

ASCII_PCD = PCD_HEAD.format(fields="x y z intensity", sizes="4 4 4 4", types="F F F F", counts="1 1 1 1",
                            n=3, data="ascii") + "1 2 3 10\n4 5 6 20\n7 8 9 30\n"


def binary_pcd(points, intensity, normals) -> bytes:
    head = PCD_HEAD.format(fields="x y z intensity normal_x normal_y normal_z", sizes="4 4 4 1 4 4 4",
                           types="F F F U F F F", counts="1 1 1 1 1 1 1", n=len(points), data="binary")
    record = np.zeros(len(points), [("p", "<f4", 3), ("i", "u1"), ("n", "<f4", 3)])
    record["p"], record["i"], record["n"] = points, intensity, normals
    return head.encode() + record.tobytes()


def compressed_pcd(points) -> bytes:
    """binary_compressed with literal LZF runs (each at most 32 bytes): fields stored one after another."""
    raw = np.ascontiguousarray(np.asarray(points, "<f4").T).tobytes()
    packed = b"".join(bytes([len(raw[i:i + 32]) - 1]) + raw[i:i + 32] for i in range(0, len(raw), 32))
    head = PCD_HEAD.format(fields="x y z", sizes="4 4 4", types="F F F", counts="1 1 1", n=len(points),
                           data="binary_compressed")
    return head.encode() + struct.pack("<II", len(packed), len(raw)) + packed


def binary_stl(triangles, header=b"solid looks like ascii but is binary") -> bytes:
    record = np.zeros(len(triangles), [("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    record["v"] = triangles
    return header.ljust(80, b" ") + struct.pack("<I", len(triangles)) + record.tobytes()


def big_endian_ply(vertices, polygons) -> bytes:
    """Binary big-endian, a quad and a triangle (the mixed-size path), faces as 'vertex_index'."""
    head = ("ply\nformat binary_big_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\n"
            "property float z\nproperty short depth\nelement face {}\nproperty list uchar uint vertex_index\n"
            "property uchar component\nend_header\n").format(len(vertices), len(polygons))
    body = b"".join(struct.pack(">fffh", *v, i) for i, v in enumerate(vertices))
    body += b"".join(struct.pack(f">B{len(p)}IB", len(p), *p, 7) for p in polygons)
    return head.encode() + body


def npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def npy_bytes(array) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


@pytest.fixture
def put(tmp_path):
    """put(name, content) writes a file in tmp_path and returns its path."""
    def write(name, content):
        path = tmp_path / name
        path.write_bytes(content.encode() if isinstance(content, str) else content)
        return path
    return write


def sample_cloud(n=50, seed=0) -> PointCloud:
    rng = np.random.default_rng(seed)
    attributes = {
        "intensity": rng.integers(0, 256, n).astype(np.uint8),
        "echo": rng.random(n).astype(np.float32),
        "range": rng.random(n),
        "frame": np.arange(n, dtype=np.int64) * 3,
        "beam": rng.integers(-5, 5, n).astype(np.int16),
        "bin": rng.integers(0, 60000, n).astype(np.uint16),
        "ping": rng.integers(-2**31, 2**31 - 1, n).astype(np.int32),
        "stamp": rng.integers(0, 2**32 - 1, n).astype(np.uint32),
        "side": rng.integers(-100, 100, n).astype(np.int8),
        "keep": rng.random(n) > 0.5,
        "huge": np.array([2**40 + i for i in range(n)], dtype=np.int64),
        "sensor": rng.normal(size=(n, 3)),
        "normal": rng.normal(size=(n, 3)).astype(np.float32),
        "truth": rng.integers(0, 3, n).astype(np.uint8),
    }
    return PointCloud(rng.normal(size=(n, 3)) * 40, attributes, {0: "hull", 1: "rudder", 2: "speckle"})


def sample_mesh() -> TriangleMesh:
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1.0 / 3.0]])
    faces = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    return TriangleMesh(vertices * 12.345, faces, {"thickness": np.linspace(1, 2, 5).astype(np.float32)},
                        {"component": np.array([0, 0, 1, 1], np.int32), "checked": np.array([1, 0, 1, 0], bool)},
                        {0: "hull", 1: "propeller"})


# ----------------------------------------------------------------------------- round trips


def test_cloud_round_trip_keeps_every_array_dtype_and_name(tmp_path):
    cloud = sample_cloud()
    write_cloud(tmp_path / "survey.ply", cloud)
    back = read_cloud(tmp_path / "survey.ply")
    np.testing.assert_array_equal(back.points, cloud.points)
    assert set(back.attributes) == set(cloud.attributes)
    for name, array in cloud.attributes.items():
        assert back.attributes[name].dtype == array.dtype, name  # bool and int64 restored from a comment
        np.testing.assert_array_equal(back.attributes[name], array, err_msg=name)
    assert back.truth_names == cloud.truth_names


def test_cloud_ply_is_standard_binary_ply_readable_by_open3d(tmp_path):
    o3d = pytest.importorskip("open3d")
    cloud = sample_cloud()
    write_cloud(tmp_path / "survey.ply", cloud)
    assert (tmp_path / "survey.ply").read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    np.testing.assert_allclose(np.asarray(o3d.io.read_point_cloud(str(tmp_path / "survey.ply")).points), cloud.points)


def test_mesh_ply_round_trip_keeps_attributes_and_component_names(tmp_path):
    mesh = sample_mesh()
    write_mesh(tmp_path / "hull.ply", mesh)
    back = read_mesh(tmp_path / "hull.ply")
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    assert back.component_names == {0: "hull", 1: "propeller"}
    for name, array in [*mesh.vertex_attributes.items(), *mesh.face_attributes.items()]:
        got = {**back.vertex_attributes, **back.face_attributes}[name]
        assert got.dtype == array.dtype
        np.testing.assert_array_equal(got, array)


def test_obj_round_trip_is_exact(tmp_path):
    mesh = sample_mesh()
    write_mesh(tmp_path / "hull.obj", mesh)
    back = read_mesh(tmp_path / "hull.obj")
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)


def test_stl_round_trip_keeps_triangles_to_float32(tmp_path):
    mesh = sample_mesh()
    write_mesh(tmp_path / "hull.stl", mesh)
    assert not (tmp_path / "hull.stl").read_bytes().startswith(b"solid")
    back = read_mesh(tmp_path / "hull.stl")
    assert len(back.vertices) == 5 and back.n_triangles == 4  # shared corners merged again
    expected = mesh.vertices[mesh.faces].astype(np.float32)
    np.testing.assert_array_equal(back.vertices[back.faces], expected)


def test_writes_are_atomic_and_replace_the_old_file(tmp_path):
    target = tmp_path / "survey.ply"
    write_cloud(target, sample_cloud(10, seed=1))
    write_cloud(target, sample_cloud(20, seed=2))
    assert len(read_cloud(target)) == 20
    assert [p.name for p in tmp_path.iterdir()] == ["survey.ply"]  # no .part left behind


def test_large_binary_ply_round_trip_keeps_points_and_attributes(tmp_path):
    # speed is measured in benchmarks/bench_interchange.py (1 M points), not here
    n = 200_000
    rng = np.random.default_rng(3)
    cloud = PointCloud(rng.normal(size=(n, 3)) * 50, {"intensity": rng.integers(0, 255, n).astype(np.uint8),
                                                      "sensor": rng.normal(size=(n, 3))})
    write_cloud(tmp_path / "big.ply", cloud)
    back = read_cloud(tmp_path / "big.ply")
    np.testing.assert_array_equal(back.points, cloud.points)
    np.testing.assert_array_equal(back.attributes["intensity"], cloud.attributes["intensity"])
    np.testing.assert_allclose(back.attributes["sensor"], cloud.attributes["sensor"], rtol=1e-6)


# ----------------------------------------------------------------------------- reading each format


def test_ascii_ply_mesh_fans_polygons_and_keeps_attributes(put):
    mesh = read_mesh(put("hand.ply", ASCII_PLY))
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [1, 2, 4]])
    np.testing.assert_array_equal(mesh.face_attributes["component"], [1, 1, 0])
    assert mesh.component_names == {0: "hull", 1: "rudder"}
    assert mesh.vertex_attributes["intensity"].dtype == np.uint8
    assert mesh.vertex_attributes["sensor"].shape == (5, 3)


def test_ply_mesh_read_as_cloud_gives_vertices_with_grouped_attributes(put):
    cloud = read_cloud(put("hand.ply", ASCII_PLY))
    assert len(cloud) == 5
    np.testing.assert_array_equal(cloud.attributes["intensity"], [10, 20, 30, 40, 50])
    np.testing.assert_array_equal(cloud.attributes["sensor"][4], [2, 2, 5])
    np.testing.assert_array_equal(cloud.attributes["normal"][4], [0, 1, 0])
    assert set(cloud.attributes) == {"intensity", "sensor", "normal"}
    assert cloud.truth_names == {0: "hull", 1: "rudder"}


def test_big_endian_ply_with_mixed_polygons(put):
    vertices = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 2)]
    mesh = read_mesh(put("be.ply", big_endian_ply(vertices, [(0, 1, 2, 3), (0, 1, 4)])))
    np.testing.assert_array_equal(mesh.vertices, vertices)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [0, 1, 4]])
    np.testing.assert_array_equal(mesh.face_attributes["component"], [7, 7, 7])
    np.testing.assert_array_equal(mesh.vertex_attributes["depth"], [0, 1, 2, 3, 4])


def test_obj_with_quads_texture_normals_and_negative_indices(put):
    mesh = read_mesh(put("hull.obj", OBJ))
    assert len(mesh.vertices) == 5
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [4, 0, 1]])


@pytest.mark.parametrize("kind", ["ascii", "binary"])
def test_stl_is_merged_into_an_indexed_mesh(put, kind):
    triangles = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0], [1, 1, 0], [0, 1, 0]]], float)
    content = ASCII_STL if kind == "ascii" else binary_stl(triangles)  # binary header starts with 'solid'
    mesh = read_mesh(put("part.stl", content))
    assert len(mesh.vertices) == 4 and mesh.n_triangles == 2
    np.testing.assert_array_equal(mesh.vertices[mesh.faces], triangles)


def test_stl_merge_is_exact_even_when_the_vertex_hash_collides(put, monkeypatch):
    triangles = np.random.default_rng(5).normal(size=(30, 3, 3))
    triangles[1:, 0] = triangles[0, 0]  # every triangle shares one corner
    path = put("part.stl", binary_stl(triangles))
    fast = read_mesh(path)
    monkeypatch.setattr("hullplanner_app.core.io.fileio._HASH", (0, 0, 0))  # every corner collides
    slow = read_mesh(path)
    for mesh in (fast, slow):
        assert len(mesh.vertices) == 3 + 29 * 2
        np.testing.assert_array_equal(mesh.vertices[mesh.faces], triangles.astype(np.float32))


def test_off_with_a_quad_and_comments(put):
    mesh = read_mesh(put("part.off", OFF))
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [0, 1, 4]])


def test_ascii_pcd_keeps_intensity(put):
    cloud = read_cloud(put("scan.pcd", ASCII_PCD))
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    np.testing.assert_array_equal(cloud.attributes["intensity"], [10, 20, 30])


def test_binary_pcd_keeps_intensity_and_normals(put):
    points = np.arange(12, dtype=np.float32).reshape(4, 3)
    normals = np.tile(np.float32([0, 0, 1]), (4, 1))
    cloud = read_cloud(put("scan.pcd", binary_pcd(points, [5, 6, 7, 8], normals)))
    np.testing.assert_array_equal(cloud.points, points)
    assert cloud.attributes["intensity"].dtype == np.uint8
    np.testing.assert_array_equal(cloud.attributes["intensity"], [5, 6, 7, 8])
    np.testing.assert_array_equal(cloud.attributes["normal"], normals)


def test_binary_compressed_pcd(put):
    points = np.random.default_rng(4).normal(size=(20, 3)).astype(np.float32)
    np.testing.assert_array_equal(read_cloud(put("scan.pcd", compressed_pcd(points))).points, points)


def test_binary_compressed_pcd_written_by_open3d(tmp_path):
    o3d = pytest.importorskip("open3d")
    points = np.repeat(np.arange(300.0).reshape(100, 3), 5, axis=0)  # repetitive: LZF back references
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    o3d.io.write_point_cloud(str(tmp_path / "o3d.pcd"), pcd, write_ascii=False, compressed=True)
    assert b"DATA binary_compressed" in (tmp_path / "o3d.pcd").read_bytes()
    np.testing.assert_array_equal(read_cloud(tmp_path / "o3d.pcd").points, points)


@pytest.mark.parametrize("name, text, intensity", [
    ("scan.xyz", "1 2 3\n4 5 6\n\n7 8 9\n", None),
    ("scan.csv", "x,y,z,intensity\n1,2,3,11\n4, 5, 6,12\n7,8,9,13\n", [11, 12, 13]),
    ("scan.txt", "# exported\nX\tY\tZ\tI\tQuality\n1\t2\t3\t11\t0.5\n4\t5\t6\t12\t0.5\n7\t8\t9\t13\t0.5\n",
     [11, 12, 13]),
])
def test_text_clouds_with_optional_header_and_intensity(put, name, text, intensity):
    cloud = read_cloud(put(name, text))
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    if intensity is None:
        assert cloud.attributes == {}
    else:
        np.testing.assert_array_equal(cloud.attributes["intensity"], intensity)
    if name == "scan.txt":
        np.testing.assert_array_equal(cloud.attributes["column5"], [0.5, 0.5, 0.5])


def test_npy_and_npz_clouds(put):
    table = np.array([[1, 2, 3, 9], [4, 5, 6, 8]], np.float32)
    cloud = read_cloud(put("scan.npy", npy_bytes(table)))
    np.testing.assert_array_equal(cloud.points, table[:, :3])
    np.testing.assert_array_equal(cloud.attributes["intensity"], [9, 8])
    cloud = read_cloud(put("scan.npz", npz_bytes(points=table[:, :3], frame=np.array([4, 5]))))
    np.testing.assert_array_equal(cloud.points, table[:, :3])
    np.testing.assert_array_equal(cloud.attributes["frame"], [4, 5])


def test_read_any_tells_meshes_from_clouds(put, tmp_path):
    assert read_any(put("hand.ply", ASCII_PLY))[0] == "mesh"
    assert read_any(put("points.obj", "v 0 0 0\nv 1 2 3\n"))[0] == "cloud"
    assert read_any(put("part.stl", ASCII_STL))[0] == "mesh"
    write_cloud(tmp_path / "survey.ply", sample_cloud())
    kind, cloud = read_any(tmp_path / "survey.ply")
    assert kind == "cloud" and isinstance(cloud, PointCloud) and len(cloud) == 50


def test_units_scale_points_and_sensor_positions(put):
    cloud = read_cloud(put("hand.ply", ASCII_PLY), units="mm")
    np.testing.assert_allclose(cloud.points[1], [0.001, 0, 0])
    np.testing.assert_allclose(cloud.attributes["sensor"][0], [0, 0, 0.005])
    np.testing.assert_array_equal(cloud.attributes["normal"][0], [0, 0, 1])  # directions are not scaled
    mesh = read_mesh(put("hull.obj", OBJ), units="ft")
    np.testing.assert_allclose(mesh.vertices[2], [0.3048, 0.3048, 0])


def test_unknown_units_are_refused(put):
    with pytest.raises(InputError, match="units"):
        read_cloud(put("scan.xyz", "1 2 3\n"), units="furlong")


def test_extent_warning_spots_wrong_units():
    hull_in_mm = np.array([[0, 0, 0], [6000, 2000, 1000]], float)  # 6.4 m hull read as metres
    message = extent_warning(hull_in_mm, "m")
    assert "millimetres" in message and "--units mm" in message and "6403 m" in message
    assert extent_warning(np.array([[0, 0, 0], [60, 12, 8]], float), "m") is None
    tiny = extent_warning(np.array([[0, 0, 0], [0.03, 0.01, 0]]), "mm")
    assert "--units m" in tiny
    assert "kilometres" in extent_warning(np.array([[0, 0, 0], [0.01, 0, 0]]), "m")


# ----------------------------------------------------------------------------- errors


def error_of(call, *args, **kwargs) -> str:
    with pytest.raises(InputError) as caught:
        call(*args, **kwargs)
    message = str(caught.value)
    assert message.count("\n") == 0 and message.endswith(".")
    return message


def truncated_binary_ply() -> bytes:
    head = "ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty double x\nproperty double y\n" \
           "property double z\nend_header\n"
    return head.encode() + np.ones((412, 3)).tobytes() + b"\0" * 5


ERRORS = [
    ("scan.fls", b"FARO....", read_cloud, "'.fls', which is not supported"),
    ("empty.ply", b"", read_any, "is empty"),
    ("notply.ply", b"hello there\n", read_any, "is not a PLY file (it does not start with 'ply')"),
    ("cut.ply", truncated_binary_ply(), read_cloud,
     "is truncated: the header declares 1000 vertices but the data holds 412"),
    ("huge.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\n"
     b"property float y\nproperty float z\nend_header\n" + b"\0" * 120, read_cloud,
     "declares 1000000000000 vertices"),
    ("huge_ascii.ply", b"ply\nformat ascii 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\n"
     b"property float z\nend_header\n1 2 3\n", read_cloud, "but the data holds 1"),
    ("badface.ply", ASCII_PLY.replace("3 1 2 4 0", "3 1 2 9 0"), read_mesh, "refers to vertex 9"),
    ("badface.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", read_mesh, "refers to vertex 3"),
    ("garbage.xyz", bytes(range(256)) * 4, read_cloud, "binary data"),
    ("garbage.ply", b"ply\n" + bytes(range(256)) * 4, read_cloud, "no 'end_header' line"),
    ("zero.ply", "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
     "end_header\n", read_cloud, "holds no points"),
    ("cloud.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
     "end_header\n1 2 3\n", read_mesh, "holds no faces, so it is not a mesh"),
    ("points.obj", "v 0 0 0\n", read_mesh, "holds no faces, so it is not a mesh"),
    ("nan.xyz", "1 2 3\nnan 2 3\n4 inf 6\n7 8 9\n", read_cloud, "has 2 points with NaN or infinite coordinates"),
    ("rows.xyz", "1 2 3\n4 5 6\n7 eight 9\n", read_cloud, "line 3 is not readable"),
    ("ragged.csv", "x,y,z\n1,2,3\n4,5\n", read_cloud, "line 3 has 2 values but line 2 has 3"),
    ("two.xyz", "1 2\n3 4\n", read_cloud, "each point needs x, y, z"),
    ("rows.ply", ASCII_PLY.replace("1 1 0 30", "1 one 0 30"), read_cloud, "line 23 is not readable"),
    ("short.ply", ASCII_PLY.replace("4 0 1 2 3 1", "4 0 1 2"), read_mesh, "line 26 does not match"),
    ("rows.obj", "v 0 0 0\nv 1 x 0\n", read_cloud, "line 2 is not readable"),
    ("notoff.off", "PLY\n1 2 3\n", read_mesh, "is not an OFF file"),
    ("cut.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n", read_mesh, "declares 4 vertices but the data holds 2"),
    ("huge.off", "OFF\n1000000000000 1 0\n0 0 0\n", read_mesh, "declares 1000000000000 vertices"),
    ("cut.stl", binary_stl(np.zeros((10, 3, 3)), b"binary")[:84 + 50 * 4 + 7], read_mesh,
     "declares 10 triangles but the data holds 4"),
    ("short.stl", b"not an stl", read_mesh, "is not an STL file"),
    ("facet.stl", ASCII_STL.replace("  vertex 0 1 0\n", ""), read_mesh, "does not have three vertices"),
    ("notpcd.pcd", "hello\n", read_cloud, "is not a PCD file"),
    ("cut.pcd", ASCII_PCD.replace("POINTS 3", "POINTS 5"), read_cloud, "declares 5 points but the data holds 3"),
    ("huge.pcd", binary_pcd(np.zeros((2, 3)), [1, 2], np.zeros((2, 3))).replace(b"POINTS 2", b"POINTS 999999999999"),
     read_cloud, "declares 999999999999 points"),
    ("noxyz.pcd", ASCII_PCD.replace("FIELDS x y z", "FIELDS a b c"), read_cloud, "has no x, y, z fields"),
    ("lzf.pcd", compressed_pcd(np.ones((20, 3)))[:-30] + b"\xff" * 30, read_cloud, "damaged compressed data"),
    ("flat.npy", npy_bytes(np.zeros(5)), read_cloud, "of shape (5,)"),
    ("huge.npy", npy_bytes(np.zeros((2, 3)))[:128].replace(b"(2, 3)", b"(10**12, 3)".replace(b"10**12", b"9" * 12)),
     read_cloud, "is truncated"),
    ("objects.npy", npy_bytes(np.array([[1, "a", None]], dtype=object)), read_cloud, "Python objects"),
    ("nopoints.npz", npz_bytes(xyz=np.zeros((2, 3))), read_cloud, "has no 'points' array (it holds: xyz)"),
    ("notzip.npz", b"PK\x03\x04 not really", read_cloud, "is not a readable .npz archive"),
]


@pytest.mark.parametrize("name, content, reader, phrase", ERRORS, ids=[e[0] for e in ERRORS])
def test_bad_files_give_one_sentence_naming_the_file(put, name, content, reader, phrase):
    path = put(name, content)
    message = error_of(reader, path)  # absurd header counts fail at once, without allocating what they claim
    assert name in message and phrase in message, message


def test_missing_file_and_folder(tmp_path):
    assert "missing.ply: does not exist" in error_of(read_cloud, tmp_path / "missing.ply")
    (tmp_path / "folder.ply").mkdir()
    assert "folder.ply: is a folder" in error_of(read_any, tmp_path / "folder.ply")


def test_unknown_extension_lists_the_supported_ones(put):
    message = error_of(read_mesh, put("scan.pcd", ASCII_PCD))
    assert "scan.pcd" in message and ".ply, .obj, .stl, .off" in message


def test_writer_errors_are_input_errors(tmp_path):
    assert "folder does not exist" in error_of(write_cloud, tmp_path / "nowhere" / "a.ply", sample_cloud())
    assert "a.xyz" in error_of(write_cloud, tmp_path / "a.xyz", sample_cloud())
    flat = PointCloud(np.zeros((2, 3)), {"uv": np.zeros((2, 2))})
    assert "'uv' has the shape (2, 2)" in error_of(write_cloud, tmp_path / "a.ply", flat)
    assert "'.dae'" in error_of(write_mesh, tmp_path / "a.dae", sample_mesh())


def test_module_never_imports_qt():
    code = "import sys, hullplanner_app.core.io.fileio; print(any(m.startswith(('PySide', 'PyQt', 'pyvistaqt'))" \
           " for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------------------- fuzzing


def valid_files() -> dict[str, bytes]:
    """One small valid file per format and flavour, to be cut and damaged."""
    return {
        "cloud.ply": _written(write_cloud, ".ply", sample_cloud(6)),
        "mesh.ply": _written(write_mesh, ".ply", sample_mesh()),
        "hand.ply": ASCII_PLY.encode(),
        "be.ply": big_endian_ply([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [(0, 1, 2, 3), (0, 1, 2)]),
        "hull.obj": OBJ.encode(),
        "part.stl": ASCII_STL.encode(),
        "bin.stl": binary_stl(np.arange(18.0).reshape(2, 3, 3)),
        "part.off": OFF.encode(),
        "ascii.pcd": ASCII_PCD.encode(),
        "bin.pcd": binary_pcd(np.ones((3, 3)), [1, 2, 3], np.ones((3, 3))),
        "lzf.pcd": compressed_pcd(np.arange(30.0).reshape(10, 3)),
        "scan.xyz": b"1 2 3 4\n5 6 7 8\n",
        "scan.csv": b"x,y,z\n1,2,3\n4,5,6\n",
        "scan.npy": npy_bytes(np.ones((4, 3))),
        "scan.npz": npz_bytes(points=np.ones((4, 3)), frame=np.arange(4)),
    }


def _written(writer, ext, thing) -> bytes:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"x{ext}"
        writer(path, thing)
        return path.read_bytes()


VALID = valid_files()


def test_every_fuzz_seed_is_valid(tmp_path):
    for name, content in VALID.items():
        (tmp_path / name).write_bytes(content)
        kind, _ = read_any(tmp_path / name)
        assert kind in ("mesh", "cloud"), name


@st.composite
def damaged(draw):
    name = draw(st.sampled_from(sorted(VALID)))
    data = bytearray(VALID[name])
    how = draw(st.sampled_from(["cut", "flip", "insert", "random"]))
    if how == "cut":
        data = data[:draw(st.integers(0, len(data)))]
    elif how == "flip":
        for _ in range(draw(st.integers(1, 8))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    elif how == "insert":
        at = draw(st.integers(0, len(data)))
        data[at:at] = draw(st.binary(min_size=1, max_size=16))
    else:
        data = bytearray(draw(st.binary(max_size=400)))
    return name, bytes(data)


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=damaged())
def test_damaged_files_give_input_error_or_a_valid_result(fuzz_dir, case):
    name, data = case
    path = fuzz_dir / name
    path.write_bytes(data)
    try:
        kind, result = read_any(path)
    except InputError as exc:
        assert name in str(exc)
    else:
        assert kind in ("mesh", "cloud") and len(result.points if kind == "cloud" else result.vertices) > 0
