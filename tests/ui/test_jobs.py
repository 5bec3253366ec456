"""One job mechanism, and nothing long on the GUI thread.

The runner's contract (progress, partial results, a failure as one sentence, a new job
cancelling the running one), then each step the operator starts by a button, with the
event loop watched (ui/watchdog.StallWatch): the step's work function is held until the
GUI's 10 ms timer has ticked three more times. On the GUI thread it could never see a
tick (the loop is blocked while it waits), so "saw the ticks, on another thread" is
the proof that the window stayed responsive while the work ran. A step that runs in a
worker process (the cleaning filters, Auto clean, Auto partition) has its core function
replaced in this process by one that fails: its result shows the worker's copy ran. No
timing thresholds: the stalls themselves are measured in benchmarks/bench_gui.py.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from PySide6 import QtCore, QtWidgets

from hullplanner_app.core.base.errors import Cancelled, InputError
from hullplanner_app.core.survey.survey import SPECKLE
from hullplanner_app.ui.jobs import JobRunner
from hullplanner_app.ui.watchdog import StallWatch
from tests.ui.conftest import SAMPLE, open_and_wait

pytestmark = pytest.mark.gui
GUI_THREAD = threading.get_ident()


def held_until_ticks(real, watch: StallWatch, seen: list, ticks: int = 3, timeout_s: float = 10.0):
    """``real`` that first waits until the GUI loop has ticked ``ticks`` more times (or the
    timeout); records (thread id, ticks seen) in ``seen``."""
    def wrapper(*args, **kwargs):
        start, deadline = watch.ticks, time.monotonic() + timeout_s
        while watch.ticks < start + ticks and time.monotonic() < deadline:
            time.sleep(0.005)
        seen.append((threading.get_ident(), watch.ticks - start))
        return real(*args, **kwargs)
    return wrapper


def not_in_this_process(name: str):
    """A stand-in for a job's core function in the window's process: a job that runs there
    (on the GUI thread or a thread beside it) fails with this; a worker process imports
    the real one."""
    def here(*_args, **_kwargs):
        raise AssertionError(f"{name} ran in the window's process")
    return here


def run_in_a_worker_process(qtbot, panel, watch, start) -> None:
    """Start a panel's job; it runs in a worker process (the runner's process, a child of
    this one) while the GUI loop keeps ticking, and ends."""
    import os

    ticks = watch.ticks
    start()
    assert panel.running and panel.cancel_button.isEnabled()
    process = panel.jobs.process
    assert process is not None and process.pid != os.getpid()
    qtbot.waitUntil(lambda: not panel.running, timeout=60000)
    assert watch.ticks >= ticks + 3  # the event loop kept running while the work did


def assert_ran_off_the_gui_thread(seen: list) -> None:
    assert seen, "the work function was never called"
    for thread, ticks in seen:
        assert thread != GUI_THREAD
        assert ticks >= 3  # the event loop kept running while the work did


# -- the runner ---------------------------------------------------------------------------
def test_a_thread_job_reports_progress_partials_and_its_result(qtbot):
    runner = JobRunner(name="test")
    got = {"progress": [], "partial": [], "finished": []}
    runner.progress.connect(lambda f, m: got["progress"].append((f, m)))
    runner.partial.connect(lambda kind, payload: got["partial"].append((kind, payload)))

    def work(n, emit):
        for k in range(n):
            emit("progress", (k + 1) / n, f"step {k + 1}")
            emit("piece", k, threading.get_ident())
        return n * 10

    with qtbot.waitSignal(runner.ended, timeout=10000):
        runner.start(work, 3, what="Counting", on_finished=got["finished"].append)
    assert got["finished"] == [30] and not runner.running
    assert [p[1][0] for p in got["partial"]] == [0, 1, 2]
    assert all(p[1][1] != GUI_THREAD for p in got["partial"])  # it ran on the worker thread
    assert got["progress"][-1] == (1.0, "step 3")


def test_a_new_job_cancels_the_running_one_and_only_the_newest_result_counts(qtbot):
    runner = JobRunner(name="test")
    results, stopped = [], threading.Event()

    def endless(emit):
        while True:
            emit.check()  # raises Cancelled once cancelled
            time.sleep(0.01)

    def guarded(emit):
        try:
            endless(emit)
        except Cancelled:
            stopped.set()
            raise

    runner.start(guarded, on_finished=results.append)
    old_state = runner.state
    with qtbot.waitSignal(runner.finished, timeout=10000):
        runner.start(lambda emit: "second", on_finished=results.append)
    assert old_state.is_set() and runner.cancelled_count == 1 and runner.started_count == 2
    assert stopped.wait(5)  # the old thread saw its flag and stopped
    assert results == ["second"]


def test_a_failure_is_one_sentence_and_a_cancelled_job_says_so(qtbot):
    runner = JobRunner(name="test")
    failed, cancelled = [], []
    runner.failed.connect(failed.append)
    runner.cancelled.connect(lambda: cancelled.append(True))

    def bad(emit):
        raise InputError("the cloud has no sensor positions", "survey.ply")

    with qtbot.waitSignal(runner.ended, timeout=10000):
        runner.start(bad)
    assert failed == ["survey.ply: the cloud has no sensor positions."]
    runner.start(lambda emit: time.sleep(5))
    runner.cancel()
    assert cancelled == [True] and not runner.running


# -- the steps, as the operator starts them ---------------------------------------------------
def _big_result(n: int, emit):
    """A process job's work: progress, then a result of ``n`` float64s (a mesh's size)."""
    emit("progress", 0.5, "half way")
    return np.arange(n, dtype=np.float64)


def test_a_process_job_s_messages_are_read_off_the_gui_thread(qtbot, monkeypatch):
    """Reading a large result from the worker's pipe waits until the worker has written
    all of it: the runner's relay thread reads, never the GUI thread."""
    import multiprocessing.queues

    readers = []
    real_get = multiprocessing.queues.Queue.get

    def get(self, *args, **kwargs):
        message = real_get(self, *args, **kwargs)
        readers.append((threading.get_ident(), message[0]))
        return message

    monkeypatch.setattr(multiprocessing.queues.Queue, "get", get)
    monkeypatch.setattr(multiprocessing.queues.Queue, "get_nowait", lambda self: get(self, False))
    runner, got = JobRunner(name="test"), []
    with qtbot.waitSignal(runner.ended, timeout=60000):
        runner.start(_big_result, 2_000_000, mode="process", what="Sending", on_finished=got.append)
    assert len(got) == 1 and got[0].shape == (2_000_000,) and got[0][-1] == 1_999_999
    assert [kind for _, kind in readers] == ["progress", "done"]
    assert all(thread != GUI_THREAD for thread, _ in readers)


