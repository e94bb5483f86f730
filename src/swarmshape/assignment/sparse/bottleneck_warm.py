"""The bottleneck objective kept warm: formation keeping at show scale in milliseconds, exact.

``solve_bottleneck_warm(rows, columns, warm)`` (square problems, every drone near its slot). The
previous matching, moved to the new positions, is a feasible one: its longest move is an upper
bound ``hi`` of the bottleneck; every drone's exact distance to its nearest slot
(:func:`.keeping.held_nearest`) gives the lower bound ``lo`` (their largest). Then:

1. If ``hi = lo``, ``hi`` is the bottleneck: the drone at ``lo`` has no slot closer. (Lengths
   summed in different orders differ in their last bits: ``lo`` is lowered by ``LENGTH_RTOL``
   relative, and ``hi`` within ``2 LENGTH_RTOL`` of it counts as equal — the cold solver's
   bottleneck is exact to ``1e-9`` relative, the certificate's tolerance.)
2. Else every pair shorter than ``hi`` is listed explicitly (the **threshold graph**): a drone's
   slots within ``hi`` lie among its held slot's neighbours whenever ``hi <= reach_j - d`` (the
   triangle inequality of :mod:`.keeping`), otherwise a k-d tree ball query lists them. The
   bottleneck is one of those pairs' lengths in ``[lo, hi]``: a binary search over their sorted
   distinct values, each test a Hopcroft–Karp run on the graph (:func:`_hopcroft_karp_csr`) from
   the best matching so far, finds the least ``t`` that admits a perfect matching. Because the
   graph holds *every* pair shorter than ``hi``, a failed test proves that no perfect matching
   uses only pairs ``<= t`` over all pairs, so the result is exact.
3. The tie-break: the least total distance among matchings within ``t`` by the sparse ``sum``
   solver warm-started from the previous labels (from the natural ones when the drones hold their
   nearest slots: :func:`.keeping.natural_start`), certified over all pairs within ``t``.

When the threshold graph would exceed ``GRAPH_EDGES_PER_ROW`` pairs per drone (drones far from
their slots) it returns None and the caller solves cold (:func:`.bottleneck.solve_bottleneck_points`).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from swarmshape.assignment.costs import Objective
from swarmshape.assignment.limits import SolverLimitError
from swarmshape.assignment.sparse.candidates import pair_lengths
from swarmshape.assignment.sparse.keeping import held_nearest, listed_slot, slot_lists
from swarmshape.assignment.sparse.scale import WARM_SQUARED_CANDIDATES, solve_geometric

__all__ = ["solve_bottleneck_warm", "threshold_graph", "GRAPH_EDGES_PER_ROW"]

#: Past this many pairs per drone within the upper bound, a warm bottleneck solve gives up (None)
GRAPH_EDGES_PER_ROW = 64
#: Lengths computed in different orders of summation agree to this relative tolerance (many ulps)
LENGTH_RTOL = 1e-12


@njit(cache=True)
def _list_graph(points, slots, held, neighbours, reach, limit):
    """Per row, its held slot and neighbours within ``limit`` (m), as CSR with lengths; and
    whether the list holds *all* its slots within ``limit`` (``limit < reach_j - d``)."""
    n = points.shape[0]
    width = neighbours.shape[1] + 1
    indptr = np.zeros(n + 1, dtype=np.int64)
    indices = np.empty(n * width, dtype=np.int64)
    lengths = np.empty(n * width)
    covered = np.zeros(n, dtype=np.bool_)
    count = 0
    for i in range(n):
        j = held[i]
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        own = 0.0
        for q in range(-1, neighbours.shape[1]):
            jj = listed_slot(neighbours, j, q)
            if jj < 0:
                continue
            dx, dy, dz = px - slots[jj, 0], py - slots[jj, 1], pz - slots[jj, 2]
            d = np.sqrt((dx * dx + dz * dz) + dy * dy)  # the order of .candidates.pair_lengths
            if q < 0:
                own = d
            if d <= limit:
                indices[count] = jj
                lengths[count] = d
                count += 1
        indptr[i + 1] = count
        covered[i] = limit < reach[j] - own
    return indptr, indices[:count].copy(), lengths[:count].copy(), covered


@njit(cache=True)
def _hopcroft_karp_csr(indptr, indices, lengths, limit, col_of_row, row_of_col):
    """Extend the matching (in place) to a maximum one on the edges of length ``<= limit``; True
    if every row ends matched. At most ``n`` phases (each augments), past which it raises.

    The phases of :func:`~swarmshape.assignment.dense.hopcroft_karp`, written again for this
    layout on purpose (as the two Kuhn–Munkres are, see :mod:`.km`): that one tests every column
    of a visited row (an N×M matrix or all point pairs, O(M) per row), this one walks the row's
    CSR slice of an explicit graph (O(degree)); an index array in the dense one's hottest loop,
    or an O(M) scan here, would cost either what its layout saves.

    Its steps are written out here and in ``dense/bottleneck.py`` on purpose: as shared inline
    helpers the kernels ran 4-5x slower (8,000 points: 2.3 s against 0.42 s; the cold bottleneck
    at 16,000 drones ~150 s against ~30 s).
    """
    n = indptr.size - 1
    unreached = n + 1
    layer = np.empty(n, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    next_edge = np.empty(n, dtype=np.int64)
    stack = np.empty(n + 1, dtype=np.int64)
    via = np.empty(n + 1, dtype=np.int64)
    free = 0
    for i in range(n):
        if col_of_row[i] < 0:
            free += 1
    phases = 0
    while free > 0:
        phases += 1
        if phases > n:
            raise SolverLimitError("warm bottleneck Hopcroft-Karp: more phases than rows (each phase must augment)")
        head = 0
        tail = 0
        for i in range(n):
            if col_of_row[i] < 0:
                layer[i] = 0
                queue[tail] = i
                tail += 1
            else:
                layer[i] = unreached
        found_layer = unreached
        while head < tail:
            i = queue[head]
            head += 1
            if layer[i] >= found_layer:
                break
            for e in range(indptr[i], indptr[i + 1]):
                if lengths[e] > limit:
                    continue
                i2 = row_of_col[indices[e]]
                if i2 < 0:
                    found_layer = layer[i]
                elif layer[i2] == unreached:
                    layer[i2] = layer[i] + 1
                    queue[tail] = i2
                    tail += 1
        if found_layer == unreached:
            return False
        for i in range(n):
            next_edge[i] = indptr[i]
        for root in range(n):
            if col_of_row[root] >= 0 or layer[root] != 0:
                continue
            depth = 0
            stack[0] = root
            while depth >= 0:  # each step advances an edge pointer or pops: bounded by E + n
                i = stack[depth]
                advanced = False
                while next_edge[i] < indptr[i + 1]:
                    e = next_edge[i]
                    next_edge[i] += 1
                    if lengths[e] > limit:
                        continue
                    j = indices[e]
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


def threshold_graph(points, slots, held, limit):
    """Every pair within ``limit`` (m), as CSR ``(indptr, indices, lengths)``, or None past
    ``GRAPH_EDGES_PER_ROW`` pairs per row. ``points`` and ``slots`` in the neighbour lists' frame
    (centred on the slots' mean); ``held`` a perfect matching whose pairs are all within ``limit``."""
    n = points.shape[0]
    neighbours, reach = slot_lists(slots)
    indptr, indices, lengths, covered = _list_graph(np.ascontiguousarray(points), np.ascontiguousarray(slots),
                                                    np.asarray(held, np.int64), neighbours, reach, float(limit))
    if covered.all():
        return indptr, indices, lengths
    open_rows = np.nonzero(~covered)[0]
    tree = cKDTree(slots)
    reach_m = limit * (1.0 + LENGTH_RTOL) + 1e-12  # a margin over the tree's rounding; lengths filter below
    counts = tree.query_ball_point(points[open_rows], r=reach_m, return_length=True)
    if int(indptr[-1]) + int(counts.sum()) > GRAPH_EDGES_PER_ROW * n:
        return None
    found = tree.query_ball_point(points[open_rows], r=reach_m)
    listed = np.repeat(covered, np.diff(indptr))
    rows = np.concatenate([np.repeat(np.arange(n), np.diff(indptr))[listed], np.repeat(open_rows, counts)])
    cols = np.concatenate([indices[listed], np.concatenate(found).astype(np.int64)])
    lengths = pair_lengths(rows, cols, points, slots)
    within = lengths <= limit
    rows, cols, lengths = rows[within], cols[within], lengths[within]
    order = np.argsort(rows, kind="stable")
    new_indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=new_indptr[1:])
    return new_indptr, cols[order], lengths[order]


