"""The project document: all the state of one inspection job, and its file.

A project holds the survey (frames and poses), the fused point cloud with its
per-point attributes, per-point layers that edits change (``keep`` for cleaning,
``component`` for labels, ``points`` for the positions themselves, which the
navigation drift correction moves), the edit history, the meshes, and result sections that
later steps fill (uncertainty, plan, mission). Edits are data: an edit sets the
values of one layer at some points and remembers the old ones, so undo, redo,
save and replay are one mechanism.

The file is a zip (``.hullproj``) holding ``manifest.json`` and ``.npy`` arrays.
It never holds pickles and is read with ``allow_pickle=False``; entries that
point outside the archive are refused. Writes are atomic.
"""

from __future__ import annotations

import copy
import io
import json
import os
import posixpath
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hullplanner_app import __version__
from hullplanner_app.core.base.atomic import atomic_write
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud, TriangleMesh
from hullplanner_app.core.io.fileio import read_cloud, read_mesh
from hullplanner_app.core.io.import_transform import transform_cloud, transform_mesh
from hullplanner_app.core.survey.survey import (CLOUD_FILE, GROUND_TRUTH_FILE, MANIFEST_FILE, SonarConfig, Survey,
                                                check_arrays, json_default, safe_name)

PROJECT_FORMAT = "hullplanner-project"
PROJECT_VERSION = 1
PROJECT_SUFFIX = ".hullproj"
MANIFEST = "manifest.json"
UNASSIGNED = -1
# An edit whose layer starts with this replaces a result's "meta" (the plan's
# mission after a waypoint edit) instead of values of a per-point layer.
RESULT_EDIT_PREFIX = "results/"
# An edit of this layer moves the whole project (cloud, sensor positions, meshes) by
# the 4x4 matrix in its params (Edit > Apply Transformation); undo applies the inverse.
TRANSFORM_EDIT = "transform"

DEFAULT_COMPONENTS = [("hull", (0.35, 0.55, 0.85)), ("shaft", (0.85, 0.35, 0.3)),
                      ("propeller", (0.95, 0.7, 0.2)), ("rudder", (0.3, 0.75, 0.45))]


@dataclass
class Component:
    """A part of the ship that is meshed on its own (hull, rudder, shaft, propeller...)."""

    id: int
    name: str
    color: tuple[float, float, float]


@dataclass
class Edit:
    """Layer ``layer`` set to ``new`` at ``index`` (it held ``old`` before)."""

    kind: str
    layer: str
    index: np.ndarray
    old: np.ndarray
    new: np.ndarray
    label: str = ""
    params: dict = field(default_factory=dict)


class EditHistory:
    """Unlimited undo and redo over a list of edits; ``position`` edits are applied."""

    def __init__(self, edits: list[Edit] | None = None, position: int | None = None):
        self.edits: list[Edit] = list(edits or [])
        self.position = len(self.edits) if position is None else position

    @property
    def can_undo(self) -> bool:
        return self.position > 0

    @property
    def can_redo(self) -> bool:
        return self.position < len(self.edits)

    def push(self, edit: Edit) -> None:
        del self.edits[self.position:]
        self.edits.append(edit)
        self.position += 1

    def undo_edit(self) -> Edit | None:
        if not self.can_undo:
            return None
        self.position -= 1
        return self.edits[self.position]

    def redo_edit(self) -> Edit | None:
        if not self.can_redo:
            return None
        self.position += 1
        return self.edits[self.position - 1]


