"""Reduced costs ``C_ij - u_i - v_j`` computed exactly, and the optimality gap they prove.

The certificates (:mod:`swarmshape.assignment.certify`) do not compare each reduced cost with a
tolerance; they add up what the duals fail by into a bound on the *optimality gap*. For any other
complete matching ``σ`` (LP duality, ``r_ij = C_ij - u_i - v_j``):

``cost(ours) - cost(σ) <= Σ_i |r_i,ours(i)| + Σ_i max(0, -min_j r_ij) + S``

with ``S`` the rectangular sign conditions' shortfall (see :mod:`~swarmshape.assignment.certify`).
The certificate passes when that bound is at most ``rtol · Σ_i max(1, |C_i,ours(i)|)``: the
matching's total is then within ``rtol`` of the optimum, relative to the costs (a floor of 1 m
or m² per matched pair), never to the duals. Two consequences:

* each ``r_ij`` is computed with error-free transformations (Knuth's two-sum): the exact
  difference of the three float64 numbers given, up to one rounding of the result. No duals pass
  by rounding, however large, and a common shift of the duals (``u + c``, ``v - c``, the same LP
  value) only adds the rounding it really causes: by 1e13 that is ~1e-3 per pair, summed;
* one far drone cannot widen the other pairs' tolerance beyond what its own cost adds to the
  total: a single tolerance ``rtol · max C`` per pair allowed ``N · rtol · max C`` in all and let a
  random permutation of the others pass; here the whole matching may be ``rtol`` of its total
  from the optimum, not more.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["pair_cost", "reduced_costs", "row_least_reduced", "slot_columns", "block_costs", "count_below", "SCAN_BLOCK"]

_ROUNDING = 4 * np.finfo(np.float64).eps  # bound on the plain evaluation's error, per unit of |c| + |u| + |v|
#: Slots per block of the all-pairs scans: each block's costs are one loop the compiler vectorises
#: (three coordinate arrays, no branch), and only a block holding a candidate is looked at pair by
#: pair (measured at 16,000²: 0.5 ns a pair for squared costs, 0.9 ns for distances, against 2.5 ns
#: pair by pair)
SCAN_BLOCK = 256


def reduced_costs(cost, u, v):
    """``C - u - v`` elementwise, the exact difference of the given float64 numbers rounded once
    (two-sum); ``+inf`` where ``cost`` is ``+inf``. ``u`` and ``v`` broadcast against ``cost``."""
    cost, u, v = np.broadcast_arrays(np.asarray(cost, float), np.asarray(u, float), np.asarray(v, float))
    allowed = np.isfinite(cost)
    c = np.where(allowed, cost, 0.0)
    first, first_error = _two_sum(c, -u)
    second, second_error = _two_sum(first, -v)
    return np.where(allowed, second + (first_error + second_error), np.inf)


def _two_sum(a, b):
    """``(s, e)`` with ``s = fl(a + b)`` and ``a + b = s + e`` exactly (Knuth)."""
    s = a + b
    b_part = s - a
    a_part = s - b_part
    return s, (a - a_part) + (b - b_part)


@njit(cache=True, inline="always")
def pair_cost(positions, i, slots, j, squared):
    """``|p_i - s_j|`` (m), or its square (m²) when ``squared``."""
    dx = positions[i, 0] - slots[j, 0]
    dy = positions[i, 1] - slots[j, 1]
    dz = positions[i, 2] - slots[j, 2]
    c = dx * dx + dy * dy + dz * dz
    return c if squared else np.sqrt(c)


def slot_columns(slots):
    """``(3, M)`` contiguous coordinates of ``(M, 3)`` slots: the layout :func:`block_costs` reads."""
    return np.ascontiguousarray(np.asarray(slots, dtype=float).T)


@njit(cache=True)
def block_costs(px, py, pz, sx, sy, sz, squared, costs):
    """``costs[q] = |p - s_q|`` (m), or its square (m²) when ``squared``, for one block of slots
    given as three coordinate arrays of equal length: the values of :func:`pair_cost`, bit for bit."""
    for q in range(sx.size):
        dx = px - sx[q]
        dy = py - sy[q]
        dz = pz - sz[q]
        c = dx * dx + dy * dy + dz * dz
        costs[q] = c if squared else np.sqrt(c)


@njit(cache=True)
def count_below(values, width, threshold):
    """How many of ``values[:width]`` are below ``threshold``."""
    hits = 0
    for q in range(width):
        hits += values[q] < threshold
    return hits


@njit(cache=True)
def _block_lower(costs, width, u, v, longest, lower):
    """``lower[q]``: below the exact ``costs[q] - u - v[q]`` (the plain value less its rounding
    bound), ``+inf`` for pairs longer than ``longest``."""
    for q in range(width):
        c = costs[q]
        plain = c - u - v[q]
        bound = plain - _ROUNDING * (abs(c) + abs(u) + abs(v[q]))
        lower[q] = bound if c <= longest else np.inf


@njit(cache=True, inline="always")
def _reduced_one(c, u, v):
    s = c - u
    b_part = s - c
    first_error = (c - (s - b_part)) + (-u - b_part)
    t = s - v
    b_part = t - s
    second_error = (s - (t - b_part)) + (-v - b_part)
    return t + (first_error + second_error)


@njit(cache=True, parallel=True)
def _least_kernel(positions, columns, u, v, squared, longest):
    count = positions.shape[0]
    m = columns.shape[1]
    sx, sy, sz = columns[0], columns[1], columns[2]
    least = np.empty(count)
    for i in prange(count):
        costs = np.empty(SCAN_BLOCK)
        lower = np.empty(SCAN_BLOCK)
        smallest = np.inf
        for start in range(0, m, SCAN_BLOCK):
            end = min(start + SCAN_BLOCK, m)
            block_costs(positions[i, 0], positions[i, 1], positions[i, 2], sx[start:end], sy[start:end],
                        sz[start:end], squared, costs)
            _block_lower(costs, end - start, u[i], v[start:end], longest, lower)  # within 4 eps of exact
            if count_below(lower, end - start, smallest) == 0:
                continue  # no pair of the block can be the row's least: no exact evaluation
            for q in range(end - start):
                if lower[q] >= smallest:
                    continue
                reduced = _reduced_one(costs[q], u[i], v[start + q])
                if reduced < smallest:
                    smallest = reduced
        least[i] = smallest
    return least


def row_least_reduced(positions, slots, u, v, squared: bool, longest: float = np.inf):
    """Each drone's least exact :func:`reduced_costs` value over *every* slot, costs from the
    coordinates (``|p_i - s_j|`` m, or its square m²): O(N·M) time in a compiled parallel loop,
    O(N) memory. With ``longest`` (distance costs only, m) longer pairs are not allowed."""
    return _least_kernel(np.ascontiguousarray(positions, dtype=float), slot_columns(slots), np.asarray(u, float),
                         np.asarray(v, float), bool(squared), float(longest))
