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

from swarmshape.assignment.reduced import SCAN_BLOCK, block_costs, count_below, slot_columns
from swarmshape.assignment.sparse.candidates import pair_kernel

__all__ = ["DistanceQueries", "LiftedQueries", "all_pairs_violations", "bounded_scan", "distance_violators", "keep_most_violated", "lifted_best",
           "VIOLATORS_PER_ROW"]

VIOLATORS_PER_ROW = 8
BRUTE_FORCE_ROWS = 64
#: Up to this many rows a bounded scan runs on one thread (waking the pool costs more on a busy machine)
SERIAL_SCAN_ROWS = 64
#: Up to this many pairs a cold solve's 4-D query is a compiled scan of all of them (measured, blocked scan:
#: cold sum_squared grid -> sphere at 25,000 took 6.97 s with it, 10.46 s with the tree)
BRUTE_FORCE_PAIRS = 1_000_000_000


@njit(cache=True, inline="always")
def keep_most_violated(best_values, best_slots, reduced, slot):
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


@njit(cache=True)
def _block_reduced(costs, width, u, v, longest, values):
    """``values[q] = costs[q] - u - v[q]``, ``+inf`` for pairs longer than ``longest`` (not allowed)."""
    for q in range(width):
        c = costs[q]
        values[q] = c - u - v[q] if c <= longest else np.inf


@njit(cache=True)
def _block_labelled(costs, width, u, v, longest, root, values, reduced):
    """``values[q] = costs[q] - v[q]`` and ``reduced[q] = values[q] - u``; ``+inf`` for pairs longer
    than ``longest`` (m: the cost itself, or with ``root`` its square root, compared)."""
    for q in range(width):
        c = costs[q]
        length = np.sqrt(c) if root else c
        value = c - v[q] if length <= longest else np.inf
        values[q] = value
        reduced[q] = value - u


@njit(cache=True, parallel=True)
def _violations_kernel(positions, columns, u, v, squared, tol, rows, keep, longest):
    """For each row in ``rows``: its smallest reduced cost and up to ``keep`` violating slots
    (below ``-tol``; every slot when ``tol`` is -inf), most violated first, with their values.
    ``columns``: the slots' (3, M) coordinates (:func:`~swarmshape.assignment.reduced.slot_columns`);
    slots are scanned in blocks (:data:`~swarmshape.assignment.reduced.SCAN_BLOCK`)."""
    count = rows.size
    m = columns.shape[1]
    sx, sy, sz = columns[0], columns[1], columns[2]
    worst = np.empty(count)
    found = np.full((count, keep), -1, dtype=np.int64)
    found_values = np.full((count, keep), np.inf)
    for k in prange(count):
        i = rows[k]
        costs = np.empty(SCAN_BLOCK)
        values = np.empty(SCAN_BLOCK)
        best_values = np.full(keep, np.inf)
        best_slots = np.full(keep, -1, dtype=np.int64)
        smallest = np.inf
        for start in range(0, m, SCAN_BLOCK):
            end = min(start + SCAN_BLOCK, m)
            block_costs(positions[i, 0], positions[i, 1], positions[i, 2], sx[start:end], sy[start:end],
                        sz[start:end], squared, costs)
            _block_reduced(costs, end - start, u[i], v[start:end], longest, values)
            # a pair matters if it lowers the row's least or joins the violators
            if count_below(values, end - start, max(smallest, min(-tol, best_values[keep - 1]))) == 0:
                continue
            for q in range(end - start):
                reduced = values[q]  # +inf (never below either) where not allowed
                if reduced < smallest:
                    smallest = reduced
                if reduced < -tol:
                    keep_most_violated(best_values, best_slots, reduced, start + q)
        worst[k] = smallest
        for q in range(keep):
            found[k, q] = best_slots[q]
            found_values[k, q] = best_values[q]
    return worst, found, found_values


