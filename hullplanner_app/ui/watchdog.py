"""How long the GUI thread stops answering while a job runs.

A QTimer ticks every ``interval_ms`` on the GUI thread; each tick records the time since
the one before. A free event loop ticks on time, so a gap longer than the interval is
a stall: the GUI thread was busy (or waiting for the GIL) and the window could not
repaint or take a click. ``longest_ms`` is the longest stall, ``ticks`` proves the loop
ran. The GUI tests use it to show that a job's work leaves the loop running, and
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
        self._last: float | None = None

    def start(self) -> "StallWatch":
        self.reset()
        self._last = time.perf_counter()
        self._timer.start()
        return self

    def stop(self) -> None:
        self._timer.stop()
        if self._last is not None:  # the stretch since the last tick counts too
            self.gaps_ms.append(1000.0 * (time.perf_counter() - self._last))
            self._last = None

    def _tick(self) -> None:
        now = time.perf_counter()
        self.gaps_ms.append(1000.0 * (now - self._last))
        self._last = now
        self.ticks += 1

    @property
    def longest_ms(self) -> float:
        """The longest stretch without a tick, less the interval (0 for a loop that kept time)."""
        return max(0.0, max(self.gaps_ms, default=0.0) - self.interval_ms)

    def stalls_over(self, ms: float) -> int:
        """How many gaps were longer than the interval plus ``ms``."""
        return sum(1 for g in self.gaps_ms if g - self.interval_ms > ms)

    def __enter__(self) -> "StallWatch":
        return self.start()

    def __exit__(self, *_exc) -> None:
        self.stop()
