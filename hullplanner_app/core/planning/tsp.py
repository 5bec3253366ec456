"""Tour of the inspection views: a symmetric TSP solver.

method.md section 5 orders the chosen views into the shortest closed tour. Two searches:

* **fast-tsp** (PyPI ``fast-tsp``, MIT, Rust): the default whenever the budget is a time
  limit (``solve_tsp(dist, time_limit_s)`` without ``max_iterations``): the CLI's ``tsp``
  command and the evaluation's tours. Its Or-opt / 2-opt / Or-3opt local search with
  perturbations, and for a few hundred cities an LKH-style alpha-nearness candidate set,
  finds the published optimum of every TSPLIB instance up to 442 cities in 0.2 s nearly
  every run (benchmarks/bench_tsp.py: 0.016 % mean gap at 0.2 s, against 0.087 % for the
  own search below). It takes integer costs from 0 to 65,535; :func:`integer_costs` scales
  metres to that range (see there). It has **no seed**: its random generator is seeded
  from the clock, so two runs with the same budget may return different tours of (nearly)
  the same length. Results that must repeat use the own search with a kick count.
* **the own iterated local search** (below), used when the budget is a number of kicks
  (``max_iterations``: a deterministic, time-free budget), so that the same cost matrix and
  seed give the same tour on any machine; the tour loop (core/planning/tour.py) uses it, because a
  plan must repeat for the same seed.

The own search: the first tour
is Christofides' (minimum spanning tree, minimum-weight perfect matching of its odd-degree
vertices, Euler circuit, shortcuts): within 1.5 times the optimum on metric costs, and a
good start for the local search. The local search is 2-opt, Or-opt (segments of one to
three cities moved, either way round) and Or-3opt (the sequential 3-opt move that swaps
two adjacent segments of any length, searched as Lin-Kernighan searches: each next city
from the neighbour list of the last, every partial gain positive), with neighbour lists
and a queue of cities whose don't-look bit is off. The tour is then kicked with random
segment-local double bridges and polished again from the kicked cities only, keeping
the new tour when it is not longer: an iterated local search in the manner of chained
Lin-Kernighan, run until the time limit or the kick count.

The inner loops are compiled with numba (pure Python would be several hundred times
slower) and release the GIL, so a solve in a worker thread leaves the GUI responsive; the matching uses PyMatching's sparse-blossom implementation of Edmonds' exact
minimum-weight perfect matching (networkx's pure Python blossom takes 4 s for the 220 odd
vertices of a 450-city tree, more than the whole time budget). All three libraries are
permissively licensed (MIT, BSD, Apache 2.0); LKH and Concorde are not and are not used.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from hullplanner_app.core.base.atomic import atomic_write
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.planning.tsplib import read_tsplib

#: Neighbour-list length for the local search: the nearest cities tried for each move.
NEIGHBOURS = 10


@dataclass
class Tour:
    """A closed tour: ``order`` visits every city once, returning to ``order[0]``.

    ``length`` is in the units of the cost matrix, ``seconds`` the wall time spent,
    ``iterations`` the number of kicks of the local search. For an open path
    (``solve_tsp(..., open_path=True)``) ``length`` omits the closing edge.
    """

    order: np.ndarray
    length: float
    seconds: float
    iterations: int
    christofides_length: float
    open_path: bool = False



def tour_length(dist: np.ndarray, order: np.ndarray, closed: bool = True) -> float:
    """Length of ``order`` under ``dist``, with the closing edge when ``closed``."""
    order = np.asarray(order, dtype=np.int64)
    if order.size < 2:
        return 0.0  # one city (or none): no legs
    legs = dist[order[:-1], order[1:]].sum()
    return float(legs + (dist[order[-1], order[0]] if closed else 0.0))


# --------------------------------------------------------------------------- Christofides

def minimum_spanning_tree(dist: np.ndarray) -> np.ndarray:
    """Prim's algorithm on the dense matrix: (n-1, 2) edges. O(n^2), vectorised per step.

    Own code rather than scipy's csgraph, which reads zero entries as missing edges and
    so breaks on coincident cities.
    """
    n = dist.shape[0]
    in_tree = np.zeros(n, dtype=bool)
    in_tree[0] = True
    best = dist[0].astype(np.float64, copy=True)
    parent = np.zeros(n, dtype=np.int64)
    edges = np.empty((n - 1, 2), dtype=np.int64)
    best[0] = np.inf
    for k in range(n - 1):
        masked = np.where(in_tree, np.inf, best)
        v = int(np.argmin(masked))
        edges[k] = (parent[v], v)
        in_tree[v] = True
        closer = (~in_tree) & (dist[v] < best)
        best[closer] = dist[v][closer]
        parent[closer] = v
    return edges


def minimum_weight_perfect_matching(dist: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Exact minimum-weight perfect matching of ``vertices`` (even count) on the complete graph.

    Returns (len(vertices)/2, 2) pairs of original city indices.
    """
    import pymatching  # imported here: it pulls in scipy.sparse and matplotlib's colour maps

    m = vertices.size
    if m == 0:
        return np.empty((0, 2), dtype=np.int64)
    if m == 2:
        return vertices.reshape(1, 2).astype(np.int64)
    sub = dist[np.ix_(vertices, vertices)]
    iu, ju = np.triu_indices(m, 1)
    weights = sub[iu, ju]
    # One column per edge of the complete graph, with a 1 at each of its two ends: the
    # check-matrix form builds the graph in one call (a Python loop of add_edge takes
    # twice as long). PyMatching discretises the weights internally (to a fine integer
    # grid); the tests check its matchings against networkx's exact blossom.
    from scipy.sparse import csc_matrix

    edges = np.arange(iu.size)
    incidence = csc_matrix((np.ones(2 * iu.size, dtype=np.uint8),
                            (np.concatenate([iu, ju]), np.concatenate([edges, edges]))), shape=(m, iu.size))
    matching = pymatching.Matching(incidence, weights=weights)
    pairs = matching.decode_to_matched_dets_array(np.ones(m, dtype=np.uint8))
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if pairs.shape[0] != m // 2 or (pairs < 0).any():
        raise RuntimeError("the perfect matching of the odd-degree vertices is incomplete")
    return vertices[pairs]


