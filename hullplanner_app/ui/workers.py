"""Long work in a worker process, so the GUI never freezes.

open3d's Poisson and OMPL's solve hold the GIL for their whole run; in a thread
they would freeze the window. A ``ProcessJob`` runs a module-level function in a
spawned process. The function gets an ``emit(kind, *payload)`` callable for
progress and partial results; the job polls the queue from a Qt timer. Cancel
terminates the process. A process that dies without an answer (crash, kill) is
reported as an error, never as a hung progress bar.
"""

from __future__ import annotations

import multiprocessing
import queue
from typing import Callable

from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.base.jobs import run_in_process


class ProcessJob(QtCore.QObject):
    """Signals: ``progress(fraction, message)``, ``partial(kind, payload)``,
    ``finished(result)``, ``failed(sentence)``, ``cancelled()``."""

    progress = QtCore.Signal(float, str)
    partial = QtCore.Signal(str, object)
    finished = QtCore.Signal(object)
    failed = QtCore.Signal(str)
    cancelled = QtCore.Signal()

    def __init__(self, func: Callable, *args, parent=None, **kwargs):
        super().__init__(parent)
        ctx = multiprocessing.get_context("spawn")
        self._queue = ctx.Queue()
        self._cancel_event = ctx.Event()  # kept referenced: the child opens it after start
        self._process = ctx.Process(target=run_in_process, args=(self._queue, self._cancel_event, func, args, kwargs),
                                    daemon=True)
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(50)
        self._timer.timeout.connect(self._poll)
        self.running = False

    def start(self) -> None:
        self._process.start()
        self.running = True
        self._timer.start()

    def cancel(self) -> None:
        if self.running:
            self._stop()
            self.cancelled.emit()

    def _stop(self) -> None:
        self.running = False
        self._timer.stop()
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(2)
            if self._process.is_alive():
                self._process.kill()
        self._process.join(1)

    def _poll(self) -> None:
        dead = not self._process.is_alive()
        while self.running:
            try:
                # once the process is gone, wait briefly for what it sent last
                message = self._queue.get(timeout=0.5) if dead else self._queue.get_nowait()
            except queue.Empty:
                break
            self._handle(message)
        if self.running and dead:
            code = self._process.exitcode
            self._stop()
            self.failed.emit(f"The worker process stopped unexpectedly (exit code {code}); nothing was changed.")

    def _handle(self, message: tuple) -> None:
        kind = message[0]
        if kind == "progress":
            self.progress.emit(float(message[1]), str(message[2]))
        elif kind == "done":
            self._stop()
            self.finished.emit(message[1])
        elif kind == "error":
            self._stop()
            self.failed.emit(message[1])
        elif kind == "cancelled":
            self._stop()
            self.cancelled.emit()
        else:
            self.partial.emit(kind, message[1:])


def job_controls(layout, run_text: str, run_tip: str, run: Callable, cancel: Callable):
    """The Run / Cancel row, the progress bar and the status line of a panel that runs a
    ProcessJob, added to ``layout``; returns (run_button, cancel_button, progress, status)."""
    row = QtWidgets.QHBoxLayout()
    run_button = QtWidgets.QPushButton(run_text)
    run_button.setToolTip(run_tip)
    run_button.clicked.connect(run)
    cancel_button = QtWidgets.QPushButton("Cancel")
    cancel_button.setEnabled(False)
    cancel_button.clicked.connect(cancel)
    row.addWidget(run_button)
    row.addWidget(cancel_button)
    layout.addLayout(row)
    progress = QtWidgets.QProgressBar()
    progress.setRange(0, 100)
    progress.setValue(0)
    layout.addWidget(progress)
    status = QtWidgets.QLabel("")
    status.setWordWrap(True)
    layout.addWidget(status)
    return run_button, cancel_button, progress, status
