"""The two steps of Kuhn–Munkres that do not depend on how the costs are stored.

Both solvers, the dense one (:mod:`.km`, rows of an N×M matrix) and the sparse one
(:mod:`swarmshape.assignment.sparse.km`, CSR rows of a candidate graph), call these kernels; each
keeps its own scans of a row, which is where the layouts differ. The sparse solver also keeps
each row's matched edge cost (``matched_cost``); the dense one passes empty arrays for it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmshape.assignment.limits import SolverLimitError

__all__ = ["augment_path", "reduction_step"]


@njit(cache=True)
def augment_path(free_column, start_row, parent, col_of_row, row_of_col, parent_cost, matched_cost):
    """Augment along the alternating path that ends at ``free_column`` and starts at ``start_row``.

    Walking back by ``parent[j]`` (the row column ``j`` was reached from), each row on the path
    takes the column it reached and gives up the one it held, which the row before it takes: one
    more pair, in place. Where ``matched_cost`` has entries, ``matched_cost[i] = parent_cost[j]``
    (the cost of the edge row ``i`` now holds).
    """
    record_cost = matched_cost.size > 0
    j = free_column
    steps = 0
    while True:
        steps += 1
        if steps > parent.size:  # a path visits each column once
            raise SolverLimitError("Kuhn-Munkres augmentation: the path back to its start row is longer "
                                   "than the columns (a cycle in parent)")
        i = parent[j]
        row_of_col[j] = i
        previous = col_of_row[i]
        col_of_row[i] = j
        if record_cost:
            matched_cost[i] = parent_cost[j]
        j = previous
        if i == start_row:
            break


@njit(cache=True)
def reduction_step(i, j1, j2, best1, best2, cost1, cost2, v, col_of_row, row_of_col, matched_cost, rows,
                   current, n_new_free, lowering):
    """One step of JV's augmenting row reduction for the free row ``i``.

    ``j1``, ``j2`` are the row's columns of smallest and second smallest reduced cost ``best1 <=
    best2`` (``cost1``, ``cost2`` their edge costs, recorded in ``matched_cost`` when it has
    entries). While ``lowering`` (the sweep's step cap not reached) ``j1``'s label drops by the gap
    ``best2 - best1`` so the edge stays tight, and the row it displaces is processed next in this
    sweep (``rows[current]``); when the label would not drop the row takes ``j2`` if ``j1`` is
    held, and the row it displaces joins the rows left free (``rows[:n_new_free]``); past the cap
    the row simply takes ``j1``. Returns the new ``current, n_new_free``.
    """
    i_displaced = row_of_col[j1]
    lowered = v[j1] - (best2 - best1)
    lowers = best2 < np.inf and lowered < v[j1]
    if lowering:
        if lowers:
            v[j1] = lowered
        elif i_displaced >= 0 and j2 >= 0:
            j1, cost1 = j2, cost2
            i_displaced = row_of_col[j2]
        if i_displaced >= 0:
            col_of_row[i_displaced] = -1
            if lowers:
                current -= 1
                rows[current] = i_displaced
            else:
                rows[n_new_free] = i_displaced
                n_new_free += 1
    elif i_displaced >= 0:
        col_of_row[i_displaced] = -1
        rows[n_new_free] = i_displaced
        n_new_free += 1
    col_of_row[i] = j1
    row_of_col[j1] = i
    if matched_cost.size > 0:
        matched_cost[i] = cost1
    return current, n_new_free
