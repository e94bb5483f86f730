"""The compiled all-pairs scans of the sparse certificate against dense NumPy, across the scan's blocks.

The scans read slots in blocks of ``SCAN_BLOCK`` and look at a block pair by pair only when it
can hold a candidate; slot counts on and around the block size catch a lost tail or a skipped
block.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmshape.assignment.reduced import SCAN_BLOCK
from swarmshape.assignment.sparse.violations import LiftedQueries, all_pairs_violations, bounded_scan, lifted_best

SLOT_COUNTS = [1, 7, SCAN_BLOCK - 1, SCAN_BLOCK, SCAN_BLOCK + 1, 3 * SCAN_BLOCK + 5]


def problem(m, squared, seed=0, n=30):
    rng = np.random.default_rng(seed)
    positions, slots = rng.normal(0, 50, (n, 3)), rng.normal(0, 50, (m, 3))
    delta = positions[:, None, :] - slots[None, :, :]
    dx, dy, dz = delta[..., 0], delta[..., 1], delta[..., 2]
    cost = dx * dx + dy * dy + dz * dz  # the scans' own order of operations
    cost = cost if squared else np.sqrt(cost)
    u = np.quantile(cost, 0.02, axis=1) if m > 1 else cost[:, 0] - 1.0  # some pairs violate, most do not
    v = rng.normal(0, 0.2 * cost.std() + 1e-9, m)
    return positions, slots, cost, u, v


@pytest.mark.parametrize("m", SLOT_COUNTS)
@pytest.mark.parametrize("squared", [False, True])
@pytest.mark.parametrize("longest", [np.inf, 60.0])
def test_all_pairs_violations_finds_the_dense_worst_and_most_violated(m, squared, longest):
    if squared and np.isfinite(longest):
        pytest.skip("a length limit applies to distances only")
    positions, slots, cost, u, v = problem(m, squared)
    tol, keep = 1e-9, 4
    reduced = np.where(cost <= longest if not squared else True, cost - u[:, None] - v[None, :], np.inf)
    worst, found = all_pairs_violations(positions, slots, u, v, squared, tol, keep=keep, longest=longest)
    np.testing.assert_array_equal(worst, reduced.min(axis=1))
    for i in range(positions.shape[0]):
        violating = np.nonzero(reduced[i] < -tol)[0]
        expected = violating[np.argsort(reduced[i, violating], kind="stable")][:keep]
        assert found[i][found[i] >= 0].tolist() == expected.tolist()


@pytest.mark.parametrize("m", SLOT_COUNTS)
@pytest.mark.parametrize("squared", [False, True])
def test_bounded_scan_with_a_zero_bound_finds_every_violator_and_a_true_floor(m, squared):
    positions, slots, cost, u, v = problem(m, squared, seed=1)
    tol, keep, n = 1e-9, 3, positions.shape[0]
    rows = np.arange(0, n, 2)
    bad_rows, bad_cols, floor = bounded_scan(positions, slots, u, v, rows, np.zeros(rows.size), tol, keep,
                                             squared=squared, floors=True)
    reduced = (cost - v[None, :]) - u[:, None]  # the scan's order of operations
    expected = []
    for i in rows:
        violating = np.nonzero(reduced[i] < -tol)[0]
        expected += [(i, j) for j in violating[np.argsort(reduced[i, violating], kind="stable")][:keep]]
    assert sorted(zip(bad_rows.tolist(), bad_cols.tolist())) == sorted(expected)
    assert np.all(floor <= (cost - v[None, :])[rows].min(axis=1))  # a lower bound over every slot


@pytest.mark.parametrize("m", SLOT_COUNTS)
def test_the_lifted_scan_finds_each_drones_best_slots(m):
    positions, slots, cost, _, v = problem(m, True, seed=2)
    p_c, s_c = positions - slots.mean(axis=0), slots - slots.mean(axis=0)
    keep = min(5, m)
    index, values = lifted_best(p_c, s_c, v, keep, scan=True)
    kernel = (-2.0 * p_c @ s_c.T) - v[None, :]  # K_ij - v_j up to rounding
    expected = np.sort(kernel, axis=1)[:, :keep]
    np.testing.assert_allclose(values, expected, rtol=1e-12, atol=1e-9 * np.abs(kernel).max())
    np.testing.assert_allclose(np.take_along_axis(kernel, index, axis=1), expected, rtol=1e-12,
                               atol=1e-9 * np.abs(kernel).max())


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rise=st.sampled_from([0.0, 1.0, 400.0]), m=st.sampled_from([5, 40, 300]))
def test_lifted_queries_across_rounds_miss_no_violated_pair(seed, rise, m):
    """The remembered slots and floors of :class:`LiftedQueries` across rounds: labels fall by
    about the same, a few by much less (their pairs fall behind the drones' labels, which follow
    the rest) and a few rise by ``rise``;
    each drone's label lets about two of its slots violate. Every row with a violated pair is
    reported, only violated pairs are, and a row with at most ``keep`` of them has all reported."""
    rng = np.random.default_rng(seed)
    n, keep, tol = 25, 4, 1e-9
    p_c, s_c = rng.normal(0, 30, (n, 3)), rng.normal(0, 30, (m, 3))
    kernel = -2.0 * p_c @ s_c.T
    queries = LiftedQueries(p_c, s_c, scan=True)
    v = rng.normal(0, 100, m)
    for _ in range(5):
        u = np.sort(kernel - v[None, :], axis=1)[:, min(1, m - 1)] + 1e-6
        bad_rows, bad_cols = queries.violators(u, v, tol, keep)
        reduced = kernel - v[None, :] - u[:, None]
        truth = reduced < -tol
        reported = {(int(i), int(j)) for i, j in zip(bad_rows, bad_cols)}
        assert all(reduced[i, j] < -tol + 1e-9 for i, j in reported)
        for i in range(n):
            mine = {j for r, j in reported if r == i}
            assert bool(mine) == bool(truth[i].any())
            if truth[i].sum() <= keep:
                assert mine == set(np.nonzero(truth[i])[0].tolist())
        v = v - 300.0 - rng.uniform(0, 1, m) + 290.0 * (rng.random(m) < 0.05) + rise * (rng.random(m) < 0.1)


def test_a_length_limit_on_squared_costs_compares_the_distance():
    """A slot exactly at the limit whose squared distance exceeds the limit squared (rounding):
    the pair is allowed, as ``sqrt(d²) <= limit`` says (the first blocked scan compared d² with
    limit², dropped it and returned an infinite floor; found by review)."""
    rng = np.random.default_rng(0)
    while True:
        slot = rng.normal(0, 10, (1, 3))
        squared_distance = float((slot**2).sum())
        limit = float(np.sqrt(squared_distance))
        if limit * limit < squared_distance:
            break
    rows, cols, floor = bounded_scan(np.zeros((1, 3)), slot, np.array([squared_distance + 5.0]), np.zeros(1),
                                     np.array([0]), np.zeros(1), 1e-9, 4, limit, squared=True, floors=True)
    assert rows.tolist() == [0] and cols.tolist() == [0]
    assert floor[0] == squared_distance
