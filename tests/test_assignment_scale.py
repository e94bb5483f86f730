"""Sparse assignment at scale: optimal against the dense solver and scipy, certified over all pairs."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment as scipy_lsa

import swarmshape.assignment.sparse.scale as scale
from swarmshape.assignment import SPARSE_MIN_DRONES, Objective, assign, cost_matrix, verify, verify_points
from swarmshape.assignment.sparse import sparse_solve
from swarmshape.model.formations import grid_formation, sphere_formation, v_formation


def instances(n, rng):
    yield "uniform", rng.random((n, 3)) * 100, rng.random((n, 3)) * 100
    yield "cloud to far V", rng.normal(0, 200, (n, 3)), v_formation(n).offsets + [3000.0, 500.0, 0.0]
    grid = grid_formation(n, columns=max(1, int(np.sqrt(n))), spacing_m=2.5).offsets
    yield "ground grid to sky sphere", grid, sphere_formation(n, radius_m=30).offsets + [0, 0, 60.0]
    yield "duplicates and ties", np.repeat(rng.integers(0, 4, (n // 2 + 1, 3)), 2, axis=0)[:n].astype(float), \
        rng.integers(0, 4, (n, 3)).astype(float)


@pytest.mark.parametrize("objective", [Objective.SUM, Objective.SUM_SQUARED])
@pytest.mark.parametrize("n", [7, 60, 400])
def test_sparse_is_optimal_against_scipy_and_certified(objective, n):
    rng = np.random.default_rng(n)
    for name, positions, slots in instances(n, rng):
        cost = cost_matrix(positions, slots, objective)
        slot_of, drone_duals, slot_duals, _, stats = scale.solve_geometric(positions, slots, objective)
        best = cost[scipy_lsa(cost)].sum()
        assert np.unique(slot_of).size == n
        assert cost[np.arange(n), slot_of].sum() == pytest.approx(best, rel=1e-12, abs=1e-9), name
        reduced = cost - drone_duals[:, None] - slot_duals[None, :]
        assert reduced.min() >= -1e-9 * max(1.0, np.abs(cost).max()), name  # duals feasible on every pair


@pytest.mark.parametrize("objective", [Objective.SUM, Objective.SUM_SQUARED])
def test_a_too_sparse_first_graph_is_repaired_by_the_certificate(objective, monkeypatch):
    monkeypatch.setattr(scale, "NEIGHBOUR_PARTNERS", 0)
    rng = np.random.default_rng(5)
    positions, slots = rng.normal(0, 200, (300, 3)), v_formation(300).offsets + [2000.0, 0, 0]
    cost = cost_matrix(positions, slots, objective)
    slot_of, _, _, _, stats = scale.solve_geometric(positions, slots, objective, k=1)
    assert stats["rounds"] > 1 and stats["added"] > 0  # the first optimum on the candidates was not the true one
    assert cost[np.arange(300), slot_of].sum() == pytest.approx(cost[scipy_lsa(cost)].sum(), rel=1e-12)


def test_sparse_kuhn_munkres_on_arbitrary_graphs():
    rng = np.random.default_rng(0)
    for trial in range(200):
        n = int(rng.integers(1, 30))
        cost = rng.random((n, n)) if trial % 2 else rng.integers(0, 3, (n, n)).astype(float)
        mask = rng.random((n, n)) < 0.3
        mask[np.arange(n), rng.permutation(n)] = True  # a perfect matching exists
        rows, cols = np.nonzero(mask)
        col_of_row, v, u, _ = sparse_solve(n, rows, cols, cost[rows, cols])
        allowed = np.where(mask, cost, np.inf)
        assert allowed[np.arange(n), col_of_row].sum() == pytest.approx(allowed[scipy_lsa(allowed)].sum())
        assert (np.where(mask, cost - u[:, None] - v[None, :], 0.0) >= -1e-12).all()
    assert sparse_solve(2, np.array([0, 1]), np.array([0, 0]), np.array([1.0, 1.0])) is None  # no perfect matching


@pytest.mark.parametrize("objective", ["sum", "sum_squared"])
def test_assign_switches_to_sparse_and_matches_the_dense_path(objective):
    rng = np.random.default_rng(1)
    n = SPARSE_MIN_DRONES
    positions, slots = rng.normal(0, 300, (n, 3)), v_formation(n).offsets
    sparse = assign(positions, slots, objective=objective)
    dense = assign(positions[:-1], slots[:-1], objective=objective)  # one below the switch-over
    assert sparse.method == "sparse" and dense.method == "dense"
    cost = cost_matrix(positions, slots, objective)
    assert sparse.cost == pytest.approx(cost[scipy_lsa(cost)].sum(), rel=1e-12)
    assert verify(cost, sparse) and verify_points(positions, slots, sparse)
    # warm start after the formation moves 20 m and the drones up to 1 m: exact, few rows re-augmented
    moved_positions, moved_slots = positions + rng.uniform(-1, 1, (n, 3)) * 0.5, slots + [20.0, 0, 0]
    warm = assign(moved_positions, moved_slots, objective=objective, warm_start=sparse)
    moved_cost = cost_matrix(moved_positions, moved_slots, objective)
    assert warm.cost == pytest.approx(moved_cost[scipy_lsa(moved_cost)].sum(), rel=1e-12)
    assert verify_points(moved_positions, moved_slots, warm)


def test_verify_points_rejects_perturbations_at_16000_drones():
    rng = np.random.default_rng(2)
    slots = sphere_formation(16_000, radius_m=120).offsets
    positions = slots[rng.permutation(16_000)] + rng.normal(0, 0.5, (16_000, 3))
    result = assign(positions, slots, objective="sum_squared")
    assert result.method == "sparse" and verify_points(positions, slots, result)
    swapped = result.slot_of.copy()
    swapped[[10, 20]] = swapped[[20, 10]]
    assert not verify_points(positions, slots, replace(result, slot_of=swapped))
    duals = result.slot_duals.copy()
    duals[123] += 1e-3
    assert not verify_points(positions, slots, replace(result, slot_duals=duals))
    duplicated = result.slot_of.copy()
    duplicated[0] = duplicated[1]
    assert not verify_points(positions, slots, replace(result, slot_of=duplicated))


def test_verify_points_agrees_with_verify_on_small_problems():
    rng = np.random.default_rng(3)
    for objective in ("sum", "sum_squared", "bottleneck"):
        for n, m in ((6, 6), (5, 8), (8, 5)):
            positions, slots = rng.normal(0, 10, (n, 3)), rng.normal(0, 10, (m, 3))
            result = assign(positions, slots, objective=objective)
            assert verify_points(positions, slots, result) and verify(cost_matrix(positions, slots, objective), result)
            bad = replace(result, slot_duals=result.slot_duals + 0.5)
            assert not verify_points(positions, slots, bad)


def test_rank_pairs_are_perfect_matchings_when_square_and_injective_when_not():
    from swarmshape.assignment.sparse.candidates import extended_state, rank_pairs, seed_pairs

    rng = np.random.default_rng(2)
    for n, m in ((50, 50), (37, 90)):
        rows, cols = rank_pairs(rng.normal(size=(n, 3)), rng.normal(size=(m, 3)))
        for axis in range(3):
            r, c = rows[axis * n:(axis + 1) * n], cols[axis * n:(axis + 1) * n]
            assert sorted(r) == list(range(n)) and np.unique(c).size == n
    seed = rng.permutation(50)  # a square seed needs no dummy: its keys are i * n + seed_i
    assert (extended_state(seed, 50) == seed).all()
    assert (seed_pairs(np.empty(0, np.int64), seed, 50) == np.sort(np.arange(50) * 50 + seed)).all()
    completed = extended_state(np.array([4, 0, 2]), 6)  # rows 3.. (dummies) take the empty columns
    assert completed.tolist() == [4, 0, 2, 1, 3, 5]
