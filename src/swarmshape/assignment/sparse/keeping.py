"""Formation keeping: each drone's nearest slots from its held slot's neighbours, no tree query.

When the drones fly close to their slots (every control step of a formation), drone ``i``
holding slot ``j`` at distance ``d`` has, for every slot ``j'`` outside the ``K`` nearest
neighbours of ``j`` (which lie within ``reach_j`` of it), ``|p_i - s_j'| >= reach_j - d`` by the
triangle inequality. So the ``K + 1`` squared distances to ``j`` and its neighbours give the
drone's nearest slot **exactly** whenever the smallest of them is ``<= (reach_j - d)²``; only the
rows where that fails need a k-d tree query. The neighbour lists depend on the slots' shape only
(they are computed in coordinates centred on the slots' mean, so a formation that translates
keeps them), and the last ones are kept for the next control step.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

__all__ = ["SLOT_NEIGHBOURS", "LastNeighbours", "held_nearest"]

SLOT_NEIGHBOURS = 12
REUSE_SHARE = 0.05  # rebuild the lists once the slots moved this share of a typical reach


@njit(cache=True, parallel=True)
def _held_best(points, slots, held, neighbours, reach, keep):
    """Per row: the ``keep`` smallest squared distances among its held slot and that slot's
    neighbours (indices, values), and whether the smallest is certified over all slots."""
    n = points.shape[0]
    best = np.full((n, keep), -1, dtype=np.int64)
    value = np.full((n, keep), np.inf)
    certified = np.zeros(n, dtype=np.bool_)
    for i in prange(n):
        j = held[i]
        if j < 0:
            continue
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        own = 0.0
        for q in range(-1, neighbours.shape[1]):
            jj = j if q < 0 else neighbours[j, q]
            if q >= 0 and jj == j:
                continue
            dx, dy, dz = px - slots[jj, 0], py - slots[jj, 1], pz - slots[jj, 2]
            c = dx * dx + dy * dy + dz * dz
            if q < 0:
                own = c
            r = keep - 1
            if c < value[i, r]:
                while r > 0 and value[i, r - 1] > c:
                    value[i, r] = value[i, r - 1]
                    best[i, r] = best[i, r - 1]
                    r -= 1
                value[i, r] = c
                best[i, r] = jj
        gap = reach[j] - np.sqrt(own)
        certified[i] = gap > 0.0 and value[i, 0] <= gap * gap
    return best, value, certified


class LastNeighbours:
    """The slot neighbour lists of the last slot set seen (one entry: the formation being kept).

    The entry is one tuple swapped in a single assignment and read once per call, so threads
    that keep different formations at once (a threaded Dask worker) only evict each other."""

    def __init__(self):
        self.entry = None  # (slots, neighbours, reach, typical reach)

    def get(self, slots):
        """Neighbour lists and reaches valid for ``slots``: if every slot lies within ``δ`` of the
        cached ones, the cached lists hold with reach lowered by ``2 δ`` (triangle inequality)."""
        entry = self.entry
        if entry is not None and entry[0].shape == slots.shape:
            moved = slots - entry[0]
            shift = float(np.sqrt(np.einsum("ij,ij->i", moved, moved).max()))
            if shift <= REUSE_SHARE * entry[3]:
                return entry[1], entry[2] - 2.0 * shift
        k = min(SLOT_NEIGHBOURS + 1, slots.shape[0])
        distance, index = cKDTree(slots).query(slots, k=k, workers=-1)
        distance, index = distance.reshape(slots.shape[0], k), index.reshape(slots.shape[0], k)
        # fewer slots than K + 1: every slot is listed, nothing lies beyond
        reach = distance[:, -1] if k == SLOT_NEIGHBOURS + 1 else np.full(slots.shape[0], np.inf)
        typical = float(np.median(reach)) if np.isfinite(reach).all() else np.inf
        entry = (slots.copy(), np.ascontiguousarray(index), reach, typical)
        self.entry = entry
        return entry[1], reach


_LAST = LastNeighbours()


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
    neighbours, reach = _LAST.get(slots)
    best, value, certified = _held_best(np.ascontiguousarray(points), np.ascontiguousarray(slots),
                                        np.asarray(held, np.int64), neighbours, reach, keep)
    missing = np.nonzero(~certified)[0]
    if missing.size:
        distance, index = cKDTree(slots).query(points[missing], k=keep, workers=-1)
        best[missing] = index.reshape(missing.size, keep)
        value[missing] = distance.reshape(missing.size, keep) ** 2
    return best, value
