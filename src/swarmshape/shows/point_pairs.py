"""Pairs of points closer than a distance, point sets without repeated points, and a small heap.

The shared geometry of the show planners (:mod:`~swarmshape.shows.takeoff`,
:mod:`~swarmshape.shows.landing`, :mod:`~swarmshape.shows.return_home`): ``close_pairs`` finds
every pair closer than a distance with a k-d tree, counting them first so that a distance that
would pair up most of a large set is refused before any memory is spent on it; ``check_distinct``
names the two indices of a repeated point.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

__all__ = ["MAX_CLOSE_PAIRS", "close_pairs", "check_distinct", "duplicate_pair", "csr_adjacency", "heap_push",
           "heap_pop"]

#: Most pairs closer than the distance that ``close_pairs`` accepts (about 24 bytes each): above
#: it a planner is asked for a distance of many times the spacing of the points.
MAX_CLOSE_PAIRS = 10_000_000


def close_pairs(points, distance_m: float, *, horizontal: bool = False, max_pairs: int = MAX_CLOSE_PAIRS):
    """Every pair of points strictly closer than ``distance_m``.

    Parameters
    ----------
    points : (N, 3) float ndarray — m
    distance_m : float — m, > 0
    horizontal : bool — measure in x, y only (drones stacked in z count as close)
    max_pairs : int — refuse (``ValueError``) when more pairs than this are within the distance;
        they are counted before they are listed

    Returns
    -------
    first, second : (P,) int64 ndarrays — ``first < second``
    distance : (P,) float64 ndarray — m, each pair's distance (< ``distance_m``)
    """
    points = np.asarray(points, dtype=np.float64)
    coordinates = np.ascontiguousarray(points[:, :2] if horizontal else points)
    if points.shape[0] < 2 or distance_m <= 0:
        empty = np.empty(0, dtype=np.int64)
        return empty, empty.copy(), np.empty(0)
    tree = cKDTree(coordinates)
    within = (int(tree.count_neighbors(tree, distance_m)) - points.shape[0]) // 2  # ordered, self pairs
    if within > max_pairs:
        raise ValueError(f"min_distance: {distance_m:g} m puts {within:,} pairs of the {points.shape[0]:,} points "
                         f"within it (at most {max_pairs:,}): it is many times their spacing")
    pairs = tree.query_pairs(distance_m, output_type="ndarray").astype(np.int64, copy=False)
    first, second = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    gap = np.sqrt(((coordinates[first] - coordinates[second]) ** 2).sum(axis=1))
    keep = gap < distance_m
    return first[keep], second[keep], gap[keep]


def duplicate_pair(points):
    """Two indices ``(i, j)``, ``i < j``, of one point given twice (``j`` the smallest such), or ``None``."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.shape[0] < 2:
        return None
    order = np.lexsort(points.T[::-1])
    ordered = points[order]
    same = np.nonzero((ordered[1:] == ordered[:-1]).all(axis=1))[0]
    if same.size == 0:
        return None
    later = np.maximum(order[same], order[same + 1])
    j = int(later.min())
    i = int(np.nonzero((points == points[j]).all(axis=1))[0][0])
    return i, j


def check_distinct(points, name: str) -> None:
    """Raise a one-line ``ValueError`` naming ``name`` and both indices when a point is repeated."""
    pair = duplicate_pair(points)
    if pair is not None:
        i, j = pair
        raise ValueError(f"{name}: points {i} and {j} are the same point {np.asarray(points)[i].tolist()}")


def csr_adjacency(n: int, first, second):
    """Symmetric adjacency of ``n`` vertices in CSR form: ``offsets`` (n + 1,), sorted ``neighbours`` (2P,)."""
    both_from = np.concatenate([first, second]).astype(np.int64, copy=False)
    both_to = np.concatenate([second, first]).astype(np.int64, copy=False)
    order = np.lexsort((both_to, both_from))
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(both_from, minlength=n), out=offsets[1:])
    return offsets, both_to[order]


@njit(cache=True)
def heap_push(heap, size, key):
    """Push ``key`` on the int64 min-heap ``heap[:size]``; return the new size."""
    heap[size] = key
    k = size
    while k > 0:
        parent = (k - 1) // 2
        if heap[parent] <= heap[k]:
            break
        heap[parent], heap[k] = heap[k], heap[parent]
        k = parent
    return size + 1


@njit(cache=True)
def heap_pop(heap, size):
    """Pop the smallest key of ``heap[:size]``; return it and the new size."""
    top = heap[0]
    size -= 1
    heap[0] = heap[size]
    k = 0
    while True:
        left = 2 * k + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and heap[left + 1] < heap[left]:
            child = left + 1
        if heap[k] <= heap[child]:
            break
        heap[k], heap[child] = heap[child], heap[k]
        k = child
    return top, size
