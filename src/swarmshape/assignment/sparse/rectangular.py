"""Exact rectangular assignment at show scale (fewer drones than slots, or spare drones).

``solve_rectangular(row_points, column_points, objective)`` for ``n < m`` points (the smaller set
are the rows; :func:`~swarmshape.assignment.api.assign` orients the problem). It is the square
problem with ``d = m - n`` **dummy rows** of cost 0 to every column: a column matched to a dummy
is a column left empty. The extended problem is square, so the loop of :mod:`.scale`
(:func:`~.scale.grow_and_certify`: this module is its second call), the sparse Kuhn–Munkres and
its warm starts apply unchanged, and its optimum restricted to the real rows is the optimum of
the rectangular problem. What this module adds: the dummies' first edges, their certificate, and
the shift of the duals.

Candidates: each real row's ``k`` nearest columns and each column's ``k`` nearest rows (raw and
after scaling both sets to the same RMS radius), the pairs of equal *scaled* rank along x, y, z
(row of rank ``r`` to column of rank ``floor(r m / n)``: injective, so the graph always holds a
row-saturating matching, completed by dummies on the columns it misses), and for the dummy rows a
band over the columns farthest from every row (the likely empty ones).

Certificate over all pairs, no matrix: real rows as in :mod:`.scale` (for ``sum_squared`` one
4-D nearest-neighbour query per row, for ``sum`` the k-th-nearest bound and a compiled scan of
the rest); a dummy row ``d`` is feasible iff ``0 - u_d - v_j >= -tol`` for every column, i.e.
against the largest column label, and its violators are the columns of largest label. Violated
pairs join the graph until none is left. The reported duals are shifted so that the empty columns
have label 0 and every column label is <= 0, the rectangular LP's sign conditions that
:func:`~swarmshape.assignment.verify_points` checks.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from swarmshape.assignment.costs import Objective, centred_terms
from swarmshape.assignment.sparse.candidates import (knn_pairs, normalised, pair_lengths, pair_squared_lengths,
                                                     rank_pairs, unique_sorted)
from swarmshape.assignment.sparse.coarse import MULTISCALE_MIN, coarse_start
from swarmshape.assignment.sparse.keeping import held_nearest, holds_nearest
from swarmshape.assignment.sparse.scale import (CANDIDATES_PER_POINT, WARM_SQUARED_CANDIDATES, KeepingCertificate,
                                                grow_and_certify, row_violators, solve_geometric)
from swarmshape.assignment.sparse.violations import DistanceQueries, LiftedQueries

__all__ = ["solve_rectangular", "DUMMY_BAND"]

DUMMY_BAND = 16  # candidate columns per dummy row in the first graph


def _first_map(rows, columns, optional):
    """A first row-saturating map along x whose empty columns are all optional: rows by rank onto
    the required columns and optional ones spread evenly along x. Returns (rows, cols, missed)."""
    n = rows.shape[0]
    row_order = np.argsort(rows[:, 0], kind="stable")
    by_x = np.argsort(columns[:, 0], kind="stable")
    wanted = ~optional[by_x]
    spare = np.nonzero(optional[by_x])[0]
    need = n - int(wanted.sum())
    wanted[spare[(np.arange(need) * spare.size) // max(need, 1)]] = True
    base = by_x[wanted]
    missed = np.ones(columns.shape[0], dtype=bool)
    missed[base] = False
    return row_order, base, np.nonzero(missed)[0]


def _dummy_pairs(rows, columns, missed, optional):
    """Dummy rows (numbered from ``n``) to a band of the optional columns farthest from every row,
    and one dummy to each column in ``missed`` (completes the first map to a perfect matching)."""
    n, m = rows.shape[0], columns.shape[0]
    d = m - n
    far, _ = cKDTree(rows).query(columns, workers=-1)
    far[~optional] = -np.inf
    likely_empty = np.argsort(-far, kind="stable")[: min(int(optional.sum()), d + DUMMY_BAND)]
    band = min(DUMMY_BAND, likely_empty.size)
    dummy = np.arange(d)
    picks = likely_empty[(dummy[:, None] + np.arange(band)[None, :]) % likely_empty.size]
    dummy_rows = np.concatenate([np.repeat(dummy, band), dummy]) + n
    return dummy_rows, np.concatenate([picks.reshape(-1), missed])


def _dummy_violators(n, u, v, tol, keep, optional):
    """Dummy rows whose label exceeds ``-max v`` over the optional columns and, spread over them,
    the optional columns of largest label."""
    dummy_u = u[n:]
    v = np.where(optional, v, -np.inf)
    bad = np.nonzero(-dummy_u - v.max() < -tol)[0]
    if bad.size == 0:
        return bad, bad
    hot = np.nonzero(v > (-dummy_u[bad]).min() + tol)[0]
    hot = hot[np.argsort(-v[hot], kind="stable")]
    spread = (np.arange(bad.size)[:, None] + bad.size * np.arange(keep)[None, :]) % hot.size
    return np.repeat(bad + n, keep), hot[spread].reshape(-1)


def _coarse_solver(objective, k):
    """The coarse subproblem's solver: square when the subsample happens to be, else rectangular."""
    def solve(rows, columns):
        inner = solve_geometric if rows.shape[0] == columns.shape[0] else solve_rectangular
        return inner(rows, columns, objective, k=k)
    return solve


