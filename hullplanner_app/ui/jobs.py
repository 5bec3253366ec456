"""One way to run long work off the GUI thread: a JobRunner per kind of job, and the
Run / Cancel / progress / status block every step panel shows.

A job is a function ``func(*args, emit=state, **kwargs)`` where ``state`` is a
core.base.jobs.TaskState: the ``emit(kind, *payload)`` callable of the core's job
functions and an Event-like cancel flag. It runs

- in a worker **process** (``mode="process"``) when it holds the GIL for long: open3d's
  Poisson, OMPL's solve, numpy's sorts in the cleaning filters. The process is a spare
  started ahead (WorkerPool, ui/worker.py), so the job does not wait for an interpreter
  and its imports. Cancel terminates the process; a process that dies
  without an answer (crash, out-of-memory kill) is reported as an error, never as a
  hung progress bar. Arguments and results must pickle; ``func`` must be a
  module-level function.
- in a worker **thread** (``mode="thread"``) when it releases the GIL (numpy, scipy,
  zlib, file writes). Cancel sets the flag, which the task checks between chunks; from
  then on the job counts as cancelled and whatever the thread still reports is dropped.

Both report through one queue that a Qt timer drains on the GUI thread, so every
signal below arrives there. Starting a job on a runner cancels the job it runs
(a newer slider value, a second click). The result is applied by the ``on_finished``
callback on the GUI thread, as one edit, so undo sees one step.

superqt's ``thread_worker`` covers threads only; the process mode and the one queue
protocol for both are why this is hand-written (Orange's ConcurrentWidgetMixin is the
model for the state object and the start / cancel / partial-result calls).
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import threading
import time
from typing import Callable

from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.base.jobs import TaskState, run_task

POLL_MS = 30
PROCESS_GRACE_S = 1.0  # how long a dead process's last words may take to arrive
# a worker process runs this much below the window's CPU priority: on a machine whose cores
# the job fills, the window (and a software renderer's drawing threads) are served first
_NICE = os.environ.get("HULLPLANNER_WORKER_NICE", "10").strip()
WORKER_NICE = int(_NICE) if _NICE.lstrip("-").isdigit() else 10  # not a whole number: the default
REFILL_MS = 2000  # a spare worker is started this long after a process job ended (WorkerPool)
REPAINTS_PER_S = 10  # the progress bar's repaint can redraw the 3-D view (30 ms on a software-rendered one)


class JobRunner(QtCore.QObject):
    """Runs one job at a time of one kind. Signals (all on the GUI thread):
    ``started()``, ``progress(fraction, message)``, ``partial(kind, payload tuple)``,
    ``finished(result)``, ``failed(sentence)``, ``cancelled()``, and ``ended()`` after
    any of the last three."""

    started = QtCore.Signal()
    progress = QtCore.Signal(float, str)
    partial = QtCore.Signal(str, object)
    finished = QtCore.Signal(object)
    failed = QtCore.Signal(str)
    cancelled = QtCore.Signal()
    ended = QtCore.Signal()

    def __init__(self, parent=None, name: str = "job"):
        super().__init__(parent)
        self.name = name
        self.what = "The job"  # how the status line names the running job ("Meshing")
        self.state: TaskState | None = None
        self.thread: threading.Thread | None = None
        self.process = None  # multiprocessing.Process of a process job
        self.launcher: threading.Thread | None = None  # the thread that starts it
        self.started_count = 0
        self.cancelled_count = 0
        self._queue = None
        self._callbacks: dict = {}
        self._dead_since: float | None = None
        self._dying: list = []  # terminated processes still to reap
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(POLL_MS)
        self._timer.timeout.connect(self._poll)

    @property
    def running(self) -> bool:
        return self._queue is not None

    def start(self, func: Callable, *args, mode: str = "thread", what: str = "The job",
              on_finished: Callable | None = None, on_partial: Callable | None = None,
              on_failed: Callable | None = None, on_cancelled: Callable | None = None, **kwargs) -> TaskState | None:
        """Run ``func(*args, emit=state, **kwargs)`` off the GUI thread (cancelling the job
        running now); ``on_finished(result)`` and ``on_partial(kind, payload)`` are
        called on the GUI thread for this job only. Returns the job's TaskState
        (None for a process job: its state lives in the child)."""
        if mode not in ("thread", "process"):
            raise ValueError("mode must be 'thread' or 'process'")
        self.cancel()
        self.what = what
        self._callbacks = {"finished": on_finished, "partial": on_partial, "failed": on_failed,
                           "cancelled": on_cancelled}
        self._dead_since = None
        self.started_count += 1
        mailbox: queue.Queue = queue.Queue()
        self._queue = mailbox
        if mode == "process":
            worker = POOL.take()  # started ahead when it could be (WorkerPool): no interpreter start now
            self._cancel_event = worker.cancel_event
            self.state = None
            self.thread = None
            self.process = worker.process
            # a process's start writes its arguments into a pipe the child reads only after its
            # interpreter started and imported ``func``'s module: 0.3-2 s on the GUI thread
            # before (bench_gui); a launcher thread starts it (or hands the job to the spare),
            # then relays the child's messages into the mailbox: reading a large result (a
            # mesh) from the pipe waits for the child to write all of it, 0.4-0.9 s on the GUI
            # thread before (bench_gui)
            self.launcher = threading.Thread(target=self._launch, args=(worker, (func, args, kwargs), mailbox),
                                             name=f"hullplanner-{self.name}-launch", daemon=True)
            self.launcher.start()
        else:
            state = self.state = TaskState(mailbox.put)
            self.process = self.launcher = None
            self.thread = threading.Thread(target=self._work, args=(mailbox, func, args, kwargs, state),
                                           name=f"hullplanner-{self.name}", daemon=True)
            self.thread.start()
        self._timer.start()
        self.started.emit()
        return self.state

    def cancel(self) -> None:
        """Stop the running job (if any): its result will never be applied."""
        if not self.running:
            return
        self._stop()
        self.cancelled_count += 1
        self._end("cancelled")

    def wait(self, timeout_s: float = 60.0) -> bool:
        """Process events until the job ended (for scripts and the self-test); True if it did."""
        deadline = time.monotonic() + timeout_s
        while self.running and time.monotonic() < deadline:
            QtWidgets.QApplication.processEvents(QtCore.QEventLoop.AllEvents, 20)
            self._poll()
            time.sleep(0.005)
        return not self.running

    # -- internals -----------------------------------------------------------------
    def _launch(self, worker: "Worker", job: tuple, mailbox) -> None:
        """Start ``worker`` if it is not yet (on the launcher thread; a start that fails is the
        job's error), hand it ``job``, then move what it sends into ``mailbox`` until its last
        message, its death, or the job's end (the GUI thread drops the mailbox)."""
        process, channel = worker.process, worker.channel
        try:
            if not worker.started:
                worker.start()
            worker.conn.send((*job, os.getcwd()))
        except (BrokenPipeError, EOFError, ConnectionResetError):
            return  # the worker died before its job reached it: _poll reports it after the grace period
        except Exception as exc:  # e.g. an argument that does not pickle: a bug, said in one sentence
            mailbox.put(("error", f"The worker process could not start: {exc.__class__.__name__}: {exc}"))
            return
        finally:
            worker.conn.close()
        while self._queue is mailbox:
            try:
                message = channel.get(timeout=0.1)
            except queue.Empty:
                if not process.is_alive() and channel.empty():
                    return  # died without a last word: _poll reports it after the grace period
                continue
            except (OSError, EOFError, ValueError):
                return
            mailbox.put(message)
            if message[0] in ("done", "error", "cancelled"):
                return

    @staticmethod
    def _work(mailbox, func, args, kwargs, state) -> None:
        """A thread job's thread: below the window's priority where threads have their own
        (Linux; the threads it starts inherit it), then the work."""
        if WORKER_NICE and hasattr(os, "setpriority"):
            try:
                tid = threading.get_native_id()
                os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + WORKER_NICE))
            except OSError:
                pass
        mailbox.put(run_task(func, args, kwargs, state))

    def _stop(self) -> None:
        if self.state is not None:
            self.state.cancel()
        if self.process is not None:
            self._cancel_event.set()
            self._dying.append((self.process, self.launcher, None))
            self._reap()
        self._queue = None  # what the old job still sends is dropped with its queue

    def _reap(self) -> None:
        """Terminate stopped processes once started, kill them 2 s later, join the dead."""
        still = []
        for process, launcher, since in self._dying:
            if process.is_alive():  # (the launcher may still be relaying: the job's mailbox is gone)
                if since is None:
                    process.terminate()
                    since = time.monotonic()
                elif time.monotonic() - since > 2.0:
                    process.kill()
                still.append((process, launcher, since))
            elif process.exitcode is not None:
                process.join(0)
            elif launcher is not None and launcher.is_alive():
                still.append((process, launcher, since))  # still starting: terminated once it runs
        self._dying = still

    def _poll(self) -> None:
        self._reap()
        if not self.running:
            if not self._dying:
                self._timer.stop()
            return
        mailbox, last_progress = self._queue, None
        while self._queue is mailbox:
            try:
                message = mailbox.get_nowait()
            except queue.Empty:
                break
            kind = message[0]
            if kind == "progress":
                last_progress = message  # only the newest of a batch is shown
                continue
            if last_progress is not None:
                self.progress.emit(float(last_progress[1]), str(last_progress[2]))
                last_progress = None
            if kind in ("done", "error", "cancelled"):
                self._stop()
                self._end({"done": "finished", "error": "failed", "cancelled": "cancelled"}[kind], *message[1:2])
                return
            self.partial.emit(kind, message[1:])
            if self._callbacks.get("partial"):
                self._callbacks["partial"](kind, message[1:])
            if self._queue is mailbox and not mailbox.empty():
                # one partial result per turn of the event loop: its drawing (a preview's
                # upload) and the next message's (the final result's) would make one stall
                QtCore.QTimer.singleShot(0, self, self._poll)
                return
        if last_progress is not None and self._queue is mailbox:
            self.progress.emit(float(last_progress[1]), str(last_progress[2]))
        if self._queue is mailbox and not self._alive():
            if self._dead_since is None:
                self._dead_since = time.monotonic()
            elif time.monotonic() - self._dead_since > PROCESS_GRACE_S:
                code = self.process.exitcode if self.process is not None else None
                self._stop()
                self._end("failed", f"The worker {'process' if code is not None else 'thread'} stopped unexpectedly"
                                    f"{f' (exit code {code})' if code is not None else ''}; nothing was changed.")

    def _alive(self) -> bool:
        if self.process is not None:  # starting (the launcher is alive and no exit code yet) or running
            starting = self.launcher is not None and self.launcher.is_alive() and self.process.exitcode is None
            return starting or self.process.is_alive()
        return self.thread is not None and self.thread.is_alive()

    def _end(self, how: str, payload=None) -> None:
        if self.process is not None:  # the spare for the next process job, once this result is drawn: its
            QtCore.QTimer.singleShot(REFILL_MS, POOL.warm)  # interpreter start would compete with the drawing
        callback = self._callbacks.get(how)
        self._callbacks = {}
        if how == "finished":
            self.finished.emit(payload)
        elif how == "failed":
            self.failed.emit(str(payload))
        else:
            self.cancelled.emit()
        if callback is not None:
            callback(payload) if how in ("finished", "failed") else callback()
        if not self.running:  # (the callback may have started the next job: then it has not ended)
            self.ended.emit()


