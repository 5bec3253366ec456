"""The evaluation curves: reduction and coverage against mission time for every rule
(core/planning/evaluation.py rows), drawn into a matplotlib Figure: the Planner's canvas,
or a fresh Agg figure for the HTML report on a worker thread."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure


def plot_evaluation(figure: Figure, rows: list[dict]) -> None:
    """Reduction and coverage against mission time, mean over seeds, every rule, drawn
    into ``figure`` (the panel's, or a fresh one for the report on a worker thread)."""
    figure.clear()
    if not rows:
        return
    axes = figure.subplots(2, 1, sharex=True)
    grid = np.linspace(0.0, max(float(r["mission_time_s"]) for r in rows), 100)
    for ax, key, label in ((axes[0], "reduction_pct", "reduction (%)"), (axes[1], "coverage_pct", "coverage (%)")):
        for rule in dict.fromkeys(r["rule"] for r in rows):
            curves = []
            for seed in dict.fromkeys(r.get("seed", 0) for r in rows if r["rule"] == rule):
                mine = sorted((r for r in rows if r["rule"] == rule and r.get("seed", 0) == seed),
                              key=lambda r: float(r["mission_time_s"]))
                t = np.array([float(r["mission_time_s"]) for r in mine])
                v = np.array([float(r.get(key) or 0.0) for r in mine])
                curves.append(np.interp(grid, t, v))
            ax.plot(grid, np.mean(curves, axis=0), label=rule)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    axes[1].set_xlabel("mission time (s)", fontsize=8)
    axes[0].legend(fontsize=7, loc="lower right")
