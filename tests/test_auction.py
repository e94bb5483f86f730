"""The ε-scaling auction start of the sparse Kuhn–Munkres (:mod:`swarmshape.assignment.sparse.auction`).

The auction alone must be ε-optimal on the graph; followed by the KM finish (``sparse_solve``'s warm
path) it must be exactly optimal (scipy's dense solver as the reference); a graph without a perfect
matching must give ``None`` in bounded time; the same input must give the same bits; and
``assign`` through it must give the certified optimum it gave without it.
"""

import hashlib
import os
import subprocess
import sys
import textwrap
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from swarmshape.assignment import SPARSE_MIN_DRONES, assign, verify_points
from swarmshape.assignment.sparse import auction, km
from swarmshape.assignment.sparse.auction import auction_start
from swarmshape.model.formations import grid_formation, sphere_formation

OFF = 1 << 62  # km.AUCTION_MIN_ROWS above any size: the KM alone


def problem(seed, n, kind, density):
    """A random ``n × n`` problem as edges (rows, cols, costs) holding a perfect matching, and its dense
    matrix (np.inf off the graph). ``kind``: ``float`` (uniform in [-1000, 1000]), ``ties`` (integers
    0-3), ``near`` (thousands, -2000 to 1000, plus up to 1e-5), ``zero`` (all 0); ``density`` 1.0 gives the complete graph, below 1 a random graph plus a
    random permutation's pairs."""
    rng = np.random.default_rng(seed)
    if kind == "float":
        dense = rng.uniform(-1000.0, 1000.0, (n, n))
    elif kind == "ties":
        dense = rng.integers(0, 4, (n, n)).astype(float)
    elif kind == "near":  # ties broken far below the auction's final ε: its own matching is not optimal
        dense = rng.integers(-2, 2, (n, n)) * 1000.0 + rng.uniform(0.0, 1e-5, (n, n))
    else:
        dense = np.zeros((n, n))
    mask = rng.random((n, n)) < density
    mask[np.arange(n), rng.permutation(n)] = True
    dense[~mask] = np.inf
    rows, cols = np.nonzero(mask)
    return rows, cols, dense[rows, cols], dense


def csr(n, rows, cols, costs):
    return km._csr(n, np.asarray(rows, np.int64), np.asarray(cols, np.int64), np.asarray(costs, float))


def optimum(dense):
    r, c = linear_sum_assignment(dense)
    return float(dense[r, c].sum())


def total(dense, col_of_row):
    return float(dense[np.arange(col_of_row.size), col_of_row].sum())


def close(a, b, dense):
    """Equal totals up to the summation's rounding (an ε-optimal matching is farther off)."""
    return abs(a - b) <= 1e-12 * (dense.shape[0] * np.abs(dense[np.isfinite(dense)]).max() + 1.0)


problems = st.tuples(st.integers(0, 2**32 - 1), st.integers(1, 300), st.sampled_from(["float", "ties", "near", "zero"]),
                     st.sampled_from([1.0, 0.05, 0.2]))


@settings(max_examples=80, deadline=None)
@given(case=problems)
def test_auction_then_km_finish_is_optimal(case):
    rows, cols, costs, dense = problem(*case)
    n = dense.shape[0]
    indptr, indices, data = csr(n, rows, cols, costs)
    start = auction_start(indptr, indices, data, np.zeros(n))
    assert start is not None
    col_of_row, v, _ = start
    solved = km.sparse_solve(n, rows, cols, costs, warm=(col_of_row, v))
    assert np.array_equal(np.sort(solved[0]), np.arange(n))
    assert close(total(dense, solved[0]), optimum(dense), dense)


