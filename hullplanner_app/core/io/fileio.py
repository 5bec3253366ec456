"""Read and write point clouds and triangle meshes: PLY, OBJ, STL, OFF, PCD, XYZ/CSV, NPY/NPZ, LAS/LAZ, E57.

numpy and the standard library only (never Qt), so the CLI runs headless. Every
reading problem becomes one InputError sentence that names the file, so the
operator reads "survey.ply: is truncated: ..." instead of a traceback. Declared
counts are checked against the file size before anything is allocated, so a
damaged header fails at once instead of exhausting memory.

PLY is written binary little-endian with every attribute in its own dtype. PLY
has no bool or 64-bit integer types, so those are stored as uchar / int (or
double when the values do not fit) and a ``comment dtypes {...}`` header line
restores the original dtype when this module reads the file back.

LAS/LAZ and E57 (survey scanners, CloudCompare) are read and LAS/LAZ written by
core/io/cloud_formats.py through laspy and pye57.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import struct
import warnings
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hullplanner_app.core.base.atomic import atomic_write
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh
from hullplanner_app.core.io.cloud_formats import attributes_from_columns, read_e57, read_las, write_las
from hullplanner_app.core.io.import_transform import UNIT_WORDS, UNITS, ImportTransform, apply_affine, transform_normals

MESH_EXTENSIONS = (".ply", ".obj", ".stl", ".off")
CLOUD_EXTENSIONS = (".ply", ".pcd", ".xyz", ".txt", ".csv", ".npy", ".npz", ".las", ".laz", ".e57")
CLOUD_WRITE_EXTENSIONS = (".ply", ".las", ".laz")
MESH_WRITE_EXTENSIONS = (".ply", ".obj", ".stl")
ALL_EXTENSIONS = CLOUD_EXTENSIONS + MESH_EXTENSIONS[1:]
POSITION_ATTRIBUTES = ("sensor",)  # coordinates too: scaled by ``units`` like the points

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_PLY_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
              "f4": "float", "f8": "double"}
_PLY_ORDERS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")


@dataclass
class _Data:
    """What a reader found, before it becomes a PointCloud or a TriangleMesh."""

    points: np.ndarray
    attributes: dict = field(default_factory=dict)
    faces: np.ndarray | None = None
    face_attributes: dict = field(default_factory=dict)
    truth_names: dict = field(default_factory=dict)
    component_names: dict = field(default_factory=dict)

    @property
    def is_mesh(self) -> bool:
        return self.faces is not None and len(self.faces) > 0

    def cloud(self) -> PointCloud:
        return PointCloud(self.points, self.attributes, self.truth_names)

    def mesh(self) -> TriangleMesh:
        return TriangleMesh(self.points, self.faces, self.attributes, self.face_attributes, self.component_names)


# ----------------------------------------------------------------------------- public API


def read_cloud(path, units="m") -> PointCloud:
    """The points of any supported file in metres (a mesh file gives its vertices).

    ``units`` (here and in read_mesh, read_any) is a unit name or an
    import_transform.ImportTransform: units, axes and a 4x4 matrix, applied in that order."""
    with _reading(path):
        return _read(path, units, ALL_EXTENSIONS, "a point cloud").cloud()


def read_mesh(path, units="m") -> TriangleMesh:
    """A triangle mesh in metres from .ply, .obj, .stl or .off; polygons are fan-triangulated."""
    with _reading(path):
        data = _read(path, units, MESH_EXTENSIONS, "a mesh")
        if not data.is_mesh:
            raise InputError("holds no faces, so it is not a mesh", path)
        return data.mesh()


def read_any(path, units="m") -> tuple[str, PointCloud | TriangleMesh]:
    """("mesh", TriangleMesh) when the file has faces, else ("cloud", PointCloud)."""
    with _reading(path):
        data = _read(path, units, ALL_EXTENSIONS, "a point cloud or a mesh")
        return ("mesh", data.mesh()) if data.is_mesh else ("cloud", data.cloud())


def write_cloud(path, cloud: PointCloud) -> None:
    """Binary little-endian PLY with every attribute and the truth names, or LAS/LAZ 1.4 with the
    intensity and the other attributes as extra dimensions; written atomically."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext in (".las", ".laz"):

        with _writing(path), atomic_write(path) as handle:
            write_las(handle, cloud.points, cloud.attributes, compress=ext == ".laz")
        return
    if ext != ".ply":
        raise InputError(f"cannot be written: point clouds are written as .ply, .las or .laz, not '{ext}'", path)
    notes: dict = {}
    columns = _xyz_columns(cloud.points) + _ply_columns(cloud.attributes, path, notes, "vertex")
    comments = _ply_comments("truth_names", cloud.truth_names, notes)
    _write_ply(path, [("vertex", len(cloud.points), columns)], comments)


