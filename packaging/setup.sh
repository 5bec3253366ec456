#!/usr/bin/env bash
# Set up everything HullPlanner needs on a Debian/Ubuntu machine: the system
# libraries (open3d, Qt's xcb platform, a headless X server for the tests), a
# virtual environment in .venv and the Python packages. Safe to run again: it
# only does what is missing. Sourced by packaging/run.sh and packaging/test.sh.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

SYSTEM_PACKAGES=(
    python3 python3-venv python3-pip
    libusb-1.0-0 libgomp1
    libxcb-cursor0 libxcb-icccm4 libxcb-image0 libxcb-keysyms1 libxcb-randr0
    libxcb-render-util0 libxcb-shape0 libxcb-xinerama0 libxcb-xkb1 libxkbcommon-x11-0
    libegl1 libgl1 libgl1-mesa-dri libglx-mesa0 libfontconfig1 libdbus-1-3
    xvfb xauth
)

if command -v dpkg-query >/dev/null 2>&1; then
    missing=()
    for pkg in "${SYSTEM_PACKAGES[@]}"; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
    done
    if [ ${#missing[@]} -gt 0 ]; then
        sudo=""
        [ "$(id -u)" -eq 0 ] || sudo="sudo"
        echo "hullplanner setup: installing system packages: ${missing[*]}"
        $sudo apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    fi
else
    echo "hullplanner setup: not a Debian/Ubuntu system; install the equivalents of: ${SYSTEM_PACKAGES[*]}" >&2
fi

# open3d and ompl publish wheels for CPython 3.10 to 3.12.
if [ ! -x .venv/bin/python ]; then
    python=""
    for candidate in python3.12 python3.11 python3.10 python3; do
        if command -v "$candidate" >/dev/null 2>&1 &&
            "$candidate" -c 'import sys; sys.exit(not (3, 10) <= sys.version_info[:2] < (3, 13))'; then
            python="$candidate"
            break
        fi
    done
    if [ -z "$python" ]; then
        echo "hullplanner setup: needs Python 3.10, 3.11 or 3.12 (open3d has no wheels for others)." >&2
        exit 1
    fi
    "$python" -m venv .venv
fi

stamp=.venv/.hullplanner-installed
want="$(cat pyproject.toml | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "hullplanner setup: installing Python packages into .venv"
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q -e ".[test]"
    echo "$want" > "$stamp"
fi
