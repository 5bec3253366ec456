"""Bring a cloud or mesh from another tool into the hull frame: units, axes, a 4x4 transform.

The hull frame (core/base/geometry.py) is metres, x to starboard, y forward, z up. A
file from CAD or a scanner may be in millimetres, with x forward (the usual CAD
and ROS body convention) or y up (many mesh tools). At import, three steps are
applied in this order:

1. units: the coordinates are multiplied by the unit's length in metres;
2. axes: the file's forward axis becomes +y and its up axis +z (starboard, +x, is
   forward x up, so the result is a proper rotation, never a mirror);
3. matrix: a general 4x4 affine transform (CloudCompare's Apply Transformation),
   applied last, so its translation is in metres in the hull frame.

Positions (points, mesh vertices, the ``sensor`` attribute) get the whole affine
map, normals its linear part (inverse transpose, renormalised), and a mirroring
matrix reverses the triangles' winding so that normals still point outwards.
The choice is recorded in the project (``project.source["import_transform"]``
for the cloud, the model's meshing result for a mesh, see results.store_imported_model), so it is
saved, shown and repeatable.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
UNIT_WORDS = {"m": "metres", "cm": "centimetres", "mm": "millimetres", "in": "inches", "ft": "feet"}

AXIS_NAMES = ("x", "y", "z", "-x", "-y", "-z")
AXES_HELP = "two different axes among x, y, z, each with an optional sign (e.g. x,z or -y,z)"


def parse_axis(text: str) -> np.ndarray:
    """'x', '+y', '-z' as a unit vector; ValueError otherwise."""
    word = text.strip().lower()
    sign = -1.0 if word.startswith("-") else 1.0
    word = word.lstrip("+-")
    if word not in ("x", "y", "z") or text.strip().lower().count("-") + text.strip().count("+") > 1:
        raise ValueError(text)
    vector = np.zeros(3)
    vector["xyz".index(word)] = sign
    return vector


def axis_name(text: str) -> str:
    """The canonical spelling of an axis: 'x', '-y' ('+x' and 'X' become 'x')."""
    vector = parse_axis(text)
    i = int(np.flatnonzero(vector)[0])
    return ("-" if vector[i] < 0 else "") + "xyz"[i]


def parse_axes(text: str) -> tuple[str, str]:
    """--axes FORWARD,UP: the file's axis that points forward and the one that points up."""
    words = [w for w in re.split(r"[,\s]+", str(text).strip()) if w]
    try:
        if len(words) != 2:
            raise ValueError(text)
        forward, up = axis_name(words[0]), axis_name(words[1])
        if abs(float(parse_axis(forward) @ parse_axis(up))) > 0.5:
            raise ValueError(text)
    except ValueError:
        raise InputError(f"--axes needs FORWARD,UP as {AXES_HELP}, not {text!r}") from None
    return forward, up


def axes_rotation(forward: str, up: str) -> np.ndarray:
    """The 3x3 rotation taking file coordinates to the hull frame (rows: starboard, forward, up)."""
    f, u = parse_axis(forward), parse_axis(up)
    return np.vstack([np.cross(f, u), f, u])


def parse_matrix(text: str) -> np.ndarray:
    """--transform: a file of 16 numbers (a 4x4 matrix by rows, as CloudCompare saves it) or the
    16 numbers themselves, separated by commas or spaces. Checked: finite, affine (last row
    0 0 0 1) and invertible."""
    text = str(text).strip()
    candidate = Path(text)
    words = [w for w in re.split(r"[,;\s\[\]]+", text) if w]
    source = None
    if candidate.is_file() or (len(words) == 1 and not _number(words[0])):
        source = candidate
        if not candidate.exists():
            raise InputError("does not exist (--transform takes a 4x4 matrix file or 16 numbers)", candidate)
        try:
            content = candidate.read_text("utf-8", errors="replace")
        except OSError as exc:
            raise InputError(f"cannot be read ({exc.strerror or exc})", candidate) from None
        words = [w for line in content.splitlines() for w in re.split(r"[,;\s\[\]]+", line.split("#", 1)[0]) if w]
    bad = next((w for w in words if not _number(w)), None)
    if source is not None and (bad is not None or len(words) != 16):
        problem = f"holds {bad[:20]!r}, which is not a number" if bad is not None else f"holds {len(words)} values"
        raise InputError(f"{problem}, but a --transform file needs a 4x4 matrix (16 numbers by rows)", source)
    if bad is not None or len(words) != 16:
        raise InputError(f"--transform needs a 4x4 matrix file or 16 numbers by rows, not {text[:60]!r}")
    values = [float(w) for w in words]
    matrix = np.array(values, dtype=np.float64).reshape(4, 4)
    if not np.isfinite(matrix).all():
        raise InputError("the --transform matrix holds NaN or infinite values", source)
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise InputError("the --transform matrix's last row must be 0 0 0 1 (an affine transform), not "
                         + " ".join(f"{v:g}" for v in matrix[3]), source)
    if abs(np.linalg.det(matrix[:3, :3])) < 1e-12:
        raise InputError("the --transform matrix is singular (it flattens the model)", source)
    return matrix


def _number(word: str) -> bool:
    try:
        float(word)
        return True
    except ValueError:
        return False


