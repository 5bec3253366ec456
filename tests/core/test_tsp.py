"""The tour solver and the TSPLIB reader: published optima, the TSPLIB distance rules, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hullplanner_app.cli import main
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.planning.tsp import (christofides, minimum_weight_perfect_matching, solve_tsp, tour_length,
                                      two_opt_nearest_neighbour)
from hullplanner_app.core.planning.tsplib import read_tour, read_tsplib

TSPLIB = Path(__file__).resolve().parents[2] / "benchmarks" / "tsplib"


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _coords_file(tmp_path, kind, coords, name="t.tsp"):
    body = "\n".join(f"{i + 1} " + " ".join(map(str, c)) for i, c in enumerate(coords))
    return _write(tmp_path, name, f"NAME: t\nTYPE: TSP\nDIMENSION: {len(coords)}\nEDGE_WEIGHT_TYPE: {kind}\n"
                                  f"NODE_COORD_SECTION\n{body}\nEOF\n")


def _optimal_length(d):
    """Held-Karp dynamic programme: the exact optimum of a small instance, independent of the solver."""
    n = d.shape[0]
    if n <= 3:
        return tour_length(d, np.arange(n))
    m = n - 1  # cities 1..n-1 as bits; city 0 is the start
    inner = d[1:, 1:]
    dp = np.full((1 << m, m), np.inf)
    for j in range(m):
        dp[1 << j, j] = d[0, j + 1]
    for mask in range(1, 1 << m):
        row = dp[mask]
        if not np.isfinite(row).any():
            continue
        best_next = (row[:, None] + inner).min(axis=0)
        for k in range(m):
            if not mask & (1 << k):
                nxt = mask | (1 << k)
                dp[nxt, k] = min(dp[nxt, k], best_next[k])
    return float((dp[(1 << m) - 1] + d[1:, 0]).min())


# ------------------------------------------------------------------ reader

@pytest.mark.parametrize("name", ["att48", "berlin52", "kroA100"])
def test_published_optimal_tours_have_the_published_lengths(name):
    # att48 uses the pseudo-Euclidean ATT rule, the others EUC_2D: a rule off by one
    # rounding would change these sums.
    inst = read_tsplib(TSPLIB / f"{name}.tsp")
    tour = read_tour(TSPLIB / f"{name}.opt.tour", inst.dimension)
    assert inst.tour_length(tour) == inst.optimal_length == {"att48": 10628, "berlin52": 7542, "kroA100": 21282}[name]


def test_identity_tour_of_pcb442_matches_tsplib():
    # TSPLIB's documentation gives the length of the tour 1, 2, ..., n as a check of an implementation.
    inst = read_tsplib(TSPLIB / "pcb442.tsp")
    assert inst.dimension == 442 and inst.edge_weight_type == "EUC_2D"
    assert inst.tour_length(np.arange(442)) == 221440


def test_distance_rules_on_hand_made_files(tmp_path):
    d = read_tsplib(_coords_file(tmp_path, "EUC_2D", [(0, 0), (3, 4.4), (0, 4.6)])).distance_matrix()
    assert d[0, 1] == 5 and d[0, 2] == 5 and d[1, 2] == 3  # 5.36 -> 5, 4.6 -> 5, 3.0 -> 3
    d = read_tsplib(_coords_file(tmp_path, "CEIL_2D", [(0, 0), (3, 4.1), (3, 4)])).distance_matrix()
    assert d[0, 1] == 6 and d[0, 2] == 5  # rounded up, exact values kept
    d = read_tsplib(_coords_file(tmp_path, "EUC_3D", [(0, 0, 0), (1, 2, 2), (1, 1, 1)])).distance_matrix()
    assert d[0, 1] == 3 and d[0, 2] == 2
    # ATT: sqrt((dx^2 + dy^2) / 10) = 3.162 rounds to 3 < 3.162, so 4; (900 + 100) / 10 gives exactly 10
    d = read_tsplib(_coords_file(tmp_path, "ATT", [(0, 0), (10, 0), (30, 10)])).distance_matrix()
    assert d[0, 1] == 4 and d[0, 2] == 10
    # GEO: 1.50 is 1 degree 50 minutes; the degrees are truncated (nint would read 2 degrees
    # minus 50 minutes). One degree of longitude on the equator is 111.32 km -> 112.
    d = read_tsplib(_coords_file(tmp_path, "GEO", [(0.0, 0.0), (0.0, 1.0), (0.0, 1.50), (0.0, -1.50)])).distance_matrix()
    rad_km = 6378.388 * 3.141592 / 180.0
    assert d[0, 1] == int(rad_km * 1.0 + 1.0) == 112
    assert d[0, 2] == d[0, 3] == int(rad_km * (1 + 50 / 60) + 1.0) == 205


def test_geo_instance_reaches_its_published_optimum():
    inst = read_tsplib(TSPLIB / "ulysses22.tsp")
    tour = solve_tsp(inst.distance_matrix(), time_limit_s=30, max_iterations=3000, seed=0)
    assert tour.length == inst.optimal_length == 7013


@pytest.mark.parametrize("fmt,values", [
    ("FULL_MATRIX", "0 1 2 3\n1 0 4 5\n2 4 0 6\n3 5 6 0"),
    ("UPPER_ROW", "1 2 3\n4 5\n6"),
    ("LOWER_ROW", "1\n2 4\n3 5 6"),
    ("UPPER_DIAG_ROW", "0 1 2 3 0 4 5 0 6 0"),
    ("LOWER_DIAG_ROW", "0 1 0 2 4 0 3 5 6 0"),
])
def test_explicit_matrix_formats(tmp_path, fmt, values):
    path = _write(tmp_path, "e.tsp", f"NAME: e\nTYPE: TSP\nDIMENSION: 4\nEDGE_WEIGHT_TYPE: EXPLICIT\n"
                                     f"EDGE_WEIGHT_FORMAT: {fmt}\nEDGE_WEIGHT_SECTION\n{values}\nEOF\n")
    d = read_tsplib(path).distance_matrix()
    expected = np.array([[0, 1, 2, 3], [1, 0, 4, 5], [2, 4, 0, 6], [3, 5, 6, 0]], dtype=float)
    np.testing.assert_array_equal(d, expected)


@pytest.mark.parametrize("text,words", [
    ("NAME: x\nTYPE: TSP\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n1 0 0\nEOF\n", "no DIMENSION"),
    ("NAME: x\nTYPE: TSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n1 0 0\n2 1 1\nEOF\n",
     "2 nodes in NODE_COORD_SECTION but DIMENSION 3"),
    ("NAME: x\nTYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n1 0 0\n2 1 y\nEOF\n",
     "not numbers"),
    ("NAME: x\nTYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: MAN_2D\nNODE_COORD_SECTION\n1 0 0\n2 1 1\nEOF\n",
     "EDGE_WEIGHT_TYPE MAN_2D"),
    ("NAME: x\nTYPE: ATSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EXPLICIT\n", "asymmetric"),
    ("NAME: x\nTYPE: TSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: UPPER_ROW\n"
     "EDGE_WEIGHT_SECTION\n1 2\nEOF\n", "needs 3"),
    ("hello world\n", "neither a KEY: VALUE header"),
])
def test_bad_files_give_one_sentence_naming_the_file(tmp_path, text, words):
    path = _write(tmp_path, "bad.tsp", text)
    with pytest.raises(InputError) as info:
        read_tsplib(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and words in message
    assert message.endswith(".") and "\n" not in message


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_tsplib(tmp_path / "nothing.tsp")


# ------------------------------------------------------------------ solver

def test_berlin52_within_one_percent_of_the_optimum():
    inst = read_tsplib(TSPLIB / "berlin52.tsp")
    d = inst.distance_matrix()
    tour = solve_tsp(d, time_limit_s=60, max_iterations=20000, seed=3)
    assert sorted(tour.order.tolist()) == list(range(52)) and tour.order[0] == 0
    assert tour.length == tour_length(d, tour.order)
    assert tour.length <= 1.01 * 7542
    assert tour.iterations == 20000


def test_search_beats_christofides_and_the_two_opt_baseline():
    d = read_tsplib(TSPLIB / "kroA100.tsp").distance_matrix()
    tour = solve_tsp(d, time_limit_s=60, max_iterations=5000, seed=1)
    baseline = two_opt_nearest_neighbour(d)
    assert tour.length < tour.christofides_length
    assert tour.length < baseline.length
    assert tour.length <= 1.01 * 21282


def test_christofides_uses_an_exact_matching_and_keeps_its_bound():
    networkx = pytest.importorskip("networkx")
    rng = np.random.default_rng(4)
    pts = rng.random((40, 2)) * 100
    d = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1))
    vertices = np.arange(40)
    pairs = minimum_weight_perfect_matching(d, vertices)
    assert sorted(pairs.ravel().tolist()) == list(range(40))
    graph = networkx.Graph()
    graph.add_weighted_edges_from((i, j, d[i, j]) for i in range(40) for j in range(i + 1, 40))
    exact = sum(d[a, b] for a, b in networkx.min_weight_matching(graph))
    assert d[pairs[:, 0], pairs[:, 1]].sum() == pytest.approx(exact, rel=1e-6)
    berlin = read_tsplib(TSPLIB / "berlin52.tsp").distance_matrix()
    first = christofides(berlin)
    assert sorted(first.tolist()) == list(range(52))
    assert tour_length(berlin, first) <= 1.5 * 7542


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 9, 12])
def test_small_instances_are_solved_exactly(n):
    rng = np.random.default_rng(n)
    pts = rng.random((n, 2)) * 10
    d = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1))
    tour = solve_tsp(d, time_limit_s=30, max_iterations=300, seed=0, start=n - 1)
    assert sorted(tour.order.tolist()) == list(range(n)) and tour.order[0] == n - 1
    assert tour.length == pytest.approx(_optimal_length(d) if n > 1 else 0.0)


def test_same_seed_and_iterations_give_the_same_tour():
    d = read_tsplib(TSPLIB / "eil51.tsp").distance_matrix()
    a = solve_tsp(d, time_limit_s=60, max_iterations=2000, seed=7)
    b = solve_tsp(d, time_limit_s=60, max_iterations=2000, seed=7)
    np.testing.assert_array_equal(a.order, b.order)


def test_open_path_from_the_start_has_no_return_leg():
    rng = np.random.default_rng(0)
    xs = rng.permutation(12).astype(float)  # cities on a line, in shuffled order
    d = np.abs(xs[:, None] - xs[None, :])
    start = int(np.argmin(xs))
    path = solve_tsp(d, time_limit_s=30, max_iterations=500, start=start, open_path=True)
    assert path.open_path and path.order[0] == start
    np.testing.assert_array_equal(xs[path.order], np.arange(12.0))
    assert path.length == 11.0
    closed = solve_tsp(d, time_limit_s=30, max_iterations=500)
    assert closed.length == 22.0


@pytest.mark.parametrize("matrix,words", [
    (np.zeros((2, 3)), "square"),
    (np.array([[0.0, -1.0], [-1.0, 0.0]]), "negative"),
    (np.array([[0.0, 1.0], [2.0, 0.0]]), "not symmetric"),
    (np.array([[0.0, np.nan], [np.nan, 0.0]]), "not finite"),
])
def test_bad_cost_matrices_are_input_errors(matrix, words):
    with pytest.raises(InputError, match=words):
        solve_tsp(matrix, time_limit_s=0.1)


# ------------------------------------------------------------------ CLI

def test_cli_tsp_json(capsys, tmp_path):
    out_tour = tmp_path / "b.tour"
    code = main(["tsp", str(TSPLIB / "berlin52.tsp"), "--time-limit", "0.3", "--seed", "2", "--json",
                 "--tour-out", str(out_tour)])
    out, err = capsys.readouterr()
    assert code == 0, err
    fig = json.loads(out)
    assert fig["name"] == "berlin52" and fig["n"] == 52 and fig["optimal"] == 7542
    assert 7542 <= fig["length"] <= fig["christofides_length"]
    assert 0.0 < fig["seconds"] < 5.0
    inst = read_tsplib(TSPLIB / "berlin52.tsp")
    assert inst.tour_length(np.array(fig["order"]) - 1) == fig["length"]
    assert inst.tour_length(read_tour(out_tour, 52)) == fig["length"]


def test_cli_tsp_bad_file_exits_2_with_one_sentence(capsys, tmp_path):
    bad = _write(tmp_path, "bad.tsp", "NAME: x\nTYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_2D\n")
    code = main(["tsp", str(bad), "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.strip() == f"{bad}: has no NODE_COORD_SECTION."
    code = main(["tsp", str(TSPLIB / "berlin52.tsp"), "--time-limit", "-1"])
    _, err = capsys.readouterr()
    assert code == 2 and "--time-limit" in err


def test_stall_limit_stops_early_and_initial_order_warm_starts():
    d = read_tsplib(TSPLIB / "eil51.tsp").distance_matrix()
    tour = solve_tsp(d, time_limit_s=60, max_iterations=10**9, stall_iterations=3000, seed=0)
    assert tour.iterations < 10**6 and tour.seconds < 30
    # solved again after some costs rose (a blocked leg gets a detour), from the previous tour
    a, b = int(tour.order[0]), int(tour.order[1])
    d2 = d.copy()
    d2[a, b] = d2[b, a] = d[a, b] + 50
    again = solve_tsp(d2, time_limit_s=60, max_iterations=2000, initial_order=tour.order, seed=1)
    assert again.christofides_length == pytest.approx(tour_length(d2, tour.order))
    assert again.length < again.christofides_length  # the detoured leg is avoided
    with pytest.raises(InputError, match="exactly once"):
        solve_tsp(d, initial_order=np.zeros(51, dtype=int))




# ------------------------------------------------------------------ fast-tsp (the default with a time limit)

def test_fast_tsp_is_the_default_for_a_time_limit_and_nears_the_optimum():
    d = read_tsplib(TSPLIB / "berlin52.tsp").distance_matrix()
    tour = solve_tsp(d, time_limit_s=0.2)
    assert tour.iterations == 0 and math.isnan(tour.christofides_length)  # fast-tsp's marks
    assert sorted(tour.order.tolist()) == list(range(52)) and tour.order[0] == 0
    assert tour.order[1] < tour.order[-1]  # canonical direction
    assert 7542 <= tour.length <= 7542 * 1.01
    assert tour.seconds < 1.0


@pytest.mark.parametrize("n", [2, 3, 6, 9, 12])
def test_fast_tsp_solves_small_float_instances_exactly_from_the_start(n):
    rng = np.random.default_rng(100 + n)
    pts = rng.random((n, 3)) * 7.3  # metres, not integers: scaled for fast-tsp
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    tour = solve_tsp(d, time_limit_s=0.05, start=n - 1, method="fast-tsp")
    assert sorted(tour.order.tolist()) == list(range(n)) and tour.order[0] == n - 1
    assert tour.length == pytest.approx(_optimal_length(d), rel=1e-9)


def test_fast_tsp_open_path_from_the_start():
    rng = np.random.default_rng(0)
    xs = rng.permutation(30).astype(float) * 0.37
    d = np.abs(xs[:, None] - xs[None, :])
    start = int(np.argmin(xs))
    path = solve_tsp(d, time_limit_s=0.1, start=start, open_path=True)
    assert path.open_path and path.order[0] == start
    np.testing.assert_allclose(xs[path.order], np.sort(xs))
    assert path.length == pytest.approx(xs.max() - xs.min())


def test_integer_costs_keep_integers_and_scale_metres_within_half_a_unit():
    from hullplanner_app.core.planning.tsp import FAST_TSP_MAX_COST, integer_costs

    ints = read_tsplib(TSPLIB / "eil51.tsp").distance_matrix()
    costs, scale = integer_costs(ints)
    assert scale == 1.0 and np.array_equal(costs, ints)
    rng = np.random.default_rng(3)
    pts = rng.random((40, 3)) * 21.0
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    costs, scale = integer_costs(d)
    assert costs.max() == FAST_TSP_MAX_COST and scale == pytest.approx(FAST_TSP_MAX_COST / d.max())
    assert np.abs(costs / scale - d).max() <= 0.5 / scale + 1e-12
    # a huge penalty on one leg would leave too few units for the rest: it saturates instead
    d2 = d.copy()
    d2[0, 1] = d2[1, 0] = 1e6
    costs2, scale2 = integer_costs(d2)
    assert costs2[0, 1] == FAST_TSP_MAX_COST and costs2.max() == FAST_TSP_MAX_COST
    off = d + np.diag(np.full(40, np.inf))
    assert scale2 * np.median(off.min(1)) == pytest.approx(1000.0)
    tour = solve_tsp(d2, time_limit_s=0.1)
    legs = {tuple(sorted(e)) for e in zip(tour.order, np.roll(tour.order, -1))}
    assert (0, 1) not in legs  # the penalised leg is still avoided


def test_fast_tsp_takes_no_kick_count():
    d = read_tsplib(TSPLIB / "eil51.tsp").distance_matrix()
    with pytest.raises(InputError, match="time limit only"):
        solve_tsp(d, max_iterations=10, method="fast-tsp")
    with pytest.raises(InputError, match="fast-tsp or ils"):
        solve_tsp(d, method="lkh")


def test_cli_tsp_own_search(capsys):
    code = main(["tsp", str(TSPLIB / "eil51.tsp"), "--method", "ils", "--time-limit", "0.1", "--seed", "4", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    fig = json.loads(out)
    assert fig["method"] == "ils" and 426 <= fig["length"] <= fig["christofides_length"] and fig["iterations"] > 0
