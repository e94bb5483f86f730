"""Warm formation keeping for every objective: exact against scipy / the dense solver, certified."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment as scipy_lsa

import swarmshape.assignment.api as api
import swarmshape.assignment.sparse.keeping as keeping
import swarmshape.assignment.sparse.rectangular as rectangular
import swarmshape.assignment.sparse.scale as scale
from swarmshape.assignment import Objective, assign, cost_matrix, verify_points
from swarmshape.assignment.sparse.bottleneck_warm import solve_bottleneck_warm, threshold_graph
from swarmshape.assignment.sparse import sparse_solve
from swarmshape.assignment.sparse.candidates import pair_kernel, pair_lengths, row_keys, unique_sorted
from swarmshape.model.formations import sphere_formation

SUMS = [Objective.SUM, Objective.SUM_SQUARED]


def kept_formation(n, seed, noise_m, displaced, spacing_m=4.0):
    """Slots of a sphere shell ~``spacing_m`` apart, drones near them (``noise_m`` per axis) and a
    share ``displaced`` of them moved ~2 spacings away (they then do not hold their nearest slot)."""
    rng = np.random.default_rng(seed)
    slots = sphere_formation(n, radius_m=spacing_m * np.sqrt(n / (4 * np.pi))).offsets + [0.0, 0.0, 100.0]
    positions = slots[rng.permutation(n)] + rng.normal(0.0, noise_m, (n, 3))
    moved = rng.random(n) < displaced
    positions[moved] += rng.normal(0.0, 2.0 * spacing_m, (int(moved.sum()), 3))
    return rng, positions, slots


def step(rng, positions, slots, shift_m=2.5, jitter_m=0.05):
    """One control step: the formation translates by ``shift_m`` along x, the drones follow with jitter."""
    move = np.array([shift_m, 0.0, 0.0])
    return positions + move + rng.normal(0.0, jitter_m, positions.shape), slots + move


def optimum(positions, slots, objective):
    cost = cost_matrix(positions, slots, objective)
    return float(cost[scipy_lsa(cost)].sum()), cost


def assert_dual_feasible(cost, slot_of, u, v):
    scale_ = 1e-9 * max(1.0, np.abs(cost).max())
    assert (cost - u[:, None] - v[None, :]).min() >= -scale_
    assert np.abs(cost[np.arange(slot_of.size), slot_of] - u - v[slot_of]).max() <= scale_


@pytest.mark.parametrize("objective", SUMS)
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), noise=st.floats(0.0, 1.5), displaced=st.floats(0.0, 0.06),
       jitter=st.floats(0.0, 0.8))
def test_warm_keeping_is_optimal_and_its_duals_hold_on_every_pair(objective, seed, noise, displaced, jitter):
    rng, positions, slots = kept_formation(300, seed, noise, displaced)
    col, _, _, solver_v, _ = scale.solve_geometric(positions, slots, objective)
    positions, slots = step(rng, positions, slots, jitter_m=jitter)
    col, u, v, _, _ = scale.solve_geometric(positions, slots, objective, warm=(col, solver_v))
    best, cost = optimum(positions, slots, objective)
    assert np.unique(col).size == col.size
    assert cost[np.arange(col.size), col].sum() == pytest.approx(best, rel=1e-12, abs=1e-9)
    assert_dual_feasible(cost, col, u, v)


@pytest.mark.parametrize("objective", SUMS)
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), noise=st.floats(0.0, 1.5), lost=st.integers(1, 40),
       jitter=st.floats(0.0, 0.8))
def test_warm_keeping_with_lost_drones_is_optimal(objective, seed, noise, lost, jitter):
    """Fewer drones than slots (the rectangular solver, dummy rows on the empty slots)."""
    rng, positions, slots = kept_formation(300, seed, noise, 0.02)
    positions = positions[np.sort(rng.permutation(300)[: 300 - lost])]
    col, _, _, state, _ = rectangular.solve_rectangular(positions, slots, objective)
    positions, slots = step(rng, positions, slots, jitter_m=jitter)
    col, u, v, _, _ = rectangular.solve_rectangular(positions, slots, objective, warm=state)
    best, cost = optimum(positions, slots, objective)
    assert np.unique(col).size == col.size
    assert cost[np.arange(col.size), col].sum() == pytest.approx(best, rel=1e-12, abs=1e-9)
    scale_ = 1e-9 * max(1.0, np.abs(cost).max())
    assert (cost - u[:, None] - v[None, :]).min() >= -scale_ and v.max() <= scale_


@pytest.mark.parametrize("objective", SUMS)
def test_the_keeping_certificate_adds_the_pairs_the_first_graph_misses(objective, monkeypatch):
    """With one candidate per drone (its nearest slot) the first graph misses optimal pairs: the
    certificate (the rows' nearest-slot bounds, the held slots' neighbour lists and the bounded
    scans) must find them, on the natural-label path."""
    monkeypatch.setattr(scale, "WARM_SQUARED_CANDIDATES", 1)
    starts = []
    real = scale.natural_start
    monkeypatch.setattr(scale, "natural_start", lambda *a, **k: starts.append(real(*a, **k)) or starts[-1])
    rng, positions, slots = kept_formation(400, 1, 0.6, 0.02)
    col, _, _, solver_v, _ = scale.solve_geometric(positions, slots, objective)
    positions, slots = step(rng, positions, slots, jitter_m=0.4)
    col, u, v, _, stats = scale.solve_geometric(positions, slots, objective, warm=(col, solver_v))
    assert starts and starts[-1] is not None  # the natural labels were used
    assert stats["added"] > 0 and stats["rounds"] > 1
    best, cost = optimum(positions, slots, objective)
    assert cost[np.arange(col.size), col].sum() == pytest.approx(best, rel=1e-12, abs=1e-9)
    assert_dual_feasible(cost, col, u, v)


@pytest.mark.parametrize("squared", [False, True])
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), spread=st.floats(0.0, 3.0), lowered=st.booleans(), far=st.floats(0.0, 0.2))
def test_the_keeping_certificate_finds_every_violated_row(squared, seed, spread, lowered, far):
    """For any labels, each pair it reports is violated and every row with a violated pair over
    all slots is reported (brute force over the full matrix)."""
    rng = np.random.default_rng(seed)
    n = 200
    slots = rng.random((n, 3)) * 30.0
    slots -= slots.mean(axis=0)
    held = rng.permutation(n)
    points = slots[held] + rng.normal(0.0, 1.0, (n, 3))
    points[rng.random(n) < far] += 15.0  # drones far from their held slot: the lists' bound fails there
    full = ((points[:, None, :] - slots[None, :, :]) ** 2).sum(axis=2)
    full = full if squared else np.sqrt(full)
    bound = full.min(axis=1)
    v = -rng.random(n) * spread if lowered else rng.normal(0.0, spread, n)  # lowered: the bound applies
    u = (full[np.arange(n), held] - v[held]) + rng.normal(0.0, 0.3 * spread + 1e-3, n)
    certificate = scale.KeepingCertificate(points, slots, bound, squared)
    keeping.LAST_NEIGHBOURS = keeping.LastNeighbours()
    rows, cols = certificate.violators(held, u, v, 1e-9, 4, None)
    reduced = full - u[:, None] - v[None, :]
    assert (reduced[rows, cols] < -1e-9).all()
    assert set(np.nonzero((reduced < -1e-9).any(axis=1))[0]) == set(rows.tolist())


@pytest.mark.parametrize("objective", ["sum", "sum_squared", "bottleneck"])
def test_assign_keeps_a_formation_warm_and_certified_at_1200_drones(objective):
    """Through ``assign`` on the sparse path, several control steps, each verified over all pairs
    and equal to the dense solver's optimum."""
    rng, positions, slots = kept_formation(1200, 5, 0.5, 0.0)
    previous = assign(positions, slots, objective=objective)
    for _ in range(3):
        positions, slots = step(rng, positions, slots)
        result = assign(positions, slots, objective=objective, warm_start=previous)
        assert result.method == "sparse" and verify_points(positions, slots, result)
        previous = result
    cost = cost_matrix(positions, slots, objective)
    if objective == "bottleneck":
        dense = assign(positions, slots, objective=objective, forbidden=np.zeros(cost.shape, dtype=bool))
        assert result.max_distance_m == pytest.approx(dense.max_distance_m, rel=1e-12)
        assert result.total_distance_m == pytest.approx(dense.total_distance_m, rel=1e-9)
    else:
        assert result.cost == pytest.approx(cost[scipy_lsa(cost)].sum(), rel=1e-12)


