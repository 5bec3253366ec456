"""Point clouds and triangle meshes as plain numpy containers.

Coordinates are metres in the hull frame: x to starboard, y forward, z up
(z = 0 at the waterline, negative below it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _check_rows(name: str, arrays: dict[str, np.ndarray], n: int) -> None:
    for key, arr in arrays.items():
        if len(arr) != n:
            raise ValueError(f"{name} attribute {key!r} has {len(arr)} rows, expected {n}")


@dataclass
class PointCloud:
    """Points (N, 3) in metres with per-point attributes (arrays of N rows).

    Attributes used across the app: ``intensity`` (sonar echo, 0-255), ``frame``
    and ``beam`` and ``bin`` (where in the survey a point came from), ``sensor``
    (N, 3: sonar position when the point was measured, for outward normals) and,
    for simulated surveys, ``truth`` (true component or noise kind, see
    ``truth_names``).
    """

    points: np.ndarray
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    truth_names: dict[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.points = np.ascontiguousarray(self.points, dtype=np.float64).reshape(-1, 3)
        _check_rows("point", self.attributes, len(self.points))

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, index: np.ndarray) -> "PointCloud":
        """The points selected by a boolean mask or an index array, attributes kept."""
        return PointCloud(
            self.points[index],
            {k: v[index] for k, v in self.attributes.items()},
            dict(self.truth_names),
        )

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if len(self.points) == 0:
            return np.zeros(3), np.zeros(3)
        return self.points.min(axis=0), self.points.max(axis=0)


@dataclass
class TriangleMesh:
    """Vertices (V, 3) in metres, faces (F, 3) vertex indices, optional attributes.

    ``face_attributes['component']`` holds a component id per face when known;
    ``component_names`` maps those ids to names (hull, rudder, ...).
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_attributes: dict[str, np.ndarray] = field(default_factory=dict)
    face_attributes: dict[str, np.ndarray] = field(default_factory=dict)
    component_names: dict[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64).reshape(-1, 3)
        _check_rows("vertex", self.vertex_attributes, len(self.vertices))
        _check_rows("face", self.face_attributes, len(self.faces))

    @property
    def n_triangles(self) -> int:
        return len(self.faces)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if len(self.vertices) == 0:
            return np.zeros(3), np.zeros(3)
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def face_normals(self) -> np.ndarray:
        """Unit normals by the right-hand rule (zero for degenerate faces)."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, length, out=np.zeros_like(n), where=length > 0)

    def vertex_normals(self) -> np.ndarray:
        """Unit normals at the vertices: the area-weighted mean of the faces round each
        (zero where no face is), as a renderer's smooth shading wants them."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # length is twice the area
        index = self.faces.ravel()
        total = np.stack([np.bincount(index, np.repeat(n[:, k], 3), minlength=len(self.vertices))
                          for k in range(3)], axis=1)
        length = np.linalg.norm(total, axis=1, keepdims=True)
        return np.divide(total, length, out=np.zeros_like(total), where=length > 0)

    def face_areas(self) -> np.ndarray:
        v = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)

    @staticmethod
    def concatenate(meshes: list["TriangleMesh"]) -> "TriangleMesh":
        """One mesh holding all the given ones; attributes present in all are kept."""
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        vertices = np.vstack([m.vertices for m in meshes])
        faces = np.vstack([m.faces + o for m, o in zip(meshes, offsets)])
        fkeys = set.intersection(*(set(m.face_attributes) for m in meshes))
        vkeys = set.intersection(*(set(m.vertex_attributes) for m in meshes))
        names: dict[int, str] = {}
        for m in meshes:
            names.update(m.component_names)
        return TriangleMesh(
            vertices,
            faces,
            {k: np.concatenate([m.vertex_attributes[k] for m in meshes]) for k in vkeys},
            {k: np.concatenate([m.face_attributes[k] for m in meshes]) for k in fkeys},
            names,
        )


def describe_point(p) -> str:
    """A point as the operator reads it: ``(x, y, z) m`` to the centimetre."""
    return "(" + ", ".join(f"{float(v):.2f}" for v in p) + ") m"
