"""Kuhn–Munkres (Hungarian) core: labels, equality subgraph, slack, augmenting paths.

This module solves the *minimum-cost* assignment problem for a dense cost matrix ``C`` of shape
``(n, m)`` with ``n <= m`` (callers transpose taller matrices). ``+inf`` entries are forbidden
pairs. Everything here trusts its inputs: validation lives in :mod:`swarmshape.assignment`.

How the paper's steps map to the code
-------------------------------------
The paper (Steps 4–7) describes the classic labelling form of Kuhn–Munkres for a *maximum*
weight matching. We solve the equivalent minimisation directly (see ``transform`` in
:func:`swarmshape.assignment.assign` for why the paper's ``1/(w+eps)`` is not equivalent), so the
labels are dual potentials ``u`` (rows, the paper's ``l(a_i)``) and ``v`` (columns, ``l(b_j)``)
with the feasibility condition ``u_i + v_j <= C_ij`` (the paper's ``l(a_i)+l(b_j) >= w'_ij``
with the sign flipped for minimisation).

* **Step 4, initial labels** — :func:`_column_reduction`: ``v_j = min_i C_ij`` and each column's
  arg-min row is matched when it is unclaimed (Jonker–Volgenant column reduction), followed by
  *reduction transfer*, which moves slack from a matched column to its row. This is the paper's
  ``l(a_i) = max_j w'_ij`` applied to columns, which matches far more pairs immediately.
* **Steps 5–6, equality subgraph and augmenting paths** — an edge is *tight* (in the equality
  subgraph) when ``C_ij - u_i - v_j == 0``. :func:`_augmenting_row_reduction` augments along
  tight edges cheaply (lowering one label per step, JV's "auction-like" phase), and
  :func:`_shortest_augmenting_path` grows a Hungarian tree from one free row: ``slack[j]`` is the
  smallest reduced cost from the tree to column ``j``; the tree grows by the column whose slack is
  the minimum ``delta`` (that edge becomes tight after the label adjustment), and the label
  adjustment "subtract ``delta`` from rows in the tree, add it to columns in the tree" is applied
  lazily once the path is found, as ``v_j -= delta - dist_j``. It is Dijkstra's algorithm on
  reduced costs: O(m) per tree column, O(n²·m) in all. The slack pass runs over dense arrays
  (no index lists), which the compiler turns into tight loops; that, plus the JV start, is what
  makes it faster than scipy's compacted loop (``benchmarks/bench_assignment.py``). The flip of
  the found path and the row reduction's step are :mod:`.augment`'s kernels, which the sparse
  solver shares (its module says why the row scans stay one per layout).
* **Step 7, extract the assignment** — ``col_of_row[i]`` is the column matched to row ``i``;
  row labels are recovered as ``u_i = C_{i, col_of_row[i]} - v_{col_of_row[i]}``.

Ties
----
Among equally good choices the solver keeps drones where they are: column reduction gives a
column to its diagonal row when that row ties for the column minimum, and a shortest-path search
prefers a free column among those tied for its start row's smallest reduced cost (as scipy's
solver does; only there, so the inner loop stays branch-light). On a constant
matrix this returns the identity, as scipy does (its ``test_constant_cost_matrix``); on other
ties the optimum found may still differ from scipy's, with the same total.

Warm start
----------
:func:`solve_warm` starts from a previous matching and column labels: it recomputes each row's
label ``u_i = min_j (C_ij - v_j)`` (which makes the labels feasible for the new matrix), keeps the
previous pairs that are still tight, frees the others and re-augments only those. The result is
the exact optimum, like a cold solve.

The hot loops are compiled with numba (``cache=True``, so later processes load the machine code
from ``__pycache__`` instead of compiling again).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from swarmshape.assignment.dense.augment import augment_path, reduction_step
from swarmshape.assignment.limits import SolverLimitError

__all__ = ["solve_cold", "solve_warm", "InfeasibleError"]

_UNASSIGNED = -1
_ARR_STEPS_PER_FREE_ROW = 4


class InfeasibleError(ValueError):
    """No perfect (row-saturating) matching uses only finite-cost pairs."""


@njit(cache=True)
def _column_reduction(cost, v, col_of_row, row_of_col, free_rows):
    """Initial column labels and matching (square, all-finite matrices); returns number of free rows."""
    n = cost.shape[0]
    argmin_row = np.empty(n, dtype=np.int64)
    for j in range(n):
        v[j] = np.inf
    for i in range(n):  # row-major pass: cache friendly
        for j in range(n):
            c = cost[i, j]
            if c < v[j] or (c == v[j] and i == j):  # ties go to the diagonal: no needless swaps
                v[j] = c
                argmin_row[j] = i
    unique = np.ones(n, dtype=np.bool_)
    for i in range(n):
        col_of_row[i] = _UNASSIGNED
    for j in range(n - 1, -1, -1):
        i = argmin_row[j]
        if col_of_row[i] == _UNASSIGNED:
            col_of_row[i] = j
            row_of_col[j] = i
        else:
            unique[i] = False
            row_of_col[j] = _UNASSIGNED
    n_free = 0
    for i in range(n):
        if col_of_row[i] == _UNASSIGNED:
            free_rows[n_free] = i
            n_free += 1
        elif unique[i]:
            # Reduction transfer: lower v of the matched column by the row's second-best slack.
            j_matched = col_of_row[i]
            best = np.inf
            for j in range(n):
                if j != j_matched:
                    reduced = cost[i, j] - v[j]
                    if reduced < best:
                        best = reduced
            if best < np.inf:
                v[j_matched] -= best
    return n_free


@njit(cache=True)
def _augmenting_row_reduction(cost, v, col_of_row, row_of_col, free_rows, n_free):
    """One JV augmenting-row-reduction sweep over the free rows; returns the new free-row count.

    Requires a finite square matrix. The sweep is capped at ``4 * n_free`` steps: on geometric
    costs JV's original cap (``n`` steps per free row) lets it cycle through tiny label decrements
    for longer than the shortest-path phase would take (measured: 0.39 s of 0.6 s at n = 1000).
    Each step (:func:`.augment.reduction_step`) gives a free row its best column.
    """
    n = cost.shape[0]
    no_costs = np.empty(0, dtype=np.float64)  # the dense layout keeps no matched costs
    current = 0
    n_new_free = 0
    steps = 0
    while current < n_free:
        steps += 1
        i_free = free_rows[current]
        current += 1
        j1 = 0
        best1 = cost[i_free, 0] - v[0]
        j2 = -1
        best2 = np.inf
        for j in range(1, n):
            reduced = cost[i_free, j] - v[j]
            if reduced < best2:
                if reduced >= best1:
                    best2 = reduced
                    j2 = j
                else:
                    best2 = best1
                    best1 = reduced
                    j2 = j1
                    j1 = j
        current, n_new_free = reduction_step(i_free, j1, j2, best1, best2, 0.0, 0.0, v, col_of_row, row_of_col,
                                             no_costs, free_rows, current, n_new_free,
                                             steps < _ARR_STEPS_PER_FREE_ROW * n_free)
    return n_new_free


@njit(cache=True)
def _shortest_augmenting_path(cost, v, col_of_row, row_of_col, start_row, slack, v_open, dist, parent, tree,
                              no_costs):
    """Grow a Hungarian tree from ``start_row`` and augment; False if no finite path exists.

    Dijkstra on reduced costs with dense arrays: ``slack[j]`` is the smallest reduced cost from the
    tree to an unreached column ``j`` (``+inf`` once ``j`` is in the tree); ``v_open`` equals ``v``
    on unreached columns and ``-inf`` on tree columns, so one branch-light pass over all columns
    both relaxes the slacks and finds the next minimum ``delta``.
    """
    m = cost.shape[1]
    delta = np.inf
    j_min = -1
    for j in range(m):
        v_open[j] = v[j]
        s = cost[start_row, j] - v[j]
        slack[j] = s
        parent[j] = start_row
        if s < delta or (s == delta and delta < np.inf and row_of_col[j] < 0 <= row_of_col[j_min]):
            delta = s
            j_min = j
    n_tree = 0
    while True:
        if j_min < 0:
            return False  # every remaining slack is +inf: no finite augmenting path
        if row_of_col[j_min] < 0:
            break  # reached a free column: augment
        # Column j_min joins the tree at distance delta; scan its matched row. A tree column never
        # joins again (its slack is +inf), so the tree holds at most m - 1 matched columns.
        if n_tree >= m:
            raise SolverLimitError("dense Kuhn-Munkres: the shortest-path tree outgrew the columns")
        dist[j_min] = delta
        tree[n_tree] = j_min
        n_tree += 1
        slack[j_min] = np.inf
        v_open[j_min] = -np.inf
        i = row_of_col[j_min]
        offset = cost[i, j_min] - v[j_min] - delta
        delta = np.inf
        j_min = -1
        for j in range(m):
            reduced = cost[i, j] - v_open[j] - offset
            s = slack[j]
            if reduced < s:
                slack[j] = reduced
                parent[j] = i
                s = reduced
            if s < delta:
                delta = s
                j_min = j
    # Label adjustment (the paper's Step 6), applied once: every tree column's label drops by
    # how much closer it was than the final distance; tree rows rise implicitly (u = C - v).
    for k in range(n_tree):
        j = tree[k]
        v[j] -= delta - dist[j]
    augment_path(j_min, start_row, parent, col_of_row, row_of_col, no_costs, no_costs)
    return True


@njit(cache=True)
def _augment_all(cost, v, col_of_row, row_of_col, free_rows, n_free):
    """Run the shortest-augmenting-path phase for every free row; False if infeasible."""
    m = cost.shape[1]
    slack = np.empty(m, dtype=np.float64)
    v_open = np.empty(m, dtype=np.float64)
    dist = np.empty(m, dtype=np.float64)
    parent = np.empty(m, dtype=np.int64)
    tree = np.empty(m, dtype=np.int64)
    no_costs = np.empty(0, dtype=np.float64)  # the dense layout keeps no matched costs
    for k in range(n_free):
        ok = _shortest_augmenting_path(
            cost, v, col_of_row, row_of_col, free_rows[k], slack, v_open, dist, parent, tree, no_costs
        )
        if not ok:
            return False
    return True


@njit(cache=True)
def _solve_cold_core(cost, use_reduction, v, col_of_row, row_of_col):
    n = cost.shape[0]
    free_rows = np.empty(n, dtype=np.int64)
    if use_reduction:
        n_free = _column_reduction(cost, v, col_of_row, row_of_col, free_rows)
        if n_free > 0:
            n_free = _augmenting_row_reduction(cost, v, col_of_row, row_of_col, free_rows, n_free)
    else:
        for i in range(n):
            free_rows[i] = i
            col_of_row[i] = _UNASSIGNED
        for j in range(cost.shape[1]):
            v[j] = 0.0
            row_of_col[j] = _UNASSIGNED
        n_free = n
    return _augment_all(cost, v, col_of_row, row_of_col, free_rows, n_free)


@njit(cache=True)
def _row_labels(cost, v, col_of_row):
    n = cost.shape[0]
    u = np.empty(n, dtype=np.float64)
    for i in range(n):
        j = col_of_row[i]
        u[i] = cost[i, j] - v[j]
    return u


#: From this many entries the warm repair's pass over the matrix runs on the worker threads
#: (below it waking them costs more than the pass: a 120 × 120 warm solve took 2× longer)
PARALLEL_MIN_ENTRIES = 1 << 18


@njit(cache=True, inline="always")
def _least_reduced_of_row(cost, v, i, best, finite):
    """``best[i] = min_j (C_ij - v_j)``; ``finite[i]``: every entry of row ``i`` is finite (read in
    the same pass: ``c * 0`` is NaN for ``±inf`` and NaN, 0 otherwise)."""
    least = np.inf
    zero = 0.0
    for j in range(cost.shape[1]):
        c = cost[i, j]
        reduced = c - v[j]
        if reduced < least:
            least = reduced
        zero += c * 0.0
    best[i] = least
    finite[i] = zero == 0.0


def _row_least_reduced(cost, v):
    """Each row's least reduced cost ``min_j (C_ij - v_j)`` and whether the row is all finite
    (:func:`_least_reduced_of_row`), on the worker threads from ``PARALLEL_MIN_ENTRIES`` entries."""
    best = np.empty(cost.shape[0])
    finite = np.empty(cost.shape[0], dtype=np.bool_)
    rows = _least_reduced_parallel if cost.size >= PARALLEL_MIN_ENTRIES else _least_reduced_serial
    rows(cost, v, best, finite)
    return best, finite


@njit(cache=True, parallel=True)
def _least_reduced_parallel(cost, v, best, finite):
    for i in prange(cost.shape[0]):
        _least_reduced_of_row(cost, v, i, best, finite)


@njit(cache=True)
def _least_reduced_serial(cost, v, best, finite):
    for i in range(cost.shape[0]):
        _least_reduced_of_row(cost, v, i, best, finite)


@njit(cache=True)
def _release_loose_pairs(cost, v, col_of_row, row_of_col, rtol, best):
    """Warm start repair: free every row whose matched edge is no longer tight.

    A matched row ``i`` stays only if ``C[i, col] - v[col] == min_j (C_ij - v_j)`` (``best[i]``,
    from :func:`_row_least_reduced`; to a relative tolerance), i.e. its label ``u_i`` can be set so
    the pair lies in the equality subgraph while all labels stay feasible. Returns the free rows
    and their count.
    """
    n = cost.shape[0]
    free_rows = np.empty(n, dtype=np.int64)
    n_free = 0
    for i in range(n):
        j_matched = col_of_row[i]
        keep = False
        if j_matched >= 0:
            matched = cost[i, j_matched] - v[j_matched]
            # a pair that became forbidden (+inf) is never kept: inf - best <= inf would keep it
            keep = matched < np.inf and matched - best[i] <= rtol * (abs(best[i]) + abs(matched) + 1.0)
        if not keep:
            if j_matched >= 0:
                row_of_col[j_matched] = _UNASSIGNED
            col_of_row[i] = _UNASSIGNED
            free_rows[n_free] = i
            n_free += 1
    return free_rows, n_free


def solve_cold(cost: np.ndarray):
    """Minimum-cost assignment of every row of ``cost`` (n <= m), from scratch.

    Parameters
    ----------
    cost : (n, m) float64 C-contiguous ndarray, n <= m
        Finite costs or ``+inf`` (forbidden pair).

    Returns
    -------
    col_of_row : (n,) int64 ndarray
        Column matched to each row.
    row_labels, col_labels : (n,) and (m,) float64 ndarrays
        Dual potentials ``u, v`` with ``u_i + v_j <= C_ij`` and equality on matched pairs; for
        ``n < m`` the labels of unmatched columns are 0 and every column label is <= 0.

    Raises
    ------
    InfeasibleError
        If no assignment of every row uses only finite entries.
    """
    n, m = cost.shape
    v = np.zeros(m)
    col_of_row = np.full(n, _UNASSIGNED, dtype=np.int64)
    row_of_col = np.full(m, _UNASSIGNED, dtype=np.int64)
    # JV's column reduction and row reduction assume a square, all-finite matrix; otherwise
    # start from zero labels (still exact, as in Crouse's rectangular shortest-path method).
    use_reduction = n == m and n > 1 and bool(np.isfinite(cost).all())
    if not _solve_cold_core(cost, use_reduction, v, col_of_row, row_of_col):
        raise InfeasibleError("cost matrix is infeasible")
    return col_of_row, _row_labels(cost, v, col_of_row), v


def solve_warm(cost: np.ndarray, col_of_row: np.ndarray, col_labels: np.ndarray, rtol: float = 1e-12):
    """Minimum-cost assignment of every row of ``cost`` starting from a previous solution.

    Parameters
    ----------
    cost : (n, m) float64 C-contiguous ndarray, n <= m
    col_of_row : (n,) int ndarray
        Previous matching (``-1`` for rows without a column); not modified.
    col_labels : (m,) float ndarray
        Previous column labels ``v``; not modified.
    rtol : float
        Relative tolerance below which a previous pair still counts as tight.

    Returns
    -------
    Same as :func:`solve_cold`, plus the number of rows that had to be re-augmented.

    Notes
    -----
    A rectangular problem (n < m) is padded with ``m - n`` zero-cost rows, which take the empty
    columns, so that freeing a pair never forces other labels back to 0. Its column labels are
    then shifted by their maximum (the label of every empty column), which gives the rectangular
    duals (empty columns at 0, all <= 0) without changing any reduced cost of a real row.
    """
    n, m = cost.shape
    col_of_row = np.array(col_of_row, dtype=np.int64)
    v = np.array(col_labels, dtype=np.float64)
    if n < m:
        padded = np.zeros((m, m))
        padded[:n] = cost
        taken = np.zeros(m, dtype=bool)
        taken[col_of_row[col_of_row >= 0]] = True
        padded_match = np.full(m, _UNASSIGNED, dtype=np.int64)
        padded_match[:n] = col_of_row
        padded_match[n:] = np.nonzero(~taken)[0][: m - n]
        match, u, v, n_reaugmented = solve_warm(padded, padded_match, v, rtol)
        shift = v.max()
        return match[:n], u[:n] + shift, v - shift, n_reaugmented
    row_of_col = np.full(m, _UNASSIGNED, dtype=np.int64)
    matched = col_of_row >= 0
    row_of_col[col_of_row[matched]] = np.nonzero(matched)[0]
    best, finite = _row_least_reduced(cost, v)
    free_rows, n_free = _release_loose_pairs(cost, v, col_of_row, row_of_col, rtol, best)
    n_reaugmented = int(n_free)
    if n_free > 0 and n > 1 and bool(finite.all()):
        n_free = _augmenting_row_reduction(cost, v, col_of_row, row_of_col, free_rows, n_free)
    if not _augment_all(cost, v, col_of_row, row_of_col, free_rows, n_free):
        raise InfeasibleError("cost matrix is infeasible")
    return col_of_row, _row_labels(cost, v, col_of_row), v, n_reaugmented
