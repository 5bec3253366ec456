"""``hullplanner --self-test``: prove that an installation or a bundle works, end to end.

It opens the real main window, loads the bundled sample survey and takes it through
the panels the way an operator would (Auto clean, Auto partition, Mesh, Plan, Export),
checks that the result is one closed mesh and a mission with stations, draws the view
to make sure OpenGL works, prints one line per step with its seconds and exits 0. Any
failure prints one sentence and exits 1. It is what ``make package`` runs on a freshly
built bundle, where a missing library shows up only when the code that needs it runs
(a worker process, the OpenGL view, numba's compiler, an exporter).

Why each choice:
- pyvistaqt's QtInteractor aborts under QT_QPA_PLATFORM=offscreen, so the self-test
  starts itself again under ``xvfb-run -a`` (a private virtual screen: the window is
  off-screen for real, even on a desktop); without xvfb-run it uses the display there is.
- It must not touch the operator's settings, caches or files: settings go to a temporary
  HULLPLANNER_SETTINGS_DIR, caches (XDG_CACHE_HOME: Qt's and Mesa's shader caches, and
  numba's compiled kernels, which a bundle keeps there) to the same temporary folder, and
  so does the exported mission; the folder is removed at the end. matplotlib reads the
  user's font cache when there is one (building it costs seconds) and writes its own
  into the temporary folder otherwise.
- Meshing and planning run in spawned worker processes, as they do for a user; in a
  bundle that exercises multiprocessing's frozen start (freeze_support in the entry).
- The sample survey (30 % of the preset's frames) is meshed with the panel's default
  settings, which is the path an operator takes; its final Poisson at 1 cm cells is most
  of the run (about 1.5 minutes in all on 2 quiet cores, up to 5 when they are busy).
  Cropping the survey did not make it much faster, and lower component depths do not
  change the final pass, so the defaults stay. The plan is kept to PLAN_VIEWS stations by the coverage rule (the
  Uncertainty step proves nothing more about the packaging and would add a GP run).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

PLAN_VIEWS = 6
SAMPLE = Path("resources") / "sample_survey" / "survey.json"
CHILD_ENV = "HULLPLANNER_SELFTEST_UNDER_XVFB"  # set in the copy started under xvfb-run, so it never loops
STEP_TIMEOUT_S = {"open": 120.0, "clean": 300.0, "mesh": 900.0, "plan": 900.0}


class SelfTestFailed(Exception):
    """One sentence that says which step failed and why."""


def is_frozen() -> bool:
    return bool(getattr(sys, "frozen", False))


def resource_root() -> Path:
    """Where resources/ is: inside the bundle (sys._MEIPASS) or at the top of the source tree."""
    if is_frozen():
        return Path(getattr(sys, "_MEIPASS", Path(sys.executable).parent))
    return Path(__file__).resolve().parents[2]


def sample_survey_path() -> Path:
    path = resource_root() / SAMPLE
    if not path.is_file():
        raise SelfTestFailed(f"the sample survey is missing from {path.parent} (the self-test runs from the "
                             "source tree or from the bundle, which both carry it)")
    return path


def self_test_command() -> list[str]:
    """The command that runs this self-test again (in a new process)."""
    if is_frozen():
        return [sys.executable, "--self-test"]
    return [sys.executable, "-m", "hullplanner_app", "--self-test"]


def _usable_display() -> bool:
    if os.environ.get("QT_QPA_PLATFORM", "") in ("offscreen", "minimal"):
        return False  # the 3-D view cannot run on those
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def main() -> int:
    """Entry of ``hullplanner --self-test``: 0 when every step passed, else 1 (one sentence on stderr).

    The run goes to a private virtual screen (``xvfb-run -a``) whenever there is one to
    be had, so that nothing flashes up on a desktop and no stray click can change a
    step; without xvfb-run it uses the display there is, and without either it fails.
    """
    xvfb = shutil.which("xvfb-run")
    if not os.environ.get(CHILD_ENV) and xvfb is not None:
        env = dict(os.environ, **{CHILD_ENV: "1"})
        if env.get("QT_QPA_PLATFORM") in ("offscreen", "minimal"):
            env.pop("QT_QPA_PLATFORM")
        env.pop("WAYLAND_DISPLAY", None)  # Qt would prefer it to the virtual X screen
        code = subprocess.run([xvfb, "-a", "-s", "-screen 0 1600x1000x24", *self_test_command()], env=env).returncode
        if code not in (0, 1):
            print(f"hullplanner self-test failed: the run under xvfb-run ended with exit code {code}.",
                  file=sys.stderr)
            return 1
        return code
    if not _usable_display():
        if os.environ.get(CHILD_ENV):
            print("hullplanner self-test failed: xvfb-run started, but Qt still found no X display.", file=sys.stderr)
        else:
            print("hullplanner self-test failed: there is no display and no xvfb-run to make a virtual one "
                  "(install Xvfb, e.g. apt-get install xvfb xauth, or run it on a desktop).", file=sys.stderr)
        return 1
    try:
        run_self_test()
    except SelfTestFailed as exc:
        print(f"hullplanner self-test failed: {exc}.", file=sys.stderr)
        return 1
    return 0


def _say(line: str) -> None:
    print(line, flush=True)  # each step as it ends, also through a pipe (make package | tee)


def run_self_test(report: Callable[[str], None] = _say) -> dict[str, float]:
    """Run every step in this process (a QApplication is made if there is none);
    returns seconds per step. Raises SelfTestFailed with one sentence."""
    from hullplanner_app import __version__

    start = time.monotonic()
    where = f"bundle {Path(sys.executable).parent}" if is_frozen() else f"source tree {resource_root()}"
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    report(f"HullPlanner {__version__} self-test ({where}, display {display})")
    sample = sample_survey_path()
    with tempfile.TemporaryDirectory(prefix="hullplanner-selftest-") as folder:
        matplotlib_cache = _matplotlib_cache()
        private = {"HULLPLANNER_SETTINGS_DIR": os.path.join(folder, "settings"),
                   # Qt's and Mesa's shader caches, fontconfig's, and numba's in a bundle (from the
                   # source tree numba keeps its kernels in the tree's __pycache__, like .pyc files)
                   "XDG_CACHE_HOME": os.path.join(folder, "cache"),
                   # matplotlib's font cache is slow to build: read the user's when there is one
                   "MPLCONFIGDIR": matplotlib_cache if os.path.isdir(matplotlib_cache)
                   else os.path.join(folder, "matplotlib")}
        saved = {name: os.environ.get(name) for name in private}
        os.environ.update(private)  # read by this process's first imports and by every worker process
        try:
            seconds = _SelfTest(sample, Path(folder), report).run()
        finally:
            for name, value in saved.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value
    report(f"Self-test passed in {time.monotonic() - start:.1f} s.")
    return seconds


def _matplotlib_cache() -> str:
    """The folder matplotlib keeps its font cache in (it reads, and only writes when missing)."""
    if os.environ.get("MPLCONFIGDIR"):
        return os.environ["MPLCONFIGDIR"]
    return os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
                        "matplotlib")


class _SelfTest:
    """The steps, driven through the panels' buttons with the window on screen."""

    def __init__(self, sample: Path, folder: Path, report: Callable[[str], None]):
        self.sample, self.folder, self.report = sample, folder, report
        self.seconds: dict[str, float] = {}
        self.dialog_text: str | None = None

    def run(self) -> dict[str, float]:
        from PySide6 import QtCore, QtWidgets

        self.app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([sys.argv[0]])
        self.app.setApplicationName("HullPlanner")
        self.app.setOrganizationName("HullPlanner")
        # a message box nobody can answer would hang the run: read it, close it, fail with its text
        self.watchdog = QtCore.QTimer()
        self.watchdog.setInterval(100)
        self.watchdog.timeout.connect(self._close_dialogs)
        self.watchdog.start()
        self.window = None
        try:
            self._step("open the main window", self.open_window)
            self._step("open the sample survey", self.open_sample)
            self._step("auto clean", self.auto_clean)
            self._step("auto partition", self.auto_partition)
            self._step("mesh", self.mesh)
            self._step("plan", self.plan)
            self._step("draw the 3-D view", self.draw)
            self._step("export the HAUV mission", self.export)
        finally:
            self.watchdog.stop()
            if self.window is not None:
                self._cancel_jobs()
                self.window.project.dirty = False  # nothing to save: no prompt
                self.window.close()
                self.window.deleteLater()
                self.app.processEvents()
        return self.seconds

    # -- plumbing -------------------------------------------------------------
    def _step(self, name: str, action: Callable[[], str]) -> None:
        t0 = time.monotonic()
        try:
            what = action()
        except SelfTestFailed:
            raise
        except Exception as exc:  # a bug or a missing library in the bundle: name it in one sentence
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise SelfTestFailed(f"{name}: {type(exc).__name__}{': ' + first if first else ''}") from exc
        self.seconds[name] = round(time.monotonic() - t0, 2)
        self.report(f"  {name:<26} {self.seconds[name]:7.1f} s  {what}")

    def _close_dialogs(self) -> None:
        from PySide6 import QtWidgets

        box = QtWidgets.QApplication.activeModalWidget()
        if isinstance(box, QtWidgets.QMessageBox):
            self.dialog_text = box.text()
            box.reject()

    def _check(self, name: str) -> None:
        if self.dialog_text:
            raise SelfTestFailed(f"{name}: a dialog said \u201c{self.dialog_text}\u201d")
        if self.window.last_error:
            raise SelfTestFailed(f"{name}: {self.window.last_error.rstrip('.')}")

    def _wait(self, name: str, done: Callable[[], bool], timeout_s: float) -> None:
        from PySide6 import QtCore

        deadline = time.monotonic() + timeout_s
        while not done():
            self._check(name)
            if time.monotonic() > deadline:
                raise SelfTestFailed(f"{name} did not finish within {timeout_s:.0f} s")
            self.app.processEvents(QtCore.QEventLoop.AllEvents, 50)
            time.sleep(0.01)
        self.app.processEvents()
        self._check(name)

    def _click(self, dock: str, panel, text: str) -> None:
        """Bring the panel's tab forward and press the button labelled ``text``."""
        from PySide6 import QtWidgets

        self.window.docks[dock].raise_()
        self.app.processEvents()
        buttons = [b for b in panel.findChildren(QtWidgets.QPushButton) if b.text().startswith(text)]
        if not buttons:
            raise SelfTestFailed(f"the {dock} panel has no \u201c{text}\u201d button")
        if not buttons[0].isEnabled():
            raise SelfTestFailed(f"the {dock} panel's \u201c{text}\u201d button is disabled")
        buttons[0].click()
        self.app.processEvents()

    def _cancel_jobs(self) -> None:
        for panel in (self.window.cleaning_panel, self.window.components_panel, self.window.meshing_panel,
                      self.window.planner_panel, self.window.uncertainty_panel):
            if getattr(panel, "running", False):
                panel.cancel()

    # -- the steps ------------------------------------------------------------
    def open_window(self) -> str:
        from hullplanner_app.ui.main_window import MainWindow

        self.window = MainWindow()
        self.window.quiet = True  # errors go to stderr and last_error, not to message boxes
        self.window.show()
        self._wait("open the main window", self.window.isVisible, 30)
        size = self.window.size()
        return f"{size.width()} x {size.height()} px"

    def open_sample(self) -> str:
        self.window.open_path(self.sample)
        self._wait("opening the sample survey", lambda: not self.window.busy, STEP_TIMEOUT_S["open"])
        cloud = self.window.project.cloud
        if cloud is None or len(cloud) == 0:
            raise SelfTestFailed(f"{self.sample}: opened without any points")
        return f"{len(cloud):,} points"

    def auto_clean(self) -> str:
        project = self.window.project
        self._click("cleaning", self.window.cleaning_panel, "Auto clean")
        self._wait("auto clean", lambda: not self.window.cleaning_panel.running, STEP_TIMEOUT_S["clean"])
        kept = int(project.layers["keep"].sum())
        if not 0 < kept < len(project.cloud):
            raise SelfTestFailed(f"auto clean kept {kept:,} of {len(project.cloud):,} points (expected some noise "
                                 "removed and the hull kept)")
        return f"{kept:,} points kept"

    def auto_partition(self) -> str:
        import numpy as np

        from hullplanner_app.core.document.project import UNASSIGNED

        project = self.window.project
        self._click("components", self.window.components_panel, "Auto partition")
        self._wait("auto partition", lambda: not self.window.components_panel.running, STEP_TIMEOUT_S["clean"])
        labels = project.layers["component"][project.layers["keep"]]
        used = np.unique(labels[labels != UNASSIGNED])
        if len(used) == 0:
            raise SelfTestFailed("auto partition labelled no point")
        return f"{len(used)} component(s)"

    def mesh(self) -> str:
        from hullplanner_app.core.document import results
        from hullplanner_app.ui.panels.meshing_panel import FINAL

        panel = self.window.meshing_panel
        self._click("meshing", panel, "Mesh")
        if not panel.running:
            self._check("mesh")
            raise SelfTestFailed("mesh: the meshing worker did not start")
        self._wait("mesh", lambda: not panel.running, STEP_TIMEOUT_S["mesh"])
        project = self.window.project
        if FINAL not in project.meshes:
            raise SelfTestFailed(f"mesh: no final mesh ({panel.status.text().rstrip('.')})")
        final = results.meshing_report(project)["final"]
        if final["pieces"] != 1 or not final["watertight"]:
            raise SelfTestFailed(f"mesh: the final mesh is {final['pieces']} piece(s) and "
                                 f"{'' if final['watertight'] else 'not '}watertight (expected one closed mesh)")
        return f"one closed mesh, {final['triangles']:,} triangles"

    def plan(self) -> str:
        panel = self.window.planner_panel
        panel.set_rule("coverage")
        panel.set_stop("views", PLAN_VIEWS)
        self._click("planner", panel, "Plan")
        if not panel.running:
            self._check("plan")
            raise SelfTestFailed("plan: the planning worker did not start")
        self._wait("plan", lambda: not panel.running, STEP_TIMEOUT_S["plan"])
        mission = panel.mission()
        if mission is None or not mission.stations:
            raise SelfTestFailed(f"plan: no mission ({panel.status.text().rstrip('.')})")
        if panel.table.rowCount() != len(mission.stations):
            raise SelfTestFailed(f"plan: the waypoint table shows {panel.table.rowCount()} rows for "
                                 f"{len(mission.stations)} stations")
        f = panel.figures()
        return (f"{f['views']} stations, {f['path_length_m']:.1f} m, {f['mission_time_s']:.0f} s, "
                f"coverage {f['coverage_pct']} %")

    def draw(self) -> str:
        """Render the view with and without its actors: OpenGL must have drawn the mesh and the plan."""
        import numpy as np

        plotter = self.window.viewport.plotter
        actors = [a for a in plotter.renderer.GetActors()]
        if not actors:
            raise SelfTestFailed("draw the 3-D view: the view holds nothing to draw")

        def picture() -> np.ndarray:
            plotter.render_window.Render()  # now: QtInteractor.render() only schedules a repaint
            return np.asarray(plotter.screenshot(return_img=True))[..., :3].astype(np.int16)

        scene = picture()
        shown = [a.GetVisibility() for a in actors]
        for a in actors:
            a.SetVisibility(False)
        try:
            empty = picture()
        finally:
            for a, v in zip(actors, shown):
                a.SetVisibility(v)
            plotter.render_window.Render()
        if scene.size == 0 or scene.shape != empty.shape:
            raise SelfTestFailed("draw the 3-D view: the view gave no picture")
        drawn = float(np.mean(np.abs(scene - empty).max(axis=-1) > 12))
        if drawn < 0.02:
            raise SelfTestFailed(f"draw the 3-D view: only {100 * drawn:.1f} % of the picture shows the survey "
                                 "(OpenGL drew nothing)")
        return f"{scene.shape[1]} x {scene.shape[0]} px, {100 * drawn:.0f} % of it the survey and plan"

    def export(self) -> str:
        path = self.folder / "mission.json"
        figures = self.window.planner_panel.export_to(path, "hauv", wait=True)
        self._check("export the HAUV mission")
        if figures is None or not path.is_file():
            raise SelfTestFailed("export the HAUV mission: no file was written")
        with open(path, encoding="utf-8") as handle:
            json.load(handle)
        return f"{figures['waypoints']} waypoints"
