"""The 3-D view: a pyvistaqt interactor that shows clouds and meshes by name."""

from __future__ import annotations

import numpy as np
import pyvista as pv
from pyvistaqt import QtInteractor
from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh
from hullplanner_app.ui.view.picking import ViewPicker
from hullplanner_app.ui.view.camera import AXIS_LABELS, RESET_DIRECTION, VIEWS, framing_box, place_camera, robust_box


# add_mesh's shading for a mesh_to_polydata mesh: smooth by the normals it carries
REMOVED = "removed points"  # the layer of the points the cleaning removed
REMOVED_COLOUR = "#e0703c"


def component_points_layer(name: str) -> str:
    """The look (Viewport.styles) that shows or hides component ``name``'s points in the
    cloud layer (the Components panel's tick boxes)."""
    return f"points: {name}"
SMOOTH = {"smooth_shading": False, "interpolation": "phong"}


def mesh_to_polydata(mesh: TriangleMesh) -> pv.PolyData:
    """The mesh as VTK data, with its vertex normals as the active normals: drawn with
    ``SMOOTH`` it is smooth-shaded without pyvista's normals filter, which ran on the GUI
    thread at every upload and again at every render after a recolour."""
    faces = np.hstack([np.full((len(mesh.faces), 1), 3, np.int64), mesh.faces]).ravel()
    poly = pv.PolyData(mesh.vertices, faces)
    if len(mesh.faces):
        poly.point_data["Normals"] = mesh.vertex_normals()
        poly.point_data.active_normals_name = "Normals"
    return poly


def _same(a, b) -> bool:
    """Equal inputs of a layer: the same object, or arrays equal by value (a kept mask
    edited in place is compared with the copy shown)."""
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape \
            and a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def _bar_format(scalars: np.ndarray, clim) -> str:
    """The cloud's colour bar's number format: a depth range of metres shows tenths."""
    if scalars.ndim == 2 or not len(scalars):
        return ""
    span = (clim[1] - clim[0]) if clim is not None else float(np.ptp(scalars))
    return "%.0f" if span >= 20 else "%.1f" if span >= 2 else "%.2f"


class Interactor(QtInteractor):
    """A QtInteractor whose ``render()`` asks for one paint: every call in one turn of the
    event loop (pyvista's add_mesh renders, each panel's draw renders, the window renders)
    makes one frame, rendered by the widget's paintGL. pyvistaqt's own ``render()``
    rendered the scene and then its paintGL rendered it again (two frames for one, each
    0.05-0.3 s with software OpenGL). No auto_update timer either: pyvistaqt's default
    re-renders the scene five times a second even when nothing changed, which kept the GUI
    thread busy most of the time (benchmarks/bench_gui.py)."""

    _held = 0  # hold_frames() calls not yet released (class defaults: pyvista renders during __init__)
    _frame_wanted = False  # render() asked while held
    _paint_asked = False  # a paint is asked for the next turn

    def __init__(self, parent=None, **kwargs):
        super().__init__(parent, auto_update=False, **kwargs)

    def render(self) -> None:
        if getattr(self, "_closed", False) or not hasattr(self, "renderers"):
            return None
        if self._held:
            self._frame_wanted = True
            return None
        self.renderers.on_plotter_render()  # what BasePlotter.render does before its frame
        hook = getattr(self, "before_render", None)
        if hook is not None:
            hook()
        self._rendered = True
        # the paint is asked for on the next turn of the event loop, not this one: Qt
        # delivers posted events (the paint) before timers, so an update() here would
        # paint right after the work of this turn and the two would make one stall
        if not self._paint_asked:
            self._paint_asked = True
            QtCore.QTimer.singleShot(0, self, self._ask_paint)
        return None

    def _ask_paint(self) -> None:
        self._paint_asked = False
        if self._held:  # a refresh began meanwhile: its end asks again
            self._frame_wanted = True
            return
        if not getattr(self, "_closed", False):
            hook = getattr(self, "before_render", None)
            if hook is not None:  # the styles onto layers added since render() was called
                hook()
            self.update()  # Qt joins every update into one paintGL, which renders

    def hold_frames(self) -> None:
        """Until release_frames: render() only notes that a frame is wanted (a refresh
        done over several turns of the event loop draws one frame, at its end)."""
        self._held += 1

    def release_frames(self) -> None:
        self._held = max(0, self._held - 1)
        if not self._held and self._frame_wanted:
            self._frame_wanted = False
            self.render()

    def render_now(self) -> None:
        """Render at once (before a screenshot or a read of the rendered scene)."""
        return QtInteractor.render(self)