@settings(max_examples=40, deadline=None)
@given(case=problems)
def test_sparse_solve_cold_with_the_auction_is_optimal(case):
    """The integrated cold path (column reduction, auction, repair, shortest paths) at every size
    (and whenever a row is left free: the column reduction matches most rows of random costs)."""
    rows, cols, costs, dense = problem(*case)
    n = dense.shape[0]
    with mock.patch.object(km, "AUCTION_MIN_ROWS", 0), mock.patch.object(km, "AUCTION_FREED_SHARE", 0.0):
        solved = km.sparse_solve(n, rows, cols, costs)
    assert close(total(dense, solved[0]), optimum(dense), dense)
    # the KM's duals are feasible on the graph and tight on the matching
    u, v = solved[2], solved[1]
    tol = 1e-9 * (np.abs(costs).max() + 1.0)
    assert np.all(costs - u[rows] - v[cols] >= -tol)
    assert np.all(np.abs(dense[np.arange(n), solved[0]] - u - v[solved[0]]) <= tol)


@settings(max_examples=60, deadline=None)
@given(case=problems)
def test_the_auction_alone_is_eps_optimal(case):
    """ε-complementary slackness on every edge: ``C_ij - v_j >= u_i - ε``, and so the total within
    ``n·ε`` of the optimum."""
    rows, cols, costs, dense = problem(*case)
    n = dense.shape[0]
    indptr, indices, data = csr(n, rows, cols, costs)
    col_of_row, v, eps = auction_start(indptr, indices, data, np.zeros(n))
    assert np.array_equal(np.sort(col_of_row), np.arange(n))
    assert eps == auction.EPS_FINAL_SHARE * (float(np.abs(costs).max()) or 1.0)
    u = dense[np.arange(n), col_of_row] - v[col_of_row]
    slack = 1e-12 * (np.abs(costs).max() + np.abs(v).max() + 1.0)  # the labels' rounding
    assert np.all(costs - v[cols] - u[rows] >= -eps - slack)
    assert total(dense, col_of_row) <= optimum(dense) + n * eps + n * slack


def test_the_final_eps_is_the_documented_share():
    rows, cols, costs, _ = problem(5, 200, "float", 0.2)
    indptr, indices, data = csr(200, rows, cols, costs)
    counts = np.zeros(2, dtype=np.int64)
    _, _, eps = auction_start(indptr, indices, data, np.zeros(200), counts=counts)
    assert eps == pytest.approx(auction.EPS_FINAL_SHARE * np.abs(costs).max(), rel=1e-12)
    phases, level = 1, auction.EPS_START_SHARE
    while level > auction.EPS_FINAL_SHARE * (1 + 1e-9):  # the documented schedule, down to ε_min
        level, phases = max(level / auction.EPS_FACTOR, auction.EPS_FINAL_SHARE), phases + 1
    assert counts[0] >= 200 and counts[1] == phases == 9  # 0.01 -> 1e-9 by a factor 8: 9 phases


def hall_violator(n, seed):
    """``n >= 20`` rows and columns, every one with an edge, but rows 0-9 reach only columns 0-8:
    no perfect matching (and no isolated row or column for the quick test to find)."""
    rng = np.random.default_rng(seed)
    low = np.repeat(np.arange(10), 9), np.tile(np.arange(9), 10)
    high_rows = np.arange(10, n)
    chain = high_rows, 9 + (high_rows - 10) % (n - 9)  # columns 9 .. n-2 (n - 10 rows)
    last = np.array([n - 1]), np.array([n - 1])  # column n - 1 too
    extra = np.repeat(high_rows, 4), rng.integers(0, n, 4 * high_rows.size)
    keys = np.unique(np.concatenate([a * n + b for a, b in (low, chain, last, extra)]))
    return keys // n, keys % n, rng.uniform(-5.0, 5.0, keys.size)


@pytest.mark.parametrize("n", [20, 300, 3000])
def test_no_perfect_matching_gives_none(n):
    rows, cols, costs = hall_violator(n, n)
    assert np.unique(rows).size == n and np.unique(cols).size == n
    assert auction_start(*csr(n, rows, cols, costs), np.zeros(n)) is None
    with mock.patch.object(km, "AUCTION_MIN_ROWS", 0):
        assert km.sparse_solve(n, rows, cols, costs) is None


