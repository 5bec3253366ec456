"""The worker processes' side of ui/jobs.py, in a module without Qt: a worker imports only
this, the core and the job's own module, so its start-up stays short.

A worker is started before its job is known (a *spare*, ui/jobs.WorkerPool): it lowers its
CPU priority, imports the modules most jobs need (numpy, scipy's neighbour search, the
cleaning), then waits for one job on its pipe, runs it with core.base.jobs.run_in_process
and ends. The 0.5-2 s of interpreter start and imports are paid while the operator looks
at the window, not after a click.
"""

from __future__ import annotations

import importlib
import os

# what a spare imports while it waits (a job's own module is imported when it arrives)
WARM_MODULES = ("numpy", "scipy.spatial", "hullplanner_app.core.base.jobs", "hullplanner_app.ui.clean_work")


def serve(conn, queue, cancel_event, niceness: int = 0, warm: tuple = WARM_MODULES) -> None:
    """Entry of a worker process: wait for ``(func, args, kwargs, cwd)`` on ``conn``, run it
    reporting on ``queue``; nothing arrives (the window closed, the spare was dropped): end.
    ``niceness``: the CPU priority it runs at (absolute; the window may have set it already)."""
    if hasattr(os, "nice") and os.nice(0) < niceness:
        try:
            os.nice(niceness - os.nice(0))
        except OSError:
            pass  # not allowed here: the job runs at the window's priority
    for name in warm:
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 (a module that fails here fails again, with its message, in the job)
            pass
    from hullplanner_app.core.base.jobs import run_in_process

    try:
        job = conn.recv()  # unpickling imports the job function's module
    except (EOFError, OSError):
        return
    except Exception as exc:  # noqa: BLE001 (a job that cannot be read: said in one sentence)
        queue.put(("error", f"The worker process could not read its job: {exc.__class__.__name__}: {exc}"))
        return
    func, args, kwargs, cwd = job
    try:
        os.chdir(cwd)  # relative paths mean what they meant when the job was started
    except OSError:
        pass
    run_in_process(queue, cancel_event, func, args, kwargs, 0)