class Worker:
    """One worker process (ui/worker.serve) for one job: its pipe for the job, its queue for
    the reports and its cancel flag, made before it starts (a spawned child gets them only
    at its start)."""

    def __init__(self, nice: int = WORKER_NICE):
        from hullplanner_app.ui.worker import serve

        ctx = multiprocessing.get_context("spawn")
        self.conn, child_end = ctx.Pipe(duplex=False)[::-1]
        self.channel = ctx.Queue()
        self.cancel_event = ctx.Event()
        self.niceness = min(19, os.nice(0) + nice) if hasattr(os, "nice") else 0  # the worker's, absolute
        self.process = ctx.Process(target=serve, args=(child_end, self.channel, self.cancel_event, self.niceness),
                                   daemon=True, name="hullplanner-worker")
        self._child_end = child_end
        self.started = False

    def start(self) -> None:
        self.process.start()
        self._child_end.close()  # the child has its own: a dead child shows as EOF on ours
        self.started = True
        if hasattr(os, "setpriority") and self.process.pid is not None:
            try:  # below the window from its interpreter's start on, not only once it runs serve()
                os.setpriority(os.PRIO_PROCESS, self.process.pid, self.niceness)
            except OSError:
                pass  # serve() lowers it itself

    def usable(self) -> bool:
        return self.started and self.process.is_alive()

    def stop(self) -> None:
        self.conn.close()  # the child's recv ends: it exits
        if self.process.is_alive():
            self.process.terminate()


