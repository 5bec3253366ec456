"""open3d without its visualization package until something uses it.

``import open3d`` imports ``open3d.visualization``, which imports plotly and dash (a
web framework) for its notebook viewer: 0.3-0.7 s of a command's start-up on this
machine, in processes that only need open3d's geometry (ray casting, Poisson,
decimation). ``defer_open3d_viewer()`` (cheap: it imports nothing) makes the next
``import open3d``, wherever it happens, bind ``open3d.visualization`` to a deferred
module: its code runs, unchanged, at the first access to one of its names
(``open3d.visualization.draw``, ``from open3d.visualization import gui``), so nothing
that uses it breaks. ``import_open3d()`` does that and imports open3d. Neither changes
an open3d that is imported already.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
import threading


def import_open3d():
    """The open3d module, imported without loading open3d.visualization yet."""
    defer_open3d_viewer()
    import open3d

    return open3d


def defer_open3d_viewer() -> None:
    """Let the next ``import open3d`` leave open3d.visualization for its first use."""
    defer_subpackage("open3d.visualization")


def defer_subpackage(name: str) -> None:
    """The next import of module ``name`` (e.g. by its package's __init__) gives a
    module whose code runs at the first access to a name it does not have yet; the
    import system binds it to its package as usual. Nothing happens when it is
    imported already or a deferral of it is pending."""
    if name in sys.modules or any(isinstance(f, _DeferringFinder) and f.name == name for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _DeferringFinder(name))


class _DeferringFinder(importlib.abc.MetaPathFinder):
    """Finds ``name`` once, with the other finders, and wraps its loader."""

    def __init__(self, name: str):
        self.name = name

    def find_spec(self, fullname, path, target=None):
        if fullname != self.name:
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)  # once
        for finder in list(sys.meta_path):
            find = getattr(finder, "find_spec", None)
            real = find(fullname, path, target) if find is not None else None
            if real is not None:
                break
        else:
            return None
        if real.loader is None or not hasattr(real.loader, "exec_module"):
            return real
        spec = importlib.machinery.ModuleSpec(fullname, _DeferredLoader(real.loader), origin=real.origin,
                                              is_package=real.submodule_search_locations is not None)
        if real.submodule_search_locations is not None:
            spec.submodule_search_locations = list(real.submodule_search_locations)
        spec.has_location = real.has_location
        spec.cached = real.cached
        return spec


class _DeferredLoader(importlib.abc.Loader):
    """Creates the module as the real loader would and runs its code later, in that
    same module object, at the first access to a name it does not have yet (a
    module-level __getattr__, PEP 562: the import system's own look-ups, __spec__
    and __path__, are there from the start and do not run it, unlike
    importlib.util.LazyLoader's module, which they run)."""

    def __init__(self, real: importlib.abc.Loader):
        self.real = real

    def create_module(self, spec):
        return None  # the default module

    def exec_module(self, module) -> None:
        real, lock = self.real, threading.RLock()

        def __getattr__(name: str):
            with lock:
                if module.__dict__.get("__getattr__") is __getattr__:
                    del module.__dict__["__getattr__"]
                    try:
                        real.exec_module(module)
                    except BaseException:
                        module.__getattr__ = __getattr__  # the next use tries again (and raises again)
                        raise
            try:
                return module.__dict__[name]
            except KeyError:
                raise AttributeError(f"module {module.__name__!r} has no attribute {name!r}") from None

        module.__getattr__ = __getattr__