def _euler_circuit(n: int, edges: np.ndarray) -> list[int]:
    """Hierholzer's algorithm on a connected multigraph with all degrees even."""
    adj: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    for k, (a, b) in enumerate(edges.tolist()):
        adj[a].append((b, k))
        adj[b].append((a, k))
    used = np.zeros(len(edges), dtype=bool)
    ptr = [0] * n
    stack = [int(edges[0, 0])]
    circuit: list[int] = []
    while stack:
        v = stack[-1]
        while ptr[v] < len(adj[v]) and used[adj[v][ptr[v]][1]]:
            ptr[v] += 1
        if ptr[v] == len(adj[v]):
            circuit.append(stack.pop())
        else:
            w, k = adj[v][ptr[v]]
            used[k] = True
            stack.append(w)
    return circuit


def christofides(dist: np.ndarray) -> np.ndarray:
    """Christofides' tour (an order of all cities) for a symmetric cost matrix."""
    n = dist.shape[0]
    if n <= 3:
        return np.arange(n, dtype=np.int64)
    tree = minimum_spanning_tree(dist)
    degree = np.bincount(tree.ravel(), minlength=n)
    odd = np.flatnonzero(degree % 2 == 1)
    pairs = minimum_weight_perfect_matching(dist, odd)
    circuit = _euler_circuit(n, np.vstack([tree, pairs]))
    seen = np.zeros(n, dtype=bool)
    order = []
    for v in circuit:
        if not seen[v]:
            seen[v] = True
            order.append(v)
    return np.asarray(order, dtype=np.int64)


# --------------------------------------------------------------------------- local search (numba)

@njit(cache=True)
def _succ(tour, pos, c):
    i = pos[c] + 1
    if i == tour.size:
        i = 0
    return tour[i]


@njit(cache=True)
def _pred(tour, pos, c):
    i = pos[c] - 1
    if i < 0:
        i = tour.size - 1
    return tour[i]


@njit(cache=True)
def _step(tour, pos, c, forward):
    return _succ(tour, pos, c) if forward else _pred(tour, pos, c)


