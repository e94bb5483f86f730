"""Exact assignment at show scale: no N×M matrix, a candidate graph, a certificate over all pairs.

:func:`grow_and_certify` is the loop of both sparse solvers; ``solve_geometric(positions, slots,
objective)`` is its square call (N drones, N slots), :func:`.rectangular.solve_rectangular` its
rectangular one (dummy rows added). Objectives ``sum`` (distance) and ``sum_squared``:

1. **Candidates** (O(N log N), k-d trees, :mod:`.candidates`): each drone's ``k`` nearest slots
   and each slot's ``k`` nearest drones, both in the raw positions and after centring and scaling
   both sets to the same RMS radius (for ``sum_squared`` the optimal matching does not change
   under either, and for a formation far from the swarm the raw nearest neighbours all crowd onto
   its near side); the pairs of equal rank when both sets are sorted along x, along y and along z
   (three perfect matchings, so the graph always has one); from ``MULTISCALE_MIN`` drones the
   edges and labels of a coarse solve (:mod:`.coarse`); and a warm start's previous pairs.
2. **Solve** on those edges with the sparse Kuhn–Munkres (:mod:`.km`), warm-started from the
   previous duals when given.
3. **Certify over all pairs, without the matrix** (:mod:`.violations`): the duals must satisfy
   ``C_ij - u_i - v_j >= -tol`` for *every* pair. For ``sum_squared`` the most violated pairs of
   each drone are a nearest-neighbour query in 4-D: with ``W_j = |s̃_j|² + v_j`` (centred
   coordinates) slot ``j`` is lifted to ``(s̃_j, sqrt(max W - W_j))``, and
   ``min_j (C_ij - v_j) = min_j |p̂_i - ŝ_j|² - max W - |p̃_i|²`` (up to 4·10⁸ pairs a compiled
   scan of all pairs is faster than that query for cold solves and is used there). For ``sum`` a
   row is cleared by the bound ``ρ_i - u_i - max v >= -tol`` (``ρ_i``: distance to its ``k``-th
   nearest slot, a lower bound for every slot outside its candidates); the remaining rows are
   checked exactly against every slot in a compiled loop (O(M) memory), and each row's lower
   bound is kept for the next round (:class:`.violations.DistanceQueries`).
4. Violated pairs (and, for square problems, the partners of each point's neighbours) join the
   graph and the solve repeats (warm) until none is left: then the matching is optimal over the
   complete graph, by LP duality.

Warm starts of formation keeping (almost every drone on its nearest slot) restart from the
natural labels and are certified by :class:`KeepingCertificate` (each drone's nearest-slot bound,
the held slots' neighbour lists, :mod:`.keeping`); other warm starts keep the previous labels.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from swarmshape.assignment.costs import Objective, centred_terms
from swarmshape.assignment.limits import SolverLimitError, stage_limit_message
from swarmshape.assignment.sparse.candidates import (join_pairs, knn_pairs, neighbour_partner_pairs, normalised,
                                                     pair_kernel, pair_lengths, rank_pairs, restrict, row_keys,
                                                     seed_pairs, unique_sorted)
from swarmshape.assignment.sparse.coarse import MULTISCALE_MIN, coarse_start
from swarmshape.assignment.sparse.keeping import (NEAREST_HELD_SHARE, held_nearest, held_violators, holds_nearest,
                                                  natural_start, slot_lists)
from swarmshape.assignment.sparse.km import sparse_solve
from swarmshape.assignment.sparse.violations import (VIOLATORS_PER_ROW, DistanceQueries, LiftedQueries, bounded_scan,
                                                     lifted_best)

__all__ = ["solve_geometric", "grow_and_certify", "keeping_nearest", "KeepingCertificate", "round_bound", "row_violators", "CANDIDATES_PER_POINT", "MAX_ROUNDS",
           "NEAREST_HELD_SHARE", "WARM_SQUARED_CANDIDATES"]

CANDIDATES_PER_POINT = 8
WARM_CANDIDATES = 4
WARM_SQUARED_CANDIDATES = 3  # measured at 16,000 drones: 2 needs a second round, 4 costs more query
#: Pairs only ever join the graph, so the loop ends; past this many rounds beyond the ``2·log2(size)``
#: it takes the per-row additions to double up to every column, it raises SolverLimitError
MAX_ROUNDS = 200
NEIGHBOUR_PARTNERS = 8


def grow_and_certify(size, pairs, state, edge_costs, violators, limit=None, seed=None, rtol=1e-12):
    """Solve on the candidate graph, certify the duals over all pairs, add the violated pairs, repeat.

    The loop of both sparse solvers (square: :func:`solve_geometric`; rectangular, with dummy
    rows: :func:`.rectangular.solve_rectangular`). Each round adds each row's most violated pairs,
    twice as many every other round, so a poor first graph (a warm start far from the new optimum)
    costs few rounds; it ends when no pair violates the duals (the matching is then optimal over
    the complete graph, by LP duality).

    Parameters
    ----------
    size : int — rows and columns of the (square, extended) problem; keys are ``row * size + col``
    pairs : (E,) int64 — the first graph, sorted distinct keys
    state : (col_of_row, v), optional — the first solve's warm start
    edge_costs : callable ``(rows, cols) -> costs`` — the solved costs of the graph's edges
    violators : callable ``(col_of_row, u, v, tol, keep, round_index) -> (rows, cols)`` — up to
        ``keep`` pairs per row with ``C_ij - u_i - v_j < -tol`` over all pairs (none: certified)
        and any other pairs that should join the graph with them
    limit : float, optional — only edges with cost ``<= limit`` are allowed
    seed : (n,) int, optional — a matching within ``limit`` (real rows), whose pairs join the graph
    rtol : float — tolerance relative to the largest edge cost

    Returns
    -------
    col_of_row, u, v : (size,) — the matching and the solved problem's labels
    stats : dict — rounds, edges, rows augmented, pairs added by the certificate
    """
    if seed is not None:
        pairs = seed_pairs(pairs, seed, size)
    stats = {"rounds": 0, "edges": 0, "augmented": 0, "added": 0}
    bound = round_bound(size)
    for round_index in range(bound):
        keep = min(size, VIOLATORS_PER_ROW << (round_index // 2))
        rows, cols = pairs // size, pairs % size
        costs = edge_costs(rows, cols)
        pairs, rows, cols, costs = restrict(pairs, rows, cols, costs, limit)
        solved = sparse_solve(size, rows, cols, costs, warm=state)
        if solved is None:  # cannot happen: the rank pairs (and dummies) hold a perfect matching
            raise RuntimeError(f"sparse grow-and-certify: the candidate graph of round {round_index} "
                               f"({pairs.size} pairs, size {size}) has no perfect matching")
        col_of_row, v, u, augmented = solved
        stats["rounds"] += 1
        stats["edges"] = int(pairs.size)
        stats["augmented"] += augmented
        tol = rtol * max(1.0, float(np.abs(costs).max()))
        bad_rows, bad_cols = violators(col_of_row, u, v, tol, keep, round_index)
        if limit is not None and bad_rows.size:  # allowed as the graph allows them: the same costs, the same test
            allowed = edge_costs(bad_rows, bad_cols) <= limit  # (the certificate's own distances can round across
            bad_rows, bad_cols = bad_rows[allowed], bad_cols[allowed]  # the limit; then the loop never ended)
        pairs = join_pairs(pairs, bad_rows * size + bad_cols, stats)
        if pairs is None:
            return col_of_row, u, v, stats
        state = (col_of_row, v)
    raise SolverLimitError(stage_limit_message("sparse grow-and-certify", bound,
                                               f"size {size}, {stats['edges']} pairs, no certificate"))


def round_bound(size):
    """Most rounds of :func:`grow_and_certify` for a problem of ``size`` rows: ``MAX_ROUNDS`` beyond
    the ``2·log2(size)`` rounds in which the pairs added per row double up to every column."""
    return MAX_ROUNDS + 2 * max(1, int(size)).bit_length()


def row_violators(queries, u, v, tol, keep, limit=None):
    """Violated pairs of the real rows over all columns: ``queries`` is the problem's
    :class:`.violations.LiftedQueries` (squared costs, ``u``, ``v`` labelling the centred kernel
    ``K``) or :class:`.violations.DistanceQueries` (distances; pairs longer than ``limit`` (m) not
    allowed)."""
    if isinstance(queries, LiftedQueries):
        return queries.violators(u, v, tol, keep)
    return queries.violators(u, v, tol, keep, np.inf if limit is None else limit)


class KeepingCertificate:
    """The certificate of a warm start from natural labels (formation keeping, :func:`.keeping.natural_start`).

    In the frame ``points``/``slots`` the solved costs are ``C̃_ij = c(|p_i - s_j|)`` plus a row
    and a column term (``sum``: the distances, none; ``sum_squared``: the centred kernel ``K``
    with ``|p̃_i|²`` and ``|s̃_j|²``, see :func:`.costs.centred_terms`), and the natural labels are
    ``ṽ = 0``. Each row's nearest-slot cost ``bound_i`` is ``<= C̃_ij - ṽ_j`` for every slot as
    long as the labels only fall (the solves only lower them): a row with ``u_i <= bound_i + tol``
    is dual-feasible over all slots. The others are checked by the held slots' neighbour lists
    (:func:`.keeping.held_violators`) and, where that bound does not clear them, by a
    label-bounded scan of all slots (:func:`.violations.bounded_scan`).
    """

    def __init__(self, points, slots, bound, squared, row_term=0.0, col_term=0.0):
        self.points, self.slots, self.bound, self.squared = points, slots, bound, squared
        self.row_term, self.col_term = row_term, col_term

    def violators(self, col_of_row, u, v, tol, keep, limit):
        u, v = u + self.row_term, v + self.col_term  # labels of C̃
        limit = np.inf if limit is None else limit
        rows = np.nonzero(self.bound - u < -tol)[0] if bool(np.all(v <= 0.0)) else None
        if rows is not None and rows.size == 0:
            return rows, rows
        bad_rows, bad_cols, unsure, outside = held_violators(self.points, self.slots, col_of_row, u, v, self.squared,
                                                             tol, keep, limit, rows)
        if unsure.size == 0:
            return bad_rows, bad_cols
        more_rows, more_cols = bounded_scan(self.points, self.slots, u, v, unsure, outside, tol, keep, limit,
                                            self.squared)
        return np.concatenate([bad_rows, more_rows]), np.concatenate([bad_cols, more_cols])


def _edge_costs(objective, rows, cols, positions, slots, p_c, s_c):
    """Square problems solve ``sum_squared`` on the centred kernel, ``sum`` on the distances (m)."""
    if objective is Objective.SUM_SQUARED:
        return pair_kernel(rows, cols, p_c, s_c)
    return pair_lengths(rows, cols, positions, slots)


def _cold_pairs(positions, slots, objective, p_c, s_c, col_term, k):
    """Candidate pairs (sorted keys ``i * N + j``), the start state, and each drone's k-th nearest slot distance."""
    n = positions.shape[0]
    rows, cols, kth = knn_pairs(positions, slots, k)
    extra_rows, extra_cols, _ = knn_pairs(normalised(positions), normalised(slots), k)
    rank_rows, rank_cols = rank_pairs(normalised(positions), normalised(slots))
    parts_r, parts_c = [rows, extra_rows, rank_rows], [cols, extra_cols, rank_cols]
    state = None
    if n >= MULTISCALE_MIN:
        def solve(drones, targets):  # the subsample of a square problem is square
            return solve_geometric(drones, targets, objective, k=2 * k)
        labels, coarse_rows, coarse_cols = coarse_start(positions, slots, objective, 2 * k, solve)
        parts_r.append(coarse_rows)
        parts_c.append(coarse_cols)
        squared = objective is Objective.SUM_SQUARED
        state = (np.full(n, -1, dtype=np.int64), labels - col_term if squared else labels)
        if squared:  # the edges each drone prefers at the coarse prices
            best, _ = lifted_best(p_c, s_c, state[1], k, scan=True)
            parts_r.append(np.repeat(np.arange(n), best.shape[1]))
            parts_c.append(best.reshape(-1))
    return unique_sorted(np.concatenate(parts_r) * n + np.concatenate(parts_c)), state, kth