class WorkerPool:
    """One spare worker process, started ahead on a thread of its own, so that a process job
    starts without waiting 0.5-2 s for an interpreter and the imports (ui/worker.py; the
    spare imports numpy, scipy's neighbour search and the cleaning while it waits, at the
    worker priority). A job takes the spare; a new one is started when that job ends."""

    def __init__(self):
        self._spare: Worker | None = None
        self._lock = threading.Lock()
        self._starting = False

    def take(self) -> Worker:
        """The spare when there is a live one (taken: the next job gets a new one), else a new
        worker, not started (the job's launcher thread starts it)."""
        with self._lock:
            spare, self._spare = self._spare, None
        if spare is not None and spare.usable() and spare.process.pid is not None:
            return spare
        if spare is not None:
            spare.stop()
        return Worker()

    def warm(self) -> None:
        """Start a spare on a thread of its own unless there is one (or one starting)."""
        with self._lock:
            if self._spare is not None or self._starting:
                return
            self._starting = True
        threading.Thread(target=self._start_spare, name="hullplanner-spare", daemon=True).start()

    def _start_spare(self) -> None:
        try:
            worker = Worker()
            worker.start()
        except Exception:  # noqa: BLE001 (no spare: the next job starts its own worker and says why)
            worker = None
        with self._lock:
            self._starting = False
            if worker is not None and self._spare is None:
                self._spare = worker
            elif worker is not None:
                worker.stop()

    def drop(self) -> None:
        """Stop the spare (run_gui, when the application's event loop has ended)."""
        with self._lock:
            spare, self._spare = self._spare, None
        if spare is not None:
            spare.stop()