@dataclass(frozen=True)
class ImportTransform:
    """Units, axes and a matrix for one imported file; see the module docstring."""

    units: str = "m"
    forward: str = "y"
    up: str = "z"
    matrix: tuple | None = None  # 16 floats by rows, or None for the identity

    def __post_init__(self):

        if self.units not in UNITS:
            raise InputError(f"unknown units {self.units!r} (use one of {', '.join(UNITS)})")
        forward, up = parse_axes(f"{self.forward},{self.up}")
        object.__setattr__(self, "forward", forward)
        object.__setattr__(self, "up", up)
        if self.matrix is not None:
            m = np.asarray(self.matrix, dtype=np.float64).reshape(4, 4)
            object.__setattr__(self, "matrix", None if np.array_equal(m, np.eye(4)) else tuple(m.ravel().tolist()))

    @classmethod
    def coerce(cls, value) -> "ImportTransform":
        """An ImportTransform from itself, a unit name or None (metres, hull frame)."""
        if isinstance(value, cls):
            return value
        return cls(units=value or "m")

    @property
    def axes(self) -> str:
        return f"{self.forward},{self.up}"

    @property
    def moves(self) -> bool:
        """True when axes or matrix change the coordinates (units aside)."""
        return self.axes != "y,z" or self.matrix is not None

    @property
    def is_identity(self) -> bool:
        return self.units == "m" and not self.moves

    def user_matrix(self) -> np.ndarray:
        return np.eye(4) if self.matrix is None else np.array(self.matrix, dtype=np.float64).reshape(4, 4)

    def affine(self) -> np.ndarray:
        """The whole map, file coordinates to hull-frame metres: matrix @ axes @ units."""

        first = np.eye(4)
        first[:3, :3] = axes_rotation(self.forward, self.up) * UNITS[self.units]
        return self.user_matrix() @ first

    def motion(self) -> np.ndarray:
        """The map after the units (axes then matrix), applied to coordinates already in metres."""
        first = np.eye(4)
        first[:3, :3] = axes_rotation(self.forward, self.up)
        return self.user_matrix() @ first

    def record(self, source=None) -> dict:
        """What the project keeps: the file, the units, the axes and the matrices (by rows)."""
        out = {"units": self.units, "forward": self.forward, "up": self.up,
               "matrix": self.user_matrix().tolist(), "affine": self.affine().tolist()}
        return ({"file": str(source)} if source is not None else {}) | out

    @classmethod
    def from_record(cls, record: dict) -> "ImportTransform":
        return cls(units=str(record.get("units", "m")), forward=str(record.get("forward", "y")),
                   up=str(record.get("up", "z")),
                   matrix=tuple(np.asarray(record.get("matrix", np.eye(4)), float).ravel().tolist()))

    def describe(self) -> str:
        """One line for the operator: 'mm, x forward, z up, matrix applied'."""
        parts = [self.units, f"{self.forward} forward", f"{self.up} up"]
        if self.matrix is not None:
            parts.append("4x4 matrix applied")
        return ", ".join(parts)


def transform_cloud(cloud: PointCloud, affine: np.ndarray) -> PointCloud:
    """A new cloud with points and sensor positions mapped by ``affine``, normals by its linear part."""
    points = apply_affine(cloud.points, affine)
    attributes = dict(cloud.attributes)
    if "sensor" in attributes:
        sensor = np.asarray(attributes["sensor"])
        attributes["sensor"] = apply_affine(sensor, affine).astype(sensor.dtype if sensor.dtype.kind == "f" else
                                                                   np.float64)
    if "normal" in attributes:
        attributes["normal"] = transform_normals(attributes["normal"], affine)
    return PointCloud(points, attributes, dict(cloud.truth_names))


def transform_mesh(mesh: TriangleMesh, affine: np.ndarray) -> TriangleMesh:
    """A new mesh mapped by ``affine``; a mirroring map reverses the winding (outward normals stay out)."""
    vertex_attributes = dict(mesh.vertex_attributes)
    if "normal" in vertex_attributes:
        vertex_attributes["normal"] = transform_normals(vertex_attributes["normal"], affine)
    faces = mesh.faces[:, ::-1] if np.linalg.det(affine[:3, :3]) < 0 else mesh.faces
    return TriangleMesh(apply_affine(mesh.vertices, affine), faces, vertex_attributes,
                        dict(mesh.face_attributes), dict(mesh.component_names))


def apply_affine(points: np.ndarray, affine: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return points @ affine[:3, :3].T + affine[:3, 3]


def transform_normals(normals: np.ndarray, affine: np.ndarray) -> np.ndarray:
    normals = np.asarray(normals)
    out = np.asarray(normals, dtype=np.float64).reshape(-1, 3) @ np.linalg.inv(affine[:3, :3])
    length = np.linalg.norm(out, axis=1, keepdims=True)
    out = np.divide(out, length, out=np.zeros_like(out), where=length > 0)
    return out.astype(normals.dtype if normals.dtype.kind == "f" else np.float64)


def suggest_units(points, preferred: str | None = None) -> str:
    """The unit that brings the file's extent into the range of ship hulls (1 m to 400 m), 'm' when
    metres already fit: the default of the import dialog (a model 12,000 units long is in mm).
    ``preferred`` (the last choice) wins whenever it fits too: 5,000 units may be cm or mm."""

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return preferred if preferred in UNITS else "m"
    span = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    if not math.isfinite(span):
        return "m"
    if preferred in UNITS and 1.0 <= span * UNITS[preferred] <= 400.0:
        return preferred
    if 0.5 <= span <= 2000.0:
        return "m"
    order = ("mm", "cm", "in", "ft") if span > 2000.0 else ("m",)
    for unit in order:
        if 1.0 <= span * UNITS[unit] <= 400.0:
            return unit
    return "m"
