"""An ε-scaling auction on the sparse candidate graph: the start of a cold Kuhn–Munkres solve.

:func:`.km.sparse_solve` spends its time in one Dijkstra per free row when most rows are free (a
cold solve, a solve from a coarse start's labels, or a warm solve whose labels the new edges
broke). A forward auction (Bertsekas) with ε-scaling reaches an ε-optimal matching of the same
graph in a few bids per row; ``sparse_solve`` then hands its matching and labels to its own warm
path, which frees every matched row that is not tight (``_repair``) and re-augments those rows
by shortest paths: the result is exact as before, only found faster.

The algorithm (costs ``C_ij`` on the CSR edges; minimisation)
----------------------------------------------------------
Labels ``v`` are :mod:`.km`'s column labels: the auction's prices of the benefit ``a_ij = -C_ij``
are ``p_j = -v_j``, a row's reduced cost is ``r_ij = C_ij - v_j`` and its implicit label
``u_i = r_i,σ(i)``. A matched row is **ε-complementary-slack** (ε-CS) when
``r_i,σ(i) <= min_j r_ij + ε`` over its edges, i.e. ``C_ij - v_j >= u_i - ε`` for every edge:
the KM's dual feasibility up to ε.

1. ``ε = EPS_START_SHARE · max|C|``; the labels and the matching given are kept (rows that are
   not ε-CS are freed).
2. A phase: every row that is not ε-CS is freed and queued (FIFO, by index). A queued row ``i``
   scans its CSR slice for its best reduced cost ``r1`` (column ``j1``, first of equals) and the
   second best ``r2`` (``r1 + span + ε`` for a row with one edge), lowers ``v_j1`` by
   ``r2 - r1 + ε`` (its bid: ``r_ij1`` becomes ``r2 + ε``, so row ``i`` is ε-CS), takes ``j1``,
   and the row that held ``j1`` is queued (Gauss–Seidel: every bid sees the labels of the
   last). Labels only fall, so a matched row stays ε-CS until it is outbid; the phase ends when
   no row is free. At most ``BIDS_PER_EDGE · E + n`` bids per phase: past that the graph is
   taken to have no perfect matching (its labels would fall forever) and the start gives up.
3. ``ε ← max(ε / EPS_FACTOR, ε_min)`` and repeat from 2, the labels kept; after the phase at
   ``ε_min = max(EPS_FINAL_SHARE · max|C|, 2⁻⁴⁰ · (max|C| + max|v|))`` (the second term keeps
   each bid above float64's resolution of the labels) the matching is returned. At most
   ``log(ε0/ε_min) / log(EPS_FACTOR) + 1`` phases (9 with the constants below).

Units: those of the costs (m for ``sum``, m² of the centred kernel for ``sum_squared``, which may
be negative); ε in the same unit. Deterministic: no randomness, a fixed scan and queue order.

Measured (2 shared cores; the 24 sparse solves of the four cold 16,000-drone ``assign`` calls,
take-off grid to a sphere shell and Experiment 1's cloud to a V, ``sum`` and ``sum_squared``,
50-120 edges a row): the KM alone 41.3 s in all, 12.5 s with this start wherever more than half
the rows are free (11.3 s choosing the faster per solve). The show's round from the coarse
labels: KM 2.6 s, auction 0.34 s (71 bids a row, 9 phases) and finish 0.013 s (it re-augments
8,600 rows, each a Dijkstra of a few columns); its next round (98 % of the rows freed) 4.2 s
against 0.33 s. Where the KM is quicker: Experiment 1's fourth round (84 % freed but labels
nearly right) 1.1 s against 1.7 s, as the auction re-bids every row. ``EPS_FINAL_SHARE`` 1e-7
left Experiment 1's finish up to 1.9 s (``max|C|`` is 2.7e5 m there, the gaps that matter far
smaller); 1e-9 to 1e-12 leave it below 0.25 s. ``EPS_START_SHARE`` 1e-2 and 1e-3 were alike;
1e-5 and below ran a cold start into the bid cap. ``EPS_FACTOR`` 4 and 8 were alike. The largest
phase took 0.25-0.5 bids an edge (plus one a row).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["BIDS_PER_EDGE", "EPS_FACTOR", "EPS_FINAL_SHARE", "EPS_START_SHARE", "auction_start"]

EPS_START_SHARE = 0.01  # ε0 = EPS_START_SHARE · max|C|
EPS_FINAL_SHARE = 1e-9  # ε_min = EPS_FINAL_SHARE · max|C| (then the KM finish repairs the rest)
EPS_FACTOR = 8.0  # ε falls by this factor a phase
#: Bids a phase may take, per edge (plus one per row). 4 (8 times the largest phase of the cold
#: solves measured) was too few for the warm rounds of Experiment 1's assembly at 16,000
#: (``bench_keeping.py --cases assembly``): a round of near-tied far slots (99.8 % of the rows
#: freed, 524,000 edges) went past it in its 6th phase after 0.58 s, and the shortest paths then
#: took 6.5 s; with 16 the auction finishes in 1.1 s (7.3 M bids in all) and the step takes 3.0-3.3
#: s instead of 8.6-9.5 s. A phase that needs more is taken to have no perfect matching.
BIDS_PER_EDGE = 16
FLOAT_FLOOR = 2.0 ** -40  # ε_min >= this share of the labels' and costs' magnitude


@njit(cache=True)
def _best_two(i, indptr, indices, data, v):
    """Row ``i``'s least reduced cost ``r1`` (its column ``j1``, the first of equals) and the second least."""
    j1 = -1
    r1 = np.inf
    r2 = np.inf
    for e in range(indptr[i], indptr[i + 1]):
        r = data[e] - v[indices[e]]
        if r < r2:
            if r < r1:
                r2 = r1
                r1 = r
                j1 = indices[e]
            else:
                r2 = r
    return j1, r1, r2


