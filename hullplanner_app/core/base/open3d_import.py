"""open3d without its visualization package until something uses it.

``import open3d`` imports ``open3d.visualization``, which imports plotly and dash (a
web framework) for its notebook viewer: 0.3-0.7 s of a command's start-up on this
machine, in processes that only need open3d's geometry (ray casting, Poisson,
decimation). ``import_open3d()`` imports open3d with that package registered as a
deferred module: its code runs, unchanged, at the first
access to one of its names (``open3d.visualization.draw``), so nothing that uses it breaks.
It only helps when it runs before the process's first ``import open3d``; after
that it returns the module as it is.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
import types
from pathlib import Path


def import_open3d():
    """The open3d module, imported without loading open3d.visualization yet."""
    if "open3d" in sys.modules:
        return sys.modules["open3d"]
    stub = None
    spec = importlib.util.find_spec("open3d")  # a top-level spec: does not import open3d
    if spec is not None and spec.submodule_search_locations and "open3d.visualization" not in sys.modules:
        folder = Path(list(spec.submodule_search_locations)[0]) / "visualization"
        sub = importlib.util.spec_from_file_location("open3d.visualization", folder / "__init__.py",
                                                     submodule_search_locations=[str(folder)])
        if sub is not None and sub.loader is not None:
            stub = _deferred_module(sub)
            sys.modules[sub.name] = stub
    try:
        import open3d
    except BaseException:
        if stub is not None and sys.modules.get("open3d.visualization") is stub:
            del sys.modules["open3d.visualization"]
        raise
    if stub is not None and "visualization" not in vars(open3d):
        open3d.visualization = stub  # what `import open3d.visualization` would have bound
    return open3d


def _deferred_module(spec) -> types.ModuleType:
    """A module for ``spec`` whose code runs, in that same module object, at the first
    access to a name it does not have yet (a module-level __getattr__, PEP 562; the
    import system's own look-ups, __spec__ and __path__, are there from the start and
    do not load it, unlike importlib.util.LazyLoader's module)."""
    module = importlib.util.module_from_spec(spec)
    lock = threading.Lock()

    def __getattr__(name: str):
        with lock:
            if module.__dict__.get("__getattr__") is __getattr__:
                del module.__dict__["__getattr__"]
                spec.loader.exec_module(module)
        try:
            return module.__dict__[name]
        except KeyError:
            raise AttributeError(f"module {spec.name!r} has no attribute {name!r}") from None

    module.__getattr__ = __getattr__
    return module
