"""Survey-grade cloud formats: LAS / LAZ (laspy, lazrs backend) and E57 (pye57).

Both give points in the file's coordinates (LAS: scale and offset applied; E57:
each scan's pose applied, every scan merged), echo ``intensity`` on the app's
0-255 scale (uint8), and ``sensor`` (the scanner position of each point, for
outward normals) where the file has it: each E57 scan's pose translation, or
LAS extra dimensions ``sensor_x, sensor_y, sensor_z`` (what :func:`write_las`
writes). Other LAS extra dimensions become attributes by name.

LAS intensity is a uint16. The LAS 1.4 specification asks writers to scale it to
the full 16 bits, but many write the sensor's 8-bit value as it is: a file whose
intensities all lie in 0-255 is taken as 8-bit, any other is divided by 257
(65535 -> 255); a file whose intensities are all 0 records none, and the cloud gets
no ``intensity`` (so an intensity threshold does not remove every point). E57 intensity is read against the file's own limits (the scan's
``intensityLimits``, else the bounds declared in the point prototype, else the
values' range) and mapped linearly to 0-255; a scan without intensity among scans
with it reads as 255, so that an intensity threshold keeps it.

No Qt here: the CLI reads these files headless. Problems become one InputError
sentence naming the file.
"""

from __future__ import annotations

import io
import re
import numpy as np

from hullplanner_app.core.base.errors import InputError

LAS_EXTENSIONS = (".las", ".laz")
E57_EXTENSIONS = (".e57",)
# LAS point fields that are the point itself or that the app has no use for
_LAS_SKIP = {"X", "Y", "Z", "intensity", "return_number", "number_of_returns", "scan_direction_flag",
             "edge_of_flight_line", "synthetic", "key_point", "withheld", "overlap", "scanner_channel",
             "scan_angle_rank", "scan_angle", "user_data", "point_source_id", "classification_flags",
             "bit_fields", "raw_classification", "red", "green", "blue", "nir", "wavepacket_index",
             "wavepacket_offset", "wavepacket_size", "return_point_wave_location", "x_t", "y_t", "z_t"}


def attributes_from_columns(columns: dict) -> dict:
    """Per-point arrays by name; name_x, name_y, name_z (and nx, ny, nz) join into one (N, 3) array."""
    triples = {"normal": ("nx", "ny", "nz")} if {"nx", "ny", "nz"} <= columns.keys() else {}
    for name in columns:
        prefix = name[:-2]
        keys = (name, prefix + "_y", prefix + "_z")
        if name.endswith("_x") and prefix and prefix not in columns and prefix not in triples \
                and all(k in columns and columns[k].ndim == 1 for k in keys):
            triples[prefix] = keys
    member = {key: prefix for prefix, keys in triples.items() for key in keys}
    out = {}
    for name, column in columns.items():
        prefix = member.get(name)
        if prefix is None:
            out[name] = column
        elif prefix not in out:
            out[prefix] = np.column_stack([columns[k] for k in triples[prefix]])
    return out


