"""open3d without its visualization package until something uses it.

``import open3d`` imports ``open3d.visualization``, which imports plotly and dash (a
web framework) for its notebook viewer: 0.3-0.7 s of a command's start-up on this
machine, in processes that only need open3d's geometry (ray casting, Poisson,
decimation). ``import_open3d()`` imports open3d with that package registered as a
deferred module: its code runs, unchanged, at the first access to one of its names
(``open3d.visualization.draw``, ``from open3d.visualization import gui``), so nothing
that uses it breaks. It only helps when it runs before the process's first
``import open3d``; after that it returns the module as it is.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
import types
from pathlib import Path


def import_open3d():
    """The open3d module, imported without loading open3d.visualization yet."""
    return import_deferring("open3d", "visualization")


def import_deferring(package: str, subpackage: str):
    """``import package``, with ``package.subpackage`` (which the package's own
    __init__ imports) registered first as a module whose code runs at its first use."""
    if package in sys.modules:
        return sys.modules[package]
    name = f"{package}.{subpackage}"
    stub = None
    spec = importlib.util.find_spec(package)  # a top-level spec: does not import the package
    if spec is not None and spec.submodule_search_locations and name not in sys.modules:
        folder = Path(list(spec.submodule_search_locations)[0]) / subpackage
        sub = importlib.util.spec_from_file_location(name, folder / "__init__.py",
                                                     submodule_search_locations=[str(folder)])
        if sub is not None and sub.loader is not None and (folder / "__init__.py").is_file():
            stub = _deferred_module(sub)
            sys.modules[name] = stub
    try:
        module = importlib.import_module(package)
    except BaseException:
        if stub is not None and sys.modules.get(name) is stub:
            del sys.modules[name]
        raise
    if stub is not None and subpackage not in vars(module):
        setattr(module, subpackage, stub)  # what `import package.subpackage` would have bound
    return module


def _deferred_module(spec) -> types.ModuleType:
    """A module for ``spec`` whose code runs, in that same module object, at the first
    access to a name it does not have yet (a module-level __getattr__, PEP 562; the
    import system's own look-ups, __spec__ and __path__, are there from the start and
    do not load it, unlike importlib.util.LazyLoader's module, which they load)."""
    module = importlib.util.module_from_spec(spec)
    lock = threading.RLock()

    def __getattr__(name: str):
        with lock:
            if module.__dict__.get("__getattr__") is __getattr__:
                del module.__dict__["__getattr__"]
                try:
                    spec.loader.exec_module(module)
                except BaseException:
                    module.__getattr__ = __getattr__  # the next use tries again (and raises again)
                    raise
        try:
            return module.__dict__[name]
        except KeyError:
            raise AttributeError(f"module {spec.name!r} has no attribute {name!r}") from None

    module.__getattr__ = __getattr__
    return module
