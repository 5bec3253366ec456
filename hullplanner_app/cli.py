"""`hullplanner <command>`: every core step, headless and scriptable.

Every command takes ``--json`` and then prints one JSON object on stdout. Bad
input exits with status 2 and one plain sentence on stderr naming the file and
the problem. ``hullplanner [FILE]`` with no command opens the GUI.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import traceback
from pathlib import Path

from hullplanner_app import __version__
from hullplanner_app.core.base.atomic import check_writable, make_folder
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.io.import_transform import UNITS

COMMANDS = ("simulate", "info", "clean", "mesh", "uncertainty", "plan", "edit-plan", "evaluate", "tour", "tsp",
            "export", "export-cloud", "export-mesh", "models", "import")



class Default:
    """An option's default where the setting lives: a core dataclass's field or a core
    function's parameter (``"module:Class.field"``), never a second copy here. It is
    read, importing that module, only when a command runs or its --help is shown, so
    building the parser stays light (open3d alone takes seconds to import)."""

    def __init__(self, where: str):
        self.where = where

    def value(self):
        import dataclasses
        import importlib
        import inspect

        module, _, name = self.where.partition(":")
        owner, _, attr = name.rpartition(".")
        obj = getattr(importlib.import_module(module), owner)
        if dataclasses.is_dataclass(obj):
            field = {f.name: f for f in dataclasses.fields(obj)}[attr]
            return field.default if field.default is not dataclasses.MISSING else field.default_factory()
        return inspect.signature(obj).parameters[attr].default

    def __str__(self) -> str:
        value = self.value()
        return f"{value:g}" if isinstance(value, float) else str(value)


def _resolve_defaults(args: argparse.Namespace) -> argparse.Namespace:
    for name, value in vars(args).items():
        if isinstance(value, Default):
            setattr(args, name, value.value())
    return args

def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hullplanner", description=(
        "Plan sonar inspections of ship hulls. With no command, opens the GUI "
        "(optionally on a project, survey, cloud or mesh file)."))
    parser.add_argument("--version", action="version", version=f"hullplanner {__version__}")
    sub = parser.add_subparsers(dest="command")

    sim = sub.add_parser("simulate", help="simulate a sonar survey of a parametric stern or of any mesh")
    src = sim.add_mutually_exclusive_group(required=True)
    src.add_argument("--preset", choices=["nantucket", "curtiss"], help="a built-in stern at a published scale")
    src.add_argument("--mesh", type=Path, help="survey this triangle mesh (PLY, OBJ, STL, OFF)")
    src.add_argument("--model", choices=list(_model_names()),
                     help="a stern shaped like a CAD model (open hull, cut forward; see `hullplanner models`), "
                          "surveyed in the app's frame and in metres")
    sim.add_argument("--units", default="m", choices=list(UNITS), help="units of --mesh (default m)")
    sim.add_argument("--scale", type=float, default=1.0, help="multiply the mesh's coordinates by this")
    sim.add_argument("--seed", type=int, default=0, help="random seed; the same seed gives the same files")
    sim.add_argument("--out", type=Path, required=True, help="folder to write the survey into")
    sim.add_argument("--density", type=float, default=1.0, help="frames per metre relative to the preset (default 1)")
    sim.add_argument("--blades", type=int, help="propeller blades of the preset")
    sim.add_argument("--min-intensity", type=int, default=Default("hullplanner_app.core.survey.simulator:simulate.min_intensity"),
                     help="threshold that makes points of echoes (0-255; default %(default)s)")
    sim.add_argument("--standoff", type=float, help="horizontal stand-off from the hull in metres")
    sim.add_argument("--closed-loop", action="store_true", help="fly full circuits (for a free-standing object)")
    sim.add_argument("--layout", choices=["fitted", "box"], default="fitted",
                     help="survey of --mesh/--model: fitted (default: circuits at the stand-off from the hull's "
                          "outline at each depth over the whole draft, open at the forward cut found on the mesh, "
                          "lanes across its bottom, frames spaced to cover it as densely as the Nantucket preset) "
                          "or box (circuits around the bounding box, open towards +y)")
    sim.add_argument("--no-noise", action="store_true", help="noise-free survey (geometry only)")
    sim.add_argument("--noise", action="append", default=[], metavar="NAME=VALUE",
                     help="change one noise level, e.g. range_noise_m=0.05 (repeatable; see the README's table)")
    sim.add_argument("--compress", action="store_true", help="compress the frames file (smaller, slower)")
    sim.add_argument("--json", action="store_true", help="print the figures as one JSON object")

    models = sub.add_parser("models", help="write the CAD-like test sterns as files (open hull, mm, x forward, "
                                           "rudder touching, separate blades, non-manifold)",
                            description="Write sterns shaped like public CAD models (about 5.5 x 7.4 x 2.7 m, open at "
                                        "the waterline and cut off forward, x forward, y to port, z up, z = 0 at the "
                                        "waterline) as the files a user would get: " + "; ".join(
                                            f"{name}: {spec.description} ({spec.file})"
                                            for name, spec in _model_names().items())
                                        + ". Survey one with `simulate --mesh FILE --axes x,z` (add --units mm "
                                          "for the mm file) or directly with `simulate --model NAME`.")
    models.add_argument("--out", type=Path, required=True, help="folder to write the files into")
    models.add_argument("--name", action="append", choices=list(_model_names()), help="only this model (repeatable)")
    models.add_argument("--json", action="store_true")

    clean = sub.add_parser("clean", help="remove noise: threshold, second returns, isolated points, outliers")
    clean.add_argument("cloud", type=Path, help="a point cloud, a survey (survey.json) or a project")
    clean.add_argument("-o", "--out", type=Path, required=True,
                       help="the cleaned cloud (.ply, all attributes kept) or a project (.hullproj, with the edits)")
    clean.add_argument("--min-intensity", type=int, help="remove weaker echoes (0-255)")
    clean.add_argument("--strong-intensity", type=int, help="first-return strength for the second-return filter")
    clean.add_argument("--no-second-return", action="store_true", help="skip the second-return filter")
    clean.add_argument("--radius", type=float, metavar="M", help="radius of the isolated-point filter, metres")
    clean.add_argument("--min-neighbours", type=int, help="neighbours needed within the radius (0: skip the filter)")
    clean.add_argument("--outliers", metavar="K,STD", help="statistical outlier filter: neighbours and standard deviations")
    clean.add_argument("--no-outliers", action="store_true", help="skip the statistical outlier filter")
    clean.add_argument("--no-cluster", action="store_true", help="keep points far from the main body of the hull")
    clean.add_argument("--crop-box", metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX", help="keep only points inside this box (m)")
    clean.add_argument("--frames", metavar="FIRST:LAST", help="keep only points from these survey frames")
    clean.add_argument("--no-align", action="store_true",
                       help="keep the navigation as it is (by default the passes of a dense survey are aligned to "
                            "each other to correct navigation drift)")
    clean.add_argument("--units", default="m", choices=list(UNITS))
    clean.add_argument("--json", action="store_true")

    mesh = sub.add_parser("mesh", help="mesh each component with Poisson, then one closed mesh over all")
    mesh.add_argument("cloud", type=Path, help="a cleaned point cloud or a project (its kept points and labels)")
    mesh.add_argument("-o", "--out", type=Path, required=True,
                      help="the final mesh (.ply with a component per vertex), or a project (.hullproj) that keeps "
                           "the cloud, its edits, the component meshes and the final mesh")
    mesh.add_argument("--components", default=None,
                      help="auto (automatic partition), truth (a simulated cloud's labels), or a .npy of one "
                           "component id per point (-1: none); default: the project's labels, else auto")
    mesh.add_argument("--subsample", type=float, help="fraction of points kept per component (default 0.1)")
    mesh.add_argument("--depth", type=int, help="Poisson octree depth per component")
    mesh.add_argument("--final-depth", type=int, help="Poisson octree depth of the final closed mesh")
    mesh.add_argument("--two-sided", default="", metavar="NAMES",
                      help="comma-separated components seen from one side only, duplicated to their far side")
    mesh.add_argument("--subdivide", type=float, metavar="EDGE_M", help="subdivide the final mesh to this edge length")
    mesh.add_argument("--triangles-per-point", type=float, metavar="F",
                      help="simplify the final mesh to F triangles per cleaned point, keeping it closed "
                           "(default 0.2, like the published meshes; 0 keeps every triangle)")
    mesh.add_argument("--ground-truth", type=Path, help="a true mesh (with per-face components) to score against")
    mesh.add_argument("--components-out", type=Path, help="also write each component's mesh into this folder")
    mesh.add_argument("--units", default="m", choices=list(UNITS))
    mesh.add_argument("--json", action="store_true")

    plan = sub.add_parser("plan", help="plan the inspection: roadmap of views, selection, collision-free tour, mission")
    plan.add_argument("mesh", type=Path, help="the closed mesh (e.g. from `hullplanner mesh` or `uncertainty`), or a "
                                              "project: its final mesh and its stored variance")
    plan.add_argument("--variance", type=Path,
                      help="the variance per vertex: the PLY written by `hullplanner uncertainty` or a .npy "
                           "(default: the mesh's own vertex attribute 'variance' when it has one)")
    plan.add_argument("--method", default="uncertainty", choices=["coverage", "uncertainty", "random", "cost-aware"])
    stop = plan.add_mutually_exclusive_group(required=True)
    stop.add_argument("--views", type=int, help="stop after this many views")
    stop.add_argument("--budget", type=float, metavar="SECONDS", help="stop before the mission takes longer")
    stop.add_argument("--min-gain", type=float, metavar="F", help="stop when a view adds less than this fraction")
    plan.add_argument("-o", "--out", type=Path, required=True, help="the mission file (hullplanner-mission JSON)")
    plan.add_argument("--project-out", type=Path, metavar="HULLPROJ",
                      help="with a project as input: also save the project with the plan in it to this file")
    plan.add_argument("--redundancy", type=int, default=Default("hullplanner_app.core.planning.planner:PlanSettings.redundancy"),
                      help="roadmap: views that must see each face (default %(default)s)")
    plan.add_argument("--clearance", type=float, default=Default("hullplanner_app.core.planning.planner:PlanSettings.clearance_m"),
                      metavar="M", help="distance kept from the hull (default %(default)s)")
    plan.add_argument("--range", metavar="MIN,MAX", default=None,
                      help="sonar range window, metres (default 1,4, or an imported survey's sonar in a project)")
    plan.add_argument("--scan-s", type=float, default=Default("hullplanner_app.core.planning.planner:PlanSettings.scan_s"),
                      help="hover and sweep time per view (default %(default)s)")
    plan.add_argument("--speed", type=float, default=Default("hullplanner_app.core.planning.planner:PlanSettings.speed_m_s"),
                      metavar="M_S", help="transit speed (default %(default)s)")
    plan.add_argument("--alpha", default=Default("hullplanner_app.core.planning.planner:PlanSettings.alpha"),
                      help="uncertainty rule: a face seen v times keeps exp(-v/alpha) of its value (default "
                           "%(default)s); 'fit' fits it against the GP's exact reductions (needs --cloud)")
    plan.add_argument("--cloud", type=Path, help="the GP's measured points (cloud, survey or project): for --alpha "
                                                 "fit, and the cost-aware rule's GP sighting model")
    plan.add_argument("--variance-floor", type=float, metavar="V",
                      help="uncertainty rule: variances below V count as V (default the GP's noise variance "
                           "sigma_n^2: the project's, else 0.01; 0 turns it off)")
    plan.add_argument("--seed", type=int, default=Default("hullplanner_app.core.planning.planner:PlanSettings.seed"))
    _site_options(plan)
    plan.add_argument("--units", default="m", choices=list(UNITS))
    plan.add_argument("--json", action="store_true")

    ev = sub.add_parser("evaluate", help="compare the selection rules: coverage and uncertainty reduction against "
                                         "mission time (curves as CSV and PNG)")
    ev.add_argument("mesh", type=Path, help="the closed mesh")
    ev.add_argument("cloud", type=Path, help="the cleaned cloud, a survey or a project: the GP's measured points")
    ev.add_argument("--methods", default="coverage,uncertainty,random,cost-aware,exact-gain",
                    help="comma-separated rules to compare")
    ev.add_argument("--out", type=Path, required=True, help="folder for curves.csv, reduction.png, coverage.png, "
                                                            "summary.json")
    ev.add_argument("--seeds", type=int, default=3, help="independent runs per rule (roadmap and random picks)")
    ev.add_argument("--budget", type=float, default=Default("hullplanner_app.core.planning.evaluation:EvaluationSettings.max_mission_s"),
                    metavar="SECONDS", help="mission time each rule may use (default %(default)s)")
    ev.add_argument("--checkpoints", type=int, default=Default("hullplanner_app.core.planning.evaluation:EvaluationSettings.checkpoints"),
                    help="points per curve where the GP is re-run (default %(default)s)")
    ev.add_argument("--alpha", default=Default("hullplanner_app.core.planning.evaluation:EvaluationSettings.alpha"),
                    help="uncertainty rule: a face seen v times keeps exp(-v/alpha) of its value (default "
                         "%(default)s); 'fit' fits it against the GP's exact reductions")
    ev.add_argument("--workers", type=int, help="processes (default: one per core)")
    ev.add_argument("--scheduler", metavar="ADDRESS",
                    help="run the seeds x rules on a dask.distributed cluster, e.g. tcp://host:8786 (instead of "
                         "local processes; the workers need HullPlanner installed)")
    ev.add_argument("--project-out", type=Path, metavar="PROJECT",
                    help="also keep the comparison in a project (.hullproj): CLOUD's project, or a new one "
                         "around MESH and the points; the Planner draws its curves")
    ev.add_argument("--units", default="m", choices=list(UNITS))
    ev.add_argument("--json", action="store_true")

    tour = sub.add_parser("tour", help="a closed tour over stations, with RRT detours around the hull")
    tour.add_argument("mesh", type=Path, help="the hull mesh to keep clear of")
    tour.add_argument("stations", type=Path, help=".npy or .csv of station rows x, y, z[, heading] (m)")
    tour.add_argument("-o", "--out", type=Path, help="write the tour (.json: order, legs with waypoints, times)")
    tour.add_argument("--clearance", type=float, default=Default("hullplanner_app.core.planning.tour:plan_tour_job.clearance_m"),
                      help="least distance to the mesh (m, default %(default)s)")
    tour.add_argument("--step", type=float, help="collision-check step (m, at most half the clearance)")
    tour.add_argument("--box", metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX", help="workspace box (m; default mesh + 4 m)")
    tour.add_argument("--surface-z", type=float, default=0.0, metavar="Z",
                      help="the water surface's height in the mesh's frame (m, default 0), as for plan; no "
                           "station or leg above it")
    tour.add_argument("--seafloor-z", type=float, metavar="Z",
                      help="the seafloor's height (m, default none), as for plan; no station or leg below it")
    tour.add_argument("--scan-s", type=float, default=Default("hullplanner_app.core.mission.mission:Vehicle.scan_s"),
                      help="scan time per station (s, default %(default)s)")
    tour.add_argument("--speed", type=float, default=Default("hullplanner_app.core.mission.mission:Vehicle.speed_m_s"),
                      help="travel speed (m/s, default %(default)s)")
    tour.add_argument("--tsp-time-limit", type=float, default=Default("hullplanner_app.core.planning.tour:plan_tour_job.tsp_time_limit_s"),
                      help="seconds per TSP solve (default %(default)s)")
    tour.add_argument("--rrt-time-limit", type=float, default=Default("hullplanner_app.core.planning.tour:plan_tour_job.rrt_time_limit_s"),
                      help="seconds of RRT search per blocked edge (default %(default)s)")
    tour.add_argument("--max-rounds", type=int, default=Default("hullplanner_app.core.planning.tour:plan_tour_job.max_rounds"),
                      help="most TSP solves in the repair loop (default %(default)s)")
    tour.add_argument("--seed", type=int, default=Default("hullplanner_app.core.planning.tour:plan_tour_job.seed"))
    tour.add_argument("--units", default="m", choices=list(UNITS), help="units of the mesh file")
    tour.add_argument("--json", action="store_true")

    export = sub.add_parser("export", help="write a mission for the vehicle: HAUV mission, CSV, QGC WPL, QGC plan or "
                                           "an HTML report")
    export.add_argument("mission", type=Path, help="a HullPlanner mission (.json) or a project holding one")
    export.add_argument("--format", required=True, choices=["hauv", "csv", "qgc-wpl", "qgc-plan", "html"])
    export.add_argument("-o", "--out", type=Path, required=True, help="the file to write")
    export.add_argument("--origin", metavar="LAT,LON[,DEPTH]", help="WGS84 position (deg) and depth (m) of the hull "
                        "frame's origin (default: the mission's own, or the project's georeference; DEPTH "
                        "default: the mission's water surface level)")
    export.add_argument("--ship-heading", type=float, metavar="DEG", help="true bearing of the hull's +y (forward) "
                        "axis, degrees clockwise from north (with --origin)")
    export.add_argument("--mesh", type=Path, help="html: draw this hull mesh's outline under the tour")
    export.add_argument("--plot", type=Path, action="append", default=[], metavar="PNG",
                        help="html: add an evaluation curve image (repeatable)")
    export.add_argument("--yaw-commands", action="store_true", help="qgc-wpl, qgc-plan: add a MAV_CMD_CONDITION_YAW "
                        "after each station (ArduSub turns by these, not by the waypoint's yaw)")
    export.add_argument("--units", default="m", choices=list(UNITS), help="units of --mesh")
    export.add_argument("--json", action="store_true")

    ed = sub.add_parser("edit-plan", help="edit a project's planned mission as the Planner's waypoint table does: "
                                         "one station's position, depth, heading or dwell, its place in the tour, "
                                         "an inserted or a deleted station (checked against the clearance)")
    ed.add_argument("project", type=Path, help="a project (.hullproj) holding a plan")
    ed.add_argument("-o", "--out", type=Path, required=True, help="the edited project (.hullproj; may be PROJECT)")
    ed.add_argument("--station", type=int, metavar="N", required=True, help="the station, numbered as in the table "
                    "(1 first)")
    ed.add_argument("--x", type=float, help="new hull-frame x, metres to starboard")
    ed.add_argument("--y", type=float, help="new hull-frame y, metres forward")
    ed.add_argument("--depth", type=float, help="new depth below the water surface, metres")
    ed.add_argument("--heading", type=float, metavar="DEG", help="new heading: degrees true when the project is "
                    "georeferenced, else degrees clockwise from the bow")
    ed.add_argument("--dwell", type=float, metavar="S", help="new hover time at the station, seconds")
    what = ed.add_mutually_exclusive_group()
    what.add_argument("--move-to", type=int, metavar="M", help="visit the station at place M instead")
    what.add_argument("--insert-after", action="store_true", help="insert a new station half-way along the "
                      "station's leg")
    what.add_argument("--delete", action="store_true", help="delete the station")
    ed.add_argument("--json", action="store_true")

    unc = sub.add_parser("uncertainty", help="GPIS variance on the mesh (normals as extra inputs)")
    unc.add_argument("mesh", type=Path, help="the final mesh (.ply, .obj, .stl, .off), or a project: its final mesh")
    unc.add_argument("cloud", type=Path, nargs="?",
                     help="the cleaned cloud, a survey or a project (its kept points); default: the project given "
                          "as MESH")
    unc.add_argument("-o", "--out", type=Path, required=True,
                     help="the mesh with vertex attributes variance and variance_normalized (.ply), or a "
                          "project (.hullproj) that stores the mesh and the variance")
    unc.add_argument("--w-space", type=float, default=Default("hullplanner_app.core.uncertainty.gpis:GPISettings.w_space"),
                     help="kernel weight of x, y, z (1/m^2, default %(default)s)")
    unc.add_argument("--w-normal", type=float, default=Default("hullplanner_app.core.uncertainty.gpis:GPISettings.w_normal"),
                     help="kernel weight of the normal's components (default %(default)s)")
    unc.add_argument("--sigma-f", type=float, default=Default("hullplanner_app.core.uncertainty.gpis:GPISettings.sf"),
                     help="prior standard deviation of the implicit surface (default %(default)s)")
    unc.add_argument("--sigma-n", type=float, default=Default("hullplanner_app.core.uncertainty.gpis:GPISettings.sn"),
                     help="measurement noise standard deviation (default %(default)s)")
    unc.add_argument("--k", type=int, default=Default("hullplanner_app.core.uncertainty.gpis:GPISettings.k"),
                     help="neighbours of the local GP per vertex (default %(default)s)")
    unc.add_argument("--no-augment", action="store_true", help="spatial inputs only (no normals)")
    unc.add_argument("--points-per-vertex", type=float, default=Default("hullplanner_app.core.uncertainty.gpis:GPISettings.points_per_vertex"),
                     help="merge the kept points into about this many observations per mesh vertex (default %(default)s, "
                          "the published data sets' density; each stands for its points' measurements); 0 "
                          "conditions on every kept point")
    unc.add_argument("--method", default="fast", choices=["fast", "local", "exact"],
                     help="fast (grouped local GP, default), local (per-vertex, as published) or exact (small inputs)")
    unc.add_argument("--precision", default="double", choices=["double", "single"],
                     help="arithmetic of the fast and local GPs: double (default) or single (float32, about a "
                          "quarter faster, variances within a few %% of double)")
    unc.add_argument("--units", default="m", choices=list(UNITS))
    unc.add_argument("--json", action="store_true")

    info = sub.add_parser("info", help="describe a survey, cloud, mesh or project file")
    info.add_argument("file", type=Path)
    info.add_argument("--units", default="m", choices=list(UNITS))
    info.add_argument("--json", action="store_true")

    tsp = sub.add_parser("tsp", help="solve a TSPLIB instance with the tour solver (to check it against published optima)")
    tsp.add_argument("file", type=Path, help="a symmetric TSPLIB .tsp file")
    tsp.add_argument("--time-limit", type=float, default=Default("hullplanner_app.core.planning.tsp:solve_tsplib_file.time_limit_s"),
                     metavar="S", help="seconds for the search (default %(default)s)")
    tsp.add_argument("--seed", type=int, default=Default("hullplanner_app.core.planning.tsp:solve_tsplib_file.seed"),
                     help="random seed of the own search's kicks (fast-tsp has none)")
    tsp.add_argument("--method", choices=("fast-tsp", "ils"), default="fast-tsp",
                     help="fast-tsp (default; spends the whole time limit, may differ run to run) or ils (the own "
                          "iterated local search, seeded)")
    tsp.add_argument("--tour-out", type=Path, help="also write the tour as a TSPLIB .tour file")
    tsp.add_argument("--json", action="store_true")

    # -- interchange with CloudCompare, MeshLab, CAD (issue 13) --
    xc = sub.add_parser("export-cloud", help="write the kept cloud as PLY or LAS/LAZ (for CloudCompare)")
    xc.add_argument("input", type=Path, help="a project (its kept points), a survey or a cloud file")
    xc.add_argument("-o", "--out", type=Path, required=True, help="the file to write: .ply (every attribute), "
                    ".las or .laz (intensity; other attributes as extra dimensions)")
    xc.add_argument("--units", default="m", choices=list(UNITS), help="units of a cloud file")
    xc.add_argument("--json", action="store_true")
    xm = sub.add_parser("export-mesh", help="write the final mesh or the component meshes as PLY, OBJ or STL")
    xm.add_argument("input", type=Path, help="a project (its final or component meshes) or a mesh file")
    xm.add_argument("-o", "--out", type=Path, help="the mesh file to write (.ply, .obj or .stl): the final mesh, "
                    "or the one --component names")
    xm.add_argument("--component", metavar="NAME", help="write this component's mesh (e.g. rudder) instead of the "
                    "final one")
    xm.add_argument("--all-components", type=Path, metavar="DIR", help="write every component mesh into DIR as "
                    "NAME.FORMAT")
    xm.add_argument("--format", default="ply", choices=["ply", "obj", "stl"], help="format of the files in "
                    "--all-components (default ply)")
    xm.add_argument("--units", default="m", choices=list(UNITS), help="units of a mesh file")
    xm.add_argument("--json", action="store_true")
    _import_parser(sub)
    _add_import_options(sub)
    return parser


def _add_import_options(sub) -> None:
    """--axes and --transform beside --units on every command that reads a cloud or mesh file;
    main() turns the three into one ImportTransform in ``args.units`` (see _import_transform)."""
    for command in sub.choices.values():
        if not any("--units" in action.option_strings for action in command._actions):
            continue
        command.add_argument("--axes", metavar="FORWARD,UP", default="y,z",
                             help="the file's axes that point forward and up, e.g. x,z for a CAD model with x "
                                  "forward; write --axes=-x,z when it starts with a minus (default y,z: the hull "
                                  "frame, x starboard)")
        command.add_argument("--transform", metavar="FILE|16 NUMBERS",
                             help="a 4x4 matrix (a file of 16 numbers by rows, as CloudCompare saves it, or the "
                                  "numbers separated by commas; --transform=-1,0,... when the first is negative), "
                                  "applied after --units and --axes, in metres")


def _input_file(args) -> Path | None:
    """The file a command reads first (for sentences about its --units, --axes, --transform)."""
    for key in ("input", "cloud", "mesh", "file", "mission"):
        value = getattr(args, key, None)
        if isinstance(value, Path):
            return value
    return None


def _import_transform(args):
    """--units, --axes and --transform as one ImportTransform (units, then axes, then the matrix)."""
    from hullplanner_app.core.io.import_transform import ImportTransform, parse_axes, parse_matrix

    forward, up = parse_axes(getattr(args, "axes", None) or "y,z")
    text = getattr(args, "transform", None)
    matrix = None if text is None else tuple(parse_matrix(text).ravel().tolist())
    return ImportTransform(units=args.units, forward=forward, up=up, matrix=matrix)


# -- hullplanner import: a sonar recording (ROS bag) into a survey ------------------------------------------
def _import_parser(sub) -> None:
    imp = sub.add_parser("import", help="read a sonar recording (ROS 1 .bag, ROS 2 bag folder: sqlite3 or MCAP) "
                                        "into a survey folder or a project")
    imp.add_argument("recording", type=Path, help="a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml)")
    imp.add_argument("-o", "--out", type=Path, help="a survey folder (as `simulate` writes) or a project (.hullproj)")
    imp.add_argument("--list", action="store_true", help="only list the topics: types, counts, time spans")
    imp.add_argument("--sonar-topic", help="the ProjectedSonarImage topic (default: the one of that type)")
    imp.add_argument("--nav-topic", help="the Odometry or PoseStamped topic (default: the one of those types)")
    imp.add_argument("--mount", metavar="X,Y,Z,ROLL,PITCH,YAW",
                     help="the sonar on the vehicle instead of /tf_static: metres in the body frame (x forward, "
                          "y left, z up) and degrees (all zero: looking ahead, fan horizontal; + pitch looks down)")
    imp.add_argument("--start", type=float, metavar="S", help="first ping, seconds from the recording's start")
    imp.add_argument("--end", type=float, metavar="S", help="last ping, seconds from the recording's start")
    imp.add_argument("--min-intensity", type=int, default=Default("hullplanner_app.core.survey.recording:ImportSettings.min_intensity"),
                     help="threshold that makes points of echoes (0-255; default %(default)s)")
    imp.add_argument("--full-scale", type=float, metavar="V",
                     help="the image value shown as 255 (default: the data type's largest value; 1.0 for floats)")
    imp.add_argument("--hull", type=Path, metavar="MESH",
                     help="a closed model of the hull: the import refuses a mount that puts the sonar inside it")
    imp.add_argument("--json", action="store_true")


def cmd_import(args) -> dict:
    from hullplanner_app.core.survey.recording import ImportSettings, list_topics, mount_from_state
    from hullplanner_app.core.document.recording_import import write_import

    if args.list:
        figures = list_topics(args.recording)
        if not args.json:
            print(f"{args.recording}: {figures['messages']:,} messages over {figures['duration_s']:.1f} s")
            for t in figures["topics"]:
                span = "" if t["start_s"] is None else f"  {t['start_s']:.1f} to {t['end_s']:.1f} s"
                print(f"  {t['topic']}  {t['type']}  {t['count']:,}{span}" + (f"  ({t['role']})" if t["role"] else ""))
        return figures
    if args.out is None:
        raise InputError("import needs -o OUT (a survey folder or a .hullproj), or --list")
    if not 0 <= args.min_intensity <= 255:
        raise InputError("--min-intensity must be between 0 and 255")
    if args.full_scale is not None and not args.full_scale > 0:
        raise InputError("--full-scale must be a positive number")
    for name in ("start", "end"):
        if getattr(args, name) is not None and getattr(args, name) < 0:
            raise InputError(f"--{name} must be seconds from the recording's start (0 or more)")
    mount = mount_from_state(*_floats(args.mount, 6, "--mount")) if args.mount else None
    if args.hull is not None and not args.hull.exists():
        raise InputError("does not exist", args.hull)
    settings = ImportSettings(sonar_topic=args.sonar_topic, nav_topic=args.nav_topic, mount=mount,
                              start_s=args.start, end_s=args.end, min_intensity=args.min_intensity,
                              full_scale=args.full_scale, hull=None if args.hull is None else str(args.hull))
    figures = write_import(args.recording, args.out, settings)
    if figures["dropped_pings"]:
        reasons = ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in figures["dropped"].items() if n)
        _warn(f"{figures['dropped_pings']} of {figures['pings']} pings were dropped ({reasons})", args.recording)
    if not args.json:
        g = figures["sonar_geometry"]
        print(f"Imported {figures['frames']:,} pings ({g['beams']} beams x {g['bins']} bins, "
              f"{g['horizontal_fov_deg']:.1f} deg fan, {g['range_min_m']:.2f} to {g['range_max_m']:.2f} m), "
              f"{figures['points']:,} points, into {args.out} in {figures['seconds']:.1f} s")
    return figures


def cmd_simulate(args) -> dict:
    from dataclasses import replace

    from hullplanner_app.core.survey.simulator import PRESET_PATTERNS, NoiseModel, SurveyPattern, save_simulation, simulate
    from hullplanner_app.core.survey.simulator import fitted_pattern, survey_coverage
    from hullplanner_app.core.survey.stern import PRESETS, build_stern

    if args.density <= 0 or args.scale <= 0:
        raise InputError("--density and --scale must be positive numbers")
    if args.preset:
        params = PRESETS[args.preset]
        if args.blades is not None:
            if not 2 <= args.blades <= 9:
                raise InputError("--blades must be between 2 and 9")
            params = params.scaled(blades=args.blades)
        mesh = build_stern(params)
        pattern = PRESET_PATTERNS[args.preset]
        source = {"preset": args.preset, "stern": params.to_dict()}
    elif args.model:
        from hullplanner_app.core.survey.model_sterns import build_model

        mesh = build_model(args.model, frame="app")
        pattern = SurveyPattern(closed_loop=args.closed_loop)
        source = {"model": args.model}
    else:
        mesh = _read_mesh(args.mesh, args.units)
        if args.scale != 1.0:
            mesh.vertices *= args.scale
        pattern = SurveyPattern(closed_loop=args.closed_loop)
        source = {"mesh": str(args.mesh), "units": args.units.units, "scale": args.scale,
                  "import_transform": args.units.record(args.mesh)}
    pattern = replace(pattern, frame_spacing_m=pattern.frame_spacing_m / args.density,
                      closed_loop=pattern.closed_loop or args.closed_loop)
    if args.standoff is not None:
        if args.standoff <= 0:
            raise InputError("--standoff must be a positive distance in metres")
        pattern = replace(pattern, standoff_m=args.standoff)
    noise = _noise_model(NoiseModel.clean() if args.no_noise else NoiseModel(), args.noise)
    if not args.preset and args.layout == "fitted":  # any mesh: covered as densely as the Nantucket preset
        fitted = fitted_pattern(mesh, replace(pattern, frame_spacing_m=SurveyPattern().frame_spacing_m),
                                noise=noise, min_intensity=args.min_intensity)
        pattern = replace(fitted, frame_spacing_m=fitted.frame_spacing_m / args.density)
    make_folder(args.out)
    result = simulate(mesh, noise=noise, pattern=pattern, seed=args.seed, min_intensity=args.min_intensity)
    result.survey.meta["source"] = source
    manifest = save_simulation(result, args.out, compress=args.compress)
    figures = dict(result.figures)
    figures["frame_spacing_m"] = round(pattern.frame_spacing_m, 4)
    figures["coverage"] = survey_coverage(result)  # surface points per m2, % of the surface within 5 cm
    figures["out"] = str(args.out)
    figures["survey"] = str(manifest)
    if not args.json:
        print(f"Simulated {figures['frames']} frames, {figures['points']:,} points "
              f"({100 * figures['noise_fraction']:.1f} % noise) into {args.out}")
    return figures


def _model_names() -> dict:
    from hullplanner_app.core.survey.model_sterns import MODELS

    return MODELS


def cmd_models(args) -> dict:
    from hullplanner_app.core.survey.model_sterns import write_models

    make_folder(args.out)
    figures = {"out": str(args.out), "models": write_models(args.out, args.name)}
    if not args.json:
        for name, fig in figures["models"].items():
            print(f"{name}: {fig['file']} ({fig['triangles']:,} triangles, {fig['units']}, {fig['axes']})")
    return figures


def _noise_model(base, settings: list[str]):
    """The noise model with NAME=VALUE changes applied, each checked."""
    from dataclasses import fields, replace

    known = {f.name: f for f in fields(base)}
    changes = {}
    for item in settings:
        name, sep, text = item.partition("=")
        if not sep or name not in known:
            raise InputError(f"--noise {item!r} is not NAME=VALUE with NAME one of {', '.join(sorted(known))}")
        current = getattr(base, name)
        try:
            if isinstance(current, tuple):
                value = tuple(float(v) for v in text.split(","))
                if len(value) != len(current):
                    raise ValueError
            elif text.lower() == "none" and name == "seafloor_below_keel_m":
                value = None
            else:
                value = float(text)
        except ValueError:
            raise InputError(f"--noise {name} needs {'two numbers like 0.3,0.8' if isinstance(current, tuple) else 'a number'}, not {text!r}") from None
        if value is not None and min(value if isinstance(value, tuple) else (value,)) < 0:
            raise InputError(f"--noise {name} cannot be negative")
        changes[name] = value
    return replace(base, **changes)


def cmd_info(args) -> dict:
    from hullplanner_app.core.document.documents import describe

    figures = describe(args.file, units=args.units)
    if not args.json:
        for key, value in figures.items():
            print(f"{key}: {value}")
    return figures


_WARNINGS: list[str] = []


def _warn(sentence: str | None, path=None) -> None:
    """A problem that does not stop the command: one line on stderr (and in --json's "warnings")."""
    if sentence:
        text = str(InputError(sentence, path))
        _WARNINGS.append(text)
        print(f"Warning: {text}", file=sys.stderr)


@contextlib.contextmanager
def _about(path: Path):
    """A step that fails on the data of ``path`` (no surface, no path between two
    stations) raises a sentence without a file; name the file the data came from."""
    try:
        yield
    except InputError as exc:
        if exc.path is not None:
            raise
        raise InputError(exc.problem, path) from None


def _read_mesh(path: Path, units):
    """read_mesh, warning when the mesh's size suggests the wrong --units."""
    from hullplanner_app.core.io.fileio import extent_warning, read_mesh

    mesh = read_mesh(path, units=units)
    _warn(extent_warning(mesh.vertices, units), path)
    return mesh


def _floats(text: str, n: int, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        raise InputError(f"{option} needs {n} numbers separated by commas, not {text!r}")
    return values


def _project_with_cloud(path: Path, units: str, verb: str):
    """The project of a cloud, survey or project file, refused when it holds no cloud."""
    from hullplanner_app.core.document.documents import open_document

    doc = open_document(path, units=units)
    _warn(doc.warning, path)
    if doc.project is None or doc.project.cloud is None:
        raise InputError(f"holds no point cloud to {verb}", path)
    return doc.project


def cmd_clean(args) -> dict:
    import time
    from dataclasses import replace

    import numpy as np

    from hullplanner_app.core.cleaning import cleaning
    from hullplanner_app.core.io.fileio import write_cloud

    started = time.perf_counter()
    check_writable(args.out)
    project = _project_with_cloud(args.cloud, args.units, "clean")
    changes = {}
    if args.min_intensity is not None:
        changes["min_intensity"] = args.min_intensity
    if args.strong_intensity is not None:
        changes["strong_intensity"] = args.strong_intensity
    if args.no_second_return:
        changes["second_return"] = False
    if args.radius is not None:
        if args.radius <= 0:
            raise InputError("--radius must be a positive distance in metres")
        changes["radius_m"] = args.radius
    if args.min_neighbours is not None:
        changes["min_neighbours"] = args.min_neighbours
    if args.outliers:
        k, std = _floats(args.outliers, 2, "--outliers")
        changes.update(statistical_k=int(k), std_ratio=std)
    if args.no_outliers:
        changes["statistical"] = False
    if args.no_cluster:
        changes["cluster"] = False
    settings = replace(cleaning.CleanSettings(), **changes)
    cloud = project.cloud
    n_in = int(project.layers["keep"].sum())
    steps = []
    if args.frames:
        first, sep, last = args.frames.partition(":")
        try:
            first, last = int(first), int(last)
        except ValueError:
            raise InputError(f"--frames needs FIRST:LAST as whole numbers, not {args.frames!r}") from None
        steps.append(("frames", f"Frames {first}-{last}", {"first": first, "last": last},
                      project.layers["keep"] & cleaning.frame_range_mask(cloud, first, last)))
        cleaning.check_keeps_points(project.layers["keep"], steps[-1][3], f"--frames {first}:{last}",
                                    path=args.cloud)
        project.replace_layer("keep", steps[-1][3], "frames", steps[-1][1], steps[-1][2])
    if args.crop_box:
        v = _floats(args.crop_box, 6, "--crop-box")
        inside = cleaning.box_mask(cloud.points, np.array(v[:3]), np.array(v[3:]))
        cleaning.check_keeps_points(project.layers["keep"], project.layers["keep"] & inside,
                                    f"--crop-box {args.crop_box}", cloud.points, args.cloud)
        project.replace_layer("keep", project.layers["keep"] & inside, "box", "Crop box (kept inside)",
                              {"lo": v[:3], "hi": v[3:], "mode": "keep-inside"})
    for step in cleaning.auto_clean(cloud, settings, keep=project.layers["keep"]):
        if project.layers["keep"].any() and not step.keep.any():
            raise InputError(f"the cleaning would keep no point: its {step.label.split(':')[0].lower()} "
                             f"({', '.join(f'{k} {v:g}' for k, v in step.params.items())}) would remove the last "
                             f"{step.removed:,}; loosen it (see hullplanner clean --help)", args.cloud)
        project.replace_layer("keep", step.keep, step.name, step.label, step.params)
    removed = [{"step": e.kind, "label": e.label, "removed": int(np.sum(e.old & ~e.new))}
               for e in project.history.edits if e.layer == "keep"]
    keep = project.layers["keep"]
    if not keep.any():
        raise InputError("every point was removed by the cleaning; loosen the settings", args.cloud)
    drift = None
    if not args.no_align and {"frame", "sensor"} <= cloud.attributes.keys():
        from hullplanner_app.core.survey.navigation import ALIGN_LABEL, drift_corrected_points

        try:
            moved, drift = drift_corrected_points(cloud, keep)
            project.replace_layer("points", moved, "align", ALIGN_LABEL, drift)
        except InputError as exc:  # too sparse to align: the cleaning stands, and the report says why
            drift = {"skipped": exc.problem}
    if args.out.suffix == ".hullproj":
        project.save(args.out)
    else:
        write_cloud(args.out, cloud.subset(keep))
    figures = {"points_in": n_in, "points_kept": int(keep.sum()), "steps": removed,
               "settings": settings.to_dict(), "drift_correction": drift, "out": str(args.out),
               "seconds": round(time.perf_counter() - started, 2)}
    truth = cloud.attributes.get("truth")
    if truth is not None:
        figures.update(cleaning.noise_scores(truth, keep))
    if not args.json:
        print(f"Kept {figures['points_kept']:,} of {n_in:,} points; wrote {args.out}")
    return figures


def cmd_mesh(args) -> dict:
    import time

    from hullplanner_app.core.document import results
    from hullplanner_app.core.io.fileio import write_mesh
    from hullplanner_app.core.meshing.pipeline import component_inputs, run_meshing, settings_from_options
    from hullplanner_app.core.document.project import PROJECT_SUFFIX

    started = time.perf_counter()
    check_writable(args.out)
    if args.components_out:
        make_folder(args.components_out)
    project = _project_with_cloud(args.cloud, args.units, "mesh")
    truth = _read_mesh(args.ground_truth, "m") if args.ground_truth else None
    mode = args.components
    if mode not in (None, "auto", "truth"):
        mode = _load_npy(Path(mode), "component ids")
    points, sensor, labels, names = component_inputs(project, mode)
    settings = settings_from_options(args.subsample, args.depth, args.final_depth,
                                     [n for n in args.two_sided.split(",") if n], args.subdivide,
                                     args.triangles_per_point)
    inputs = results.inputs_for(project, results.MESHING)
    with _about(args.cloud):
        final, components, report = run_meshing(points, sensor, labels, names, settings.to_dict(), truth=truth)
    if args.out.suffix == PROJECT_SUFFIX:
        results.store_meshing(project, final, components, settings.to_dict(), report, inputs)
        project.save(args.out)
    else:
        write_mesh(args.out, final)
    if args.components_out:
        for name, mesh in components.items():
            write_mesh(args.components_out / f"{name.replace(' ', '_')}.ply", mesh)
    figures = dict(report["final"])
    figures["components"] = report["components"]
    figures["stage_seconds"] = report["timings"]
    figures["seconds"] = round(time.perf_counter() - started, 2)
    figures["out"] = str(args.out)
    if not args.json:
        print(f"Wrote {args.out}: {figures['triangles']:,} triangles, watertight {figures['watertight']}, "
              f"{figures['pieces']} piece(s)")
        if figures.get("invented_area_m2"):
            print(f"Invented (not from the points, left out of planning): {figures['invented_area_m2']} m²")
        if figures.get("simplification", {}).get("reason"):
            print(figures["simplification"]["reason"])
    return figures


def cmd_tour(args) -> dict:
    from hullplanner_app.core.planning.paths import ClearanceChecker
    from hullplanner_app.core.planning.tour import plan_tour, read_stations, write_tour

    box = _floats(args.box, 6, "--box") if args.box else None
    if args.out:
        check_writable(args.out)
    checker = ClearanceChecker(_read_mesh(args.mesh, args.units), args.clearance, box and box[:3],
                               box and box[3:], args.surface_z, args.step, seafloor_z_m=args.seafloor_z)
    with _about(args.stations):
        tour = plan_tour(read_stations(args.stations), checker, None, args.tsp_time_limit, args.rrt_time_limit,
                         args.max_rounds, args.seed)
    figures = write_tour(args.out, tour, args.scan_s, args.speed) if args.out else tour.figures(args.scan_s, args.speed)
    if not args.json:
        print(f"Tour over {figures['stations']} stations: {figures['length_m']} m, {figures['mission_time_s']} s "
              f"({figures['blocked_edges']} blocked edges planned around)" + (f"; wrote {args.out}" if args.out else ""))
    return figures


def cmd_tsp(args) -> dict:
    from hullplanner_app.core.planning.tsp import solve_tsplib_file

    figures = solve_tsplib_file(args.file, time_limit_s=args.time_limit, seed=args.seed, tour_out=args.tour_out,
                                method=args.method)
    if not args.json:
        gap = f" ({figures['gap_pct']:+.2f} % from the optimum {figures['optimal']})" if figures["optimal"] else ""
        print(f"{figures['name']}: {figures['n']} cities, length {figures['length']:g}{gap} in "
              f"{figures['seconds']:.2f} s; Christofides {figures['christofides_length']:g}")
    return figures


def _site_options(parser) -> None:
    """The water levels and the georeference of the job (core/survey/site.py), as plan takes them."""
    parser.add_argument("--surface-z", type=float, metavar="Z",
                        help="the water surface's height in the mesh's frame (m; default the project's, else 0): "
                             "no station above it")
    parser.add_argument("--seafloor-z", type=float, metavar="Z",
                        help="the seafloor's height in the mesh's frame (m; default the project's, else none): "
                             "no station below it")
    parser.add_argument("--origin", metavar="LAT,LON[,DEPTH]",
                        help="WGS84 position (deg) of the hull frame's origin and its depth below the surface (m; "
                             "it is the surface level, so DEPTH sets --surface-z); kept in the mission and the "
                             "project, used by every export")
    parser.add_argument("--ship-heading", type=float, metavar="DEG",
                        help="true bearing of the hull's +y (forward) axis, degrees clockwise from north")


def _site_from_args(site, args):
    """``site`` (core/site.Site) with the --surface-z, --seafloor-z, --origin and
    --ship-heading given; the origin's depth and --surface-z are one fact."""
    import math
    from dataclasses import replace

    from hullplanner_app.core.base.geodesy import parse_origin

    if args.surface_z is not None:
        site = replace(site, surface_z_m=args.surface_z)
    if args.seafloor_z is not None:
        site = replace(site, seafloor_z_m=args.seafloor_z)
    if args.origin:
        heading = args.ship_heading if args.ship_heading is not None else (
            site.ship_heading_deg if site.georeferenced else None)
        if heading is None:
            raise InputError("--origin needs --ship-heading DEG (the true bearing of the hull's +y axis)")
        given_depth = len(str(args.origin).split(",")) == 3
        origin = parse_origin(args.origin, heading)
        if given_depth and args.surface_z is not None and not math.isclose(origin.depth_m, args.surface_z,
                                                                          abs_tol=1e-9):
            raise InputError(f"--origin puts the hull frame's origin {origin.depth_m:g} m below the surface but "
                             f"--surface-z puts the surface at z = {args.surface_z:g} m; they are the same fact, "
                             f"give one of them")
        site = replace(site, lat_deg=origin.lat_deg, lon_deg=origin.lon_deg, ship_heading_deg=origin.ship_heading_deg,
                       surface_z_m=origin.depth_m if given_depth else site.surface_z_m)
    elif args.ship_heading is not None:
        if not site.georeferenced:
            raise InputError("--ship-heading needs --origin LAT,LON,DEPTH, as there is no georeference yet")
        if not math.isfinite(args.ship_heading):
            raise InputError("--ship-heading must be a finite number of degrees")
        site = replace(site, ship_heading_deg=args.ship_heading % 360.0)
    return type(site)(**site.to_dict())  # checks the levels together


def _default_site():
    from hullplanner_app.core.survey.site import Site

    return Site()


def _mesh_or_project(path: Path, units: str):
    """(project, its final mesh) for a project file, else (None, the mesh read from ``path``)."""
    from hullplanner_app.core.document.project import PROJECT_SUFFIX
    from hullplanner_app.core.document.results import FINAL_MESH

    if path.suffix != PROJECT_SUFFIX:
        return None, _read_mesh(path, units)
    from hullplanner_app.core.document.documents import open_document

    project = open_document(path, units=units).project  # refuses --units, --axes, --transform on a project
    mesh = project.meshes.get(FINAL_MESH)
    if mesh is None:
        raise InputError("has no final mesh yet; make one with `hullplanner mesh` (or the Meshing panel)", path)
    return project, mesh


def _load_npy(path: Path, what: str):
    """A plain .npy array (never pickles), or one sentence naming the file."""
    import numpy as np

    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError("does not exist", path) from None
    except (OSError, ValueError) as exc:
        raise InputError(f"is not a .npy array of {what} ({exc})", path) from None


def _variance_for(mesh, path: Path | None):
    """The per-vertex variance for planning: from ``path`` (PLY with a 'variance'
    vertex attribute, or .npy), else the mesh's own attribute, else None."""
    import numpy as np

    from hullplanner_app.core.io.fileio import read_mesh

    if path is None:
        return mesh.vertex_attributes.get("variance")
    if path.suffix == ".npy":
        values = _load_npy(path, "variances")
    else:
        values = read_mesh(path).vertex_attributes.get("variance")
        if values is None:
            raise InputError("has no vertex attribute 'variance' (write it with `hullplanner uncertainty`)", path)
    values = np.asarray(values, np.float64).ravel()
    if len(values) not in (len(mesh.vertices), mesh.n_triangles) or not np.all(np.isfinite(values)):
        raise InputError(f"must hold one finite variance per vertex ({len(mesh.vertices):,}) or face "
                         f"({mesh.n_triangles:,}), not {len(values):,} values", path)
    return values


def _alpha(text) -> tuple[float, bool]:
    """--alpha: a positive number, or 'fit' (then the default until fitted)."""
    from hullplanner_app.core.planning.view_selection import DEFAULT_ALPHA

    text = str(text)
    if text.strip().lower() == "fit":
        return DEFAULT_ALPHA, True
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise InputError(f"--alpha must be a positive number or 'fit', not {text!r}")
    return value, False


def cmd_plan(args) -> dict:
    from hullplanner_app.core.document import results
    from hullplanner_app.core.planning.planner import PlanSettings, gp_inputs, noise_floor, plan_mission, survey_sonar_defaults
    from hullplanner_app.core.planning.roadmap import unseeable_sentence

    check_writable(args.out)
    from hullplanner_app.core.document.project import Project
    from hullplanner_app.core.document.results import site_of, store_site

    project, mesh = _mesh_or_project(args.mesh, args.units)
    sonar = survey_sonar_defaults(project)  # the sonar that flew an imported survey
    lo_r, hi_r = _floats(args.range, 2, "--range") if args.range else (
        sonar.get("min_range_m", PlanSettings.min_range_m), sonar.get("max_range_m", PlanSettings.max_range_m))
    if args.project_out:
        check_writable(args.project_out)
        if project is None:  # a project around the model: the mesh is imported as the final mesh
            project = Project(args.mesh.stem)
            results.store_imported_model(project, mesh, str(args.mesh), import_transform=args.units.record(args.mesh))
            project.source = {"model": str(args.mesh)}
    site = _site_from_args(site_of(project) if project is not None else _default_site(), args)
    variance = _variance_for(mesh, args.variance)
    if project is not None and args.variance is None:
        variance = results.variance(project)
        if variance is not None and len(variance) != len(mesh.vertices):
            raise InputError("holds a variance made for another mesh; run `hullplanner uncertainty` on it again",
                             args.mesh)
    alpha, fit = _alpha(args.alpha)
    floor = args.variance_floor
    if floor is None:
        floor = PlanSettings.variance_floor if project is None else noise_floor(project)
    if not floor >= 0:
        raise InputError(f"--variance-floor must be zero or a positive variance, not {floor:g}")
    if variance is None and args.method in ("uncertainty", "cost-aware"):
        raise InputError(f"has no variance, and the {args.method} rule plans by the variance: give --variance FILE "
                         f"(from `hullplanner uncertainty`), plan on a project that holds one, or choose "
                         f"--method coverage or random", args.mesh)
    settings = PlanSettings(rule=args.method, n_views=args.views, budget_s=args.budget, min_gain_fraction=args.min_gain,
                            redundancy=args.redundancy, clearance_m=args.clearance, min_range_m=lo_r, max_range_m=hi_r,
                            scan_s=args.scan_s, speed_m_s=args.speed, alpha=alpha, fit_alpha=fit,
                            variance_floor=floor, seed=args.seed, **site.levels(),
                            heading_span_deg=sonar.get("heading_span_deg", PlanSettings.heading_span_deg))
    cloud = project.kept_cloud() if project is not None and project.cloud is not None else None
    if args.cloud is not None:
        cloud = _project_with_cloud(args.cloud, args.units, "plan with").kept_cloud()
    if fit and cloud is None:
        raise InputError("--alpha fit needs --cloud, the GP's measured points (or a project that holds them)")
    gp_points = None if cloud is None or not len(cloud) else gp_inputs(mesh, cloud.points)
    if project is not None:
        store_site(project, site)  # before the fingerprint: the water levels are an input of the plan
    inputs = None if project is None else results.inputs_for(project, results.PLAN)
    with _about(args.mesh):
        plan = plan_mission(mesh, variance, settings, gp_points=gp_points)
    _warn(unseeable_sentence(plan.figures.get("unseeable")), args.mesh)
    mission = plan.mission if site.origin() is None else plan.mission.georeferenced(site.origin())
    mission.write(args.out)
    figures = dict(plan.figures, out=str(args.out), georeferenced=site.georeferenced, site=site.to_dict())
    if args.project_out:
        chosen = plan.roadmap.seen[plan.selection.order]
        arrays = {"candidate_views": plan.roadmap.views, "seen_indptr": chosen.indptr.astype("int64"),
                  "seen_indices": chosen.indices.astype("int32"), "inspectable": plan.roadmap.counts > 0}
        results.store_plan(project, mission.to_dict(), plan.figures, arrays, settings.to_dict(), inputs)
        figures["project_out"] = str(project.save(args.project_out))
    if not args.json:
        fitted = f" (alpha fitted: {figures['alpha']:.3g})" if "alpha_fit" in figures else ""
        print(f"{figures['views']} views by the {args.method} rule{fitted}: {figures['path_length_m']} m, "
              f"{figures['mission_time_s']} s, coverage {figures['coverage_pct']} %; wrote {args.out}")
    return figures


def cmd_evaluate(args) -> dict:
    from hullplanner_app.core.document import results
    from hullplanner_app.core.planning.evaluation import EvaluationSettings, default_executor, scheduler_executor
    from hullplanner_app.core.planning.planner import compare_rules

    make_folder(args.out)
    if args.project_out:
        check_writable(args.project_out)
    mesh = _read_mesh(args.mesh, args.units)
    project = _project_with_cloud(args.cloud, args.units, "evaluate")
    cloud = project.kept_cloud()
    if len(cloud) == 0:
        raise InputError("keeps no points for the GP", args.cloud)
    rules = tuple(r.strip() for r in args.methods.split(",") if r.strip())
    if args.seeds < 1:
        raise InputError("--seeds must be at least 1")
    # exact-gain re-predicts only faces within 2 m of a candidate's view (the kernel is ~e^-4 there)
    alpha, fit = _alpha(args.alpha)
    settings = EvaluationSettings(rules=rules, seeds=tuple(range(args.seeds)), max_mission_s=args.budget,
                                  checkpoints=args.checkpoints, alpha=alpha, fit_alpha=fit, influence_radius_m=2.0)
    executor = scheduler_executor(args.scheduler) if args.scheduler else default_executor(args.workers)
    try:
        result = compare_rules(mesh, cloud.points, settings, executor=executor, out_dir=args.out,
                               emit=lambda kind, *said: _warn(said[0], args.cloud) if kind == "warning" else None)
    finally:
        executor.shutdown()
    figures = {"rules": result["rules"], "alpha": result["alpha"], "alpha_fit": result["alpha_fit"],
               "files": result["files"], "seconds": result["seconds"]}
    if args.project_out:
        if results.FINAL_MESH not in project.meshes:  # the curves belong to the mesh they were measured on
            results.store_imported_model(project, mesh, str(args.mesh), import_transform=args.units.record(args.mesh))
        results.store_evaluation(project, result["rows"], result["rules"],
                                 {"rules": list(rules), "seeds": args.seeds, "budget_s": args.budget,
                                  "alpha": result["alpha"], "mesh": str(args.mesh)})
        figures["project_out"] = str(project.save(args.project_out))
    if not args.json:
        if result["alpha_fit"]:
            print(f"alpha fitted against the GP's exact reductions: {result['alpha']:.3g} "
                  f"(r2 {result['alpha_fit']['r2']:.2f})")
        for rule, r in result["rules"].items():
            t99 = "never" if r["t99_coverage_s"] is None else f"{r['t99_coverage_s']} s"
            print(f"{rule:12} 99 % coverage: {t99:>9}; reduction {r['reduction_pct_at']}")
        print(f"Wrote {', '.join(result['files'])}")
    return figures


def cmd_edit_plan(args) -> dict:
    """One waypoint edit of a project's plan, as the Planner panel makes it (core/planning/plan_edit.py)."""
    from hullplanner_app.core.document import results
    from hullplanner_app.core.document.project import Project
    from hullplanner_app.core.mission.mission import Mission
    from hullplanner_app.core.planning import plan_edit

    check_writable(args.out)
    project = Project.load(args.project)
    if not results.has_plan(project):
        raise InputError("holds no plan yet (plan one first: hullplanner plan PROJECT --project-out)", args.project)
    meta = results.plan(project)
    mission = Mission.from_dict(meta["mission"], args.project)
    mesh, settings = project.meshes.get(results.FINAL_MESH), meta.get("settings") or {}
    checker = plan_edit.edit_checker(mesh, settings) if mesh is not None and settings else None
    indptr = results.plan_arrays(project).get("seen_indptr")
    planned = 0 if indptr is None else max(len(indptr) - 1, 0)
    n, index = len(mission.stations), args.station - 1
    if not 0 <= index < n:
        raise InputError(f"--station {args.station}: the mission has stations 1 to {n}")
    change = plan_edit.typed_change(mission.stations[index], results.site_of(project), x=args.x, y=args.y,
                                    depth=args.depth, heading_deg=args.heading, dwell_s=args.dwell)
    if sum(bool(v) for v in (change, args.move_to is not None, args.insert_after, args.delete)) != 1:
        raise InputError("give one edit: --x/--y/--depth/--heading/--dwell, --move-to M, --insert-after or --delete")
    if change:
        edited, blocked = plan_edit.set_station(mission, index, checker=checker, planned_views=planned, **change)
        label = f"Station {args.station} edited"
    elif args.move_to is not None:
        edited, blocked = plan_edit.move_in_order(mission, index, args.move_to - 1, checker=checker)
        label = f"Station {args.station} moved to place {args.move_to}"
    elif args.insert_after:
        edited, new, blocked = plan_edit.insert_after(mission, index, checker=checker, planned_views=planned)
        label = f"Inserted station {new + 1}"
    else:
        edited, blocked = plan_edit.delete_station(mission, index, checker=checker)
        label = f"Deleted station {args.station}"
    pairs = plan_edit.unchecked_pairs(edited, blocked, meta.get("unchecked_legs", []))
    engine = plan_edit.visibility_engine(mesh, settings) if mesh is not None and settings and planned else None
    hand = None if engine is None else plan_edit.hand_seen_faces(engine, edited, planned,
                                                                 plan_edit.stored_hand_seen(meta))
    results.replace_plan(project, plan_edit.edited_plan_meta(meta, edited, pairs, hand), label)
    project.save(args.out)
    figures = {"edit": label, "stations": len(edited.stations), "unchecked_legs": sorted([list(p) for p in pairs]),
               "mission_time_s": round(edited.mission_time_s, 1), "out": str(args.out)}
    if not args.json:
        note = (f"; {len(pairs)} leg(s) pass closer than the clearance: re-solve the tour in the Planner before "
                "exporting") if pairs else "; every leg keeps the clearance"
        print(f"{label}: {len(edited.stations)} stations, {figures['mission_time_s']} s{note}. Wrote {args.out}")
    return figures


def cmd_export(args) -> dict:
    from hullplanner_app.core.mission.export import export_mission
    from hullplanner_app.core.base.geodesy import parse_origin
    from hullplanner_app.core.mission.mission import read_for_report

    check_writable(args.out)
    report = read_for_report(args.mission)  # a project's rule comparison, mesh and variance go in the report
    mission = report.mission
    if args.origin:
        heading = args.ship_heading if args.ship_heading is not None else (
            mission.origin.ship_heading_deg if mission.origin else None)
        if heading is None:
            raise InputError("--origin needs --ship-heading DEG (the true bearing of the hull's +y axis)")
        origin = parse_origin(args.origin, heading)
        if len(str(args.origin).split(",")) == 2:  # no depth given: the origin lies at the surface level's depth
            origin = parse_origin(f"{args.origin},{float(mission.depth_of(0.0))}", heading)
        mission = mission.georeferenced(origin)
    elif args.ship_heading is not None:
        if mission.origin is None:
            raise InputError("--ship-heading needs --origin LAT,LON,DEPTH, as the mission has no geodetic origin")
        mission = mission.georeferenced(parse_origin(f"{mission.origin.lat_deg},{mission.origin.lon_deg},"
                                                     f"{mission.origin.depth_m}", args.ship_heading))
    mesh, variance = (_read_mesh(args.mesh, args.units), None) if args.mesh else (report.mesh, report.variance)
    figures = export_mission(mission, args.format, args.out, mesh=mesh, plot_paths=args.plot,
                             yaw_commands=args.yaw_commands, evaluation_rows=report.evaluation_rows,
                             variance=variance)
    figures["out"] = str(args.out)
    if not args.json:
        print(f"Wrote {args.out} ({args.format}): {figures['waypoints']} waypoints over {figures['stations']} "
              f"stations, {figures['path_length_m']} m, {figures['mission_time_s']} s")
    return figures


def cmd_export_cloud(args) -> dict:
    from hullplanner_app.core.document.interchange import export_cloud

    check_writable(args.out)
    project = _project_with_cloud(args.input, args.units, "export")
    figures = export_cloud(project, args.out)
    if not args.json:
        print(f"Wrote {args.out}: {figures['points']:,} of {figures['points_total']:,} points "
              f"({', '.join(figures['attributes']) or 'no attributes'})")
    return figures


def cmd_export_mesh(args) -> dict:
    from hullplanner_app.core.document.documents import open_document
    from hullplanner_app.core.document.interchange import export_components, export_mesh, pick_mesh
    from hullplanner_app.core.document.project import PROJECT_SUFFIX

    if args.out is None and args.all_components is None:
        raise InputError("export-mesh needs -o OUT (a .ply, .obj or .stl file), --all-components DIR, or both")
    if args.out is not None:
        check_writable(args.out)
    figures: dict = {}
    if args.input.suffix.lower() == PROJECT_SUFFIX:
        project = open_document(args.input, units=args.units).project  # refuses --units, --axes on a project
        if args.out is not None:
            name, mesh = pick_mesh(project, args.component, args.input)
            figures.update(export_mesh(mesh, args.out), mesh=name)
        if args.all_components is not None:
            figures["components"] = export_components(project, args.all_components, args.format, args.input)
    else:
        if args.component is not None or args.all_components is not None:
            raise InputError("is a mesh file: --component and --all-components need a project that holds "
                             "component meshes", args.input)
        figures.update(export_mesh(_read_mesh(args.input, args.units), args.out), mesh=str(args.input))
    if not args.json:
        if "out" in figures:
            print(f"Wrote {figures['out']}: {figures['mesh']}, {figures['triangles']:,} triangles")
        for part in figures.get("components", []):
            print(f"Wrote {part['out']}: {part['triangles']:,} triangles")
    return figures


def cmd_uncertainty(args) -> dict:
    from hullplanner_app.core.uncertainty import gpis
    from hullplanner_app.core.document.documents import open_document
    from hullplanner_app.core.io.fileio import write_mesh

    if args.out.suffix.lower() not in (".ply", ".hullproj"):
        raise InputError("cannot be written: the uncertainty is written as a .ply mesh or a .hullproj project", args.out)
    check_writable(args.out)
    project, mesh = _mesh_or_project(args.mesh, args.units)
    if args.cloud is not None:
        doc = open_document(args.cloud, units=args.units)
        _warn(doc.warning, args.cloud)
        project = doc.project
    elif project is None:
        raise InputError("is a mesh: give the cleaned cloud (or a project) as the second argument", args.mesh)
    cloud = None if project is None else project.kept_cloud()
    if cloud is None or len(cloud) == 0:
        raise InputError("holds no measured points for the GP", args.cloud or args.mesh)
    settings = gpis.GPISettings(sf=args.sigma_f, sn=args.sigma_n, w_space=args.w_space, w_normal=args.w_normal,
                                k=args.k, augmented=not args.no_augment, points_per_vertex=args.points_per_vertex,
                                precision=args.precision)
    result = gpis.UncertaintyModel(mesh, cloud.points).predict(settings, method=args.method)
    _warn(result.warning, args.cloud or args.mesh)
    figures = result.figures()
    truth = cloud.attributes.get("truth")
    if truth is not None:
        figures["per_component"] = gpis.per_component_variance(mesh.vertices, result.variance_normalized,
                                                               cloud.points, truth, cloud.truth_names)
    mesh.vertex_attributes.update(variance=result.variance, variance_normalized=result.variance_normalized)
    if args.out.suffix.lower() == ".hullproj":
        if args.mesh.suffix.lower() == ".hullproj":
            project.meshes["final mesh"] = mesh
        else:  # a mesh file given with the cloud: the model, imported
            from hullplanner_app.core.document.results import store_imported_model

            store_imported_model(project, mesh, str(args.mesh))
        gpis.store_result(project, result, "final mesh")
        project.save(args.out)
    else:
        write_mesh(args.out, mesh)
    figures["out"] = str(args.out)
    if not args.json:
        print(f"Variance on {figures['vertices']:,} vertices from {figures['points_used']:,} of "
              f"{figures['points']:,} points in {figures['seconds']} s: J_avg {result.j_avg:.4g}, "
              f"J_max {result.j_max:.4g}; wrote {args.out}")
    return figures




def main(argv: list[str] | None = None) -> int:
    from hullplanner_app.core.base.open3d_import import defer_open3d_viewer

    defer_open3d_viewer()  # no command and no panel uses open3d's notebook viewer (dash, plotly): 0.3-0.7 s of start-up
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0] not in COMMANDS and argv[0] not in {"-h", "--help", "--version"}):
        from hullplanner_app.ui.app import run_gui

        return run_gui(argv)
    args = _resolve_defaults(_parser().parse_args(argv))
    _WARNINGS.clear()
    try:
        if hasattr(args, "units"):
            with _about(_input_file(args)):
                args.units = _import_transform(args)
        figures = globals()[f"cmd_{args.command.replace('-', '_')}"](args)
    except InputError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("Interrupted.", file=sys.stderr)
        return 130
    except Exception:  # a bug, not bad input: say so, with the details for a report
        traceback.print_exc()
        print("HullPlanner hit an internal error; please report it with the lines above.", file=sys.stderr)
        return 1
    if getattr(args, "json", False):
        if _WARNINGS:
            figures = dict(figures, warnings=list(_WARNINGS))
        print(json.dumps(figures, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
