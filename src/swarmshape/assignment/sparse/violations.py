"""The all-pairs part of the scale certificate: which pairs violate the duals, without a matrix.

* squared costs: :class:`LiftedQueries` — one 4-D nearest-neighbour query per drone on slots
  lifted by ``sqrt(max W - W_j)``, ``W_j = |s̃_j|² + v_j``, gives each drone's smallest
  ``K_ij - v_j`` exactly (for cold solves, up to ``BRUTE_FORCE_PAIRS`` pairs, a compiled scan of
  all of them gives the same, faster); the last query's per-row minimum is kept as a lower bound, since the
  solves in between only lower labels;
* distance costs: :func:`distance_violators` — a row is cleared by the bound ``ρ_i - u_i - max v``
  (``ρ_i`` its k-th nearest slot's distance, below every slot outside its candidates); the others
  scan, in a compiled loop, only the slots whose label could make such a pair violate;
* :func:`all_pairs_violations` — the exact check of every pair, O(N·M) time, O(N) memory, what
  :func:`~swarmshape.assignment.verify_points` uses.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

__all__ = ["LiftedQueries", "all_pairs_violations", "distance_violators", "lifted_best", "VIOLATORS_PER_ROW"]

VIOLATORS_PER_ROW = 8
BRUTE_FORCE_ROWS = 64
#: Up to this many pairs a cold solve's 4-D query is a compiled scan of all of them (2x faster at 16,000², measured)
BRUTE_FORCE_PAIRS = 400_000_000


@njit(cache=True, inline="always")
def _keep_most_violated(best_values, best_slots, reduced, slot):
    """Insert ``(reduced, slot)`` into the ascending top-k buffers if it is among the k smallest."""
    q = best_values.size - 1
    if reduced >= best_values[q]:
        return
    while q > 0 and best_values[q - 1] > reduced:
        best_values[q] = best_values[q - 1]
        best_slots[q] = best_slots[q - 1]
        q -= 1
    best_values[q] = reduced
    best_slots[q] = slot


@njit(cache=True, parallel=True)
def _violations_kernel(positions, slots, u, v, squared, tol, rows, keep, longest):
    """For each row in ``rows``: its smallest reduced cost and up to ``keep`` violating slots
    (below ``-tol``; every slot when ``tol`` is -inf), most violated first, with their values."""
    count = rows.size
    worst = np.empty(count)
    found = np.full((count, keep), -1, dtype=np.int64)
    found_values = np.full((count, keep), np.inf)
    for k in prange(count):
        i = rows[k]
        best_values = np.full(keep, np.inf)
        best_slots = np.full(keep, -1, dtype=np.int64)
        smallest = np.inf
        px, py, pz = positions[i, 0], positions[i, 1], positions[i, 2]
        for j in range(slots.shape[0]):
            dx = px - slots[j, 0]
            dy = py - slots[j, 1]
            dz = pz - slots[j, 2]
            c = dx * dx + dy * dy + dz * dz
            if not squared:
                c = np.sqrt(c)
                if c > longest:
                    continue
            reduced = c - u[i] - v[j]
            if reduced < smallest:
                smallest = reduced
            if reduced < -tol:
                _keep_most_violated(best_values, best_slots, reduced, j)
        worst[k] = smallest
        for q in range(keep):
            found[k, q] = best_slots[q]
            found_values[k, q] = best_values[q]
    return worst, found, found_values


@njit(cache=True, parallel=True)
def _prefix_violations_kernel(positions, slots_by_v, v_by_v, order, u, bound, tol, rows, keep, longest):
    """Like ``_violations_kernel`` for ``|p - s|``, but a row only scans the slots whose label
    exceeds ``bound_i - u_i - tol``: slots are sorted by label, largest first, and a slot outside
    the row's candidates (all at distance >= ``bound_i``) can only violate if ``v_j`` does."""
    count = rows.size
    found = np.full((count, keep), -1, dtype=np.int64)
    for k in prange(count):
        i = rows[k]
        best_values = np.full(keep, np.inf)
        best_slots = np.full(keep, -1, dtype=np.int64)
        limit = bound[k] - u[i] - tol
        px, py, pz = positions[i, 0], positions[i, 1], positions[i, 2]
        for q in range(v_by_v.size):
            if v_by_v[q] <= limit:
                break
            dx = px - slots_by_v[q, 0]
            dy = py - slots_by_v[q, 1]
            dz = pz - slots_by_v[q, 2]
            distance = np.sqrt(dx * dx + dy * dy + dz * dz)
            reduced = distance - u[i] - v_by_v[q]
            if reduced < -tol and distance <= longest:
                _keep_most_violated(best_values, best_slots, reduced, order[q])
        for r in range(keep):
            found[k, r] = best_slots[r]
    return found


def distance_violators(local_p, local_s, u, v, kth, tol, keep, limit=np.inf):
    """(rows, cols) of violated pairs for ``sum``: rows cleared by the bound are skipped, the others
    scan only the slots whose label could make a pair outside their candidates violate. Pairs
    longer than ``limit`` (m) are not allowed and never violate."""
    rows = np.nonzero(kth - u - v.max() < -tol)[0]
    if rows.size == 0:
        return rows, rows
    order = np.argsort(-v, kind="stable")
    found = _prefix_violations_kernel(np.ascontiguousarray(local_p), np.ascontiguousarray(local_s[order]),
                                      np.ascontiguousarray(v[order]), order, u, kth[rows], tol, rows, keep, float(limit))
    has = found >= 0
    return np.repeat(rows, has.sum(axis=1)), found[has]


