"""`hullplanner <command>`: every core step, headless and scriptable.

Every command takes ``--json`` and then prints one JSON object on stdout. Bad
input exits with status 2 and one plain sentence on stderr naming the file and
the problem. ``hullplanner [FILE]`` with no command opens the GUI.
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from pathlib import Path

from hullplanner_app import __version__
from hullplanner_app.core.errors import InputError

COMMANDS = ("simulate", "info")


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
    sim.add_argument("--units", default="m", choices=["m", "cm", "mm", "in", "ft"], help="units of --mesh (default m)")
    sim.add_argument("--scale", type=float, default=1.0, help="multiply the mesh's coordinates by this")
    sim.add_argument("--seed", type=int, default=0, help="random seed; the same seed gives the same files")
    sim.add_argument("--out", type=Path, required=True, help="folder to write the survey into")
    sim.add_argument("--density", type=float, default=1.0, help="frames per metre relative to the preset (default 1)")
    sim.add_argument("--blades", type=int, help="propeller blades of the preset")
    sim.add_argument("--min-intensity", type=int, default=35, help="threshold that makes points of echoes (0-255)")
    sim.add_argument("--standoff", type=float, help="horizontal stand-off from the hull in metres")
    sim.add_argument("--closed-loop", action="store_true", help="fly full circuits (for a free-standing object)")
    sim.add_argument("--no-noise", action="store_true", help="noise-free survey (geometry only)")
    sim.add_argument("--noise", action="append", default=[], metavar="NAME=VALUE",
                     help="change one noise level, e.g. range_noise_m=0.05 (repeatable; see the README's table)")
    sim.add_argument("--compress", action="store_true", help="compress the frames file (smaller, slower)")
    sim.add_argument("--json", action="store_true", help="print the figures as one JSON object")

    info = sub.add_parser("info", help="describe a survey, cloud, mesh or project file")
    info.add_argument("file", type=Path)
    info.add_argument("--units", default="m", choices=["m", "cm", "mm", "in", "ft"])
    info.add_argument("--json", action="store_true")
    return parser


def cmd_simulate(args) -> dict:
    from dataclasses import replace

    from hullplanner_app.core.fileio import read_mesh
    from hullplanner_app.core.simulator import PRESET_PATTERNS, NoiseModel, SurveyPattern, save_simulation, simulate
    from hullplanner_app.core.stern import PRESETS, build_stern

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
    else:
        mesh = read_mesh(args.mesh, units=args.units)
        if args.scale != 1.0:
            mesh.vertices *= args.scale
        pattern = SurveyPattern(closed_loop=args.closed_loop)
        source = {"mesh": str(args.mesh), "units": args.units, "scale": args.scale}
    pattern = replace(pattern, frame_spacing_m=pattern.frame_spacing_m / args.density,
                      closed_loop=pattern.closed_loop or args.closed_loop)
    if args.standoff is not None:
        if args.standoff <= 0:
            raise InputError("--standoff must be a positive distance in metres")
        pattern = replace(pattern, standoff_m=args.standoff)
    noise = _noise_model(NoiseModel.clean() if args.no_noise else NoiseModel(), args.noise)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot be created ({exc.strerror or exc})", args.out) from None
    result = simulate(mesh, noise=noise, pattern=pattern, seed=args.seed, min_intensity=args.min_intensity)
    result.survey.meta["source"] = source
    manifest = save_simulation(result, args.out, compress=args.compress)
    figures = dict(result.figures)
    figures["out"] = str(args.out)
    figures["survey"] = str(manifest)
    if not args.json:
        print(f"Simulated {figures['frames']} frames, {figures['points']:,} points "
              f"({100 * figures['noise_fraction']:.1f} % noise) into {args.out}")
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
    from hullplanner_app.core.documents import describe

    figures = describe(args.file, units=args.units)
    if not args.json:
        for key, value in figures.items():
            print(f"{key}: {value}")
    return figures


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0] not in COMMANDS and argv[0] not in {"-h", "--help", "--version"}):
        from hullplanner_app.ui.app import run_gui

        return run_gui(argv)
    args = _parser().parse_args(argv)
    try:
        figures = {"simulate": cmd_simulate, "info": cmd_info}[args.command](args)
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
        print(json.dumps(figures, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
