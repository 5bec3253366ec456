"""The Planner's export job, in a module without Qt: a worker process imports only this
and the core (its start-up stays short), the HTML report's plots and surface sampling
run there, not on a thread that holds the GIL beside the window."""

from __future__ import annotations

from pathlib import Path

from hullplanner_app.core.base.errors import InputError


def write_export(mission, fmt: str, path: str, mesh, rows, variance, emit):
    """The Planner's export job (a thread, or a worker process for the HTML report): the
    mission written as ``fmt``; a file that cannot be written is one sentence."""
    from hullplanner_app.core.mission.export import export_mission

    emit("progress", 0.0, f"Writing {Path(path).name}…")
    try:  # the report's plots are drawn here, off the GUI thread, on Agg figures of their own
        return export_mission(mission, fmt, path, mesh=mesh, evaluation_rows=rows, variance=variance)
    except OSError as exc:
        raise InputError(f"cannot be written ({exc.strerror or exc})", path) from None