def _least_threshold(graph, held, lo, hi):
    """The least pair length ``t`` in ``[lo, hi]`` of the graph that admits a perfect matching
    within ``t``, that matching, and the tests run (a binary search over the distinct lengths)."""
    indptr, indices, lengths = graph
    values = np.unique(lengths[(lengths >= lo) & (lengths <= hi)])
    n = held.size
    best = np.asarray(held, np.int64).copy()
    low, high = 0, values.size - 1  # values[high] = hi is feasible: the held matching
    tests = 0
    while low < high:  # halves [low, high] each pass
        tests += 1
        middle = (low + high) // 2
        limit = values[middle]
        col_of_row = np.where(lengths[_held_edges(indptr, indices, best)] <= limit, best, -1)
        row_of_col = np.full(n, -1, dtype=np.int64)
        matched = col_of_row >= 0
        row_of_col[col_of_row[matched]] = np.nonzero(matched)[0]
        if _hopcroft_karp_csr(indptr, indices, lengths, limit, col_of_row, row_of_col):
            best, high = col_of_row, middle
        else:
            low = middle + 1
    return float(values[high]), best, tests


@njit(cache=True)
def _held_edges(indptr, indices, col_of_row):
    """The edge index of each row's matched column in the CSR graph (it must be there)."""
    n = col_of_row.size
    edge = np.empty(n, dtype=np.int64)
    for i in range(n):
        edge[i] = -1
        for e in range(indptr[i], indptr[i + 1]):
            if indices[e] == col_of_row[i]:
                edge[i] = e
                break
        if edge[i] < 0:
            raise SolverLimitError("warm bottleneck: a matched pair is missing from the threshold graph")
    return edge


