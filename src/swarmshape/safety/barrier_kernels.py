"""The safety filter's compiled kernels (numba): the least relative acceleration a one-dimensional
braking barrier allows, and each drone's own least-squares problem over a few half-spaces.

See :mod:`swarmshape.safety.barrier` for what they compute and why it is safe.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["holds", "least_accels", "project_drones", "MAX_WORKING_ROWS"]

TOLERANCE_M = 1e-9  # m: barriers hold to a nanometre (a drone resting on the floor, rounding in its velocity)
MAX_WORKING_ROWS = 24  # a drone's working set; more half-spaces active at once are called infeasible
_BISECTIONS = 60


@njit(cache=True)
def holds(gap_m, rate_mps, accel_mps2, authority_mps2, margin_mps, period_s):
    """Whether a constant relative acceleration ``accel_mps2`` held for ``period_s`` keeps the
    one-dimensional gap ``gap_m + rate·τ + accel·τ²/2 >= 0`` on the whole period and ends inside
    the braking set ``gap(T) >= (max(0, -rate(T)) + margin)² / (2·authority)`` (to ``TOLERANCE_M``)."""
    if gap_m < -TOLERANCE_M:
        return False
    end = gap_m + rate_mps * period_s + 0.5 * accel_mps2 * period_s * period_s
    if end < -TOLERANCE_M:
        return False
    if accel_mps2 > 0.0 and rate_mps < 0.0 and -rate_mps < accel_mps2 * period_s:
        if gap_m - rate_mps * rate_mps / (2.0 * accel_mps2) < -TOLERANCE_M:  # the lowest point inside the period
            return False
    closing = max(0.0, -(rate_mps + accel_mps2 * period_s)) + margin_mps
    return end >= closing * closing / (2.0 * authority_mps2) - TOLERANCE_M


@njit(cache=True)
def least_accels(gap_m, rate_mps, authority_mps2, margin_mps, lowest_mps2, highest_mps2, period_s):
    """For each barrier, the least constant relative acceleration (m/s²) for which :func:`holds`:
    ``-inf`` where even ``lowest`` holds (no constraint), ``+inf`` where not even ``highest`` does
    (no command can keep it), else the bisection's upper end (a value that holds, within 1e-12 of
    the least one relative to the bracket)."""
    n = gap_m.shape[0]
    out = np.empty(n)
    for k in range(n):
        lo, hi = lowest_mps2[k], highest_mps2[k]
        if holds(gap_m[k], rate_mps[k], lo, authority_mps2[k], margin_mps[k], period_s):
            out[k] = -np.inf
            continue
        if not holds(gap_m[k], rate_mps[k], hi, authority_mps2[k], margin_mps[k], period_s):
            out[k] = np.inf
            continue
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if holds(gap_m[k], rate_mps[k], mid, authority_mps2[k], margin_mps[k], period_s):
                hi = mid
            else:
                lo = mid
        out[k] = hi
    return out


@njit(cache=True)
def _solve_subset(nominal, rows, bounds, chosen, size, out):
    """The point nearest ``nominal`` on the planes ``rows[chosen[:size]]·a = bounds[...]``; writes it
    to ``out`` and returns whether the planes are independent and every multiplier is >= 0."""
    if size == 0:
        out[:] = nominal
        return True
    gram = np.empty((size, size))
    rhs = np.empty(size)
    for p in range(size):
        row_p = rows[chosen[p]]
        rhs[p] = row_p[0] * nominal[0] + row_p[1] * nominal[1] + row_p[2] * nominal[2] - bounds[chosen[p]]
        for q in range(size):
            row_q = rows[chosen[q]]
            gram[p, q] = row_p[0] * row_q[0] + row_p[1] * row_q[1] + row_p[2] * row_q[2]
    if np.abs(np.linalg.det(gram)) < 1e-12:
        return False
    multipliers = np.linalg.solve(gram, rhs)
    for p in range(size):
        if multipliers[p] < -1e-12:
            return False
    out[:] = nominal
    for p in range(size):
        out -= multipliers[p] * rows[chosen[p]]
    return True


@njit(cache=True)
def _working_set_solution(nominal, rows, bounds, working, count, out):
    """The exact minimiser of ``|a - nominal|²`` over the half-spaces ``rows[working[:count]]·a <=
    bounds``: in three dimensions at most three are active, so every subset of up to three is tried
    (KKT: multipliers >= 0, every working half-space held); returns False when none is (infeasible)."""
    candidate = np.empty(3)
    chosen = np.empty(3, dtype=np.int64)
    for size in range(4):
        if size > count:
            break
        index = np.arange(size)
        while True:
            for p in range(size):
                chosen[p] = working[index[p]]
            if _solve_subset(nominal, rows, bounds, chosen, size, candidate):
                feasible = True
                for p in range(count):
                    r = rows[working[p]]
                    if r[0] * candidate[0] + r[1] * candidate[1] + r[2] * candidate[2] > bounds[working[p]] + 1e-9:
                        feasible = False
                        break
                if feasible:  # a KKT point of a strictly convex problem: the unique optimum
                    out[:] = candidate
                    return True
            # the next combination of `size` out of `count`
            p = size - 1
            while p >= 0 and index[p] == count - size + p:
                p -= 1
            if p < 0:
                break
            index[p] += 1
            for q in range(p + 1, size):
                index[q] = index[q - 1] + 1
    return False


@njit(cache=True)
def _project(nominal, rows, bounds, out):
    """The least-squares projection of ``nominal`` (3,) onto ``rows·a <= bounds``, by growing a
    working set with the most violated half-space until the working set's optimum holds them all
    (then it is the optimum of all). Returns False when the half-spaces have no common point."""
    working = np.empty(MAX_WORKING_ROWS, dtype=np.int64)
    count = 0
    out[:] = nominal
    for _ in range(MAX_WORKING_ROWS):
        worst, worst_row = 1e-9, -1
        for k in range(rows.shape[0]):
            excess = rows[k, 0] * out[0] + rows[k, 1] * out[1] + rows[k, 2] * out[2] - bounds[k]
            if excess > worst:
                worst, worst_row = excess, k
        if worst_row < 0:
            return True
        working[count] = worst_row
        count += 1
        if not _working_set_solution(nominal, rows, bounds, working, count, out):
            return False
    return False


@njit(cache=True)
def project_drones(nominal, shared_rows, shared_bounds, offsets, own_rows, own_bounds, hard_counts, braking_mps2,
                   solved, feasible):
    """Each drone's own problem: ``min |a_i - nominal_i|²`` subject to the ``shared`` half-spaces (the
    vehicle's reachable polytope) and its own ``own_rows[offsets[i]:offsets[i+1]]`` (its walls first:
    ``hard_counts[i]`` of them, then its pairs). Writes ``solved`` (N, 3) and ``feasible`` (N,).

    Where the whole problem has no solution (``feasible`` False) the priority is walls, then pairs,
    then the formation: the backup brakes away from its pairs at ``braking_mps2`` (along the sum of
    their push directions ``-row/|row|``) as nearly as the walls and the polytope allow; where not
    even those have a common point, the polytope alone."""
    n = nominal.shape[0]
    for i in range(n):
        start, stop = offsets[i], offsets[i + 1]
        if start == stop:  # no walls, no pairs: inside the polytope already, or its projection
            inside = True
            for k in range(shared_rows.shape[0]):
                r = shared_rows[k]
                if r[0] * nominal[i, 0] + r[1] * nominal[i, 1] + r[2] * nominal[i, 2] > shared_bounds[k]:
                    inside = False
                    break
            if inside:
                solved[i] = nominal[i]
                feasible[i] = True
                continue
        size = shared_rows.shape[0] + stop - start
        rows = np.empty((size, 3))
        bounds = np.empty(size)
        rows[: shared_rows.shape[0]] = shared_rows
        bounds[: shared_rows.shape[0]] = shared_bounds
        rows[shared_rows.shape[0]:] = own_rows[start:stop]
        bounds[shared_rows.shape[0]:] = own_bounds[start:stop]
        point = np.empty(3)
        if _project(nominal[i], rows, bounds, point):
            solved[i] = point
            feasible[i] = True
            continue
        feasible[i] = False
        hard = shared_rows.shape[0] + hard_counts[i]
        push = np.zeros(3)
        for k in range(hard, size):
            push -= rows[k] / max(np.sqrt(np.sum(rows[k] ** 2)), 1e-300)
        length = np.sqrt(np.sum(push ** 2))
        backup = nominal[i].copy() if length < 1e-12 else push * (braking_mps2 / length)
        if _project(backup, rows[:hard], bounds[:hard], point):
            solved[i] = point
        elif _project(backup, shared_rows, shared_bounds, point):
            solved[i] = point
        else:
            solved[i] = nominal[i]