def intensity_to_255(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Values between ``lo`` and ``hi`` mapped linearly onto 0-255 (uint8, clipped)."""
    values = np.asarray(values, dtype=np.float64)
    span = hi - lo
    if not np.isfinite(span) or span <= 0:
        return np.zeros(len(values), np.uint8) if lo <= 0 else np.full(len(values), 255, np.uint8)
    return np.clip(np.rint((values - lo) * (255.0 / span)), 0, 255).astype(np.uint8)


# ----------------------------------------------------------------------------- LAS / LAZ


def read_las(data: bytes, path) -> tuple[np.ndarray, dict]:
    """(points (N, 3) float64, attributes) of a LAS or LAZ file's bytes."""
    import laspy

    if not data.startswith(b"LASF"):
        raise InputError("is not a LAS/LAZ file (it does not start with 'LASF')", path)
    try:
        with laspy.open(io.BytesIO(data)) as reader:
            header = reader.header
            declared = int(header.point_count)
            if not header.are_points_compressed:
                holds = max(0, len(data) - int(header.offset_to_point_data)) // header.point_format.size
                if holds < declared:
                    raise InputError(f"is truncated: the header declares {declared} points but the data holds "
                                     f"{holds}", path)
        las = laspy.read(io.BytesIO(data), laz_backend=laspy.LazBackend.Lazrs)
    except InputError:
        raise
    except laspy.errors.LaspyException as exc:
        raise InputError(f"is not a readable LAS/LAZ file ({_first_line(exc)})", path) from None
    except Exception as exc:  # noqa: BLE001 - lazrs raises its own error types for damaged chunks
        raise InputError(f"is damaged or truncated: its points cannot be decoded ({_first_line(exc)})", path) \
            from None
    if len(las.points) < declared:
        raise InputError(f"is truncated: the header declares {declared} points but the data holds "
                         f"{len(las.points)}", path)
    points = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]).astype(np.float64)
    attributes: dict = {}
    names = set(las.point_format.dimension_names)
    raw = np.asarray(las.intensity) if "intensity" in names else np.zeros(0, np.uint16)
    if raw.any():  # all zero: the file records no intensity (photogrammetry, some converters)
        eight_bit = not len(raw) or int(raw.max()) <= 255
        attributes["intensity"] = raw.astype(np.uint8) if eight_bit else intensity_to_255(raw, 0, 65535)
    if "classification" in names:
        classes = np.asarray(las.classification)
        if len(classes) and classes.any():
            attributes["classification"] = classes.astype(np.uint8)
    if "gps_time" in names:
        times = np.asarray(las.gps_time, dtype=np.float64)
        if len(times) and times.any():
            attributes["gps_time"] = times
    extra = {}
    for name in las.point_format.extra_dimension_names:
        column = np.asarray(las[name])
        key = re.sub(r"\W+", "_", name).strip("_") or "extra"  # CloudCompare: "Original cloud index"
        if column.dtype.kind in "biuf" and column.ndim in (1, 2) and key not in extra:
            extra[key] = column.copy()

    attributes.update(attributes_from_columns(extra))
    sensor = attributes.get("sensor")
    if sensor is not None and (sensor.ndim != 2 or sensor.shape[1] != 3):
        attributes.pop("sensor")
    return points, attributes


def write_las(handle, points: np.ndarray, attributes: dict, compress: bool) -> None:
    """LAS 1.4, point format 6: x, y, z at 0.1 mm (coarser only for a cloud over 200 km), intensity
    scaled to 16 bits (255 -> 65535) and every other numeric attribute as an extra dimension
    (``sensor`` as sensor_x, sensor_y, sensor_z)."""
    import laspy

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    header = laspy.LasHeader(point_format=6, version="1.4")
    lo = points.min(axis=0) if len(points) else np.zeros(3)
    hi = points.max(axis=0) if len(points) else np.zeros(3)
    span = float((hi - lo).max())
    scale = 1e-4
    while span / scale > 2.0e9:
        scale *= 10.0
    header.offsets = np.floor(lo)
    header.scales = np.full(3, scale)
    columns = {}
    for name, array in attributes.items():
        array = np.asarray(array)
        if name == "intensity" or array.dtype.kind not in "biuf":
            continue
        if array.ndim == 2 and array.shape[1] == 3:
            for i, axis in enumerate("xyz"):
                columns[f"{name[:30]}_{axis}"] = array[:, i]
        elif array.ndim == 1:
            columns[name[:32]] = array  # LAS extra dimension names have 32 bytes
    header.add_extra_dims([laspy.ExtraBytesParams(name=name, type=_las_type(column.dtype))
                           for name, column in columns.items()])
    las = laspy.LasData(header)
    las.x, las.y, las.z = points[:, 0], points[:, 1], points[:, 2]
    if "intensity" in attributes:
        value = np.clip(np.asarray(attributes["intensity"], dtype=np.float64), 0, 255)
        las.intensity = np.rint(value * 257.0).astype(np.uint16)
    for name, column in columns.items():
        las[name] = column.astype(_las_type(column.dtype))
    las.write(handle, do_compress=compress, laz_backend=laspy.LazBackend.Lazrs if compress else None)


