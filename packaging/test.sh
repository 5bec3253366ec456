#!/usr/bin/env bash
# Run HullPlanner's test suite; GUI tests get a virtual X server (pytest-xvfb), one
# per worker. Two workers (pytest-xdist) by default, one per core of the 2-core
# machines we run on; HULLPLANNER_TEST_WORKERS=0 runs everything in one process.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
exec .venv/bin/python -m pytest -n "${HULLPLANNER_TEST_WORKERS:-2}" --dist worksteal "$@"
