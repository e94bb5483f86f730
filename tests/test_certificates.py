"""Certificates that cannot be fooled and solver stages that cannot run forever (issue 18, items 1-4).

Each test here fails on the code before the fix: the zero bottleneck hung (its strict test squared a
negative limit) and was rejected by ``verify_points``; NaN duals passed both certificates; a dual
shift widened ``verify_points``' tolerance until a random permutation passed; NaN costs were taken
for forbidden pairs, a wrong claimed cost verified, and ``n_slots`` was ``slot_of.max() + 1``.
"""

from dataclasses import replace
from functools import lru_cache
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmshape.assignment.sparse.bottleneck as bottleneck
from swarmshape.assignment import SPARSE_MIN_DRONES, Objective, assign, cost_matrix, verify, verify_points
from swarmshape.assignment.reduced import reduced_costs, row_least_reduced
from swarmshape.assignment.sparse import saturates_within
from swarmshape.model.formations import grid_formation, sphere_formation

seeds = st.integers(0, 2**32 - 1)


class RanAway(Exception):
    """A loop called its test more often than any bounded stage would (the old code never ended)."""


def limited(function, calls=500, replacement=None):
    """``function`` (or ``replacement``) that raises :class:`RanAway` past ``calls`` calls."""
    count = {"calls": 0}

    def wrapper(*args, **kwargs):
        count["calls"] += 1
        if count["calls"] > calls:
            raise RanAway(f"{function.__name__} called more than {calls} times")
        return (replacement or function)(*args, **kwargs)

    return wrapper


def swap_two(slot_of, rng):
    """``slot_of`` with two assigned drones' slots exchanged (a different, worse matching)."""
    assigned = np.nonzero(slot_of >= 0)[0]
    i, j = rng.choice(assigned, 2, replace=False)
    swapped = slot_of.copy()
    swapped[[i, j]] = swapped[[j, i]]
    return swapped


def with_cost(result, positions, slots, slot_of):
    """``result`` with matching ``slot_of`` and the cost that matching really has (so only the duals can fail)."""
    assigned = np.nonzero(slot_of >= 0)[0]
    costs = cost_matrix(positions, slots, result.objective)[assigned, slot_of[assigned]]
    claimed = costs.max() if result.objective is Objective.BOTTLENECK else costs.sum()
    return replace(result, slot_of=slot_of, cost=float(claimed))


def zero_move_instance(seed, n, extra, spread_m):
    """Drones already on slots: ``extra > 0`` slots more (empty ones), ``extra < 0`` spare drones."""
    rng = np.random.default_rng(seed)
    points = rng.normal(0.0, spread_m, (n + max(extra, 0), 3))
    positions = points[:n] if extra >= 0 else points
    slots = points[rng.permutation(points.shape[0])]
    if extra < 0:
        slots = slots[: n + extra]
    return positions, slots


# --- 1. the bottleneck of a zero move ----------------------------------------------------------

def test_a_negative_limit_admits_no_pair():
    points = np.random.default_rng(0).normal(size=(20, 3))
    for strict in (True, False):
        assert not saturates_within(points, points, -1e-9, strict=strict)[0]  # the old test squared it: 1e-18
        assert saturates_within(points, points, 0.0, strict=False)[0]  # every drone on its slot, within 0 m
    assert not saturates_within(points, points, 0.0, strict=True)[0]  # nothing is shorter than 0


@settings(max_examples=6, deadline=None)
@given(seed=seeds, extra=st.sampled_from([0, 37, -37]), spread_m=st.sampled_from([0.01, 1.0, 300.0]))
def test_a_zero_move_has_a_zero_bottleneck_at_scale_and_it_certifies(seed, extra, spread_m):
    positions, slots = zero_move_instance(seed, SPARSE_MIN_DRONES + 1, extra, spread_m)
    with mock.patch.object(bottleneck, "saturates_within", limited(bottleneck.saturates_within)):
        result = assign(positions, slots, objective="bottleneck")  # hung before the fix
    assert result.method == "sparse" and result.cost == 0.0 and result.max_distance_m == 0.0
    assigned = np.nonzero(result.slot_of >= 0)[0]
    np.testing.assert_array_equal(positions[assigned], slots[result.slot_of[assigned]])
    assert verify_points(positions, slots, result)
    assert verify(cost_matrix(positions, slots, "bottleneck"), result)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(1, 40), extra=st.integers(-5, 5))
