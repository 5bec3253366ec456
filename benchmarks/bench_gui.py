"""GUI responsiveness: the longest event-loop stall while each job runs, through the window's own buttons.

The window is driven as the operator drives it (under Xvfb when there is no display):
open the survey, Auto clean, the isolated-point and outlier filters, Auto partition,
Mesh, Compute (the GP), Plan, Save, File > Export > Kept Cloud and the Planner's HTML
report, on the sample survey (--quick) or on the simulated preset surveys. While each
job runs, ui/watchdog.StallWatch ticks a 10 ms timer on the GUI thread and records the
gaps between ticks: a gap beyond 10 ms is a stall (no repaint, no click taken). Per job
the table gives the job's wall time (until its result is drawn), the longest stall and the GUI thread's own CPU time
in it (much less than the stall: the thread waited for a core, the GIL or the software
renderer's threads), the stalls over 100 ms, the ticks seen, and what one frame of the scene costs once the job is done (the quicker of
two renders): with a software renderer (Xvfb: Mesa's llvmpipe) every frame holds the
GUI thread, so a stall of about one frame is the drawing of the result, not the job.

Baseline in the same run: each thread job's work function called on the GUI thread
(what the code did before the job runner: the stall is the whole job), on the same
inputs; so too the cleaning jobs' (Auto clean, the filters, Auto partition), which run in
a worker process. Mesh, Plan and the HTML report have no baseline: on the GUI thread they
froze the window for their whole run, which is their wall time.

    .venv/bin/python benchmarks/bench_gui.py [--quick] [--preset nantucket|curtiss] [--cache DIR] [--where]

``--where`` also says where each job's stalls were spent: a thread samples the GUI
thread's Python stack every 5 ms while no tick has come for 30 ms, and the table after
the results gives each job's most frequent stacks (our innermost frames, then the
innermost frames of any module). A stack ending in ``wait_until`` with nothing below it
is time in C++ under the event loop: Qt's painting, VTK's paintGL, or a wait for the GIL.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import rerun_under_xvfb  # noqa: E402

SAMPLE = ROOT / "resources" / "sample_survey" / "survey.json"
SEEDS = {"nantucket": 1, "curtiss": 2}
LIMIT_MS = 100.0  # the bound on a stall


def simulated(preset: str, cache: Path) -> Path:
    survey = cache / preset / "survey.json"
    if not survey.exists():
        env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_WAIT_POLICY=os.environ.get("OMP_WAIT_POLICY", "PASSIVE"))
        subprocess.run([sys.executable, "-m", "hullplanner_app", "simulate", "--preset", preset, "--seed",
                        str(SEEDS[preset]), "--out", str(cache / preset), "--json"], cwd=ROOT, env=env, check=True,
                       capture_output=True)
    return survey


class StackSampler:
    """Samples the GUI thread's Python stack while it stalls, and the job's threads' (named
