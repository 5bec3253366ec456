"""Render resources/icons/hullplanner.svg to the 256 px PNG next to it, with Qt's SVG renderer.

    python packaging/render_icon.py

Run it after editing the SVG and commit both. Qt's renderer (SVG Tiny 1.2) is the one
the window uses, so the PNG looks like the icon Qt would draw.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ICONS = Path(__file__).resolve().parents[1] / "resources" / "icons"
SIZE_PX = 256


def main() -> int:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # no window: painting into an image needs no display
    from PySide6 import QtCore, QtGui, QtSvg

    app = QtGui.QGuiApplication.instance() or QtGui.QGuiApplication([])  # noqa: F841 (fonts need an application)
    renderer = QtSvg.QSvgRenderer(str(ICONS / "hullplanner.svg"))
    if not renderer.isValid():
        print(f"{ICONS / 'hullplanner.svg'}: is not an SVG Qt can draw.", file=sys.stderr)
        return 2
    image = QtGui.QImage(SIZE_PX, SIZE_PX, QtGui.QImage.Format_ARGB32)
    image.fill(QtCore.Qt.transparent)
    painter = QtGui.QPainter(image)
    painter.setRenderHint(QtGui.QPainter.Antialiasing)
    renderer.render(painter)
    painter.end()
    if not image.save(str(ICONS / "hullplanner.png")):
        print(f"{ICONS / 'hullplanner.png'}: cannot be written.", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
