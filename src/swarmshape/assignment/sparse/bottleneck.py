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
from scipy.spatial import cKDTree

from swarmshape.assignment.dense import hopcroft_karp
from swarmshape.assignment.costs import Objective
from swarmshape.assignment.sparse.rectangular import solve_rectangular
from swarmshape.assignment.sparse.scale import solve_geometric

__all__ = ["solve_bottleneck_points", "saturates_within"]

BISECTION_RTOL = 1e-7  # bisect until the bracket is this share of the bound, then test strictly


_NO_MATRIX = np.zeros((0, 0), dtype=np.bool_)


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
    ok = hopcroft_karp(np.ascontiguousarray(rows), np.ascontiguousarray(columns), _NO_MATRIX, float(limit) ** 2,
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
