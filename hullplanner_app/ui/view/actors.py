"""Cheap actors for one-colour layers (the plan's glyphs, markers and lines).

pyvista's ``add_mesh`` costs about 10 ms of Python on the GUI thread per call (its
argument checks, theme look-ups, scalar handling, a render request); the plan drew 8
to 11 layers with it at every refresh of the view (benchmarks/bench_gui.py, the
cProfile in its ``--where`` notes). A layer of one colour needs none of that: a
vtkPolyDataMapper and a vtkActor with the same properties add_mesh would set (colour,
opacity, point size, points as spheres, line width, lighting), added without a render.
"""

from __future__ import annotations

import pyvista as pv
from vtkmodules.vtkRenderingCore import vtkPolyDataMapper


def plain_actor(plotter, poly: pv.PolyData, color, opacity: float = 1.0, point_size: float | None = None,
                spheres: bool = False, line_width: float | None = None, lighting: bool = True) -> pv.Actor:
    """``poly`` drawn in one ``color`` as a new actor in ``plotter`` (not pickable, camera
    and frame left alone): what ``add_mesh(poly, color=..., reset_camera=False,
    pickable=False, ...)`` draws, for a fraction of its cost."""
    mapper = vtkPolyDataMapper()
    mapper.SetInputData(poly)
    mapper.ScalarVisibilityOff()
    actor = pv.Actor(mapper=mapper)
    prop = actor.GetProperty()
    prop.SetColor(pv.Color(color).float_rgb)
    prop.SetOpacity(opacity)
    prop.SetInterpolationToFlat()  # add_mesh's default (no smooth shading)
    if point_size is not None:
        prop.SetPointSize(point_size)
    if spheres:
        prop.SetRenderPointsAsSpheres(True)
    if line_width is not None:
        prop.SetLineWidth(line_width)
    if not lighting:
        prop.LightingOff()
    plotter.add_actor(actor, reset_camera=False, pickable=False, render=False)
    return actor
