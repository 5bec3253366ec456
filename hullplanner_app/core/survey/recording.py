"""Sonar recordings: ROS 1 bags and ROS 2 bag folders (sqlite3 or MCAP) into a survey.

Read with the ``rosbags`` library (pure Python, no ROS install). What is read:

- pings: ``marine_acoustic_msgs/ProjectedSonarImage`` (also the older package name
  ``acoustic_msgs``): header (stamp = time of transmission, frame_id = the sonar
  frame), ping_info (tx_beamwidths: the vertical beam width), beam_directions
  (unit vectors in the sonar frame: Z along the fan's centre line, X up, Y to
  starboard), ranges (bin centres, metres) and image (SonarImageData: row-major
  with the beam index running fastest, i.e. ``data[bin * beam_count + beam]``);
- navigation: ``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped`` or
  ``geometry_msgs/PoseWithCovarianceStamped``: the pose of the vehicle body (REP-103
  FLU: x forward, y left, z up) in the world frame (REP-105 map/odom: ENU, z up);
- the mount: the chain of ``/tf_static`` (and, for a sonar on a pan or tilt
  actuator, ``/tf``) transforms from the navigation's body frame (Odometry's
  child_frame_id; for poses, the root of the sonar's TF tree) to the sonar's
  header.frame_id; or ``--mount X,Y,Z,ROLL,PITCH,YAW`` (see ``mount_from_state``).

Each ping becomes a survey frame: the body pose interpolated at the ping's stamp
(position linearly, rotation by slerp), composed with the mount (interpolated the
same way when it moves), gives the world-from-sonar pose; the image becomes the
frame's intensity on the app's 0-255 scale (``to_intensity``). Pings outside the
navigation's (or a moving mount's) time span are dropped and counted. Points are
then extracted as for every survey (``Survey.extract_points``).

Memory is bounded by a chunk of pings whatever the recording's size: frames are
written to ``intensity.npy`` as they come and read back memory-mapped. Writing the
import into a survey folder or a project is core/document/recording_import.py.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from hullplanner_app.core.base.errors import Cancelled, InputError
from hullplanner_app.core.base.mesh_quality import raycasting_scene
from hullplanner_app.core.io.fileio import read_mesh
from hullplanner_app.core.survey.survey import FLU_FROM_SONAR, INTENSITY_FILE, SonarConfig, Survey, beam_azimuths_of

# marine_acoustic_msgs 2.0.2 (github.com/apl-ocean-engineering/marine_msgs), comments shortened
PING_INFO_MSG = """\
# Center frequency of sonar in Hz; 0 if unavailable
float32 frequency
# Speed of sound (m/s) used to calculate ranges; 0 if unavailable
float32 sound_speed
# Sonar reported -3db beamwidths, radians; may be empty
float32[] tx_beamwidths
float32[] rx_beamwidths
"""
SONAR_IMAGE_DATA_MSG = """\
bool    is_bigendian
uint32  DTYPE_UINT8 = 0
uint32  DTYPE_INT8 = 1
uint32  DTYPE_UINT16 = 2
uint32  DTYPE_INT16 = 3
uint32  DTYPE_UINT32 = 4
uint32  DTYPE_INT32 = 5
uint32  DTYPE_UINT64 = 6
uint32  DTYPE_INT64 = 7
uint32  DTYPE_FLOAT32 = 8
uint32  DTYPE_FLOAT64 = 9
uint32  dtype
# the number of beams associated with the image
uint32 beam_count
# The actual pixel data in row-major (beam_index major) format
uint8[] data
"""
PROJECTED_SONAR_IMAGE_MSG = """\
# Single scan from an imaging sonar
# The Z-axis is centered in the plane of the fan ("forward"), with X up.
# For sonars with a 1D array, the beams lie on the Y-Z plane, and each beam has
# an azimuth (rotation about X) value. Zero azimuth is in the direction of the Z-axis.
# The header time should be the time the ping was transmitted.
std_msgs/Header header
PingInfo ping_info
geometry_msgs/Vector3[] beam_directions
# Center of each range bin in meters; not necessarily equally spaced or starting at zero.
float32[] ranges
SonarImageData image
"""
SONAR_PACKAGES = ("marine_acoustic_msgs", "acoustic_msgs")
SONAR_TYPES = tuple(f"{p}/msg/ProjectedSonarImage" for p in SONAR_PACKAGES)
NAV_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")
TF_TYPE = "tf2_msgs/msg/TFMessage"
IMAGE_DTYPES = {0: "u1", 1: "i1", 2: "u2", 3: "i2", 4: "u4", 5: "i4", 6: "u8", 7: "i8", 8: "f4", 9: "f8"}
MAX_MOUNT_OFFSET_M = 5.0  # a sonar farther than this from the navigated point is a wrong mount (units, frames)
CHUNK_PINGS = 256


def sonar_types() -> dict:
    """The ProjectedSonarImage types for a rosbags type store (both package names)."""
    from rosbags.typesys import get_types_from_msg

    types: dict = {}
    for package in SONAR_PACKAGES:
        types.update(get_types_from_msg(PING_INFO_MSG, f"{package}/msg/PingInfo"))
        types.update(get_types_from_msg(SONAR_IMAGE_DATA_MSG, f"{package}/msg/SonarImageData"))
        types.update(get_types_from_msg(PROJECTED_SONAR_IMAGE_MSG, f"{package}/msg/ProjectedSonarImage"))
    return types


def typestore(ros1: bool = False):
    """A rosbags type store with the standard ROS types and the sonar messages."""
    from rosbags.typesys import Stores, get_typestore

    from rosbags.typesys import get_types_from_msg

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    store.register(sonar_types())
    if TF_TYPE not in store.fielddefs:  # rosbags' ROS 1 store has no tf2_msgs
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_TYPE))
    return store


# ----------------------------------------------------------------------------- opening


def _recording_path(path: Path) -> Path:
    if not path.exists():
        raise InputError("does not exist", path)
    if path.is_file() and path.suffix == ".bag":
        return path
    if path.is_file() and path.suffix in {".db3", ".mcap"} and (path.parent / "metadata.yaml").exists():
        return path.parent
    if path.is_dir() and (path / "metadata.yaml").exists():
        return path
    raise InputError("is not a ROS bag (a ROS 1 .bag file, or a ROS 2 bag folder with metadata.yaml)", path)


def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or exc.__class__.__name__
    return text if len(text) <= 120 else text[:117] + "..."


@contextlib.contextmanager
def open_recording(path: str | os.PathLike):
    """An open rosbags AnyReader, or one InputError sentence naming ``path``."""
    from rosbags.highlevel import AnyReader

    given = Path(path)
    bag = _recording_path(given)
    ros1 = bag.suffix == ".bag"
    default = typestore(ros1)
    try:
        reader = AnyReader([bag], default_typestore=default)
        reader.open()
    except InputError:
        raise
    except Exception as exc:  # rosbags raises many kinds on a damaged file (reader, struct, sqlite, yaml)
        raise InputError(f"is not a readable ROS bag; it may be truncated or damaged ({_short(exc)})", given) from None
    try:
        missing = {k: v for k, v in default.fielddefs.items() if k not in reader.typestore.fielddefs}
        with contextlib.suppress(Exception):  # a bag's own definitions win; ours fill the gaps
            reader.typestore.register(missing)
        yield reader
    finally:
        with contextlib.suppress(Exception):
            reader.close()


@dataclass
class TopicSummary:
    topic: str
    msgtype: str
    count: int
    start_s: float | None  # seconds from the recording's start
    end_s: float | None
    role: str  # sonar, navigation, tf or ""

    def to_dict(self) -> dict:
        return {"topic": self.topic, "type": self.msgtype, "count": self.count,
                "start_s": None if self.start_s is None else round(self.start_s, 3),
                "end_s": None if self.end_s is None else round(self.end_s, 3), "role": self.role}


def _role(msgtype: str) -> str:
    return ("sonar" if msgtype in SONAR_TYPES else "navigation" if msgtype in NAV_TYPES
            else "tf" if msgtype == TF_TYPE else "")


def list_topics(path: str | os.PathLike) -> dict:
    """Topics, their types, message counts and time spans (recorded times)."""
    with open_recording(path) as reader:
        t0 = reader.start_time
        spans: dict[str, list[int]] = {}
        try:
            indexed = [getattr(r, "indexes", None) for r in reader.readers]
            if all(isinstance(i, dict) for i in indexed):  # ROS 1: the bag's index has every time, no data read
                for conn in reader.connections:
                    times = [entry.time for entry in conn.owner.indexes.get(conn.id, ())]
                    if times:
                        span = spans.setdefault(conn.topic, [times[0], times[-1]])
                        span[0], span[1] = min(span[0], times[0]), max(span[1], times[-1])
            else:
                for conn, stamp, _ in reader.messages():
                    span = spans.setdefault(conn.topic, [stamp, stamp])
                    span[0], span[1] = min(span[0], stamp), max(span[1], stamp)
        except Exception as exc:
            raise InputError(f"is truncated or damaged and cannot be read to its end ({_short(exc)})", path) from None
        topics = [TopicSummary(name, info.msgtype or "(mixed types)", int(info.msgcount),
                               (spans[name][0] - t0) / 1e9 if name in spans else None,
                               (spans[name][1] - t0) / 1e9 if name in spans else None, _role(info.msgtype or ""))
                  for name, info in reader.topics.items()]
        return {"recording": str(path), "duration_s": round((reader.end_time - t0) / 1e9, 3),
                "messages": int(reader.message_count), "topics": [t.to_dict() for t in topics]}


# ----------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class Mount:
    """Body-from-sonar transform: ``xyz`` metres in the body frame, ``rotation`` a
    scipy Rotation taking sonar-frame vectors into the body frame."""

    xyz: np.ndarray
    rotation: Rotation


def mount_from_state(x: float, y: float, z: float, roll_deg: float, pitch_deg: float, yaw_deg: float) -> Mount:
    """The mount of ``--mount X,Y,Z,ROLL,PITCH,YAW``.

    X, Y, Z: the sonar head in the vehicle body frame (REP-103: x forward, y left,
    z up), metres. ROLL, PITCH, YAW: degrees, fixed axes x, y, z applied in that
    order (tf's RPY), turning the sonar from its rest pose: all zero = the fan's
    centre line straight ahead along x, the fan horizontal. REP-103's right-hand
    rule makes a positive pitch turn the centre line down, a positive yaw to port.
    """
    rpy = Rotation.from_euler("xyz", [roll_deg, pitch_deg, yaw_deg], degrees=True)
    return Mount(np.array([x, y, z], float), rpy * Rotation.from_matrix(FLU_FROM_SONAR))


@dataclass
class ImportSettings:
    sonar_topic: str | None = None
    nav_topic: str | None = None
    mount: Mount | None = None  # None: from TF
    start_s: float | None = None  # seconds from the recording's start
    end_s: float | None = None
    min_intensity: int = 35
    full_scale: float | None = None  # image value shown as 255; None: the dtype's full scale (1.0 for floats)
    hull: str | None = None  # a closed mesh of the hull; the sonar must stay outside it
    chunk_pings: int = CHUNK_PINGS


@dataclass
class ImportResult:
    survey: Survey
    figures: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- poses


def _stamp_ns(header, fallback: int) -> int:
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return ns if ns > 0 else fallback  # an unstamped message: its recorded time


class PoseTrack:
    """Poses at increasing times; ``at`` interpolates (linear position, slerp rotation)."""

    def __init__(self, times_ns: np.ndarray, xyz: np.ndarray, quat: np.ndarray):
        order = np.argsort(times_ns, kind="stable")
        times_ns, xyz, quat = times_ns[order], xyz[order], quat[order]
        keep = np.concatenate([[True], np.diff(times_ns) > 0])  # one pose per stamp
        self.times_ns, self.xyz, self.quat = times_ns[keep], xyz[keep], quat[keep]
        self.t0 = int(self.times_ns[0])
        self._t = (self.times_ns - self.t0) / 1e9
        self._slerp = Slerp(self._t, Rotation.from_quat(self.quat)) if len(self._t) > 1 else None

    def covers(self, times_ns: np.ndarray) -> np.ndarray:
        return (times_ns >= self.times_ns[0]) & (times_ns <= self.times_ns[-1])

    def at(self, times_ns: np.ndarray) -> tuple[np.ndarray, Rotation]:
        """Poses at ``times_ns`` (all covered)."""
        t = (np.asarray(times_ns) - self.t0) / 1e9
        if self._slerp is None:
            return np.repeat(self.xyz[:1], len(t), 0), Rotation.from_quat(np.repeat(self.quat[:1], len(t), 0))
        xyz = np.stack([np.interp(t, self._t, self.xyz[:, k]) for k in range(3)], -1)
        return xyz, self._slerp(t)


def _vec(v) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _quat(q) -> list[float]:
    return [float(q.x), float(q.y), float(q.z), float(q.w)]


def _check_quats(quat: np.ndarray, what: str, path) -> np.ndarray:
    norm = np.linalg.norm(quat, axis=1)
    if not np.all(np.isfinite(quat)) or np.any(norm < 1e-6):
        raise InputError(f"has {what} with an invalid rotation (a zero or non-finite quaternion)", path)
    return quat / norm[:, None]


def _read_nav(reader, conns, path) -> tuple[PoseTrack, str, str | None]:
    """The navigation track, its world frame and its body frame (None when unnamed)."""
    times, xyz, quat = [], [], []
    world, body = "", None
    try:
        for conn, stamp, raw in reader.messages(conns):
            msg = reader.deserialize(raw, conn.msgtype)
            pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
            times.append(_stamp_ns(msg.header, stamp))
            xyz.append([float(pose.position.x), float(pose.position.y), float(pose.position.z)])
            quat.append(_quat(pose.orientation))
            world = msg.header.frame_id.strip("/")
            if hasattr(msg, "child_frame_id") and msg.child_frame_id:
                body = msg.child_frame_id.strip("/")
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"has navigation messages on {conns[0].topic} that cannot be read ({_short(exc)})", path) from None
    if not times:
        raise InputError(f"has no navigation messages on {conns[0].topic}", path)
    q = _check_quats(np.array(quat, float), f"navigation poses on {conns[0].topic}", path)
    return PoseTrack(np.array(times, np.int64), np.array(xyz, float), q), world, body


def _read_tf(reader, path) -> dict[str, dict]:
    """child frame -> {"parent", "static", times, xyz, quat} from /tf_static and /tf."""
    edges: dict[str, dict] = {}
    conns = [c for c in reader.connections if c.msgtype == TF_TYPE]
    if not conns:  # (an empty list would make rosbags read every topic)
        return edges
    try:
        for conn, stamp, raw in reader.messages(conns):
            msg = reader.deserialize(raw, conn.msgtype)
            static = conn.topic.rstrip("/").endswith("tf_static")
            for tr in msg.transforms:
                child = tr.child_frame_id.strip("/")
                edge = edges.setdefault(child, {"parent": tr.header.frame_id.strip("/"), "static": static,
                                                "times": [], "xyz": [], "quat": []})
                if static:  # the latest static transform holds
                    edge["times"], edge["xyz"], edge["quat"] = [0], [], []
                else:
                    edge["times"].append(_stamp_ns(tr.header, stamp))
                edge["parent"] = tr.header.frame_id.strip("/")
                edge["xyz"].append(_vec(tr.transform.translation))
                edge["quat"].append(_quat(tr.transform.rotation))
    except Exception as exc:
        raise InputError(f"has transforms on /tf or /tf_static that cannot be read ({_short(exc)})", path) from None
    for child, edge in edges.items():
        q = _check_quats(np.array(edge["quat"], float), f"a transform to {child!r}", path)
        edge["track"] = PoseTrack(np.array(edge["times"], np.int64), np.array(edge["xyz"], float), q)
    return edges


def _mount_chain(edges: dict, sonar_frame: str, body: str | None, world: str, path) -> list[dict]:
    """TF edges from the body frame down to the sonar frame."""
    chain, frame, seen = [], sonar_frame, set()
    while frame in edges and frame != body and frame not in seen:
        seen.add(frame)
        if body is None and edges[frame]["parent"] == world:
            break  # without a named body frame, the chain stops below the world frame
        chain.append(edges[frame])
        frame = edges[frame]["parent"]
    if (body is not None and frame != body) or (body is None and not chain):
        named = f"the navigation's body frame {body!r}" if body else "the vehicle's body frame"
        raise InputError(f"has no transform from {named} to the sonar frame {sonar_frame!r} on /tf_static or /tf; "
                         "give the mount with --mount X,Y,Z,ROLL,PITCH,YAW", path)
    return chain[::-1]


def _mount_at(chain: list[dict], times_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, Rotation]:
    """Covered mask, body-from-sonar translations and rotations at ``times_ns``."""
    n = len(times_ns)
    ok = np.ones(n, bool)
    for edge in chain:
        if not edge["static"]:
            ok &= edge["track"].covers(times_ns)
    xyz = np.zeros((n, 3))
    rot = Rotation.identity(n)
    at = times_ns if ok.all() else np.where(ok, times_ns, chain[0]["track"].times_ns[0] if chain else 0)
    for edge in chain:
        if edge["static"]:
            p, r = np.repeat(edge["track"].xyz[:1], n, 0), Rotation.from_quat(np.repeat(edge["track"].quat[:1], n, 0))
        else:
            safe = np.clip(at, edge["track"].times_ns[0], edge["track"].times_ns[-1])
            p, r = edge["track"].at(safe)
        xyz = xyz + rot.apply(p)
        rot = rot * r
    return ok, xyz, rot


# ----------------------------------------------------------------------------- images


def to_intensity(image, path=None, full_scale: float | None = None) -> np.ndarray:
    """A SonarImageData as intensity (beams, bins) on the app's 0-255 scale.

    The data are row-major with the beam index running fastest (``data[bin *
    beam_count + beam]``, as sonar_image_proc reads them), in the byte order
    ``is_bigendian`` gives. Values are scaled linearly so that ``full_scale``
    becomes 255: by default the dtype's largest value for integers (uint16 and
    uint32 keep their top 8 bits, as sonar_image_proc shows them) and 1.0 for
    floats; negative values become 0, larger ones 255.
    """
    code = int(image.dtype)
    if code not in IMAGE_DTYPES:
        raise InputError(f"has a sonar image of unknown data type {code}", path)
    dtype = np.dtype(IMAGE_DTYPES[code]).newbyteorder(">" if image.is_bigendian else "<")
    data = np.frombuffer(memoryview(image.data), dtype=dtype) if len(image.data) % dtype.itemsize == 0 else None
    beams = int(image.beam_count)
    if data is None or beams <= 0 or len(data) % beams:
        raise InputError(f"has a sonar image whose {len(image.data)} bytes do not make {beams} beams of "
                         f"{dtype.name} values", path)
    values = data.reshape(-1, beams).T
    if code == 0 and full_scale is None:
        return np.ascontiguousarray(values)
    if full_scale is None and dtype.kind == "u":
        return (values >> (8 * dtype.itemsize - 8)).astype(np.uint8)
    top = full_scale if full_scale is not None else (1.0 if dtype.kind == "f" else float(np.iinfo(dtype).max))
    scaled = np.clip(values.astype(np.float64) * (255.0 / top), 0.0, 255.0)
    return np.floor(scaled + 0.5).astype(np.uint8)


class _GrowingNpy:
    """An .npy file of frames appended as they come; its header is written last."""

    HEADER = 128

    def __init__(self, path: Path, frame_shape: tuple[int, int]):
        self.path, self.frame_shape, self.frames = path, frame_shape, 0
        self.handle = open(path, "wb")
        self.handle.write(b"\0" * self.HEADER)

    def append(self, frames: np.ndarray) -> None:
        self.handle.write(np.ascontiguousarray(frames, np.uint8).tobytes())
        self.frames += len(frames)

    def close(self) -> None:
        shape = (self.frames, *self.frame_shape)
        text = "{'descr': '|u1', 'fortran_order': False, 'shape': %r, }" % (shape,)
        text = text.ljust(self.HEADER - 10 - 1) + "\n"
        self.handle.seek(0)
        self.handle.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text.encode("latin1"))
        self.handle.flush()
        os.fsync(self.handle.fileno())
        self.handle.close()


# ----------------------------------------------------------------------------- import


def _pick(reader, wanted: str | None, types: tuple[str, ...], what: str, option: str, path):
    """The connections of the named topic (type checked) or of the one topic of ``types``."""
    topics = reader.topics
    if wanted:
        if wanted not in topics:
            raise InputError(f"has no topic {wanted!r} (topics: {', '.join(sorted(topics)) or 'none'})", path)
        msgtype = topics[wanted].msgtype or "(mixed types)"
        if msgtype not in types:
            raise InputError(f"has {_nice(msgtype)} messages on {wanted}, not {what} messages "
                             f"({' or '.join(_nice(t) for t in types)})", path)
        return wanted, topics[wanted].connections
    found = sorted(name for name, info in topics.items() if info.msgtype in types and info.msgcount > 0)
    if not found:
        raise InputError(f"has no {what} topic ({' or '.join(_nice(t) for t in types)})", path)
    if len(found) > 1:
        raise InputError(f"has several {what} topics ({', '.join(found)}); choose one with {option}", path)
    return found[0], topics[found[0]].connections


def _nice(msgtype: str) -> str:
    return msgtype.replace("/msg/", "/")


def _sonar_geometry(msg, path) -> dict:
    beams = np.array([_vec(v) for v in msg.beam_directions], float)
    ranges = np.asarray(msg.ranges, np.float64)
    if len(beams) == 0 or len(ranges) == 0:
        raise InputError("has a sonar message without beam directions or ranges", path)
    norm = np.linalg.norm(beams, axis=1)
    if not np.all(np.isfinite(beams)) or np.any(norm < 1e-6) or not np.all(np.isfinite(ranges)):
        raise InputError("has a sonar message with a zero or non-finite beam direction or range", path)
    if np.any(np.diff(ranges) <= 0):
        raise InputError("has a sonar message whose bin ranges do not increase", path)
    widths = np.asarray(msg.ping_info.tx_beamwidths, np.float64)
    return {"beams": beams / norm[:, None], "ranges": ranges,
            "vertical_rad": float(np.median(widths)) if len(widths) and np.all(np.isfinite(widths)) else None,
            "frequency_hz": float(msg.ping_info.frequency), "sound_speed_m_s": float(msg.ping_info.sound_speed)}


def sonar_config_of(beams: np.ndarray, ranges: np.ndarray, vertical_rad: float | None) -> SonarConfig:
    """The survey's sonar settings from a message's geometry: the fan's width from
    the beam azimuths' spread, the range window from the bin centres plus half a
    bin either side, the vertical beam width from ping_info (1 degree when absent)."""
    az = beam_azimuths_of(beams)
    step = float(np.median(np.diff(ranges))) if len(ranges) > 1 else 0.0
    return SonarConfig(n_beams=len(beams), fov_deg=round(math.degrees(float(az.max() - az.min())), 6),
                       vertical_beam_deg=round(math.degrees(vertical_rad), 6) if vertical_rad else SonarConfig.vertical_beam_deg,
                       range_min_m=round(max(float(ranges[0]) - step / 2, 0.0), 6),
                       range_max_m=round(float(ranges[-1]) + step / 2, 6), n_bins=len(ranges))


def import_recording(path: str | os.PathLike, workdir: str | os.PathLike, settings: ImportSettings = ImportSettings(),
                     progress: Callable[[float], None] | None = None,
                     cancelled: Callable[[], bool] | None = None) -> ImportResult:
    """Read the recording into a survey whose intensity lives in ``workdir``
    (an empty folder), memory-mapped. Raises InputError or Cancelled."""
    started = time.perf_counter()
    path = Path(path)
    workdir = Path(workdir)
    with open_recording(path) as reader:
        sonar_topic, sonar_conns = _pick(reader, settings.sonar_topic, SONAR_TYPES, "sonar image",
                                         "--sonar-topic", path)
        nav_topic, nav_conns = _pick(reader, settings.nav_topic, NAV_TYPES, "navigation", "--nav-topic", path)
        t0 = reader.start_time
        start_ns = None if settings.start_s is None else t0 + int(settings.start_s * 1e9)
        end_ns = None if settings.end_s is None else t0 + int(settings.end_s * 1e9)
        if start_ns is not None and end_ns is not None and end_ns <= start_ns:
            raise InputError("--end must come after --start")
        nav, world, body = _read_nav(reader, nav_conns, path)
        edges = _read_tf(reader, path) if settings.mount is None else {}
        total = sum(c.msgcount for c in sonar_conns)
        margin = 10_000_000_000  # stamps may precede the recorded time: read 10 s around the window
        window = (None if start_ns is None else start_ns - margin, None if end_ns is None else end_ns + margin)

        geometry, chain, writer = None, None, None
        times, sonar_pose, nav_pose, pitch = [], [], [], []
        dropped = {"outside_time_window": 0, "outside_navigation": 0, "outside_mount_tf": 0}
        read = 0
        pending: list[tuple[int, np.ndarray]] = []

        def flush():
            stamps = np.array([p[0] for p in pending], np.int64)
            images = np.stack([p[1] for p in pending])
            pending.clear()
            in_nav = nav.covers(stamps)
            if settings.mount is not None:
                in_mount = np.ones(len(stamps), bool)
                m_xyz = np.repeat(settings.mount.xyz[None], len(stamps), 0)
                m_rot = Rotation.from_quat(np.repeat(settings.mount.rotation.as_quat()[None], len(stamps), 0))
            else:
                in_mount, m_xyz, m_rot = _mount_at(chain, stamps)
            dropped["outside_navigation"] += int((~in_nav).sum())
            dropped["outside_mount_tf"] += int((in_nav & ~in_mount).sum())
            ok = in_nav & in_mount
            if not ok.any():
                return
            b_xyz, b_rot = nav.at(stamps[ok])
            w_rot = b_rot * m_rot[ok]
            w_xyz = b_xyz + b_rot.apply(m_xyz[ok])
            offset = np.linalg.norm(m_xyz[ok], axis=1).max()
            if offset > MAX_MOUNT_OFFSET_M:
                raise InputError(f"gives a mount that puts the sonar {offset:.1f} m from the vehicle's navigated point "
                                 f"(more than {MAX_MOUNT_OFFSET_M:g} m, so inside the hull or beyond the vehicle); "
                                 "check --mount (metres) and the frames of /tf_static", path)
            writer.append(images[ok])
            times.append(stamps[ok])
            sonar_pose.append(np.column_stack([w_xyz, w_rot.as_quat()]))
            heading = b_rot.apply([1.0, 0.0, 0.0])
            boresight = w_rot.apply([0.0, 0.0, 1.0])
            nav_pose.append(np.column_stack([b_xyz, np.arctan2(heading[:, 1], heading[:, 0])]))
            pitch.append(np.arcsin(np.clip(boresight[:, 2], -1, 1)))

        try:
            for conn, stamp, raw in reader.messages(sonar_conns, *window):
                read += 1
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                    ping_ns = _stamp_ns(msg.header, stamp)
                    if geometry is None:
                        geometry = _sonar_geometry(msg, path)
                        frame_id = msg.header.frame_id.strip("/")
                        if settings.mount is None:
                            chain = _mount_chain(edges, frame_id, body, world, path)
                        shape = (len(geometry["beams"]), len(geometry["ranges"]))
                        writer = _GrowingNpy(workdir / INTENSITY_FILE, shape)
                        first_ranges, first_dirs = geometry["ranges"], msg.beam_directions
                        first_ranges32 = np.asarray(msg.ranges)
                    image = to_intensity(msg.image, path, settings.full_scale)
                    same = (len(msg.ranges) == len(first_ranges) and len(msg.beam_directions) == len(first_dirs)
                            and (np.array_equal(msg.ranges, first_ranges32)
                                 or np.allclose(np.asarray(msg.ranges, np.float64), first_ranges, atol=1e-6))
                            and (msg.beam_directions is first_dirs or all(
                                abs(a.x - b.x) + abs(a.y - b.y) + abs(a.z - b.z) < 1e-6
                                for a, b in zip(msg.beam_directions[::max(1, len(first_dirs) // 8)],
                                                first_dirs[::max(1, len(first_dirs) // 8)]))))
                except InputError:
                    raise
                except (AttributeError, TypeError, KeyError) as exc:
                    raise InputError(f"has messages on {sonar_topic} that are not ProjectedSonarImage as "
                                     f"marine_acoustic_msgs defines it ({_short(exc)})", path) from None
                if not same:
                    raise InputError(f"changes the sonar's beams or range window during the recording (ping {read} "
                                     f"on {sonar_topic}); import each setting on its own with --start and --end", path)
                if image.shape != shape:
                    raise InputError(f"has a sonar image of {image.shape[0]} beams x {image.shape[1]} bins on "
                                     f"{sonar_topic} where the beam directions and ranges give {shape[0]} x {shape[1]}",
                                     path)
                if (start_ns is not None and ping_ns < start_ns) or (end_ns is not None and ping_ns > end_ns):
                    dropped["outside_time_window"] += 1
                else:
                    pending.append((ping_ns, image))
                    if len(pending) >= settings.chunk_pings:
                        flush()
                if read % 64 == 0:
                    if cancelled is not None and cancelled():
                        raise Cancelled()
                    if progress:
                        progress(min(read / max(total, 1), 1.0) * 0.9)
            if pending:
                flush()
        except (InputError, Cancelled):
            if writer is not None:
                writer.handle.close()
            raise
        except Exception as exc:  # the reader failed part-way: a truncated or damaged bag
            if writer is not None:
                writer.handle.close()
            raise InputError(f"is truncated or damaged: reading {sonar_topic} failed after {read} pings "
                             f"({_short(exc)})", path) from None

    if geometry is None:
        raise InputError(f"has no sonar pings on {sonar_topic}" + (" in the --start/--end window"
                                                                   if settings.start_s or settings.end_s else ""), path)
    writer.close()
    kept = writer.frames
    dropped["outside_time_window"] += max(total - read, 0)  # not even read: far outside --start/--end
    n_dropped = sum(dropped.values())
    if kept == 0:
        why = ("before --start or after --end" if dropped["outside_time_window"] == n_dropped else
               f"outside the time span of the navigation on {nav_topic}"
               f" ({(nav.times_ns[0] - t0) / 1e9:.1f} to {(nav.times_ns[-1] - t0) / 1e9:.1f} s)")
        raise InputError(f"has no sonar ping to import: all {total} pings on {sonar_topic} lie {why}", path)
    stamps = np.concatenate(times)
    sonar_pose_a = np.concatenate(sonar_pose)
    _check_hull(settings.hull, sonar_pose_a[:, :3], path)
    intensity = np.load(workdir / INTENSITY_FILE, mmap_mode="r")
    config = sonar_config_of(geometry["beams"], geometry["ranges"], geometry["vertical_rad"])
    time_origin = int(stamps[0])
    geometry_figures = {
        "beams": config.n_beams, "bins": config.n_bins, "horizontal_fov_deg": round(config.fov_deg, 3),
        "vertical_beam_deg": None if geometry["vertical_rad"] is None else round(math.degrees(geometry["vertical_rad"]), 3),
        "range_min_m": round(float(geometry["ranges"][0]), 4), "range_max_m": round(float(geometry["ranges"][-1]), 4),
        "range_window_m": [config.range_min_m, config.range_max_m],
        "frequency_hz": geometry["frequency_hz"] or None, "sound_speed_m_s": geometry["sound_speed_m_s"] or None,
    }
    meta = {
        "source": {"recording": str(path), "sonar_topic": sonar_topic, "nav_topic": nav_topic,
                   "sonar_frame": frame_id, "world_frame": world or None, "body_frame": body,
                   "mount": "--mount" if settings.mount is not None else
                   ([e["parent"] for e in chain] + [frame_id] if chain else "identity (sonar frame = body frame)"),
                   "time_origin_unix_s": time_origin / 1e9, "recording_start_unix_s": t0 / 1e9},
        "min_intensity": int(settings.min_intensity),
        "sonar_geometry": geometry_figures,
    }
    survey = Survey(config, (stamps - time_origin) / 1e9, np.concatenate(nav_pose), np.concatenate(pitch), intensity,
                    None, meta, sonar_pose_a, geometry["beams"].astype(np.float64), geometry["ranges"].astype(np.float64))
    if progress:
        progress(0.95)
    figures = {"recording": str(path), "frames": int(kept), "pings": int(total),
               "dropped_pings": int(n_dropped), "dropped": dropped,
               "topics": {"sonar": sonar_topic, "navigation": nav_topic,
                          "mount": "--mount" if settings.mount is not None else "/tf_static" if all(
                              e["static"] for e in chain) else "/tf_static and /tf"},
               "sonar_geometry": geometry_figures,
               "survey_time_s": round(float(survey.time_s[-1]), 3), "seconds": round(time.perf_counter() - started, 3)}
    return ImportResult(survey, figures)


def _check_hull(hull: str | None, sonar_xyz: np.ndarray, path) -> None:
    """With a hull model given: refuse sonar positions inside it (a wrong mount or frame)."""
    if not hull:
        return
    import open3d as o3d

    scene = raycasting_scene(read_mesh(hull))
    inside = scene.compute_occupancy(o3d.core.Tensor(sonar_xyz.astype(np.float32))).numpy() > 0
    if inside.any():
        raise InputError(f"puts the sonar inside the hull {hull} at {int(inside.sum())} of {len(inside)} pings; "
                         "check --mount and the frames of /tf_static", path)