class Project:
    """One inspection job. See the module docstring."""

    LAYERS = {"keep": (np.bool_, True), "component": (np.int16, UNASSIGNED)}

    def __init__(self, name: str = "Untitled"):
        self.name = name
        self.path: Path | None = None
        self.survey: Survey | None = None
        self.cloud: PointCloud | None = None
        self.layers: dict[str, np.ndarray] = {}
        self.components: list[Component] = [Component(i, n, c) for i, (n, c) in enumerate(DEFAULT_COMPONENTS)]
        self.history = EditHistory()
        self.meshes: dict[str, TriangleMesh] = {}
        self.ground_truth: TriangleMesh | None = None
        self.results: dict[str, dict] = {}  # name -> {"meta": {...}, "arrays": {name: ndarray}}
        self.source: dict = {}
        self.dirty = False

    # -- building -----------------------------------------------------------
    @classmethod
    def from_survey_folder(cls, path: str | os.PathLike) -> "Project":
        """A new project from a survey folder (``survey.json``, frames, cloud, truth)."""
        survey = Survey.load(path)
        folder = Path(survey.meta["folder"])
        project = cls(folder.name)
        project.survey = survey
        manifest = folder / MANIFEST_FILE  # the files it names must lie in its folder (no path traversal)
        cloud_path = folder / safe_name(survey.meta.get("cloud", CLOUD_FILE), manifest)
        if cloud_path.exists():
            cloud = read_cloud(cloud_path)
        else:
            cloud = survey.extract_points(int(survey.meta.get("min_intensity", 35)))
        project.set_cloud(cloud)
        truth_path = folder / safe_name(survey.meta.get("ground_truth", GROUND_TRUTH_FILE), manifest)
        if truth_path.exists():
            project.ground_truth = read_mesh(truth_path)
        project.source = {"survey": str(folder)}
        project.dirty = False  # nothing the operator made yet
        return project

    def set_cloud(self, cloud: PointCloud) -> None:
        """Replace the cloud; layers start fresh (everything kept, nothing labelled)."""
        self.cloud = cloud
        n = len(cloud)
        self.layers = {name: np.full(n, default, dtype) for name, (dtype, default) in self.LAYERS.items()}
        self.layers["points"] = cloud.points  # the same array: position edits move the cloud itself
        self.history = EditHistory()
        self.dirty = True

    # -- edits --------------------------------------------------------------
    def set_layer(self, layer: str, index: np.ndarray, values, kind: str, label: str = "",
                  params: dict | None = None) -> Edit | None:
        """Record and apply an edit; returns None when it would change nothing."""
        if layer not in self.layers:
            raise KeyError(f"unknown layer {layer!r}")
        target = self.layers[layer]
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        index = index.astype(np.int32 if len(target) < 2**31 else np.int64)
        values = np.asarray(values, dtype=target.dtype)
        new = np.broadcast_to(values, index.shape) if values.ndim == 0 else values
        changed = target[index] != new
        if changed.ndim > 1:  # a row changes when any of its values does (point positions)
            changed = changed.reshape(len(index), -1).any(axis=1)
        index, new = index[changed], np.array(new[changed])
        if len(index) == 0:
            return None
        edit = Edit(kind, layer, index, target[index].copy(), new, label, dict(params or {}))
        target[index] = new
        self.history.push(edit)
        self.dirty = True
        return edit

    def replace_layer(self, layer: str, values: np.ndarray, kind: str, label: str = "",
                      params: dict | None = None) -> Edit | None:
        """Record the change from the current layer to ``values`` (a full array) as one edit."""
        values = np.asarray(values, dtype=self.layers[layer].dtype)
        differs = values != self.layers[layer]
        changed = np.flatnonzero(differs.reshape(len(differs), -1).any(axis=1))
        return self.set_layer(layer, changed, values[changed], kind, label, params)

    def replace_result_meta(self, name: str, meta: dict, kind: str, label: str = "") -> Edit | None:
        """Record replacing ``results[name]["meta"]`` by ``meta`` (JSON-able) as one
        undoable edit; the result's arrays stay. None when nothing would change.
        The old and new metas live in the edit's params, so the edit is saved
        and undone like any other."""
        entry = self.results.setdefault(name, {"meta": {}, "arrays": {}})
        old = copy.deepcopy(entry.get("meta", {}))
        if old == meta:
            return None
        empty = np.zeros(0, np.int32)
        edit = Edit(kind, RESULT_EDIT_PREFIX + name, empty, empty.copy(), empty.copy(), label,
                    {"old_meta": old, "new_meta": copy.deepcopy(meta)})
        entry["meta"] = copy.deepcopy(meta)
        self.history.push(edit)
        self.dirty = True
        return edit

    def forget_result_edits(self, name: str) -> int:
        """Drop the recorded edits of ``results[name]`` from the history (a new
        plan replaces the result, so undoing an edit of the old one would mix
        two plans); layer edits and their undo position are kept. Returns how
        many were dropped."""
        key = RESULT_EDIT_PREFIX + name
        kept, position = [], 0
        for i, edit in enumerate(self.history.edits):
            if edit.layer != key:
                kept.append(edit)
                position += i < self.history.position
        dropped = len(self.history.edits) - len(kept)
        self.history = EditHistory(kept, position)
        return dropped

    def apply_transform(self, matrix, label: str = "Apply transformation") -> Edit | None:
        """Move the cloud (points, sensor positions, normals), every mesh and the ground truth by
        the 4x4 affine ``matrix`` (metres, hull frame) as one undoable edit; None for the identity.
        Results made before (variance, plan) become stale through their fingerprints."""
        matrix = np.asarray(matrix, dtype=np.float64).reshape(4, 4)
        if np.array_equal(matrix, np.eye(4)):
            return None
        empty = np.zeros(0, np.int32)
        edit = Edit("transform", TRANSFORM_EDIT, empty, empty.copy(), empty.copy(), label,
                    {"matrix": matrix.tolist()})
        self._move(matrix)
        self.history.push(edit)
        self.dirty = True
        return edit

    def _move(self, matrix: np.ndarray) -> None:
        if self.cloud is not None:
            moved = transform_cloud(self.cloud, matrix)
            self.cloud.points[...] = moved.points  # in place: layers["points"] is the same array
            for key in ("sensor", "normal"):
                if key in moved.attributes:
                    self.cloud.attributes[key] = moved.attributes[key]
        self.meshes = {name: transform_mesh(mesh, matrix) for name, mesh in self.meshes.items()}
        if self.ground_truth is not None:
            self.ground_truth = transform_mesh(self.ground_truth, matrix)

    def _apply(self, edit: Edit, undo: bool) -> None:
        if edit.layer == TRANSFORM_EDIT:
            matrix = np.asarray(edit.params["matrix"], dtype=np.float64)
            self._move(np.linalg.inv(matrix) if undo else matrix)
        elif edit.layer.startswith(RESULT_EDIT_PREFIX):
            entry = self.results.setdefault(edit.layer[len(RESULT_EDIT_PREFIX):], {"meta": {}, "arrays": {}})
            entry["meta"] = copy.deepcopy(edit.params["old_meta" if undo else "new_meta"])
        else:
            self.layers[edit.layer][edit.index] = edit.old if undo else edit.new
        self.dirty = True

    def undo(self) -> Edit | None:
        edit = self.history.undo_edit()
        if edit is not None:
            self._apply(edit, undo=True)
        return edit

    def redo(self) -> Edit | None:
        edit = self.history.redo_edit()
        if edit is not None:
            self._apply(edit, undo=False)
        return edit

    def kept_cloud(self) -> PointCloud | None:
        if self.cloud is None:
            return None
        return self.cloud.subset(self.layers["keep"])

    # -- files --------------------------------------------------------------
    def save(self, path: str | os.PathLike | None = None) -> Path:
        """Write the project atomically; the previous file stays intact on failure."""
        target = Path(path) if path is not None else self.path
        if target is None:
            raise InputError("the project has no file name yet; use Save As")
        if target.suffix != PROJECT_SUFFIX:
            target = target.with_name(target.name + PROJECT_SUFFIX)
        self.snapshot(copy_arrays=False).write(target)
        self.path = target
        self.dirty = False
        return target

    def snapshot(self, copy_arrays: bool = True) -> "ProjectSnapshot":
        """Everything a save writes, taken now; with ``copy_arrays`` the arrays that
        edits change in place (the layers, the point positions) are copied, so the
        snapshot can be written on another thread while the operator keeps editing
        (autosave, Save). Everything else (the survey, the cloud's attributes, meshes,
        the history's arrays, results) is only ever replaced whole, so it is shared, not
        copied: the copy of a survey's sonar images held the GUI thread for 0.1-0.7 s
        (benchmarks/bench_gui.py). The project's path and unsaved mark are not touched."""
        writer = _ArchiveWriter(copy_arrays)
        manifest = {
            "format": PROJECT_FORMAT,
            "version": PROJECT_VERSION,
            "app_version": __version__,
            "saved": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "name": self.name,
            "source": self.source,
            "components": [{"id": c.id, "name": c.name, "color": list(c.color)} for c in self.components],
            "cloud": None if self.cloud is None else _cloud_entry(writer, "cloud", self.cloud),
            "layers": {k: writer.add(f"layers/{k}", v, in_place=True) for k, v in self.layers.items()
                       if k != "points"},
            "history": {
                "position": self.history.position,
                "edits": [{"kind": e.kind, "layer": e.layer, "label": e.label, "params": e.params,
                           "index": writer.add(f"history/{i}/index", e.index),
                           "old": writer.add(f"history/{i}/old", e.old),
                           "new": writer.add(f"history/{i}/new", e.new)}
                          for i, e in enumerate(self.history.edits)],
            },
            "meshes": {k: _mesh_entry(writer, f"meshes/{i}", m) for i, (k, m) in enumerate(self.meshes.items())},
            "ground_truth": None if self.ground_truth is None else _mesh_entry(writer, "ground_truth", self.ground_truth),
            "survey": None if self.survey is None else _survey_entry(writer, self.survey),
            "results": {k: {"meta": r.get("meta", {}),
                            "arrays": {a: writer.add(f"results/{k}/{a}", v) for a, v in r.get("arrays", {}).items()}}
                        for k, r in self.results.items()},
        }
        return ProjectSnapshot(writer, manifest)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Project":
        """Read a project; a damaged file or one from a newer version is refused."""
        path = Path(path)
        reader = _ArchiveReader(path)
        m = reader.manifest
        project = cls(str(m.get("name", path.stem)))
        try:
            project.source = dict(m.get("source") or {})
            project.components = [Component(int(c["id"]), str(c["name"]), tuple(float(x) for x in c["color"]))
                                  for c in m.get("components", [])]
            if m.get("cloud"):
                project.cloud = _read_cloud_entry(reader, m["cloud"])
            n = 0 if project.cloud is None else len(project.cloud)
            for name, (dtype, default) in cls.LAYERS.items():
                ref = (m.get("layers") or {}).get(name)
                layer = reader.array(ref) if ref else np.full(n, default, dtype)
                if len(layer) != n:
                    raise InputError(f"is damaged: layer {name!r} does not match the cloud", path)
                project.layers[name] = layer.astype(dtype, copy=False)
            if project.cloud is not None:
                project.layers["points"] = project.cloud.points
            hist = m.get("history") or {}
            edits = []
            for e in hist.get("edits", []):
                edit = Edit(str(e["kind"]), str(e["layer"]), reader.array(e["index"]), reader.array(e["old"]),
                            reader.array(e["new"]), str(e.get("label", "")), dict(e.get("params") or {}))
                if edit.layer == TRANSFORM_EDIT:
                    if np.asarray(edit.params.get("matrix"), dtype=np.float64).shape != (4, 4):
                        raise InputError("is damaged: a transformation edit lacks its 4x4 matrix", path)
                elif edit.layer.startswith(RESULT_EDIT_PREFIX):
                    if not {"old_meta", "new_meta"} <= set(edit.params):
                        raise InputError("is damaged: a result edit lacks its old or new values", path)
                elif edit.layer not in project.layers or len(edit.index) and edit.index.max() >= n:
                    raise InputError("is damaged: an edit refers to points the cloud does not have", path)
                edits.append(edit)
            position = int(hist.get("position", len(edits)))
            if not 0 <= position <= len(edits):
                raise InputError("is damaged: its undo position is out of range", path)
            project.history = EditHistory(edits, position)
            project.meshes = {str(k): _read_mesh_entry(reader, v) for k, v in (m.get("meshes") or {}).items()}
            if m.get("ground_truth"):
                project.ground_truth = _read_mesh_entry(reader, m["ground_truth"])
            if m.get("survey"):
                project.survey = _read_survey_entry(reader, m["survey"])
            project.results = {str(k): {"meta": dict(v.get("meta") or {}),
                                        "arrays": {a: reader.array(r) for a, r in (v.get("arrays") or {}).items()}}
                               for k, v in (m.get("results") or {}).items()}
        except InputError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            raise InputError(f"is damaged: its manifest is inconsistent ({exc.__class__.__name__}: {exc})", path) from None
        finally:
            reader.close()
        project.path = path
        project.dirty = False
        return project


