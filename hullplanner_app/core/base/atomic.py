"""Atomic file writes: write beside the target, fsync, rename over it.

A crash (or a kill) in the middle leaves the previous file intact.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator

from hullplanner_app.core.base.errors import InputError


def check_writable(path: str | os.PathLike) -> Path:
    """``path`` as a Path when a file can be written there, else one InputError sentence.

    Long commands call this before they compute, so an operator learns that the
    output folder is wrong in a second, not after minutes of meshing or planning.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if target.is_dir():
        raise InputError("is a folder, so no file can be written in its place; give a file name", target)
    if not folder.exists():
        blocker = next((p for p in folder.parents if p.exists() and not p.is_dir()), None)
        if blocker is not None:
            raise InputError(f"cannot be written because {blocker} is a file, not a folder", target)
        raise InputError("cannot be written because its folder does not exist", target)
    if not folder.is_dir():
        raise InputError(f"cannot be written because {folder} is a file, not a folder", target)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"cannot be written because the folder {folder} is not writable", target)
    return target


def make_folder(path: str | os.PathLike) -> Path:
    """Create the output folder ``path`` (and its parents), or one InputError sentence."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise InputError("is a file, so it cannot be used as an output folder", folder)
    blocker = next((p for p in folder.parents if p.exists() and not p.is_dir()), None)
    if blocker is not None:
        raise InputError(f"cannot be created because {blocker} is a file, not a folder", folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot be created ({exc.strerror or exc})", folder) from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError("is not writable", folder)
    return folder


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it replaces ``path``.

    Failures of the file system (no folder, no permission, disk full) become one
    InputError sentence naming ``path``; the previous file stays as it was.
    """
    target = check_writable(path)
    folder = target.parent if str(target.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=folder)
    except OSError as exc:
        raise InputError(f"cannot be written ({exc.strerror or exc})", target) from None
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file normal permissions
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(f"cannot be written ({exc.strerror or exc})", target) from None
        raise
    _fsync_folder(folder)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_folder(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
