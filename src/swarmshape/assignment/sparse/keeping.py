"""Formation keeping: each drone's nearest slots from its held slot's neighbours, no tree query.

When the drones fly close to their slots (every control step of a formation), drone ``i``
holding slot ``j`` at distance ``d`` has, for every slot ``j'`` outside the ``K`` nearest
neighbours of ``j`` (which lie within ``reach_j`` of it), ``|p_i - s_j'| >= reach_j - d`` by the
triangle inequality. So the ``K + 1`` squared distances to ``j`` and its neighbours give the
drone's nearest slot **exactly** whenever the smallest of them is ``<= (reach_j - d)²``; only the
rows where that fails need a k-d tree query. The neighbour lists depend on the slots' shape only
(they are computed in coordinates centred on the slots' mean, so a formation that translates
keeps them), and the last ones are kept for the next control step.

The same bound certifies dual feasibility over all slots (:func:`held_violators`): a row checks
its held slot and that slot's neighbours directly, and every other slot at once by
``c(reach_j - d) - u_i - max v >= -tol``. And :func:`natural_start` gives a warm solve its labels:
under slot labels that make a row's reduced costs its distances (or squared distances), a
matching where (almost) every drone holds its nearest slot is (almost) optimal as it is, and the
exact nearest-slot distances are each row's lower bound for the certificate.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from swarmshape.assignment.reduced import pair_cost
from swarmshape.assignment.sparse.violations import keep_most_violated

__all__ = ["SLOT_NEIGHBOURS", "NEAREST_HELD_SHARE", "LAST_NEIGHBOURS", "LastNeighbours", "held_nearest", "held_violators",
           "holds_nearest", "listed_slot", "natural_start", "slot_lists"]

SLOT_NEIGHBOURS = 12
REUSE_SHARE = 0.05  # rebuild the lists once the slots moved this share of a typical reach
NEAREST_HELD_SHARE = 0.95  # natural labels when this share of drones holds its nearest slot


@njit(cache=True, inline="always")
def listed_slot(neighbours, j, q):
    """The ``q``-th slot of slot ``j``'s list, ``j`` itself for ``q = -1``, -1 where the list
    repeats ``j`` (a slot is its own nearest neighbour): loop ``q`` over ``-1 .. K - 1``."""
    jj = j if q < 0 else neighbours[j, q]
    return -1 if q >= 0 and jj == j else jj


@njit(cache=True)
def _held_best(points, slots, held, neighbours, reach, keep):
    """Per row: the ``keep`` smallest squared distances among its held slot and that slot's
    neighbours (indices, values), and whether the smallest is certified over all slots. One
    thread: 13 distances per row cost less than waking a thread pool on a busy machine."""
    n = points.shape[0]
    best = np.full((n, keep), -1, dtype=np.int64)
    value = np.full((n, keep), np.inf)
    certified = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        j = held[i]
        if j < 0:
            continue
        own = 0.0
        row_values, row_slots = value[i], best[i]
        for q in range(-1, neighbours.shape[1]):
            jj = listed_slot(neighbours, j, q)
            if jj < 0:
                continue
            c = pair_cost(points, i, slots, jj, True)
            if q < 0:
                own = c
            keep_most_violated(row_values, row_slots, c, jj)
        gap = reach[j] - np.sqrt(own)
        certified[i] = gap > 0.0 and value[i, 0] <= gap * gap
    return best, value, certified


@njit(cache=True)
def _held_check(points, slots, rows, held, neighbours, reach, u, v, v_top, squared, tol, limit, keep):
    """For each row of ``rows``: its violated pairs among its held slot and that slot's neighbours
    (up to ``keep``, most violated first), the lower bound ``reach_j - d`` (m, 0 when not
    positive) on its distance to every other slot, and whether that bound clears them all (their
    cost above ``limit``, or ``cost - u_i - v_top >= -tol`` with ``v_top`` the largest label)."""
    count = rows.size
    found = np.full((count, keep), -1, dtype=np.int64)
    found_values = np.full((count, keep), np.inf)
    outside = np.zeros(count)
    cleared = np.zeros(count, dtype=np.bool_)
    for k in range(count):
        i = rows[k]
        j = held[i]
        if j < 0:
            continue
        own = 0.0
        for q in range(-1, neighbours.shape[1]):
            jj = listed_slot(neighbours, j, q)
            if jj < 0:
                continue
            c = pair_cost(points, i, slots, jj, True)
            if q < 0:
                own = np.sqrt(c)
            c = c if squared else np.sqrt(c)
            reduced = c - u[i] - v[jj]
            if c <= limit and reduced < -tol:
                keep_most_violated(found_values[k], found[k], reduced, jj)
        gap = reach[j] - own
        if gap > 0.0:
            outside[k] = gap
            c_out = gap * gap if squared else gap
            cleared[k] = c_out > limit or c_out - u[i] - v_top >= -tol
    return found, outside, cleared


class LastNeighbours:
    """The slot neighbour lists of the last slot set seen (one entry: the formation being kept).

    The entry is one tuple swapped in a single assignment and read once per call, so threads
    that keep different formations at once (a threaded Dask worker) only evict each other."""

    def __init__(self):
        self.entry = None  # (slots, neighbours, reach, typical reach)
        self.answer = None  # (the slots array last asked about, its lists and reaches)

    def get(self, slots):
        """Neighbour lists and reaches valid for ``slots``: if every slot lies within ``δ`` of the
        cached ones, the cached lists hold with reach lowered by ``2 δ`` (triangle inequality).
        Asked again about the same array object (one solve asks several times), the same answer."""
        answer = self.answer
        if answer is not None and answer[0] is slots:
            return answer[1], answer[2]
        entry = self.entry
        if entry is not None and entry[0].shape == slots.shape:
            moved = slots - entry[0]
            shift = float(np.sqrt(np.einsum("ij,ij->i", moved, moved).max()))
            if shift <= REUSE_SHARE * entry[3]:
                self.answer = (slots, entry[1], entry[2] - 2.0 * shift)
                return entry[1], entry[2] - 2.0 * shift
        k = min(SLOT_NEIGHBOURS + 1, slots.shape[0])
        distance, index = cKDTree(slots).query(slots, k=k, workers=-1)
        distance, index = distance.reshape(slots.shape[0], k), index.reshape(slots.shape[0], k)
        # fewer slots than K + 1: every slot is listed, nothing lies beyond
        reach = distance[:, -1] if k == SLOT_NEIGHBOURS + 1 else np.full(slots.shape[0], np.inf)
        typical = float(np.median(reach)) if np.isfinite(reach).all() else np.inf
        entry = (slots.copy(), np.ascontiguousarray(index), reach, typical)
        self.entry = entry
        self.answer = (slots, entry[1], reach)
        return entry[1], reach


LAST_NEIGHBOURS = LastNeighbours()


def slot_lists(slots):
    """``(neighbours (m, K) int64, reach (m,) m)`` of ``slots`` from the shared cache (:class:`LastNeighbours`)."""
    return LAST_NEIGHBOURS.get(slots)


def held_nearest(points, slots, held, keep):
    """Each row's ``keep`` nearest slots by squared distance (indices, values), exact.

    Parameters
    ----------
    points : (n, 3) float64 — m; slots : (m, 3) float64 — m, in the frame the neighbour lists are
        cached in (callers pass coordinates centred on the slots' mean)
    held : (n,) int64 — slot held by each row (-1: none)
    keep : int

    Rows the neighbour bound does not certify (or that hold no slot) are answered by a k-d tree
    query on the slots, so the result is always exact for the smallest value; the other ``keep - 1``
    are the best among the neighbours (candidates, not needed exact).
    """
    keep = min(keep, slots.shape[0])
    neighbours, reach = LAST_NEIGHBOURS.get(slots)
    best, value, certified = _held_best(np.ascontiguousarray(points), np.ascontiguousarray(slots),
                                        np.asarray(held, np.int64), neighbours, reach, keep)
    missing = np.nonzero(~certified)[0]
    if missing.size:
        distance, index = cKDTree(slots).query(points[missing], k=keep, workers=-1)
        best[missing] = index.reshape(missing.size, keep)
        value[missing] = distance.reshape(missing.size, keep) ** 2
    return best, value


def holds_nearest(best, held):
    """Whether at least ``NEAREST_HELD_SHARE`` of the rows hold their nearest slot ``best[:, 0]``."""
    return np.count_nonzero(best[:, 0] == held) >= NEAREST_HELD_SHARE * held.size


def natural_start(points, slots, held, keep, squared, nearest=None):
    """The natural warm start of formation keeping, or None when too few drones hold their nearest slot.

    Under labels ``ṽ = 0`` a row's reduced costs are its distances (``squared``: squared
    distances) to the slots, so each row's exact nearest-slot cost is a lower bound of
    ``min_j C_ij - ṽ_j`` that stays one while the solve only lowers labels.

    ``nearest``: ``held_nearest(points, slots, held, keep)`` when the caller has it already.

    Returns
    -------
    (best (n, keep) int64 — each row's nearest slots, bound (n,) — its nearest slot's cost) or None
    """
    best, value = held_nearest(points, slots, held, keep) if nearest is None else nearest
    if not holds_nearest(best, held):
        return None
    return best, (value[:, 0] if squared else np.sqrt(value[:, 0]))


def held_violators(points, slots, held, u, v, squared, tol, keep, limit=np.inf, rows=None):
    """Pairs with ``C_ij - u_i - v_j < -tol`` over *all* slots, exact, for rows near their held slot.

    ``C`` is the distance (m) or, with ``squared``, its square (m²), in the frame the neighbour
    lists are cached in (coordinates centred on the slots' mean); pairs with ``C > limit`` are not
    allowed. Each row (of ``rows``, default all) checks its held slot and that slot's
    ``SLOT_NEIGHBOURS`` neighbours directly; every other slot lies at least ``reach_j - d`` away
    (triangle inequality), which clears them all at once when ``c(reach_j - d)`` minus the row's
    label and the largest slot label is not below ``-tol``. The rows that bound does not clear are
    returned in ``unsure`` with their bound, for an exact check of the other slots.

    Returns
    -------
    rows, cols : (K,) int64 — violated pairs among the held slots' neighbours
    unsure : (R,) int64 — rows the bound does not clear; outside : (R,) — their bound, m
    """
    neighbours, reach = LAST_NEIGHBOURS.get(slots)
    keep = min(keep, slots.shape[0])
    rows = np.arange(points.shape[0]) if rows is None else np.asarray(rows, dtype=np.int64)
    v_top = float(v.max()) if v.size else 0.0
    found, outside, cleared = _held_check(np.ascontiguousarray(points), np.ascontiguousarray(slots), rows,
                                          np.asarray(held, np.int64), neighbours, reach, np.asarray(u, float),
                                          np.asarray(v, float), v_top, bool(squared), float(tol), float(limit), keep)
    has = found >= 0
    unsure = ~cleared
    return np.repeat(rows, has.sum(axis=1)), found[has], rows[unsure], outside[unsure]
