"""``linear_sum_assignment`` with exactly scipy's semantics, solved by our Kuhn–Munkres."""

from __future__ import annotations

import numpy as np

from . import km

__all__ = ["linear_sum_assignment", "as_cost_matrix", "solve_min_cost"]


def as_cost_matrix(cost_matrix, *, maximize: bool = False, name: str = "cost matrix") -> np.ndarray:
    """Validate ``cost_matrix`` and return it as a C-contiguous float64 matrix to *minimise*.

    Accepts bool, integer and float input. ``+inf`` marks a forbidden pair (``-inf`` when
    maximising). Raises ``ValueError`` naming the first bad entry for NaN or the wrong infinity,
    ``ValueError`` for a non-2-D array and ``TypeError`` for non-numeric data (as scipy does).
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
    return cost


def solve_min_cost(cost: np.ndarray):
    """Minimum-cost matching of a validated ``(n, m)`` matrix in its own orientation.

    Returns ``(match, row_labels, col_labels)`` where ``match[i]`` is the column of row ``i`` when
    ``n <= m``; for ``n > m`` the matrix is solved transposed and ``match[j]`` is the row of
    column ``j``. Raises :class:`~swarmshape.assignment.km.InfeasibleError`.
    """
    if cost.shape[0] <= cost.shape[1]:
        return km.solve_cold(cost)
    match, col_labels, row_labels = km.solve_cold(np.ascontiguousarray(cost.T))
    return match, row_labels, col_labels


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
    match, _, _ = solve_min_cost(cost)
    if n <= m:
        return np.arange(n, dtype=np.int64), match
    order = np.argsort(match, kind="stable")
    return match[order].astype(np.int64), order.astype(np.int64)
