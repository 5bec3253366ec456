"""How long the GUI thread stops answering while a job runs.

A QTimer ticks every ``interval_ms`` on the GUI thread; each tick records the time since
the one before. A free event loop ticks on time, so a gap longer than the interval is
a stall: the GUI thread was busy (or waiting for the GIL) and the window could not
repaint or take a click. ``longest_ms`` is the longest stall, ``ticks`` proves the loop
ran, and ``longest_cpu_ms`` is the CPU time the GUI thread itself spent in that stall:
far less than the stall means it waited (for a core the job fills, the GIL, or a
software renderer's drawing threads) rather than worked. The GUI tests use it to show that a job's work leaves the loop running, and
benchmarks/bench_gui.py reports the stalls of every job (never as timed assertions).
"""

from __future__ import annotations

import time

from PySide6 import QtCore


class StallWatch(QtCore.QObject):
    """Watch the event loop while started: ``ticks``, ``gaps_ms`` and ``longest_ms``."""

    def __init__(self, interval_ms: int = 10, parent=None):
        super().__init__(parent)
        self.interval_ms = interval_ms
        self._timer = QtCore.QTimer(self)
        self._timer.setTimerType(QtCore.Qt.PreciseTimer)
        self._timer.setInterval(interval_ms)
        self._timer.timeout.connect(self._tick)
        self.reset()

    def reset(self) -> None:
        self.ticks = 0
        self.gaps_ms: list[float] = []
        self.gaps_cpu_ms: list[float] = []  # the GUI thread's own CPU time in each gap
        self._last: float | None = None
        self._last_cpu = 0.0

    def start(self) -> "StallWatch":
        self.reset()
        self._last, self._last_cpu = time.perf_counter(), time.thread_time()
        self._timer.start()
        return self

    def stop(self) -> None:
        self._timer.stop()
        if self._last is not None:  # the stretch since the last tick counts too
            self.gaps_ms.append(1000.0 * (time.perf_counter() - self._last))
            self.gaps_cpu_ms.append(1000.0 * (time.thread_time() - self._last_cpu))
            self._last = None

    def _tick(self) -> None:
        now, cpu = time.perf_counter(), time.thread_time()
        self.gaps_ms.append(1000.0 * (now - self._last))
        self.gaps_cpu_ms.append(1000.0 * (cpu - self._last_cpu))
        self._last, self._last_cpu = now, cpu
        self.ticks += 1

    @property
    def longest_ms(self) -> float:
        """The longest stretch without a tick, less the interval (0 for a loop that kept time)."""
        return max(0.0, max(self.gaps_ms, default=0.0) - self.interval_ms)

    @property
    def longest_cpu_ms(self) -> float:
        """The GUI thread's own CPU time in the longest stretch without a tick."""
        if not self.gaps_ms:
            return 0.0
        return self.gaps_cpu_ms[max(range(len(self.gaps_ms)), key=self.gaps_ms.__getitem__)]

    def stalls_over(self, ms: float) -> int:
        """How many gaps were longer than the interval plus ``ms``."""
        return sum(1 for g in self.gaps_ms if g - self.interval_ms > ms)

    def __enter__(self) -> "StallWatch":
        return self.start()

    def __exit__(self, *_exc) -> None:
        self.stop()
