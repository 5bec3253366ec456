#!/usr/bin/env bash
# Run HullPlanner's test suite; GUI tests get a virtual X server (pytest-xvfb), one
# per worker. Two workers (pytest-xdist) by default, one per core of the 2-core
# machines we run on; HULLPLANNER_TEST_WORKERS=0 runs everything in one process.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
# the layout's contracts (pyproject.toml: the core free of Qt, the stages in order, no cycles) and ruff first
.venv/bin/ruff check --quiet .
.venv/bin/lint-imports --no-cache >/dev/null || .venv/bin/lint-imports --no-cache
exec .venv/bin/python -m pytest -n "${HULLPLANNER_TEST_WORKERS:-2}" --dist worksteal "$@"
