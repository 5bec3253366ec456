"""Cloud interchange: write and read time and file size of LAS, LAZ, E57 against PLY.

A survey-like cloud (intensity uint8, frame int32, beam and bin int16, sensor (N, 3)
float32) of 100,000 and 1,000,000 points is written through the app's writer
(core/fileio.write_cloud: PLY, LAS, LAZ) and read back through its reader
(read_cloud); E57 is written with pye57 (points and intensity, one scan with a pose)
and read through read_cloud. Baseline in the same run: the app's own binary PLY.
Also the import transform (units, axes and a matrix) applied to the 1,000,000 points.

    .venv/bin/python benchmarks/bench_interchange.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
from timing import best_of

from hullplanner_app.core.io.fileio import read_cloud, write_cloud
from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.io.import_transform import ImportTransform


def survey_cloud(n: int, seed: int = 0) -> PointCloud:
    rng = np.random.default_rng(seed)
    points = rng.uniform([-5.0, -12.0, -8.0], [5.0, 12.0, 0.0], (n, 3))
    return PointCloud(points, {"intensity": rng.integers(35, 256, n).astype(np.uint8),
                               "frame": (np.arange(n) // 500).astype(np.int32),
                               "beam": rng.integers(0, 96, n).astype(np.int16),
                               "bin": rng.integers(0, 512, n).astype(np.int16),
                               "sensor": (points + [0.0, -3.0, -1.0]).astype(np.float32)})


def write_e57(path: Path, cloud: PointCloud) -> None:
    import pye57

    scanner = np.array([0.0, -3.0, -1.0])
    local = cloud.points - scanner  # E57 stores each scan in the scanner's frame, placed by its pose
    e57 = pye57.E57(str(path), mode="w")
    e57.write_scan_raw({"cartesianX": local[:, 0], "cartesianY": local[:, 1], "cartesianZ": local[:, 2],
                        "intensity": cloud.attributes["intensity"].astype(float)},
                       rotation=np.array([1.0, 0, 0, 0]), translation=scanner)
    e57.close()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="100,000 points only, one repeat")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/interchange.json"))
    args = parser.parse_args(argv)
    sizes = [100_000] if args.quick else [100_000, 1_000_000]
    repeats = 1 if args.quick else 3
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for n in sizes:
            cloud = survey_cloud(n)
            for fmt in ("ply", "las", "laz", "e57"):
                path = Path(folder) / f"cloud_{n}.{fmt}"
                write = (lambda: write_e57(path, cloud)) if fmt == "e57" else (lambda: write_cloud(path, cloud))
                write_s = best_of(write, repeats)
                read_s = best_of(lambda: read_cloud(path), repeats)
                back = read_cloud(path)
                rows.append({"format": fmt, "points": n, "write_s": round(write_s, 3), "read_s": round(read_s, 3),
                             "mb": round(path.stat().st_size / 1e6, 2),
                             "max_error_mm": round(1000 * float(np.abs(back.points - cloud.points).max()), 4)})
        cloud = survey_cloud(sizes[-1])
        transform = ImportTransform(units="mm", forward="x", up="z",
                                    matrix=(0, -1, 0, 1, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1))
        from hullplanner_app.core.io.import_transform import transform_cloud

        transform_s = best_of(lambda: transform_cloud(cloud, transform.affine()), repeats)
    base = {r["points"]: r for r in rows if r["format"] == "ply"}
    print(f"{'format':6} {'points':>9} {'write s':>8} {'read s':>8} {'MB':>7} {'read x PLY':>10} {'error mm':>9}")
    for r in rows:
        r["read_vs_ply"] = round(r["read_s"] / max(base[r["points"]]["read_s"], 1e-9), 2)
        print(f"{r['format']:6} {r['points']:>9,} {r['write_s']:>8.3f} {r['read_s']:>8.3f} {r['mb']:>7.2f} "
              f"{r['read_vs_ply']:>10.2f} {r['max_error_mm']:>9.4f}")
    print(f"import transform (units, axes, matrix) of {sizes[-1]:,} points with sensor: {transform_s:.3f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"rows": rows, "transform_s": round(transform_s, 3),
                                    "transform_points": sizes[-1]}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
