"""The one owner of the project's results: every key of ``Project.results`` and
``Project.meshes`` that a step makes is named here, and the GUI, the CLI and the
core read and write results only through these functions.

A result is ``{"meta": {...JSON...}, "arrays": {name: ndarray}}``; each made result
records in ``meta["inputs"]`` the fingerprint of the inputs it was made from
(``inputs_for``), which core/document/workflow.py compares to tell done from stale.

The keys:

- ``meshing``: how the final mesh was made (settings, quality report, points used)
  or where it was imported from; the meshes themselves are ``Project.meshes``
  [FINAL_MESH] and [COMPONENT_PREFIX + name];
- ``uncertainty``: the GP's variance per final-mesh vertex (arrays ``variance``,
  ``variance_normalized``, ``mean``) and its settings and figures;
- ``plan``: the mission, the plan's settings and figures, the candidates and the
  waypoint edits' bookkeeping (core/planning/plan_edit.py);
- ``export``: the files the current mission was written to;
- ``site``: the georeference, the water surface and the seafloor (core/survey/site.py);
- ``evaluation``: the rows of a rule comparison (core/planning/evaluation.py) that
  the Planner draws as curves.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document.project import Project
from hullplanner_app.core.survey.site import Site

FINAL_MESH = "final mesh"
COMPONENT_PREFIX = "component: "
MESHING, UNCERTAINTY, PLAN, EXPORT = "meshing", "uncertainty", "plan", "export"
SITE, EVALUATION = "site", "evaluation"


# -- any result ----------------------------------------------------------------------
def has(project: Project, key: str) -> bool:
    return key in project.results


def meta(project: Project, key: str) -> dict:
    """The result's meta (the stored dict itself; empty when there is none)."""
    return project.results.get(key, {}).get("meta") or {}


def arrays(project: Project, key: str) -> dict:
    """The result's arrays (empty when there is none)."""
    return project.results.get(key, {}).get("arrays") or {}


def _put(project: Project, key: str, meta_: dict, arrays_: dict | None = None) -> None:
    project.results[key] = {"meta": meta_, "arrays": dict(arrays_ or {})}
    project.dirty = True


# -- fingerprints ------------------------------------------------------------------
def fingerprint(*parts) -> str:
    """A short digest of arrays and JSON-able values, in order."""
    h = hashlib.blake2b(digest_size=12)
    for part in parts:
        if part is None:
            h.update(b"\x00none")
        elif isinstance(part, np.ndarray):
            a = np.ascontiguousarray(part)
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.data)
        else:
            h.update(json.dumps(part, sort_keys=True, default=str).encode())
    return h.hexdigest()


class _Memo:
    """Fingerprints of big arrays are computed once per state, not on every refresh."""

    def __init__(self, size: int = 8):
        self.size = size
        self.entries: list[tuple[tuple, object, str]] = []

    def get(self, key: tuple, owner, compute) -> str:
        for k, o, fp in self.entries:
            if k == key and o is owner:
                return fp
        fp = compute()
        self.entries = [(key, owner, fp)] + self.entries[: self.size - 1]
        return fp


_memo = _Memo()


def mesh_fingerprint(mesh) -> str | None:
    if mesh is None:
        return None
    return _memo.get(("mesh", id(mesh)), mesh, lambda: fingerprint(mesh.vertices, mesh.faces))


def _history_key(project: Project) -> tuple:
    h = project.history
    last = h.edits[h.position - 1] if h.position else None
    return (id(project.cloud), h.position, len(h.edits), id(last))


def cloud_fingerprint(project: Project) -> str | None:
    """The kept, corrected points and their labels: what meshing and the GP read."""
    if project.cloud is None:
        return None
    names = [(c.id, c.name) for c in project.components]

    def compute():
        layers = project.layers
        return fingerprint(layers["points"], layers["keep"], layers["component"], names)

    return _memo.get(("cloud",) + _history_key(project) + (json.dumps(names),), project, compute)


def inputs_for(project: Project, step: str) -> str | None:
    """The fingerprint a result of ``step`` made now would record (None: nothing to make it from)."""
    if step == MESHING:
        return cloud_fingerprint(project)
    if step == UNCERTAINTY:
        mesh = project.meshes.get(FINAL_MESH)
        return None if mesh is None else fingerprint(mesh_fingerprint(mesh), cloud_fingerprint(project))
    if step == PLAN:
        mesh = project.meshes.get(FINAL_MESH)
        if mesh is None:
            return None
        variance = arrays(project, UNCERTAINTY).get("variance")
        parts = [mesh_fingerprint(mesh), None if variance is None else fingerprint(variance)]
        levels = _site(project).levels()
        if levels != Site().levels():  # water levels other than the defaults bound the views
            parts.append(levels)
        return fingerprint(*parts)
    if step == EXPORT:
        mission = meta(project, PLAN).get("mission")
        if mission is None:
            return None
        origin = _site(project).origin()  # the exports place the mission at the project's origin
        return fingerprint(mission) if origin is None else fingerprint(mission, origin.to_dict())
    raise ValueError(f"no result is recorded for step {step!r}")


