"""What the benchmarks share: the best wall time of repeated runs, a CLI command run as
the user runs it (its own process), timed, and a GUI benchmark's re-run under Xvfb."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def best_of(fn, repeats: int) -> float:
    """The shortest wall time in seconds of ``repeats`` calls of ``fn`` (the least disturbed run)."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def cli_json(*args) -> tuple[dict, float]:
    """``hullplanner ARGS --json`` in a process of its own (process start and imports
    included, as a user pays them): its JSON figures and its wall seconds. A failed
    command stops the benchmark with the command's own sentence."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OMP_WAIT_POLICY=os.environ.get("OMP_WAIT_POLICY", "PASSIVE"))
    args = [str(a) for a in args]
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "hullplanner_app", *args, "--json"], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    seconds = time.perf_counter() - started
    if proc.returncode:
        raise SystemExit(f"hullplanner {args[0]} failed: {proc.stderr.strip()[-400:]}")
    return json.loads(proc.stdout), seconds


def rerun_under_xvfb(script: str, argv: list[str]) -> None:
    """Re-run ``script`` with ``argv`` under xvfb-run when there is no display (the 3-D
    view needs an X server), and exit with its status; return when there is one."""
    if os.environ.get("DISPLAY") or os.environ.get("HULLPLANNER_BENCH_XVFB"):
        return
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        raise SystemExit(f"{Path(script).name}: no display and no xvfb-run; run it under an X server")
    env = dict(os.environ, HULLPLANNER_BENCH_XVFB="1")
    raise SystemExit(subprocess.call([xvfb, "-a", "-s", "-screen 0 1600x1000x24", sys.executable, script, *argv],
                                     env=env))
