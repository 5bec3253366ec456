"""Sonar recording import: pings per second and peak memory (issue 13).

A ROS 1 bag of ``--pings`` ProjectedSonarImage pings (default 20,000) of 256 beams
x 512 bins (uint8; a synthetic image: background speckle below the threshold and
a hull echo of 2 bins in every 8th beam, about 64 points a ping, the density of
a real hull survey's raw cloud), Odometry at 10 Hz, /tf_static and a /tf tilt
joint per ping, is written once with rosbags' own writer into a temporary folder.
Then, each in a fresh child process (peak memory = the child's ru_maxrss):

- baseline: rosbags alone, AnyReader reading and deserialising every sonar message
  (the least any import must do);
- import: ``hullplanner import BAG -o SURVEY`` as the CLI runs it (navigation and
  TF read, poses interpolated, frames streamed to intensity.npy, points extracted,
  survey folder and cloud written).

    .venv/bin/python benchmarks/bench_import.py [--pings N] [--json OUT]   (default 20,000; JSON in benchmarks/results)
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BEAMS, BINS = 256, 512
PING_S = 0.1  # 10 pings a second
NAV_S = 0.1


def write_bag(path: Path, pings: int) -> float:
    """The synthetic recording; returns the seconds it took."""
    from rosbags.rosbag1 import Writer
    from scipy.spatial.transform import Rotation

    from hullplanner_app.core.survey.recording import typestore
    from hullplanner_app.core.survey.survey import FLU_FROM_SONAR, fan_beam_vectors

    started = time.perf_counter()
    store = typestore(ros1=True)
    T = store.types
    rng = np.random.default_rng(0)
    t0 = 1_700_000_000_000_000_000

    def header(ns, frame):
        return T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9,
                                                                                    nanosec=ns % 10**9), frame_id=frame)

    def vec(v):
        return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quat(q):
        return T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def tf(ns, parent, child, xyz, q):
        return T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
            header=header(ns, parent), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](translation=vec(xyz), rotation=quat(q)))])

    beams = [vec(b) for b in fan_beam_vectors(np.radians(np.linspace(65, -65, BEAMS)))]
    ranges = np.linspace(0.5, 20.0, BINS).astype(np.float32)
    info = T["marine_acoustic_msgs/msg/PingInfo"](frequency=1.2e6, sound_speed=1500.0,
                                                   tx_beamwidths=np.full(BEAMS, np.radians(20), np.float32),
                                                   rx_beamwidths=np.full(BEAMS, np.radians(1), np.float32))
    backgrounds = [rng.integers(0, 30, (BINS, BEAMS), dtype=np.uint8) for _ in range(16)]
    echo_beams = np.arange(0, BEAMS, 8)
    sonar_type, nav_type, tf_type = ("marine_acoustic_msgs/msg/ProjectedSonarImage", "nav_msgs/msg/Odometry",
                                     "tf2_msgs/msg/TFMessage")
    base = Rotation.from_matrix(FLU_FROM_SONAR)
    zeros = np.zeros(36)
    with Writer(path) as w:
        c_sonar = w.add_connection("/oculus/image", sonar_type, typestore=store)
        c_nav = w.add_connection("/nav/odom", nav_type, typestore=store)
        c_static = w.add_connection("/tf_static", tf_type, typestore=store)
        c_tf = w.add_connection("/tf", tf_type, typestore=store)
        w.write(c_static, t0, store.serialize_ros1(tf(t0, "base_link", "sonar_mount", [0.5, 0, -0.2], [0, 0, 0, 1]),
                                                  tf_type))
        duration = pings * PING_S + 1.0
        nav_times = np.arange(0.0, duration, NAV_S)
        for i, t in enumerate(nav_times):
            ns = t0 + int(t * 1e9)
            x, yaw = 0.25 * t, 0.002 * t
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=3.0 * np.sin(0.01 * t), z=-2.0),
                                               orientation=quat(Rotation.from_euler("z", yaw).as_quat()))
            twist = T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=vec([0.25, 0, 0]), angular=vec([0, 0, 0])), covariance=zeros)
            msg = T[nav_type](header=header(ns, "odom"), child_frame_id="base_link",
                              pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=zeros), twist=twist)
            w.write(c_nav, ns, store.serialize_ros1(msg, nav_type))
        for i in range(pings):
            ns = t0 + int((0.5 + i * PING_S) * 1e9)
            tilt = Rotation.from_euler("y", np.radians(30 * np.sin(i / 20))) * base
            w.write(c_tf, ns, store.serialize_ros1(tf(ns, "sonar_mount", "sonar", [0, 0, 0], tilt.as_quat()), tf_type))
            image = backgrounds[i % 16].copy()
            k = 200 + (50 * np.sin(i / 40 + echo_beams / 30)).astype(int)
            image[k, echo_beams] = 180
            image[k + 1, echo_beams] = 120
            data = T["marine_acoustic_msgs/msg/SonarImageData"](is_bigendian=False, dtype=0, beam_count=BEAMS,
                                                               data=image.reshape(-1))
            msg = T[sonar_type](header=header(ns, "sonar"), ping_info=info, beam_directions=beams, ranges=ranges,
                                image=data)
            w.write(c_sonar, ns, store.serialize_ros1(msg, sonar_type))
    return time.perf_counter() - started


def child_baseline(bag: str) -> dict:
    from rosbags.highlevel import AnyReader

    started = time.perf_counter()
    n = 0
    with AnyReader([Path(bag)]) as reader:
        conns = [c for c in reader.connections if c.topic == "/oculus/image"]
        for conn, _, raw in reader.messages(conns):
            msg = reader.deserialize(raw, conn.msgtype)
            n += len(msg.image.data) > 0
    return {"pings": n, "seconds": time.perf_counter() - started}


def child_import(bag: str, out: str) -> dict:
    from hullplanner_app.cli import main

    started = time.perf_counter()
    code = main(["import", bag, "-o", out, "--json"])
    seconds = time.perf_counter() - started
    manifest = json.loads((Path(out) / "survey.json").read_text())
    return {"code": code, "pings": manifest["frames"], "points": manifest["figures"]["points"], "seconds": seconds}


def run_child(*args: str) -> dict:
    proc = subprocess.run([sys.executable, __file__, "--child", *args], capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pings", type=int, default=20000)
    parser.add_argument("--json", type=Path, default=Path(__file__).resolve().parent / "results" / "import.json",
                        help="write the figures here (default benchmarks/results/import.json)")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, *rest = args.child
        figures = child_baseline(*rest) if kind == "baseline" else child_import(*rest)
        figures["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(json.dumps(figures))
        return 0

    folder = Path(tempfile.mkdtemp(prefix="bench-import-"))
    try:
        bag = folder / "survey.bag"
        write_s = write_bag(bag, args.pings)
        size_mb = bag.stat().st_size / 2**20
        base = run_child("baseline", str(bag))
        imp = run_child("import", str(bag), str(folder / "survey"))
        rows = [("rosbags read + deserialise (baseline)", base), ("hullplanner import", imp)]
        print(f"bag: {args.pings:,} pings of {BEAMS} beams x {BINS} bins, {size_mb:,.0f} MB, written in {write_s:.1f} s")
        print(f"{'':40s} {'pings/s':>9s} {'seconds':>9s} {'peak RSS MB':>12s}")
        for name, r in rows:
            print(f"{name:40s} {r['pings'] / r['seconds']:9.0f} {r['seconds']:9.1f} {r['peak_rss_mb']:12.0f}")
        print(f"import / baseline time: {imp['seconds'] / base['seconds']:.2f}; points: {imp['points']:,}; "
              f"intensity cube on disk: {args.pings * BEAMS * BINS / 2**20:,.0f} MB")
        result = {"pings": args.pings, "beams": BEAMS, "bins": BINS, "bag_mb": round(size_mb, 1),
                  "write_s": round(write_s, 2),
                  "baseline": {k: round(v, 2) for k, v in base.items()},
                  "import": {k: round(v, 2) if isinstance(v, float) else v for k, v in imp.items()},
                  "baseline_pings_per_s": round(base["pings"] / base["seconds"], 1),
                  "import_pings_per_s": round(imp["pings"] / imp["seconds"], 1),
                  "time_ratio": round(imp["seconds"] / base["seconds"], 3)}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
        return 0
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