@njit(cache=True, inline="always")
def _prefix_row(k, positions, columns_by_v, v_by_v, order, u, bound, tol, rows, squared, longest, found, floor):
    """Row ``rows[k]`` of :func:`_prefix_violations_kernel`: its violators into ``found[k]``, and
    into ``floor[k]`` a lower bound of ``C_ij - v_j`` over every allowed slot outside its candidates
    (the scanned slots' least value, and ``c(bound) - v`` of the first slot not scanned)."""
    i = rows[k]
    keep = found.shape[1]
    best_values = np.full(keep, np.inf)
    best_slots = np.full(keep, -1, dtype=np.int64)
    outside = bound[k] * bound[k] if squared else bound[k]
    limit = outside - u[i] - tol
    m = v_by_v.size
    low, high = 0, m  # the slots whose label exceeds the limit: a prefix (labels fall along the order)
    while low < high:
        middle = (low + high) // 2
        if v_by_v[middle] <= limit:
            high = middle
        else:
            low = middle + 1
    scanned = low
    root = squared and longest < np.inf  # squared costs, a length limit: compare the distance, as pair_cost's root
    sx, sy, sz = columns_by_v[0], columns_by_v[1], columns_by_v[2]
    costs = np.empty(SCAN_BLOCK)
    values = np.empty(SCAN_BLOCK)
    reduced = np.empty(SCAN_BLOCK)
    lowest = np.inf
    for start in range(0, scanned, SCAN_BLOCK):
        end = min(start + SCAN_BLOCK, scanned)
        width = end - start
        block_costs(positions[i, 0], positions[i, 1], positions[i, 2], sx[start:end], sy[start:end], sz[start:end],
                    squared, costs)
        _block_labelled(costs, width, u[i], v_by_v[start:end], longest, root, values, reduced)
        if (count_below(values, width, lowest) == 0
                and count_below(reduced, width, min(-tol, best_values[keep - 1])) == 0):
            continue
        for q in range(width):
            lowest = min(lowest, values[q])
            if reduced[q] < -tol:
                keep_most_violated(best_values, best_slots, reduced[q], order[start + q])
    if scanned < m:
        lowest = min(lowest, outside - v_by_v[scanned])
    for r in range(keep):
        found[k, r] = best_slots[r]
    floor[k] = lowest


@njit(cache=True, parallel=True)
def _prefix_violations_kernel(positions, columns_by_v, v_by_v, order, u, bound, tol, rows, keep, squared, longest):
    """Like ``_violations_kernel``, but a row only scans the slots whose label exceeds
    ``c(bound_i) - u_i - tol``: slots are sorted by label, largest first, and a slot outside the
    row's candidates (all at distance >= ``bound_i``, so of cost >= ``c(bound_i)``, ``c`` the
    distance or its square) can only violate if ``v_j`` does. Returns (violators, floors)."""
    found = np.full((rows.size, keep), -1, dtype=np.int64)
    floor = np.empty(rows.size)
    for k in prange(rows.size):
        _prefix_row(k, positions, columns_by_v, v_by_v, order, u, bound, tol, rows, squared, longest, found, floor)
    return found, floor


@njit(cache=True)
def _prefix_violations_serial(positions, columns_by_v, v_by_v, order, u, bound, tol, rows, keep, squared, longest):
    """:func:`_prefix_violations_kernel` on one thread: for a few rows, where waking threads costs more."""
    found = np.full((rows.size, keep), -1, dtype=np.int64)
    floor = np.empty(rows.size)
    for k in range(rows.size):
        _prefix_row(k, positions, columns_by_v, v_by_v, order, u, bound, tol, rows, squared, longest, found, floor)
    return found, floor


def distance_violators(local_p, local_s, u, v, kth, tol, keep, limit=np.inf):
    """(rows, cols) of violated pairs for ``sum``: rows cleared by the bound are skipped, the others
    scan only the slots whose label could make a pair outside their candidates violate. Pairs
    longer than ``limit`` (m) are not allowed and never violate."""
    rows = np.nonzero(kth - u - v.max() < -tol)[0]
    return bounded_scan(local_p, local_s, u, v, rows, kth[rows], tol, keep, limit)