def _site(project: Project) -> Site:
    """The project's site for the fingerprints (a damaged one counts as the defaults
    here; the Planner and the exports say what is wrong with it)."""
    try:
        return site_of(project)
    except InputError:
        return Site()


def stamp(meta: dict, inputs: str | None) -> dict:
    """``meta`` with the inputs fingerprint the result was made from."""
    out = dict(meta)
    out["inputs"] = inputs
    return out


# -- the closed mesh -------------------------------------------------------------------
def store_meshing(project: Project, final, component_meshes: dict, settings: dict, report: dict,
                  inputs: str | None) -> None:
    """The closed mesh and the component meshes replace earlier ones; ``inputs``
    is :func:`inputs_for` (project, MESHING) taken when the meshing started."""
    for name in [n for n in project.meshes if n.startswith(COMPONENT_PREFIX) or n == FINAL_MESH]:
        del project.meshes[name]
    for name, mesh in component_meshes.items():
        project.meshes[COMPONENT_PREFIX + name] = mesh
    project.meshes[FINAL_MESH] = final
    points = None if project.cloud is None else int(project.layers["keep"].sum())
    project.results[MESHING] = {"meta": stamp({"settings": settings, "report": report, "origin": "meshed",
                                               "points": points}, inputs), "arrays": {}}
    project.dirty = True


def store_imported_model(project: Project, mesh, source: str, import_transform: dict | None = None) -> None:
    """An opened or dropped mesh (``source``: its file) becomes the model the
    Uncertainty and Planner steps use, in place of a meshed one (the component
    meshes of that meshing go with it). It is made from no survey data, so it
    never goes stale when points are cropped; meshing the survey later
    replaces it. ``import_transform``: how the file was brought into the hull
    frame (core/io/import_transform.py), recorded with it."""
    for name in [n for n in project.meshes if n.startswith(COMPONENT_PREFIX) or n == FINAL_MESH]:
        del project.meshes[name]
    project.meshes[FINAL_MESH] = mesh
    project.results[MESHING] = {"meta": {"origin": "imported", "source": str(source), "name": Path(source).name,
                                         "triangles": int(mesh.n_triangles), "inputs": None,
                                         "import_transform": import_transform}, "arrays": {}}
    project.dirty = True


def model_origin(project: Project) -> dict | None:
    """Where the final mesh came from: {"origin": "imported", "name": file name}
    or {"origin": "meshed", "points": kept points}; None without a final mesh."""
    if FINAL_MESH not in project.meshes:
        return None
    made = meta(project, MESHING)
    if made.get("origin") == "imported":
        return {"origin": "imported", "name": made.get("name") or Path(made.get("source", "")).name,
                "triangles": made.get("triangles")}
    if not has(project, MESHING):
        return {"origin": "imported", "name": None, "triangles": None}
    return {"origin": "meshed", "points": made.get("points")}


def model_sentence(project: Project) -> str | None:
    """'Model imported from hull.stl.' or 'Meshed from 12,345 kept points.' (None: no model)."""
    origin = model_origin(project)
    if origin is None:
        return None
    if origin["origin"] == "imported":
        return f"Model imported from {origin['name']}." if origin["name"] else "The closed mesh was imported."
    return f"Meshed from {origin['points']:,} kept points." if origin.get("points") else "Meshed from the survey."


def store_plan(project: Project, mission: dict, figures: dict, arrays: dict, settings: dict,
               inputs: str | None) -> None:
    """A new plan replaces the old one and the old one's waypoint edits (undoing
    an edit of the old plan would mix two plans)."""
    project.forget_result_edits(PLAN)
    project.results[PLAN] = {"meta": stamp({"settings": settings, "figures": figures, "mission": mission,
                                            "unchecked_legs": []}, inputs), "arrays": dict(arrays)}
    project.dirty = True


def record_export(project: Project, path, fmt: str) -> None:
    """Remember that the current mission was written to ``path`` (the Export step is done)."""
    inputs = inputs_for(project, EXPORT)
    entry = meta(project, EXPORT)
    files = [f for f in entry.get("files", []) if entry.get("inputs") == inputs and f.get("path") != str(path)]
    files.append({"path": str(path), "format": fmt})
    project.results[EXPORT] = {"meta": {"inputs": inputs, "files": files}, "arrays": {}}
    project.dirty = True


