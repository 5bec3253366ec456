"""The mission report a planner hands on: one self-contained HTML file.

It shows the tour (top and side views of the stations, their headings, the
legs with their RRT detours and, when given, the hull's outline), the summary,
the hull's GP variance with its colour bar (when the project has one), the waypoint
table and any evaluation curves, with every picture inlined as a
base64 PNG so the file can be mailed or opened on the boat without the app.
Pictures are drawn with matplotlib's Agg canvas directly: pyplot and its
global backend are left alone, so this is safe beside the Qt GUI.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os
from pathlib import Path

import numpy as np

from hullplanner_app.core.base.atomic import atomic_write
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.mesh_quality import sample_surface
from hullplanner_app.core.mission.mission import Mission, route

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
OUTLINE_PIXELS = 400  # resolution of the hull's silhouette along its longer side
MAX_LABELS = 60  # station numbers drawn per view; beyond that they overlap (the table lists every station)


def plot_evaluation(figure, rows: list[dict]) -> None:
    """Reduction and coverage against mission time, mean over seeds, every rule
    (core/planning/evaluation.py rows, as results.evaluation_rows gives them), drawn into
    a matplotlib ``figure``: the Planner's canvas, or the report's own (evaluation_png)."""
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


def evaluation_png(rows: list[dict], dpi: int = 110) -> bytes:
    """The evaluation curves (plot_evaluation) as PNG bytes, on an Agg figure of their own."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(5.6, 4.6), dpi=dpi, tight_layout=True)
    FigureCanvasAgg(figure)
    plot_evaluation(figure, rows)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()


MAX_VARIANCE_POINTS = 60_000  # vertices drawn in the variance picture (an even share of a larger mesh)


def variance_png(mesh, variance: np.ndarray, stations: np.ndarray | None = None, dpi: int = 110) -> bytes:
    """The GP variance of the mesh's vertices from above and from starboard, with its
    colour bar (m²) and the stations, as PNG bytes: the report's picture of where the
    model is uncertain, coloured as the 3-D view colours it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    vertices = np.asarray(mesh.vertices if hasattr(mesh, "vertices") else mesh[0], np.float64)
    variance = np.asarray(variance, np.float64)
    if len(vertices) > MAX_VARIANCE_POINTS:
        pick = np.random.default_rng(0).choice(len(vertices), MAX_VARIANCE_POINTS, replace=False)
        vertices, variance = vertices[pick], variance[pick]
    fig = Figure(figsize=(11, 4.8), dpi=dpi)
    fig.subplots_adjust(left=0.06, right=0.92, bottom=0.11, top=0.92, wspace=0.18)
    FigureCanvasAgg(fig)
    lo, hi = (float(v) for v in np.percentile(variance, [2, 98])) if len(variance) else (0.0, 1.0)
    drawn = None
    for col, (a, b, depth, title, xlabel, ylabel) in enumerate((
            (0, 1, 2, "From above (x starboard, y forward)", "x (m)", "y (m)"),
            (1, 2, 0, "From starboard (y forward, z up)", "y (m)", "z (m)"))):
        ax = fig.add_subplot(1, 2, col + 1)
        order = np.argsort(vertices[:, depth])  # the side the view looks from drawn last, on top
        drawn = ax.scatter(vertices[order, a], vertices[order, b], c=variance[order], s=2, cmap="magma",
                           vmin=lo, vmax=hi if hi > lo else lo + 1e-12, linewidths=0, rasterized=True)
        if stations is not None and len(stations):
            ax.plot(stations[:, a], stations[:, b], "o", color="tab:cyan", ms=4, mec="k", mew=0.5)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, lw=0.3)
    bar = fig.colorbar(drawn, cax=fig.add_axes([0.935, 0.15, 0.015, 0.7]))
    bar.set_label("GP variance (m²)")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()


def tour_png(mission: Mission, mesh=None, dpi: int = 110) -> bytes:
    """Top (x-y) and side (y-z) views of the tour as PNG bytes. ``mesh``: an
    optional (vertices (n, 3), faces (m, 3)) pair or an object with
    ``.vertices`` and ``.faces``, drawn as a grey silhouette."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 5.2), dpi=dpi)  # no constrained layout: it measures every label (seconds)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.1, top=0.93, wspace=0.18)
    FigureCanvasAgg(fig)
    views = ((0, 1, "Top view (x starboard, y forward)", "x (m)", "y (m)"),
             (1, 2, "Side view from starboard (y forward, z up)", "y (m)", "z (m)"))
    surface = None
    if mesh is not None:
        surface = _surface_points(mesh)
    stations = np.array([s.position_m for s in mission.stations])
    headings = np.array([s.heading_rad for s in mission.stations])
    detours = np.concatenate([leg.waypoints_m[1:-1] for leg in mission.legs] + [np.zeros((0, 3))])
    label_every = max(1, math.ceil(len(mission.stations) / MAX_LABELS))
    reach = min(s.sonar.range_min_m for s in mission.stations) if mission.stations else 1.0
    for col, (a, b, title, xlabel, ylabel) in enumerate(views):
        ax = fig.add_subplot(1, 2, col + 1)
        if surface is not None and len(surface):
            mask, extent = _silhouette(surface[:, [a, b]])
            rgba = np.zeros(mask.shape + (4,))
            rgba[mask] = (0.72, 0.72, 0.72, 1.0)
            ax.imshow(rgba, extent=extent, origin="lower", interpolation="nearest", zorder=0)
        if a == 1:
            ax.axhline(mission.surface_z_m, color="tab:blue", lw=0.8, ls="--", zorder=1)
            ax.text(0.01, 0.99, f"water surface z = {mission.surface_z_m:g} m", transform=ax.transAxes, va="top",
                    fontsize=7, color="tab:blue")
            if mission.seafloor_z_m is not None:
                ax.axhline(mission.seafloor_z_m, color="tab:brown", lw=0.8, ls="--", zorder=1)
        ax.add_collection(LineCollection([leg.waypoints_m[:, [a, b]] for leg in mission.legs], colors="tab:orange",
                                         linewidths=1.2, zorder=2))
        if len(detours):
            ax.plot(detours[:, a], detours[:, b], "o", color="tab:orange", ms=2.5, zorder=2)
        ax.plot(stations[:, a], stations[:, b], "o", color="tab:red", ms=4, zorder=3)
        if a == 0:  # heading arrows, as long as the sonar's near range
            ax.quiver(stations[:, 0], stations[:, 1], np.cos(headings) * reach, np.sin(headings) * reach,
                      angles="xy", scale_units="xy", scale=1, width=0.003, color="tab:red", alpha=0.6, zorder=3)
        for s in mission.stations[::label_every]:
            ax.annotate(str(s.index), (s.position_m[a], s.position_m[b]), textcoords="offset points",
                        xytext=(3, 3), fontsize=7, zorder=4)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.grid(True, lw=0.3)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()