@njit(cache=True)
def _reverse(tour, pos, i, j):
    """Reverse the cyclic stretch of positions i..j; reverses the complement when shorter."""
    n = tour.size
    length = j - i
    if length < 0:
        length += n
    length += 1
    if 2 * length > n:  # the complement j+1 .. i-1 gives the same cycle, cheaper
        i, j = j + 1, i - 1
        if i >= n:
            i -= n
        if j < 0:
            j += n
        length = n - length
    for _ in range(length // 2):
        a = tour[i]
        b = tour[j]
        tour[i] = b
        pos[b] = i
        tour[j] = a
        pos[a] = j
        i += 1
        if i == n:
            i = 0
        j -= 1
        if j < 0:
            j = n - 1


@njit(cache=True)
def _move2(tour, pos, a, b, c, d):
    """2-opt: remove edges (a,b), (c,d), add (a,c), (b,d); b follows a and d follows c in one direction."""
    if _succ(tour, pos, a) == b:
        _reverse(tour, pos, pos[b], pos[c])
    else:
        _reverse(tour, pos, pos[a], pos[d])


@njit(cache=True)
def _push(queue, in_queue, head_tail, c):
    if not in_queue[c]:
        in_queue[c] = True
        n = queue.size
        queue[head_tail[1] % n] = c
        head_tail[1] += 1


@njit(cache=True)
def _local_search(dist, neigh, tour, pos, queue, in_queue, head_tail):
    """2-opt + Or-opt from the cities in the queue until none improves. Returns the gain."""
    n = tour.size
    k_neigh = neigh.shape[1]
    total_gain = 0.0
    eps = 1e-9
    while head_tail[0] < head_tail[1]:
        a = queue[head_tail[0] % n]
        head_tail[0] += 1
        in_queue[a] = False
        improved = True
        while improved:
            improved = False
            # ---- 2-opt, both orientations
            for fw in (True, False):
                b = _step(tour, pos, a, fw)
                dab = dist[a, b]
                for k in range(k_neigh):
                    c = neigh[a, k]
                    g1 = dab - dist[a, c]
                    if g1 <= eps:
                        break
                    d = _step(tour, pos, c, fw)
                    if c == b or d == a:
                        continue
                    delta = g1 + dist[c, d] - dist[b, d]
                    if delta > eps:
                        _move2(tour, pos, a, b, c, d)
                        total_gain += delta
                        _push(queue, in_queue, head_tail, a)
                        _push(queue, in_queue, head_tail, b)
                        _push(queue, in_queue, head_tail, c)
                        _push(queue, in_queue, head_tail, d)
                        improved = True
                        break
                if improved:
                    break
            if improved:
                continue
            # ---- Or-opt: move the segment of 1..3 cities starting at a (in either direction)
            for fw in (True, False):
                for seg_len in range(1, 4):
                    if seg_len + 3 > n:
                        break
                    s1 = a
                    s2 = a
                    for _ in range(seg_len - 1):
                        s2 = _step(tour, pos, s2, fw)
                    p = _step(tour, pos, s1, not fw)
                    nx = _step(tour, pos, s2, fw)
                    g_remove = dist[p, s1] + dist[s2, nx] - dist[p, nx]
                    if g_remove <= eps:
                        continue
                    for end in range(2):
                        s = s1 if end == 0 else s2
                        for k in range(k_neigh):
                            t = neigh[s, k]
                            if dist[s, t] >= g_remove:
                                break
                            # skip cities inside the segment
                            inside = False
                            x = s1
                            for _ in range(seg_len):
                                if x == t:
                                    inside = True
                                x = _step(tour, pos, x, fw)
                            if inside:
                                continue
                            for side in range(2):
                                # insertion edge (c, cn) with cn following c in direction fw
                                if side == 0:
                                    c = t
                                    cn = _step(tour, pos, t, fw)
                                else:
                                    cn = t
                                    c = _step(tour, pos, t, not fw)
                                if c == s2 or cn == s1 or cn == p or c == nx:
                                    continue
                                # c ... s2..s1 ... cn  (reversed) or  c s1..s2 cn (kept)
                                add_rev = dist[c, s2] + dist[s1, cn] - dist[c, cn]
                                add_fwd = dist[c, s1] + dist[s2, cn] - dist[c, cn]
                                reverse_it = add_rev <= add_fwd
                                add = add_rev if reverse_it else add_fwd
                                delta = g_remove - add
                                if delta > eps:
                                    # tour (direction fw): p S nx ... c cn ... -> p nx ... c S' cn
                                    _move2(tour, pos, p, s1, c, cn)      # p c ... nx s2..s1 cn
                                    _move2(tour, pos, p, c, nx, s2)      # p nx ... c s2..s1 cn
                                    if not reverse_it and seg_len > 1:
                                        _move2(tour, pos, c, s2, s1, cn)  # c s1..s2 cn
                                    total_gain += delta
                                    _push(queue, in_queue, head_tail, p)
                                    _push(queue, in_queue, head_tail, nx)
                                    _push(queue, in_queue, head_tail, c)
                                    _push(queue, in_queue, head_tail, cn)
                                    _push(queue, in_queue, head_tail, s1)
                                    _push(queue, in_queue, head_tail, s2)
                                    improved = True
                                    break
                            if improved:
                                break
                        if improved:
                            break
                    if improved:
                        break
                if improved:
                    break
            if improved:
                continue
            # ---- Or-3opt: the sequential 3-opt move that swaps two adjacent segments of any
            # length without reversing them, t1 [t2..t5] [t6..t3] t4 -> t1 [t6..t3] [t2..t5] t4,
            # searched as in Lin-Kernighan: t3 near t2, t5 near t4, each partial gain positive.
            gain = _or3opt(dist, neigh, tour, pos, a, queue, in_queue, head_tail, eps)
            if gain > 0.0:
                improved = True
                total_gain += gain
    return total_gain


@njit(cache=True)
def _offset(pos, n, base, x, forward):
    """Steps from city ``base`` to city ``x`` walking in direction ``forward``."""
    k = pos[x] - pos[base] if forward else pos[base] - pos[x]
    return k + n if k < 0 else k


@njit(cache=True)
def _or3opt(dist, neigh, tour, pos, t1, queue, in_queue, head_tail, eps):
    """Make the first improving Or-3opt move from t1; returns its gain (0.0 if none)."""
    n = tour.size
    k_neigh = neigh.shape[1]
    for fw in (True, False):
        t2 = _step(tour, pos, t1, fw)
        d12 = dist[t1, t2]
        for i in range(k_neigh):
            t3 = neigh[t2, i]
            g1 = d12 - dist[t2, t3]
            if g1 <= eps:
                break
            if t3 == t1 or t3 == t2:
                continue
            t4 = _step(tour, pos, t3, fw)
            if t4 == t1 or t4 == t2:
                continue
            off3 = _offset(pos, n, t2, t3, fw)
            for j in range(k_neigh):
                t5 = neigh[t4, j]
                g2 = g1 + dist[t3, t4] - dist[t4, t5]
                if g2 <= eps:
                    break
                # t5 must lie in t2 .. t3 (walking forward from t2), before t3
                if _offset(pos, n, t2, t5, fw) >= off3:
                    continue
                t6 = _step(tour, pos, t5, fw)
                gain = g2 + dist[t5, t6] - dist[t6, t1]
                if gain > eps:
                    _move2(tour, pos, t1, t2, t5, t6)   # t1 [t5..t2] t6 .. t3 t4
                    _move2(tour, pos, t2, t6, t3, t4)   # t1 t5..t2 [t3..t6] t4
                    _move2(tour, pos, t1, t5, t6, t4)   # t1 [t6..t3 t2..t5] t4
                    for c in (t1, t2, t3, t4, t5, t6):
                        _push(queue, in_queue, head_tail, c)
                    return gain
    return 0.0


@njit(cache=True)
def _tour_cost(dist, tour):
    n = tour.size
    total = 0.0
    for i in range(n - 1):
        total += dist[tour[i], tour[i + 1]]
    return total + dist[tour[n - 1], tour[0]]


@njit(cache=True)
def _seed_numba(seed):
    np.random.seed(seed)


@njit(cache=True, nogil=True)
def _optimise_all(dist, neigh, tour):
    """Local search from every city (the first descent). Returns the tour's cost."""
    n = tour.size
    pos = np.empty(n, dtype=np.int64)
    for i in range(n):
        pos[tour[i]] = i
    queue = np.empty(n, dtype=np.int64)
    in_queue = np.zeros(n, dtype=np.bool_)
    head_tail = np.zeros(2, dtype=np.int64)
    for i in range(n):
        _push(queue, in_queue, head_tail, tour[i])
    _local_search(dist, neigh, tour, pos, queue, in_queue, head_tail)
    return _tour_cost(dist, tour)


@njit(cache=True, nogil=True)
def _kicks(dist, neigh, tour, cost, n_kicks, max_segment):
    """``n_kicks`` rounds of: segment-local double bridge, local search, keep if not worse.

    ``tour`` is updated in place with the best tour; returns its cost.
    """
    n = tour.size
    pos = np.empty(n, dtype=np.int64)
    for i in range(n):
        pos[tour[i]] = i
    best_tour = tour.copy()
    queue = np.empty(n, dtype=np.int64)
    in_queue = np.zeros(n, dtype=np.bool_)
    head_tail = np.zeros(2, dtype=np.int64)
    buf = np.empty(n, dtype=np.int64)
    for _ in range(n_kicks):
        # Double bridge A B C D -> A C B D with B and C short segments after a random start:
        # B = positions i+1 .. i+l1, C = i+l1+1 .. i+l1+l2.
        l1 = 1 + np.random.randint(max_segment)
        l2 = 1 + np.random.randint(max_segment)
        i = np.random.randint(n)
        a0 = tour[i]
        b0 = tour[(i + 1) % n]
        b1 = tour[(i + l1) % n]
        c0 = tour[(i + l1 + 1) % n]
        c1 = tour[(i + l1 + l2) % n]
        d0 = tour[(i + l1 + l2 + 1) % n]
        delta = (dist[a0, c0] + dist[c1, b0] + dist[b1, d0]
                 - dist[a0, b0] - dist[b1, c0] - dist[c1, d0])
        for k in range(l2):
            buf[k] = tour[(i + l1 + 1 + k) % n]
        for k in range(l1):
            buf[l2 + k] = tour[(i + 1 + k) % n]
        for k in range(l1 + l2):
            j = (i + 1 + k) % n
            tour[j] = buf[k]
            pos[buf[k]] = j
        for c in (a0, b0, b1, c0, c1, d0):
            _push(queue, in_queue, head_tail, c)
        gain = _local_search(dist, neigh, tour, pos, queue, in_queue, head_tail)
        new_cost = cost + delta - gain
        if new_cost <= cost + 1e-9:
            if new_cost < cost - 1e-9:
                # re-sum now and then so rounding cannot drift
                new_cost = _tour_cost(dist, tour)
            cost = new_cost
            best_tour[:] = tour
        else:
            tour[:] = best_tour
            for k in range(n):
                pos[tour[k]] = k
    return cost


def neighbour_lists(dist: np.ndarray, k: int = NEIGHBOURS) -> np.ndarray:
    """(n, k) nearest other cities of each city, nearest first."""
    n = dist.shape[0]
    k = min(k, n - 1)
    d = dist.astype(np.float64, copy=True)
    np.fill_diagonal(d, np.inf)
    part = np.argpartition(d, k - 1, axis=1)[:, :k]
    rows = np.arange(n)[:, None]
    order = np.argsort(d[rows, part], axis=1, kind="stable")
    return np.ascontiguousarray(part[rows, order].astype(np.int64))


def local_search(dist: np.ndarray, order: np.ndarray) -> np.ndarray:
    """2-opt + Or-opt descent from ``order`` to a local optimum (no kicks)."""
    dist = np.ascontiguousarray(dist, dtype=np.float64)
    tour = np.ascontiguousarray(order, dtype=np.int64).copy()
    if tour.size >= 5:
        _optimise_all(dist, neighbour_lists(dist), tour)
    return tour


# --------------------------------------------------------------------------- public API

def _validate(dist) -> np.ndarray:
    try:
        d = np.asarray(dist, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("the cost matrix is not numeric") from None
    if d.ndim != 2 or d.shape[0] != d.shape[1] or d.shape[0] < 1:
        raise InputError(f"the cost matrix must be square with at least one city, not of shape {d.shape}")
    if not np.isfinite(d).all():
        raise InputError("the cost matrix has entries that are not finite")
    if (d < 0).any():
        raise InputError("the cost matrix has negative entries")
    scale = max(1.0, float(np.abs(d).max()))
    if np.abs(d - d.T).max() > 1e-9 * scale:
        raise InputError("the cost matrix is not symmetric (this solver is for symmetric tours)")
    d = 0.5 * (d + d.T)
    np.fill_diagonal(d, 0.0)
    return np.ascontiguousarray(d)


def _brute_force(d: np.ndarray) -> np.ndarray:
    n = d.shape[0]
    best, best_len = None, np.inf
    for perm in itertools.permutations(range(1, n)):
        if perm[0] > perm[-1]:
            continue  # each cycle once, not in both directions
        order = (0,) + perm
        length = tour_length(d, np.asarray(order))
        if length < best_len:
            best, best_len = order, length
    return np.asarray(best, dtype=np.int64)


def _rotate(order: np.ndarray, start: int) -> np.ndarray:
    k = int(np.flatnonzero(order == start)[0])
    return np.roll(order, -k)


_COMPILED = False


def ensure_compiled() -> float:
    """Compile (or load from numba's cache) the local-search kernels; returns the seconds spent.

    The first call in a process costs about 0.5 s with a warm numba cache and 3 to 5 s
    without one (a fresh install, or after an upgrade); later calls cost nothing.
    solve_tsp calls it before it starts its clock, so that the time limit goes to the
    search and not to this one-off step.
    """
    global _COMPILED
    if _COMPILED:
        return 0.0
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    pts = rng.random((12, 2))
    d = np.ascontiguousarray(np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1)))
    neigh = neighbour_lists(d)
    tour = np.arange(12, dtype=np.int64)
    cost = _optimise_all(d, neigh, tour)
    _seed_numba(0)
    _kicks(d, neigh, tour, cost, 2, 1)
    _two_opt_full(d, np.arange(12, dtype=np.int64))
    minimum_weight_perfect_matching(d, np.arange(4))  # imports pymatching
    _COMPILED = True
    return time.perf_counter() - t0


