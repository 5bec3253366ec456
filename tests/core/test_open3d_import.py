"""open3d without its viewer: a package's sub-package registered to run at its first use."""

from __future__ import annotations

import importlib
import sys
import uuid

import numpy as np
import pytest

from hullplanner_app.core.base.geometry import TriangleMesh
from hullplanner_app.core.base.open3d_import import defer_subpackage
from hullplanner_app.core.uncertainty import gpis


@pytest.fixture
def package(tmp_path, monkeypatch):
    """A package whose __init__ imports its sub-package ``heavy`` (as open3d's imports
    open3d.visualization); ``heavy`` records each run of its code in ``runs``."""
    name = f"pkg_{uuid.uuid4().hex[:10]}"
    root = tmp_path / name
    (root / "heavy").mkdir(parents=True)
    (root / "__init__.py").write_text(f"runs = []\nimport {name}.heavy\nLIGHT = 1\n")
    (root / "heavy" / "__init__.py").write_text(
        "import sys\n"
        f"sys.modules[{name!r}].runs.append(1)\n"
        "from .part import PART\n"
        "VALUE = 42\n")
    (root / "heavy" / "part.py").write_text("PART = 'part'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    sys.meta_path[:] = [f for f in sys.meta_path if not str(getattr(f, "name", "")).startswith(name)]
    for key in [k for k in sys.modules if k == name or k.startswith(name + ".")]:
        del sys.modules[key]


def test_sub_package_runs_at_its_first_use_and_only_once(package):
    defer_subpackage(f"{package}.heavy")
    defer_subpackage(f"{package}.heavy")  # pending already: one deferral
    assert sum(getattr(f, "name", None) == f"{package}.heavy" for f in sys.meta_path) == 1
    module = importlib.import_module(package)
    assert module.LIGHT == 1 and module.runs == []  # the package imported, its sub-package not run
    assert not any(getattr(f, "name", None) == f"{package}.heavy" for f in sys.meta_path)  # used once
    assert module.heavy.VALUE == 42 and module.runs == [1]
    assert importlib.import_module(f"{package}.heavy") is module.heavy
    assert importlib.import_module(f"{package}.heavy.part").PART == module.heavy.PART == "part"
    assert module.runs == [1]  # not run again
    with pytest.raises(AttributeError, match="no_such_name"):
        module.heavy.no_such_name
    defer_subpackage(f"{package}.heavy")  # imported already: nothing to defer
    assert not any(getattr(f, "name", None) == f"{package}.heavy" for f in sys.meta_path)


def test_from_import_of_the_sub_package_loads_it(package):
    defer_subpackage(f"{package}.heavy")
    module = importlib.import_module(package)
    namespace: dict = {}
    exec(f"from {package}.heavy import VALUE", namespace)
    assert namespace["VALUE"] == 42 and module.runs == [1]


def test_training_normals_import_open3d_without_its_viewer(monkeypatch):
    """The uncertainty command's only use of open3d goes through import_open3d."""
    calls = []
    real = gpis.import_open3d

    def spy():
        calls.append(1)
        return real()

    monkeypatch.setattr(gpis, "import_open3d", spy)
    square = TriangleMesh(np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), np.array([[0, 1, 2], [0, 2, 3]]))
    normals = gpis.nearest_face_normals(square, np.array([[0.2, 0.1, 0.3], [0.8, 0.9, -0.2]]))
    assert calls == [1]
    np.testing.assert_allclose(np.abs(normals[:, 2]), 1.0)