def write_mesh(path, mesh: TriangleMesh) -> None:
    """.ply (binary, with vertex and face attributes and component names), .obj or binary .stl."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".obj":
        return _write_obj(path, mesh)
    if ext == ".stl":
        return _write_stl(path, mesh)
    if ext != ".ply":
        raise InputError(f"cannot be written: meshes are written as .ply, .obj or .stl, not '{ext}'", path)
    notes: dict = {}
    vertices = _xyz_columns(mesh.vertices) + _ply_columns(mesh.vertex_attributes, path, notes, "vertex")
    faces = [("vertex_indices", mesh.faces.astype("<i4"))]
    faces += _ply_columns(mesh.face_attributes, path, notes, "face")
    _write_ply(path, [("vertex", len(mesh.vertices), vertices), ("face", len(mesh.faces), faces)],
               _ply_comments("component_names", mesh.component_names, notes))


def extent_warning(points, units: str = "m") -> str | None:
    """One sentence when the size (points in metres, read with ``units``) suggests the wrong unit.

    Ship hulls span 1 m to 400 m; beyond 2 km or below 5 cm the file was most
    likely read in the wrong unit. The unit suggested is one that brings the
    extent into the hull range.
    """
    units = getattr(units, "units", units)  # an ImportTransform: its units
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts) or units not in UNITS:
        return None
    span = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    if 0.05 <= span <= 2000.0:
        return None
    large = span > 2000.0
    for unit in ("mm", "cm", "in", "ft", "m") if large else ("m", "ft", "in", "cm", "mm"):
        if unit != units and 1.0 <= span * UNITS[unit] / UNITS[units] <= 400.0:
            size = f"{span:.0f} m" if large else f"only {span:.2g} m"
            return f"spans {size}; is it in {UNIT_WORDS[unit]}? Use --units {unit}"
    if large:
        return f"spans {span:.0f} m, more than any ship hull; check its units (--units)"
    return f"spans only {span:.2g} m; is it in kilometres, or already scaled down? Check --units"


# ----------------------------------------------------------------------------- shared reading helpers


@contextlib.contextmanager
def _reading(path):
    """Turn whatever a reader raises into one InputError sentence naming the file."""
    try:
        with np.errstate(all="ignore"):
            yield
    except InputError:
        raise
    except MemoryError:
        raise InputError("is too large to load into memory", path) from None
    except Exception as exc:  # noqa: BLE001 - the operator gets a sentence, not a traceback
        detail = (str(exc).strip().splitlines() or [""])[0][:120].rstrip(".")
        raise InputError(f"could not be read ({type(exc).__name__}: {detail})", path) from None


def _read(path, units, extensions: tuple, what: str) -> _Data:
    """``units`` is a unit name or an ImportTransform (units, then axes, then a 4x4 matrix)."""

    if isinstance(units, str) and units not in UNITS:
        raise InputError(f"unknown units {units!r} (use one of {', '.join(UNITS)})")
    transform = ImportTransform.coerce(units)
    path = Path(path)
    ext = path.suffix.lower()
    if ext in _PATH_PARSERS:  # libE57Format reads the file itself
        _load(path, extensions, what, read=False)
        result = _PATH_PARSERS[ext](path)
    else:
        data = _load(path, extensions, what)
        result = _PARSERS[ext](data, path)
    _check(result, path)
    if transform.is_identity:
        return result
    affine = transform.affine()
    result.points = apply_affine(result.points, affine)
    for key in POSITION_ATTRIBUTES:
        if key in result.attributes:
            kept = result.attributes[key].dtype
            result.attributes[key] = apply_affine(result.attributes[key], affine).astype(kept if kept.kind == "f"
                                                                                         else np.float64)
    if "normal" in result.attributes and transform.moves:
        result.attributes["normal"] = transform_normals(result.attributes["normal"], affine)
    if result.is_mesh and np.linalg.det(affine[:3, :3]) < 0:
        result.faces = result.faces[:, ::-1]  # a mirror: keep the normals pointing out
    return result


def _load(path: Path, extensions: tuple, what: str, read: bool = True) -> bytes:
    if not path.exists():
        raise InputError("does not exist", path)
    if path.is_dir():
        raise InputError("is a folder, not a file", path)
    ext = path.suffix.lower()
    if ext not in extensions:
        has = f"the extension '{ext}'" if ext else "no file extension"
        raise InputError(f"has {has}, which is not supported for {what} (use {', '.join(extensions)})", path)
    if not read:
        if path.stat().st_size == 0:
            raise InputError("is empty", path)
        return b""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None
    if not data:
        raise InputError("is empty", path)
    return data


def _check(data: _Data, path) -> None:
    """The checks every format shares: points present and finite, face indices in range."""
    n = len(data.points)
    if n == 0:
        raise InputError("holds no points", path)
    bad = int(np.count_nonzero(~np.isfinite(data.points).all(axis=1)))
    if bad:
        noun = "vertex" if data.is_mesh else "point"
        raise InputError(f"has {_count(bad, noun)} with NaN or infinite coordinates", path)
    if data.is_mesh:
        lo, hi = int(data.faces.min()), int(data.faces.max())
        if lo < 0:
            raise InputError(f"has a face with the negative vertex index {lo}", path)
        if hi >= n:
            raise InputError(f"has a face that refers to vertex {hi} (counting from 0) but it holds only "
                             f"{_count(n, 'vertex')}", path)


def _count(n: int, noun: str) -> str:
    plural = {"vertex": "vertices", "face": "faces", "point": "points", "triangle": "triangles"}
    return f"{n} {noun if n == 1 else plural.get(noun, noun + 's')}"


def _truncated(path, declared: int, noun: str, holds: int) -> InputError:
    declares = _count(declared, noun)
    return InputError(f"is truncated: the header declares {declares} but the data holds {holds}", path)


def _text(data: bytes, path, kind: str) -> str:
    if b"\0" in data:
        raise InputError(f"is not a valid {kind} file (it holds binary data where text was expected)", path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _lines(text: str, first: int = 1, comments: bool = True) -> tuple[list[int], list[str]]:
    """Non-blank lines (without '#' comments) and their line numbers, for error messages."""
    numbers, lines = [], []
    for number, line in enumerate(text.split("\n"), first):
        if comments and "#" in line:
            line = line.split("#", 1)[0]
        line = line.strip()
        if line:
            numbers.append(number)
            lines.append(line)
    return numbers, lines


def _rows(lines: list[str], numbers: list[int], path, sep: str | None = None):
    """The numbers on each line: a 2-D array when every line holds as many, else a list of 1-D arrays."""
    if not lines:
        return np.zeros((0, 0))
    with contextlib.suppress(ValueError):
        return np.loadtxt(lines, dtype=np.float64, delimiter=sep, comments=None, ndmin=2)
    rows = []
    for number, line in zip(numbers, lines):
        try:
            rows.append(np.array([float(word) for word in line.split(sep)]))
        except ValueError:
            raise InputError(f"line {number} is not readable as numbers ({line[:40]!r})", path) from None
    return rows


def _table(rows, numbers: list[int], path) -> np.ndarray:
    """_rows as one table, or an error naming the first line with another number of values."""
    if isinstance(rows, np.ndarray):
        return rows
    for number, row in zip(numbers, rows):
        if len(row) != len(rows[0]):
            raise InputError(f"line {number} has {len(row)} values but line {numbers[0]} has {len(rows[0])}", path)
    return np.array(rows)


def _fan(flat, counts) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (T, 3) fanned from each polygon's first vertex, and the polygon of each triangle."""
    flat = np.asarray(flat, dtype=np.int64).reshape(-1)
    counts = np.asarray(counts, dtype=np.int64).reshape(-1)
    if len(counts) and (counts == 3).all():
        return flat.reshape(-1, 3), np.arange(len(counts))
    tris = np.maximum(counts - 2, 0)
    polygon = np.repeat(np.arange(len(counts)), tris)
    step = np.arange(len(polygon)) - np.repeat(np.cumsum(tris) - tris, tris)
    start = (np.cumsum(counts) - counts)[polygon]
    return np.stack([flat[start], flat[start + 1 + step], flat[start + 2 + step]], axis=1), polygon