def dense_bottleneck(positions, slots):
    """The dense path's bottleneck result (a forbidden mask of no pairs keeps ``assign`` dense)."""
    return assign(positions, slots, objective="bottleneck", forbidden=np.zeros((len(positions), len(slots)), bool))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), noise=st.floats(0.0, 1.5), displaced=st.floats(0.0, 0.1),
       jitter=st.floats(0.0, 1.5))
def test_warm_bottleneck_equals_the_dense_one(seed, noise, displaced, jitter):
    rng, positions, slots = kept_formation(250, seed, noise, displaced)
    previous = dense_bottleneck(positions, slots)
    positions, slots = step(rng, positions, slots, jitter_m=jitter)
    solved = solve_bottleneck_warm(positions, slots, (previous.slot_of, previous.slot_duals))
    dense = dense_bottleneck(positions, slots)
    if solved is None:  # drones too far from their previous slots: the caller solves cold
        assert displaced > 0 or jitter > 0.5
        return
    col, u, v, bottleneck, _ = solved
    moved = pair_lengths(np.arange(col.size), col, positions, slots)
    assert np.unique(col).size == col.size
    assert moved.max() == pytest.approx(dense.max_distance_m, rel=1e-12) and bottleneck == pytest.approx(moved.max())
    assert moved.sum() == pytest.approx(dense.total_distance_m, rel=1e-9)
    cost = cost_matrix(positions, slots, "sum")
    allowed = np.where(cost <= bottleneck * (1 + 1e-9), cost, np.inf)
    assert (allowed - u[:, None] - v[None, :]).min() >= -1e-9 * max(1.0, bottleneck)