def test_verify_points_accepts_the_zero_bottleneck_on_the_dense_path(seed, n, extra):
    extra = max(extra, 1 - n)
    positions, slots = zero_move_instance(seed, n, extra, 10.0)
    result = assign(positions, slots, objective="bottleneck")
    assert result.method == "dense" and result.cost == 0.0
    assert verify(cost_matrix(positions, slots, "bottleneck"), result)
    assert verify_points(positions, slots, result)  # rejected before the fix (the same sign bug)


# --- 2. non-finite duals -----------------------------------------------------------------------

@settings(max_examples=80, deadline=None)
@given(seed=seeds, n=st.integers(2, 10), extra=st.integers(-3, 3), objective=st.sampled_from(list(Objective)),
       side=st.sampled_from(["drone", "slot"]), bad=st.sampled_from([np.nan, np.inf, -np.inf]),
       swap=st.booleans())
def test_non_finite_duals_never_pass_either_certificate(seed, n, extra, objective, side, bad, swap):
    rng = np.random.default_rng(seed)
    m = max(2, n + extra)
    positions, slots = rng.normal(0, 10, (n, 3)), rng.normal(0, 10, (m, 3))
    result = assign(positions, slots, objective=objective)
    if swap:  # a different (worse) matching, with the cost it really has
        result = with_cost(result, positions, slots, swap_two(result.slot_of, rng))
    duals = (result.drone_duals if side == "drone" else result.slot_duals).copy()
    duals[rng.integers(duals.size)] = bad
    broken = replace(result, **{f"{side}_duals": duals})
    cost = cost_matrix(positions, slots, objective)
    assert verify(cost, broken) is False
    assert verify_points(positions, slots, broken) is False


@pytest.mark.parametrize("objective", list(Objective))
def test_a_non_finite_claimed_cost_never_passes(objective):
    rng = np.random.default_rng(4)
    positions, slots = rng.normal(0, 10, (9, 3)), rng.normal(0, 10, (9, 3))
    result = assign(positions, slots, objective=objective)
    for claimed in (np.nan, np.inf):
        assert not verify(cost_matrix(positions, slots, objective), replace(result, cost=claimed))
        assert not verify_points(positions, slots, replace(result, cost=claimed))


# --- 3. the tolerance is relative to the costs, not to the duals --------------------------------

@lru_cache(maxsize=None)
def show_result(objective):
    """A sparse result of the show geometry at ``SPARSE_MIN_DRONES`` drones (grid to a sphere)."""
    n = SPARSE_MIN_DRONES
    positions = grid_formation(n, columns=32, spacing_m=2.5).offsets
    slots = sphere_formation(n, radius_m=40.0).offsets + [0.0, 0.0, 60.0]
    return positions, slots, assign(positions, slots, objective=objective)


@settings(max_examples=25, deadline=None)
@given(objective=st.sampled_from(["sum", "sum_squared"]), seed=seeds,
       shift=st.floats(1e9, 1e16) | st.floats(-1e16, -1e9))
def test_a_dual_shift_does_not_let_a_random_permutation_pass(objective, seed, shift):
    positions, slots, result = show_result(objective)
    assert result.method == "sparse"
    permutation = np.random.default_rng(seed).permutation(result.slot_of.size)
    shifted = replace(with_cost(result, positions, slots, permutation), drone_duals=result.drone_duals + shift,
                      slot_duals=result.slot_duals - shift)  # u + c, v - c: the same LP value
    assert not verify_points(positions, slots, shifted)  # passed before the fix (tolerance 1e-9 · max |u|)
    assert not verify(cost_matrix(positions, slots, objective), shifted)


