#!/usr/bin/env bash
# Build the desktop bundle (one folder, dist/hullplanner/) with PyInstaller, then run
# the bundle's --self-test (window off-screen, the sample survey meshed and planned
# through the panels); fails unless the self-test exits 0. `make package` calls it.
# The build takes minutes and a few GB of disk (open3d and VTK are large); it runs
# under `nice` so a shared machine stays usable.
set -euo pipefail
# HULLPLANNER_PYTHON: build with this interpreter's environment (it must have HullPlanner's
# dependencies and PyInstaller) instead of setting up .venv.
python="${HULLPLANNER_PYTHON:-}"
if [ -z "$python" ]; then
    source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"   # leaves us at the repository root
    python=.venv/bin/python
    stamp=.venv/.hullplanner-package-installed
    want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
    if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
        echo "hullplanner package: installing the build tools (the 'package' extra)"
        "$python" -m pip install -q -e ".[test,package]"
        echo "$want" > "$stamp"
    fi
else
    cd "$(dirname "${BASH_SOURCE[0]}")/.."
    if ! "$python" -m PyInstaller --version >/dev/null 2>&1; then
        echo "hullplanner package: $python has no PyInstaller; install the 'package' extra (pip install -e '.[package]')." >&2
        exit 1
    fi
fi

echo "hullplanner package: building dist/hullplanner/ (this takes several minutes)"
start=$(date +%s)
nice -n 10 "$python" -m PyInstaller --noconfirm --clean --log-level WARN \
    --distpath dist --workpath build packaging/hullplanner.spec
built=$(date +%s)
echo "hullplanner package: built in $((built - start)) s, $(du -sh dist/hullplanner | cut -f1)"

echo "hullplanner package: running the bundle's self-test"
# from another folder, so the bundle cannot lean on the source tree
(cd "$(mktemp -d)" && trap 'rmdir "$PWD"' EXIT && "$OLDPWD/dist/hullplanner/hullplanner" --self-test)
echo "hullplanner package: dist/hullplanner/ passed its self-test ($(($(date +%s) - built)) s)."