def _las_type(dtype: np.dtype) -> np.dtype:
    """The extra-bytes type for an attribute: LAS has 1-8 byte integers and floats, no bool."""
    dtype = np.dtype(dtype)
    return np.dtype("u1") if dtype.kind == "b" else dtype.newbyteorder("=")


def _first_line(exc: BaseException) -> str:
    return ((str(exc).strip().splitlines() or [type(exc).__name__])[0][:120]).rstrip(".")


# ----------------------------------------------------------------------------- E57


def read_e57(path) -> tuple[np.ndarray, dict]:
    """Every scan of an E57 file, each with its pose applied, merged into one cloud."""
    import pye57
    from pye57 import libe57

    try:
        e57 = pye57.E57(str(path))
    except libe57.E57Exception as exc:
        raise InputError(f"is not a readable E57 file ({_first_line(exc)})", path) from None
    try:
        if e57.scan_count == 0:
            raise InputError("holds no scans, so it has no points", path)
        parts, intensities, sensors = [], [], []
        for index in range(e57.scan_count):
            header = e57.get_header(index)
            try:
                scan = e57.read_scan(index, intensity=True, ignore_missing_fields=True, transform=True)
            except libe57.E57Exception as exc:
                raise InputError(f"has a damaged scan {index} ({_first_line(exc)})", path) from None
            xyz = np.column_stack([scan["cartesianX"], scan["cartesianY"], scan["cartesianZ"]]).astype(np.float64)
            parts.append(xyz)
            origin = np.asarray(header.translation, dtype=np.float64) if header.has_pose() else np.zeros(3)
            sensors.append(np.broadcast_to(origin, xyz.shape))
            if "intensity" in scan:
                lo, hi = _e57_intensity_limits(header, scan["intensity"])
                intensities.append(intensity_to_255(scan["intensity"], lo, hi))
            else:  # full strength, so that an intensity threshold keeps the scan
                intensities.append(None)
        points = np.vstack(parts) if parts else np.zeros((0, 3))
        if not len(points):
            raise InputError(f"holds {e57.scan_count} scan{'s' if e57.scan_count != 1 else ''} but no points", path)
        attributes = {"scan": np.concatenate([np.full(len(p), i, np.int16) for i, p in enumerate(parts)])}
        if any(i is not None for i in intensities):
            attributes["intensity"] = np.concatenate([np.full(len(p), 255, np.uint8) if i is None else i
                                                      for i, p in zip(intensities, parts)])
        if any(header_pose for header_pose in _poses(e57)):
            attributes["sensor"] = np.vstack(sensors).astype(np.float32)
        return points, attributes
    finally:
        e57.close()


def _poses(e57) -> list[bool]:
    return [e57.get_header(i).has_pose() for i in range(e57.scan_count)]


def _e57_intensity_limits(header, values) -> tuple[float, float]:
    """The scan's intensityLimits, else the prototype's declared bounds, else the values' range."""
    from pye57 import libe57

    try:
        if header.node.isDefined("intensityLimits"):
            return float(header.intensityMinimum), float(header.intensityMaximum)
    except libe57.E57Exception:
        pass
    try:
        node = libe57.StructureNode(header.points.prototype())["intensity"]
        for kind in (libe57.FloatNode, libe57.ScaledIntegerNode, libe57.IntegerNode):
            try:
                typed = kind(node)
            except libe57.E57Exception:
                continue
            lo, hi = (typed.scaledMinimum(), typed.scaledMaximum()) if kind is libe57.ScaledIntegerNode \
                else (typed.minimum(), typed.maximum())
            if np.isfinite(lo) and np.isfinite(hi) and hi > lo and hi - lo < 1e30:
                return float(lo), float(hi)
    except (libe57.E57Exception, KeyError, TypeError):
        pass
    values = np.asarray(values, dtype=np.float64)
    return (float(values.min()), float(values.max())) if len(values) else (0.0, 1.0)
