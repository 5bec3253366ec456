"""The cost of one pick under the cursor (the status bar's hover readout, the distance tool).

The window opens the sample survey (every kept point drawn), with the Nantucket stern's
true surface simplified to --triangles triangles as the final mesh, framed by Reset View;
then each picker picks a grid of pixels over the view. Rows:

- ViewPicker (ui/view/picking.py), warm: what a hover pick costs while the camera stays
  (the locators built and the points projected once, kept);
- ViewPicker, cold: after each camera move (the points projected again);
- baseline: VTK's vtkCellPicker with a tolerance over the cloud and the mesh, without
  locators (the cell picker every cell is tested by, as SurfacePicker used it);
- vtkPropPicker: VTK's hardware (render-based) picker, which renders the scene once per pick.

The GUI thread is held for the whole of a pick; the hover readout picks at most every
50 ms (ui/view/pick_readout.py).

    .venv/bin/python benchmarks/bench_pick.py [--quick] [--triangles N] [--grid N] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import rerun_under_xvfb  # noqa: E402

SAMPLE = ROOT / "resources" / "sample_survey" / "survey.json"


def _stern(triangles: int):
    import numpy as np
    import open3d as o3d

    from hullplanner_app.core.base.geometry import TriangleMesh
    from hullplanner_app.core.survey.stern import build_stern

    stern = build_stern("nantucket")
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(stern.vertices),
                                  o3d.utility.Vector3iVector(stern.faces.astype(np.int32)))
    m = m.simplify_quadric_decimation(triangles)
    return TriangleMesh(np.asarray(m.vertices), np.asarray(m.triangles))


def _wait(app, until, timeout_s: float = 120.0) -> None:
    end = time.monotonic() + timeout_s
    while not until():
        if time.monotonic() > end:
            raise SystemExit("bench_pick.py: the window did not settle")
        app.processEvents()
        time.sleep(0.01)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--triangles", type=int, default=40000)
    parser.add_argument("--grid", type=int, default=12, help="picks per side of the pixel grid")
    parser.add_argument("--quick", action="store_true", help="a 10,000-triangle mesh and 6 x 6 picks (a smoke run)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "pick.json")
    args = parser.parse_args(argv)
    if args.quick:
        args.triangles, args.grid = 10000, 6
    rerun_under_xvfb(__file__, argv)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import tempfile

    os.environ.setdefault("HULLPLANNER_SETTINGS_DIR", tempfile.mkdtemp(prefix="bench-pick-"))
    import numpy as np
    import vtk
    from PySide6 import QtWidgets

    from hullplanner_app.ui.main_window import MainWindow
    from hullplanner_app.ui.view.picking import ViewPicker

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    window = MainWindow()
    window.quiet = True
    window.resize(1400, 900)
    window.show()
    window.open_path(SAMPLE)
    _wait(app, lambda: window.settled)
    window.draw_every_point(True)
    window.project.meshes["final mesh"] = _stern(args.triangles)
    window.project_edited()
    window.refresh_view(reset_camera=True)
    window.flush_view()
    viewport = window.viewport
    viewport.plotter.render_now()
    app.processEvents()
    plotter = viewport.plotter
    w, h = plotter.width(), plotter.height()
    pixels = [(x, y) for x in np.linspace(0.2 * w, 0.8 * w, args.grid) for y in np.linspace(0.2 * h, 0.8 * h, args.grid)]
    ratio = plotter.devicePixelRatioF()

    def timed(pick) -> tuple[float, float, int]:
        times, hits = [], 0
        for x, y in pixels:
            t0 = time.perf_counter()
            hits += bool(pick(x, y))
            times.append(time.perf_counter() - t0)
        return 1000 * float(np.median(times)), 1000 * float(np.max(times)), hits

    picker = ViewPicker(viewport)
    picker.pick(*pixels[0])  # builds the locators and the projection once
    rows = []
    med, worst, hits = timed(picker.pick)
    rows.append({"picker": "ViewPicker, warm (hover, camera still)", "median_ms": med, "max_ms": worst, "hits": hits})

    def cold(x, y):
        picker._projected.clear()  # as after a camera move: the points projected again
        return picker.pick(x, y)

    med, worst, hits = timed(cold)
    rows.append({"picker": "ViewPicker, cold (after a camera move)", "median_ms": med, "max_ms": worst, "hits": hits})

    baseline = vtk.vtkCellPicker()
    baseline.SetTolerance(0.005)
    baseline.PickFromListOn()
    for name in ("cloud", "final mesh"):
        baseline.AddPickList(viewport.actors[name])

    def vtk_cells(x, y):
        return baseline.Pick(x * ratio, (h - y) * ratio, 0, plotter.renderer) and baseline.GetCellId() >= 0

    med, worst, hits = timed(vtk_cells)
    rows.append({"picker": "baseline: vtkCellPicker, no locator", "median_ms": med, "max_ms": worst, "hits": hits})
    prop = vtk.vtkPropPicker()

    def vtk_prop(x, y):
        return prop.Pick(x * ratio, (h - y) * ratio, 0, plotter.renderer) and prop.GetViewProp() is not None

    med, worst, hits = timed(vtk_prop)
    rows.append({"picker": "vtkPropPicker (renders per pick)", "median_ms": med, "max_ms": worst, "hits": hits})

    base = rows[2]["median_ms"]
    sizes = {"points_drawn": viewport.drawn_points, "triangles": window.project.meshes["final mesh"].n_triangles,
             "picks": len(pixels), "renderer": viewport.renderer_name}
    print(f"{sizes['points_drawn']:,} points drawn, {sizes['triangles']:,} triangles, {len(pixels)} picks each, "
          f"renderer {sizes['renderer']}")
    print(f"{'picker':44s} {'median ms':>10s} {'max ms':>8s} {'hits':>5s} {'vs baseline':>12s}")
    for row in rows:
        row["speedup_vs_baseline"] = round(base / max(row["median_ms"], 1e-6), 2)
        print(f"{row['picker']:44s} {row['median_ms']:10.2f} {row['max_ms']:8.2f} {row['hits']:5d} "
              f"{row['speedup_vs_baseline']:11.1f}x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"sizes": sizes, "rows": rows}, indent=1), encoding="utf-8")
    window.project.dirty = False
    window.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
