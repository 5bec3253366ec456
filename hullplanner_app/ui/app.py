"""Start the GUI: ``hullplanner [FILE]``."""

from __future__ import annotations

import argparse
import sys


def run_gui(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="hullplanner", description="Open the HullPlanner GUI.")
    parser.add_argument("file", nargs="?", help="a project, survey (survey.json), point cloud or mesh to open")
    args = parser.parse_args(argv)

    from PySide6 import QtWidgets

    from hullplanner_app.ui.main_window import MainWindow

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    app.setApplicationName("HullPlanner")
    app.setOrganizationName("HullPlanner")
    window = MainWindow()
    window.show()
    if args.file:
        window.open_path(args.file)
    return app.exec()