def test_a_warm_bottleneck_that_must_improve_the_held_matching():
    """Two drones swap places: the held matching's longest move is far above the optimum, which the
    search over the threshold graph must find (and the tie-break certify)."""
    rng, positions, slots = kept_formation(300, 11, 0.3, 0.0)
    previous = dense_bottleneck(positions, slots)
    apart = np.linalg.norm(positions - positions[0], axis=1)
    i, j = 0, int(np.argmax((apart > 5.0) & (apart < 8.0)))  # two spacings apart
    positions[[i, j]] = positions[[j, i]]  # far from their held slots, each on the other's
    col, u, v, bottleneck, stats = solve_bottleneck_warm(positions, slots, (previous.slot_of, previous.slot_duals))
    dense = dense_bottleneck(positions, slots)
    assert stats["tests"] > 0 and bottleneck == pytest.approx(dense.max_distance_m, rel=1e-12)
    assert bottleneck < np.linalg.norm(positions[i] - slots[previous.slot_of[i]])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), limit=st.floats(0.5, 12.0), far=st.floats(0.0, 0.3))
def test_the_threshold_graph_lists_every_pair_within_its_limit(seed, limit, far):
    rng = np.random.default_rng(seed)
    n = 150
    slots = rng.random((n, 3)) * 25.0
    slots -= slots.mean(axis=0)
    held = rng.permutation(n)
    points = slots[held] + rng.normal(0.0, 0.5, (n, 3))
    points[rng.random(n) < far] += rng.normal(0.0, 5.0, 3)
    distance = np.sqrt(((points[:, None, :] - slots[None, :, :]) ** 2).sum(axis=2))
    limit = max(limit, float(distance[np.arange(n), held].max()))  # the held matching lies within it
    keeping.LAST_NEIGHBOURS = keeping.LastNeighbours()
    graph = threshold_graph(points, slots, held, limit)
    if graph is None:  # more than GRAPH_EDGES_PER_ROW pairs per row
        assert (distance <= limit).sum() > 64 * n * 0.5
        return
    indptr, indices, lengths = graph
    rows = np.repeat(np.arange(n), np.diff(indptr))
    listed = set(zip(rows.tolist(), indices.tolist()))
    assert set(zip(*np.nonzero(distance <= limit * (1 - 1e-12)))) <= listed  # float64 rounding at the limit
    assert listed <= set(zip(*np.nonzero(distance <= limit * (1 + 1e-12))))
    assert np.allclose(lengths, distance[rows, indices], rtol=1e-14)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 60), k=st.integers(1, 5))
