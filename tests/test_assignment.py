"""The matching engine: optimality vs brute force and scipy, warm starts, certificates, bad input."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.optimize import linear_sum_assignment as scipy_lsa

from swarmshape.assignment import (
    Objective,
    assign,
    cost_matrix,
    linear_sum_assignment,
    verify,
)


def brute_force(cost, reduce=np.sum):
    """Best objective over all row-saturating matchings of a small (n <= m) matrix, or None."""
    n, m = cost.shape
    best = None
    for columns in itertools.permutations(range(m), n):
        values = cost[np.arange(n), list(columns)]
        if np.isinf(values).any():
            continue
        total = reduce(values)
        best = total if best is None or total < best else best
    return best


def small_matrices(seed, count=300):
    rng = np.random.default_rng(seed)
    for k in range(count):
        n = int(rng.integers(1, 7))
        m = int(rng.integers(n, 8))
        kind = k % 4
        if kind == 0:
            cost = rng.random((n, m))
        elif kind == 1:  # many ties and zeros
            cost = rng.integers(0, 3, (n, m)).astype(float)
        elif kind == 2:  # forbidden pairs
            cost = rng.integers(0, 5, (n, m)).astype(float)
            cost[rng.random((n, m)) < 0.35] = np.inf
        else:  # geometric with duplicate positions
            points = rng.integers(0, 3, (n, 3)).astype(float)
            slots = rng.integers(0, 3, (m, 3)).astype(float)
            cost = cost_matrix(points, slots)
        yield cost


@pytest.mark.parametrize("seed", [0, 1])
def test_linear_sum_assignment_matches_brute_force(seed):
    for cost in small_matrices(seed):
        best = brute_force(cost)
        if best is None:
            with pytest.raises(ValueError, match="infeasible"):
                linear_sum_assignment(cost)
            continue
        rows, cols = linear_sum_assignment(cost)
        assert len(set(cols.tolist())) == len(cols) == cost.shape[0]
        assert cost[rows, cols].sum() == pytest.approx(best, abs=1e-12)
        # the transposed (tall) problem has the same optimum
        rows_t, cols_t = linear_sum_assignment(cost.T)
        assert np.all(np.diff(rows_t) > 0)
        assert cost.T[rows_t, cols_t].sum() == pytest.approx(best, abs=1e-12)


def v_slots(n):
    k = np.arange(n)
    layer, index = k % 3, k // 3
    side = np.where(index % 2 == 0, 1.0, -1.0)
    reach = (index // 2 + 1) * 100.0
    half_angle = np.deg2rad(30)
    return np.stack([-reach * np.cos(half_angle), side * reach * np.sin(half_angle), layer * 50.0], 1)


@pytest.mark.parametrize("n,m", [(30, 30), (120, 120), (300, 300), (50, 80), (80, 50)])
@pytest.mark.parametrize("kind", ["uniform", "integer", "euclidean", "squared"])
def test_agrees_with_scipy(n, m, kind):
    rng = np.random.default_rng(n * 7 + m)
    if kind == "uniform":
        cost = rng.random((n, m))
    elif kind == "integer":
        cost = rng.integers(0, 10, (n, m))
    else:
        positions = rng.normal(0, 200, (n, 3))
        slots = v_slots(m)
        cost = cost_matrix(positions, slots, "sum" if kind == "euclidean" else "sum_squared")
    rows, cols = linear_sum_assignment(cost)
    ref_rows, ref_cols = scipy_lsa(cost)
    assert rows.size == cols.size == min(n, m) and np.all(np.diff(rows) > 0)
    assert np.unique(cols).size == cols.size
    assert np.asarray(cost)[rows, cols].sum() == pytest.approx(np.asarray(cost)[ref_rows, ref_cols].sum(), rel=1e-12)


def test_maximize_and_input_types_like_scipy():
    cost = np.array([[4, 1, 3], [2, 0, 5], [3, 2, 2]])
    for matrix in (cost, cost.astype(np.int32), cost.astype(float), cost > 2, cost.tolist()):
        for maximize in (False, True):
            rows, cols = linear_sum_assignment(matrix, maximize=maximize)
            ref_rows, ref_cols = scipy_lsa(matrix, maximize=maximize)
            m = np.asarray(matrix, dtype=float)
            assert m[rows, cols].sum() == m[ref_rows, ref_cols].sum()
    # -inf is a forbidden pair when maximising
    rows, cols = linear_sum_assignment([[-np.inf, 1], [1, 2]], maximize=True)
    assert cols.tolist() == [1, 0]


@pytest.mark.parametrize("shape", [(0, 0), (0, 3), (3, 0)])
def test_empty_matrices(shape):
    rows, cols = linear_sum_assignment(np.zeros(shape))
    assert rows.size == cols.size == 0 and rows.dtype == np.int64


@pytest.mark.parametrize("matrix,maximize,error,message", [
    ([[np.nan, 1], [1, 2]], False, ValueError, r"NaN at \(0, 0\)"),
    ([[1, -np.inf], [1, 2]], False, ValueError, r"-inf at \(0, 1\)"),
    ([[1, 2], [np.inf, 2]], True, ValueError, r"\+inf at \(1, 0\)"),
    ([[np.inf, np.inf], [1, 2]], False, ValueError, "infeasible"),
    (np.zeros((2, 2, 2)), False, ValueError, "2-D"),
    (np.zeros(3), False, ValueError, "2-D"),
    (np.array([["a", "b"]]), False, TypeError, "numeric"),
    (np.array([[1j, 2]]), False, TypeError, "numeric"),
])
def test_bad_input_same_exception_type_as_scipy(matrix, maximize, error, message):
    with pytest.raises(error, match=message):
        linear_sum_assignment(matrix, maximize=maximize)
    with pytest.raises(error):
        scipy_lsa(matrix, maximize=maximize)


@pytest.mark.parametrize("matrix,maximize,message", [
    (np.array([[-1.0, -0.2], [0.8, -0.1]]) * 1e308, False, r"-1e\+308 at \(0, 0\); finite entries must be within"),
    ([[1, 2], [3, -2e307]], True, r"-2e\+307 at \(1, 1\)"),
])
def test_costs_that_could_overflow_the_labels_are_refused(matrix, maximize, message):
    # (scipy accepts these; our labels overflowed and the first gave the wrong matching, [1, 0])
    with pytest.raises(ValueError, match=message):
        linear_sum_assignment(matrix, maximize=maximize)
    rows, cols = linear_sum_assignment(np.array([[-1.0, -0.2], [0.8, -0.1]]) * 1e306)
    assert cols.tolist() == [0, 1]


@settings(max_examples=150, deadline=None)
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=6),
                  elements=st.floats(-1e6, 1e6, allow_nan=False)))
def test_property_optimal_like_scipy(cost):
    rows, cols = linear_sum_assignment(cost)
    ref_rows, ref_cols = scipy_lsa(cost)
    scale = max(1.0, np.abs(cost).max())
    assert cost[rows, cols].sum() == pytest.approx(cost[ref_rows, ref_cols].sum(), abs=1e-9 * scale)
    assert len(set(cols.tolist())) == cols.size == min(cost.shape)


def random_scene(rng, n, m, spread=2.0):
    return rng.integers(0, 4, (n, 3)) * spread, rng.integers(0, 4, (m, 3)) * spread


@pytest.mark.parametrize("objective", list(Objective))
def test_assign_objectives_match_brute_force(objective):
    rng = np.random.default_rng(3)
    reduce = np.max if objective is Objective.BOTTLENECK else np.sum
    for _ in range(150):
        n, m = int(rng.integers(1, 7)), int(rng.integers(1, 7))
        positions, slots = random_scene(rng, n, m)
        cost = cost_matrix(positions, slots, objective)
        result = assign(positions, slots, objective=objective)
        small = cost if n <= m else cost.T
        assert result.cost == pytest.approx(brute_force(small, reduce), abs=1e-9)
        assert (result.slot_of >= 0).sum() == min(n, m)
        assert verify(cost, result)
        if objective is Objective.BOTTLENECK:
            # among matchings within the bottleneck, the total distance is minimal
            within = np.where(small <= result.cost + 1e-12, small, np.inf)
            assert result.total_distance_m == pytest.approx(brute_force(within), abs=1e-9)


def test_forbidden_pairs_respected_and_infeasible_reported():
    rng = np.random.default_rng(4)
    for _ in range(100):
        positions, slots = random_scene(rng, 5, 5)
        forbidden = rng.random((5, 5)) < 0.4
        cost = cost_matrix(positions, slots)
        cost[forbidden] = np.inf
        best = brute_force(cost)
        if best is None:
            with pytest.raises(ValueError, match="forbidden"):
                assign(positions, slots, forbidden=forbidden)
            continue
        result = assign(positions, slots, forbidden=forbidden)
        assert not forbidden[np.arange(5), result.slot_of].any()
        assert result.cost == pytest.approx(best)
        assert verify(cost, result)


def test_slot_priority_fills_most_important_slots_first():
    rng = np.random.default_rng(5)
    for _ in range(60):
        n, m = 3, 6
        positions, slots = random_scene(rng, n, m, spread=5.0)
        priority = rng.integers(0, 3, m).astype(float)
        result = assign(positions, slots, slot_priority=priority)
        filled = result.slot_of
        cutoff = np.sort(priority)[::-1][n - 1]
        assert set(np.nonzero(priority > cutoff)[0]) <= set(filled.tolist())
        assert (priority[filled] >= cutoff).all()
        # optimal among matchings that use exactly the allowed slots
        cost = cost_matrix(positions, slots)
        allowed = np.where((priority >= cutoff)[None, :], cost, np.inf)
        best = None
        for columns in itertools.permutations(range(m), n):
            if set(np.nonzero(priority > cutoff)[0]) <= set(columns):
                total = allowed[np.arange(n), list(columns)].sum()
                best = total if best is None or total < best else best
        assert result.cost == pytest.approx(best)


def test_paper_transform_is_worse_on_a_known_instance():
    positions = [[4.0, -8.0, 7.0], [2.0, 2.0, -5.0]]
    slots = [[8.0, -3.0, -3.0], [-8.0, 10.0, -9.0]]
    exact = assign(positions, slots)
    paper = assign(positions, slots, transform="paper")
    assert exact.slot_of.tolist() == [0, 1]
    assert paper.slot_of.tolist() == [1, 0]
    assert exact.cost == pytest.approx(25.2907, abs=1e-4)
    assert paper.cost == pytest.approx(34.9695, abs=1e-4)
    assert verify(cost_matrix(positions, slots), paper)  # optimal for *its own* objective


def test_verify_rejects_a_suboptimal_or_broken_assignment():
    rng = np.random.default_rng(6)
    positions, slots = rng.normal(0, 10, (8, 3)), rng.normal(0, 10, (8, 3))
    cost = cost_matrix(positions, slots)
    result = assign(positions, slots)
    assert verify(cost, result)
    from dataclasses import replace
    swapped = result.slot_of.copy()
    swapped[[0, 1]] = swapped[[1, 0]]
    assert not verify(cost, replace(result, slot_of=swapped))
    duplicated = result.slot_of.copy()
    duplicated[0] = duplicated[1]
    assert not verify(cost, replace(result, slot_of=duplicated))
    assert not verify(cost, replace(result, slot_duals=result.slot_duals + 1.0))


@pytest.mark.parametrize("n,m", [(40, 40), (40, 55), (55, 40), (200, 200)])
@pytest.mark.parametrize("objective", [Objective.SUM, Objective.SUM_SQUARED])
def test_warm_start_equals_cold_on_moving_swarm(n, m, objective):
    rng = np.random.default_rng(n + m)
    positions, slots = rng.normal(0, 50, (n, 3)), v_slots(m) * 0.3
    previous = assign(positions, slots, objective=objective)
    for step in range(15):
        slots = slots + np.array([2.0, 1.0, 0.0])
        positions = positions + rng.uniform(-1, 1, (n, 3)) * (3.0 if step % 5 else 40.0)
        warm = assign(positions, slots, objective=objective, warm_start=previous)
        cold = assign(positions, slots, objective=objective)
        assert warm.cost == pytest.approx(cold.cost, rel=1e-10)
        assert verify(cost_matrix(positions, slots, objective), warm)
        previous = warm
    assert previous.n_reaugmented < min(n, m)  # small moves: most pairs stay tight


@pytest.mark.parametrize("kwargs,message", [
    (dict(positions=np.zeros((3, 2)), slots=np.zeros((3, 3))), r"positions: expected shape \(K, 3\)"),
    (dict(positions=np.zeros((0, 3)), slots=np.zeros((3, 3))), "positions: is empty"),
    (dict(positions=[[0, 0, 0], [0, np.nan, 0]], slots=np.zeros((2, 3))), "positions: drone 1"),
    (dict(positions=np.zeros((2, 3)), slots=[[0, 0, np.inf], [0, 0, 0]]), "slots: slot 0"),
    (dict(positions=[[0, 0, 0], [1e200, 0, 0]], slots=np.zeros((2, 3))), r"positions: drone 1 has a coordinate beyond"),
    (dict(positions=np.zeros((2, 3)), slots=[[0, 0, 0], [0, -2e12, 0]]), r"slots: slot 1 has a coordinate beyond"),
    (dict(positions=np.zeros((2, 3)), slots=np.zeros((2, 3)), objective="fastest"), "objective: unknown"),
    (dict(positions=np.zeros((2, 3)), slots=np.zeros((2, 3)), transform="magic"), "transform: unknown"),
    (dict(positions=np.zeros((2, 3)), slots=np.zeros((2, 3)), objective="bottleneck", transform="paper"),
     "transform: 'paper' applies"),
    (dict(positions=np.zeros((2, 3)), slots=np.zeros((2, 3)), forbidden=np.zeros((2, 2))), "forbidden: expected"),
    (dict(positions=np.zeros((2, 3)), slots=np.zeros((3, 3)), slot_priority=[1, 2]), "slot_priority: expected"),
])
def test_assign_bad_input_one_line_errors(kwargs, message):
    with pytest.raises(ValueError, match=message) as info:
        assign(**kwargs)
    assert "\n" not in str(info.value)


def test_warm_start_shape_mismatch_is_an_error():
    previous = assign(np.zeros((3, 3)), np.eye(3))
    with pytest.raises(ValueError, match="warm_start: was made for 3 drones"):
        assign(np.zeros((4, 3)), np.zeros((4, 3)), warm_start=previous)


def _relabelled_as_bottleneck(result):
    from dataclasses import replace
    return replace(result, objective=Objective.BOTTLENECK, cost=result.max_distance_m)


def test_verify_bottleneck_certifies_the_min_max_itself():
    rng = np.random.default_rng(11)
    rejected = 0
    for _ in range(40):
        positions, slots = rng.normal(0, 20, (9, 3)), rng.normal(0, 20, (9, 3))
        cost = cost_matrix(positions, slots, "bottleneck")
        best = assign(positions, slots, objective="bottleneck")
        assert verify(cost, best)
        min_sum = assign(positions, slots)
        fake = _relabelled_as_bottleneck(min_sum)
        if min_sum.max_distance_m > best.cost + 1e-9:
            # the min-sum matching's duals satisfy the tie-break check below its own longest move;
            # only the min-max certificate can tell that a shorter longest move exists
            assert not verify(cost, fake)
            rejected += 1
        else:
            assert verify(cost, fake) == (min_sum.total_distance_m <= best.total_distance_m + 1e-9)
    assert rejected >= 10
    from dataclasses import replace
    assert not verify(cost, replace(best, cost=best.cost - 1.0))  # claims a bottleneck it does not have


@pytest.mark.parametrize("bad", [9, 100, -2])
def test_verify_returns_false_for_out_of_range_slot(bad):
    from dataclasses import replace
    rng = np.random.default_rng(12)
    positions, slots = rng.normal(0, 10, (9, 3)), rng.normal(0, 10, (9, 3))
    for objective in Objective:
        result = assign(positions, slots, objective=objective)
        slot_of = result.slot_of.copy()
        slot_of[3] = bad
        assert verify(cost_matrix(positions, slots, objective), replace(result, slot_of=slot_of)) is False


@pytest.mark.parametrize("shape", [(8, 8), (1, 1), (2, 2), (30, 30), (5, 9), (9, 5)])
@pytest.mark.parametrize("value", [0.0, 1.0, 7.5])
def test_ties_give_the_identity_like_scipy(shape, value):
    cost = np.full(shape, value)
    rows, cols = linear_sum_assignment(cost)
    scipy_rows, scipy_cols = scipy_lsa(cost)
    np.testing.assert_array_equal(rows, scipy_rows)
    np.testing.assert_array_equal(cols, scipy_cols)
    np.testing.assert_array_equal(cols, np.arange(min(shape)))


def test_drones_sitting_equally_well_keep_their_slots():
    # every drone at the centre of a ring of slots: all costs equal, nobody should swap
    slots = np.column_stack([np.cos(np.linspace(0, 2 * np.pi, 12, endpoint=False)),
                             np.sin(np.linspace(0, 2 * np.pi, 12, endpoint=False)), np.zeros(12)])
    result = assign(np.zeros((12, 3)), slots)
    np.testing.assert_array_equal(result.slot_of, np.arange(12))


def test_objective_and_transform_parse_config_strings_and_name_the_setting_when_wrong():
    from swarmshape.assignment import Transform

    assert Objective.parse("SUM_SQUARED") is Objective.SUM_SQUARED and Objective.parse(Objective.SUM) is Objective.SUM
    assert Transform.parse("Paper") is Transform.PAPER
    with pytest.raises(ValueError, match=r"^objective: unknown value 'max'; expected one of 'sum', 'sum_squared', "
                                         r"'bottleneck'$"):
        Objective.parse("max")
    with pytest.raises(ValueError, match=r"^transform: unknown value 3; expected one of 'exact', 'paper'$"):
        Transform.parse(3)


def test_centred_terms_split_the_squared_distances_the_dense_and_sparse_paths_solve():
    from swarmshape.assignment.costs import centred_terms

    rng = np.random.default_rng(5)
    positions, slots = rng.normal(0, 50, (30, 3)), rng.normal(0, 50, (40, 3)) + [400.0, 0.0, 90.0]
    p_c, s_c, row, col = centred_terms(positions, slots)
    kernel = -2.0 * (p_c @ s_c.T)
    np.testing.assert_allclose(kernel + row[:, None] + col[None, :], cost_matrix(positions, slots, "sum_squared"),
                               rtol=1e-10, atol=1e-6)
    moved_p, moved_s, _, _ = centred_terms(positions + [20.0, -3.0, 1.0], slots + [7.0, 7.0, 7.0])
    np.testing.assert_allclose(-2.0 * (moved_p @ moved_s.T), kernel, rtol=1e-9, atol=1e-6)  # translation-free


def test_validate_points_is_exported_by_the_package_and_names_the_bad_point():
    import swarmshape.assignment as assignment
    from swarmshape.assignment.api import validate_points

    assert assignment.validate_points is validate_points and "validate_points" in assignment.__all__
    assert validate_points([[1, 2, 3]], "slots", "slot").dtype == np.float64
    with pytest.raises(ValueError, match=r"^positions: drone 1 has a non-finite coordinate"):
        validate_points([[0.0, 0, 0], [np.nan, 0, 0]], "positions", "drone")


@pytest.mark.parametrize("parallel", [False, True])
def test_cost_matrices_are_the_same_bits_on_one_thread_and_on_many(monkeypatch, parallel):
    from swarmshape.assignment import costs
    monkeypatch.setattr(costs, "PARALLEL_MIN_PAIRS", 0 if parallel else 1 << 60)
    rng = np.random.default_rng(5)
    positions, slots = rng.normal(0, 300, (37, 3)), rng.normal(0, 3000, (41, 3))
    positions[3] = slots[7]  # coincident: exactly 0
    d = slots[None, :, :] - positions[:, None, :]
    squared = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]
    assert np.array_equal(cost_matrix(positions, slots, "sum_squared"), squared)
    assert np.array_equal(cost_matrix(positions, slots, "sum"), np.sqrt(squared))
    assert cost_matrix(positions, slots, "sum")[3, 7] == 0.0
    assert cost_matrix(np.zeros((0, 3)), slots).shape == (0, 41)


@pytest.mark.parametrize("parallel", [False, True])
@pytest.mark.parametrize("forbidden_share", [0.0, 0.15])
def test_warm_repair_on_one_thread_and_on_many_is_exact(monkeypatch, parallel, forbidden_share):
    from swarmshape.assignment.dense import km
    monkeypatch.setattr(km, "PARALLEL_MIN_ENTRIES", 0 if parallel else 1 << 60)
    rng = np.random.default_rng(11)
    n = 70
    cost = rng.random((n, n))
    col_of_row, _, v = km.solve_cold(cost)
    moved = cost + rng.uniform(0.0, 0.05, (n, n))
    if forbidden_share:
        moved[rng.random((n, n)) < forbidden_share] = np.inf
        moved[0, col_of_row[0]] = np.inf  # a held pair that became forbidden must be released
    match, u, v, reaugmented = km.solve_warm(moved, col_of_row, v)
    rows, cols = scipy_lsa(moved)
    assert moved[np.arange(n), match].sum() == pytest.approx(moved[rows, cols].sum(), rel=1e-12)
    assert np.unique(match).size == n and 0 < reaugmented < n
    finite = np.isfinite(moved)
    reduced = moved - u[:, None] - v[None, :]
    assert reduced[finite].min() >= -1e-12  # dual feasible over every allowed pair
    assert np.abs(reduced[np.arange(n), match]).max() <= 1e-12  # tight on the matching
