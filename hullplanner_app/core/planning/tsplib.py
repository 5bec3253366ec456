"""TSPLIB files: read symmetric TSP instances and compute their lengths by the TSPLIB rules.

The tour solver is checked against published optimal tours, and those optima are only
comparable when every edge is measured exactly as TSPLIB defines it (Reinelt, "TSPLIB 95",
section 2): Euclidean distances rounded to the nearest integer (EUC_2D, EUC_3D), rounded up
(CEIL_2D), the pseudo-Euclidean ATT rule, and GEO great-circle distances on the idealised
sphere of radius 6378.388 km from coordinates written as degrees.minutes. This module
implements those rules and the EXPLICIT matrix formats, so a TSPLIB file gives the same
integer edge weights as the published optima were computed with.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hullplanner_app.core.base.errors import InputError

#: Optimal tour lengths published with TSPLIB (symmetric TSP), by instance name.
KNOWN_OPTIMAL_LENGTHS: dict[str, int] = {
    "burma14": 3323, "ulysses16": 6859, "ulysses22": 7013, "att48": 10628, "eil51": 426,
    "berlin52": 7542, "st70": 675, "eil76": 538, "pr76": 108159, "gr96": 55209, "rat99": 1211,
    "kroA100": 21282, "kroB100": 22141, "kroC100": 20749, "kroD100": 21294, "kroE100": 22068,
    "rd100": 7910, "eil101": 629, "lin105": 14379, "pr107": 44303, "pr124": 59030,
    "bier127": 118282, "ch130": 6110, "pr136": 96772, "gr137": 69853, "pr144": 58537,
    "ch150": 6528, "kroA150": 26524, "kroB150": 26130, "pr152": 73682, "u159": 42080,
    "rat195": 2323, "d198": 15780, "kroA200": 29368, "kroB200": 29437, "gr202": 40160,
    "ts225": 126643, "tsp225": 3916, "pr226": 80369, "gr229": 134602, "gil262": 2378,
    "pr264": 49135, "a280": 2579, "pr299": 48191, "lin318": 42029, "rd400": 15281,
    "fl417": 11861, "gr431": 171414, "pr439": 107217, "pcb442": 50778, "d493": 35002,
    "att532": 27686, "ali535": 202339, "u574": 36905, "rat575": 6773, "p654": 34643,
    "d657": 48912, "gr666": 294358, "u724": 41910, "rat783": 8806, "pr1002": 259045,
}

#: The edge-weight types whose lengths this reader computes from coordinates.
COORDINATE_TYPES = ("EUC_2D", "EUC_3D", "CEIL_2D", "ATT", "GEO")

# The GEO rule's constants, exactly as TSPLIB fixes them (not math.pi: the published
# optima were computed with PI = 3.141592).
_GEO_PI = 3.141592
_GEO_RADIUS_KM = 6378.388

_EXPLICIT_FORMATS = ("FULL_MATRIX", "UPPER_ROW", "LOWER_ROW", "UPPER_DIAG_ROW", "LOWER_DIAG_ROW",
                     "UPPER_COL", "LOWER_COL", "UPPER_DIAG_COL", "LOWER_DIAG_COL")


@dataclass
class TsplibInstance:
    """One symmetric TSP instance: its header fields, coordinates and integer edge weights."""

    name: str
    dimension: int
    edge_weight_type: str
    comment: str = ""
    coordinates: np.ndarray | None = None  # (n, 2) or (n, 3) as written in the file
    explicit_weights: np.ndarray | None = None  # (n, n) for EDGE_WEIGHT_TYPE EXPLICIT
    optimal_length: int | None = None  # from the file (OPTIMUM/BEST_KNOWN) or the TSPLIB table
    path: str | None = None
    header: dict[str, str] = field(default_factory=dict)

    def distance_matrix(self) -> np.ndarray:
        """The (n, n) float64 matrix of TSPLIB edge weights (whole numbers)."""
        if self.explicit_weights is not None:
            return self.explicit_weights.astype(np.float64, copy=True)
        return tsplib_distances(self.coordinates, self.edge_weight_type)

    def tour_length(self, order) -> int:
        """Length of the closed tour visiting the cities in ``order`` (0-based), by the TSPLIB rules."""
        return tour_length(self.distance_matrix(), order)


def _nint(x: np.ndarray) -> np.ndarray:
    """TSPLIB's nint: (int)(x + 0.5), i.e. round half up (distances are never negative)."""
    return np.floor(x + 0.5)