def test_row_keys_are_the_sorted_distinct_keys(seed, n, k):
    rng = np.random.default_rng(seed)
    first = rng.integers(-1, n, n)
    extra = rng.integers(-1, n, (n, k))
    keys = np.concatenate([np.arange(n) * n + first, np.repeat(np.arange(n), k) * n + extra.reshape(-1)])
    valid = np.concatenate([first >= 0, extra.reshape(-1) >= 0])
    assert np.array_equal(row_keys(n, first, extra), unique_sorted(keys[valid]))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale_m=st.floats(1e-3, 1e6))
def test_pair_costs_are_bit_identical_to_the_einsum_they_replace(seed, scale_m):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(0, scale_m, (50, 3)), rng.normal(0, scale_m, (60, 3))
    rows, cols = rng.integers(0, 50, 500), rng.integers(0, 60, 500)
    gap = a[rows] - b[cols]
    assert np.array_equal(pair_lengths(rows, cols, a, b), np.sqrt(np.einsum("ij,ij->i", gap, gap)))
    assert np.array_equal(pair_kernel(rows, cols, a, b), -2.0 * np.einsum("ij,ij->i", a[rows], b[cols]))


def test_far_drones_fall_back_to_the_previous_labels(monkeypatch):
    """Assembly (few drones hold their nearest slot): no natural start, the result still exact."""
    rng = np.random.default_rng(2)
    positions, slots = rng.normal(0, 50, (300, 3)), sphere_formation(300, radius_m=40).offsets + [0, 0, 300.0]
    col, _, _, solver_v, _ = scale.solve_geometric(positions, slots, Objective.SUM)
    positions = positions + rng.normal(0, 5.0, positions.shape) + [0, 0, 20.0]
    starts = []
    real = scale.natural_start
    monkeypatch.setattr(scale, "natural_start", lambda *a, **k: starts.append(real(*a, **k)) or starts[-1])
    col, u, v, _, _ = scale.solve_geometric(positions, slots, Objective.SUM, warm=(col, solver_v))
    assert starts == [None]
    best, cost = optimum(positions, slots, Objective.SUM)
    assert cost[np.arange(300), col].sum() == pytest.approx(best, rel=1e-12)
    assert_dual_feasible(cost, col, u, v)


def test_warm_bottleneck_is_used_by_assign_and_dense_starts_are_not(monkeypatch):
    calls = []
    real = api.solve_bottleneck_warm
    monkeypatch.setattr(api, "solve_bottleneck_warm", lambda *a, **k: calls.append(1) or real(*a, **k))
    rng, positions, slots = kept_formation(1100, 8, 0.4, 0.0)
    previous = assign(positions, slots, objective="bottleneck")
    positions, slots = step(rng, positions, slots)
    assert verify_points(positions, slots, assign(positions, slots, objective="bottleneck", warm_start=previous))
    assert calls == [1]
    small = dense_bottleneck(positions[:50], slots[:50])  # a dense result: no warm bottleneck start
    assign(positions[:50], slots[:50], objective="bottleneck", warm_start=small)
    assert calls == [1]


# --- a warm start from a matching alone (the plan of a transition) ---------------------------------

