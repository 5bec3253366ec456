"""Steps that the CLI and the GUI's worker processes run the same way.

Each function takes an optional ``emit(kind, *payload)``: ``emit("progress",
fraction, message)`` and partial results such as ``emit("component", name,
mesh)``, so a worker process can stream them to the window.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.jobs import no_emit
from hullplanner_app.core.document.project import UNASSIGNED, Project
from hullplanner_app.core.survey.survey import SPECKLE


def component_inputs(project: Project, mode=None):
    """Kept points, their sensor positions, component labels and names.

    ``mode``: None (the project's labels, or the automatic partition when nothing
    is labelled), "auto", "truth" (a simulated cloud's truth labels) or an array
    of one component id per cloud point.
    """
    cloud = project.cloud
    keep = project.layers["keep"]
    if not keep.any():
        raise InputError("no points are kept, so there is nothing to mesh")
    points = cloud.points[keep]
    sensor = cloud.attributes.get("sensor")
    sensor = None if sensor is None else np.asarray(sensor[keep], dtype=np.float64)
    names = {c.id: c.name for c in project.components}
    if isinstance(mode, np.ndarray):
        if mode.ndim != 1 or len(mode) != len(cloud) or not np.issubdtype(mode.dtype, np.integer):
            raise InputError(f"the component file must hold one whole number per point ({len(cloud):,}), "
                             f"not an array of shape {mode.shape}")
        labels = mode[keep].astype(np.int32)
        for cid in np.unique(labels[labels >= 0]):
            names.setdefault(int(cid), f"component {int(cid)}")
    elif mode == "truth":
        truth = cloud.attributes.get("truth")
        if truth is None:
            raise InputError("the cloud has no truth labels (only simulated surveys do); use --components auto")
        # int32 before the where: with the uint8 truth, numpy 2 casts UNASSIGNED (-1) to 255, and the
        # noise points the cleaning left became a component of their own
        labels = np.where(truth[keep] < SPECKLE, truth[keep].astype(np.int32), UNASSIGNED).astype(np.int32)
        names.update({k: v for k, v in cloud.truth_names.items() if k < SPECKLE})
    elif mode == "auto" or (mode is None and not np.any(project.layers["component"][keep] >= 0)):
        from hullplanner_app.core.cleaning.components import auto_partition

        labels, found = auto_partition(points, sensor)
        labels = labels.astype(np.int32)
        names.update(found)
    elif mode is None:
        labels = project.layers["component"][keep].astype(np.int32)
    else:
        raise InputError(f"--components must be auto, truth or a .npy file, not {mode!r}")
    return points, sensor, labels, names


def settings_from_options(subsample=None, depth=None, final_depth=None, two_sided=(), subdivide=None,
                          triangles_per_point=None):
    """MeshSettings from the CLI's options (None keeps a default). Without --subsample
    and --depth the usual parts keep MeshSettings' own settings (propeller, shaft and
    rudder: every point, their depths), as the Meshing panel starts from them; with
    either, every component takes the one setting given."""
    from dataclasses import replace

    from hullplanner_app.core.meshing.meshing import MeshSettings

    settings = MeshSettings()
    default = settings.default
    if subsample is not None:
        if not 0 < subsample <= 1:
            raise InputError("--subsample must be a fraction between 0 and 1")
        default = replace(default, subsample=subsample)
    if depth is not None:
        if not 4 <= depth <= 13:
            raise InputError("--depth must be between 4 and 13")
        default = replace(default, depth=depth)
    per = dict(settings.per_component) if subsample is None and depth is None else {}
    per.update({name: replace(per.get(name, default), duplicate_far_side=True) for name in two_sided})
    changes = {"default": default, "per_component": per}
    if final_depth is not None:
        if not 4 <= final_depth <= 13:
            raise InputError("--final-depth must be between 4 and 13")
        changes["final_depth"] = final_depth
    if subdivide is not None:
        if subdivide <= 0:
            raise InputError("--subdivide must be a positive edge length in metres")
        changes["subdivide_edge_m"] = subdivide
    if triangles_per_point is not None:
        if triangles_per_point < 0:
            raise InputError("--triangles-per-point must be positive (0 keeps every triangle)")
        changes["triangles_per_point"] = triangles_per_point or None
    return replace(settings, **changes)


def run_meshing(points: np.ndarray, sensor: np.ndarray | None, labels: np.ndarray, names: dict[int, str],
                settings: dict, truth: TriangleMesh | None = None, emit: Callable = no_emit):
    """Mesh every labelled component, then close one mesh over all; with a report.

    Returns (final mesh, {component name: mesh}, report) where the report holds
    ``final`` (mesh_quality of the final mesh, scored against ``truth`` when given,
    with ``invented_area_m2`` and ``simplification``) and ``components`` (topology
    of each component mesh, without self-intersections).
    """
    from hullplanner_app.core.meshing.meshing import MeshSettings, reconstruct
    from hullplanner_app.core.base.mesh_quality import mesh_quality

    settings = MeshSettings.from_dict(settings)
    if sensor is None:
        raise InputError("the cloud has no sensor positions, so normals cannot be oriented towards the sonar")
    if not np.any(np.asarray(labels) >= 0):
        raise InputError("no kept point belongs to a component; label some first (or use the automatic partition)")
    timings: dict = {}
    keep = np.asarray(labels) >= 0
    final, meshes = reconstruct(points[keep], sensor[keep], np.asarray(labels)[keep], names, settings,
                                progress=lambda f, m: emit("progress", 0.95 * f, m), timings=timings,
                                on_component=lambda name, mesh: emit("component", name, mesh))
    emit("progress", 0.95, "Scoring the meshes")
    report = {"final": mesh_quality(final, truth, points if truth is not None else None,
                                    measured_sensor=sensor if truth is not None else None),
              # the components are open pieces: their crossings are not counted (the final mesh's are), which
              # on the Curtiss preset took longer than their other figures
              "components": {n: mesh_quality(m, self_intersection=False) for n, m in meshes.items()}}
    if "simplification" in timings:  # reached the triangle budget, or why not
        report["final"]["simplification"] = timings["simplification"]
    report["timings"] = {k: round(v, 3) if isinstance(v, float) else v for k, v in timings.items()
                         if k != "simplification"}
    emit("progress", 1.0, "Done")
    return final, meshes, report
