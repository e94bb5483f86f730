"""Kuhn–Munkres on a sparse graph: shortest augmenting paths with a heap (JV / LAPMOD style).

The same labels and the same Dijkstra on reduced costs as :mod:`~swarmshape.assignment.dense.km`, but
over the candidate edges of each row only (CSR arrays), with a binary heap instead of a dense
slack scan, and with every per-search array reset only where the search touched it. A search
from one free row therefore costs O(E_touched log E_touched), not O(M): what makes 16,000-drone
problems tractable. Square problems only (n == m); everything here trusts its inputs.

Labels: ``v`` (columns) is kept explicitly; a matched row's label is implicit,
``u_i = C[i, col_of_row[i]] - v[col_of_row[i]]``. Invariant (dual feasibility on the graph):
for every edge ``(i, j)`` of a matched row, ``C_ij - v_j >= u_i``.

What is shared with the dense solver, and why the rest is not: the augmentation along the found
path and the augmenting row reduction's step are one kernel each
(:mod:`swarmshape.assignment.dense.augment`; this layout also records the matched edge's cost).
The scans of a row — in the column reduction, the row reduction's search for a row's two best
columns, the warm-start repair and the Dijkstra — are written once per layout on purpose: the dense loops run over
``cost[i, :]`` with no index array (the branch-light slack pass over all columns that makes the
dense solver faster than scipy's, see its module), these over a row's CSR slice
``indices[indptr[i]:indptr[i + 1]]`` with a heap and reset-where-touched arrays (what makes a
search O(E_touched log E_touched) instead of O(M)). Giving the dense solver CSR arrays (every
column listed) would add an index load per entry to its hottest loop; giving this one a dense
row would make it O(M) per search and need the N×M matrix.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmshape.assignment.dense import augment_path, reduction_step
from swarmshape.assignment.sparse.auction import auction_start

__all__ = ["sparse_solve"]

ROW_REDUCTION_STEPS = 4  # JV augmenting row reduction before the shortest paths (0: off)
#: A solve of at least this many rows with more than ``AUCTION_FREED_SHARE`` of them free (a cold
#: solve, a coarse start's labels, a warm start the new edges broke) starts with the ε-scaling
#: auction of :mod:`.auction`, whose matching and labels the warm path then finishes exactly.
#: Measured (``solve_geometric``, grid to sphere and Experiment 1, both objectives): 0.6-0.8 of
#: the time from 200 rows, 0.3-0.6 from 700, no gain at 100 and up to 2.6 times slower at 50
AUCTION_MIN_ROWS = 200
#: Measured on 24 solves at 16,000 rows (:mod:`.auction`): 0.5 gave 12.5 s, 0.7-0.9 13.0-14.1 s
AUCTION_FREED_SHARE = 0.5


@njit(cache=True, inline="always")
def _push(heap_key, heap_item, size, key, item):
    k = size
    heap_key[k] = key
    heap_item[k] = item
    while k > 0:
        parent = (k - 1) >> 1
        if heap_key[parent] <= key:
            break
        heap_key[k] = heap_key[parent]
        heap_item[k] = heap_item[parent]
        k = parent
    heap_key[k] = key
    heap_item[k] = item
    return size + 1


@njit(cache=True, inline="always")
def _pop(heap_key, heap_item, size):
    """Remove the root; returns the new size (the root was read by the caller). The sift-down
    descends a level per pass, so it ends within ``log2(size)`` passes."""
    size -= 1
    key = heap_key[size]
    item = heap_item[size]
    k = 0
    while True:
        child = 2 * k + 1
        if child >= size:
            break
        if child + 1 < size and heap_key[child + 1] < heap_key[child]:
            child += 1
        if heap_key[child] >= key:
            break
        heap_key[k] = heap_key[child]
        heap_item[k] = heap_item[child]
        k = child
    if size > 0:
        heap_key[k] = key
        heap_item[k] = item
    return size


@njit(cache=True, inline="always")
def _scan_row(i, base, indptr, indices, data, v, dist, scanned, pred, pred_cost, touched, n_touched,
              heap_key, heap_item, size):
    """Relax the edges of row ``i`` reached at distance offset ``base``; returns (heap size, touched).

    Every row is scanned at most once per search, so at most E entries are ever pushed and the
    heap (capacity E + 1) cannot overflow.
    """
    for e in range(indptr[i], indptr[i + 1]):
        j = indices[e]
        if scanned[j]:
            continue
        d = base + data[e] - v[j]
        if d < dist[j]:
            if dist[j] == np.inf:
                touched[n_touched] = j
                n_touched += 1
            dist[j] = d
            pred[j] = i
            pred_cost[j] = data[e]
            size = _push(heap_key, heap_item, size, d, j)
    return size, n_touched


@njit(cache=True)
def _augment_from(start, indptr, indices, data, v, col_of_row, row_of_col, matched_cost,
                  dist, scanned, pred, pred_cost, touched, heap_key, heap_item):
    """One Dijkstra from the free row ``start``; augments and updates ``v``. False if no path."""
    size, n_touched = _scan_row(start, 0.0, indptr, indices, data, v, dist, scanned, pred, pred_cost, touched, 0,
                                heap_key, heap_item, 0)
    sink = -1
    delta = 0.0
    while size > 0:
        d = heap_key[0]
        j = heap_item[0]
        size = _pop(heap_key, heap_item, size)
        if scanned[j] or d > dist[j]:
            continue
        scanned[j] = True
        i = row_of_col[j]
        if i < 0:
            sink = j
            delta = d
            break
        size, n_touched = _scan_row(i, d - (matched_cost[i] - v[j]), indptr, indices, data, v, dist, scanned, pred,
                                    pred_cost, touched, n_touched, heap_key, heap_item, size)
    if sink < 0:
        return False, n_touched
    for k in range(n_touched):  # label update of the scanned columns (the paper's Step 6)
        j = touched[k]
        if scanned[j] and j != sink:
            v[j] -= delta - dist[j]
    augment_path(sink, start, pred, col_of_row, row_of_col, pred_cost, matched_cost)
    return True, n_touched


@njit(cache=True)
def _augment_rows(free_rows, indptr, indices, data, v, col_of_row, row_of_col, matched_cost):
    m = v.size
    dist = np.full(m, np.inf)
    scanned = np.zeros(m, dtype=np.bool_)
    pred = np.empty(m, dtype=np.int64)
    pred_cost = np.empty(m)
    touched = np.empty(m, dtype=np.int64)
    heap_key = np.empty(indices.size + 1)
    heap_item = np.empty(indices.size + 1, dtype=np.int64)
    for k in range(free_rows.size):
        ok, n_touched = _augment_from(free_rows[k], indptr, indices, data, v, col_of_row, row_of_col,
                                      matched_cost, dist, scanned, pred, pred_cost, touched, heap_key, heap_item)
        for t in range(n_touched):
            j = touched[t]
            dist[j] = np.inf
            scanned[j] = False
        if not ok:
            return False
    return True


@njit(cache=True)
def _column_reduction(n, indptr, indices, data, v, col_of_row, row_of_col, matched_cost):
    """v_j = min over column j's edges; each column's arg-min row takes it if still free."""
    argmin = np.full(n, -1, dtype=np.int64)
    best_cost = np.empty(n)
    for j in range(n):
        v[j] = np.inf
    for i in range(n):
        for e in range(indptr[i], indptr[i + 1]):
            j = indices[e]
            c = data[e]
            if c < v[j] or (c == v[j] and i == j):
                v[j] = c
                argmin[j] = i
                best_cost[j] = c
    for j in range(n):
        if v[j] == np.inf:
            v[j] = 0.0
            continue
        i = argmin[j]
        if col_of_row[i] < 0:
            col_of_row[i] = j
            row_of_col[j] = i
            matched_cost[i] = best_cost[j]


@njit(cache=True)
def _repair(indptr, indices, data, v, col_of_row, row_of_col, matched_cost, rtol):
    """Free every matched row whose matched edge is no longer its best reduced edge; returns them."""
    n = col_of_row.size
    free = np.empty(n, dtype=np.int64)
    n_free = 0
    for i in range(n):
        j_matched = col_of_row[i]
        best = np.inf
        own = np.inf
        for e in range(indptr[i], indptr[i + 1]):
            j = indices[e]
            reduced = data[e] - v[j]
            if reduced < best:
                best = reduced
            if j == j_matched:
                own = reduced
                matched_cost[i] = data[e]
        # own stays +inf when the matched pair is not an edge (any more): never kept
        keep = j_matched >= 0 and own < np.inf and own - best <= rtol * (abs(best) + abs(own) + 1.0)
        if not keep:
            if j_matched >= 0:
                row_of_col[j_matched] = -1
                col_of_row[i] = -1
            free[n_free] = i
            n_free += 1
    return free[:n_free]


@njit(cache=True)
def _augmenting_row_reduction(free_rows, indptr, indices, data, v, col_of_row, row_of_col, matched_cost, steps_per_row):
    """JV's auction-like phase on the graph: a free row takes its best column and lowers that
    column's label by the gap to its second best (so the edge stays tight); a row it displaces
    is free again. Capped at ``steps_per_row`` steps per free row; returns the rows still free."""
    rows = free_rows.copy()
    n_free = rows.size
    current = 0
    n_new_free = 0
    steps = 0
    cap = steps_per_row * n_free
    while current < n_free:
        steps += 1
        i = rows[current]
        current += 1
        j1 = -1
        j2 = -1
        best1 = np.inf
        best2 = np.inf
        cost1 = 0.0
        cost2 = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            j = indices[e]
            reduced = data[e] - v[j]
            if reduced < best2:
                if reduced >= best1:
                    best2, j2, cost2 = reduced, j, data[e]
                else:
                    best2, j2, cost2 = best1, j1, cost1
                    best1, j1, cost1 = reduced, j, data[e]
        if j1 < 0:
            continue  # a row without edges: the augmentation phase reports it
        current, n_new_free = reduction_step(i, j1, j2, best1, best2, cost1, cost2, v, col_of_row, row_of_col,
                                             matched_cost, rows, current, n_new_free, steps < cap)
    return rows[:n_new_free].copy()


def _csr(n, rows, cols, costs):
    if rows.size and not bool(np.all(rows[1:] >= rows[:-1])):  # callers mostly pass sorted keys
        order = np.argsort(rows, kind="stable")  # rows grouped; columns within a row keep their order
        rows, cols, costs = rows[order], cols[order], costs[order]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    return indptr, np.ascontiguousarray(cols, dtype=np.int64), np.ascontiguousarray(costs, dtype=np.float64)


def sparse_solve(n, rows, cols, costs, warm=None, rtol=1e-12):
    """Minimum-cost perfect matching of an ``n × n`` problem given only as edges.

    Parameters
    ----------
    n : int
    rows, cols : (E,) int — the candidate edges (distinct pairs)
    costs : (E,) float — their costs
    warm : (col_of_row, v), optional — a previous matching (-1 allowed) and column labels for
        the same rows and columns; pairs that stopped being tight are freed and re-augmented.

    Returns
    -------
    col_of_row : (n,) int64, v : (n,) float64, u : (n,) float64, n_augmented : int (rows that
        were free or freed, before the row reduction and the shortest paths took them; after the
        auction start, the rows it left to them) or ``None`` when the graph has no perfect matching.
    """
    indptr, indices, data = _csr(n, np.asarray(rows, np.int64), np.asarray(cols, np.int64), np.asarray(costs, float))
    row_of_col = np.full(n, -1, dtype=np.int64)
    matched_cost = np.zeros(n)
    if warm is None:
        col_of_row = np.full(n, -1, dtype=np.int64)
        v = np.empty(n)
        _column_reduction(n, indptr, indices, data, v, col_of_row, row_of_col, matched_cost)
        free = np.nonzero(col_of_row < 0)[0]
    else:
        col_of_row = np.array(warm[0], dtype=np.int64)
        v = np.array(warm[1], dtype=np.float64)
        matched = col_of_row >= 0
        row_of_col[col_of_row[matched]] = np.nonzero(matched)[0]
        free = _repair(indptr, indices, data, v, col_of_row, row_of_col, matched_cost, rtol)
    if n >= AUCTION_MIN_ROWS and free.size > AUCTION_FREED_SHARE * n:
        start = auction_start(indptr, indices, data, v, col_of_row)
        if start is not None:  # else (no perfect matching, or past the bid cap) the shortest paths decide
            col_of_row, v = start[0], start[1]
            row_of_col[col_of_row] = np.arange(n)
            free = _repair(indptr, indices, data, v, col_of_row, row_of_col, matched_cost, rtol)
    n_freed = int(free.size)
    if free.size and ROW_REDUCTION_STEPS:
        free = _augmenting_row_reduction(free, indptr, indices, data, v, col_of_row, row_of_col, matched_cost,
                                         ROW_REDUCTION_STEPS)
    if not _augment_rows(free, indptr, indices, data, v, col_of_row, row_of_col, matched_cost):
        return None
    u = matched_cost - v[col_of_row]
    return col_of_row, v, u, n_freed