POOL = WorkerPool()


def set_progress_value(bar: QtWidgets.QProgressBar, value: int) -> None:
    """Set a progress bar without QProgressBar's synchronous repaint: in a window with the
    3-D view, a synchronous repaint re-renders the whole scene (0.5-0.9 s with software
    OpenGL on a busy machine); update() joins the next frame instead."""
    bar.setUpdatesEnabled(False)
    bar.setValue(value)
    bar.setUpdatesEnabled(True)
    bar.update()


class JobControls(QtWidgets.QWidget):
    """The Run / Cancel row, the progress bar and the status line, following a JobRunner:
    Run is off and Cancel on while it runs; progress repaints at most ten times a second;
    the status line says what the job does, and how it ended."""

    def __init__(self, runner: JobRunner, run_text: str | None, run_tip: str = "", run: Callable | None = None,
                 parent=None, cancel_text: str = "Cancel", compact: bool = False):
        """``compact``: one row (status, bar, Cancel) shown only while a job runs: the
        window's status bar block for opening, saving and exports."""
        super().__init__(parent)
        self.runner, self.compact = runner, compact
        layout = QtWidgets.QHBoxLayout(self) if compact else QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        row = layout if compact else QtWidgets.QHBoxLayout()
        self.run_button = None
        if run_text is not None:
            self.run_button = QtWidgets.QPushButton(run_text)
            self.run_button.setToolTip(run_tip)
            if run is not None:
                self.run_button.clicked.connect(run)
            row.addWidget(self.run_button)
        self.cancel_button = QtWidgets.QPushButton(cancel_text)
        self.cancel_button.setToolTip("Stop the running job; nothing is changed (Esc in the panel)")
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(runner.cancel)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 100)
        self.progress.setValue(0)
        self.status = QtWidgets.QLabel("")
        if compact:
            self.progress.setMaximumWidth(160)
            self.cancel_button.setMaximumWidth(90)
            layout.addWidget(self.status)
            layout.addWidget(self.progress)
            layout.addWidget(self.cancel_button)
            self.setVisible(False)
            runner.ended.connect(lambda: self.setVisible(False))
        else:
            row.addWidget(self.cancel_button)
            layout.addLayout(row)
            layout.addWidget(self.progress)
            self.status.setWordWrap(True)
            layout.addWidget(self.status)
        self._shown_at = 0.0
        runner.started.connect(self._started)
        runner.progress.connect(self._progress)
        runner.finished.connect(lambda _result: self._ended(100))
        runner.failed.connect(lambda _sentence: self._ended(0, f"{runner.what} failed; the project is unchanged."))
        runner.cancelled.connect(lambda: self._ended(0, f"{runner.what} cancelled; the project is unchanged."))

    def _started(self) -> None:
        if self.compact:
            self.setVisible(True)
        if self.run_button is not None:
            self.run_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        set_progress_value(self.progress, 0)
        self.status.setText(f"{self.runner.what}: starting…")

    def _progress(self, fraction: float, message: str) -> None:
        value, now = int(100 * fraction), time.monotonic()
        if message:
            self.status.setText(message)
        if value != self.progress.value() and (now - self._shown_at >= 1.0 / REPAINTS_PER_S or value >= 100):
            self._shown_at = now
            set_progress_value(self.progress, value)

    def _ended(self, value: int, message: str | None = None) -> None:
        if self.run_button is not None:
            self.run_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        set_progress_value(self.progress, value)
        if message is not None:
            self.status.setText(message)