def _warm_pairs(positions, slots, local_p, objective, p_c, s_c, warm, lifted, nearest=None):
    """Warm start: the previous matching (a perfect matching, so the graph is feasible) plus each
    drone's best slots at the restart labels. Formation keeping (:func:`.keeping.natural_start`:
    almost every drone holds its nearest slot) restarts from the natural labels, under which a
    drone's reduced costs are its distances (``sum``) or squared distances (``sum_squared``, up to
    a row constant), with its ``WARM_SQUARED_CANDIDATES`` nearest slots and a :class:`KeepingCertificate`
    certificate. Otherwise (drones far from their slots) the previous labels: for ``sum_squared``
    each drone's best slots by a 4-D query, for ``sum`` the cold graph's neighbours (raw and
    normalised) and the k-th-nearest bound (in the rounds, neighbour partners join).

    Returns (pairs, state, kth or None, keeping certificate or None).
    """
    n = positions.shape[0]
    squared = objective is Objective.SUM_SQUARED
    col_of_row, v = np.asarray(warm[0], np.int64), np.asarray(warm[1], float)
    count = min(WARM_SQUARED_CANDIDATES, n)
    points = p_c if squared else local_p  # s_c: the slots centred on their mean (the neighbour lists' frame)
    start = natural_start(points, s_c, col_of_row, count, squared, nearest)
    if start is not None:
        best, bound = start
        if squared:  # K_ij - v_j = |p̃_i - s̃_j|² - |p̃_i|² under v_j = -|s̃_j|²
            col_term = np.einsum("ij,ij->i", s_c, s_c)
            keeping = KeepingCertificate(p_c, s_c, bound, True, np.einsum("ij,ij->i", p_c, p_c), col_term)
            v = -col_term
        else:
            keeping, v = KeepingCertificate(points, s_c, bound, False), np.zeros(n)
        return row_keys(n, col_of_row, best), (col_of_row, v), None, keeping
    matched = col_of_row >= 0
    rows, cols = [np.nonzero(matched)[0]], [col_of_row[matched]]
    kth = None
    if squared:
        # drones far from their slots: the compiled scan of all pairs, not the 4-D tree, whose
        # queries are slow there (Experiment 1's assembly at 16,000: 0.4 s against 1.3 s a query)
        lifted.scan = True
        best, _ = lifted.best(v, count)  # also the first certificate's bound
        rows.append(np.repeat(np.arange(n), best.shape[1]))
        cols.append(best.reshape(-1))
    else:
        k = min(WARM_CANDIDATES, n)
        near_rows, near_cols, kth = knn_pairs(positions, slots, k)
        extra_rows, extra_cols, _ = knn_pairs(normalised(positions), normalised(slots), k)
        # and the held slot's neighbours: where a far drone's optimum moves when the drones move
        # a little (along the formation; measured on Experiment 1 at 16,000 drones: the first
        # solve then frees 12,000 rows in 0.13 s instead of 49, leaving them to the certificate)
        lists, _ = slot_lists(s_c)
        held_rows = np.repeat(np.nonzero(matched)[0], lists.shape[1])
        rows += [near_rows, extra_rows, held_rows]
        cols += [near_cols, extra_cols, lists[col_of_row[matched]].reshape(-1)]
    return unique_sorted(np.concatenate(rows) * n + np.concatenate(cols)), (col_of_row, v), kth, None