def bounded_scan(local_p, local_s, u, v, rows, bound, tol, keep, limit=np.inf, squared=False, floors=False):
    """(rows, cols) of violated pairs of ``rows`` (distance costs, or squared ones), given for
    each a lower bound ``bound`` (m) on its distance to every slot not known to be dual-feasible
    already: only the slots whose label exceeds ``c(bound) - u_i - tol`` are scanned (by label,
    largest first; ``c`` the distance or its square). Pairs longer than ``limit`` (m) never violate.
    With ``floors``, also each row's lower bound of ``C_ij - v_j`` over those slots (see
    :class:`DistanceQueries`)."""
    if rows.size == 0:
        return (rows, rows, np.zeros(0)) if floors else (rows, rows)
    order = np.argsort(-v, kind="stable")
    kernel = _prefix_violations_kernel if rows.size > SERIAL_SCAN_ROWS else _prefix_violations_serial
    found, floor = kernel(np.ascontiguousarray(local_p), slot_columns(local_s[order]),
                          np.ascontiguousarray(v[order]), order, u, np.ascontiguousarray(bound, float), tol,
                          np.asarray(rows, np.int64), keep, bool(squared), float(limit))
    has = found >= 0
    if floors:
        return np.repeat(rows, has.sum(axis=1)), found[has], floor
    return np.repeat(rows, has.sum(axis=1)), found[has]


class DistanceQueries:
    """The ``sum`` certificate of one problem over its rounds, remembering each row's floor.

    Like :class:`LiftedQueries` for squared costs: the solves between two certificates only lower
    slot labels, so a row's last lower bound of ``C_ij - v_j`` over the slots outside its
    candidates (whose pairs are graph edges, dual-feasible by the solver's invariant) stays one
    (less the largest rise of any label, which rounding can make ~1e-11).
    A row whose floor clears its label needs no new scan; only the rows re-augmented since (or
    whose slot's label fell) are scanned again. The first certificate scans every row the
    k-th-nearest bound ``ρ_i - u_i - max v`` does not clear.
    """

    def __init__(self, local_p, local_s, kth):
        self.local_p, self.local_s, self.kth, self.last = local_p, local_s, kth, None

    def violators(self, u, v, tol, keep, limit=np.inf):
        """(rows, cols) of pairs with ``C_ij - u_i - v_j < -tol`` (up to ``keep`` per row), pairs
        longer than ``limit`` (m) not allowed."""
        floor = self.kth - v.max()  # below every pair outside the candidates
        if self.last is not None:  # labels only fall, up to rounding (~1e-11): allowed for, exactly
            floor = np.maximum(floor, self.last[1] - float((v - self.last[0]).max()))  # + the least fall
        rows = np.nonzero(floor - u < -tol)[0]
        bad_rows, bad_cols, scanned = bounded_scan(self.local_p, self.local_s, u, v, rows, self.kth[rows], tol, keep,
                                                   limit, floors=True)
        floor[rows] = scanned
        self.last = (v.copy(), floor)
        return bad_rows, bad_cols


def all_pairs_violations(positions, slots, u, v, squared: bool, tol: float, rows=None, keep=VIOLATORS_PER_ROW,
                         longest=np.inf):
    """Exact smallest reduced cost ``min_j C_ij - u_i - v_j`` of each row in ``rows`` (default
    all) over *every* slot, and up to ``keep`` slots per row where it is below ``-tol``.

    ``C_ij = |p_i - s_j|`` or its square. O(N·M) time in a compiled parallel loop, O(N) memory.
    With ``longest`` (distance costs only) pairs longer than it are not allowed and skipped.
    Pass coordinates translated by a common vector (costs do not change) to keep them small.
    """
    rows = np.arange(positions.shape[0]) if rows is None else np.asarray(rows, dtype=np.int64)
    return _violations_kernel(np.ascontiguousarray(positions, dtype=float), slot_columns(slots),
                              np.asarray(u, float), np.asarray(v, float), bool(squared), float(tol), rows, keep,
                              float(longest))[:2]