``hullplanner-*``: the one holding the GIL shows where a GIL wait comes from) (``--where``)."""

    def __init__(self, watch, period_s: float = 0.005, after_s: float = 0.03):
        import collections
        import threading

        self.watch, self.period_s, self.after_s = watch, period_s, after_s
        self.job = None
        self.samples = collections.Counter()
        self._gui = threading.get_ident()
        self._stop = threading.Event()
        threading.Thread(target=self._run, name="bench-gui-sampler", daemon=True).start()

    def _run(self) -> None:
        import threading
        import traceback

        while not self._stop.wait(self.period_s):
            last = self.watch._last
            if self.job is None or last is None or time.perf_counter() - last < self.after_s:
                continue
            frames = sys._current_frames()
            if self._gui not in frames:
                continue
            names = {t.ident: t.name for t in threading.enumerate()}
            for ident, frame in frames.items():  # the GUI thread, and the job's threads (a GIL holder)
                if ident == threading.get_ident() or not (ident == self._gui or "hullplanner" in names.get(ident, "")):
                    continue
                stack = traceback.extract_stack(frame)
                ours = [f"{Path(f.filename).name}:{f.lineno} {f.name}" for f in stack
                        if "hullplanner_app" in f.filename or f.filename.endswith("bench_gui.py")][-3:]
                inner = [f"{Path(f.filename).parent.name}/{Path(f.filename).name}:{f.lineno} {f.name}"
                         for f in stack[-2:]]
                who = "GUI" if ident == self._gui else names[ident]
                self.samples[(self.job, f"[{who}] " + " < ".join(reversed(ours)) + " | " + " < ".join(reversed(inner)))] += 1

    def report(self, top: int = 6) -> list[str]:
        self._stop.set()
        lines = []
        for job in dict.fromkeys(j for j, _ in self.samples):
            lines.append(f"  {job}:")
            mine = sorted(((n, st) for (j, st), n in self.samples.items() if j == job), reverse=True)[:top]
            lines += [f"    {n * self.period_s * 1000:6.0f} ms  {st}" for n, st in mine]
        return lines


class Driver:
    """The window, the watch, and a wait that keeps the event loop running (no processEvents spin)."""

    def __init__(self, folder: Path):
        from PySide6 import QtWidgets

        from hullplanner_app.ui.main_window import MainWindow
        from hullplanner_app.ui.watchdog import StallWatch

        os.environ["HULLPLANNER_SETTINGS_DIR"] = str(folder / "settings")
        self.app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(["bench_gui"])
        self.window = MainWindow()
        self.window.quiet = True  # errors are printed, not shown in boxes nobody answers
        self.window.show()
        self.watch = StallWatch(10)
        self.sampler = StackSampler(self.watch) if where[0] else None
        self.folder = folder
        self.wait_until(self.window.isVisible, 30)

    def wait_until(self, done, timeout_s: float) -> None:
        from PySide6 import QtCore

        loop, deadline = QtCore.QEventLoop(), time.monotonic() + timeout_s
        timer = QtCore.QTimer()
        timer.setInterval(20)
        timer.timeout.connect(lambda: loop.quit() if done() or time.monotonic() > deadline else None)
        timer.start()
        loop.exec()
        timer.stop()
        if not done():
            raise SystemExit(f"bench_gui.py: a job did not finish within {timeout_s:.0f} s")

    def measure(self, job: str, mode: str, start, done, timeout_s: float = 1800.0) -> dict:
        """Start a job, wait until ``done()``, with the watch running; one table row."""
        self.window.last_error = None
        self.watch.start()
        if self.sampler is not None:
            self.sampler.job = job
        t0 = time.perf_counter()
        start()
        # the job's end and its result's drawing: the view's refresh runs over the turns after
        # the result arrived, and its stalls are this job's, not the next one's
        self.wait_until(lambda: done() and self.window.settled, timeout_s)
        wall = time.perf_counter() - t0
        if self.sampler is not None:
            self.sampler.job = None
        self.watch.stop()
        if self.window.last_error:
            raise SystemExit(f"bench_gui.py: {job}: {self.window.last_error}")
        return {"job": job, "mode": mode, "wall_s": round(wall, 2), "longest_stall_ms": round(self.watch.longest_ms, 1),
                "stall_cpu_ms": round(self.watch.longest_cpu_ms, 1),
                "stalls_over_100ms": self.watch.stalls_over(LIMIT_MS), "ticks": self.watch.ticks,
                "frame_ms": round(self.frame_ms(), 1)}

    def frame_ms(self) -> float:
        """One frame of the scene as it stands: the quicker of two renders."""
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            self.window.viewport.plotter.render_now()
            times.append(1000.0 * (time.perf_counter() - t0))
        return min(times)

    def blocking(self, func) -> float:
        """The stall when ``func`` runs on the GUI thread, as it did before (the baseline)."""
        from PySide6 import QtCore

        self.watch.start()
        QtCore.QTimer.singleShot(0, func)
        end = time.monotonic() + 0.05
        self.wait_until(lambda: time.monotonic() > end, 3600)
        self.watch.stop()
        return round(self.watch.longest_ms, 1)


renderer, budget = ["unknown"], ["every"]  # what the runs drew with (for the summary)
where, wheres = [False], []  # --where: sample the stalls' stacks; their report lines


def _click(panel, text: str):
    from PySide6 import QtWidgets

    return next(b for b in panel.findChildren(QtWidgets.QPushButton) if b.text().startswith(text)).click


def run_preset(name: str, survey: Path, folder: Path) -> list[dict]:
    import numpy as np
    from PySide6 import QtWidgets

    from hullplanner_app.core.cleaning import cleaning
    from hullplanner_app.core.cleaning.components import auto_partition
    from hullplanner_app.core.document.documents import open_document
    from hullplanner_app.core.document.interchange import export_cloud

    d = Driver(folder)
    w = d.window
    rows = []
    renderer[0] = w.viewport.renderer_name
    budget[0] = "every" if w.viewport.point_budget is None else f"{w.viewport.point_budget:,}"

    def row(job, mode, start, done, baseline=None):
        r = d.measure(job, mode, start, done)
        r["survey"] = name
        r["baseline_stall_ms"] = baseline() if baseline is not None else None
        rows.append(r)
        print(f"  {name:<10} {job:<22} {r['wall_s']:8.2f} s  stall {r['longest_stall_ms']:7.1f} ms", file=sys.stderr,
              flush=True)

    row("open", "thread", lambda: w.open_path(survey), lambda: not w.busy, lambda: d.blocking(lambda: open_document(survey)))
    cloud = w.project.cloud
    points = int(len(cloud))
    clean, parts = w.cleaning_panel, w.components_panel
    keep0 = w.project.layers["keep"].copy()
    row("auto clean", "process", _click(clean, "Auto clean"), lambda: not clean.running,
        lambda: d.blocking(lambda: cleaning.auto_clean(cloud, clean.settings(), keep=keep0)))
    keep = w.project.layers["keep"].copy()
    row("isolated points filter", "process", _click(clean, "Isolated points"), lambda: not clean.running,
        lambda: d.blocking(lambda: cleaning.radius_outlier_mask(cloud.points[keep], clean.radius.value(),
                                                                 clean.neighbours.value())))
    row("outlier filter", "process", _click(clean, "Outliers"), lambda: not clean.running,
        lambda: d.blocking(lambda: cleaning.statistical_outlier_mask(cloud.points[keep], clean.k.value(),
                                                                      clean.std.value())))
    keep = w.project.layers["keep"].copy()
    sensor = cloud.attributes.get("sensor")
    w.docks["components"].raise_()
    row("auto partition", "process", parts.auto_button.click, lambda: not parts.running,
        lambda: d.blocking(lambda: auto_partition(cloud.points[keep], None if sensor is None else sensor[keep])))
    mesh_panel = w.meshing_panel
    w.docks["meshing"].raise_()
    row("mesh", "process", mesh_panel.run, lambda: not mesh_panel.running)
    unc = w.uncertainty_panel
    w.docks["uncertainty"].raise_()
    unc.live.setChecked(False)
    row("uncertainty (GP)", "thread", unc.compute, lambda: not unc.running)
    planner = w.planner_panel
    w.docks["planner"].raise_()
    planner.set_rule("uncertainty")
    planner.set_stop("views", 10)
    row("plan (10 views)", "process", planner.run, lambda: not planner.running)
    target = folder / f"{name}.hullproj"
    QtWidgets.QFileDialog.getSaveFileName = staticmethod(lambda *a, **k: (str(target), ""))
    snapshot = w.project.snapshot(copy_arrays=True)
    row("save", "thread", lambda: w._save_to(target), lambda: not w.save_jobs.running,
        lambda: d.blocking(lambda: w.project.snapshot(copy_arrays=False).write(folder / "baseline.hullproj")))
    del snapshot
    las = folder / f"{name}-kept.las"
    QtWidgets.QFileDialog.getSaveFileName = staticmethod(lambda *a, **k: (str(las), "LAS (*.las)"))
    row("export kept cloud", "thread", w.export_cloud_action.trigger, lambda: not w.export_jobs.running,
        lambda: d.blocking(lambda: export_cloud(w.project, folder / "baseline.las")))
    report = folder / f"{name}-report.html"
    row("export HTML report", "process", lambda: planner.export_to(report, "html"),
        lambda: not planner.export_jobs.running)
    for r in rows:
        r["points"] = points
    assert np.any(w.project.layers["keep"])
    w.project.dirty = False
    if d.sampler is not None:
        wheres.extend([f"Where the stalls went ({name}):"] + d.sampler.report())
    w.close()
    return rows


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="the bundled sample survey only")
    parser.add_argument("--preset", choices=sorted(SEEDS), action="append", help="only these presets")
    parser.add_argument("--cache", type=Path, help="keep the simulated surveys here between runs")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/gui.json"))
    parser.add_argument("--where", action="store_true", help="also sample where the GUI thread's stalls went")
    args = parser.parse_args(argv)
    where[0] = args.where
    rerun_under_xvfb(__file__, argv)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    surveys = [("sample", SAMPLE)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache or Path(tmp) / "surveys"
        if not args.quick:
            surveys += [(p, simulated(p, cache)) for p in (args.preset or ["nantucket", "curtiss"])]
        for name, survey in surveys:
            folder = Path(tmp) / name
            folder.mkdir(parents=True)
            rows += run_preset(name, survey, folder)
    print(f"{'survey':<10} {'points':>10}  {'job':<22} {'mode':<8} {'wall s':>8} {'longest stall ms':>17} "
          f"{'GUI CPU in it ms':>17} {'stalls >100 ms':>15} {'ticks':>7} {'one frame ms':>13} {'on the GUI thread ms':>21}")
    for r in rows:
        base = "—" if r["baseline_stall_ms"] is None else f"{r['baseline_stall_ms']:.0f}"
        print(f"{r['survey']:<10} {r['points']:>10,}  {r['job']:<22} {r['mode']:<8} {r['wall_s']:>8.2f} "
              f"{r['longest_stall_ms']:>17.1f} {r['stall_cpu_ms']:>17.1f} {r['stalls_over_100ms']:>15} {r['ticks']:>7} {r['frame_ms']:>13.0f} "
              f"{base:>21}")
    worst = max(rows, key=lambda r: r["longest_stall_ms"])
    within = sum(LIMIT_MS < r["longest_stall_ms"] <= 1.5 * r["frame_ms"] for r in rows)
    print(f"Longest stall: {worst['longest_stall_ms']:.0f} ms ({worst['job']}, {worst['survey']}); "
          f"{sum(r['longest_stall_ms'] > LIMIT_MS for r in rows)} of {len(rows)} jobs stalled the GUI over "
          f"{LIMIT_MS:.0f} ms at least once, {within} of them by no more than one and a half frames of the scene. "
          f"Renderer: {renderer[0]}; the view draws {budget[0]} points at most.")
    for line in wheres:
        print(line)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"rows": rows, "limit_ms": LIMIT_MS}, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