@njit(cache=True)
def _free_loose(indptr, indices, data, v, col_of_row, row_of_col, eps, queue):
    """Free every matched row that is not ε-CS; queue every free row (by index). Returns the queue's size."""
    size = 0
    for i in range(col_of_row.size):
        j_own = col_of_row[i]
        if j_own >= 0:
            own = np.inf
            best = np.inf
            for e in range(indptr[i], indptr[i + 1]):
                r = data[e] - v[indices[e]]
                best = min(best, r)
                if indices[e] == j_own:
                    own = r
            if own - best <= eps:
                continue
            col_of_row[i] = -1
            row_of_col[j_own] = -1
        queue[size] = i
        size += 1
    return size


@njit(cache=True)
def _phase(indptr, indices, data, v, col_of_row, row_of_col, eps, span, queue, size, cap):
    """Gauss–Seidel bidding of the queued rows at ``eps`` until none is free; the bids, or -1 past ``cap``."""
    n = col_of_row.size
    head = 0
    bids = 0
    while size > 0:
        if bids >= cap:
            return -1
        bids += 1
        i = queue[head]
        head = head + 1 if head + 1 < n else 0
        size -= 1
        j1, r1, r2 = _best_two(i, indptr, indices, data, v)
        if r2 == np.inf:  # one edge: its column is the row's in every perfect matching
            r2 = r1 + span + eps
        v[j1] -= r2 - r1 + eps
        k = row_of_col[j1]
        if k >= 0:  # outbid: queued again (the queue holds each free row once, so at most n)
            col_of_row[k] = -1
            tail = head + size
            queue[tail - n if tail >= n else tail] = k
            size += 1
        col_of_row[i] = j1
        row_of_col[j1] = i
    return bids


@njit(cache=True)
def _auction(indptr, indices, data, v, col_of_row, row_of_col, eps0, eps_min, factor, cap, counts):
    """The ε-scaling loop (module docstring, steps 1-3) in place; the final ε, or -1.0 past a phase's cap.

    ``counts`` receives the bids and the phases.
    """
    queue = np.empty(col_of_row.size, dtype=np.int64)
    span = data.max() - data.min()
    eps = max(eps0, eps_min)
    counts[0] = 0
    counts[1] = 0
    while True:  # ε falls by ``factor`` > 1 a pass down to eps_min: log(eps0/eps_min)/log(factor) + 1 passes
        size = _free_loose(indptr, indices, data, v, col_of_row, row_of_col, eps, queue)
        bids = _phase(indptr, indices, data, v, col_of_row, row_of_col, eps, span, queue, size, cap)
        counts[1] += 1
        if bids < 0:
            return -1.0
        counts[0] += bids
        if eps <= eps_min:
            return eps
        eps = max(eps / factor, eps_min)


def auction_start(indptr, indices, data, v, col_of_row=None, counts=None):
    """An ε-optimal matching of a sparse problem and its column labels, by ε-scaling auction.

    Parameters
    ----------
    indptr : (n + 1,) int64, indices : (E,) int64, data : (E,) float64 — the CSR graph (row ``i``'s
        edges ``indices[indptr[i]:indptr[i + 1]]``, costs ``data``, any sign, no NaN)
    v : (n,) float64 — starting column labels (:mod:`.km`'s convention; prices ``-v``)
    col_of_row : (n,) int64, optional — a starting (partial) matching, -1 for free rows
    counts : (2,) int64, optional — receives the bids and the phases

    Returns
    -------
    (col_of_row, v, eps) — a perfect matching on the graph, labels with ``C_ij - v_j >= u_i - eps``
    for every edge (``u_i = C_i,σ(i) - v_σ(i)``) and that ``eps``; or ``None`` when a row or a column
    has no edge or a phase went past its bid cap (no perfect matching, or one too hard to price).
    The inputs are not changed.
    """
    n = indptr.size - 1
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0), 0.0
    if bool(np.any(np.diff(indptr) == 0)) or not bool(np.all(np.bincount(indices, minlength=n))):
        return None  # an isolated row or column: no perfect matching
    v = np.array(v, dtype=np.float64)
    col_of_row = np.full(n, -1, dtype=np.int64) if col_of_row is None else np.array(col_of_row, dtype=np.int64)
    row_of_col = np.full(n, -1, dtype=np.int64)
    matched = col_of_row >= 0
    row_of_col[col_of_row[matched]] = np.nonzero(matched)[0]
    scale = float(np.abs(data).max()) or 1.0
    eps_min = max(EPS_FINAL_SHARE * scale, FLOAT_FLOOR * (scale + float(np.abs(v).max())))
    cap = int(BIDS_PER_EDGE * indices.size) + n
    counts = np.zeros(2, dtype=np.int64) if counts is None else counts
    eps = _auction(indptr, indices, data, v, col_of_row, row_of_col, EPS_START_SHARE * scale, eps_min, EPS_FACTOR,
                   cap, counts)
    if eps < 0.0:
        return None
    return col_of_row, v, eps