# -- archive helpers ---------------------------------------------------------
class ProjectSnapshot:
    """A project as it was when :meth:`Project.snapshot` was called, ready to write."""

    def __init__(self, writer: "_ArchiveWriter", manifest: dict):
        self._writer, self.manifest = writer, manifest
        # a copy later edits cannot reach, through the C encoder and decoder: the indented
        # text (Python's pure-Python encoder, 0.1 s on the GUI thread for a planned sample
        # project, benchmarks/bench_gui.py) is made by write(), on the saving thread
        self._manifest_copy = json.loads(json.dumps(manifest, default=json_default))

    def write(self, path: str | os.PathLike) -> Path:
        """Write atomically to ``path`` (write beside, fsync, rename)."""
        text = json.dumps(self._manifest_copy, indent=1)
        with atomic_write(path) as handle:
            self._writer.write(handle, text)
        return Path(path)


class _ArchiveWriter:
    def __init__(self, copy_arrays: bool = False):
        self.arrays: dict[str, np.ndarray] = {}
        self.copy_arrays = copy_arrays

    def add(self, name: str, array: np.ndarray, in_place: bool = False) -> str:
        """Keep ``array`` for writing as ``name``; a copy (with ``copy_arrays``) when edits
        change it ``in_place``."""
        entry = f"{name}.npy"
        copy = self.copy_arrays and in_place
        self.arrays[entry] = np.array(array, order="C") if copy else np.ascontiguousarray(array)
        return entry

    def write(self, handle, manifest_text: str) -> None:
        with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True) as z:
            z.writestr(MANIFEST, manifest_text)
            for entry, array in self.arrays.items():
                with z.open(entry, "w", force_zip64=array.nbytes > 2**30) as out:
                    np.lib.format.write_array(out, array, allow_pickle=False)