def tsplib_distances(coordinates: np.ndarray, edge_weight_type: str) -> np.ndarray:
    """All pairwise TSPLIB distances for coordinates under one EDGE_WEIGHT_TYPE.

    The result is float64 holding whole numbers, with a zero diagonal.
    """
    c = np.asarray(coordinates, dtype=np.float64)
    kind = edge_weight_type.upper()
    if kind in ("EUC_2D", "CEIL_2D", "ATT"):
        c = c[:, :2]
    if kind in ("EUC_2D", "EUC_3D", "CEIL_2D", "ATT"):
        diff = c[:, None, :] - c[None, :, :]
        sq = np.einsum("ijk,ijk->ij", diff, diff)
        if kind == "ATT":
            r = np.sqrt(sq / 10.0)
            t = _nint(r)
            d = np.where(t < r, t + 1.0, t)
        elif kind == "CEIL_2D":
            d = np.ceil(np.sqrt(sq))
        else:
            d = _nint(np.sqrt(sq))
    elif kind == "GEO":
        # degrees.minutes -> radians; the degrees are the truncated part (as in TSPLIB's
        # and Concorde's code), so that negative coordinates keep the sign of their minutes.
        deg = np.trunc(c[:, :2])
        minutes = c[:, :2] - deg
        rad = _GEO_PI * (deg + 5.0 * minutes / 3.0) / 180.0
        lat, lon = rad[:, 0], rad[:, 1]
        q1 = np.cos(lon[:, None] - lon[None, :])
        q2 = np.cos(lat[:, None] - lat[None, :])
        q3 = np.cos(lat[:, None] + lat[None, :])
        arg = np.clip(0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3), -1.0, 1.0)
        d = np.trunc(_GEO_RADIUS_KM * np.arccos(arg) + 1.0)
    else:
        raise InputError(f"EDGE_WEIGHT_TYPE {edge_weight_type} is not one of {', '.join(COORDINATE_TYPES)}")
    np.fill_diagonal(d, 0.0)
    return d


def tour_length(dist: np.ndarray, order) -> float:
    """Length of the closed tour ``order`` (0-based city indices) under the matrix ``dist``."""
    order = np.asarray(order, dtype=np.int64)
    if order.size == 0:
        return 0
    total = dist[order, np.roll(order, -1)].sum()
    return int(total) if float(total).is_integer() else float(total)