def _pid(emit):
    import os

    return os.getpid()


def test_a_process_job_takes_the_worker_started_ahead_and_a_new_one_follows(qtbot):
    """No interpreter start after the click: the job runs in the spare worker process."""
    from hullplanner_app.ui.jobs import POOL

    POOL.warm()
    qtbot.waitUntil(lambda: POOL._spare is not None, timeout=30000)
    spare = POOL._spare.process
    runner, got = JobRunner(name="test"), []
    with qtbot.waitSignal(runner.ended, timeout=60000):
        runner.start(_pid, mode="process", what="Asking", on_finished=got.append)
    assert got == [spare.pid]
    qtbot.waitUntil(lambda: POOL._spare is not None, timeout=30000)  # the next job's, started when this one ended
    assert POOL._spare.process is not spare and POOL._spare.process.is_alive()


def _niceness(emit):
    import os

    return os.nice(0)


def test_a_worker_process_runs_below_the_window_s_priority(qtbot):
    """On a machine whose cores a job fills, the window is served first."""
    import os

    from hullplanner_app.ui.jobs import WORKER_NICE

    runner, got = JobRunner(name="test"), []
    with qtbot.waitSignal(runner.ended, timeout=60000):
        runner.start(_niceness, mode="process", what="Asking", on_finished=got.append)
    assert WORKER_NICE > 0 and got == [min(19, os.nice(0) + WORKER_NICE)]
    if hasattr(os, "setpriority") and os.uname().sysname == "Linux":  # a thread of its own priority
        with qtbot.waitSignal(runner.ended, timeout=10000):
            runner.start(lambda emit: os.getpriority(os.PRIO_PROCESS, threading.get_native_id()),
                         on_finished=got.append)
        assert got[-1] == min(19, os.nice(0) + WORKER_NICE)


@pytest.fixture
def watch(qtbot, request):
    """The GUI loop watched for the whole test; its longest stall (and the GUI thread's own
    CPU in it) is recorded on the test and reported at the end of the run (conftest's
    terminal summary), never asserted: the figures that count are bench_gui's."""
    w = StallWatch(10)
    w.start()
    yield w
    w.stop()
    request.node.user_properties.append(("gui_stall", {"longest_ms": round(w.longest_ms, 1),
                                                       "gui_cpu_ms": round(w.longest_cpu_ms, 1),
                                                       "over_100ms": w.stalls_over(100.0), "ticks": w.ticks}))


def _button(panel, text: str) -> QtWidgets.QPushButton:
    return next(b for b in panel.findChildren(QtWidgets.QPushButton) if b.text().startswith(text))


@pytest.mark.slow
def test_opening_runs_off_the_gui_thread_auto_clean_and_a_filter_in_a_worker_process(qtbot, window, watch,
                                                                                   monkeypatch):
    from hullplanner_app.core.cleaning import cleaning
    from hullplanner_app.ui import main_window

    seen = []
    monkeypatch.setattr(main_window, "open_document", held_until_ticks(main_window.open_document, watch, seen))
    open_and_wait(qtbot, window, SAMPLE)
    assert window.project.cloud is not None
    assert_ran_off_the_gui_thread(seen)

    panel, project = window.cleaning_panel, window.project
    window.docks["cleaning"].raise_()
    monkeypatch.setattr(cleaning, "auto_clean", not_in_this_process("auto_clean"))
    edits = len(project.history.edits)
    run_in_a_worker_process(qtbot, panel, watch, lambda: qtbot.mouseClick(panel.auto_button, QtCore.Qt.LeftButton))
    assert len(project.history.edits) >= edits + 3  # one undoable edit per step, applied at the end

    monkeypatch.setattr(cleaning, "radius_outlier_mask", not_in_this_process("radius_outlier_mask"))
    panel.neighbours.setValue(40)
    kept = int(project.layers["keep"].sum())
    run_in_a_worker_process(qtbot, panel, watch,
                            lambda: qtbot.mouseClick(_button(panel, "Isolated points"), QtCore.Qt.LeftButton))
    assert project.history.edits[-1].kind == "radius" and int(project.layers["keep"].sum()) < kept
    qtbot.keyClick(window, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)  # one Ctrl+Z undoes the whole filter
    assert int(project.layers["keep"].sum()) == kept