@pytest.mark.parametrize("objective", ["sum", "sum_squared", "bottleneck"])
@pytest.mark.parametrize("n, lost", [(60, 0), (1100, 0), (1100, 30), (60, -7)])
def test_initial_matching_starts_from_a_plan_and_stays_exact(objective, n, lost):
    """Drones on the slots a plan gave them (the optimum there, up to noise): starting from that
    matching re-augments few rows and gives the cold solve's optimum, certified; N != M too."""
    rng, positions, slots = kept_formation(n, 4, 0.3, 0.0)
    cold = assign(positions, slots, objective=objective)
    if lost > 0:  # drones lost after the plan: fewer drones than slots
        keep = np.sort(rng.permutation(n)[: n - lost])
        positions, plan = positions[keep], cold.slot_of[keep]
    elif lost < 0:  # spare drones: they hold no slot
        positions = np.vstack([positions, rng.normal(0, 50, (-lost, 3))])
        plan = np.concatenate([cold.slot_of, np.full(-lost, -1)])
    else:
        plan = cold.slot_of
    positions = positions + rng.normal(0.0, 0.05, positions.shape)
    started = assign(positions, slots, objective=objective, initial_matching=plan)
    reference = assign(positions, slots, objective=objective)
    assert verify_points(positions, slots, started)
    assert started.cost == pytest.approx(reference.cost, rel=1e-12)


@pytest.mark.parametrize("objective", ["sum", "sum_squared"])
def test_initial_matching_reaches_the_solver_as_its_warm_start(objective, monkeypatch):
    seen = []
    real = api.solve_geometric
    monkeypatch.setattr(api, "solve_geometric", lambda p, s, o, warm=None, **k: seen.append(warm) or real(p, s, o, warm,
                                                                                                          **k))
    rng, positions, slots = kept_formation(1100, 6, 0.3, 0.0)
    plan = assign(positions, slots, objective=objective).slot_of
    seen.clear()
    started = assign(positions + 0.01, slots, objective=objective, initial_matching=plan)
    assert len(seen) == 1 and np.array_equal(seen[0][0], plan) and started.n_reaugmented <= 5


def test_initial_matching_far_from_the_optimum_is_still_exact():
    rng = np.random.default_rng(9)
    positions, slots = rng.normal(0, 30, (1100, 3)), rng.normal(0, 30, (1100, 3))
    for objective in ("sum", "sum_squared"):
        started = assign(positions, slots, objective=objective, initial_matching=rng.permutation(1100))
        assert verify_points(positions, slots, started)
        assert started.cost == pytest.approx(assign(positions, slots, objective=objective).cost, rel=1e-12)


@pytest.mark.parametrize("bad, message", [
    (np.zeros(5, dtype=np.int64), "more than one drone"),
    (np.arange(6), "expected 5 integer"),
    (np.arange(5.0), "expected 5 integer"),
    (np.array([0, 1, 2, 3, 9]), "not in -1..4"),
    (np.array([0, 1, 2, 3, -1]), "4 drones have a slot"),
])
def test_a_bad_initial_matching_is_one_line(bad, message):
    points = np.random.default_rng(0).random((5, 3))
    with pytest.raises(ValueError, match=message):
        assign(points, points, initial_matching=bad)
    with pytest.raises(ValueError, match="not both"):
        assign(points, points, initial_matching=np.arange(5), warm_start=assign(points, points))


@pytest.mark.parametrize("objective", ["sum", "sum_squared"])
@pytest.mark.parametrize("n", [30, 1100])
def test_a_start_holding_a_now_forbidden_pair_gives_it_up(objective, n):
    """The repair of a warm start frees a pair whose cost became +inf (it kept it before: inf - best
    <= inf), from an initial matching and from a previous result alike."""
    rng = np.random.default_rng(1)
    positions, slots = rng.random((n, 3)) * 10, rng.random((n, 3)) * 10
    forbidden = np.zeros((n, n), dtype=bool)
    forbidden[[0, 1], [0, 1]] = True
    cost = np.where(forbidden, np.inf, cost_matrix(positions, slots, objective))
    best = cost[scipy_lsa(cost)].sum()
    started = assign(positions, slots, objective=objective, forbidden=forbidden, initial_matching=np.arange(n))
    assert started.slot_of[0] != 0 and started.slot_of[1] != 1 and started.cost == pytest.approx(best, rel=1e-12)
    col, v, u, _ = sparse_solve(n, *np.nonzero(~forbidden), cost[~forbidden], warm=(np.arange(n), np.zeros(n)))
    assert col[0] != 0 and col[1] != 1 and cost[np.arange(n), col].sum() == pytest.approx(best, rel=1e-12)