class JobPanel(QtWidgets.QWidget):
    """The base of a step panel that runs long jobs: ``self.jobs`` (a JobRunner), the
    controls block from :meth:`add_job_controls`, ``running``, ``cancel()``, and
    failures shown to the operator as one sentence."""

    def __init__(self, window, name: str = "job"):
        super().__init__(window)
        self.window = window
        self.jobs = JobRunner(self, name)
        self.jobs.failed.connect(self._job_failed)
        self.controls: JobControls | None = None
        QtCore.QTimer.singleShot(1000, POOL.warm)  # a worker process ready before the first process job

    def add_job_controls(self, layout, run_text: str | None, run_tip: str = "", run: Callable | None = None):
        """The Run / Cancel / progress / status block, added to ``layout``; also sets
        ``run_button``, ``cancel_button``, ``progress`` and ``status`` on the panel."""
        self.controls = JobControls(self.jobs, run_text, run_tip, run, self)
        layout.addWidget(self.controls)
        self.run_button, self.cancel_button = self.controls.run_button, self.controls.cancel_button
        self.progress, self.status = self.controls.progress, self.controls.status
        return self.controls

    @property
    def running(self) -> bool:
        return self.jobs.running

    def cancel(self) -> None:
        self.jobs.cancel()

    def _job_failed(self, sentence: str) -> None:
        self.window.show_error(sentence)

    def start_edit_job(self, func: Callable, *args, what: str, apply: Callable, mode: str = "thread", **kwargs):
        """A job whose result becomes an edit of the project: ``apply(result)`` runs on the
        GUI thread when it finishes, unless the project was edited (or replaced) meanwhile;
        then nothing is applied, and the status line says to run it again."""
        stamp = project_stamp(self.window.project)

        def finished(result) -> None:
            if project_stamp(self.window.project) != stamp:
                self.status.setText(f"The project changed while {what[:1].lower() + what[1:]} ran; nothing was "
                                    "applied. Run it again.")
                return
            apply(result)

        return self.jobs.start(func, *args, mode=mode, what=what, on_finished=finished, **kwargs)


def project_stamp(project) -> tuple:
    """What changes when the project is edited, undone, redone or replaced."""
    history = project.history
    return (id(project), history.position, len(history.edits), id(history.edits[-1]) if history.edits else None)
