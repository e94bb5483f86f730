"""Rectangular problems and formation keeping on the sparse path: exact against scipy, certified."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment as scipy_lsa

import swarmshape.assignment.sparse.rectangular as rectangular
from swarmshape.assignment import SPARSE_MIN_DRONES, Objective, assign, cost_matrix, verify, verify_points
from swarmshape.assignment.sparse.keeping import LastNeighbours as _LastNeighbours, held_nearest
from swarmshape.model.formations import grid_formation, sphere_formation, v_formation


def rectangular_instances(n, m, rng):
    yield "uniform", rng.random((n, 3)) * 100, rng.random((m, 3)) * 100
    yield "cloud to far V", rng.normal(0, 200, (n, 3)), v_formation(m).offsets + [3000.0, 500.0, 0.0]
    grid = grid_formation(n, columns=max(1, int(np.sqrt(n))), spacing_m=2.5).offsets
    yield "ground grid to sky sphere", grid, sphere_formation(m, radius_m=30).offsets + [0, 0, 60.0]
    yield "ties", rng.integers(0, 4, (n, 3)).astype(float), rng.integers(0, 4, (m, 3)).astype(float)


@pytest.mark.parametrize("objective", [Objective.SUM, Objective.SUM_SQUARED])
@pytest.mark.parametrize("n, m", [(3, 5), (40, 41), (150, 260), (390, 400)])
def test_rectangular_solver_is_optimal_and_its_duals_certify_it(objective, n, m):
    rng = np.random.default_rng(n + m)
    for name, rows, columns in rectangular_instances(n, m, rng):
        cost = cost_matrix(rows, columns, objective)
        col_of_row, u, v, _, _ = rectangular.solve_rectangular(rows, columns, objective)
        assert np.unique(col_of_row).size == n, name
        assert cost[np.arange(n), col_of_row].sum() == pytest.approx(cost[scipy_lsa(cost)].sum(), rel=1e-12, abs=1e-9)
        scale = 1e-9 * max(1.0, np.abs(cost).max())
        assert (cost - u[:, None] - v[None, :]).min() >= -scale, name
        empty = np.ones(m, dtype=bool)
        empty[col_of_row] = False
        assert v.max() <= scale and np.abs(v[empty]).max() <= scale, name  # the rectangular LP's signs


def test_a_too_sparse_first_rectangular_graph_is_repaired(monkeypatch):
    monkeypatch.setattr(rectangular, "DUMMY_BAND", 1)
    rng = np.random.default_rng(4)
    rows, columns = rng.normal(0, 200, (200, 3)), v_formation(260).offsets + [2000.0, 0, 0]
    cost = cost_matrix(rows, columns, Objective.SUM)
    col_of_row, _, _, _, stats = rectangular.solve_rectangular(rows, columns, Objective.SUM, k=1)
    assert stats["rounds"] > 1 and stats["added"] > 0
    assert cost[np.arange(200), col_of_row].sum() == pytest.approx(cost[scipy_lsa(cost)].sum(), rel=1e-12)


@pytest.mark.parametrize("objective", ["sum", "sum_squared"])
@pytest.mark.parametrize("lost", [-30, 30])  # 30 spare drones / 30 empty slots
def test_assign_solves_rectangular_problems_sparse_cold_and_warm(objective, lost):
    rng = np.random.default_rng(7)
    n = SPARSE_MIN_DRONES + 200
    slots = sphere_formation(n, radius_m=60).offsets + [0, 0, 80.0]
    positions = grid_formation(n, columns=35, spacing_m=2.5).offsets
    if lost > 0:
        positions = positions[rng.permutation(n)[: n - lost]]
    else:
        slots = slots[: n + lost]
    cost = cost_matrix(positions, slots, objective)
    result = assign(positions, slots, objective=objective)
    assert result.method == "sparse"
    assert result.cost == pytest.approx(cost[scipy_lsa(cost)].sum(), rel=1e-12)
    assert (result.slot_of >= 0).sum() == min(positions.shape[0], slots.shape[0])
    assert verify(cost, result) and verify_points(positions, slots, result)
    # formation keeping: drones at their slots, the formation moves 0.5 m; then the drones fly on
    at_slots = positions.copy()
    assigned = result.slot_of >= 0
    at_slots[assigned] = slots[result.slot_of[assigned]] + rng.normal(0, 0.3, (assigned.sum(), 3))
    previous = assign(at_slots, slots, objective=objective)
    for step in range(3):
        at_slots, slots = at_slots + [0.5, 0, 0] + rng.normal(0, 0.05, at_slots.shape), slots + [0.5, 0, 0]
        warm = assign(at_slots, slots, objective=objective, warm_start=previous)
        moved_cost = cost_matrix(at_slots, slots, objective)
        assert warm.cost == pytest.approx(moved_cost[scipy_lsa(moved_cost)].sum(), rel=1e-12)
        assert verify_points(at_slots, slots, warm)
        previous = warm


def test_verify_points_rejects_a_rectangular_result_that_leaves_a_cheaper_slot_empty():
    rng = np.random.default_rng(8)
    slots = sphere_formation(1500, radius_m=60).offsets
    positions = slots[rng.permutation(1500)[:1400]] + rng.normal(0, 0.3, (1400, 3))
    result = assign(positions, slots, objective="sum_squared")
    assert result.method == "sparse" and verify_points(positions, slots, result)
    empty = np.setdiff1d(np.arange(1500), result.slot_of)
    moved = result.slot_of.copy()
    moved[0] = empty[0]  # still a valid matching, but not optimal, and its duals no longer fit
    from dataclasses import replace
    assert not verify_points(positions, slots, replace(result, slot_of=moved))
    labels = result.slot_duals.copy()
    labels[empty[0]] = -1.0  # an empty slot must keep label 0
    assert not verify_points(positions, slots, replace(result, slot_duals=labels))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), noise=st.floats(0.0, 3.0), shift=st.floats(0.0, 0.4))
def test_held_nearest_is_the_exact_nearest_slot(seed, noise, shift):
    """Neighbour lists of the held slot give the nearest slot exactly, also reused after the slots
    moved a little (reach lowered by twice the shift) and for drones far from their slot."""
    rng = np.random.default_rng(seed)
    slots = rng.random((300, 3)) * 40
    held = rng.permutation(300)[:250]
    points = slots[held] + rng.normal(0, noise, (250, 3))
    points[:5] += 30.0  # a few drones far from their slot: the tree answers those
    import swarmshape.assignment.sparse.keeping as keeping
    keeping.LAST_NEIGHBOURS = _LastNeighbours()
    held_nearest(points, slots, held, 3)  # caches the lists for these slots
    moved = slots + rng.uniform(-1, 1, slots.shape) * shift / np.sqrt(3)
    best, value = held_nearest(points, moved, held, 3)
    squared = ((points[:, None, :] - moved[None, :, :]) ** 2).sum(axis=2)
    assert np.allclose(value[:, 0], squared.min(axis=1), rtol=1e-12, atol=1e-9)
    assert np.allclose(squared[np.arange(250), best[:, 0]], squared.min(axis=1), rtol=1e-12, atol=1e-9)
    other = rng.random((300, 3)) * 40  # another formation of the same size: the lists are rebuilt
    best, value = held_nearest(points, other, held, 3)
    squared = ((points[:, None, :] - other[None, :, :]) ** 2).sum(axis=2)
    assert np.allclose(value[:, 0], squared.min(axis=1), rtol=1e-12, atol=1e-9)


# --- the bottleneck objective without a matrix ---------------------------------------------------

from dataclasses import replace  # noqa: E402

from swarmshape.assignment.sparse.bottleneck import saturates_within, solve_bottleneck_points  # noqa: E402


@pytest.mark.parametrize("n, m", [(4, 4), (60, 60), (50, 80), (300, 300)])
def test_matrix_free_bottleneck_equals_the_dense_one(n, m):
    rng = np.random.default_rng(10 * n + m)
    for name, rows, columns in rectangular_instances(n, m, rng):
        dense = assign(rows, columns, objective="bottleneck")  # below the switch: the dense path
        assert dense.method == "dense"
        col_of_row, u, v, longest, _ = solve_bottleneck_points(rows, columns)
        distance = cost_matrix(rows, columns, "sum")
        moved = distance[np.arange(n), col_of_row]
        assert np.unique(col_of_row).size == n, name
        assert longest == pytest.approx(dense.cost, rel=1e-12) and moved.max() == pytest.approx(dense.cost, rel=1e-12)
        assert moved.sum() == pytest.approx(dense.total_distance_m, rel=1e-12, abs=1e-9), name  # the tie-break
        allowed = distance <= longest * (1 + 1e-9)
        assert np.where(allowed, distance - u[:, None] - v[None, :], 0.0).min() >= -1e-9 * distance.max(), name


def test_saturates_within_is_hall_on_a_small_example():
    rows = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    columns = np.array([[0.0, 0.5, 0], [10.0, 0, 0]])
    assert not saturates_within(rows, columns, 5.0)[0]  # both rows only reach column 0
    ok, match = saturates_within(rows, columns, 10.0)
    assert ok and sorted(match.tolist()) == [0, 1]
    assert not saturates_within(rows, columns, 9.0, strict=True)[0]


@pytest.mark.parametrize("lost", [0, 40, -40])
def test_assign_bottleneck_at_scale_is_sparse_exact_and_verified(lost, monkeypatch):
    import swarmshape.assignment.api as api

    rng = np.random.default_rng(11)
    n = SPARSE_MIN_DRONES + 100
    grid = grid_formation(n, columns=33, spacing_m=2.5).offsets
    slots = sphere_formation(n, radius_m=50).offsets + [0, 0, 70.0]
    positions = grid[rng.permutation(n)[: n - lost]] if lost > 0 else grid
    slots = slots[: n + lost] if lost < 0 else slots
    result = assign(positions, slots, objective="bottleneck")
    assert result.method == "sparse"
    cost = cost_matrix(positions, slots, "bottleneck")
    assert verify(cost, result) and verify_points(positions, slots, result)
    with monkeypatch.context() as patch:  # the dense path on the same problem
        patch.setattr(api, "SPARSE_MIN_DRONES", 10**9)
        dense = assign(positions, slots, objective="bottleneck")
    assert dense.method == "dense" and result.cost == pytest.approx(dense.cost, rel=1e-12)
    assert result.total_distance_m == pytest.approx(dense.total_distance_m, rel=1e-12)  # the same tie-break
    # a matching whose longest move is not least is rejected, and so are wrong duals or a wrong cost
    assigned = np.nonzero(result.slot_of >= 0)[0]
    worse = result.slot_of.copy()
    i, j = assigned[0], assigned[1]
    worse[[i, j]] = worse[[j, i]]
    assert not verify_points(positions, slots, replace(result, slot_of=worse))
    assert not verify_points(positions, slots, replace(result, cost=result.cost * 0.999))
    labels = result.slot_duals.copy()
    labels[result.slot_of[assigned[5]]] += 1.0
    assert not verify_points(positions, slots, replace(result, slot_duals=labels))


# --- slot priorities on the sparse path ------------------------------------------------------------

@pytest.mark.parametrize("objective", ["sum", "sum_squared"])
@pytest.mark.parametrize("levels", [None, 3])  # distinct priorities (a square sub-problem) / tied levels
def test_priorities_at_scale_fill_the_important_slots_at_least_cost(objective, levels, monkeypatch):
    import swarmshape.assignment.api as api
    rng = np.random.default_rng(12)
    m, n = SPARSE_MIN_DRONES + 150, SPARSE_MIN_DRONES + 60
    slots = sphere_formation(m, radius_m=50).offsets
    positions = rng.normal(0, 30, (n, 3)) + [0, 0, 80.0]
    priority = -np.arange(m, dtype=float) if levels is None else rng.integers(0, levels, m).astype(float)
    result = assign(positions, slots, objective=objective, slot_priority=priority)
    assert result.method == "sparse" and np.unique(result.slot_of).size == n
    cutoff = np.sort(priority)[::-1][n - 1]
    assert set(np.nonzero(priority > cutoff)[0]) <= set(result.slot_of.tolist())  # every required slot filled
    assert (priority[result.slot_of] >= cutoff).all()  # no slot below the cut
    # the least cost among such matchings: scipy on the required slots plus the tied ones, where
    # tied slots may be left empty by zero-cost dummy rows
    columns = np.nonzero(priority >= cutoff)[0]
    cost = cost_matrix(positions, slots[columns], objective)
    dummies = np.where(priority[columns] == cutoff, 0.0, 1e12)[None, :].repeat(columns.size - n, axis=0)
    extended = np.vstack([cost, dummies])
    best = extended[scipy_lsa(extended)].sum()
    assert result.cost == pytest.approx(best, rel=1e-12)
    # warm start after a small move: the same optimum as a cold solve
    moved = positions + rng.normal(0, 0.2, positions.shape)
    warm = assign(moved, slots, objective=objective, slot_priority=priority, warm_start=result)
    monkeypatch.setattr(api, "SPARSE_MIN_DRONES", 10**9)
    dense = assign(moved, slots, objective=objective, slot_priority=priority)
    assert dense.method == "dense" and warm.cost == pytest.approx(dense.cost, rel=1e-12)


def test_a_bottleneck_at_its_lower_bound_takes_one_test_and_one_proof():
    """A take-off grid to a sphere shell: the drone whose nearest slot is farthest sets the
    bottleneck, so the test at the lower bound succeeds and only the strict test (the proof)
    follows (before it, the bisection converged on it from above in ~15 full tests)."""
    from swarmshape.assignment.dense import bottleneck_threshold

    n = 900
    rows = grid_formation(n, columns=30, spacing_m=2.5).offsets
    columns = sphere_formation(n, radius_m=36.0).offsets + [0.0, 0.0, 200.0]
    col_of_row, _, _, longest, stats = solve_bottleneck_points(rows, columns)
    distance = cost_matrix(rows, columns, "sum")
    assert stats["tests"] == 2
    assert longest == bottleneck_threshold(distance) == distance[np.arange(n), col_of_row].max()
