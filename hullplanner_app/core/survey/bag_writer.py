"""A survey written as the ROS bag a vehicle would log (rosbags' own writers).

For the import's tests and benchmark, and to try ``hullplanner import`` on a
simulated survey: each frame becomes a marine_acoustic_msgs/ProjectedSonarImage
(its beam directions, ranges and image), the vehicle's navigation becomes
nav_msgs/Odometry or geometry_msgs/PoseStamped at its own rate, the sonar's
place on the vehicle a /tf_static transform, and the sonar head's nodding (the
frame's pitch) a /tf transform of a tilt joint at each ping.

Frames: world ``odom`` (ENU, z up), body ``base_link`` (FLU), the static mount
``sonar_mount`` (axes of base_link, ``mount_xyz`` metres from it) and the sonar
``sonar`` (ProjectedSonarImage axes: Z along the fan's centre line, X up).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hullplanner_app.core.survey.recording import typestore
from hullplanner_app.core.survey.survey import FLU_FROM_SONAR, Survey

STORAGES = ("ros1", "sqlite3", "mcap")
T0_NS = 1_700_000_000_000_000_000  # the recording's clock: 2023-11-14 (UNIX time)


@dataclass(frozen=True)
class BagLayout:
    storage: str = "ros1"  # ros1 (.bag), sqlite3 or mcap (ROS 2 folders)
    nav_type: str = "odometry"  # odometry or pose
    nav_period_s: float | None = None  # None: one navigation message per ping, at the ping
    nav_offset_s: float = -0.31  # the first navigation message, relative to the first ping
    mount_xyz: tuple[float, float, float] = (0.4, 0.0, -0.25)
    image_dtype: str = "uint8"  # uint8, uint16, float32
    big_endian: bool = False
    tilt_in_tf: bool = True  # the frame's pitch as a /tf tilt joint; False: no TF at all (use --mount)
    sonar_topic: str = "/sonar/image"
    nav_topic: str = "/nav/odom"
    vertical_beam_rad: float | None = None  # ping_info.tx_beamwidths; None: the survey's
    with_sonar: bool = True  # False, or no navigation, or navigation ending early: for the bad-input cases
    with_nav: bool = True
    nav_until_s: float | None = None  # no navigation after this (seconds from the first ping)


def _interp_track(times: np.ndarray, at: np.ndarray, xyz: np.ndarray, yaw: np.ndarray):
    xi = np.stack([np.interp(at, times, xyz[:, k]) for k in range(3)], -1)
    return xi, np.interp(at, times, np.unwrap(yaw))


def renavigated(survey: Survey, layout: BagLayout) -> tuple[Survey, np.ndarray, np.ndarray, np.ndarray]:
    """The survey as the bag's navigation places it, and the body track.

    The navigation is sampled at its own times (every ``nav_period_s``), so the
    import must interpolate it at the pings. Between samples the body moves
    linearly and turns at a constant rate (what slerp gives for turns about z),
    so the frames' sonar positions and headings are recomputed from the body
    track: the returned survey is the one whose cloud the import must give back.
    Returns (survey, nav times s, body xyz, body yaw).
    """
    t = np.asarray(survey.time_s, float)
    sonar_xyz, yaw = np.asarray(survey.nav_pose[:, :3], float), np.unwrap(np.asarray(survey.nav_pose[:, 3], float))
    m = np.asarray(layout.mount_xyz, float)
    if layout.nav_period_s is None:
        nav_t = t.copy()
    else:
        nav_t = np.arange(t[0] + layout.nav_offset_s, t[-1] + layout.nav_period_s, layout.nav_period_s)
    s_xyz, n_yaw = _interp_track(t, np.clip(nav_t, t[0], t[-1]), sonar_xyz, yaw)
    body_xyz = s_xyz - Rotation.from_euler("z", n_yaw[:, None]).apply(m)
    b_at, yaw_at = _interp_track(nav_t, t, body_xyz, n_yaw)
    new_pose = np.column_stack([b_at + Rotation.from_euler("z", yaw_at[:, None]).apply(m), yaw_at])
    return replace(survey, nav_pose=new_pose), nav_t, body_xyz, n_yaw


def write_survey_bag(survey: Survey, path: str | Path, layout: BagLayout = BagLayout(),
                     frames: slice | None = None) -> Survey:
    """Write ``survey`` (compact form) as a bag at ``path``; returns the survey the
    bag's navigation describes (see ``renavigated``)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

    if frames is not None:
        idx = np.arange(survey.n_frames)[frames]
        survey = replace(survey, time_s=survey.time_s[idx], nav_pose=survey.nav_pose[idx],
                         pitch_rad=survey.pitch_rad[idx], intensity=survey.intensity[idx],
                         true_pose=None if survey.true_pose is None else survey.true_pose[idx])
    survey, nav_t, body_xyz, body_yaw = renavigated(survey, layout)
    ros1 = layout.storage == "ros1"
    store = typestore(ros1)
    T = store.types
    path = Path(path)

    def stamp(ns: int):
        return T["builtin_interfaces/msg/Time"](sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))

    def header(ns: int, frame: str):
        return (T["std_msgs/msg/Header"](seq=0, stamp=stamp(ns), frame_id=frame) if ros1
                else T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame))

    def vec(v):
        return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quat(q):
        return T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def pose(xyz, q):
        return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=float(xyz[0]), y=float(xyz[1]),
                                                                                 z=float(xyz[2])), orientation=quat(q))

    def transform(ns, parent, child, xyz, q):
        return T["geometry_msgs/msg/TransformStamped"](header=header(ns, parent), child_frame_id=child,
                                                       transform=T["geometry_msgs/msg/Transform"](translation=vec(xyz),
                                                                                                  rotation=quat(q)))

    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    beams = survey.beam_unit_vectors()
    ranges = survey.ranges_m().astype(np.float32)
    beam_msgs = [vec(b) for b in beams]
    vertical = layout.vertical_beam_rad if layout.vertical_beam_rad is not None else np.radians(survey.sonar.vertical_beam_deg)
    ping_info = T["marine_acoustic_msgs/msg/PingInfo"](frequency=1.2e6, sound_speed=1500.0,
                                                        tx_beamwidths=np.full(len(beams), vertical, np.float32),
                                                        rx_beamwidths=np.full(len(beams), np.radians(0.3), np.float32))
    codes = {"uint8": 0, "uint16": 2, "float32": 8}
    order = ">" if layout.big_endian else "<"

    def image_bytes(frame: np.ndarray) -> np.ndarray:
        rows = np.ascontiguousarray(frame.T)  # (bins, beams): the beam index runs fastest
        if layout.image_dtype == "uint8":
            data = rows.astype(np.uint8)
        elif layout.image_dtype == "uint16":
            data = (rows.astype(np.uint16) * 257).astype(order + "u2")
        else:
            data = (rows.astype(np.float32) / 255.0).astype(order + "f4")
        return np.frombuffer(data.tobytes(), np.uint8)

    ping_ns = T0_NS + np.round(np.asarray(survey.time_s) * 1e9).astype(np.int64)
    nav_ns = T0_NS + np.round(nav_t * 1e9).astype(np.int64)
    events = []  # (time ns, order, kind, index)
    last_nav = None if layout.nav_until_s is None else ping_ns[0] + int(layout.nav_until_s * 1e9)
    if layout.with_nav:
        events += [(int(t), 1, "nav", i) for i, t in enumerate(nav_ns) if last_nav is None or t <= last_nav]
    if layout.with_sonar:
        events += [(int(t), 2, "ping", i) for i, t in enumerate(ping_ns)]
    events.sort()
    start_ns = min(events[0][0], int(ping_ns[0])) - 1_000_000

    if ros1:
        writer = Writer1(path)
    else:
        writer = Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP if layout.storage == "mcap"
                         else StoragePlugin.SQLITE3)
    tilt_base = Rotation.from_matrix(FLU_FROM_SONAR)
    with writer:
        kw = {"typestore": store}
        sonar_type = "marine_acoustic_msgs/msg/ProjectedSonarImage"
        nav_type = "nav_msgs/msg/Odometry" if layout.nav_type == "odometry" else "geometry_msgs/msg/PoseStamped"
        c_sonar = writer.add_connection(layout.sonar_topic, sonar_type, **kw) if layout.with_sonar else None
        c_nav = writer.add_connection(layout.nav_topic, nav_type, **kw) if layout.with_nav else None
        if layout.tilt_in_tf:
            c_static = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", **kw)
            c_tf = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", **kw)
            msg = T["tf2_msgs/msg/TFMessage"](transforms=[transform(start_ns, "base_link", "sonar_mount",
                                                                    layout.mount_xyz, [0, 0, 0, 1])])
            writer.write(c_static, start_ns, serialize(msg, "tf2_msgs/msg/TFMessage"))
        for t, _, kind, i in events:
            if kind == "nav":
                q = Rotation.from_euler("z", body_yaw[i]).as_quat()
                p = pose(body_xyz[i], q)
                if layout.nav_type == "odometry":
                    zeros = np.zeros(36)
                    twist = T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T["geometry_msgs/msg/Twist"](linear=vec([0, 0, 0]), angular=vec([0, 0, 0])), covariance=zeros)
                    msg = T["nav_msgs/msg/Odometry"](header=header(t, "odom"), child_frame_id="base_link",
                                                     pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=p, covariance=zeros),
                                                     twist=twist)
                else:
                    msg = T["geometry_msgs/msg/PoseStamped"](header=header(t, "odom"), pose=p)
                writer.write(c_nav, t, serialize(msg, nav_type))
            else:
                if layout.tilt_in_tf:
                    tilt = Rotation.from_euler("y", -float(survey.pitch_rad[i])) * tilt_base
                    msg = T["tf2_msgs/msg/TFMessage"](transforms=[transform(t, "sonar_mount", "sonar", [0, 0, 0],
                                                                            tilt.as_quat())])
                    writer.write(c_tf, t, serialize(msg, "tf2_msgs/msg/TFMessage"))
                image = T["marine_acoustic_msgs/msg/SonarImageData"](
                    is_bigendian=layout.big_endian, dtype=codes[layout.image_dtype], beam_count=len(beams),
                    data=image_bytes(np.asarray(survey.intensity[i])))
                msg = T[sonar_type](header=header(t, "sonar"), ping_info=ping_info, beam_directions=beam_msgs,
                                    ranges=ranges, image=image)
                writer.write(c_sonar, t + 2_000_000, serialize(msg, sonar_type))  # logged 2 ms after the ping
    return survey

