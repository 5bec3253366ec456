"""The desktop integration files that packaging/ ships: a menu entry that desktops
accept and an icon at the size it promises. (The bundle itself is built and
self-tested by `make package`; tests/ui/test_selftest.py runs the self-test.)"""

from __future__ import annotations

import configparser
import struct
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_desktop_entry_starts_the_bundle_with_its_icon():
    entry = configparser.ConfigParser(interpolation=None, strict=True)
    entry.optionxform = str  # keys are case-sensitive in desktop entries
    entry.read(ROOT / "packaging" / "hullplanner.desktop", encoding="utf-8")
    d = entry["Desktop Entry"]
    assert d["Type"] == "Application" and d["Name"] == "HullPlanner"
    assert d["Exec"].split()[0].endswith("/hullplanner") and d["Exec"].split()[1:] == ["%f"]
    assert d["Icon"] == "hullplanner" and d["Terminal"] == "false"
    assert all(c for c in d["Categories"].split(";")[:-1]) and d["Categories"].endswith(";")


def test_icon_png_is_256_px_and_the_svg_is_plain_svg_tiny():
    png = (ROOT / "resources" / "icons" / "hullplanner.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])
    assert (width, height) == (256, 256)
    svg = (ROOT / "resources" / "icons" / "hullplanner.svg").read_text(encoding="utf-8")
    assert 'viewBox="0 0 256 256"' in svg and "clipPath" not in svg  # Qt's SVG Tiny renderer draws all of it
