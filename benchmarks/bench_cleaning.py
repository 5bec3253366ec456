"""Auto clean (`hullplanner clean`) on fresh simulated surveys of both presets: seconds, noise removed, surface lost.

First row per preset: the user's path, `hullplanner clean CLOUD -o OUT --json` as a CLI
process on the simulated cloud with its defaults (process start and file reading
included). Its scores come from the simulator's truth labels (truth >= 200 is noise,
else the part the point lies on). Baseline in the same run: the intensity threshold
alone, at 40 (the value that loses the least surface for most of the noise it removes),
scored the same way. The surface lost per part is the share of each part's true
surface points that the cleaning removed: the thin parts are what a filter must spare.

    .venv/bin/python benchmarks/bench_cleaning.py [--quick] [--seed N]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from hullplanner_app.core.cleaning.cleaning import CleanSettings, auto_clean, noise_scores, threshold_mask
from hullplanner_app.core.io.fileio import read_cloud
from hullplanner_app.core.survey.stern import COMPONENT_NAMES
from hullplanner_app.core.survey.survey import CLOUD_FILE, SPECKLE
from timing import cli_json


def _parts_lost(truth: np.ndarray, keep: np.ndarray) -> dict:
    out = {}
    for part, name in COMPONENT_NAMES.items():
        on = truth == part
        if on.any():
            out[name] = round(100 * float((~keep[on]).mean()), 2)
    return out


def _row(preset: str, method: str, seconds: float, scores: dict, parts: dict) -> dict:
    return {"preset": preset, "method": method, "points": scores["points"], "seconds": round(seconds, 2),
            "noise_precision": None if scores["noise_precision"] is None else round(scores["noise_precision"], 3),
            "noise_recall": round(scores["noise_recall"], 3), "surface_lost_pct": round(100 * scores["surface_lost"], 2),
            "parts_lost_pct": parts}


def run(quick: bool, seed: int) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in ("nantucket",) if quick else ("nantucket", "curtiss"):
            folder = Path(tmp) / preset
            extra = ["--density", "0.3"] if quick else []
            cli_json("simulate", "--preset", preset, "--seed", seed, "--out", folder, *extra)
            cloud_path = folder / CLOUD_FILE
            figures, seconds = cli_json("clean", cloud_path, "-o", Path(tmp) / f"{preset}_clean.ply")
            cloud = read_cloud(cloud_path)
            truth = np.asarray(cloud.attributes["truth"])
            keep = auto_clean(cloud, CleanSettings())[-1].keep  # the CLI's defaults, for the per-part figures
            assert int(keep.sum()) == figures["points_kept"], "the in-process chain differs from the CLI's"
            rows.append(_row(preset, "hullplanner clean (CLI, defaults)", seconds,
                             {k: figures[k] for k in ("points", "noise_precision", "noise_recall", "surface_lost")},
                             _parts_lost(truth, keep)))
            started = time.perf_counter()
            alone = threshold_mask(cloud.attributes["intensity"], 40)
            rows.append(_row(preset, "threshold 40 alone (baseline)", time.perf_counter() - started,
                             noise_scores(truth, alone), _parts_lost(truth, alone)))
            rows[-2]["noise_share_pct"] = rows[-1]["noise_share_pct"] = round(100 * float((truth >= SPECKLE).mean()), 1)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Nantucket only, 30 % of the frames (a smoke run)")
    parser.add_argument("--seed", type=int, default=31, help="the simulated survey's seed (a fresh one by default)")
    args = parser.parse_args()
    rows = run(args.quick, args.seed)
    print(f"{'preset':10} {'method':34} {'points':>10} {'noise %':>7} {'seconds':>8} {'precision':>9} {'recall':>7} "
          f"{'surface lost':>12}  parts lost (%)")
    for r in rows:
        precision = "" if r["noise_precision"] is None else f"{r['noise_precision']:.3f}"
        parts = ", ".join(f"{k} {v:.2f}" for k, v in r["parts_lost_pct"].items())
        print(f"{r['preset']:10} {r['method']:34} {r['points']:10,d} {r['noise_share_pct']:7.1f} {r['seconds']:8.2f} "
              f"{precision:>9} {r['noise_recall']:7.3f} {r['surface_lost_pct']:11.2f}%  {parts}")
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "cleaning.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