def all_pairs_violations(positions, slots, u, v, squared: bool, tol: float, rows=None, keep=VIOLATORS_PER_ROW,
                         longest=np.inf):
    """Exact smallest reduced cost ``min_j C_ij - u_i - v_j`` of each row in ``rows`` (default
    all) over *every* slot, and up to ``keep`` slots per row where it is below ``-tol``.

    ``C_ij = |p_i - s_j|`` or its square. O(N·M) time in a compiled parallel loop, O(N) memory.
    With ``longest`` (distance costs only) pairs longer than it are not allowed and skipped.
    Pass coordinates translated by a common vector (costs do not change) to keep them small.
    """
    rows = np.arange(positions.shape[0]) if rows is None else np.asarray(rows, dtype=np.int64)
    return _violations_kernel(np.ascontiguousarray(positions, dtype=float), np.ascontiguousarray(slots, dtype=float),
                              np.asarray(u, float), np.asarray(v, float), bool(squared), float(tol), rows, keep,
                              float(longest))[:2]


class LiftedQueries:
    """The 4-D queries of one problem, remembering the last: solves after a warm start only ever
    lower slot labels, and lowering ``v`` can only raise ``K_ij - v_j``, so the last query's
    per-row minimum stays a lower bound. A row whose bound already clears its label needs no new
    query; only the others are queried again (exactly, at the new labels)."""

    def __init__(self, p_c, s_c, scan=False):
        self.p_c, self.s_c, self.last, self.scan = p_c, s_c, None, scan

    def remember(self, v, row_minimum):
        """Record an exact per-row minimum of ``K_ij - v_j`` found elsewhere (see :mod:`.keeping`)."""
        self.last = (v.copy(), np.asarray(row_minimum, float).copy())

    def best(self, v, keep, rows=None):
        index, reduced = lifted_best(self.p_c, self.s_c, v, keep, rows, self.scan)
        if rows is None:
            self.last = (v.copy(), reduced[:, 0].copy())
        return index, reduced

    def violators(self, u, v, tol, keep):
        """(rows, cols) of pairs with ``K_ij - u_i - v_j < -tol`` among each drone's ``keep`` most violated."""
        rows = None
        if self.last is not None and bool(np.all(v <= self.last[0])):
            rows = np.nonzero(self.last[1] - u < -tol)[0]  # the bound does not clear these
            if rows.size == 0:
                return rows, rows
        index, reduced = self.best(v, keep, rows)
        bad = reduced - (u if rows is None else u[rows])[:, None] < -tol
        hit = np.nonzero(bad)[0]
        return (hit if rows is None else rows[hit]), index[bad]


def lifted_best(p_c, s_c, v, keep, rows=None, scan=False):
    """For each drone (of ``rows``, default all) its ``keep`` slots of smallest ``K_ij - v_j``
    (centred squared kernel), by one 4-D nearest-neighbour query; returns (indices (R, keep),
    those values ``K_ij - v_j``). With ``scan``, up to ``BRUTE_FORCE_PAIRS`` pairs, by a compiled
    scan of all pairs instead: faster for cold solves, where drones are far from their best slots
    and the tree's queries are slow (0.27 s vs 0.54 s at 16,000²); a warm start near its slots
    keeps the tree, which is then fast."""
    keep = min(keep, s_c.shape[0])
    if rows is not None and rows.size <= BRUTE_FORCE_ROWS:  # a tree costs more than a scan here
        values = -2.0 * (p_c[rows] @ s_c.T) - v[None, :]
        index = np.argpartition(values, keep - 1, axis=1)[:, :keep]
        index = np.take_along_axis(index, np.argsort(np.take_along_axis(values, index, axis=1), axis=1), axis=1)
        return index, np.take_along_axis(values, index, axis=1)
    count = p_c.shape[0] if rows is None else rows.size
    if scan and count * s_c.shape[0] <= BRUTE_FORCE_PAIRS:  # a compiled scan of all pairs beats the 4-D tree here
        index = np.arange(p_c.shape[0]) if rows is None else np.asarray(rows, dtype=np.int64)
        _, best, values = _violations_kernel(np.ascontiguousarray(p_c), np.ascontiguousarray(s_c),
                                             np.einsum("ij,ij->i", p_c, p_c), v + np.einsum("ij,ij->i", s_c, s_c),
                                             True, -np.inf, index, keep, np.inf)
        return best, values
    weight = np.einsum("ij,ij->i", s_c, s_c) + v
    top = weight.max()
    lifted = np.column_stack([s_c, np.sqrt(np.maximum(top - weight, 0.0))])
    p_c = p_c if rows is None else p_c[rows]
    query = np.column_stack([p_c, np.zeros(p_c.shape[0])])
    distance, index = cKDTree(lifted).query(query, k=keep, workers=-1)
    distance, index = distance.reshape(-1, keep), index.reshape(-1, keep)
    return index, distance**2 - top - np.einsum("ij,ij->i", p_c, p_c)[:, None]
