"""Where a project stands in the job: survey, clean, components, mesh, uncertainty, plan, export.

Each result a step makes (the closed mesh, the variance, the plan, the exported
files) records a fingerprint of the inputs it was made from, under the key
``"inputs"`` of its ``Project.results`` meta. A step is

* ``done`` when its result exists and its inputs are still the project's current ones;
* ``stale`` when its result exists but an earlier step changed since (the operator
  cropped more points after meshing, re-meshed after the variance, edited the
  plan after exporting it) — the result is kept and shown, never silently dropped;
* ``ready`` when it can be run now;
* ``waiting`` when an earlier step it needs is not done yet.

Undoing back to the state a result was made from makes it ``done`` again: the
fingerprint is of the data, not of the edit count.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hullplanner_app.core.document.project import UNASSIGNED, Project
from hullplanner_app.core.survey.site import Site, site_of

FINAL_MESH = "final mesh"
COMPONENT_PREFIX = "component: "
MESHING, UNCERTAINTY, PLAN, EXPORT = "meshing", "uncertainty", "plan", "export"

DONE, STALE, READY, WAITING = "done", "stale", "ready", "waiting"
NO_SURVEY_SENTENCE = ("The uncertainty needs survey points and this project has only the model, so only the "
                      "coverage and random rules are available; open the survey too for the others.")
STEPS = (("survey", "Survey"), ("clean", "Clean"), ("components", "Components"), ("mesh", "Mesh"),
         ("uncertainty", "Uncertainty"), ("plan", "Plan"), ("export", "Export"))


@dataclass(frozen=True)
class StepState:
    step: str
    title: str
    status: str  # done, stale, ready or waiting
    detail: str  # one sentence for the operator

    @property
    def symbol(self) -> str:
        return {DONE: "✓", STALE: "⚠", READY: "•", WAITING: "…"}[self.status]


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
        variance = project.results.get(UNCERTAINTY, {}).get("arrays", {}).get("variance")
        parts = [mesh_fingerprint(mesh), None if variance is None else fingerprint(variance)]
        levels = _site(project).levels()
        if levels != Site().levels():  # water levels other than the defaults bound the views
            parts.append(levels)
        return fingerprint(*parts)
    if step == EXPORT:
        mission = project.results.get(PLAN, {}).get("meta", {}).get("mission")
        if mission is None:
            return None
        origin = _site(project).origin()  # the exports place the mission at the project's origin
        return fingerprint(mission) if origin is None else fingerprint(mission, origin.to_dict())
    raise ValueError(f"no result is recorded for step {step!r}")


def _site(project: Project) -> Site:
    """The project's site for the fingerprints (a damaged one counts as the defaults
    here; the Planner and the exports say what is wrong with it)."""
    from hullplanner_app.core.base.errors import InputError

    try:
        return site_of(project)
    except InputError:
        return Site()


def stamp(meta: dict, inputs: str | None) -> dict:
    """``meta`` with the inputs fingerprint the result was made from."""
    out = dict(meta)
    out["inputs"] = inputs
    return out


# -- results that steps record ---------------------------------------------------------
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
    meta = project.results.get(MESHING, {}).get("meta", {})
    if meta.get("origin") == "imported":
        return {"origin": "imported", "name": meta.get("name") or Path(meta.get("source", "")).name,
                "triangles": meta.get("triangles")}
    if MESHING not in project.results:
        return {"origin": "imported", "name": None, "triangles": None}
    return {"origin": "meshed", "points": meta.get("points")}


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
    entry = project.results.get(EXPORT, {}).get("meta", {})
    files = [f for f in entry.get("files", []) if entry.get("inputs") == inputs and f.get("path") != str(path)]
    files.append({"path": str(path), "format": fmt})
    project.results[EXPORT] = {"meta": {"inputs": inputs, "files": files}, "arrays": {}}
    project.dirty = True


# -- the states --------------------------------------------------------------------------
def _result_state(project: Project, step: str, name: str, title: str, made: bool, what: str,
                  upstream_done: bool, waiting_for: str) -> StepState:
    meta = project.results.get(name, {}).get("meta", {})
    if made:
        recorded = meta.get("inputs")
        if recorded is not None and recorded != inputs_for(project, name):
            return StepState(step, title, STALE, f"{what} was made before an earlier step changed; run it again.")
        return StepState(step, title, DONE, f"{what} is up to date.")
    if upstream_done:
        return StepState(step, title, READY, f"Ready: {waiting_for} is done.")
    return StepState(step, title, WAITING, f"Waiting for {waiting_for}.")


def step_states(project: Project) -> list[StepState]:
    """The seven steps in order, each done, stale, ready or waiting."""
    titles = dict(STEPS)
    out = []
    cloud = project.cloud
    if cloud is None:
        out.append(StepState("survey", titles["survey"], READY, "Open a survey, a point cloud or a project."))
        for step in ("clean", "components"):
            out.append(StepState(step, titles[step], WAITING, "Waiting for a survey."))
    else:
        keep = project.layers["keep"]
        out.append(StepState("survey", titles["survey"], DONE, f"{len(cloud):,} points loaded."))
        cleaned = any(e.layer in ("keep", "points") for e in project.history.edits[:project.history.position])
        kept = int(keep.sum())
        out.append(StepState("clean", titles["clean"], DONE if cleaned else READY,
                             f"{kept:,} of {len(cloud):,} points kept." if cleaned
                             else "Nothing removed yet: run the filters or crop by hand."))
        labelled = (project.layers["component"] != UNASSIGNED) & keep
        n_lab = int(labelled.sum())
        out.append(StepState("components", titles["components"], DONE if n_lab else READY,
                             f"{n_lab:,} of {kept:,} kept points labelled." if n_lab
                             else "No point labelled yet: Auto partition gives a first split."))
    have_mesh = FINAL_MESH in project.meshes
    mesh_state = _result_state(project, "mesh", MESHING, titles["mesh"], have_mesh, "The closed mesh",
                               cloud is not None and out[2].status == DONE, "labelled components")
    origin = model_origin(project)
    if origin is not None and origin["origin"] == "imported":
        mesh_state = StepState("mesh", titles["mesh"], DONE, model_sentence(project))
    elif mesh_state.status == DONE:
        mesh_state = StepState("mesh", titles["mesh"], DONE, f"The closed mesh is up to date. {model_sentence(project)}")
    out.append(mesh_state)
    have_var = "variance" in project.results.get(UNCERTAINTY, {}).get("arrays", {})
    unc_state = _result_state(project, "uncertainty", UNCERTAINTY, titles["uncertainty"], have_var, "The variance",
                              have_mesh and cloud is not None, "a closed mesh and a cleaned survey")
    if have_mesh and cloud is None and not have_var:
        unc_state = StepState("uncertainty", titles["uncertainty"], WAITING, NO_SURVEY_SENTENCE)
    out.append(unc_state)
    have_plan = "mission" in project.results.get(PLAN, {}).get("meta", {})
    out.append(_result_state(project, "plan", PLAN, titles["plan"], have_plan, "The plan", have_mesh,
                             "a closed mesh"))
    exported = bool(project.results.get(EXPORT, {}).get("meta", {}).get("files"))
    export_state = _result_state(project, "export", EXPORT, titles["export"], exported, "The exported mission",
                                 have_plan, "a plan")
    if export_state.status == STALE:
        export_state = StepState("export", titles["export"], STALE,
                                 "The plan changed after it was exported; export it again.")
    out.append(export_state)
    # a stale step makes every later made result stale too: it was built on out-of-date data
    for i, state in enumerate(out):
        if state.status == STALE:
            for j in range(i + 1, len(out)):
                if out[j].status == DONE:
                    out[j] = StepState(out[j].step, out[j].title, STALE,
                                       f"Built on the {state.title.lower()} step, which is out of date.")
            break
    return out