#: fast-tsp's largest cost (its costs are unsigned 16-bit integers).
FAST_TSP_MAX_COST = 65535
#: Integer units per median nearest-neighbour distance at least, when scaling costs for fast-tsp.
FAST_TSP_MIN_UNITS = 1000


def integer_costs(d: np.ndarray) -> tuple[np.ndarray, float]:
    """fast-tsp's integer cost matrix for a validated symmetric float matrix, and the scale.

    Integer matrices within 0..65,535 (TSPLIB's rounded distances) are passed as they are
    (scale 1). Otherwise the costs (metres, or any unit) are multiplied by
    ``65535 / max(d)`` and rounded, so the longest entry maps to the top of fast-tsp's range;
    when that leaves fewer than 1,000 units per median nearest-neighbour distance (a few
    huge entries, e.g. a penalty for a forbidden leg), the scale is instead
    ``1000 / median nearest-neighbour distance`` and entries beyond 65,535 units saturate
    there (legs of more than about 65 neighbour spacings, which no short tour uses). Either
    way a leg is rounded by at most half a unit, so a tour of n legs is off by at most n/2
    units: about 0.05 % of a tour of nearest-neighbour legs, and far less at the first scale
    (0.3 mm per leg for the 21 m of a Curtiss stern's stations). Lengths reported are always
    recomputed on the float matrix.
    """
    dmax = float(d.max())
    if dmax <= FAST_TSP_MAX_COST and np.array_equal(d, np.rint(d)):
        return d.astype(np.int64), 1.0
    if dmax <= 0:
        return np.zeros(d.shape, np.int64), 1.0
    scale = FAST_TSP_MAX_COST / dmax
    off = d + np.diag(np.full(len(d), np.inf))
    off[off <= 0] = np.inf  # coincident cities say nothing of the spacing
    nearest = off.min(axis=1)
    nearest = nearest[np.isfinite(nearest)]
    if nearest.size and scale * float(np.median(nearest)) < FAST_TSP_MIN_UNITS:
        scale = FAST_TSP_MIN_UNITS / float(np.median(nearest))
    return np.minimum(np.rint(d * scale), FAST_TSP_MAX_COST).astype(np.int64), scale