def _cold_pairs(local_r, local_c, objective, k, lifted, col_term, optional):
    n, m = local_r.shape[0], local_c.shape[0]
    near_r, near_c, kth = knn_pairs(local_r, local_c, k)
    norm_r, norm_c, _ = knn_pairs(normalised(local_r), normalised(local_c), k)
    rank_r, rank_c = rank_pairs(local_r, local_c)
    first_r, first_c, missed = _first_map(local_r, local_c, optional)
    dummy_r, dummy_c = _dummy_pairs(local_r, local_c, missed, optional)
    parts_r, parts_c = [near_r, norm_r, rank_r, first_r, dummy_r], [near_c, norm_c, rank_c, first_c, dummy_c]
    state = None
    if n >= MULTISCALE_MIN:
        solver = _coarse_solver(objective, 2 * k)
        labels, coarse_r, coarse_c = coarse_start(local_r, local_c, objective, 2 * k, solver)
        parts_r.append(coarse_r)
        parts_c.append(coarse_c)
        state = (np.full(m, -1, dtype=np.int64), labels)
        if lifted is not None:  # the columns each row prefers at the coarse prices
            best, _ = lifted.best(labels - col_term, k)
            parts_r.append(np.repeat(np.arange(n), best.shape[1]))
            parts_c.append(best.reshape(-1))
    return unique_sorted(np.concatenate(parts_r) * m + np.concatenate(parts_c)), state, kth


def _warm_pairs(local_r, local_c, squared, warm, lifted, row_term, col_term):
    """The previous (extended) matching, which is perfect, and each row's few best columns: at
    labels 0 when (almost) every row still holds its nearest column (formation keeping: the
    matching is then optimal nearly as it is; for ``sum`` certified by the held columns'
    neighbour lists, :class:`.scale.KeepingCertificate`), else at the previous labels.

    Returns (pairs, state, kth or None, keeping certificate or None)."""
    n, m = local_r.shape[0], local_c.shape[0]
    col_of_row, v = np.asarray(warm[0], np.int64), np.asarray(warm[1], float)
    k = min(WARM_SQUARED_CANDIDATES, m)
    kth, keeping = None, None
    if squared:
        best, value = held_nearest(local_r, local_c, col_of_row[:n], k)
        if holds_nearest(best, col_of_row[:n]):
            v = np.zeros(m)  # reduced costs are the squared distances: the certificate's bound for free
            lifted.remember(v - col_term, value[:, 0] - row_term)
        else:
            best, _ = lifted.best(v - col_term, k)
    else:  # distances: the same natural start (labels 0, reduced costs the distances), else the previous labels
        best, value = held_nearest(local_r, local_c, col_of_row[:n], k)
        if holds_nearest(best, col_of_row[:n]):
            v = np.zeros(m)
            keeping = KeepingCertificate(local_r, local_c, np.sqrt(value[:, 0]), False)
        else:
            kth, best = cKDTree(local_c).query(local_r, k=k, workers=-1)
            kth, best = kth.reshape(n, k)[:, -1], best.reshape(n, k)
    rows = np.concatenate([np.arange(m), np.repeat(np.arange(n), best.shape[1])])
    cols = np.concatenate([col_of_row, best.reshape(-1)])
    return unique_sorted(rows * m + cols), (col_of_row, v), kth, keeping