def test_a_filter_result_is_dropped_when_the_project_changed_meanwhile(qtbot, window, watch):
    open_and_wait(qtbot, window, SAMPLE)
    panel, project = window.cleaning_panel, window.project
    qtbot.mouseClick(_button(panel, "Outliers"), QtCore.Qt.LeftButton)
    assert panel.running and panel.jobs.process is not None  # its result comes from the worker, later
    keep = project.layers["keep"].copy()
    keep[:5] = False
    window.record("keep", keep, "box", "Remove 5 points", {})  # the operator edits while it runs
    qtbot.waitUntil(lambda: not panel.running, timeout=60000)
    assert project.history.edits[-1].kind == "box"  # the stale result was not applied over the edit
    assert "nothing was applied" in panel.status.text()


@pytest.mark.slow
def test_auto_partition_in_a_worker_process_save_and_export_off_the_gui_thread(qtbot, window, watch, monkeypatch, tmp_path):
    from hullplanner_app.core.cleaning import components
    from hullplanner_app.core.document import interchange
    from hullplanner_app.core.document import project as project_module

    open_and_wait(qtbot, window, SAMPLE)
    project = window.project
    truth = project.cloud.attributes["truth"]
    window.record("keep", truth < SPECKLE, "truth", "surface points only", {})

    seen = []
    monkeypatch.setattr(components, "auto_partition", not_in_this_process("auto_partition"))
    window.docks["components"].raise_()
    comps = window.components_panel
    run_in_a_worker_process(qtbot, comps, watch, lambda: qtbot.mouseClick(comps.auto_button, QtCore.Qt.LeftButton))
    assert project.history.edits[-1].kind == "auto-partition"
    assert np.any(project.layers["component"][project.layers["keep"]] >= 0)

    seen.clear()
    snapshot_write = project_module.ProjectSnapshot.write
    monkeypatch.setattr(project_module.ProjectSnapshot, "write", held_until_ticks(snapshot_write, watch, seen))
    target = tmp_path / "job.hullproj"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(target), ""))
    window.save_action.trigger()
    assert window.save_jobs.running and window.isWindowModified()
    qtbot.waitUntil(lambda: not window.save_jobs.running, timeout=60000)
    assert_ran_off_the_gui_thread(seen)
    assert target.exists() and not window.isWindowModified() and project.path == target

    seen.clear()
    monkeypatch.setattr(interchange, "export_cloud", held_until_ticks(interchange.export_cloud, watch, seen))
    out = tmp_path / "kept.ply"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(out), "PLY (*.ply)"))
    window.export_cloud_action.trigger()
    qtbot.waitUntil(lambda: not window.export_jobs.running, timeout=60000)
    assert_ran_off_the_gui_thread(seen)
    assert out.exists()


def test_the_nearest_face_search_before_plan_is_not_on_the_gui_thread(qtbot, window, monkeypatch,
                                                                       small_survey_folder):
    from hullplanner_app.core.base.geometry import TriangleMesh
    from hullplanner_app.core.uncertainty import gpis

    calls = []
    monkeypatch.setattr(gpis, "nearest_face_normals", lambda *a, **k: calls.append(threading.get_ident()))
    open_and_wait(qtbot, window, small_survey_folder / "survey.json")
    lo, hi = window.project.cloud.points.min(0), window.project.cloud.points.max(0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    window.project.meshes["final mesh"] = TriangleMesh(corners, faces)
    window.project_edited()
    panel = window.planner_panel
    panel.set_rule("coverage")
    panel.set_stop("views", 3)
    panel.run()
    assert panel.running and panel.jobs.process is not None  # planning runs in a worker process
    panel.cancel()
    assert not panel.running and "cancelled" in panel.status.text()
    assert calls == []  # the kept points' normals are searched in the worker, never here


def test_the_watch_tells_a_busy_stall_from_a_waiting_one(qtbot):
    def busy():
        end = time.thread_time() + 0.15
        while time.thread_time() < end:
            pass

    for stall, worked in ((busy, True), (lambda: time.sleep(0.15), False)):
        watch = StallWatch(10).start()
        QtCore.QTimer.singleShot(20, stall)
        qtbot.wait(300)
        watch.stop()
        assert watch.longest_ms >= 140
        assert (watch.longest_cpu_ms >= 140) == worked, (watch.longest_ms, watch.longest_cpu_ms)
