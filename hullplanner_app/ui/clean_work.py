"""The Cleaning and Components panels' jobs, in a module without Qt: they run in a worker
process (ui/jobs.py), which imports only this and the core's cleaning.

On a thread beside the window, numpy's sorts, quantiles and unique in the filters hold
the GIL for 30-70 ms at a time, and the window waits for it (benchmarks/bench_gui.py
--where). Each job gets only the arrays it needs and returns a mask or labels, which are
small next to the cloud.
"""

from __future__ import annotations

import numpy as np

from hullplanner_app.core.base.geometry import PointCloud
from hullplanner_app.core.cleaning import cleaning

# the attributes the automatic chain reads (cleaning.auto_clean, second_return_mask)
AUTO_CLEAN_ATTRIBUTES = ("intensity", "frame", "beam", "sensor")


def cleaning_inputs(cloud: PointCloud) -> tuple[np.ndarray, dict]:
    """What a cleaning job needs of ``cloud``: its points and the attributes the filters read
    (no copy here: the arrays are pickled to the worker off the GUI thread)."""
    return cloud.points, {k: cloud.attributes[k] for k in AUTO_CLEAN_ATTRIBUTES if k in cloud.attributes}


def _cloud(points: np.ndarray, attributes: dict) -> PointCloud:
    return PointCloud(points, dict(attributes))


def auto_clean_job(points: np.ndarray, attributes: dict, settings: cleaning.CleanSettings, keep: np.ndarray, emit):
    """Auto clean's steps (cleaning.auto_clean); none when one of them would leave no point
    (the InputError says which)."""
    emit("progress", 0.0, "Auto clean…")
    steps = cleaning.auto_clean(_cloud(points, attributes), settings, keep=keep)
    before = keep
    for step in steps:
        cleaning.check_keeps_points(before, step.keep, step.label.split(":")[0])
        before = step.keep
    return steps


def second_return_job(points: np.ndarray, attributes: dict, keep: np.ndarray, strong_intensity: float,
                      before_m: float, after_m: float, emit) -> np.ndarray:
    """The keep layer after the second-return filter."""
    emit("progress", 0.0, "Second returns…")
    return keep & cleaning.second_return_mask(_cloud(points, attributes), keep=keep, strong_intensity=strong_intensity,
                                              before_m=before_m, after_m=after_m)


def radius_job(points: np.ndarray, keep: np.ndarray, radius_m: float, min_neighbours: int, emit) -> np.ndarray:
    """The keep layer after the isolated-points (radius) filter on the kept points."""
    emit("progress", 0.0, "Isolated points…")
    return cleaning.on_kept(points, keep, lambda kept: cleaning.radius_outlier_mask(kept, radius_m, min_neighbours))


def statistical_job(points: np.ndarray, keep: np.ndarray, k: int, std_ratio: float, emit) -> np.ndarray:
    """The keep layer after the statistical outlier filter on the kept points."""
    emit("progress", 0.0, "Outliers…")
    return cleaning.on_kept(points, keep, lambda kept: cleaning.statistical_outlier_mask(kept, k, std_ratio))


def partition_job(points: np.ndarray, sensor: np.ndarray | None, keep: np.ndarray, emit):
    """Auto partition of the kept points: (component id per kept point, names of the ids)."""
    from hullplanner_app.core.cleaning.components import auto_partition

    emit("progress", 0.0, "Auto partition: finding the hull and the thin parts…")
    return auto_partition(points[keep], None if sensor is None else sensor[keep])

