"""Autosave and recovery after a crash.

Every running HullPlanner owns a *session* folder under the autosave root:
``session.json`` (which project, from which file, when) and the last ``keep``
autosaved versions ``autosave-000001.hullproj``, ... Each version is an ordinary
project file written atomically, so a crash during an autosave leaves the
previous versions intact.

A live session holds an exclusive lock on ``session.lock`` for as long as its
process runs; the operating system drops the lock when the process dies, however
it dies (a kill, a power cut of the X server, a segfault in a GL driver). A
session folder whose lock can be taken therefore belongs to a HullPlanner that
did not close properly, and its newest version is offered for recovery. A clean
exit deletes the session folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from hullplanner_app.core.base.atomic import atomic_write
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.document.project import PROJECT_SUFFIX, Project, ProjectSnapshot

try:  # POSIX; elsewhere a session counts as dead when its process id is gone
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

DEFAULT_KEEP = 5
DEFAULT_INTERVAL_S = 60
SESSION_INFO = "session.json"
LOCK = "session.lock"
PREFIX = "autosave-"


@dataclass(frozen=True)
class Recoverable:
    """The autosaves a HullPlanner left behind when it did not close properly."""

    folder: Path
    name: str
    original: Path | None  # the project's own file, when it had one
    versions: tuple[Path, ...]  # newest first
    saved: float  # time of the newest version (seconds since the epoch)

    def describe(self) -> str:
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(self.saved))
        where = f" ({self.original})" if self.original else ""
        return f"{self.name}{where}, autosaved {when}, {len(self.versions)} version(s)"


class AutosaveSession:
    """This process's session: ``save`` writes a new version and keeps the last ``keep``."""

    def __init__(self, root: str | os.PathLike, keep: int = DEFAULT_KEEP):
        if keep < 1:
            raise InputError("autosave must keep at least one version")
        self.root = Path(root)
        self.keep = keep
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.folder = self.root / f"session-{stamp}-{os.getpid()}"
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.folder / LOCK, "w")
        if fcntl is not None:
            fcntl.flock(self._lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._lock.write(str(os.getpid()))
        self._lock.flush()
        self.count = 0
        self.closed = False

    def snapshot(self, project: Project) -> tuple[ProjectSnapshot, dict]:
        """Take what to write now (on the GUI thread); :meth:`write` may run on another."""
        info = {"pid": os.getpid(), "host": socket.gethostname(), "name": project.name,
                "original": None if project.path is None else str(project.path)}
        return project.snapshot(copy_arrays=True), info

    def write(self, snapshot: ProjectSnapshot, info: dict) -> Path:
        """Write one version and drop the oldest beyond ``keep``; returns the new file."""
        if self.closed:
            raise InputError("the autosave session is closed")
        self.count += 1
        path = self.folder / f"{PREFIX}{self.count:06d}{PROJECT_SUFFIX}"
        snapshot.write(path)
        info = dict(info, saved=time.time(), version=path.name)
        with atomic_write(self.folder / SESSION_INFO, "w") as handle:
            json.dump(info, handle)
        for old in _versions(self.folder)[self.keep:]:
            with contextlib.suppress(OSError):
                old.unlink()
        return path

    def save(self, project: Project) -> Path:
        return self.write(*self.snapshot(project))

    def close(self) -> None:
        """A clean exit: nothing is left to recover."""
        if self.closed:
            return
        self.closed = True
        self._lock.close()
        shutil.rmtree(self.folder, ignore_errors=True)


def _versions(folder: Path) -> list[Path]:
    return sorted(folder.glob(f"{PREFIX}*{PROJECT_SUFFIX}"), reverse=True)


def _is_alive(folder: Path) -> bool:
    lock_path = folder / LOCK
    if not lock_path.exists():
        return False
    if fcntl is not None:
        with open(lock_path, "a") as handle:
            try:
                fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return True  # its HullPlanner is still running
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
            return False
    try:  # pragma: no cover - Windows
        pid = int(lock_path.read_text() or 0)
        os.kill(pid, 0)
        return True
    except (ValueError, OSError):
        return False


def recoverable(root: str | os.PathLike) -> list[Recoverable]:
    """Sessions of HullPlanners that did not close properly, newest first.
    Folders of running HullPlanners (another window) and empty ones are left alone."""
    out = []
    root = Path(root)
    if not root.is_dir():
        return out
    for folder in root.glob("session-*"):
        if not folder.is_dir() or _is_alive(folder):
            continue
        versions = _versions(folder)
        if not versions:
            shutil.rmtree(folder, ignore_errors=True)  # crashed before its first autosave: nothing to offer
            continue
        try:
            info = json.loads((folder / SESSION_INFO).read_text())
        except (OSError, ValueError):
            info = {}
        original = info.get("original")
        out.append(Recoverable(folder, str(info.get("name") or "Untitled"), Path(original) if original else None,
                               tuple(versions), versions[0].stat().st_mtime))
    return sorted(out, key=lambda r: r.saved, reverse=True)


def recover(item: Recoverable) -> Project:
    """The newest readable version, as an unsaved project that belongs to its
    original file (Save writes there). Older versions are tried when the newest
    cannot be read; InputError when none can."""
    errors = []
    for version in item.versions:
        try:
            project = Project.load(version)
        except InputError as exc:
            errors.append(str(exc))
            continue
        project.name = item.name
        project.path = item.original
        project.dirty = True
        return project
    raise InputError(f"none of its {len(item.versions)} autosaved versions can be read ({errors[0]})", item.folder)


def discard(item: Recoverable) -> None:
    shutil.rmtree(item.folder, ignore_errors=True)
