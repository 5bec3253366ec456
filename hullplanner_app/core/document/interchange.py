"""The work back out to CloudCompare, MeshLab or CAD: the kept cloud and the meshes as files.

``hullplanner export-cloud`` / ``export-mesh`` and File > Export use these, so the
GUI and the CLI write the same files: the kept cloud as PLY (every attribute) or
LAS/LAZ (intensity, other attributes as extra dimensions), each mesh as PLY (with
its attributes and component names), OBJ or binary STL. Writes are atomic.
"""

from __future__ import annotations

import re
from pathlib import Path

from hullplanner_app.core.base.atomic import check_writable, make_folder
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.io.fileio import CLOUD_WRITE_EXTENSIONS, MESH_WRITE_EXTENSIONS, write_cloud, write_mesh
from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.document.project import Project
from hullplanner_app.core.document.results import COMPONENT_PREFIX, FINAL_MESH


def _target(path, extensions, what: str) -> tuple[Path, str]:
    """``path`` and its extension, refused unless it is one of ``extensions`` and writable."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in extensions:
        raise InputError(f"cannot be written: {what} {', '.join(extensions)}, not '{ext or 'no extension'}'", path)
    check_writable(path)
    return path, ext


def export_cloud(project: Project, path) -> dict:
    """Write the project's kept points (after cleaning and alignment) to ``path``."""
    path, ext = _target(path, CLOUD_WRITE_EXTENSIONS, "the cloud is written as")
    cloud = project.kept_cloud()
    if cloud is None:
        raise InputError("the project holds no point cloud to export")
    if not len(cloud):
        raise InputError("the project keeps no point (every point was removed by the cleaning), so there is "
                         "nothing to export")
    write_cloud(path, cloud)
    return {"out": str(path), "format": ext[1:], "points": len(cloud), "points_total": len(project.cloud),
            "attributes": sorted(cloud.attributes)}


def component_meshes(project: Project) -> dict[str, TriangleMesh]:
    """The per-component meshes of the last meshing, by component name."""
    return {name[len(COMPONENT_PREFIX):]: mesh for name, mesh in project.meshes.items()
            if name.startswith(COMPONENT_PREFIX)}


def pick_mesh(project: Project, component: str | None = None, source=None) -> tuple[str, TriangleMesh]:
    """(name, mesh): the final mesh, or the component (or any stored mesh) called ``component``."""
    if component is None:
        if FINAL_MESH in project.meshes:
            return FINAL_MESH, project.meshes[FINAL_MESH]
        if len(project.meshes) == 1:
            return next(iter(project.meshes.items()))
        raise InputError("has no final mesh yet; make one with `hullplanner mesh` (or the Meshing panel)"
                         + (f", or pick one of its meshes with --component ({_names(project)})"
                            if project.meshes else ""), source)
    for name in (COMPONENT_PREFIX + component, component):
        if name in project.meshes:
            return name, project.meshes[name]
    raise InputError(f"has no mesh called {component!r}" + (f" (it holds: {_names(project)})" if project.meshes
                                                             else " (it holds no mesh yet)"), source)


def _names(project: Project) -> str:
    return ", ".join(n[len(COMPONENT_PREFIX):] if n.startswith(COMPONENT_PREFIX) else n for n in project.meshes)


def export_mesh(mesh: TriangleMesh, path) -> dict:
    """Write one mesh as .ply, .obj or .stl."""
    path, ext = _target(path, MESH_WRITE_EXTENSIONS, "meshes are written as")
    write_mesh(path, mesh)
    return {"out": str(path), "format": ext[1:], "vertices": len(mesh.vertices), "triangles": mesh.n_triangles}


def export_components(project: Project, folder, extension: str = ".ply", source=None) -> list[dict]:
    """Write each component mesh into ``folder`` as NAME.EXT (spaces and odd characters as '_')."""
    meshes = component_meshes(project)
    if not meshes:
        raise InputError("has no component meshes yet; mesh it with `hullplanner mesh` (or the Meshing panel)",
                         source)
    extension = extension if extension.startswith(".") else "." + extension
    folder = make_folder(folder)
    return [export_mesh(mesh, folder / f"{file_stem(name)}{extension}") for name, mesh in meshes.items()]


def file_stem(name: str) -> str:
    """A component name as a portable file name: 'port blade 1' -> 'port_blade_1'."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "component"