def _surface_points(mesh) -> np.ndarray:
    """The mesh's vertices and points spread over its faces, dense enough that
    every pixel of the silhouette under the surface gets a few."""
    vertices, faces = (mesh.vertices, mesh.faces) if hasattr(mesh, "vertices") else mesh
    tm = TriangleMesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
    if not len(tm.faces):
        return tm.vertices
    span = float(np.ptp(tm.vertices, axis=0).max()) or 1.0
    pixel_m = span / OUTLINE_PIXELS
    n = int(min(1_000_000, tm.face_areas().sum() / pixel_m ** 2))  # about one per pixel; closing fills the rest
    points, _ = sample_surface(tm, max(n, 1000), seed=0)
    return np.concatenate([tm.vertices, points])


def _silhouette(xy: np.ndarray):
    """Occupancy image of 2-D points (closed, so sampling gaps do not show) and
    its extent for imshow."""
    from scipy import ndimage

    lo, hi = xy.min(0), xy.max(0)
    pixel = float((hi - lo).max()) / OUTLINE_PIXELS or 1.0
    shape = np.maximum(np.ceil((hi - lo) / pixel).astype(int), 1) + 1
    ij = np.minimum(((xy - lo) / pixel).astype(int), shape - 1)
    mask = np.zeros((shape[1], shape[0]), bool)
    mask[ij[:, 1], ij[:, 0]] = True
    mask = ndimage.binary_closing(np.pad(mask, 2), iterations=2)[2:-2, 2:-2]
    return mask, (lo[0], lo[0] + shape[0] * pixel, lo[1], lo[1] + shape[1] * pixel)


def _png_data(path) -> bytes:
    path = os.fspath(path)
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError("does not exist", path) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None
    if not data.startswith(PNG_MAGIC):
        raise InputError("is not a PNG image", path)
    return data


def _img(data: bytes, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode("ascii")}">'


