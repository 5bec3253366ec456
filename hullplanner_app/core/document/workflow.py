"""Where a project stands in the job: survey, clean, components, mesh, uncertainty, plan, export.

Each result a step makes (the closed mesh, the variance, the plan, the exported
files) records a fingerprint of the inputs it was made from, under the key
``"inputs"`` of its meta (core/document/results.py owns the results and their
fingerprints). A step is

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

from dataclasses import dataclass

from hullplanner_app.core.document.project import UNASSIGNED, Project
from hullplanner_app.core.document.results import (EXPORT, FINAL_MESH, MESHING, PLAN, UNCERTAINTY, arrays,
                                                   exported_files, has_plan, inputs_for, meta, model_origin,
                                                   model_sentence)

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
        """The step's mark in the step bar and the panel tabs: done ✓, stale ⚠, ready •,
        waiting ○ (an open circle: "…" read as a name cut off)."""
        return {DONE: "✓", STALE: "⚠", READY: "•", WAITING: "○"}[self.status]


# -- the states --------------------------------------------------------------------------
def _result_state(project: Project, step: str, name: str, title: str, made: bool, what: str,
                  upstream_done: bool, waiting_for: str) -> StepState:
    if made:
        recorded = meta(project, name).get("inputs")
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
    have_var = "variance" in arrays(project, UNCERTAINTY)
    unc_state = _result_state(project, "uncertainty", UNCERTAINTY, titles["uncertainty"], have_var, "The variance",
                              have_mesh and cloud is not None, "a closed mesh and a cleaned survey")
    if have_mesh and cloud is None and not have_var:
        unc_state = StepState("uncertainty", titles["uncertainty"], WAITING, NO_SURVEY_SENTENCE)
    out.append(unc_state)
    have_plan = has_plan(project)
    out.append(_result_state(project, "plan", PLAN, titles["plan"], have_plan, "The plan", have_mesh,
                             "a closed mesh"))
    exported = bool(exported_files(project))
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