def test_an_isolated_row_or_column_gives_none_at_once():
    indptr, indices, data = csr(3, [0, 0, 2], [0, 1, 2], [1.0, 2.0, 3.0])  # row 1 has no edge
    assert auction_start(indptr, indices, data, np.zeros(3)) is None
    indptr, indices, data = csr(2, [0, 1], [0, 0], [1.0, 2.0])  # column 1 has no edge
    assert auction_start(indptr, indices, data, np.zeros(2)) is None


def test_past_the_bid_cap_sparse_solve_falls_back_to_the_exact_path():
    rows, cols, costs, dense = problem(3, 250, "ties", 0.1)
    with mock.patch.object(auction, "BIDS_PER_EDGE", 0):  # a phase may take n bids only
        assert auction_start(*csr(250, rows, cols, costs), np.zeros(250)) is None
        with mock.patch.object(km, "AUCTION_MIN_ROWS", 0), mock.patch.object(km, "AUCTION_FREED_SHARE", 0.0):
            solved = km.sparse_solve(250, rows, cols, costs)
    assert close(total(dense, solved[0]), optimum(dense), dense)


def fingerprint(start):
    col_of_row, v, eps = start
    return hashlib.sha256(col_of_row.tobytes() + v.tobytes() + np.float64(eps).tobytes()).hexdigest()


DETERMINISM = textwrap.dedent("""
    import sys
    import numpy as np
    sys.path.insert(0, {tests!r})
    from test_auction import csr, fingerprint, hall_violator, problem
    from swarmshape.assignment.sparse.auction import auction_start
    rows, cols, costs, dense = problem(17, 300, "ties", 0.2)
    print(fingerprint(auction_start(*csr(300, rows, cols, costs), np.zeros(300))))
    rows, cols, costs = hall_violator(20000, 1)
    print(auction_start(*csr(20000, rows, cols, costs), np.zeros(20000)))
""")


def test_same_input_same_bits_and_a_large_infeasible_graph_ends():
    """Twice in this process and once in a fresh one (which also runs a 20,000-row graph without a
    perfect matching to its bid cap: a hang would time out)."""
    rows, cols, costs, _ = problem(17, 300, "ties", 0.2)
    graph = csr(300, rows, cols, costs)
    first = fingerprint(auction_start(*graph, np.zeros(300)))
    assert fingerprint(auction_start(*[a.copy() for a in graph], np.zeros(300))) == first
    with mock.patch.object(km, "AUCTION_MIN_ROWS", 0):
        a, b = km.sparse_solve(300, rows, cols, costs), km.sparse_solve(300, rows, cols, costs)
    assert all(np.array_equal(x, y) for x, y in zip(a[:3], b[:3])) and a[3] == b[3]
    child = subprocess.run([sys.executable, "-c", DETERMINISM.format(tests=os.path.dirname(__file__))],
                           capture_output=True, text=True, timeout=300, check=True)
    assert child.stdout.split() == [first, "None"]


def show(n, objective):
    """``tests/test_certificates.py``'s show geometry: a take-off grid to a sphere shell."""
    positions = grid_formation(n, columns=32, spacing_m=2.5).offsets
    slots = sphere_formation(n, radius_m=40.0).offsets + [0.0, 0.0, 60.0]
    return positions, slots


@pytest.mark.parametrize("objective", ["sum", "sum_squared"])
@pytest.mark.parametrize("n", [SPARSE_MIN_DRONES, 2 * SPARSE_MIN_DRONES + 500])
def test_assign_through_the_auction_is_certified_and_unchanged(objective, n):
    positions, slots = show(n, objective)
    with mock.patch.object(km, "auction_start", wraps=auction_start) as spy:
        result = assign(positions, slots, objective=objective)
    assert result.method == "sparse" and spy.called
    with mock.patch.object(km, "AUCTION_MIN_ROWS", OFF):
        before = assign(positions, slots, objective=objective)
    assert verify_points(positions, slots, result) is True
    assert verify_points(positions, slots, before) is True
    assert abs(result.cost - before.cost) <= 1e-9 * abs(before.cost)
