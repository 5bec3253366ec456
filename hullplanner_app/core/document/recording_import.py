"""Importing a sonar recording into the app's documents: a survey folder or a
project (.hullproj), and the worker-process jobs the import dialog runs.

Reading the recording is core/survey/recording.py; this module writes what it read.
Nothing is written at OUT until the import has succeeded: the survey is built in a
hidden folder beside OUT and moved into place at the end (``remove_leftovers``
deletes what a killed import left).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from hullplanner_app.core.base.atomic import check_writable
from hullplanner_app.core.base.errors import Cancelled, InputError
from hullplanner_app.core.io.fileio import write_cloud
from hullplanner_app.core.document.project import PROJECT_SUFFIX, Project
from hullplanner_app.core.survey.recording import ImportSettings, import_recording, list_topics, mount_from_state
from hullplanner_app.core.survey.survey import CLOUD_FILE, MANIFEST_FILE


def write_import(path: str | os.PathLike, out: str | os.PathLike, settings: ImportSettings = ImportSettings(),
                 progress: Callable[[float], None] | None = None,
                 cancelled: Callable[[], bool] | None = None) -> dict:
    """Import ``path`` into ``out``: a survey folder or a project (.hullproj).
    Nothing appears at ``out`` unless the whole import succeeds."""
    out = Path(out)
    project_out = out.suffix == PROJECT_SUFFIX
    if not project_out and out.is_dir():
        if any(out.iterdir()) and not (out / MANIFEST_FILE).exists():
            raise InputError("is a folder that holds other files and no survey; give a new or empty folder", out)
        if not os.access(out, os.W_OK | os.X_OK):
            raise InputError("is not writable", out)
    else:
        check_writable(out)  # a project file, or a survey folder still to make: its parent must take it
        if not project_out and out.exists():
            raise InputError("is a file, so it cannot be used as an output folder", out)
    parent = out.parent if str(out.parent) else Path(".")
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".part", dir=parent))
    try:
        result = import_recording(path, work, settings, progress, cancelled)
        survey = result.survey
        cloud = survey.extract_points(settings.min_intensity)
        result.figures["points"] = int(len(cloud))
        if cancelled is not None and cancelled():
            raise Cancelled()
        if project_out:
            project = Project(out.stem)
            project.survey = survey
            project.set_cloud(cloud)
            project.source = {"recording": str(path)}
            project.save(out)
        else:
            survey.save(work, {"cloud": CLOUD_FILE, "figures": {k: result.figures[k] for k in (
                "frames", "points", "dropped_pings", "dropped", "topics")}}, separate_intensity=True)
            write_cloud(work / CLOUD_FILE, cloud)
            _move_into(work, out)
        result.figures["out"] = str(out)
        if progress:
            progress(1.0)
        return result.figures
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _move_into(work: Path, out: Path) -> None:
    """Put the finished survey at ``out``: one rename when it is new, else file by
    file with the manifest last (each replace atomic)."""
    if not out.exists():
        os.replace(work, out)
        return
    names = sorted((p.name for p in work.iterdir()), key=lambda n: n == MANIFEST_FILE)
    for name in names:
        os.replace(work / name, out / name)


# ----------------------------------------------------------------------------- worker jobs (GUI)


def settings_from_dict(data: dict) -> ImportSettings:
    """ImportSettings from plain values (a worker process gets them pickled):
    ``mount`` as the six numbers of --mount or None."""
    data = dict(data)
    mount = data.pop("mount", None)
    return ImportSettings(mount=None if mount is None else mount_from_state(*mount), **data)


def list_job(path: str, emit) -> dict:
    """``list_topics`` in a worker process."""
    emit("progress", 0.0, "Reading the topics…")
    return list_topics(path)


def import_job(path: str, out: str, settings: dict, emit) -> dict:
    """``write_import`` in a worker process, with progress messages."""
    return write_import(path, out, settings_from_dict(settings),
                        progress=lambda f: emit("progress", float(f), "Importing pings…"))


def remove_leftovers(out: str | os.PathLike) -> None:
    """Delete the hidden work folders an import killed half-way leaves beside ``out``."""
    out = Path(out)
    parent = out.parent if str(out.parent) else Path(".")
    for work in parent.glob(f".{out.name}.*.part"):
        if work.is_dir():
            shutil.rmtree(work, ignore_errors=True)