def _canonical(order: np.ndarray, start: int) -> np.ndarray:
    """``order`` rotated to begin at ``start`` and run towards the smaller of its two neighbours."""
    order = _rotate(np.asarray(order, dtype=np.int64), start)
    if order.size > 2 and order[1] > order[-1]:
        order = np.concatenate([order[:1], order[1:][::-1]])
    return order


def _fast_tsp_cycle(d: np.ndarray, deadline: float) -> np.ndarray:
    import fast_tsp

    n = d.shape[0]
    if n <= 3:
        return np.arange(n, dtype=np.int64)
    costs, _scale = integer_costs(d)
    budget = max(deadline - time.perf_counter(), 1e-3)
    return np.asarray(fast_tsp.find_tour(costs, duration_seconds=budget), dtype=np.int64)


def _solve_fast_tsp(d: np.ndarray, t0: float, time_limit_s: float, start: int, open_path: bool) -> Tour:
    n = d.shape[0]
    deadline = t0 + time_limit_s
    if not open_path:
        order = _canonical(_fast_tsp_cycle(d, deadline), start)
        return Tour(order=order, length=tour_length(d, order), seconds=time.perf_counter() - t0, iterations=0,
                    christofides_length=float("nan"))
    if n <= 2:
        order = _rotate(np.arange(n, dtype=np.int64), start)
        return Tour(order=order, length=tour_length(d, order, closed=False), seconds=time.perf_counter() - t0,
                    iterations=0, christofides_length=float("nan"), open_path=True)
    # a dummy city at no cost from the start and a high cost from all others: the best
    # cycle through it is the best path from the start, cut at the dummy
    big = 2.0 * float(d.max()) + 1.0
    ext = np.full((n + 1, n + 1), big)
    ext[:n, :n] = d
    ext[n, start] = ext[start, n] = 0.0
    ext[n, n] = 0.0
    path = _rotate(_fast_tsp_cycle(ext, deadline), n)[1:]
    if path[0] != start:
        path = path[::-1]
    if path[0] != start:
        path = _rotate(path, start)
    return Tour(order=np.ascontiguousarray(path), length=tour_length(d, path, closed=False),
                seconds=time.perf_counter() - t0, iterations=0, christofides_length=float("nan"), open_path=True)


