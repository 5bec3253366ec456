"""The 3-D view's camera in ship terms: the standard views, and the box that frames
everything shown.

The hull frame (core/survey/site.py, docs/method.md): +y is the bow (forward), z is up, so
in a right-handed frame +x is starboard. A view is named by where the camera looks from:
"port" looks at the port side from off the port beam, "bow" at the bow from ahead.
"""

from __future__ import annotations

import numpy as np

# the axes widget's labels: x, y, z of the hull frame
AXIS_LABELS = ("Stbd", "Bow", "Up")

# name: (menu text, key, direction from the focal point to the camera, the screen's up, tip)
# Keys as Blender and CloudCompare have them (1 front, 3 side, 7 top, Ctrl for the
# opposite side); the numeric keypad's keys match them too (Qt tries a keypad key
# without its keypad modifier when no shortcut has it).
VIEWS = {
    "top": ("&Top", "7", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), "from above, bow up the screen"),
    "bottom": ("Botto&m", "Ctrl+7", (0.0, 0.0, -1.0), (0.0, 1.0, 0.0), "from below (the keel), bow up the screen"),
    "port": ("&Port", "Ctrl+3", (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0), "from off the port beam, bow to the left"),
    "starboard": ("&Starboard", "3", (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), "from off the starboard beam, bow to the right"),
    "bow": ("Bo&w", "1", (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), "from ahead, at the bow"),
    "stern": ("Ster&n", "Ctrl+1", (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), "from astern, at the stern"),
}
# Reset View: from aft, below and to port (a hovering vehicle's look at the hull)
RESET_DIRECTION = (-1.0, -1.1, -0.6)
ORTHO_KEY = "5"


def robust_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 2nd to 98th percentile box of ``points`` (N, 3): far-off noise does not shrink the hull."""
    lo, hi = np.percentile(np.asarray(points), [2, 98], axis=0)
    return lo, hi


def framing_box(actors: dict, skip: set, focus_box: tuple | None) -> tuple[np.ndarray, np.ndarray] | None:
    """The box around every visible 3-D actor in ``actors`` (name: vtkProp) whose name is
    not in ``skip`` (the cloud, framed by ``focus_box`` instead), joined with ``focus_box``;
    None when nothing is shown."""
    boxes = [] if focus_box is None else [(np.asarray(focus_box[0], float), np.asarray(focus_box[1], float))]
    for name, actor in actors.items():
        if name in skip or not hasattr(actor, "GetBounds") or not actor.GetVisibility():
            continue
        b = np.asarray(actor.GetBounds() or (), float)
        if len(b) != 6 or not np.all(np.isfinite(b)) or np.any(b[1::2] < b[::2]):
            continue  # an empty actor (VTK gives inverted bounds) or a 2-D one
        boxes.append((b[::2], b[1::2]))
    if not boxes:
        return None
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    return lo, hi


def place_camera(plotter, box: tuple, direction, viewup) -> None:
    """Look at ``box`` from ``direction`` with ``viewup`` up on screen, framing it whole
    (perspective or orthographic, whichever the camera has)."""
    lo, hi = (np.asarray(v, float) for v in box)
    centre = (lo + hi) / 2
    size = max(float(np.max(hi - lo)), 1e-3)
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    plotter.camera_position = [tuple(centre + size * d), tuple(centre), tuple(viewup)]
    # VTK's ResetCamera keeps the direction and sets the distance and the parallel scale
    plotter.reset_camera(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]))
    plotter.reset_camera_clipping_range()
