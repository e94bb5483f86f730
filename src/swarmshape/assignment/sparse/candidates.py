"""The candidate graph of the sparse solvers: which (row, column) pairs it holds, as sorted keys.

A graph over ``size`` columns is a sorted array of distinct int64 keys ``row * size + column``;
the solvers (:mod:`.scale`, :mod:`.rectangular`) build the first one from the pairs below and
grow it with the pairs their certificate finds violated (:func:`join_pairs`).

* :func:`knn_pairs` — each row's ``k`` nearest columns and each column's ``k`` nearest rows;
* :func:`normalised` — a point set centred and scaled to unit RMS radius (its nearest neighbours
  then cover a formation far from the swarm on every side, not just its near one);
* :func:`rank_pairs` — the row of rank ``r`` along x (y, z) to the column of rank ``floor(r m / n)``:
  three injective maps, so the graph always holds a row-saturating matching;
* :func:`neighbour_partner_pairs` — the partners of each point's neighbours in the last matching;
* :func:`seed_pairs`, :func:`extended_state` — a given matching's pairs, completed on the empty
  columns by dummy rows (numbered from ``n``).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

__all__ = ["extended_state", "join_pairs", "knn_pairs", "neighbour_partner_pairs", "normalised", "rank_pairs",
           "restrict", "row_keys", "seed_pairs", "unique_sorted", "pair_lengths", "pair_kernel",
           "pair_squared_lengths"]


def normalised(points):
    """``points`` (K, 3) centred on their mean and scaled to RMS radius 1 (unitless)."""
    centred = points - points.mean(axis=0)
    radius = np.sqrt(np.einsum("ij,ij->i", centred, centred).mean())
    return centred / max(radius, 1e-12)


def knn_pairs(rows, columns, k):
    """Each row's ``k`` nearest columns and each column's ``k`` nearest rows (k-d trees).

    Returns the pairs' rows and columns, and each row's distance to its k-th nearest column (m):
    a lower bound on its distance to every column outside its candidates.
    """
    n, m = rows.shape[0], columns.shape[0]
    k_columns, k_rows = min(k, m), min(k, n)
    distance, near_column = cKDTree(columns).query(rows, k=k_columns, workers=-1)
    _, near_row = cKDTree(rows).query(columns, k=k_rows, workers=-1)
    pair_rows = np.concatenate([np.repeat(np.arange(n), k_columns), near_row.reshape(-1)])
    pair_cols = np.concatenate([near_column.reshape(-1), np.repeat(np.arange(m), k_rows)])
    return pair_rows, pair_cols, distance.reshape(n, k_columns)[:, -1]


def rank_pairs(rows, columns):
    """The row of rank ``r`` to the column of rank ``floor(r m / n)`` along x, y and z (n <= m).

    Three injective maps (perfect matchings when ``n == m``), so a graph holding them always has
    a row-saturating matching.
    """
    n, m = rows.shape[0], columns.shape[0]
    take = (np.arange(n) * m) // n
    row_order = np.argsort(rows, axis=0, kind="stable")
    col_order = np.argsort(columns, axis=0, kind="stable")
    return row_order.T.reshape(-1), col_order[take].T.reshape(-1)


def neighbour_partner_pairs(drone_near, slot_near, col_of_row):
    """Edges ``(i, σ(i'))`` for each drone ``i'`` near ``i`` and ``(σ⁻¹(j'), j)`` for each slot
    ``j'`` near ``j`` (square problems): the optimal map moves neighbours to neighbours, so these
    hold most swaps."""
    n = col_of_row.size
    row_of_col = np.empty(n, dtype=np.int64)
    row_of_col[col_of_row] = np.arange(n)
    k = drone_near.shape[1]
    rows = np.concatenate([np.repeat(np.arange(n), k), row_of_col[slot_near].reshape(-1)])
    cols = np.concatenate([col_of_row[drone_near].reshape(-1), np.repeat(np.arange(n), k)])
    return rows, cols


@njit(cache=True)
def _row_keys(size, first, extra):
    n, k = extra.shape
    keys = np.empty(n * (k + 1), dtype=np.int64)
    row = np.empty(k + 1, dtype=np.int64)
    count = 0
    for i in range(n):
        width = 0
        for q in range(-1, k):
            j = first[i] if q < 0 else extra[i, q]
            if j < 0:
                continue
            at = width  # insertion into the row's sorted, distinct columns
            while at > 0 and row[at - 1] > j:
                at -= 1
            if at > 0 and row[at - 1] == j:
                continue
            for r in range(width, at, -1):
                row[r] = row[r - 1]
            row[at] = j
            width += 1
        for r in range(width):
            keys[count] = i * size + row[r]
            count += 1
    return keys[:count]


def row_keys(size, first, extra):
    """Sorted distinct keys ``i * size + j`` of each row's column ``first[i]`` and columns
    ``extra[i, :]`` (entries < 0 skipped): rows come in order, so no global sort is needed."""
    return _row_keys(int(size), np.asarray(first, np.int64), np.ascontiguousarray(extra, dtype=np.int64))


@njit(cache=True)
def _pair_costs(rows, cols, a, b, kind):
    """``kind`` 0: lengths, 1: the centred kernel, 2: squared lengths. Sums in the order
    ``(x + z) + y``, numpy's ``einsum("ij,ij->i")`` order here (bit-identical to it)."""
    out = np.empty(rows.size)
    for e in range(rows.size):
        i, j = rows[e], cols[e]
        if kind == 1:
            out[e] = -2.0 * ((a[i, 0] * b[j, 0] + a[i, 2] * b[j, 2]) + a[i, 1] * b[j, 1])
        else:
            dx, dy, dz = a[i, 0] - b[j, 0], a[i, 1] - b[j, 1], a[i, 2] - b[j, 2]
            squared = (dx * dx + dz * dz) + dy * dy
            out[e] = squared if kind == 2 else np.sqrt(squared)
    return out


def pair_lengths(rows, cols, a, b):
    """``|a[rows] - b[cols]|`` (m), pair by pair, without gathering the points."""
    return _pair_costs(np.asarray(rows, np.int64), np.asarray(cols, np.int64), np.ascontiguousarray(a, float),
                       np.ascontiguousarray(b, float), 0)


def pair_squared_lengths(rows, cols, a, b):
    """``|a[rows] - b[cols]|²`` (m²), pair by pair, without gathering the points."""
    return _pair_costs(np.asarray(rows, np.int64), np.asarray(cols, np.int64), np.ascontiguousarray(a, float),
                       np.ascontiguousarray(b, float), 2)


def pair_kernel(rows, cols, a, b):
    """The centred squared kernel ``-2 a[rows]·b[cols]`` (m²), pair by pair (see :func:`.costs.centred_terms`)."""
    return _pair_costs(np.asarray(rows, np.int64), np.asarray(cols, np.int64), np.ascontiguousarray(a, float),
                       np.ascontiguousarray(b, float), 1)


def unique_sorted(keys):
    """Sorted distinct values of an int64 array (a sort and a mask: faster than np.unique here)."""
    keys = np.sort(keys)
    return keys[np.concatenate(([True], keys[1:] != keys[:-1]))] if keys.size else keys


def _not_in(keys, sorted_set):
    """The distinct ``keys`` that are not in ``sorted_set`` (sorted distinct int64)."""
    keys = unique_sorted(keys)
    at = np.searchsorted(sorted_set, keys)
    at = np.minimum(at, max(sorted_set.size - 1, 0))
    return keys[sorted_set[at] != keys] if sorted_set.size else keys


def join_pairs(pairs, keys, stats):
    """``pairs`` (sorted distinct keys) with the new ones among ``keys``, or None if none is new.

    Counts the new keys in ``stats["added"]``.
    """
    new = _not_in(keys, pairs)
    if new.size == 0:
        return None
    stats["added"] += int(new.size)
    return unique_sorted(np.concatenate([pairs, new]))


def restrict(pairs, rows, cols, costs, limit):
    """The edges no longer than ``limit`` (all of them when ``limit`` is None)."""
    if limit is None:
        return pairs, rows, cols, costs
    allowed = costs <= limit
    return pairs[allowed], rows[allowed], cols[allowed], costs[allowed]


def extended_state(col_of_row, n_columns):
    """A real rows' matching completed with dummy rows on the empty columns (for warm starts)."""
    col_of_row = np.asarray(col_of_row, dtype=np.int64)
    empty = np.ones(n_columns, dtype=bool)
    empty[col_of_row[col_of_row >= 0]] = False
    return np.concatenate([col_of_row, np.nonzero(empty)[0]])


def seed_pairs(pairs, seed, size):
    """``pairs`` with those of the matching ``seed`` (the real rows' columns), completed by dummies."""
    return unique_sorted(np.concatenate([pairs, np.arange(size) * size + extended_state(seed, size)]))