def solve_tsp(dist, time_limit_s: float = 2.0, seed: int = 0, start: int = 0, open_path: bool = False,
              max_iterations: int | None = None, stall_iterations: int | None = None,
              initial_order=None, method: str | None = None) -> Tour:
    """Shortest closed tour (or open path) through all cities of a symmetric cost matrix.

    ``method``: ``"fast-tsp"`` or ``"ils"`` (the own search); by default fast-tsp when the
    budget is only ``time_limit_s``, and the own search when ``max_iterations``,
    ``stall_iterations`` or ``initial_order`` is given (fast-tsp has none of them). With
    fast-tsp the whole time limit is spent (its search has no other stop), ``seed`` is not
    used (it has none: the tour may differ run to run), ``iterations`` is 0 and
    ``christofides_length`` NaN; the order starts at ``start`` and runs towards the
    smaller-numbered of its two neighbours (so equal tours compare equal).

    The own search:
    Christofides gives the first tour; 2-opt + Or-opt with double-bridge kicks improves it
    until ``time_limit_s`` (wall seconds, the whole call) or ``max_iterations`` kicks.
    The returned order starts at ``start``. With ``open_path`` the result is the shortest
    Hamiltonian path found that starts at ``start`` (any end); ``length`` and
    ``christofides_length`` then have no closing edge. The same seed and
    ``max_iterations`` give the same tour; with only a time limit the result depends on
    the machine's speed. The one-off compilation of the kernels (ensure_compiled) is
    done before the clock starts and is not in ``seconds``.

    ``stall_iterations`` stops early after about that many kicks in a row without a
    shorter tour (useful when the tour is solved again and again, as when blocked legs
    get new costs). ``initial_order`` (closed tours only) replaces Christofides as the
    first tour, e.g. the previous tour when only some costs changed;
    ``christofides_length`` is then that tour's length.
    """
    if method is None:
        method = "ils" if (max_iterations is not None or stall_iterations is not None
                           or initial_order is not None) else "fast-tsp"
    if method not in ("fast-tsp", "ils"):
        raise InputError(f"the TSP method must be fast-tsp or ils, not {method!r}")
    if method == "ils":
        ensure_compiled()
    t0 = time.perf_counter()
    d = _validate(dist)
    n = d.shape[0]
    try:
        time_limit_s = float(time_limit_s)
    except (TypeError, ValueError):
        raise InputError("the time limit must be a number of seconds") from None
    if not np.isfinite(time_limit_s) or time_limit_s < 0:
        raise InputError("the time limit must be a non-negative number of seconds")
    if not 0 <= int(start) < n:
        raise InputError(f"the start city {start} is not one of the {n} cities")
    if max_iterations is not None and max_iterations < 0:
        raise InputError("the iteration limit cannot be negative")
    if stall_iterations is not None and stall_iterations < 1:
        raise InputError("the stall limit must be at least one kick")
    if initial_order is not None:
        initial_order = np.asarray(initial_order, dtype=np.int64).ravel()
        if open_path:
            raise InputError("an initial order can only be given for a closed tour")
        if initial_order.size != n or np.unique(initial_order).size != n or initial_order.min() < 0 \
                or initial_order.max() >= n:
            raise InputError(f"the initial order must visit each of the {n} cities exactly once")
    start = int(start)
    if method == "fast-tsp":
        if initial_order is not None or max_iterations is not None or stall_iterations is not None:
            raise InputError("fast-tsp takes a time limit only (no kick count, stall limit or initial order)")
        return _solve_fast_tsp(d, t0, time_limit_s, start, open_path)
    if not open_path:
        order, first, iterations = _solve(d, t0 + time_limit_s, seed, max_iterations, stall_iterations,
                                          initial_order)
        order = _rotate(order, start)
        return Tour(order=order, length=tour_length(d, order), seconds=time.perf_counter() - t0,
                    iterations=iterations, christofides_length=tour_length(d, first))
    if n <= 2:
        order = _rotate(np.arange(n, dtype=np.int64), start)
        length = tour_length(d, order, closed=False)
        return Tour(order=order, length=length, seconds=time.perf_counter() - t0, iterations=0,
                    christofides_length=length, open_path=True)
    # A dummy city joined to the start at no cost and to every other city at a cost M
    # larger than any edge: the best tour through it is the best path from the start.
    big = 2.0 * float(d.max()) + 1.0
    ext = np.full((n + 1, n + 1), big)
    ext[:n, :n] = d
    ext[n, start] = ext[start, n] = 0.0
    ext[n, n] = 0.0
    cycle, first, iterations = _solve(ext, t0 + time_limit_s, seed, max_iterations, stall_iterations, None)
    paths = []
    for c in (cycle, first):
        path = _rotate(c, n)[1:]
        if path[0] != start:
            path = path[::-1]
        if path[0] != start:  # the dummy ended up away from the start: cut the cycle at the start
            path = _rotate(path, start)
        paths.append(np.ascontiguousarray(path))
    return Tour(order=paths[0], length=tour_length(d, paths[0], closed=False), seconds=time.perf_counter() - t0,
                iterations=iterations, christofides_length=tour_length(d, paths[1], closed=False), open_path=True)


