"""The bottleneck objective at show scale: no matrix, exact, with an all-pairs certificate.

``solve_bottleneck_points(rows, columns)`` (``n <= m`` points, every row matched):

1. **Start** from the sparse ``sum_squared`` optimum (certified, O(N log N) memory): its longest
   move is an upper bound ``hi``; every row's distance to its nearest column (and, for square
   problems, every column's to its nearest row) is a lower bound ``lo``.
2. **Test the lower bound** ``lo`` first (:func:`_floor_test`: where the bottleneck often is), then
   **bisect** ``t`` in ``(lo, hi)``: drop the pairs of the best matching longer than ``t`` and
   re-augment those rows by Hopcroft–Karp over the *implicit* graph of pairs within ``t``
   (a compiled scan of the columns per visited row: O(N·M) time per phase, O(N + M) memory).
   Success lowers ``hi`` to the new matching's longest move; failure raises ``lo``.
3. **Certify** the final ``hi``: no row-saturating matching uses only pairs shorter than
   ``hi - tol`` (the same implicit Hopcroft–Karp, which ends with an alternating-reachable set of
   rows whose neighbours are fewer than they are: König's certificate). Then the bottleneck
   value is ``hi`` exactly (it is one of the pair distances: the matching's own longest). For a
   zero bottleneck (every drone on a slot) ``hi - tol`` is negative: no pair is shorter, the
   test fails at once (:func:`signed_square`: squaring the limit must not drop its sign).
4. **Tie-break**: among the matchings within ``hi`` the least total distance, by the sparse
   ``sum`` solver restricted to pairs ``<= hi`` and seeded with the bottleneck matching, its duals
   certified over every allowed pair.

Both loops are bounded (:func:`bisection_bound`, :func:`strict_bound`) and raise
:class:`~swarmshape.assignment.limits.SolverLimitError` past their bound.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from swarmshape.assignment.dense import hopcroft_karp
from swarmshape.assignment.costs import Objective
from swarmshape.assignment.limits import SolverLimitError, stage_limit_message
from swarmshape.assignment.sparse.rectangular import solve_rectangular
from swarmshape.assignment.sparse.scale import solve_geometric

__all__ = ["solve_bottleneck_points", "saturates_within", "signed_square", "bisection_bound", "strict_bound"]

BISECTION_RTOL = 1e-7  # bisect until the bracket is this share of the bound, then test strictly
_SMALLEST_POSITIVE = 5e-324  # float64's smallest subnormal: the bisection's floor when lo = 0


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
    ok = hopcroft_karp(np.ascontiguousarray(rows), np.ascontiguousarray(columns), _NO_MATRIX,
                       signed_square(limit), bool(strict), match, row_of_col)
    return bool(ok), match


def signed_square(limit_m):
    """``limit_m²`` with the sign of ``limit_m`` (m²): the squared-distance test ``d² < limit`` (or
    ``<=``) then admits no pair for a negative limit, as ``d < limit_m`` does (a plain square
    would admit every pair shorter than ``|limit_m|``)."""
    limit_m = float(limit_m)
    return math.copysign(limit_m * limit_m, limit_m)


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
    best, hi, floor_tests = _floor_test(local_r, local_c, best, hi, lo)
    best, hi, lo, bisection_tests = _bisect(local_r, local_c, best, hi, lo)
    best, hi, strict_tests = _strict_tests(local_r, local_c, best, hi, lo, tol)
    col_of_row, u, v, _, tie_stats = solve(local_r, local_c, Objective.SUM, limit=hi + tol, seed=best)
    return col_of_row, u, v, hi, {"tests": floor_tests + bisection_tests + strict_tests, "tie_break": tie_stats}


def bisection_bound(lo, hi):
    """Most tests the bisection can take: each halves the bracket ``(lo, hi)`` (a success lowers
    ``hi`` to at most the middle) and it stops at ``BISECTION_RTOL · hi`` wide, while
    ``hi >= bottleneck >= lo``; for ``lo = 0`` the floor is float64's smallest positive number."""
    floor = max(lo, _SMALLEST_POSITIVE)
    return int(math.ceil(math.log2(max(hi, floor)) - math.log2(floor) - math.log2(BISECTION_RTOL))) + 2


def strict_bound(lo, hi, tol, n_pairs):
    """Most strict tests: each success lowers ``hi`` by more than ``tol`` and ``hi`` never drops below
    ``lo`` (a lower bound of the bottleneck), nor takes more values than there are pairs."""
    steps = (hi - lo) / tol if tol > 0.0 else math.inf
    return int(min(steps, n_pairs)) + 2


def _floor_test(rows, columns, best, hi, lo):
    """One test at the lower bound ``lo`` (widened by a few ulps, so that the pair that defines it is
    admitted whatever the rounding of its distance): geometric problems often have their bottleneck
    there (the drone whose nearest slot is farthest; a show grid to a sphere shell at 16,000: every
    one of the 15 bisection tests succeeded, converging on ``lo`` from above). A success lowers
    ``hi`` to the matching's longest move at once, and the strict tests prove it. Returns (best, hi, tests)."""
    if not lo < hi:
        return best, hi, 0
    ok, match = saturates_within(rows, columns, lo * (1.0 + 1e-12) + 1e-300, best)
    if ok:
        return match, min(hi, float(_lengths(rows, columns, match).max())), 1
    return best, hi, 1


def _bisect(rows, columns, best, hi, lo):
    """Bisect ``(lo, hi)`` until it is ``BISECTION_RTOL · hi`` wide; returns (best, hi, lo, tests)."""
    bound = bisection_bound(lo, hi)
    for tests in range(bound + 1):
        if not hi - lo > BISECTION_RTOL * hi:
            return best, hi, lo, tests
        middle = 0.5 * (lo + hi)
        ok, match = saturates_within(rows, columns, middle, best)
        if ok:
            best, hi = match, float(_lengths(rows, columns, match).max())
        else:
            lo = middle
    raise SolverLimitError(stage_limit_message("bottleneck bisection", bound, f"bracket {lo!r} to {hi!r} m"))


def _strict_tests(rows, columns, best, hi, lo, tol):
    """Strict tests: is anything shorter than ``hi - tol`` achievable? Lowers ``hi`` until not
    (for ``hi < tol``, a zero bottleneck, the limit is negative and no pair is shorter).
    Returns (best, hi, tests)."""
    bound = strict_bound(lo, hi, tol, rows.shape[0] * columns.shape[0])
    for tests in range(1, bound + 1):
        ok, match = saturates_within(rows, columns, hi - tol, best, strict=True)
        if not ok:
            return best, hi, tests
        best, hi = match, float(_lengths(rows, columns, match).max())
    raise SolverLimitError(stage_limit_message("bottleneck strict tests", bound, f"{hi!r} m, tolerance {tol!r} m"))