def solve_bottleneck_warm(rows, columns, warm, rtol=1e-9):
    """Least longest move, then least total, for a square problem, from a previous matching.

    Parameters
    ----------
    rows, columns : (n, 3) float64 — m, validated, same count
    warm : (col_of_row (n,), column labels (n,)) — a previous bottleneck result of the same problem
    rtol : float — the tie-break's allowance above the bottleneck, relative (as the cold solver's)

    Returns
    -------
    As :func:`.bottleneck.solve_bottleneck_points`, or None when the threshold graph is too large.
    """
    origin = columns.mean(axis=0)
    local_r, local_c = rows - origin, columns - origin  # the frame of solve_geometric's keeping start
    held = np.asarray(warm[0], np.int64)
    n = held.size
    hi = float(pair_lengths(np.arange(n), held, local_r, local_c).max())
    nearest = held_nearest(local_r, local_c, held, WARM_SQUARED_CANDIDATES)
    # a lower bound, with a margin for the rounding of squared distances summed in another order
    lo = float(np.sqrt(nearest[1][:, 0].max())) * (1.0 - LENGTH_RTOL)
    tests = 0
    best = held
    if lo < hi * (1.0 - 2.0 * LENGTH_RTOL):  # else hi is the bottleneck to 2e-12 (the cold path's: 1e-9)
        graph = threshold_graph(local_r, local_c, held, hi)
        if graph is None:
            return None
        hi, best, tests = _least_threshold(graph, held, lo, hi)
    tol = rtol * max(1.0, hi)
    # The warm matching is within the limit, so it is the graph's perfect matching (no seed needed).
    # Each drone's nearest slots do not depend on the matching held: they serve the tie-break too.
    col_of_row, u, v, _, tie_stats = solve_geometric(rows, columns, Objective.SUM, (best, warm[1]), limit=hi + tol,
                                                     nearest=nearest)
    return col_of_row, u, v, hi, {"tests": tests, "tie_break": tie_stats}