class LiftedQueries:
    """The 4-D queries of one problem over its rounds, remembering for each drone the slots its
    last query found best and a *floor*: below ``K_ij - v_j`` for every other slot.

    Between two certificates the solves move the labels; ``K_ij - v_j`` then moves by
    ``v_old_j - v_new_j``, at least the labels' least fall (negative if some label rose), so the
    floor is carried over by adding it. A drone whose floor clears its label needs no new query:
    only its remembered slots are checked, exactly, at the new labels. The others are queried
    again (exactly, at the new labels), which renews their slots and floor.
    """

    def __init__(self, p_c, s_c, scan=False):
        self.p_c, self.s_c, self.scan = p_c, s_c, scan
        self.last = None  # (v, best slots (N, W) with -1 for none, floor (N,)) at labels v

    def remember(self, v, row_minimum):
        """Record an exact per-row minimum of ``K_ij - v_j`` found elsewhere (see :mod:`.keeping`):
        a floor below every slot, none remembered."""
        row_minimum = np.asarray(row_minimum, float)
        self.last = (v.copy(), np.full((row_minimum.size, 0), -1, dtype=np.int64), row_minimum.copy())

    def best(self, v, keep, rows=None):
        """Each drone's (of ``rows``, default all) ``keep`` slots of smallest ``K_ij - v_j`` and
        those values (:func:`lifted_best`); a query of all drones is remembered."""
        index, reduced = lifted_best(self.p_c, self.s_c, v, keep, rows, self.scan)
        if rows is None:
            self.last = (v.copy(), index.copy(), reduced[:, -1].copy())
        return index, reduced

    def violators(self, u, v, tol, keep):
        """(rows, cols) of pairs with ``K_ij - u_i - v_j < -tol`` (up to ``keep`` per row, most violated first)."""
        if self.last is None:
            index, reduced = self.best(v, keep)
            bad = reduced - u[:, None] < -tol
            return np.nonzero(bad)[0], index[bad]
        old_v, held, floor = self.last
        floor = floor - float((v - old_v).max())  # + the least fall of any label
        unsure = floor - u < -tol  # the floor does not clear these: query them again
        rows = np.nonzero(unsure)[0]
        sure = np.nonzero(~unsure)[0]
        # the remembered slots of the others, checked exactly at the new labels
        held_rows = np.repeat(sure, held.shape[1])
        held_cols = held[sure].reshape(-1)
        known = held_cols >= 0
        held_rows, held_cols = held_rows[known], held_cols[known]
        held_reduced = pair_kernel(held_rows, held_cols, self.p_c, self.s_c) - v[held_cols] - u[held_rows]
        violated = held_reduced < -tol
        bad_rows, bad_cols = [held_rows[violated]], [held_cols[violated]]
        if rows.size:
            index, reduced = lifted_best(self.p_c, self.s_c, v, keep, rows, self.scan)
            bad = reduced - u[rows][:, None] < -tol
            hit = np.nonzero(bad)[0]
            bad_rows.append(rows[hit])
            bad_cols.append(index[bad])
            held, floor = _renew(held, floor, rows, index, reduced)
        self.last = (v.copy(), held, floor)
        return np.concatenate(bad_rows), np.concatenate(bad_cols)


#: Most slots :class:`LiftedQueries` remembers per drone
REMEMBERED_SLOTS = 32


def _renew(held, floor, rows, index, reduced):
    """``held``, ``floor`` with ``rows`` replaced by a fresh query's slots ``index`` (R, K) and
    values: up to ``REMEMBERED_SLOTS`` slots kept, the floor the value of the last one kept."""
    width = max(held.shape[1], min(index.shape[1], REMEMBERED_SLOTS))
    if width > held.shape[1]:
        held = np.concatenate([held, np.full((held.shape[0], width - held.shape[1]), -1, dtype=np.int64)], axis=1)
    kept = min(index.shape[1], width)
    held[rows] = -1
    held[rows, :kept] = index[:, :kept]
    floor[rows] = reduced[:, kept - 1]
    return held, floor


def lifted_best(p_c, s_c, v, keep, rows=None, scan=False):
    """For each drone (of ``rows``, default all) its ``keep`` slots of smallest ``K_ij - v_j``
    (centred squared kernel), by one 4-D nearest-neighbour query; returns (indices (R, keep),
    those values ``K_ij - v_j``). With ``scan``, up to ``BRUTE_FORCE_PAIRS`` pairs, by a compiled
    scan of all pairs instead: faster for cold solves, where drones are far from their best slots
    and the tree's queries are slow; a warm start near its slots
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
        _, best, values = _violations_kernel(np.ascontiguousarray(p_c), slot_columns(s_c),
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