def read_tsplib(path: str | os.PathLike) -> TsplibInstance:
    """Read a symmetric TSPLIB file (TYPE TSP) with coordinates or an explicit matrix.

    Any problem (unreadable file, missing DIMENSION, unsupported type, too few or
    malformed numbers) raises InputError with one sentence naming the file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise InputError("does not exist", path) from None
    except IsADirectoryError:
        raise InputError("is a folder, not a TSPLIB file", path) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None

    header: dict[str, str] = {}
    sections: dict[str, list[str]] = {}
    current: str | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            continue
        upper = line.upper()
        if upper == "EOF":
            break
        word = upper.split()[0].rstrip(":")
        if word.endswith("_SECTION"):
            current = word
            sections[current] = []
            continue
        if current is not None and _is_numeric_line(line):
            sections[current].append(line)
        elif ":" in line:
            key, value = line.split(":", 1)
            header[key.strip().upper()] = value.strip()
            current = None
        elif current is not None:
            sections[current].append(line)  # malformed data: the section's parser names it
        else:
            raise InputError(f"has a line that is neither a KEY: VALUE header nor in a section: {line[:40]!r}", path)

    kind = header.get("TYPE", "TSP").split()[0].upper() if header.get("TYPE") else "TSP"
    if kind == "ATSP":
        raise InputError("is an asymmetric (ATSP) instance; only symmetric TSP files are supported", path)
    if kind not in ("TSP",):
        raise InputError(f"has TYPE {kind}, not TSP", path)
    if "DIMENSION" not in header:
        raise InputError("has no DIMENSION line", path)
    try:
        n = int(header["DIMENSION"])
    except ValueError:
        raise InputError(f"has DIMENSION {header['DIMENSION']!r}, not a whole number", path) from None
    if n < 1:
        raise InputError("has a DIMENSION below 1", path)
    ewt = header.get("EDGE_WEIGHT_TYPE", "").upper()
    if not ewt:
        raise InputError("has no EDGE_WEIGHT_TYPE line", path)

    name = header.get("NAME", path.stem)
    optimal = None
    for key in ("OPTIMUM", "OPTIMAL", "BEST_KNOWN", "OPTIMAL_LENGTH"):
        if key in header:
            try:
                optimal = int(float(header[key]))
            except ValueError:
                pass
    if optimal is None:
        optimal = KNOWN_OPTIMAL_LENGTHS.get(name)

    inst = TsplibInstance(name=name, dimension=n, edge_weight_type=ewt, comment=header.get("COMMENT", ""),
                          optimal_length=optimal, path=str(path), header=header)
    if ewt == "EXPLICIT":
        fmt = header.get("EDGE_WEIGHT_FORMAT", "").upper()
        if fmt not in _EXPLICIT_FORMATS:
            raise InputError(f"has EDGE_WEIGHT_FORMAT {fmt or 'missing'}, not one of {', '.join(_EXPLICIT_FORMATS)}",
                             path)
        if "EDGE_WEIGHT_SECTION" not in sections:
            raise InputError("has EDGE_WEIGHT_TYPE EXPLICIT but no EDGE_WEIGHT_SECTION", path)
        values = _numbers(sections["EDGE_WEIGHT_SECTION"], path, "EDGE_WEIGHT_SECTION")
        inst.explicit_weights = _explicit_matrix(values, n, fmt, path)
        if "NODE_COORD_SECTION" in sections or "DISPLAY_DATA_SECTION" in sections:
            sec = "NODE_COORD_SECTION" if "NODE_COORD_SECTION" in sections else "DISPLAY_DATA_SECTION"
            try:
                inst.coordinates = _coordinates(sections[sec], n, None, path, sec)
            except InputError:
                inst.coordinates = None  # display data is optional; the weights define the instance
        return inst
    if ewt not in COORDINATE_TYPES:
        raise InputError(f"has EDGE_WEIGHT_TYPE {ewt}, not one of EXPLICIT, {', '.join(COORDINATE_TYPES)}", path)
    if "NODE_COORD_SECTION" not in sections:
        raise InputError("has no NODE_COORD_SECTION", path)
    dims = 3 if ewt == "EUC_3D" else 2
    inst.coordinates = _coordinates(sections["NODE_COORD_SECTION"], n, dims, path, "NODE_COORD_SECTION")
    return inst


def _is_numeric_line(line: str) -> bool:
    first = line.split()[0]
    try:
        float(first)
        return True
    except ValueError:
        return False


def _numbers(lines: list[str], path: Path, section: str) -> np.ndarray:
    try:
        return np.array([float(tok) for line in lines for tok in line.split()], dtype=np.float64)
    except ValueError as exc:
        raise InputError(f"has a value in {section} that is not a number ({exc})", path) from None


def _coordinates(lines: list[str], n: int, dims: int | None, path: Path, section: str) -> np.ndarray:
    rows = []
    for line in lines:
        parts = line.split()
        if dims is None:
            dims = len(parts) - 1
        if len(parts) != dims + 1:
            raise InputError(f"has a {section} line with {len(parts) - 1} coordinates instead of {dims}: "
                             f"{line[:40]!r}", path)
        try:
            rows.append([float(v) for v in parts[1:]])
        except ValueError:
            raise InputError(f"has a {section} line that is not numbers: {line[:40]!r}", path) from None
    if len(rows) != n:
        raise InputError(f"has {len(rows)} nodes in {section} but DIMENSION {n}", path)
    coords = np.asarray(rows, dtype=np.float64).reshape(n, dims)
    if not np.isfinite(coords).all():
        raise InputError(f"has a coordinate in {section} that is not finite", path)
    return coords


def _explicit_matrix(values: np.ndarray, n: int, fmt: str, path: Path) -> np.ndarray:
    # For a symmetric matrix a column-wise triangle is the other row-wise triangle.
    fmt = {"UPPER_COL": "LOWER_ROW", "LOWER_COL": "UPPER_ROW",
           "UPPER_DIAG_COL": "LOWER_DIAG_ROW", "LOWER_DIAG_COL": "UPPER_DIAG_ROW"}.get(fmt, fmt)
    expected = {"FULL_MATRIX": n * n, "UPPER_ROW": n * (n - 1) // 2, "LOWER_ROW": n * (n - 1) // 2,
                "UPPER_DIAG_ROW": n * (n + 1) // 2, "LOWER_DIAG_ROW": n * (n + 1) // 2}[fmt]
    if values.size != expected:
        raise InputError(f"has {values.size} numbers in EDGE_WEIGHT_SECTION but {fmt} of DIMENSION {n} needs "
                         f"{expected}", path)
    if not np.isfinite(values).all() or (values < 0).any():
        raise InputError("has an edge weight in EDGE_WEIGHT_SECTION that is negative or not finite", path)
    m = np.zeros((n, n), dtype=np.float64)
    if fmt == "FULL_MATRIX":
        m = values.reshape(n, n).copy()
        if not np.allclose(m, m.T):
            raise InputError("has a FULL_MATRIX that is not symmetric; only symmetric TSP is supported", path)
        np.fill_diagonal(m, 0.0)
        return m
    if fmt == "UPPER_ROW":
        iu = np.triu_indices(n, 1)
    elif fmt == "LOWER_ROW":
        iu = np.tril_indices(n, -1)
    elif fmt == "UPPER_DIAG_ROW":
        iu = np.triu_indices(n, 0)
    else:
        iu = np.tril_indices(n, 0)
    m[iu] = values
    m = np.maximum(m, m.T)
    np.fill_diagonal(m, 0.0)
    return m


def read_tour(path: str | os.PathLike, dimension: int | None = None) -> np.ndarray:
    """Read a TSPLIB .tour file's TOUR_SECTION as 0-based city indices."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None
    ids: list[int] = []
    inside = False
    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            continue
        if line.upper().startswith("TOUR_SECTION"):
            inside = True
            continue
        if inside:
            for tok in line.split():
                if tok == "-1" or tok.upper() == "EOF":
                    inside = False
                    break
                try:
                    ids.append(int(tok) - 1)
                except ValueError:
                    raise InputError(f"has a TOUR_SECTION entry that is not a whole number: {tok!r}", path) from None
    if not ids:
        raise InputError("has no TOUR_SECTION", path)
    order = np.asarray(ids, dtype=np.int64)
    n = dimension if dimension is not None else order.size
    if order.size != n or np.unique(order).size != n or order.min() < 0 or order.max() >= n:
        raise InputError(f"does not visit each of the {n} cities exactly once", path)
    return order


def geo_distance(lat_lon_a: tuple[float, float], lat_lon_b: tuple[float, float]) -> int:
    """One TSPLIB GEO distance (km, integer) between two degrees.minutes coordinates."""
    d = tsplib_distances(np.array([lat_lon_a, lat_lon_b], dtype=np.float64), "GEO")
    return int(d[0, 1])
