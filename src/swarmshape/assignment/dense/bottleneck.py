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

from swarmshape.assignment.dense.km import InfeasibleError
from swarmshape.assignment.limits import SolverLimitError

__all__ = ["bottleneck_threshold", "has_matching_below", "hopcroft_karp"]


@njit(cache=True, inline="always")
def _close(rows, columns, allowed, i, j, limit2, strict):
    """Is ``(i, j)`` an edge: ``allowed[i, j]`` for a matrix, else a squared distance within the limit."""
    if allowed.shape[0] > 0:
        return allowed[i, j]
    dx = rows[i, 0] - columns[j, 0]
    dy = rows[i, 1] - columns[j, 1]
    dz = rows[i, 2] - columns[j, 2]
    d2 = dx * dx + dy * dy + dz * dz
    return d2 < limit2 if strict else d2 <= limit2


@njit(cache=True)
def hopcroft_karp(rows, columns, allowed, limit2, strict, col_of_row, row_of_col):
    """Extend the matching (in place) to a maximum one; True if every row ends matched.

    The edges are ``allowed`` (n, m) when it has rows, else implicit: the pairs of ``rows`` (n, 3)
    and ``columns`` (m, 3) points whose squared distance is ``< limit2`` (``<=`` unless
    ``strict``), never stored — each visited row scans the columns (O(N·M) per phase, O(N + M)
    memory). Free rows first take a free column greedily, then Hopcroft–Karp phases run: at most
    ``n`` (each augments at least once), past which it raises ``SolverLimitError``.

    Its steps are written out here and in ``sparse/bottleneck_warm.py`` on purpose: as shared inline
    helpers the kernels ran 4-5x slower (8,000 points: 2.3 s against 0.42 s; the cold bottleneck
    at 16,000 drones ~150 s against ~30 s).
    """
    n = allowed.shape[0] if allowed.shape[0] > 0 else rows.shape[0]
    m = allowed.shape[1] if allowed.shape[0] > 0 else columns.shape[0]
    unreached = n + 1
    layer = np.empty(n, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    seen = np.zeros(m, dtype=np.bool_)
    next_col = np.empty(n, dtype=np.int64)
    stack = np.empty(n + 1, dtype=np.int64)
    via = np.empty(n + 1, dtype=np.int64)
    free = 0
    phases = 0
    for i in range(n):  # greedy start
        if col_of_row[i] >= 0:
            continue
        free += 1
        for j in range(m):
            if row_of_col[j] < 0 and _close(rows, columns, allowed, i, j, limit2, strict):
                col_of_row[i] = j
                row_of_col[j] = i
                free -= 1
                break
    while free > 0:
        phases += 1
        if phases > n:  # each phase augments at least once, so there are at most n
            raise SolverLimitError("Hopcroft-Karp: more phases than rows (each phase must augment)")
        head = 0
        tail = 0
        for i in range(n):
            if col_of_row[i] < 0:
                layer[i] = 0
                queue[tail] = i
                tail += 1
            else:
                layer[i] = unreached
        for j in range(m):
            seen[j] = False
        found_layer = unreached
        while head < tail:
            i = queue[head]
            head += 1
            if layer[i] >= found_layer:
                break
            for j in range(m):
                if seen[j] or not _close(rows, columns, allowed, i, j, limit2, strict):
                    continue
                seen[j] = True
                i2 = row_of_col[j]
                if i2 < 0:
                    found_layer = layer[i]
                elif layer[i2] == unreached:
                    layer[i2] = layer[i] + 1
                    queue[tail] = i2
                    tail += 1
        if found_layer == unreached:
            return False
        for i in range(n):
            next_col[i] = 0
        for root in range(n):
            if col_of_row[root] >= 0 or layer[root] != 0:
                continue
            depth = 0
            stack[0] = root
            while depth >= 0:
                i = stack[depth]
                advanced = False
                while next_col[i] < m:
                    j = next_col[i]
                    next_col[i] += 1
                    if not _close(rows, columns, allowed, i, j, limit2, strict):
                        continue
                    i2 = row_of_col[j]
                    if i2 < 0:
                        via[depth] = j
                        for k in range(depth + 1):
                            col_of_row[stack[k]] = via[k]
                            row_of_col[via[k]] = stack[k]
                        free -= 1
                        depth = -1
                        advanced = True
                        break
                    if layer[i2] == layer[i] + 1 and layer[i2] <= found_layer:
                        via[depth] = j
                        depth += 1
                        stack[depth] = i2
                        advanced = True
                        break
                if not advanced:
                    layer[i] = unreached  # dead end: prune
                    depth -= 1
    return True


_NO_POINTS = np.empty((0, 3))


def _saturates_rows(allowed):
    """True if a matching covers every row of the boolean ``(n, m)`` matrix (Hopcroft–Karp)."""
    n, m = allowed.shape
    return hopcroft_karp(_NO_POINTS, _NO_POINTS, np.ascontiguousarray(allowed), 0.0, False,
                         np.full(n, -1, dtype=np.int64), np.full(m, -1, dtype=np.int64))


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
