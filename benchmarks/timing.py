"""What the benchmarks share: the best wall time of repeated runs."""

from __future__ import annotations

import math
import time


def best_of(fn, repeats: int) -> float:
    """The shortest wall time in seconds of ``repeats`` calls of ``fn`` (the least disturbed run)."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best
