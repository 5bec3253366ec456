"""Open whatever the operator hands us: a project, a survey folder, a cloud or a mesh."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hullplanner_app.core.errors import InputError
from hullplanner_app.core.geometry import PointCloud, TriangleMesh
from hullplanner_app.core.project import PROJECT_SUFFIX, Project
from hullplanner_app.core.survey import MANIFEST_FILE, SPECKLE


@dataclass
class Document:
    """What a file turned out to be; ``warning`` is a sentence to show but not refuse on."""

    kind: str  # "project", "survey", "cloud" or "mesh"
    path: Path
    project: Project | None = None
    cloud: PointCloud | None = None
    mesh: TriangleMesh | None = None
    warning: str | None = None


def is_survey(path: Path) -> bool:
    return path.name == MANIFEST_FILE or (path.is_dir() and (path / MANIFEST_FILE).exists())


def open_document(path: str | os.PathLike, units: str = "m") -> Document:
    """Read ``path`` by its kind; raises InputError with one sentence if it cannot."""
    from hullplanner_app.core.fileio import extent_warning, read_any

    path = Path(path)
    if not path.exists():
        raise InputError("does not exist", path)
    if path.suffix.lower() == PROJECT_SUFFIX:
        return Document("project", path, project=Project.load(path))
    if is_survey(path):
        project = Project.from_survey_folder(path)
        return Document("survey", path, project=project,
                        warning=extent_warning(project.cloud.points, "m") if project.cloud is not None else None)
    if path.is_dir():
        raise InputError(f"is a folder without a {MANIFEST_FILE}, so it is not a survey", path)
    kind, data = read_any(path, units=units)
    if kind == "mesh":
        return Document("mesh", path, mesh=data, warning=extent_warning(data.vertices, units))
    project = Project(path.stem)
    project.set_cloud(data)
    project.source = {"cloud": str(path), "units": units}
    project.dirty = False
    return Document("cloud", path, project=project, cloud=data, warning=extent_warning(data.points, units))


def describe(path: str | os.PathLike, units: str = "m") -> dict:
    """Figures about a file, for ``hullplanner info``."""
    doc = open_document(path, units)
    out: dict = {"file": str(doc.path), "kind": doc.kind}
    if doc.mesh is not None:
        lo, hi = doc.mesh.bounds()
        out.update(vertices=len(doc.mesh.vertices), triangles=doc.mesh.n_triangles,
                   bbox_m=[round(float(v), 4) for v in hi - lo])
    project = doc.project
    if project is not None:
        if project.cloud is not None:
            lo, hi = project.cloud.bounds()
            out.update(points=len(project.cloud), points_kept=int(project.layers["keep"].sum()),
                       bbox_m=[round(float(v), 4) for v in hi - lo],
                       attributes=sorted(project.cloud.attributes))
            truth = project.cloud.attributes.get("truth")
            if truth is not None:
                out["noise_fraction"] = round(float(np.mean(truth >= SPECKLE)), 4)
        if project.survey is not None:
            out["frames"] = project.survey.n_frames
        out["edits"] = len(project.history.edits)
        out["meshes"] = sorted(project.meshes)
        if project.ground_truth is not None:
            out["ground_truth_triangles"] = project.ground_truth.n_triangles
        from hullplanner_app.core.site import has_site, site_of
        from hullplanner_app.core.workflow import model_sentence

        if model_sentence(project):
            out["model"] = model_sentence(project)
        if has_site(project):
            out["site"] = site_of(project).to_dict()
    if doc.warning:
        out["warning"] = doc.warning
    return out
