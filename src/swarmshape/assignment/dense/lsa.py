"""``linear_sum_assignment`` with exactly scipy's semantics, solved by our Kuhn–Munkres."""

from __future__ import annotations

import numpy as np

from swarmshape.assignment.dense import km

__all__ = ["linear_sum_assignment", "as_cost_matrix", "solve_oriented"]


#: Largest finite |cost| accepted: the labels and reduced costs ``C - u - v`` stay far from
#: float64 overflow (1.8e308; a 2 × 2 matrix at 1e308 gave a wrong matching before this check)
MAX_ABS_COST = 1e307


def as_cost_matrix(cost_matrix, *, maximize: bool = False, name: str = "cost matrix") -> np.ndarray:
    """Validate ``cost_matrix`` and return it as a C-contiguous float64 matrix to *minimise*.

    Accepts bool, integer and float input. ``+inf`` marks a forbidden pair (``-inf`` when
    maximising). Raises ``ValueError`` naming the first bad entry for NaN, the wrong infinity or
    a finite entry beyond ``±MAX_ABS_COST``, ``ValueError`` for a non-2-D array and
    ``TypeError`` for non-numeric data (as scipy does).
    """
    array = np.asarray(cost_matrix)
    if array.ndim != 2:
        raise ValueError(f"expected a matrix (2-D array), got a {array.ndim}-D array")
    if array.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be numeric (bool, integer or float), got dtype {array.dtype}")
    cost = np.array(array, dtype=np.float64, order="C", copy=True)
    if maximize:
        np.negative(cost, out=cost)
    bad = np.isnan(cost) | (cost == -np.inf)
    if bad.any():
        i, j = (int(k) for k in np.argwhere(bad)[0])
        kind = "NaN" if np.isnan(cost[i, j]) else ("+inf" if maximize else "-inf")
        raise ValueError(f"{name} contains {kind} at ({i}, {j}); only finite values and "
                         f"{'-inf' if maximize else '+inf'} (forbidden pair) are allowed")
    huge = np.isfinite(cost) & (np.abs(cost) > MAX_ABS_COST)
    if huge.any():
        i, j = (int(k) for k in np.argwhere(huge)[0])
        raise ValueError(f"{name} has {float(array[i, j]):g} at ({i}, {j}); finite entries must be within "
                         f"±{MAX_ABS_COST:g} (beyond it the solver's labels and reduced costs can overflow)")
    return cost


def solve_oriented(cost: np.ndarray, warm=None):
    """Minimum-cost matching of a validated ``(n, m)`` matrix, in whichever orientation it has.

    The solver needs ``n <= m``, so a taller matrix is solved transposed and mapped back.

    Parameters
    ----------
    cost : (n, m) float64 C-contiguous ndarray
    warm : (col_of_row, row_labels, col_labels), optional
        A previous result of this function for a matrix of the same shape: ``col_of_row`` (n,)
        with -1 for unmatched rows, and the labels of rows and columns.

    Returns
    -------
    col_of_row : (n,) int64 — column of each row, -1 where unmatched (only when n > m)
    row_labels, col_labels : (n,), (m,) float64 — dual potentials
    n_reaugmented : int — rows (of the solved orientation) that were augmented

    Raises :class:`~swarmshape.assignment.dense.km.InfeasibleError`.
    """
    n, m = cost.shape
    transposed = n > m
    inner = np.ascontiguousarray(cost.T) if transposed else cost
    if warm is None:
        match, inner_rows, inner_cols = km.solve_cold(inner)
        n_reaugmented = inner.shape[0]
    else:
        col_of_row, row_labels, col_labels = warm
        if transposed:
            previous = np.full(m, -1, dtype=np.int64)
            matched = col_of_row >= 0
            previous[col_of_row[matched]] = np.nonzero(matched)[0]
            match, inner_rows, inner_cols, n_reaugmented = km.solve_warm(inner, previous, row_labels)
        else:
            match, inner_rows, inner_cols, n_reaugmented = km.solve_warm(inner, col_of_row, col_labels)
    if not transposed:
        return match, inner_rows, inner_cols, n_reaugmented
    col_of_row = np.full(n, -1, dtype=np.int64)
    col_of_row[match] = np.arange(m)
    return col_of_row, inner_cols, inner_rows, n_reaugmented


def linear_sum_assignment(cost_matrix, maximize: bool = False):
    """Solve the linear sum assignment problem (drop-in for ``scipy.optimize``'s).

    Finds ``col_ind`` such that ``sum(cost_matrix[row_ind, col_ind])`` is minimal (maximal when
    ``maximize``) over all matchings that assign ``min(n_rows, n_cols)`` rows, each to a distinct
    column.

    Parameters
    ----------
    cost_matrix : (n, m) array_like of bool, int or float
        ``+inf`` entries (``-inf`` when maximising) are forbidden pairs.
    maximize : bool, default False

    Returns
    -------
    row_ind, col_ind : (min(n, m),) int64 ndarrays
        Matched pairs, with ``row_ind`` sorted.

    Raises
    ------
    ValueError
        Not 2-D; NaN or the wrong infinity; no matching avoids every forbidden pair.
    TypeError
        Non-numeric input.

    Examples
    --------
    >>> linear_sum_assignment([[4, 1, 3], [2, 0, 5], [3, 2, 2]])
    (array([0, 1, 2]), array([1, 0, 2]))
    """
    cost = as_cost_matrix(cost_matrix, maximize=maximize)
    n, m = cost.shape
    if n == 0 or m == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    col_of_row = solve_oriented(cost)[0]
    rows = np.nonzero(col_of_row >= 0)[0].astype(np.int64)
    return rows, col_of_row[rows]
