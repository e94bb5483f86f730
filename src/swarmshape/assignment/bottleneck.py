"""Bottleneck (min-max) assignment: the smallest achievable longest edge, then the least total.

Minimising the longest single move is what bounds a reconfiguration's makespan when every drone
flies at the same speed. The method is exact: the optimal bottleneck value is one of the matrix
entries, so we binary-search the sorted distinct entries for the smallest threshold ``t`` at which
a row-saturating matching exists using only entries ``<= t`` (each test is a Hopcroft–Karp maximum
cardinality matching, compiled with numba). Among all matchings within ``t`` the minimum total is
then found by the Kuhn–Munkres solver with the entries above ``t`` forbidden.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .km import InfeasibleError

__all__ = ["bottleneck_threshold", "has_matching_below"]


@njit(cache=True)
def _saturates_rows(allowed):
    """True if a matching covers every row of the boolean ``(n, m)`` matrix (Hopcroft–Karp)."""
    n, m = allowed.shape
    col_of_row = np.full(n, -1, dtype=np.int64)
    row_of_col = np.full(m, -1, dtype=np.int64)
    matched = 0
    for i in range(n):  # greedy start
        for j in range(m):
            if allowed[i, j] and row_of_col[j] < 0:
                col_of_row[i] = j
                row_of_col[j] = i
                matched += 1
                break
    unreached = n + 1
    layer = np.empty(n, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    next_col = np.empty(n, dtype=np.int64)
    stack = np.empty(n + 1, dtype=np.int64)
    via = np.empty(n + 1, dtype=np.int64)
    while matched < n:
        # BFS: layer the rows by alternating-path distance from the free rows.
        head = 0
        tail = 0
        for i in range(n):
            if col_of_row[i] < 0:
                layer[i] = 0
                queue[tail] = i
                tail += 1
            else:
                layer[i] = unreached
        reaches_free_col = False
        while head < tail:
            i = queue[head]
            head += 1
            for j in range(m):
                if allowed[i, j]:
                    i2 = row_of_col[j]
                    if i2 < 0:
                        reaches_free_col = True
                    elif layer[i2] == unreached:
                        layer[i2] = layer[i] + 1
                        queue[tail] = i2
                        tail += 1
        if not reaches_free_col:
            return False
        # DFS along the layers from each free row, iteratively.
        for i in range(n):
            next_col[i] = 0
        for root in range(n):
            if col_of_row[root] >= 0:
                continue
            depth = 0
            stack[0] = root
            while depth >= 0:
                i = stack[depth]
                advanced = False
                while next_col[i] < m:
                    j = next_col[i]
                    next_col[i] += 1
                    if not allowed[i, j]:
                        continue
                    i2 = row_of_col[j]
                    if i2 < 0:
                        via[depth] = j
                        for k in range(depth + 1):
                            col_of_row[stack[k]] = via[k]
                            row_of_col[via[k]] = stack[k]
                        matched += 1
                        depth = -1
                        advanced = True
                        break
                    if layer[i2] == layer[i] + 1:
                        via[depth] = j
                        depth += 1
                        stack[depth] = i2
                        advanced = True
                        break
                if not advanced:
                    layer[i] = unreached  # dead end: prune
                    depth -= 1
    return True


def bottleneck_threshold(cost: np.ndarray) -> float:
    """Smallest ``t`` such that every row can be matched using only entries ``<= t``.

    Parameters
    ----------
    cost : (n, m) float ndarray, n <= m
        Finite entries or ``+inf`` (forbidden pair).

    Raises
    ------
    InfeasibleError
        If no row-saturating matching uses only finite entries.
    """
    finite = np.isfinite(cost)
    if not _saturates_rows(finite):
        raise InfeasibleError("cost matrix is infeasible")
    # Every row needs some edge, and (square case) so does every column: a lower bound on t.
    lower = np.min(cost, axis=1).max()
    if cost.shape[0] == cost.shape[1]:
        lower = max(lower, np.min(cost, axis=0).max())
    candidates = np.unique(cost[finite & (cost >= lower)])
    lo, hi = 0, candidates.size - 1  # candidates[hi] is feasible (all finite entries)
    while lo < hi:
        mid = (lo + hi) // 2
        if _saturates_rows(cost <= candidates[mid]):
            hi = mid
        else:
            lo = mid + 1
    return float(candidates[lo])


def has_matching_below(cost: np.ndarray, threshold: float) -> bool:
    """True if ``min(n, m)`` pairs can be matched using only entries strictly below ``threshold``.

    The min-max half of a bottleneck certificate: a matching whose longest entry is ``t`` is
    bottleneck-optimal exactly when this is False for ``t`` (König: then some set of rows has
    fewer neighbours below ``t`` than members, so every complete matching uses an entry >= t).
    ``cost`` is any (n, m) float matrix; +inf entries never count.
    """
    inner = cost if cost.shape[0] <= cost.shape[1] else cost.T
    return bool(_saturates_rows(np.ascontiguousarray(inner < threshold)))