@pytest.mark.parametrize("shift", [1e19, -1e19, 1e25])
@pytest.mark.parametrize("objective", ["sum", "sum_squared"])
def test_a_shift_beyond_what_float64_can_resolve_is_rejected(objective, shift):
    """Duals so large that ``u + v`` rounds by more than the costs' tolerance cannot certify
    anything: the certificates refuse them rather than compare rounding noise."""
    positions, slots, result = show_result(objective)
    permutation = np.random.default_rng(7).permutation(result.slot_of.size)
    shifted = replace(with_cost(result, positions, slots, permutation), drone_duals=result.drone_duals + shift,
                      slot_duals=result.slot_duals - shift)
    assert not verify_points(positions, slots, shifted)
    assert not verify(cost_matrix(positions, slots, objective), shifted)


@settings(max_examples=10, deadline=None)
@given(objective=st.sampled_from(["sum", "sum_squared"]), shift=st.floats(-1e4, 1e4))
def test_a_modest_dual_shift_of_the_optimum_still_verifies(objective, shift):
    positions, slots, result = show_result(objective)
    assert verify_points(positions, slots, result) and verify(cost_matrix(positions, slots, objective), result)
    shifted = replace(result, drone_duals=result.drone_duals + shift, slot_duals=result.slot_duals - shift)
    assert verify_points(positions, slots, shifted)


