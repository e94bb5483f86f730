"""The bottleneck objective at show scale: no matrix, exact, with an all-pairs certificate.

``solve_bottleneck_points(rows, columns)`` (``n <= m`` points, every row matched):

1. **Start** from the sparse ``sum_squared`` optimum (certified, O(N log N) memory): its longest
   move is an upper bound ``hi``; every row's distance to its nearest column (and, for square
   problems, every column's to its nearest row) is a lower bound ``lo``.
2. **Bisect** ``t`` in ``(lo, hi)``: drop the pairs of the best matching longer than ``t`` and
   re-augment those rows by Hopcroft–Karp over the *implicit* graph of pairs within ``t``
   (a compiled scan of the columns per visited row: O(N·M) time per phase, O(N + M) memory).
   Success lowers ``hi`` to the new matching's longest move; failure raises ``lo``.
3. **Certify** the final ``hi``: no row-saturating matching uses only pairs shorter than
   ``hi - tol`` (the same implicit Hopcroft–Karp, which ends with an alternating-reachable set of
   rows whose neighbours are fewer than they are: König's certificate). Then the bottleneck
   value is ``hi`` exactly (it is one of the pair distances: the matching's own longest).
4. **Tie-break**: among the matchings within ``hi`` the least total distance, by the sparse
   ``sum`` solver restricted to pairs ``<= hi`` and seeded with the bottleneck matching, its duals
   certified over every allowed pair.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from .costs import Objective
from .rectangular import solve_rectangular
from .scale import solve_geometric

__all__ = ["solve_bottleneck_points", "saturates_within"]

BISECTION_RTOL = 1e-7  # bisect until the bracket is this share of the bound, then test strictly


@njit(cache=True, inline="always")
def _close(rows, columns, i, j, limit2, strict):
    dx = rows[i, 0] - columns[j, 0]
    dy = rows[i, 1] - columns[j, 1]
    dz = rows[i, 2] - columns[j, 2]
    d2 = dx * dx + dy * dy + dz * dz
    return d2 < limit2 if strict else d2 <= limit2


@njit(cache=True)
def _hopcroft_karp_within(rows, columns, limit2, strict, col_of_row, row_of_col):
    """Extend the matching (in place) to a maximum one over the pairs within the limit; returns
    True if every row is matched. Edges are never stored: each visited row scans the columns."""
    n, m = rows.shape[0], columns.shape[0]
    unreached = n + 1
    layer = np.empty(n, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    seen = np.zeros(m, dtype=np.bool_)
    next_col = np.empty(n, dtype=np.int64)
    stack = np.empty(n + 1, dtype=np.int64)
    via = np.empty(n + 1, dtype=np.int64)
    free = 0
    for i in range(n):
        if col_of_row[i] < 0:
            free += 1
    while free > 0:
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
                if seen[j] or not _close(rows, columns, i, j, limit2, strict):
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
                    if not _close(rows, columns, i, j, limit2, strict):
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


def _lengths(rows, columns, col_of_row):
    gap = rows - columns[col_of_row]
    return np.sqrt(np.einsum("ij,ij->i", gap, gap))


def saturates_within(rows, columns, limit, col_of_row=None, strict=False):
    """True if every row can be matched to a distinct column within ``limit`` m (``< limit`` when
    ``strict``); with the matching found. Starts from ``col_of_row`` (pairs beyond the limit
    dropped). O(N·M) time per Hopcroft–Karp phase, O(N + M) memory.

    Returns (saturates, col_of_row)."""
    n, m = rows.shape[0], columns.shape[0]
    match = np.full(n, -1, dtype=np.int64) if col_of_row is None else np.array(col_of_row, dtype=np.int64)
    held = match >= 0
    if held.any():
        length = _lengths(rows[held], columns, match[held])
        too_long = length >= limit if strict else length > limit
        match[np.nonzero(held)[0][too_long]] = -1
    row_of_col = np.full(m, -1, dtype=np.int64)
    held = match >= 0
    row_of_col[match[held]] = np.nonzero(held)[0]
    ok = _hopcroft_karp_within(np.ascontiguousarray(rows), np.ascontiguousarray(columns), float(limit) ** 2,
                               bool(strict), match, row_of_col)
    return bool(ok), match


def solve_bottleneck_points(rows, columns, rtol=1e-9):
    """Least longest move, then least total distance among those, over row-saturating matchings.

    Parameters
    ----------
    rows : (n, 3) float64 — m; columns : (m, 3) float64 — m, n <= m, validated

    Returns
    -------
    col_of_row : (n,) int64; row_duals (n,), column_duals (m,) — labels of the distance matrix
    restricted to pairs ``<= bottleneck`` (the tie-break's certificate); bottleneck : float (m);
    stats : dict (tests: bisection tests run; tie_break: the sum solver's stats)
    """
    n, m = rows.shape[0], columns.shape[0]
    origin = columns.mean(axis=0)
    local_r, local_c = rows - origin, columns - origin
    solve = solve_geometric if n == m else solve_rectangular
    best = solve(local_r, local_c, Objective.SUM_SQUARED)[0]
    hi = float(_lengths(local_r, local_c, best).max())
    lo = float(cKDTree(local_c).query(local_r, workers=-1)[0].max())
    if n == m:
        lo = max(lo, float(cKDTree(local_r).query(local_c, workers=-1)[0].max()))
    tol = rtol * max(1.0, hi)
    tests = 0
    while hi - lo > BISECTION_RTOL * hi:
        middle = 0.5 * (lo + hi)
        tests += 1
        ok, match = saturates_within(local_r, local_c, middle, best)
        if ok:
            best, hi = match, float(_lengths(local_r, local_c, match).max())
        else:
            lo = middle
    while True:  # strict tests: is anything shorter than hi achievable?
        tests += 1
        ok, match = saturates_within(local_r, local_c, hi - tol, best, strict=True)
        if not ok:
            break
        best, hi = match, float(_lengths(local_r, local_c, match).max())
    col_of_row, u, v, _, tie_stats = solve(local_r, local_c, Objective.SUM, limit=hi + tol, seed=best)
    return col_of_row, u, v, hi, {"tests": tests, "tie_break": tie_stats}
