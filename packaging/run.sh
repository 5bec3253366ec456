#!/usr/bin/env bash
# Start HullPlanner on the bundled sample survey (or on the files given).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
if [ $# -eq 0 ]; then
    set -- resources/sample_survey/survey.json
fi
if [ -z "${DISPLAY:-}" ] && [ -z "${WAYLAND_DISPLAY:-}" ]; then
    echo "hullplanner: no display found; starting on a virtual screen (xvfb-run)." >&2
    exec xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/hullplanner "$@"
fi
exec .venv/bin/hullplanner "$@"
