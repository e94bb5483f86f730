"""Exact assignment at show scale: no N×M matrix, a candidate graph, a certificate over all pairs.

``solve_geometric(positions, slots, objective)`` for square problems (N drones, N slots),
objectives ``sum`` (distance) and ``sum_squared``:

1. **Candidates** (O(N log N), k-d trees): each drone's ``k`` nearest slots and each slot's ``k``
   nearest drones, both in the raw positions and after centring and scaling both sets to the same
   RMS radius (for ``sum_squared`` the optimal matching does not change under either, and for a
   formation far from the swarm the raw nearest neighbours all crowd onto its near side); the
   pairs of equal rank when both sets are sorted along x, along y and along z (three perfect
   matchings, so the graph always has one); and a warm start's previous pairs.
2. **Solve** on those edges with the sparse Kuhn–Munkres (:mod:`.sparse_km`), warm-started
   from the previous duals when given.
3. **Certify over all pairs, without the matrix**: the duals must satisfy
   ``C_ij - u_i - v_j >= -tol`` for *every* pair. For ``sum_squared`` the most violated pairs of
   each drone are a nearest-neighbour query in 4-D: with ``W_j = |s̃_j|² + v_j`` (centred
   coordinates) slot ``j`` is lifted to ``(s̃_j, sqrt(max W - W_j))``, and
   ``min_j (C_ij - v_j) = min_j |p̂_i - ŝ_j|² - max W - |p̃_i|²`` (up to 4·10⁸ pairs a compiled
   scan of all pairs is faster than that query for cold solves and is used there). For ``sum`` a row is cleared
   by the bound ``ρ_i - u_i - max v >= -tol`` (``ρ_i``: distance to its ``k``-th nearest slot,
   a lower bound for every slot outside its candidates); the remaining rows are checked exactly
   against every slot in a compiled loop (O(M) memory).
4. Violated pairs join the graph and the solve repeats (warm) until none is left: then the
   matching is optimal over the complete graph, by LP duality.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from swarmshape.assignment.costs import Objective
from swarmshape.assignment.sparse.km import sparse_solve
from swarmshape.assignment.sparse.keeping import held_nearest
from swarmshape.assignment.sparse.violations import VIOLATORS_PER_ROW, LiftedQueries, distance_violators, lifted_best

__all__ = ["solve_geometric", "centred_terms", "CANDIDATES_PER_POINT"]

CANDIDATES_PER_POINT = 8
WARM_CANDIDATES = 4
NEAREST_HELD_SHARE = 0.95  # restart from -|s|² labels when this share of drones holds its nearest slot
WARM_SQUARED_CANDIDATES = 3  # measured at 16,000 drones: 2 needs a second round, 4 costs more query
MAX_ROUNDS = 200  # pairs only ever join the graph, so the loop ends; this only bounds a pathological case
MULTISCALE_MIN = 2000  # from this size on, a coarse solve on every COARSE_FACTOR-th point gives the start
COARSE_FACTOR = 3  # measured: 3 gives the 16,000-drone show transition in about half the time of 8
NEIGHBOUR_PARTNERS = 8


def centred_terms(positions, slots):
    """Row and column terms of ``|p_i - s_j|² = K_ij + r_i + q_j`` with ``K_ij = -2 p̃_i·s̃_j``.

    Same formulas as the dense path (``api._centred_squared``), without forming ``K``.
    Returns ``p̃, s̃, r, q``.
    """
    p_mean, s_mean = positions.mean(axis=0), slots.mean(axis=0)
    p_c, s_c, offset = positions - p_mean, slots - s_mean, p_mean - s_mean
    row = np.einsum("ij,ij->i", p_c, p_c) + 2.0 * p_c @ offset + offset @ offset
    col = np.einsum("ij,ij->i", s_c, s_c) - 2.0 * s_c @ offset
    return p_c, s_c, row, col


def _normalised(points):
    centred = points - points.mean(axis=0)
    radius = np.sqrt(np.einsum("ij,ij->i", centred, centred).mean())
    return centred / max(radius, 1e-12)


def _knn_pairs(drones, slots, k):
    n, m = drones.shape[0], slots.shape[0]
    k_slots, k_drones = min(k, m), min(k, n)
    distance, near_slot = cKDTree(slots).query(drones, k=k_slots, workers=-1)
    _, near_drone = cKDTree(drones).query(slots, k=k_drones, workers=-1)
    rows = np.concatenate([np.repeat(np.arange(n), k_slots), near_drone.reshape(-1)])
    cols = np.concatenate([near_slot.reshape(-1), np.repeat(np.arange(m), k_drones)])
    return rows, cols, distance.reshape(n, k_slots)[:, -1]


RANK_DIRECTIONS = 3


def _rank_pairs(drones, slots):
    """Pairs of equal rank along each of ``RANK_DIRECTIONS`` fixed directions (the axes first)."""
    directions = np.eye(3)
    if RANK_DIRECTIONS > 3:
        k = np.arange(RANK_DIRECTIONS - 3)
        z = 1 - 2 * (k + 0.5) / k.size
        angle = k * np.pi * (3 - np.sqrt(5))
        ring = np.sqrt(1 - z * z)
        directions = np.vstack([directions, np.column_stack([ring * np.cos(angle), ring * np.sin(angle), z])])
    rows = np.argsort(drones @ directions.T, axis=0, kind="stable").T.reshape(-1)
    cols = np.argsort(slots @ directions.T, axis=0, kind="stable").T.reshape(-1)
    return rows, cols


def _neighbour_partner_pairs(drone_near, slot_near, col_of_row):
    """Edges ``(i, σ(i'))`` for each drone ``i'`` near ``i`` and ``(σ⁻¹(j'), j)`` for each slot
    ``j'`` near ``j``: the optimal map moves neighbours to neighbours, so these hold most swaps."""
    n = col_of_row.size
    row_of_col = np.empty(n, dtype=np.int64)
    row_of_col[col_of_row] = np.arange(n)
    k = drone_near.shape[1]
    rows = np.concatenate([np.repeat(np.arange(n), k), row_of_col[slot_near].reshape(-1)])
    cols = np.concatenate([col_of_row[drone_near].reshape(-1), np.repeat(np.arange(n), k)])
    return rows, cols


def _edge_costs(objective, rows, cols, positions, slots, p_c, s_c):
    if objective is Objective.SUM_SQUARED:
        return -2.0 * np.einsum("ij,ij->i", p_c[rows], s_c[cols])
    gap = positions[rows] - slots[cols]
    return np.sqrt(np.einsum("ij,ij->i", gap, gap))


def _unique_sorted(keys):
    """Sorted distinct values of an int64 array (a sort and a mask: faster than np.unique here)."""
    keys = np.sort(keys)
    return keys[np.concatenate(([True], keys[1:] != keys[:-1]))] if keys.size else keys


def _not_in(keys, sorted_set):
    """The distinct ``keys`` that are not in ``sorted_set`` (sorted distinct int64)."""
    keys = _unique_sorted(keys)
    at = np.searchsorted(sorted_set, keys)
    at = np.minimum(at, max(sorted_set.size - 1, 0))
    return keys[sorted_set[at] != keys] if sorted_set.size else keys


def join_pairs(pairs, keys, stats):
    """``pairs`` (sorted distinct keys) with the new ones among ``keys``, or None if none is new."""
    new = _not_in(keys, pairs)
    if new.size == 0:
        return None
    stats["added"] += int(new.size)
    return _unique_sorted(np.concatenate([pairs, new]))


def _objective_costs(objective, a, b):
    gap = a - b
    squared = np.einsum("ij,ij->i", gap, gap)
    return squared if objective is Objective.SUM_SQUARED else np.sqrt(squared)


def coarse_start(positions, slots, objective, k, solve=None):
    """Initial slot labels and candidate edges from the same problem on a subsample (recursively).

    Every ``COARSE_FACTOR``-th drone and slot (in their order along a fixed oblique direction, so
    the subsample is spread out) are matched exactly first, by ``solve(drones, slots)`` (default
    :func:`solve_geometric`; any solver returning ``col_of_row, drone labels, ...``). A fine slot
    ``j`` then starts with the label it would have if the coarse drone ``i*`` matched to its
    nearest coarse slot took it: ``V_j = C(i*, j) - U_i*`` (the coarse potential's tangent, exact
    at the coarse slots), or 0 when that coarse slot stays empty (rectangular problems); and each
    fine drone gets the ``k`` fine slots nearest the coarse partner of its nearest coarse drone as
    candidates. With labels that already price the regions of the formation, the shortest paths of
    the fine solve stay short. Returns ``V`` (labels of the objective's own matrix) and edges.
    """
    n, m = positions.shape[0], slots.shape[0]
    direction = np.array([0.5377, 0.8012, 0.2623])
    count_p, count_s = n // COARSE_FACTOR, m // COARSE_FACTOR
    sub_p = np.argsort(positions @ direction, kind="stable")[::COARSE_FACTOR][:count_p]
    sub_s = np.argsort(slots @ direction, kind="stable")[::COARSE_FACTOR][:count_s]
    if solve is None:
        def solve(drones, targets):
            return solve_geometric(drones, targets, objective, k=k)
    col_c, u_c = solve(positions[sub_p], slots[sub_s])[:2]
    drone_of_coarse_slot = np.full(count_s, -1, dtype=np.int64)
    drone_of_coarse_slot[col_c] = np.arange(count_p)
    _, nearest_coarse_slot = cKDTree(slots[sub_s]).query(slots, workers=-1)
    owner = drone_of_coarse_slot[nearest_coarse_slot]
    owned = owner >= 0
    labels = np.zeros(m)
    labels[owned] = _objective_costs(objective, positions[sub_p[owner[owned]]], slots[owned]) - u_c[owner[owned]]
    _, nearest_coarse_drone = cKDTree(positions[sub_p]).query(positions, workers=-1)
    anchor = sub_s[col_c[nearest_coarse_drone]]
    _, around = cKDTree(slots).query(slots[anchor], k=min(k, m), workers=-1)
    around = around.reshape(n, -1)
    return labels, np.repeat(np.arange(n), around.shape[1]), around.reshape(-1)


def _cold_pairs(positions, slots, objective, p_c, s_c, col_term, k):
    """Candidate pairs (sorted keys ``i * N + j``), the start state, and each drone's k-th nearest slot distance."""
    n = positions.shape[0]
    rows, cols, kth = _knn_pairs(positions, slots, k)
    extra_rows, extra_cols, _ = _knn_pairs(_normalised(positions), _normalised(slots), k)
    rank_rows, rank_cols = _rank_pairs(_normalised(positions), _normalised(slots))
    parts_r, parts_c = [rows, extra_rows, rank_rows], [cols, extra_cols, rank_cols]
    state = None
    if n >= MULTISCALE_MIN:
        labels, coarse_rows, coarse_cols = coarse_start(positions, slots, objective, 2 * k)
        parts_r.append(coarse_rows)
        parts_c.append(coarse_cols)
        squared = objective is Objective.SUM_SQUARED
        state = (np.full(n, -1, dtype=np.int64), labels - col_term if squared else labels)
        if squared:  # the edges each drone prefers at the coarse prices
            best, _ = lifted_best(p_c, s_c, state[1], k, scan=True)
            parts_r.append(np.repeat(np.arange(n), best.shape[1]))
            parts_c.append(best.reshape(-1))
    return _unique_sorted(np.concatenate(parts_r) * n + np.concatenate(parts_c)), state, kth


def _warm_pairs(positions, slots, objective, p_c, s_c, warm, lifted):
    """Warm start: the previous matching (a perfect matching, so the graph is feasible) plus each
    drone's ``WARM_CANDIDATES`` best slots at the restart labels (for ``sum_squared``: a flat 4-D
    query, i.e. its nearest slots) or nearest slots and neighbours after normalising (``sum``:
    they also give the bound the certificate needs; in the rounds, neighbour partners join)."""
    n = positions.shape[0]
    col_of_row, v = np.asarray(warm[0], np.int64), np.asarray(warm[1], float)
    matched = col_of_row >= 0
    rows, cols = [np.nonzero(matched)[0]], [col_of_row[matched]]
    k = min(WARM_CANDIDATES, n)
    if objective is Objective.SUM_SQUARED:
        # Formation keeping: under the labels v_j = -|s̃_j|² a drone's reduced costs are its squared
        # distances (up to a row constant), so a matching where (almost) every drone holds its
        # nearest slot is (almost) optimal as it is, and the certificate's 4-D lift is flat, a
        # plain nearest-slot query. Otherwise (drones far from their slots) the previous labels
        # are the better start.
        natural = -np.einsum("ij,ij->i", s_c, s_c)
        best, value = held_nearest(p_c, s_c, col_of_row, min(WARM_SQUARED_CANDIDATES, n))
        if np.mean(best[:, 0] == col_of_row) >= NEAREST_HELD_SHARE:
            v = natural  # K_ij - v_j = |p̃_i - s̃_j|² - |p̃_i|²: the certificate's bound for free
            lifted.remember(natural, value[:, 0] - np.einsum("ij,ij->i", p_c, p_c))
        else:
            best, _ = lifted.best(v, min(WARM_SQUARED_CANDIDATES, n))  # also the first certificate's bound
        kth = None
        rows.append(np.repeat(np.arange(n), best.shape[1]))
        cols.append(best.reshape(-1))
    else:  # distance costs have no 4-D query: the cold graph's neighbours and rank pairs instead
        near_rows, near_cols, kth = _knn_pairs(positions, slots, k)
        extra_rows, extra_cols, _ = _knn_pairs(_normalised(positions), _normalised(slots), k)
        rows += [near_rows, extra_rows]
        cols += [near_cols, extra_cols]
    return _unique_sorted(np.concatenate(rows) * n + np.concatenate(cols)), (col_of_row, v), kth


def restrict(pairs, rows, cols, costs, limit):
    """The edges no longer than ``limit`` (all of them when ``limit`` is None)."""
    if limit is None:
        return pairs, rows, cols, costs
    allowed = costs <= limit
    return pairs[allowed], rows[allowed], cols[allowed], costs[allowed]


def solve_geometric(positions, slots, objective, warm=None, k=CANDIDATES_PER_POINT, rtol=1e-12, limit=None,
                    seed=None):
    """Exact minimum of ``sum_i C[i, σ(i)]`` over all perfect matchings, certified over all pairs.

    Parameters
    ----------
    positions, slots : (N, 3) float64 — m, validated, same count
    objective : Objective.SUM or Objective.SUM_SQUARED
    warm : (col_of_row, solver_slot_duals), optional — a previous solution of the same form
    k : int — candidates per point and direction
    limit : float, optional — only pairs with cost ``<= limit`` are allowed (``sum`` only: the
        bottleneck's tie-break); then ``seed`` (N,) must be a perfect matching within it

    Returns
    -------
    col_of_row : (N,) int64
    drone_duals, slot_duals : (N,) — labels of the objective's own matrix (``|p - s|`` or ``|p - s|²``)
    solver_slot_duals : (N,) — labels of the form solved (the centred kernel for ``sum_squared``), for warm starts
    stats : dict — rounds, edges, rows augmented, pairs added by the certificate
    """
    n = positions.shape[0]
    squared = objective is Objective.SUM_SQUARED
    p_c, s_c, row_term, col_term = centred_terms(positions, slots)
    lifted = LiftedQueries(p_c, s_c, scan=warm is None)
    if warm is None:
        pairs, state, kth = _cold_pairs(positions, slots, objective, p_c, s_c, col_term, k)
    else:
        pairs, state, kth = _warm_pairs(positions, slots, objective, p_c, s_c, warm, lifted)
    if seed is not None:
        pairs = _unique_sorted(np.concatenate([pairs, np.arange(n) * n + np.asarray(seed, np.int64)]))
    stats = {"rounds": 0, "edges": 0, "augmented": 0, "added": 0}
    origin = slots.mean(axis=0)
    drone_near = slot_near = None
    local_p, local_s = positions - origin, slots - origin
    for round_index in range(MAX_ROUNDS):
        # each round adds the most violated pairs of each row; twice as many every other round, so
        # a poor first graph (a warm start far from the new optimum) costs few rounds
        keep = min(n, VIOLATORS_PER_ROW << (round_index // 2))
        rows, cols = pairs // n, pairs % n
        costs = _edge_costs(objective, rows, cols, positions, slots, p_c, s_c)
        pairs, rows, cols, costs = restrict(pairs, rows, cols, costs, limit)
        solved = sparse_solve(n, rows, cols, costs, warm=state)
        if solved is None:  # cannot happen: the rank pairs are perfect matchings
            raise RuntimeError("candidate graph has no perfect matching")
        col_of_row, v, u, augmented = solved
        stats["rounds"] += 1
        stats["edges"] = int(pairs.size)
        stats["augmented"] += augmented
        scale = max(1.0, float(np.abs(costs).max()))
        tol = rtol * scale
        if squared:
            bad_rows, bad_cols = lifted.violators(u, v, tol, keep)
        else:
            bad_rows, bad_cols = distance_violators(local_p, local_s, u, v, kth, tol, keep,
                                                    np.inf if limit is None else limit)
        if bad_rows.size == 0:
            break
        if NEIGHBOUR_PARTNERS and (warm is None or not squared or round_index >= 1):
            if drone_near is None:
                kn = min(NEIGHBOUR_PARTNERS + 1, n)
                drone_near = cKDTree(positions).query(positions, k=kn)[1][:, 1:]
                slot_near = cKDTree(slots).query(slots, k=kn)[1][:, 1:]
            more_rows, more_cols = _neighbour_partner_pairs(drone_near, slot_near, col_of_row)
            bad_rows, bad_cols = np.concatenate([bad_rows, more_rows]), np.concatenate([bad_cols, more_cols])
        pairs = join_pairs(pairs, bad_rows * n + bad_cols, stats)
        if pairs is None:
            break
        state = (col_of_row, v)
    else:
        raise RuntimeError(f"no certificate after {MAX_ROUNDS} rounds")
    if squared:
        return col_of_row, u + row_term, v + col_term, v, stats
    return col_of_row, u, v, v, stats