class _ArchiveReader:
    def __init__(self, path: Path):
        self.path = path
        if not path.exists():
            raise InputError("does not exist", path)
        if path.is_dir():
            raise InputError("is a folder, not a HullPlanner project file", path)
        try:
            self.zip = zipfile.ZipFile(path)
        except zipfile.BadZipFile:
            raise InputError("is not a HullPlanner project (not a zip archive, or the archive is damaged)", path) from None
        except OSError as exc:
            raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None
        self.names = set(self.zip.namelist())
        if MANIFEST not in self.names:
            self.close()
            raise InputError("is not a HullPlanner project (it has no manifest)", path)
        try:
            manifest = json.loads(self.zip.read(MANIFEST).decode("utf-8"))
        except (zipfile.BadZipFile, OSError, UnicodeDecodeError, json.JSONDecodeError, EOFError) as exc:
            self.close()
            raise InputError(f"is damaged: its manifest cannot be read ({exc.__class__.__name__})", path) from None
        if not isinstance(manifest, dict) or manifest.get("format") != PROJECT_FORMAT:
            self.close()
            raise InputError("is not a HullPlanner project (its manifest is of another kind)", path)
        version = manifest.get("version")
        if not isinstance(version, int):
            self.close()
            raise InputError("is damaged: its manifest has no format version", path)
        if version > PROJECT_VERSION:
            self.close()
            raise InputError(f"was written by a newer HullPlanner (project format {version}, app "
                             f"{manifest.get('app_version', '?')}); this version reads up to format "
                             f"{PROJECT_VERSION}, so update HullPlanner to open it", path)
        self.manifest = manifest

    def array(self, entry: object) -> np.ndarray:
        if not isinstance(entry, str):
            raise InputError("is damaged: its manifest names an array wrongly", self.path)
        normal = posixpath.normpath(entry)
        if entry.startswith(("/", "\\")) or normal.startswith("..") or "\\" in entry or ":" in entry or normal != entry:
            raise InputError(f"refers to {entry!r}, outside the project archive, which is refused", self.path)
        if entry not in self.names:
            raise InputError(f"is damaged: the entry {entry!r} is missing", self.path)
        try:
            data = self.zip.read(entry)
            if _holds_objects(data):
                raise InputError(f"holds Python objects in {entry}, which are never loaded (a pickle can run code)",
                                 self.path)
            return np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise InputError(f"is damaged: {entry} cannot be read ({exc})", self.path) from None

    def close(self) -> None:
        self.zip.close()