@lru_cache(maxsize=None)
def far_drone_result(objective):
    """1,000 drones within ~0.3 m of a 10 x 10 x 10 grid of slots 1 m apart, and one drone 1,000 km
    away from its slot: its costs are 1e6 m (1e12 m²), the others' below 300 m²."""
    rng = np.random.default_rng(11)
    slots = np.stack(np.meshgrid(*[np.arange(10.0)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    positions = slots + rng.normal(0.0, 0.2, slots.shape)
    positions = np.vstack([positions, [1.0e6, 0.0, 0.0]])
    slots = np.vstack([slots, [5.0, 5.0, 20.0]])
    return positions, slots, assign(positions, slots, objective=objective)


@pytest.mark.parametrize("objective", ["sum", "sum_squared"])
def test_one_far_drone_does_not_widen_the_others_tolerance(objective):
    """With one tolerance ``rtol · max C`` for every pair, the far drone's 1e12 m² made it 1e3 m²
    for ``sum_squared``, and a random permutation of the near drones, hundreds of times worse
    than their optimum, passed; each pair's tolerance is now its own cost's."""
    positions, slots, result = far_drone_result(objective)
    assert verify_points(positions, slots, result) and verify(cost_matrix(positions, slots, objective), result)
    near = np.arange(positions.shape[0] - 1)
    worse = result.slot_of.copy()
    worse[near] = result.slot_of[np.random.default_rng(3).permutation(near)]
    fooled = with_cost(result, positions, slots, worse)
    near_cost = cost_matrix(positions[near], slots[result.slot_of[near]], objective)
    assert fooled.cost - result.cost > 5.0 * np.trace(near_cost)  # many times worse on the near drones
    assert not verify_points(positions, slots, fooled)
    assert not verify(cost_matrix(positions, slots, objective), fooled)


@settings(max_examples=60, deadline=None)
@given(cost=st.floats(0, 1e12), u=st.floats(-1e16, 1e16), v=st.floats(-1e16, 1e16))
def test_the_reduced_cost_is_the_exact_difference(cost, u, v):
    """Two-sum gives ``C - u - v`` of the given numbers to the result's own rounding, where the
    plain expression can be wrong in every digit (``u`` and ``v`` cancelling)."""
    from fractions import Fraction

    exact = Fraction(cost) - Fraction(u) - Fraction(v)
    got = reduced_costs(np.array([cost]), np.array([u]), np.array([v]))[0]
    assert abs(Fraction(got) - exact) <= 4 * np.finfo(float).eps * abs(exact) + Fraction(1, 10**300)


@settings(max_examples=15, deadline=None)
@given(seed=seeds, squared=st.booleans(), size=st.sampled_from([1.0, 1e3, 1e6]),
       m=st.sampled_from([1, 50, 255, 256, 257, 700]))  # the scan reads slots in blocks of 256
def test_the_compiled_all_pairs_least_equals_the_dense_one(seed, squared, size, m):
    rng = np.random.default_rng(seed)
    positions, slots = rng.normal(0, size, (40, 3)), rng.normal(0, size, (m, 3))
    u, v = rng.normal(0, size**2 if squared else size, 40), rng.normal(0, size, m)
    cost = cost_matrix(positions, slots, "sum_squared" if squared else "sum")
    dense = reduced_costs(cost, u[:, None], v[None, :]).min(axis=1)
    compiled = row_least_reduced(positions, slots, u, v, squared)
    np.testing.assert_allclose(compiled, dense, rtol=1e-12, atol=1e-12 * size**2)


def both(positions, slots, result):
    """(verify, verify_points) of ``result``."""
    return (verify(cost_matrix(positions, slots, result.objective), result),
            verify_points(positions, slots, result))


def test_a_matching_through_a_forbidden_pair_never_verifies():
    """Its cost is inf, and ``inf <= rtol · inf`` passed the claimed-cost test (review)."""
    cost = np.array([[1.0, np.inf], [np.inf, 1.0]])
    result = assign(np.zeros((2, 3)), np.eye(3)[:2])
    forged = replace(result, slot_of=np.array([1, 0]), cost=0.0, drone_duals=np.zeros(2), slot_duals=np.zeros(2))
    assert not verify(cost, forged)
    assert not verify(cost, replace(forged, objective=Objective.BOTTLENECK))


def test_a_far_pair_does_not_loosen_the_rectangular_sign_conditions():
    """Three drones each sit on a slot but are sent 20 m away (400 m² each, 1,200 m² in all), with
    the empty slots' labels at -200 and the used ones at +200: one 1,000 km pair made each label's
    tolerance rtol · mean matched cost = 250 m², so both certificates passed it (per label, with no
    limit on their sum); the labels' shortfall now counts in the gap, which may be rtol of the
    total (1e3 m²), not more (N < M)."""
    near = np.column_stack([100.0 * np.arange(1, 4), np.zeros(3), np.zeros(3)])
    positions = np.vstack([near, [[0.0, 0.0, 1.0e6]]])
    slots = np.vstack([near + [20.0, 0.0, 0.0], near, [[0.0, 5.0, 0.0]]])  # A_i (20 m off), E_i (under drone i), G
    good = assign(positions, slots, objective="sum_squared")
    assert good.slot_of.tolist() == [3, 4, 5, 6] and all(both(positions, slots, good))
    cost = cost_matrix(positions, slots, "sum_squared")
    worse = np.array([0, 1, 2, 6])
    forged = replace(good, slot_of=worse, cost=float(cost[np.arange(4), worse].sum()),
                     drone_duals=np.append(np.full(3, 200.0), cost[3, 6]),
                     slot_duals=np.concatenate([np.full(3, 200.0), np.full(3, -200.0), [0.0]]))
    assert forged.cost - good.cost == pytest.approx(1200.0)
    assert not any(both(positions, slots, forged))


@pytest.mark.parametrize("n", [50, 999, 1000, 3000])
def test_drones_on_their_slots_certify_for_squared_costs(n):
    """A zero-cost matching's duals carry the centring terms |p̃|² (~1e4 each): their rounding,
    tiny per pair, exceeded a budget of rtol · max(1, total) = 1e-9 (review: rejected at every N)."""
    points = np.random.default_rng(n).uniform(0.0, 100.0, (n, 3))
    for objective in ("sum_squared", "sum", "bottleneck"):
        result = assign(points, points, objective=objective)
        assert verify_points(points, points, result), objective
    jittered = points + np.random.default_rng(1).normal(0.0, 0.05, points.shape)
    assert verify_points(points, jittered, assign(points, jittered, objective="sum_squared"))


@pytest.mark.parametrize("n", [3, 10])
def test_a_small_problem_with_a_far_drone_certifies(n):
    """The duals a far drone forces (~1e7 for pairs costing 0.1 m²) cannot be exact to 1e-9 of
    each pair; the gap they leave is far below rtol of the total, so the result certifies (it was
    rejected in every trial, review)."""
    rng = np.random.default_rng(n)
    slots = rng.uniform(0.0, 10.0, (n, 3))
    positions = slots + rng.normal(0.0, 0.3, slots.shape)
    positions = np.vstack([positions, [1.0e6, 0.0, 0.0]])
    slots = np.vstack([slots, [5.0, 5.0, 20.0]])
    for objective in ("sum_squared", "sum"):
        assert all(both(positions, slots, assign(positions, slots, objective=objective))), objective


def test_duals_given_as_lists_are_taken_as_arrays():
    rng = np.random.default_rng(2)
    positions, slots = rng.normal(0, 10, (6, 3)), rng.normal(0, 10, (6, 3))
    result = assign(positions, slots)
    listed = replace(result, drone_duals=result.drone_duals.tolist(), slot_duals=result.slot_duals.tolist())
    assert all(both(positions, slots, listed))


# --- 4. NaN costs, the claimed cost, n_slots ----------------------------------------------------

@settings(max_examples=30, deadline=None)
@given(seed=seeds, i=st.integers(0, 6), j=st.integers(0, 8), bad=st.sampled_from([np.nan, -np.inf]))
def test_verify_names_a_nan_cost_instead_of_forbidding_the_pair(seed, i, j, bad):
    rng = np.random.default_rng(seed)
    positions, slots = rng.normal(0, 10, (7, 3)), rng.normal(0, 10, (9, 3))
    result = assign(positions, slots)
    cost = cost_matrix(positions, slots)
    cost[i, j] = bad
    with pytest.raises(ValueError, match=rf"^cost: entry \({i}, {j}\) is (nan|-inf)"):
        verify(cost, result)


def test_an_infinite_cost_is_still_a_forbidden_pair():
    rng = np.random.default_rng(5)
    positions, slots = rng.normal(0, 10, (30, 3)), rng.normal(0, 10, (30, 3))
    forbidden = rng.random((30, 30)) < 0.3
    np.fill_diagonal(forbidden, False)
    for objective in ("sum", "sum_squared", "bottleneck"):
        result = assign(positions, slots, objective=objective, forbidden=forbidden)
        cost = np.where(forbidden, np.inf, cost_matrix(positions, slots, objective))
        assert verify(cost, result)
        assert not verify(np.where(forbidden, np.inf, cost_matrix(positions, slots, objective)) * 0.5, result)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(2, 12), extra=st.integers(-3, 3), objective=st.sampled_from(list(Objective)),
       factor=st.floats(0.5, 0.999) | st.floats(1.001, 2.0))
def test_a_wrong_claimed_cost_never_verifies(seed, n, extra, objective, factor):
    rng = np.random.default_rng(seed)
    positions, slots = rng.normal(0, 10, (n, 3)), rng.normal(0, 10, (max(2, n + extra), 3))
    result = assign(positions, slots, objective=objective)
    assert verify(cost_matrix(positions, slots, objective), result) and verify_points(positions, slots, result)
    wrong = replace(result, cost=result.cost * factor)  # e.g. halved: verified before the fix
    assert not verify(cost_matrix(positions, slots, objective), wrong)
    assert not verify_points(positions, slots, wrong)


@pytest.mark.parametrize("objective", ["sum", "sum_squared"])
def test_a_wrong_claimed_cost_never_verifies_at_scale(objective):
    positions, slots, result = show_result(objective)
    assert verify_points(positions, slots, result)
    for factor in (0.5, 1 - 1e-6, 1 + 1e-6):
        assert not verify_points(positions, slots, replace(result, cost=result.cost * factor))


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(1, 12), extra=st.integers(0, 40), levels=st.integers(1, 6))
def test_n_slots_is_the_number_of_slots_also_with_priorities(seed, n, extra, levels):
    rng = np.random.default_rng(seed)
    m = n + extra
    positions, slots = rng.normal(0, 10, (n, 3)), rng.normal(0, 10, (m, 3))
    priority = rng.integers(0, levels, m).astype(float)
    assert assign(positions, slots, slot_priority=priority).n_slots == m  # slot_of.max() + 1 before the fix
    assert assign(positions, slots, slot_priority=-np.arange(m)).n_slots == m
    assert assign(slots, positions).n_slots == n  # spare drones


def test_n_slots_on_the_sparse_priority_path_and_in_the_certificate():
    rng = np.random.default_rng(6)
    n, m = SPARSE_MIN_DRONES, SPARSE_MIN_DRONES + 50
    positions, slots = rng.normal(0, 30, (n, 3)), rng.normal(0, 30, (m, 3))
    result = assign(positions, slots, slot_priority=-np.arange(m))  # the last 50 slots stay empty
    assert result.method == "sparse" and result.n_slots == m and result.slot_of.max() + 1 == n
    plain = assign(positions[:30], slots[:40])
    assert not verify(cost_matrix(positions[:30], slots[:40]), replace(plain, n_slots=39))


# --- 5. every iterative stage has a bound -------------------------------------------------------

def test_grow_and_certify_stops_at_its_bound_with_an_error_naming_it():
    from swarmshape.assignment import SolverLimitError
    from swarmshape.assignment.sparse.scale import grow_and_certify, round_bound

    size = 20
    costs = np.random.default_rng(7).random((size, size))
    identity = np.arange(size) * (size + 1)
    others = np.setdiff1d(np.arange(size * size), identity)

    def violators(col_of_row, u, v, tol, keep, round_index):  # a new pair every round: never certified
        key = others[round_index]
        return np.array([key // size]), np.array([key % size])

    with pytest.raises(SolverLimitError, match=rf"^sparse grow-and-certify: no end after {round_bound(size)} steps"):
        grow_and_certify(size, identity, None, lambda rows, cols: costs[rows, cols], violators)
    assert round_bound(size) < others.size  # the bound, not the graph, ended it


def _never_lower(strict_only):
    """A ``saturates_within`` that always succeeds without lowering the bound (strict tests only, if asked)."""
    real = bottleneck.saturates_within

    def fake(rows, columns, limit, col_of_row=None, strict=False):
        if strict_only and not strict:
            return real(rows, columns, limit, col_of_row, strict)
        return True, np.array(col_of_row, dtype=np.int64)

    return fake


@pytest.mark.parametrize("stage, strict_only", [("bottleneck bisection", False), ("bottleneck strict tests", True)])
def test_the_bottleneck_loops_stop_at_their_bounds_with_an_error_naming_them(stage, strict_only):
    from swarmshape.assignment import SolverLimitError

    rng = np.random.default_rng(0)  # the squared start's longest move (18.4 m) is above the bound 14.8 m
    rows, columns = rng.normal(0, 10, (30, 3)), rng.normal(0, 10, (30, 3)) + [5.0, 0.0, 0.0]
    runaway = limited(bottleneck.saturates_within, replacement=_never_lower(strict_only))
    with mock.patch.object(bottleneck, "saturates_within", runaway):
        with pytest.raises(SolverLimitError, match=rf"^{stage}: no end after \d+ steps"):
            bottleneck.solve_bottleneck_points(rows, columns)


def test_the_bounds_hold_for_every_normal_run():
    from swarmshape.assignment.sparse.bottleneck import bisection_bound, strict_bound

    assert bisection_bound(0.0, 0.0) >= 2 and bisection_bound(0.0, 1e308) < 2200  # float64's range
    assert bisection_bound(10.0, 20.0) == int(np.ceil(1 - np.log2(1e-7))) + 2
    assert strict_bound(96.0, 100.0, 0.5, 10**8) == 10 and strict_bound(0.0, 1.0, 0.0, 50) == 52


@pytest.mark.parametrize("seed", [0, 2])
def test_the_bottleneck_of_micrometre_clusters_ends_and_certifies(seed):
    """Three clusters a few µm wide: the certificate's distances (centred coordinates) and the
    graph's (raw) round differently across the threshold, so the same pairs were added and dropped
    every round until the loop's bound (SolverLimitError on a valid problem, review)."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-1, 1, (3, 3))
    positions = centres[rng.integers(0, 3, SPARSE_MIN_DRONES + 200)] + rng.normal(0, 1e-6, (SPARSE_MIN_DRONES + 200, 3))
    slots = centres[rng.integers(0, 3, SPARSE_MIN_DRONES + 200)] + rng.normal(0, 1e-6, (SPARSE_MIN_DRONES + 200, 3))
    result = assign(positions, slots, objective="bottleneck")
    assert verify_points(positions, slots, result)