def _solve(d: np.ndarray, deadline: float, seed: int, max_iterations: int | None, stall_iterations: int | None,
           initial_order: np.ndarray | None):
    """(best order, first order, kicks) for a validated symmetric matrix."""
    n = d.shape[0]
    if n <= 3:
        order = np.arange(n, dtype=np.int64) if initial_order is None else initial_order.copy()
        return order, order, 0
    first = christofides(d) if initial_order is None else initial_order.copy()
    if n <= 8:
        return _brute_force(d), first, 0
    neigh = neighbour_lists(d)
    tour = first.copy()
    cost = _optimise_all(d, neigh, tour)
    _seed_numba(int(seed) % (2**32))
    max_segment = max(1, min(50, n // 8))
    iterations = 0
    stalled = 0
    batch = 64
    while True:
        if max_iterations is not None:
            batch = min(batch, max_iterations - iterations)
            if batch <= 0:
                break
        if stall_iterations is not None:
            if stalled >= stall_iterations:
                break
            batch = min(batch, stall_iterations - stalled)
        now = time.perf_counter()
        if now >= deadline:
            break
        new_cost = _kicks(d, neigh, tour, cost, batch, max_segment)
        stalled = 0 if new_cost < cost - 1e-9 else stalled + batch
        cost = new_cost
        iterations += batch
        spent = time.perf_counter() - now
        # size the next batch to about 5 ms, and to half of what is left near the end,
        # so that the last batch ends close to the deadline
        per_kick = max(spent / batch, 1e-7)
        left = deadline - time.perf_counter()
        if left < 0.001:
            break
        batch = int(max(1, min(0.005, 0.5 * left) / per_kick))
    return tour, first, iterations


def two_opt_nearest_neighbour(dist, seed_city: int = 0) -> Tour:
    """The baseline the benchmark compares against: nearest-neighbour tour, then plain 2-opt.

    Plain means first-improvement 2-opt over all pairs until no move improves, with no
    neighbour lists, Or-opt or kicks (the textbook method).
    """
    t0 = time.perf_counter()
    d = _validate(dist)
    n = d.shape[0]
    order = _nearest_neighbour(d, int(seed_city))
    first = tour_length(d, order)
    if n >= 4:
        _two_opt_full(d, order)
    return Tour(order=order, length=tour_length(d, order), seconds=time.perf_counter() - t0, iterations=0,
                christofides_length=first)


def _nearest_neighbour(d: np.ndarray, first: int) -> np.ndarray:
    n = d.shape[0]
    visited = np.zeros(n, dtype=bool)
    order = np.empty(n, dtype=np.int64)
    c = first
    for i in range(n):
        order[i] = c
        visited[c] = True
        if i < n - 1:
            row = np.where(visited, np.inf, d[c])
            c = int(np.argmin(row))
    return order


@njit(cache=True, nogil=True)
def _two_opt_full(d, tour):
    n = tour.size
    improved = True
    while improved:
        improved = False
        for i in range(n - 1):
            a = tour[i]
            b = tour[i + 1]
            for j in range(i + 2, n if i > 0 else n - 1):
                c = tour[j]
                e = tour[(j + 1) % n]
                delta = d[a, c] + d[b, e] - d[a, b] - d[c, e]
                if delta < -1e-9:
                    lo = i + 1
                    hi = j
                    while lo < hi:
                        tmp = tour[lo]
                        tour[lo] = tour[hi]
                        tour[hi] = tmp
                        lo += 1
                        hi -= 1
                    a = tour[i]
                    b = tour[i + 1]
                    improved = True


def solve_tsplib_file(path, time_limit_s: float = 2.0, seed: int = 0, tour_out=None,
                      method: str = "fast-tsp") -> dict:
    """Solve a TSPLIB file and return the CLI's figures (lengths by the TSPLIB rules).

    Keys: name, n, edge_weight_type, method, length, seconds (the solve), compile_seconds
    (the own search's one-off kernel compilation in this process, not in seconds; 0 for
    fast-tsp), iterations, christofides_length (Christofides' tour: the own search's first
    tour, computed apart as a baseline for fast-tsp), optimal (published optimum or None),
    gap_pct and christofides_gap_pct (or None), order (1-based, as TSPLIB). ``method``:
    fast-tsp (the whole time limit spent, no seed) or ils (the own search, seeded).
    """
    if not np.isfinite(time_limit_s) or time_limit_s < 0:
        raise InputError("--time-limit must be a non-negative number of seconds")
    inst = read_tsplib(path)
    compile_s = ensure_compiled() if method == "ils" else 0.0
    dist = inst.distance_matrix()
    tour = solve_tsp(dist, time_limit_s=time_limit_s, seed=seed, method=method)
    if np.isnan(tour.christofides_length):
        tour.christofides_length = tour_length(dist, christofides(_validate(dist)))
    length = int(round(tour.length))
    optimal = inst.optimal_length
    figures = {
        "name": inst.name, "n": inst.dimension, "edge_weight_type": inst.edge_weight_type, "method": method,
        "length": length, "seconds": round(tour.seconds, 3), "iterations": tour.iterations,
        "christofides_length": int(round(tour.christofides_length)), "optimal": optimal,
        "gap_pct": None if not optimal else round(100.0 * (length - optimal) / optimal, 3),
        "christofides_gap_pct": None if not optimal else
        round(100.0 * (tour.christofides_length - optimal) / optimal, 3),
        "compile_seconds": round(compile_s, 3),
        "order": (tour.order + 1).tolist(),
    }
    if tour_out is not None:
        lines = [f"NAME : {inst.name}.tour", "TYPE : TOUR", f"COMMENT : length {length}",
                 f"DIMENSION : {inst.dimension}", "TOUR_SECTION", *map(str, figures["order"]), "-1", "EOF"]
        try:
            with atomic_write(tour_out, "w") as fh:
                fh.write("\n".join(lines) + "\n")
        except OSError as exc:
            raise InputError(f"cannot be written ({exc.strerror or exc})", tour_out) from None
        figures["tour_out"] = str(tour_out)
    return figures
