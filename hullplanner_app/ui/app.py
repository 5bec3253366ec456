"""Start the GUI: ``hullplanner [FILE]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def icon_path() -> Path:
    """The application icon, in the source tree or inside the bundle (sys._MEIPASS)."""
    root = Path(getattr(sys, "_MEIPASS", Path(__file__).resolve().parents[2]))
    return root / "resources" / "icons" / "hullplanner.png"


def run_gui(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="hullplanner", description="Open the HullPlanner GUI.")
    parser.add_argument("file", nargs="?", help="a project, survey (survey.json), point cloud or mesh to open")
    parser.add_argument("--screenshot", metavar="PNG",
                        help="open FILE, save a picture of the whole window to PNG and quit (exit 2 if FILE is bad)")
    parser.add_argument("--self-test", action="store_true",
                        help="open the window off-screen, mesh and plan the bundled sample survey through the panels, "
                             "print the seconds per step and exit 0 (1 with one sentence on failure)")
    args = parser.parse_args(argv)
    if args.self_test:
        if args.file or args.screenshot:
            parser.error("--self-test takes no FILE and no --screenshot")
        from hullplanner_app.ui.selftest import main as self_test

        return self_test()
    if args.screenshot:  # before the window opens: say at once why the picture could not be written
        from hullplanner_app.core.base.atomic import check_writable
        from hullplanner_app.core.base.errors import InputError

        try:
            check_writable(args.screenshot)
        except InputError as exc:
            print(str(exc), file=sys.stderr)
            return 2

    from PySide6 import QtCore, QtGui, QtWidgets

    from hullplanner_app.ui.jobs import POOL
    from hullplanner_app.ui.main_window import MainWindow

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    app.setApplicationName("HullPlanner")
    app.setOrganizationName("HullPlanner")
    app.setWindowIcon(QtGui.QIcon(str(icon_path())))
    app.setDesktopFileName("hullplanner")  # packaging/hullplanner.desktop: the desktop shows its icon and name
    window = MainWindow()
    window.show()
    recovered = False if args.screenshot else window.offer_recovery()
    if args.file and not recovered:
        window.open_path(args.file)
    if args.screenshot:
        window.quiet = True  # errors go to stderr: nobody is there to close a message box
        result = {"code": 0}

        def shoot():
            if window.busy:
                QtCore.QTimer.singleShot(100, shoot)
                return
            app.processEvents()
            window.flush_view()
            window.viewport.plotter.render_now()
            if window.last_error or not window.grab().save(args.screenshot):
                result["code"] = 2
                if not window.last_error:
                    print(f"{args.screenshot}: cannot be written (not a picture format Qt knows).", file=sys.stderr)
            window.project.dirty = False
            window.close()
            app.quit()

        QtCore.QTimer.singleShot(300, shoot)
        app.exec()
        POOL.drop()
        return result["code"]
    code = app.exec()
    POOL.drop()  # the spare worker process ends with the window, not at the interpreter's exit
    return code