class Viewport(QtWidgets.QWidget):
    """Layers by name ('cloud', 'ground truth', mesh names), each with its colour bar if it
    has one (``bars``: the cloud's on the right, the variance's on the left).
    ``styles`` (the layer list's, name: {"visible", "opacity"}) apply to every layer of that
    name before each frame, whoever drew it, and outlive its redraws."""

    layers_changed = QtCore.Signal()  # the layer names changed (seen before a frame)
    styles_changed = QtCore.Signal()  # a layer was shown, hidden or faded (set_style)

    def __init__(self, parent=None):
        super().__init__(parent)
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        # no multisampling: with a software OpenGL (Mesa's llvmpipe: Xvfb, remote desktops, VMs)
        # 4x MSAA made every frame 3-4x slower (a 43k-triangle recolour 0.37 s against 0.10 s);
        # a GPU gets FXAA instead once the window shows which renderer it has (_choose_for_renderer)
        self.plotter = Interactor(self, multi_samples=0)
        self.renderer_name = ""
        layout.addWidget(self.plotter)
        self.plotter.set_background("#1d2430", top="#3b4a5e")
        self.plotter.add_axes(xlabel=AXIS_LABELS[0], ylabel=AXIS_LABELS[1], zlabel=AXIS_LABELS[2])
        self.actors: dict[str, object] = {}
        self.meshes: dict[str, TriangleMesh] = {}  # the mesh each show_mesh layer draws (for what a pick hit)
        self._shown: dict[str, tuple] = {}
        self._shown_cloud: tuple | None = None  # what the cloud layer shows (show_cloud)
        self._cloud_poly = None  # the dataset the cloud layer's actor draws
        self._cloud_fmt = ""  # its colour bar's number format
        self._shown_removed: tuple | None = None  # what the removed points' layer shows (show_removed)
        self._plan_drawn: tuple | None = None  # what the plan's layers show (plan_layers.draw_plan)
        self.bars: dict[str, str] = {}  # layer -> the title of its colour bar in the view
        self.point_budget: int | None = None  # most points drawn (None: all); see SOFTWARE_POINT_BUDGET
        self.point_budget_default = True  # False once the operator chose (View > Draw Every Point)
        self.drawn_points = 0  # points the cloud layer draws now
        self.cloud_index: np.ndarray | None = None  # the whole cloud's index of each drawn point (None: all drawn)
        self._rank: np.ndarray | None = None
        self._rank_of: np.ndarray | None = None
        self.point_size = 2.0
        self.view_name = "reset"  # the camera's last standard view (reset_camera)
        self.styles: dict[str, dict] = {}
        self._styled: dict[str, tuple] = {}  # name: (actor, its own opacity, hidden by its style)
        self._layer_names: tuple = ()
        self.plotter.before_render = self.apply_styles
        self._focus_box: tuple | None = None  # (key of the focus points, their robust box)
        self.picker = ViewPicker(self)  # what is under a pixel (ui/view/picking.py), its caches kept

    SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "software rasterizer", "swr")
    # Points drawn at most with a software renderer: a frame of 278k points took 0.14 s and
    # of 1.3 M points 0.69 s with llvmpipe on 2 busy cores, 40k points 0.05 s; every
    # frame holds the GUI thread. Past the budget an even, fixed share of the shown points
    # is drawn (the same points after every edit); a GPU draws them all.
    SOFTWARE_POINT_BUDGET = 100_000

    def showEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        super().showEvent(event)
        if not self.renderer_name:
            self._choose_for_renderer()

    @property
    def software(self) -> bool:
        return any(word in self.renderer_name.lower() for word in self.SOFTWARE_RENDERERS)

    def _choose_for_renderer(self) -> None:
        """FXAA and every point on a GPU; on a software renderer, where every frame's cost is
        the CPU's, no smoothing and at most SOFTWARE_POINT_BUDGET points."""
        lines = self.plotter.ren_win.ReportCapabilities().splitlines()
        name = next((line.split(":", 1)[1].strip() for line in lines if "renderer string" in line), "unknown")
        self.renderer_name = name
        if self.software:
            if self.point_budget_default:
                self.point_budget = self.SOFTWARE_POINT_BUDGET
        else:
            self.plotter.enable_anti_aliasing("fxaa")

    def drawn_mask(self, cloud: PointCloud, mask: np.ndarray | None) -> np.ndarray | None:
        """The points to draw of those in ``mask``: all of them within the point budget,
        else an even share of them by a fixed random rank per point (so an edit shows
        the same points again, less the removed ones)."""
        if self.point_budget is None:
            return mask
        n = len(cloud.points)
        shown = n if mask is None else int(np.count_nonzero(mask))
        if shown <= self.point_budget:
            return mask
        if self._rank_of is not cloud.points:
            self._rank = np.random.default_rng(0).permutation(n).astype(np.uint32)
            self._rank_of = cloud.points
        below = self._rank < self.point_budget * n / shown
        return below if mask is None else below & mask

    def remove(self, name: str) -> None:
        actor = self.actors.pop(name, None)
        self._shown.pop(name, None)
        self.meshes.pop(name, None)
        if name == REMOVED:
            self._shown_removed = None
        if name == "cloud":
            self._shown_cloud = None
            self.drawn_points = 0
            self.cloud_index = None
        title = self.bars.pop(name, None)
        if title is not None and title in self.plotter.scalar_bars:
            self.plotter.remove_scalar_bar(title, render=False)
        if actor is not None:
            self.plotter.remove_actor(actor, reset_camera=False, render=False)

    def show_cloud(self, cloud: PointCloud, mask: np.ndarray | None, scalars: np.ndarray, title: str,
                   cmap: str = "viridis", clim: tuple[float, float] | None = None, categories: bool = False) -> None:
        """Draw the points (those in ``mask``) coloured by ``scalars`` with a colour bar.
        The same points and colours again are free: nothing is uploaded or rendered (a
        panel's refresh after a mesh or a plan leaves the cloud as it was)."""
        inputs = (cloud.points, None if mask is None else mask.copy(), scalars, title, cmap, clim,
                  categories, self.point_size, self.point_budget)
        shown = self._shown_cloud
        if shown is not None and "cloud" in self.actors and all(_same(a, b) for a, b in zip(inputs, shown)):
            return
        # the same colouring of other points (an edit of the kept points): the new points into
        # the actor drawn now, which keeps its colour map and colour bar (no new actor, no
        # new bar's text to lay out), with the range of the points kept now; a colouring
        # that lets pyvista pick the range or the categories is drawn anew
        fmt = _bar_format(scalars, clim)
        same_look = (shown is not None and "cloud" in self.actors and (clim is not None or scalars.ndim == 2)
                     and not categories and all(_same(inputs[i], shown[i]) for i in (3, 4, 6, 7, 8))
                     and (shown[5] is None) == (clim is None) and fmt == self._cloud_fmt
                     and getattr(shown[2], "ndim", None) == scalars.ndim and shown[2].dtype == scalars.dtype)
        if not same_look:
            self.remove("cloud")
        self._shown_cloud = inputs
        mask = self.drawn_mask(cloud, mask)
        points = cloud.points if mask is None else cloud.points[mask]
        values = scalars if mask is None else scalars[mask]
        self.drawn_points = len(points)
        self.cloud_index = None if mask is None else np.flatnonzero(mask)
        if len(points) == 0:
            self.remove("cloud")
            self._shown_cloud = inputs
            self.drawn_points, self.cloud_index = 0, None
            self.plotter.render()
            return
        poly = pv.PolyData(points)
        poly[title] = values
        if same_look:  # into the dataset the actor's pipeline reads (its array by name stays)
            self._cloud_poly.ShallowCopy(poly)
            if clim is not None:
                mapper = self.actors["cloud"].GetMapper()
                mapper.SetScalarRange(*clim)
                mapper.GetLookupTable().SetRange(*clim)  # (the colour bar's labels follow its table)
            self.plotter.render()
            return
        self._cloud_poly, self._cloud_fmt = poly, fmt
        if values.ndim == 2:  # colours per point (components): no colour bar
            self.actors["cloud"] = self.plotter.add_mesh(poly, scalars=title, rgb=True, point_size=self.point_size,
                                                         render_points_as_spheres=False, reset_camera=False)
            self.plotter.render()
            return
        self.actors["cloud"] = self.plotter.add_mesh(
            poly, scalars=title, cmap=cmap, clim=clim, point_size=self.point_size, render_points_as_spheres=False,
            show_scalar_bar=True, categories=categories, reset_camera=False,
            scalar_bar_args={"title": title, "vertical": True, "position_x": 0.88, "position_y": 0.1,
                             "height": 0.7, "width": 0.06, "fmt": fmt, "color": "white"})
        self.bars["cloud"] = title
        self.plotter.render()

    def show_removed(self, cloud: PointCloud, removed: np.ndarray) -> None:
        """The points the cleaning removed (``removed``, a mask), in one colour, as the layer
        REMOVED (hidden until shown, DEFAULT_STYLES): beside the kept points they show what a
        filter or a crop took away. The same points again are free."""
        inputs = (cloud.points, removed.copy(), self.point_size, self.point_budget)
        shown = self._shown_removed
        if shown is not None and REMOVED in self.actors and all(_same(a, b) for a, b in zip(inputs, shown)):
            return
        self.remove(REMOVED)
        self._shown_removed = inputs
        if not removed.any():
            return
        mask = self.drawn_mask(cloud, removed)
        self.actors[REMOVED] = self.plotter.add_mesh(pv.PolyData(cloud.points[mask]), color=REMOVED_COLOUR,
                                                     point_size=self.point_size, render_points_as_spheres=False,
                                                     reset_camera=False)
        self.plotter.render()

    def show_mesh(self, name: str, mesh: TriangleMesh, color="#c9ced6", opacity: float = 1.0,
                  vertex_rgb: np.ndarray | None = None) -> bool:
        """Draw a mesh under ``name``; drawing the same mesh with the same style again is
        free. True when it was uploaded."""
        key = (id(mesh), color, opacity, None if vertex_rgb is None else vertex_rgb.tobytes().__hash__())
        if self._shown.get(name) == key and name in self.actors:
            return False
        self.remove(name)
        poly = mesh_to_polydata(mesh)
        if vertex_rgb is not None:
            poly["rgb"] = vertex_rgb
            actor = self.plotter.add_mesh(poly, scalars="rgb", rgb=True, opacity=opacity, reset_camera=False,
                                          name=name, **SMOOTH)
        else:
            actor = self.plotter.add_mesh(poly, color=color, opacity=opacity, reset_camera=False, name=name, **SMOOTH)
        self.actors[name] = actor
        self.meshes[name] = mesh
        self._shown[name] = key
        self.plotter.render()
        return True

    def add_actor(self, name: str, actor) -> None:
        """Keep an actor made with ``self.plotter`` (the plan's glyphs, labels) as
        layer ``name``, so ``remove`` and ``clear`` treat it like the others."""
        self.remove(name)
        self.actors[name] = actor

    def mesh_layers(self) -> list[str]:
        return [n for n in self.actors if n in self._shown]

    def set_visible(self, name: str, visible: bool) -> None:
        actor = self.actors.get(name)
        if actor is not None:
            actor.SetVisibility(visible)
            self.plotter.render()

    # layers that start hidden until the operator shows them (the Layers list, the Cleaning panel)
    DEFAULT_STYLES = {REMOVED: {"visible": False, "opacity": 1.0}}

    def style_of(self, name: str) -> dict:
        """Layer ``name``'s look: the operator's, else its default (shown, fully opaque)."""
        return self.styles.get(name) or self.DEFAULT_STYLES.get(name) or {"visible": True, "opacity": 1.0}

    def set_style(self, name: str, visible: bool | None = None, opacity: float | None = None) -> None:
        """Show or hide layer ``name`` and scale its own opacity (0..1), now and after every redraw."""
        style = dict(self.style_of(name))
        if visible is not None:
            style["visible"] = bool(visible)
        if opacity is not None:
            style["opacity"] = min(max(float(opacity), 0.0), 1.0)
        self.styles[name] = style
        self.plotter.render()
        self.styles_changed.emit()

    def apply_styles(self) -> None:
        """The styles onto the layers drawn now (cheap: only what differs is set)."""
        for name, actor in self.actors.items():
            known = self._styled.get(name)
            if known is None or known[0] is not actor:
                prop = actor.GetProperty() if hasattr(actor, "GetProperty") else None
                known = (actor, 1.0 if prop is None else prop.GetOpacity(), False)
            actor_, base, hidden = known
            style = self.style_of(name)
            if not style.get("visible", True):
                if actor.GetVisibility():
                    actor.SetVisibility(False)
                hidden = True
            elif hidden:
                actor.SetVisibility(True)
                hidden = False
            if hasattr(actor, "GetProperty"):
                opacity = base * style.get("opacity", 1.0)
                if abs(actor.GetProperty().GetOpacity() - opacity) > 1e-6:
                    actor.GetProperty().SetOpacity(opacity)
            self._styled[name] = (actor, base, hidden)
        for name, title in self.bars.items():  # a layer's colour bar is shown with it
            bar = self.plotter.scalar_bars[title] if title in self.plotter.scalar_bars else None
            shown = self.style_of(name).get("visible", True)
            if bar is not None and bar.GetVisibility() != shown:
                bar.SetVisibility(shown)
        for name in set(self._styled) - set(self.actors):
            del self._styled[name]
        names = tuple(self.actors)
        if names != self._layer_names:
            self._layer_names = names
            self.layers_changed.emit()

    def has_layer(self, name: str) -> bool:
        return name in self.actors

    def clear(self) -> None:
        for name in list(self.actors):
            self.remove(name)
        for title in list(self.plotter.scalar_bars.keys()):
            self.plotter.remove_scalar_bar(title, render=False)
        self.plotter.render()

    def reset_camera(self, focus: np.ndarray | None = None, view: str | None = None) -> None:
        """Frame everything shown (the cloud by its ``focus`` points (N, 3), their 2nd to
        98th percentile box, so far-off noise does not shrink the hull; every other visible
        layer whole: meshes, the plan's stations and sectors), looking from aft, below and
        to port, or from the standard ``view`` (camera.VIEWS)."""
        box = self.framing_box(focus)
        if box is None:
            return
        direction, viewup = (RESET_DIRECTION, (0.0, 0.0, 1.0)) if view is None else VIEWS[view][2:4]
        place_camera(self.plotter, box, direction, viewup)
        self.view_name = view or "reset"
        self.plotter.render()

    def framing_box(self, focus: np.ndarray | None = None):
        """(lo, hi) around what the view shows, or None when it shows nothing. The removed
        points (mostly noise, far out) are shown where they lie but never framed."""
        self.apply_styles()  # the layers' visibility as the next frame has it
        focus_box = None
        cloud = self.actors.get("cloud")
        if cloud is not None and not cloud.GetVisibility():
            focus = None  # a hidden cloud is not framed (the layer list hid it)
        if focus is not None and len(focus):
            key = (focus.shape, focus[:: max(len(focus) // 64, 1)].tobytes())
            if self._focus_box is None or self._focus_box[0] != key:
                self._focus_box = (key, robust_box(focus))
            focus_box = self._focus_box[1]
        return framing_box(self.actors, {"cloud", REMOVED} if focus_box is not None else {REMOVED}, focus_box)

    @property
    def orthographic(self) -> bool:
        return bool(self.plotter.camera.GetParallelProjection())

    def set_orthographic(self, on: bool) -> None:
        """Orthographic (parallel) projection, or perspective; the same part of the scene stays framed."""
        if on == self.orthographic:
            return
        if on:
            self.plotter.enable_parallel_projection()  # sets the parallel scale from the view angle and distance
        else:
            self.plotter.disable_parallel_projection()
        self.plotter.render()

    def screenshot(self, path: str) -> None:
        self.plotter.render_now()
        self.plotter.screenshot(path)

    def close(self) -> bool:
        self.plotter.close()
        return super().close()
