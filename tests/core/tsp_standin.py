"""A small TSP stand-in (nearest neighbour + 2-opt) for the tour tests and the
paths benchmark until core/tsp.py (Christofides + Lin-Kernighan) is merged.

It has core.tsp.solve_tsp's call signature: ``solve(dist, time_limit_s, seed)``
-> an object with ``.order`` and ``.length``.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np


def nn_two_opt(dist: np.ndarray, time_limit_s: float = 1.0, seed: int = 0):
    dist = np.asarray(dist, np.float64)
    n = len(dist)
    start = int(np.random.default_rng(seed).integers(n))
    order, left = [start], np.ones(n, bool)
    left[start] = False
    for _ in range(n - 1):
        d = np.where(left, dist[order[-1]], np.inf)
        nxt = int(np.argmin(d))
        order.append(nxt)
        left[nxt] = False
    order = np.array(order)
    deadline = time.perf_counter() + time_limit_s
    improved = True
    while improved and time.perf_counter() < deadline:
        improved = False
        for i in range(n - 2):
            a, b = order[i], order[i + 1]
            c, d = order[i + 2:], np.roll(order, -1)[i + 2:]
            if i == 0:  # the edge (last, first) shares a city with (a, b)
                c, d = c[:-1], d[:-1]
            delta = dist[a, c] + dist[b, d] - dist[a, b] - dist[c, d]
            if len(delta) and delta.min() < -1e-12:
                k = int(np.argmin(delta)) + i + 2
                order[i + 1:k + 1] = order[i + 1:k + 1][::-1].copy()
                improved = True
    length = float(dist[order, np.roll(order, -1)].sum())
    return SimpleNamespace(order=order, length=length)
