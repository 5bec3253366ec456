"""Open whatever the operator hands us: a project, a survey folder, a cloud or a mesh."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh
from hullplanner_app.core.document.project import PROJECT_SUFFIX, Project
from hullplanner_app.core.document.results import has_site, model_sentence, site_of
from hullplanner_app.core.io.fileio import extent_warning, read_any
from hullplanner_app.core.io.import_transform import ImportTransform, transform_cloud, transform_mesh
from hullplanner_app.core.survey.survey import MANIFEST_FILE, SPECKLE


@dataclass
class Document:
    """What a file turned out to be; ``warning`` is a sentence to show but not refuse on."""

    kind: str  # "project", "survey", "cloud" or "mesh"
    path: Path
    project: Project | None = None
    cloud: PointCloud | None = None
    mesh: TriangleMesh | None = None
    warning: str | None = None
    import_transform: dict | None = None  # units, axes and matrix a cloud or mesh was read with


def is_survey(path: Path) -> bool:
    return path.name == MANIFEST_FILE or (path.is_dir() and (path / MANIFEST_FILE).exists())


def open_document(path: str | os.PathLike, units="m") -> Document:
    """Read ``path`` by its kind; raises InputError with one sentence if it cannot.

    ``units`` is a unit name or an ImportTransform (units, axes, 4x4 matrix) for a
    cloud or mesh file; it is recorded in the project (``source["import_transform"]``).
    A project or survey is already in metres in the hull frame: it takes none."""
    path = Path(path)
    transform = ImportTransform.coerce(units)
    if not path.exists():
        raise InputError("does not exist", path)
    if path.suffix.lower() == PROJECT_SUFFIX or is_survey(path):
        if not transform.is_identity:
            kind = "project" if path.suffix.lower() == PROJECT_SUFFIX else "survey"
            raise InputError(f"is a {kind}, already in metres in the hull frame, so it takes no --units, --axes "
                             "or --transform (they apply to cloud and mesh files)", path)
    if path.suffix.lower() == PROJECT_SUFFIX:
        return Document("project", path, project=Project.load(path))
    if is_survey(path):
        project = Project.from_survey_folder(path)
        return Document("survey", path, project=project,
                        warning=extent_warning(project.cloud.points, "m") if project.cloud is not None else None)
    if path.is_dir():
        raise InputError(f"is a folder without a {MANIFEST_FILE}, so it is not a survey", path)
    kind, data = read_any(path, units=transform)
    record = transform.record(path)
    if kind == "mesh":
        return Document("mesh", path, mesh=data, warning=extent_warning(data.vertices, transform.units),
                        import_transform=record)
    project = Project(path.stem)
    project.set_cloud(data)
    project.source = {"cloud": str(path), "units": transform.units, "import_transform": record}
    project.dirty = False
    return Document("cloud", path, project=project, cloud=data, warning=extent_warning(data.points, transform.units),
                    import_transform=record)


def reimport(doc: Document, transform) -> Document:
    """``doc`` (a cloud or mesh read in metres in the hull frame) as if it had been read with
    ``transform``: the GUI reads the file once, asks the import options with the extent in
    hand, then applies them here."""
    transform = ImportTransform.coerce(transform)
    if doc.kind not in ("cloud", "mesh"):
        return doc
    record = transform.record(doc.path)
    affine = transform.affine()
    if doc.kind == "mesh":
        mesh = doc.mesh if transform.is_identity else transform_mesh(doc.mesh, affine)
        return Document("mesh", doc.path, mesh=mesh, warning=extent_warning(mesh.vertices, transform.units),
                        import_transform=record)
    cloud = doc.cloud if transform.is_identity else transform_cloud(doc.cloud, affine)
    project = Project(doc.path.stem)
    project.set_cloud(cloud)
    project.source = {"cloud": str(doc.path), "units": transform.units, "import_transform": record}
    project.dirty = False
    return Document("cloud", doc.path, project=project, cloud=cloud,
                    warning=extent_warning(cloud.points, transform.units), import_transform=record)


def describe(path: str | os.PathLike, units="m") -> dict:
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
        if model_sentence(project):
            out["model"] = model_sentence(project)
        if has_site(project):
            out["site"] = site_of(project).to_dict()
    record = doc.import_transform or (project.source.get("import_transform") if project is not None else None)
    if record:
        out["import_transform"] = record
    if doc.warning:
        out["warning"] = doc.warning
    return out