def _xyz(columns: dict, path, what: str) -> np.ndarray:
    """Take x, y, z out of ``columns`` as (N, 3) float64 points; what remains are attributes."""
    if not all(k in columns and getattr(columns[k], "ndim", 0) == 1 for k in "xyz"):
        raise InputError(f"has no x, y, z {what}", path)
    return np.column_stack([columns.pop(k) for k in "xyz"]).astype(np.float64)


def _native(array: np.ndarray) -> np.ndarray:
    """An owned, writable copy in native byte order (frombuffer views are read-only)."""
    return np.array(array, dtype=array.dtype.newbyteorder("="))


# ----------------------------------------------------------------------------- PLY


@dataclass
class _Element:
    name: str
    count: int
    props: list  # (name, dtype, list-length dtype or None for a scalar)

    @property
    def noun(self) -> str:
        return {"vertex": "vertex", "face": "face"}.get(self.name, f"'{self.name}' element")


def _empty(dtype, length_dtype):
    return np.zeros(0, dtype) if length_dtype is None else (np.zeros(0, dtype), np.zeros(0, np.int64))


def _ply_header(data: bytes, path):
    if not data.startswith(b"ply"):
        raise InputError("is not a PLY file (it does not start with 'ply')", path)
    end = re.search(rb"^end_header[ \t\r]*(?:\n|\Z)", data, re.M)
    if end is None:
        raise InputError("is not a complete PLY file (its header has no 'end_header' line)", path)
    order, elements, comments = "missing", [], []
    for number, line in enumerate(data[:end.start()].decode("utf-8", "replace").split("\n")[1:], 2):
        words = line.split()
        try:
            if not words:
                continue
            if words[0] in ("comment", "obj_info"):
                comments.append(line.strip()[len(words[0]):].strip())
            elif words[0] == "format":
                if words[1] not in _PLY_ORDERS:
                    raise InputError(f"uses the unknown PLY format '{words[1][:30]}'", path)
                order = _PLY_ORDERS[words[1]]
            elif words[0] == "element":
                if int(words[2]) < 0 or any(e.name == words[1] for e in elements):
                    raise ValueError
                elements.append(_Element(words[1], int(words[2]), []))
            elif words[0] == "property" and elements:
                if words[1] == "list":
                    prop = (words[4], np.dtype(_PLY_TYPES[words[3]]), np.dtype(_PLY_TYPES[words[2]]))
                    if prop[2].kind not in "iu":
                        raise ValueError
                else:
                    prop = (words[2], np.dtype(_PLY_TYPES[words[1]]), None)
                if any(p[0] == prop[0] for p in elements[-1].props):
                    raise ValueError
                elements[-1].props.append(prop)
            else:
                raise ValueError
        except (IndexError, KeyError, ValueError):
            raise InputError(f"has an unreadable PLY header line {number} ({line.strip()[:50]!r})", path) from None
    if order == "missing":
        raise InputError("is not a valid PLY file (its header has no format line)", path)
    body = memoryview(data)[end.end():]  # a view: no copy of a large body
    return order, elements, comments, body, data[:end.end()].count(b"\n") + 1


def _ply_meta(comments: list[str], path) -> dict:
    """truth_names / component_names ({id: name}) and dtypes ({element: {attribute: dtype}}) comments."""
    meta: dict = {"truth_names": {}, "component_names": {}, "dtypes": {}}
    for text in comments:
        key, _, value = text.partition(" ")
        if key not in meta:
            continue
        try:
            obj = json.loads(value)
            if key == "dtypes":
                meta[key] = {el: {name: _plain_dtype(t) for name, t in spec.items()} for el, spec in obj.items()}
            else:
                meta[key] = {int(k): str(v) for k, v in obj.items()}
        except (ValueError, TypeError, AttributeError):
            raise InputError(f"has a '{key}' header comment that is not readable JSON", path) from None
    return meta