def _holds_objects(npy: bytes) -> bool:
    """True when a .npy's header declares Python objects (stored as a pickle)."""
    try:
        buffer = io.BytesIO(npy)
        version = np.lib.format.read_magic(buffer)
        reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        return bool(reader(buffer)[2].hasobject)
    except (ValueError, OSError, SyntaxError, EOFError):
        return False  # a damaged header: read_array says so below


def _cloud_entry(writer: _ArchiveWriter, prefix: str, cloud: PointCloud) -> dict:
    return {"points": writer.add(f"{prefix}/points", cloud.points, in_place=True),  # moved by position edits
            "attributes": {k: writer.add(f"{prefix}/attr_{k}", v) for k, v in cloud.attributes.items()},
            "truth_names": {str(k): v for k, v in cloud.truth_names.items()}}


def _read_cloud_entry(reader: _ArchiveReader, entry: dict) -> PointCloud:
    points = reader.array(entry["points"])
    attrs = {str(k): reader.array(v) for k, v in (entry.get("attributes") or {}).items()}
    try:
        return PointCloud(points, attrs, {int(k): str(v) for k, v in (entry.get("truth_names") or {}).items()})
    except ValueError as exc:
        raise InputError(f"is damaged: its cloud is inconsistent ({exc})", reader.path) from None


