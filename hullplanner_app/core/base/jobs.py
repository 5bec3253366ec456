"""The state of one long task, shared by the code that works and the code that watches.

Every long step (meshing, planning, the GP, alignment, cleaning, saving, exports)
reports the same way, whether it runs in the CLI, a worker thread or a worker
process (ui/jobs.py runs them):

- ``emit(kind, *payload)``: the core's job functions take this callable;
  ``emit("progress", fraction, message)`` reports progress (fraction 0-1), any
  other ``kind`` is a partial result (``emit("component", name, mesh)``).
- a cancel test: the task asks it between chunks and raises
  :class:`~hullplanner_app.core.base.errors.Cancelled` (the one cancel exception).

A :class:`TaskState` is both: it is the ``emit`` callable, and it is an
Event-like cancel flag (``is_set``), so one object goes wherever a job function
takes ``emit=`` or ``cancel=``. Orange's ``TaskState``
(Orange/widgets/utils/concurrent.py) is the model. No Qt here: the state is
plain Python, so the CLI and the tests use it without a display.
"""

from __future__ import annotations

import os

import threading
import traceback
from typing import Callable

from hullplanner_app.core.base.errors import Cancelled, InputError


def no_emit(*_args) -> None:
    """The ``emit`` of a task nobody watches (the CLI, the tests)."""


def cancel_test(cancel) -> Callable[[], bool]:
    """A no-argument test from None, a callable or anything with ``is_set`` (an Event, a TaskState)."""
    if cancel is None:
        return lambda: False
    if hasattr(cancel, "is_set"):
        return cancel.is_set
    if callable(cancel):
        return lambda: bool(cancel())
    raise TypeError("cancel must be None, a callable or an Event")


class TaskState:
    """Progress (fraction and message), partial results and the cancel flag of one task.

    ``send(message)`` receives every report as a tuple, ``("progress", fraction,
    message)`` or ``(kind, *payload)``: a queue's ``put`` when a worker streams
    them to the window, nothing in the CLI. ``cancel``: an Event-like flag
    (threading or multiprocessing Event) shared with whoever may cancel; a fresh
    threading Event when not given.
    """

    def __init__(self, send: Callable[[tuple], None] | None = None, cancel=None):
        self._send = send
        self._cancel = threading.Event() if cancel is None else cancel
        self.fraction = 0.0
        self.message = ""
        self.partial: dict[str, tuple] = {}  # the last partial result of each kind

    # -- the emit(kind, *payload) protocol ---------------------------------------
    def __call__(self, kind: str, *payload) -> None:
        if kind == "progress":
            self.set_progress(*payload)
        else:
            self.set_partial(kind, *payload)

    def set_progress(self, fraction: float, message: str | None = None) -> None:
        """Report ``fraction`` (0-1) done; ``message`` says what is being done (None keeps the last)."""
        self.fraction = min(max(float(fraction), 0.0), 1.0)
        if message is not None:
            self.message = str(message)
        if self._send is not None:
            self._send(("progress", self.fraction, self.message))

    def set_partial(self, kind: str, *payload) -> None:
        """A partial result the watcher may show before the task ends (a component's mesh, a preview)."""
        self.partial[kind] = payload
        if self._send is not None:
            self._send((kind, *payload))

    def progress_callback(self, message: str = "", start: float = 0.0, end: float = 1.0) -> Callable[[float], None]:
        """A ``progress(fraction)`` callable for core functions that take one, mapped to [start, end]."""
        return lambda f: self.set_progress(start + (end - start) * float(f), message)

    # -- cancelling ------------------------------------------------------------------
    def cancel(self) -> None:
        self._cancel.set()

    def is_set(self) -> bool:
        """True once cancel was asked (the Event protocol, so a TaskState is a ``cancel=`` too)."""
        return self._cancel.is_set()

    cancelled = property(is_set)

    def check(self) -> None:
        """Raise Cancelled when cancel was asked: call it between chunks of work."""
        if self._cancel.is_set():
            raise Cancelled()


def run_task(func: Callable, args: tuple, kwargs: dict, state: TaskState) -> tuple:
    """Run ``func(*args, emit=state, **kwargs)`` and say how it ended, as a message:
    ("done", result), ("cancelled",) or ("error", one sentence[, traceback])."""
    try:
        result = func(*args, emit=state, **kwargs)
    except Cancelled:
        return ("cancelled",)
    except InputError as exc:
        return ("error", str(exc))
    except OSError as exc:
        where = exc.filename or "a file"
        return ("error", f"{where}: cannot be written or read ({exc.strerror or exc}).")
    except Exception as exc:  # a bug: say what it was, with the details for a report
        return ("error", f"The worker failed: {exc.__class__.__name__}: {exc}", traceback.format_exc())
    if state.is_set():
        return ("cancelled",)
    return ("done", result)


def run_in_process(queue, cancel_event, func: Callable, args: tuple, kwargs: dict, nice: int = 0) -> None:
    """Entry of a worker process (ui/jobs.py): run ``func`` with a TaskState that puts
    its reports on ``queue``, then put how it ended. ``nice`` lowers the process's CPU
    priority first (where the system has it), so that the window that started it is
    served first when both want the CPU."""
    if nice and hasattr(os, "nice"):
        try:
            os.nice(nice)
        except OSError:
            pass  # not allowed here: the job runs at the window's priority
    state = TaskState(queue.put, cancel_event)
    queue.put(run_task(func, args, kwargs, state))
