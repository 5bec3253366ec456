"""The layout's one rule that import-linter cannot see: results have one owner.

core/document/results.py names every result key and is the only module that reads
or writes ``Project.results`` (core/document/project.py stores and saves them)."""

import re
from pathlib import Path

import hullplanner_app

PACKAGE = Path(hullplanner_app.__file__).parent
OWNERS = {PACKAGE / "core" / "document" / "results.py", PACKAGE / "core" / "document" / "project.py"}


def test_only_the_results_module_touches_project_results():
    touching = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path in OWNERS:
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if re.search(r"project\.results\b", line) and not line.lstrip().startswith("#"):
                touching.append(f"{path.relative_to(PACKAGE)}:{number}: {line.strip()}")
    assert not touching, "read and write results through core/document/results.py:\n" + "\n".join(touching)