def meshing_report(project: Project) -> dict | None:
    """The quality report of the last meshing (None: imported or not meshed)."""
    return meta(project, MESHING).get("report")


# -- the uncertainty -----------------------------------------------------------------------
def store_uncertainty(project: Project, meta_: dict, arrays_: dict, inputs: str | None = None) -> None:
    """The variance replaces the old one; ``inputs`` is inputs_for(project, UNCERTAINTY)
    taken when the computation started (now when None)."""
    _put(project, UNCERTAINTY, stamp(meta_, inputs_for(project, UNCERTAINTY) if inputs is None else inputs), arrays_)


def uncertainty(project: Project) -> tuple[dict, dict] | None:
    """(meta, arrays) of the stored uncertainty, None when there is none."""
    entry = project.results.get(UNCERTAINTY)
    if not entry:
        return None
    return entry.get("meta") or {}, entry.get("arrays") or {}


def variance(project: Project) -> np.ndarray | None:
    """The stored variance per final-mesh vertex, None when there is none."""
    return arrays(project, UNCERTAINTY).get("variance")


def uncertainty_settings(project: Project) -> dict:
    return meta(project, UNCERTAINTY).get("settings") or {}


# -- the plan ---------------------------------------------------------------------------
def plan(project: Project) -> dict:
    """The plan's meta: settings, figures, mission (a dict), unchecked_legs..."""
    return meta(project, PLAN)


def plan_arrays(project: Project) -> dict:
    return arrays(project, PLAN)


def has_plan(project: Project) -> bool:
    return "mission" in plan(project)


def replace_plan(project: Project, new_meta: dict, label: str):
    """Replace the plan's meta as one undoable edit (a waypoint edit); the Edit."""
    return project.replace_result_meta(PLAN, new_meta, "plan", label)


def mission_document(project: Project) -> dict | None:
    """The plan's mission as its JSON document (core/mission/mission.py), None before a plan."""
    return plan(project).get("mission")


# -- the export ---------------------------------------------------------------------------
def exported_files(project: Project) -> list[dict]:
    return list(meta(project, EXPORT).get("files") or [])


# -- the site ----------------------------------------------------------------------------
def site_of(project: Project) -> Site:
    """The project's site (the defaults when none was set); InputError when the stored one is damaged."""
    return Site.from_dict(meta(project, SITE) or None)


def has_site(project: Project) -> bool:
    return has(project, SITE)


def store_site(project: Project, site: Site) -> bool:
    """Keep ``site`` with the project; True when it changed anything."""
    if has_site(project) and site_of(project) == site:
        return False
    _put(project, SITE, site.to_dict())
    return True


# -- the evaluation ------------------------------------------------------------------------
def store_evaluation(project: Project, rows: list[dict], summary: dict, settings: dict) -> None:
    """A rule comparison (core/planning/evaluation.py's rows: rule, seed, mission_time_s,
    reduction_pct, coverage_pct...) replaces the old one; made on the plan's inputs."""
    clean = [{k: (v.item() if isinstance(v, np.generic) else v) for k, v in r.items()} for r in rows]
    _put(project, EVALUATION, stamp({"rows": clean, "summary": summary, "settings": settings},
                                    inputs_for(project, PLAN)))


def evaluation_rows(project: Project) -> list[dict]:
    """The stored comparison's rows that can be drawn (empty when there is none)."""
    rows = meta(project, EVALUATION).get("rows") or []
    return [r for r in rows if isinstance(r, dict) and "rule" in r and "mission_time_s" in r]


# -- the 3-D view's layers (the GUI's layer list) ----------------------------------
VIEW_LAYERS = "view_layers"


def view_layers(project: Project) -> dict[str, dict]:
    """Each layer's stored look, ``{name: {"visible": bool, "opacity": 0..1}}`` (layers
    not listed are shown as drawn); damaged entries are left out."""
    styles = {}
    for name, style in dict(meta(project, VIEW_LAYERS).get("layers") or {}).items():
        try:
            styles[str(name)] = {"visible": bool(style.get("visible", True)),
                                 "opacity": min(max(float(style.get("opacity", 1.0)), 0.0), 1.0)}
        except (AttributeError, TypeError, ValueError):
            continue
    return styles


def store_view_layers(project: Project, styles: dict[str, dict]) -> bool:
    """Keep the layers' look with the project; True when it changed anything."""
    layers = {str(k): {"visible": bool(v.get("visible", True)), "opacity": float(v.get("opacity", 1.0))}
              for k, v in styles.items()}
    if view_layers(project) == layers:
        return False
    _put(project, VIEW_LAYERS, {"layers": layers})
    return True