def report_html(mission: Mission, mesh=None, plot_paths=(), title: str = "HullPlanner inspection mission",
                evaluation_rows=(), variance=None) -> str:
    """The report as HTML text; ``plot_paths``: PNG files to add, ``evaluation_rows``: the
    project's rule comparison (results.evaluation_rows), drawn as its curves; ``variance``:
    the GP variance per vertex of ``mesh`` (the Uncertainty step's), drawn with its colour bar."""
    if variance is not None and (mesh is None or len(variance) != len(mesh.vertices)):
        raise InputError("the variance has one value per vertex of the mesh it was computed on; this mesh differs")
    plots = [(os.fspath(p), _png_data(p)) for p in plot_paths]  # check every plot before drawing anything
    if evaluation_rows:
        plots.insert(0, ("the rules compared: reduction and coverage against mission time",
                         evaluation_png(list(evaluation_rows))))
    points = route(mission)
    f = mission.figures()
    prov = mission.provenance
    o = mission.origin
    summary = [("Stations", f["stations"]), ("Waypoints (stations, detours, return)", len(points)),
               ("Path length", f"{mission.path_length_m:.2f} m"),
               ("Mission time", f"{mission.mission_time_s:.1f} s ({mission.mission_time_s / 60:.1f} min)"),
               ("Speed / scan time per station", f"{mission.vehicle.speed_m_s:g} m/s / {mission.vehicle.scan_s:g} s"),
               ("Clearance from the hull", f"{mission.vehicle.clearance_m:g} m"),
               ("Sonar", f"pitch sweep {mission.vehicle.sonar.pitch_from_deg:g} to "
                         f"{mission.vehicle.sonar.pitch_to_deg:g} deg, heading sector "
                         f"{mission.vehicle.sonar.heading_sector_deg:g} deg, range "
                         f"{mission.vehicle.sonar.range_min_m:g} to {mission.vehicle.sonar.range_max_m:g} m"),
               ("Geodetic origin (WGS84)", "not set: hull-frame coordinates only" if o is None else
                f"{o.lat_deg:.7f}, {o.lon_deg:.7f}, depth {o.depth_m:g} m; ship heading {o.ship_heading_deg:g} deg true"),
               ("Planner rule", prov.get("planner_rule") or "not recorded"),
               ("Created", f"{prov.get('created_utc', '?')} by HullPlanner {prov.get('app_version', '?')}")]
    settings = prov.get("settings") or {}
    if settings:
        summary.append(("Planner settings", ", ".join(f"{k} = {v}" for k, v in settings.items())))
    geo = o is not None
    head = ["#", "kind", "station", "x (m)", "y (m)", "depth (m)",
            "heading (° true)" if geo else "heading (° clockwise from the bow)"] + \
        (["lat", "lon"] if geo else []) + ["hold (s)", "arrival (s)"]
    rows = []
    for k, p in enumerate(points):
        cells = [k, p.kind, "" if p.station is None else p.station, f"{p.position_m[0]:.3f}", f"{p.position_m[1]:.3f}",
                 f"{p.depth_m:.2f}", f"{p.heading_label_deg:.1f}"]
        if geo:
            cells += [f"{p.lat_deg:.8f}", f"{p.lon_deg:.8f}"]
        cells += [f"{p.hold_s:g}", f"{p.arrival_s:.1f}"]
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;margin:2em;max-width:1200px}table{border-collapse:collapse;"
        "font-size:0.85em}td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}"
        "th{background:#eee}td:nth-child(2){text-align:left}img{max-width:100%}"
        ".summary td{text-align:left}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        "<h2>Summary</h2><table class=\"summary\">" + "".join(
            f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>" for k, v in summary) + "</table>",
        "<h2>Tour</h2>", _img(tour_png(mission, mesh), "top and side views of the tour"),
        "<p>Red: stations, numbered in visiting order (every station up to 60, then evenly spaced), with their headings (arrow length: the sonar's near "
        "range). Orange: the legs, with RRT detour points. Grey: the hull.</p>"]
    if variance is not None:
        stations = np.array([st.position_m for st in mission.stations]).reshape(-1, 3)
        parts += ["<h2>Uncertainty</h2>", _img(variance_png(mesh, variance, stations), "the GP variance of the hull"),
                  f"<p>The surface model's variance per vertex (the Gaussian process of the Uncertainty step; "
                  f"colour scale from its 2nd to 98th percentile, {np.percentile(variance, 2):.3g} to "
                  f"{np.percentile(variance, 98):.3g} m²): dark is well measured, bright uncertain. "
                  "Cyan: the stations.</p>"]
    if plots:
        parts.append("<h2>Evaluation</h2>")
        parts += [f"<figure>{_img(data, Path(p).name)}<figcaption>{html.escape(Path(p).name)}</figcaption></figure>"
                  for p, data in plots]
    parts += ["<h2>Waypoints</h2>",
              f"<p>Hull frame: x starboard, y forward, z up, metres, the water surface at z = {mission.surface_z_m:g} m. "
              + ("Heading: compass, degrees true (clockwise from north). " if geo else
                 "Heading: degrees clockwise from the bow (no georeference). ")
              + "Depth: below the water surface, positive down.</p>",
              "<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>" + "".join(rows) +
              "</table>", "</body></html>"]
    return "\n".join(parts) + "\n"


def write_report(mission: Mission, path, mesh=None, plot_paths=(), title: str = "HullPlanner inspection mission",
                 evaluation_rows=(), variance=None) -> None:
    """Write the HTML report atomically."""
    text = report_html(mission, mesh, plot_paths, title, evaluation_rows, variance)
    with atomic_write(path, "w") as handle:
        handle.write(text)