def solve_rectangular(rows, columns, objective, warm=None, k=CANDIDATES_PER_POINT, rtol=1e-12, limit=None,
                      seed=None, optional=None):
    """Exact minimum of ``sum_i C[i, σ(i)]`` over injective ``σ`` (every row matched), certified.

    Parameters
    ----------
    rows : (n, 3) float64 — m; columns : (m, 3) float64 — m, with n < m, validated
    objective : Objective.SUM (``C = |a - b|``) or Objective.SUM_SQUARED (``|a - b|²``)
    warm : (extended col_of_row (m,), column labels (m,)), optional — a previous result's state
    limit, seed : as in :func:`.scale.solve_geometric` (``seed`` (n,): the real rows' columns)
    optional : (m,) bool, optional — the columns that may stay empty (default all); the others
        must all be filled (slot priorities), so at most ``n`` of them

    Returns
    -------
    col_of_row : (n,) int64; row_duals : (n,); column_duals : (m,) — labels with every column
    label <= 0 and 0 on the empty columns; state : the extended (col_of_row, labels) for warm
    starts; stats : dict (rounds, edges, augmented, added)
    """
    n, m = rows.shape[0], columns.shape[0]
    optional = np.ones(m, dtype=bool) if optional is None else np.asarray(optional, dtype=bool)
    squared = objective is Objective.SUM_SQUARED
    origin = columns.mean(axis=0)
    local_r, local_c = rows - origin, columns - origin
    # |a_i - b_j|² = K_ij + row_term_i + col_term_j with K_ij = -2 ã_i·b̃_j (each set centred on its
    # own mean): the 4-D queries run on the centred sets, where they are fast
    p_c, s_c, row_term, col_term = centred_terms(local_r, local_c)
    lifted = LiftedQueries(p_c, s_c, scan=warm is None) if squared else None
    keeping = None
    if warm is None:
        pairs, state, kth = _cold_pairs(local_r, local_c, objective, k, lifted, col_term, optional)
    else:
        pairs, state, kth, keeping = _warm_pairs(local_r, local_c, squared, warm, lifted, row_term, col_term)
    queries = lifted if squared else DistanceQueries(local_r, local_c, kth) if keeping is None else None

    def edge_costs(edge_rows, edge_cols):  # dummy rows' edges cost 0
        real = edge_rows < n
        costs = np.zeros(edge_rows.size)
        lengths = pair_squared_lengths if squared else pair_lengths
        costs[real] = lengths(edge_rows[real], edge_cols[real], local_r, local_c)
        return costs

    def violators(col_of_row, u, v, tol, keep, round_index):
        real_u, real_v = (u[:n] - row_term, v - col_term) if squared else (u[:n], v)
        if keeping is not None:
            bad_r, bad_c = keeping.violators(col_of_row[:n], real_u, real_v, tol, keep, limit)
        else:
            bad_r, bad_c = row_violators(queries, real_u, real_v, tol, keep, limit)
        dummy_bad_r, dummy_bad_c = _dummy_violators(n, u, v, tol, keep, optional)
        return np.concatenate([bad_r, dummy_bad_r]), np.concatenate([bad_c, dummy_bad_c])

    col_of_row, u, v, stats = grow_and_certify(m, pairs, state, edge_costs, violators, limit, seed, rtol)
    top = v[col_of_row[n:]].max() if m > n else v.max()
    return col_of_row[:n], u[:n] + top, v - top, (col_of_row, v), stats