def keeping_nearest(positions, slots, col_of_row):
    """Each drone's nearest slots in :func:`solve_geometric`'s frame, for its ``nearest`` argument,
    when (almost) every drone holds its nearest one (formation keeping); else None."""
    origin = slots.mean(axis=0)
    nearest = held_nearest(positions - origin, slots - origin, np.asarray(col_of_row, np.int64),
                           min(WARM_SQUARED_CANDIDATES, positions.shape[0]))
    return nearest if holds_nearest(nearest[0], col_of_row) else None


class _NeighbourPartners:
    """Square problems: after the certificate, the partners of each point's neighbours in the last
    matching join the graph too (the drones' and slots' neighbour lists found once, when first needed)."""

    def __init__(self, positions, slots):
        self.positions, self.slots, self.near = positions, slots, None

    def pairs(self, col_of_row):
        if self.near is None:
            kn = min(NEIGHBOUR_PARTNERS + 1, self.positions.shape[0])
            self.near = (cKDTree(self.positions).query(self.positions, k=kn)[1][:, 1:],
                         cKDTree(self.slots).query(self.slots, k=kn)[1][:, 1:])
        return neighbour_partner_pairs(self.near[0], self.near[1], col_of_row)


def solve_geometric(positions, slots, objective, warm=None, k=CANDIDATES_PER_POINT, rtol=1e-12, limit=None,
                    seed=None, nearest=None):
    """Exact minimum of ``sum_i C[i, σ(i)]`` over all perfect matchings, certified over all pairs.

    Parameters
    ----------
    positions, slots : (N, 3) float64 — m, validated, same count
    objective : Objective.SUM or Objective.SUM_SQUARED
    warm : (col_of_row, solver_slot_duals), optional — a previous solution of the same form
    k : int — candidates per point and direction
    limit : float, optional — only pairs with cost ``<= limit`` are allowed (``sum`` only: the
        bottleneck's tie-break); then ``seed`` (N,) must be a perfect matching within it (or
        the warm start's matching must be)
    nearest : (best, squared distances), optional — ``held_nearest`` in the slots' frame
        (``positions - slots.mean(0)``, ``slots - slots.mean(0)``; ``sum`` only), when the caller
        has it already: the first column must be each drone's exact nearest slot, the others are
        candidates (from any matching held)

    Returns
    -------
    col_of_row : (N,) int64
    drone_duals, slot_duals : (N,) — labels of the objective's own matrix (``|p - s|`` or ``|p - s|²``)
    solver_slot_duals : (N,) — labels of the form solved (the centred kernel for ``sum_squared``), for warm starts
    stats : dict — rounds, edges, rows augmented, pairs added by the certificate
    """
    squared = objective is Objective.SUM_SQUARED
    origin = slots.mean(axis=0)
    local_p, local_s = positions - origin, slots - origin  # the slots' frame (its own centred slots)
    if squared:
        p_c, s_c, row_term, col_term = centred_terms(positions, slots)
    else:  # distances need no centred kernel
        p_c, s_c, row_term, col_term = None, local_s, None, None
    lifted = LiftedQueries(p_c, s_c, scan=warm is None) if squared else None
    keeping = None
    if warm is None:
        pairs, state, kth = _cold_pairs(positions, slots, objective, p_c, s_c, col_term, k)
    else:
        pairs, state, kth, keeping = _warm_pairs(positions, slots, local_p, objective, p_c, s_c, warm, lifted, nearest)
    queries = lifted if squared else DistanceQueries(local_p, local_s, kth) if keeping is None else None
    partners = _NeighbourPartners(positions, slots)
    quiet_first = warm is not None and (squared or keeping is not None)  # no neighbour partners in round 0

    def violators(col_of_row, u, v, tol, keep, round_index):
        if keeping is not None:
            bad_rows, bad_cols = keeping.violators(col_of_row, u, v, tol, keep, limit)
        else:
            bad_rows, bad_cols = row_violators(queries, u, v, tol, keep, limit)
        if bad_rows.size == 0 or not NEIGHBOUR_PARTNERS or (quiet_first and round_index < 1):
            return bad_rows, bad_cols
        more_rows, more_cols = partners.pairs(col_of_row)
        return np.concatenate([bad_rows, more_rows]), np.concatenate([bad_cols, more_cols])

    def edge_costs(rows, cols):
        return _edge_costs(objective, rows, cols, positions, slots, p_c, s_c)

    col_of_row, u, v, stats = grow_and_certify(positions.shape[0], pairs, state, edge_costs, violators, limit,
                                               seed, rtol)
    if squared:
        return col_of_row, u + row_term, v + col_term, v, stats
    return col_of_row, u, v, v, stats