def _plain_dtype(text) -> np.dtype:
    dtype = np.dtype(text)
    if dtype.kind not in "biuf":
        raise ValueError(text)
    return dtype


def _ply_record(body: bytes, pos: int, props: list, order: str):
    """Structured dtype of one record, with list lengths taken from the first record (None if cut off)."""
    fields, size = [], 0
    for name, dtype, length in props:
        if length is None:
            fields.append((name, dtype.newbyteorder(order)))
            size += dtype.itemsize
            continue
        if pos + size + length.itemsize > len(body):
            return None, 0
        k = int(np.frombuffer(body, length.newbyteorder(order), 1, pos + size)[0])
        if k < 0:
            return None, 0
        fields += [(name + " length", length.newbyteorder(order)), (name, dtype.newbyteorder(order), (k,))]
        size += length.itemsize + k * dtype.itemsize
    return fields, size


def _ply_binary(body: bytes, pos: int, el: _Element, order: str, path):
    """One binary element: a structured np.frombuffer when all lists have one length, else a loop."""
    if not el.props or el.count == 0:
        return {name: _empty(d, c) for name, d, c in el.props}, pos
    least = sum((c or d).itemsize for _, d, c in el.props)
    rest = len(body) - pos
    if el.count * least > rest:
        raise _truncated(path, el.count, el.noun, rest // least)
    fields, size = _ply_record(body, pos, el.props, order)
    if fields is not None and el.count * size <= rest:
        rec = np.frombuffer(body, np.dtype(fields), el.count, pos)
        lists = [name for name, _, c in el.props if c is not None]
        if all((rec[n + " length"] == rec[n + " length"][0]).all() for n in lists):
            out = {name: _native(rec[name]) for name, _, _ in el.props}
            for n in lists:
                out[n] = (out[n].reshape(-1), np.full(el.count, out[n].shape[1], np.int64))
            return out, pos + el.count * size
    if all(c is None for _, _, c in el.props):
        raise _truncated(path, el.count, el.noun, rest // size)
    return _ply_binary_loop(body, pos, el, order, path)


def _ply_binary_loop(body: bytes, pos: int, el: _Element, order: str, path):
    """Records one by one: the slow path for lists of several lengths (mixed polygons)."""
    readers = [(name, d.newbyteorder(order), struct.Struct(order + (c or d).char), c is not None)
               for name, d, c in el.props]
    values: dict = {name: [] for name, *_ in readers}
    lengths: dict = {name: [] for name, *_, is_list in readers if is_list}
    for i in range(el.count):
        for name, dtype, reader, is_list in readers:
            if pos + reader.size > len(body):
                raise _truncated(path, el.count, el.noun, i)
            value = reader.unpack_from(body, pos)[0]
            pos += reader.size
            if not is_list:
                values[name].append(value)
                continue
            if value < 0:
                raise InputError(f"has a {el.noun} with a negative list length ({value})", path)
            if pos + value * dtype.itemsize > len(body):
                raise _truncated(path, el.count, el.noun, i)
            values[name].append(np.frombuffer(body, dtype, value, pos) if value else np.zeros(0, dtype))
            lengths[name].append(value)
            pos += value * dtype.itemsize
    out = {}
    for name, dtype, _, is_list in readers:
        native = dtype.newbyteorder("=")
        out[name] = ((np.concatenate(values[name]).astype(native), np.array(lengths[name], np.int64))
                     if is_list else np.array(values[name], dtype=native))
    return out, pos


def _ply_ascii(numbers: list[int], lines: list[str], el: _Element, path) -> dict:
    """One ascii element, a record per line: whole columns when every line has the same layout."""
    if not lines or not el.props:
        return {name: _empty(d, c) for name, d, c in el.props}
    rows = _rows(lines, numbers, path)
    if isinstance(rows, np.ndarray):
        out = _ply_ascii_columns(rows, el.props)
        if out is not None:
            return out
    values: dict = {name: [] for name, _, _ in el.props}
    lengths: dict = {name: [] for name, _, c in el.props if c is not None}
    for number, row in zip(numbers, rows):
        at = 0
        for name, _, length in el.props:
            if at >= len(row):
                at = -1
                break
            if length is None:
                values[name].append(row[at:at + 1])
                at += 1
                continue
            k = row[at]
            if not 0 <= k <= len(row) - at - 1:
                at = -1
                break
            values[name].append(row[at + 1:at + 1 + int(k)])
            lengths[name].append(int(k))
            at += 1 + int(k)
        if at != len(row):
            raise InputError(f"line {number} does not match the {el.noun} properties declared in the header", path)
    return {name: np.concatenate(values[name]).astype(d) if c is None
            else (np.concatenate(values[name]).astype(d), np.array(lengths[name], np.int64))
            for name, d, c in el.props}


def _ply_ascii_columns(rows: np.ndarray, props: list) -> dict | None:
    out, at = {}, 0
    for name, dtype, length in props:
        if at >= rows.shape[1]:
            return None
        if length is None:
            out[name] = rows[:, at].astype(dtype)
            at += 1
            continue
        k = rows[0, at]
        if not (0 <= k <= rows.shape[1] - at - 1 and (rows[:, at] == k).all()):
            return None
        k = int(k)
        out[name] = (rows[:, at + 1:at + 1 + k].astype(dtype).reshape(-1), np.full(len(rows), k, np.int64))
        at += 1 + k
    return out if at == rows.shape[1] else None


def _parse_ply(data: bytes, path) -> _Data:
    order, elements, comments, body, first_line = _ply_header(data, path)
    meta = _ply_meta(comments, path)
    values: dict = {}
    if order is None:
        numbers, lines = _lines(_text(bytes(body), path, "ascii PLY"), first_line, comments=False)
        at = 0
        for el in elements:
            if at + el.count > len(lines):
                raise _truncated(path, el.count, el.noun, len(lines) - at)
            values[el.name] = _ply_ascii(numbers[at:at + el.count], lines[at:at + el.count], el, path)
            at += el.count
    else:
        pos = 0
        for el in elements:
            values[el.name], pos = _ply_binary(body, pos, el, order, path)
    vertex = {k: v for k, v in values.get("vertex", {}).items() if not isinstance(v, tuple)}
    points = _xyz(vertex, path, "vertex properties")
    result = _Data(points, attributes_from_columns(vertex), truth_names=meta["truth_names"],
                   component_names=meta["component_names"])
    if "face" in values:
        face = values["face"]
        polygons = face.get("vertex_indices", face.get("vertex_index"))
        if not isinstance(polygons, tuple):
            raise InputError("has a face element without a vertex_indices list", path)
        result.faces, polygon = _fan(*polygons)
        result.face_attributes = attributes_from_columns({k: v[polygon] for k, v in face.items() if not isinstance(v, tuple)})
    for element, attrs in (("vertex", result.attributes), ("face", result.face_attributes)):
        for name, dtype in meta["dtypes"].get(element, {}).items():
            if name in attrs:
                attrs[name] = attrs[name].astype(dtype)
    return result


def _xyz_columns(points: np.ndarray) -> list:
    points = np.asarray(points, dtype="<f8").reshape(-1, 3)
    return [(axis, points[:, i]) for i, axis in enumerate("xyz")]


def _ply_storable(array: np.ndarray, name: str, path) -> np.ndarray:
    """The array in a PLY type: bool as uchar, 64-bit integers as int/uint (double if they do not fit)."""
    kind, size = array.dtype.kind, array.dtype.itemsize
    if kind == "b":
        return array.astype("u1")
    if kind in "iu" and size == 8:
        info = np.iinfo("i4" if kind == "i" else "u4")
        if not array.size or (array.min() >= info.min and array.max() <= info.max):
            return array.astype("<" + info.dtype.str[1:])
        if np.abs(array).max() <= 2 ** 53:
            return array.astype("<f8")
        raise InputError(f"cannot be written: attribute '{name}' holds integers too large for PLY", path)
    if kind == "f":
        return array.astype("<f4" if size <= 4 else "<f8")
    if kind in "iu":
        return array.astype(array.dtype.newbyteorder("<"))
    raise InputError(f"cannot be written: attribute '{name}' has the dtype {array.dtype}, which PLY lacks", path)


def _ply_columns(attributes: dict, path, notes: dict, element: str) -> list:
    """(property, column) pairs; (N, 3) attributes become name_x, name_y, name_z (normal: nx, ny, nz)."""
    columns = []
    for name, array in attributes.items():
        array = np.asarray(array)
        if not name.isascii() or name.split() != [name] or name in ("x", "y", "z", "vertex_indices"):
            raise InputError(f"cannot be written: {name!r} cannot be a PLY property name", path)
        stored = _ply_storable(array, name, path)
        if stored.dtype.newbyteorder("=") != array.dtype.newbyteorder("="):
            notes.setdefault(element, {})[name] = array.dtype.name
        if array.ndim == 1:
            columns.append((name, stored))
        elif array.ndim == 2 and array.shape[1] == 3:
            axes = ("nx", "ny", "nz") if name == "normal" else (f"{name}_x", f"{name}_y", f"{name}_z")
            columns += [(axis, stored[:, i]) for i, axis in enumerate(axes)]
        else:
            raise InputError(f"cannot be written: attribute '{name}' has the shape {array.shape}, "
                             "but only (N,) and (N, 3) fit in PLY", path)
    return columns


def _ply_comments(key: str, names: dict, notes: dict) -> list[str]:
    comments = [f"{key} {json.dumps({str(k): str(v) for k, v in names.items()})}"] if names else []
    return comments + ([f"dtypes {json.dumps(notes)}"] if notes else [])


def _write_ply(path: Path, elements: list, comments: list[str]) -> None:
    """Binary little-endian PLY; a 'vertex_indices' column (F, 3) becomes the uchar/int face list."""
    header = ["ply", "format binary_little_endian 1.0", "comment written by HullPlanner"]
    header += [f"comment {c}" for c in comments]
    layouts = []
    for element, count, columns in elements:
        names = [prop for prop, _ in columns]
        duplicate = next((p for p in names if names.count(p) > 1), None)
        if duplicate:
            raise InputError(f"cannot be written: two attributes give the PLY property '{duplicate}'", path)
        header.append(f"element {element} {count}")
        fields = []
        for prop, column in columns:
            if prop == "vertex_indices":
                header.append("property list uchar int vertex_indices")
                fields += [(" length", "u1"), (prop, "<i4", (3,))]
            else:
                header.append(f"property {_PLY_NAMES[column.dtype.str[1:]]} {prop}")
                fields.append((prop, column.dtype))
        layouts.append((count, np.dtype(fields), columns))
    header.append("end_header\n")
    with _writing(path), atomic_write(path) as handle:
        handle.write("\n".join(header).encode("ascii"))
        for count, dtype, columns in layouts:
            # Interleave in cache-sized blocks: several times faster than whole columns at once.
            block = np.empty(max(1, (1 << 22) // dtype.itemsize), dtype)
            if " length" in dtype.names:
                block[" length"] = 3
            for start in range(0, count, len(block)):
                part = block[:count - start]
                for prop, column in columns:
                    part[prop] = column[start:start + len(part)]
                handle.write(part.tobytes())


@contextlib.contextmanager
def _writing(path):
    try:
        yield
    except OSError as exc:
        raise InputError(f"cannot be written ({exc.strerror or exc})", path) from None


# ----------------------------------------------------------------------------- OBJ, STL, OFF


def _parse_obj(data: bytes, path) -> _Data:
    """v and f lines (v, v/vt, v//vn, v/vt/vn; negative = relative); everything else is ignored."""
    vertices, flat, counts = [], [], []
    for number, line in enumerate(_text(data, path, "OBJ").split("\n"), 1):
        words = line.split()
        if not words or words[0] not in ("v", "f"):
            continue
        try:
            if words[0] == "v":
                vertices.append((float(words[1]), float(words[2]), float(words[3])))
                continue
            indices = [int(word.split("/", 1)[0]) for word in words[1:]]
            if 0 in indices:
                raise ValueError
        except (IndexError, ValueError):
            raise InputError(f"line {number} is not readable ({line.strip()[:40]!r})", path) from None
        flat += [i - 1 if i > 0 else len(vertices) + i for i in indices]
        counts.append(len(indices))
    faces, _ = _fan(flat, counts)
    return _Data(np.array(vertices, dtype=np.float64).reshape(-1, 3), faces=faces)


def _parse_off(data: bytes, path) -> _Data:
    """OFF / COFF / NOFF text: counts, then one vertex per line, then one 'n i1 .. in' polygon per line."""
    numbers, lines = _lines(_text(data, path, "OFF"))
    if not lines or not lines[0].split()[0].upper().endswith("OFF"):
        raise InputError("is not an OFF file (it does not start with 'OFF')", path)
    if "BINARY" in lines[0].upper():
        raise InputError("is a binary OFF file, which is not supported (save it as text OFF or PLY)", path)
    words, at = lines[0].split()[1:], 1
    if not words and len(lines) > 1:
        words, at = lines[1].split(), 2
    try:
        nv, nf = int(words[0]), int(words[1])
        if nv < 0 or nf < 0:
            raise ValueError
    except (IndexError, ValueError):
        raise InputError("has an unreadable OFF header (expected vertex and face counts)", path) from None
    if at + nv > len(lines):
        raise _truncated(path, nv, "vertex", len(lines) - at)
    if at + nv + nf > len(lines):
        raise _truncated(path, nf, "face", len(lines) - at - nv)
    vertex_lines, face_lines = slice(at, at + nv), slice(at + nv, at + nv + nf)
    rows = _rows(lines[vertex_lines], numbers[vertex_lines], path)
    for number, row in zip(numbers[vertex_lines], rows):
        if len(row) < 3:
            raise InputError(f"line {number} has fewer than 3 coordinates", path)
    vertices = np.array([row[:3] for row in rows]).reshape(-1, 3)
    rows = _rows(lines[face_lines], numbers[face_lines], path)
    if isinstance(rows, np.ndarray) and len(rows) and (rows[:, 0] == rows[0, 0]).all() \
            and 0 <= rows[0, 0] < rows.shape[1]:
        k = int(rows[0, 0])
        faces, _ = _fan(rows[:, 1:1 + k], np.full(len(rows), k))
        return _Data(vertices, faces=faces)
    flat, counts = [], []
    for number, row in zip(numbers[face_lines], rows):
        if not (len(row) and 0 <= row[0] < len(row)):
            raise InputError(f"line {number} is not a polygon ('n i1 ... in')", path)
        flat.append(row[1:1 + int(row[0])])
        counts.append(int(row[0]))
    faces, _ = _fan(np.concatenate(flat) if flat else [], counts)
    return _Data(vertices, faces=faces)


def _parse_stl(data: bytes, path) -> _Data:
    """Binary when the size is 84 + 50 n (some binary headers also start with 'solid'), else ascii."""
    n = struct.unpack_from("<I", data, 80)[0] if len(data) >= 84 else None
    if n is not None and len(data) == 84 + 50 * n:
        return _stl_data(_stl_binary(data, n))
    if data.lstrip()[:5].lower() == b"solid" and b"\0" not in data[:4096]:
        corners = []
        for number, line in enumerate(_text(data, path, "ascii STL").split("\n"), 1):
            words = line.split()
            if words and words[0].lower() == "vertex":
                try:
                    corners.append((float(words[1]), float(words[2]), float(words[3])))
                except (IndexError, ValueError):
                    raise InputError(f"line {number} is not readable ({line.strip()[:40]!r})", path) from None
        if len(corners) % 3:
            raise InputError("has a facet that does not have three vertices", path)
        return _stl_data(np.array(corners, dtype=np.float64).reshape(-1, 3, 3))
    if n is None:
        raise InputError("is not an STL file (it is neither 'solid' text nor a binary STL)", path)
    if len(data) < 84 + 50 * n:
        raise _truncated(path, n, "triangle", (len(data) - 84) // 50)
    return _stl_data(_stl_binary(data, n))  # trailing bytes after the triangles are ignored


def _stl_binary(data: bytes, n: int) -> np.ndarray:
    record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attribute", "<u2")])
    return np.frombuffer(data, record, n, 84)["v"]


def _stl_data(corners: np.ndarray) -> _Data:
    """STL repeats each corner per triangle: merge identical vertices so the mesh is indexed.

    np.unique over a 64-bit hash of each corner's bits is several times faster than
    np.unique(axis=0); a hash collision (checked) falls back to the exact row-wise one.
    """
    corners = corners.reshape(-1, 3) + corners.dtype.type(0)  # -0.0 + 0 is 0.0: one vertex
    bits = corners.view(f"u{corners.dtype.itemsize}").astype(np.uint64)
    key = np.bitwise_xor.reduce(bits * np.array(_HASH, np.uint64), axis=1)
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    if (bits[first[inverse]] == bits).all():
        vertices = corners[first]
    else:
        vertices, inverse = np.unique(corners, axis=0, return_inverse=True)
    return _Data(vertices.astype(np.float64), faces=inverse.reshape(-1, 3))


_HASH = (0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9)


def _write_obj(path: Path, mesh: TriangleMesh) -> None:
    with _writing(path), atomic_write(path, "w") as handle:
        handle.write("# written by HullPlanner\n")
        np.savetxt(handle, mesh.vertices, fmt="v %.17g %.17g %.17g")
        np.savetxt(handle, mesh.faces + 1, fmt="f %d %d %d")


def _write_stl(path: Path, mesh: TriangleMesh) -> None:
    record = np.zeros(len(mesh.faces), [("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attribute", "<u2")])
    record["normal"] = mesh.face_normals()
    record["v"] = mesh.vertices[mesh.faces]
    with _writing(path), atomic_write(path) as handle:
        handle.write(b"binary STL written by HullPlanner".ljust(80, b" "))  # never 'solid': not ascii
        handle.write(struct.pack("<I", len(record)))
        handle.write(record.tobytes())


# ----------------------------------------------------------------------------- PCD


_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
              ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def _parse_pcd(data: bytes, path) -> _Data:
    """PCL's format: ascii, binary (rows) or binary_compressed (LZF, one field after another)."""
    head, pos, number = {}, 0, 0
    while "DATA" not in head:
        if pos >= len(data) or number >= 100:
            raise InputError("is not a PCD file (its header has no DATA line)", path)
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end
        words = data[pos:end].decode("latin-1").split("#", 1)[0].split()
        pos, number = end + 1, number + 1
        if words:
            if words[0].upper() not in _PCD_KEYS:
                raise InputError(f"is not a PCD file (line {number} does not start with a PCD keyword)", path)
            head[words[0].upper()] = words[1:]
    body = memoryview(data)[pos:]  # a view: no copy of a large body
    try:
        names = head["FIELDS"]
        sizes = [int(s) for s in head.get("SIZE", ["4"] * len(names))]
        kinds = [t.upper() for t in head.get("TYPE", ["F"] * len(names))]
        counts = [int(c) for c in head.get("COUNT", ["1"] * len(names))]
        dtypes = [np.dtype("<" + _PCD_TYPES[kind, size]) for kind, size in zip(kinds, sizes)]
        n = int(head["POINTS"][0]) if "POINTS" in head else int(head["WIDTH"][0]) * int(head["HEIGHT"][0])
        encoding = head["DATA"][0].lower()
        if not (len(names) == len(sizes) == len(kinds) == len(counts)) or n < 0 \
                or not 1 <= min(counts) <= max(counts) <= len(data):
            raise ValueError
    except (KeyError, IndexError, ValueError):
        raise InputError("has an unreadable PCD header (FIELDS, SIZE, TYPE, COUNT and POINTS must agree)", path) \
            from None
    record = np.dtype([(str(i), d, (c,)) for i, (d, c) in enumerate(zip(dtypes, counts))])
    if encoding == "ascii":
        numbers, lines = _lines(_text(bytes(body), path, "ascii PCD"), number + 1)
        if len(lines) < n:
            raise _truncated(path, n, "point", len(lines))
        table = _table(_rows(lines[:n], numbers[:n], path), numbers, path) if n else np.zeros((0, sum(counts)))
        if table.shape[1] != sum(counts):
            raise InputError(f"line {numbers[0]} has {table.shape[1]} values but the header declares "
                             f"{sum(counts)}", path)
        ends = np.cumsum(counts)
        columns = [table[:, e - c:e].astype(d) for e, c, d in zip(ends, counts, dtypes)]
    elif encoding == "binary":
        if n * record.itemsize > len(body):
            raise _truncated(path, n, "point", len(body) // record.itemsize)
        rows = np.frombuffer(body, record, n) if n else np.zeros(0, record)
        columns = [rows[str(i)] for i in range(len(names))]
    elif encoding == "binary_compressed":
        raw = _pcd_decompress(body, n * record.itemsize, path)
        columns, at = [], 0
        for d, c in zip(dtypes, counts):
            columns.append(np.frombuffer(raw, d, n * c, at).reshape(n, c) if n else np.zeros((0, c), d))
            at += n * c * d.itemsize
    else:
        raise InputError(f"has the unknown PCD data encoding '{encoding[:30]}'", path)
    fields = {name: _native(col[:, 0] if col.shape[1] == 1 else col)
              for name, col in zip(names, columns) if name != "_"}  # '_' is PCL's padding
    points = _xyz(fields, path, "fields")
    return _Data(points, attributes_from_columns(fields))


def _pcd_decompress(body: bytes, expected: int, path) -> bytes:
    if len(body) < 8:
        raise InputError("is truncated: its compressed data is missing", path)
    packed, size = struct.unpack_from("<II", body)
    if size != expected:
        raise InputError(f"has damaged compressed data (it declares {size} bytes of points, the header {expected})",
                         path)
    if 8 + packed > len(body):
        raise InputError(f"is truncated: the header declares {packed} compressed bytes but the data holds "
                         f"{len(body) - 8}", path)
    try:
        raw = _lzf_decompress(body[8:8 + packed], size) if size <= 300 * packed + 64 else b""  # LZF expands <90x
    except (IndexError, ValueError):
        raw = b""
    if len(raw) != size:
        raise InputError("has damaged compressed data (LZF decoding failed)", path)
    return raw


def _lzf_decompress(src: bytes, limit: int) -> bytes:
    """LZF (liblzf, as PCL writes it): literal runs and back references; stops past ``limit`` bytes."""
    out, i = bytearray(), 0
    while i < len(src):
        control = src[i]
        i += 1
        if control < 32:
            if i + control + 1 > len(src):
                raise ValueError("literal run past the end")
            out += src[i:i + control + 1]
            i += control + 1
        else:
            length = control >> 5
            if length == 7:
                length += src[i]
                i += 1
            length += 2
            start = len(out) - ((control & 0x1F) << 8) - src[i] - 1
            i += 1
            if start < 0:
                raise ValueError("back reference before the start")
            chunk = out[start:start + length]
            while len(chunk) < length:  # overlapping reference repeats the pattern
                chunk += chunk[:length - len(chunk)]
            out += chunk
        if len(out) > limit:
            raise ValueError("longer than declared")
    return bytes(out)


# ----------------------------------------------------------------------------- XYZ / CSV text, NPY / NPZ


def _parse_text(data: bytes, path) -> _Data:
    """x y z [intensity ...] per line, separated by whitespace or commas; a header line is skipped."""
    numbers, lines = _lines(_text(data, path, "text point"))
    if lines and not _numeric(lines[0]):
        numbers, lines = numbers[1:], lines[1:]
    if not lines:
        return _Data(np.zeros((0, 3)))
    table = _table(_rows(lines, numbers, path, "," if "," in lines[0] else None), numbers, path)
    if table.shape[1] < 3:
        raise InputError(f"line {numbers[0]} has {table.shape[1]} values but each point needs x, y, z", path)
    return _columns_data(table)


def _numeric(line: str) -> bool:
    try:
        [float(word) for word in re.split(r"[,\s]+", line.strip())]
        return True
    except ValueError:
        return False


def _columns_data(table: np.ndarray) -> _Data:
    """Columns x, y, z, then intensity, then column5, column6, ..."""
    names = ["intensity"][:table.shape[1] - 3] + [f"column{i + 1}" for i in range(4, table.shape[1])]
    return _Data(table[:, :3].astype(np.float64), {name: _native(table[:, 3 + i]) for i, name in enumerate(names)})


def _npy_read(handle, limit: int, path) -> np.ndarray:
    """One .npy array without pickles, its declared size checked against the bytes available."""
    try:
        version = np.lib.format.read_magic(handle)
        readers = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
        with warnings.catch_warnings():  # a damaged header makes ast warn about escapes
            warnings.simplefilter("ignore")
            shape, fortran, dtype = readers[version](handle)
    except Exception:  # noqa: BLE001 - numpy parses the header with ast/tokenize: many ways to fail
        raise InputError("is not a readable NumPy .npy array (its header is damaged)", path) from None
    if dtype.hasobject:
        raise InputError("holds Python objects, which are not loaded for safety", path)
    nbytes = math.prod(shape) * dtype.itemsize
    raw = handle.read(nbytes) if nbytes <= limit else b""
    if len(raw) != nbytes:
        raise InputError(f"is truncated: the header declares {math.prod(shape)} values but the data holds "
                         f"{len(raw) // max(dtype.itemsize, 1)}", path)
    return np.frombuffer(raw, dtype).reshape(shape, order="F" if fortran else "C").copy()


def _array_data(array: np.ndarray, path, what: str) -> _Data:
    """A structured array with fields x, y, z, ... or an (N, 3+) array of numbers."""
    if array.dtype.names:
        fields = {name: _native(array[name]) for name in array.dtype.names}
        points = _xyz(fields, path, "fields")
        return _Data(points, attributes_from_columns(fields))
    if array.ndim != 2 or array.shape[1] < 3 or array.dtype.kind not in "biuf":
        raise InputError(f"holds {what} of shape {array.shape} and dtype {array.dtype}, "
                         "not (N, 3) or more columns of numbers", path)
    return _columns_data(array)


def _parse_npy(data: bytes, path) -> _Data:
    return _array_data(_npy_read(io.BytesIO(data), len(data), path), path, "an array")


def _parse_npz(data: bytes, path) -> _Data:
    """The (N, 3+) array 'points'; other arrays of N rows become attributes."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            members = {info.filename[:-4]: info for info in archive.infolist() if info.filename.endswith(".npy")}
            if "points" not in members:
                holds = ", ".join(sorted(members)) or "nothing"
                raise InputError(f"has no 'points' array (it holds: {holds})", path)
            arrays = {}
            for name, info in members.items():
                with archive.open(info) as handle:
                    arrays[name] = _npy_read(handle, info.file_size, path)
    except (zipfile.BadZipFile, NotImplementedError, ValueError, EOFError, zlib.error) as exc:
        raise InputError(f"is not a readable .npz archive ({str(exc)[:80].rstrip('.')})", path) from None
    result = _array_data(arrays.pop("points"), path, "a 'points' array")
    for name, array in arrays.items():
        if array.ndim >= 1 and len(array) == len(result.points) and array.dtype.kind in "biuf":
            result.attributes[name] = array
    return result


def _parse_las(data: bytes, path) -> _Data:

    return _Data(*read_las(data, path))


def _parse_e57(path) -> _Data:

    return _Data(*read_e57(path))


_PATH_PARSERS = {".e57": _parse_e57}
_PARSERS = {".las": _parse_las, ".laz": _parse_las,
            ".ply": _parse_ply, ".obj": _parse_obj, ".stl": _parse_stl, ".off": _parse_off, ".pcd": _parse_pcd,
            ".xyz": _parse_text, ".txt": _parse_text, ".csv": _parse_text, ".npy": _parse_npy, ".npz": _parse_npz}