def _mesh_entry(writer: _ArchiveWriter, prefix: str, mesh: TriangleMesh) -> dict:
    return {"vertices": writer.add(f"{prefix}/vertices", mesh.vertices),
            "faces": writer.add(f"{prefix}/faces", mesh.faces),
            "vertex_attributes": {k: writer.add(f"{prefix}/v_{k}", v) for k, v in mesh.vertex_attributes.items()},
            "face_attributes": {k: writer.add(f"{prefix}/f_{k}", v) for k, v in mesh.face_attributes.items()},
            "component_names": {str(k): v for k, v in mesh.component_names.items()}}


def _read_mesh_entry(reader: _ArchiveReader, entry: dict) -> TriangleMesh:
    try:
        mesh = TriangleMesh(reader.array(entry["vertices"]), reader.array(entry["faces"]),
                            {str(k): reader.array(v) for k, v in (entry.get("vertex_attributes") or {}).items()},
                            {str(k): reader.array(v) for k, v in (entry.get("face_attributes") or {}).items()},
                            {int(k): str(v) for k, v in (entry.get("component_names") or {}).items()})
    except ValueError as exc:
        raise InputError(f"is damaged: a mesh is inconsistent ({exc})", reader.path) from None
    if len(mesh.faces) and (mesh.faces.min() < 0 or mesh.faces.max() >= len(mesh.vertices)):
        raise InputError("is damaged: a mesh refers to vertices it does not have", reader.path)
    return mesh


def _survey_entry(writer: _ArchiveWriter, survey: Survey) -> dict:
    from dataclasses import asdict

    arrays = {"time_s": survey.time_s, "nav_pose": survey.nav_pose, "pitch_rad": survey.pitch_rad,
              "intensity": survey.intensity}
    for name in ("true_pose", "sonar_pose", "beam_vectors", "bin_ranges_m"):
        if getattr(survey, name) is not None:
            arrays[name] = getattr(survey, name)
    return {"sonar": asdict(survey.sonar), "meta": {k: v for k, v in survey.meta.items() if k != "folder"},
            "arrays": {k: writer.add(f"survey/{k}", v) for k, v in arrays.items()}}


def _read_survey_entry(reader: _ArchiveReader, entry: dict) -> Survey:
    a = {k: reader.array(v) for k, v in entry["arrays"].items()}
    sonar = SonarConfig.from_dict(entry.get("sonar") or {})
    missing = {"time_s", "nav_pose", "pitch_rad", "intensity"} - set(a)
    if missing or check_arrays(sonar, a):
        raise InputError("is damaged: its survey frames do not match the sonar settings", reader.path)
    return Survey(sonar, a["time_s"], a["nav_pose"], a["pitch_rad"], a["intensity"], a.get("true_pose"),
                  dict(entry.get("meta") or {}), a.get("sonar_pose"), a.get("beam_vectors"), a.get("bin_ranges_m"))

