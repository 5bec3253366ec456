#!/usr/bin/env bash
# Run HullPlanner's test suite; GUI tests get a virtual X server (pytest-xvfb).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
exec .venv/bin/python -m pytest "$@"
