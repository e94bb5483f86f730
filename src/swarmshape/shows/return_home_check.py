"""Per pair of smart-return-to-home drones: the distance to keep, the order rules, the exact check.

**Rules** (:func:`pair_rules`): the distance each pair keeps (the distance, or less where the
drones start or end closer) and whether one may fly wholly before the other.

**Check** (:func:`piece_clearances`): two drones come closer than the distance only while both are
on a close pair of pieces (or hover points): for each, the time both are on them is one interval
between consecutive knot times of the two timelines, where the relative position is linear and
its closest approach a quadratic's minimum — the steps :func:`timeline_clearance` takes over the
whole timelines, so the same minimum wherever it is short of the distance.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmshape.shows.blocks import in_blocks
from swarmshape.shows.return_home_geometry import point_segment

__all__ = ["pair_rules", "piece_clearances", "timeline_clearance", "knot_of"]


# ----------------------------------------------------------------------------------------- rules


@njit(cache=True, nogil=True)
def _point_path(x, y, z, vertices, begin, end):
    best = np.inf
    for v in range(begin, end - 1):
        best = min(best, point_segment(x, y, z, vertices, v, v + 1))
    if end - begin == 1:
        rx, ry, rz = vertices[begin, 0] - x, vertices[begin, 1] - y, vertices[begin, 2] - z
        best = np.sqrt(rx * rx + ry * ry + rz * rz)
    return best


@njit(cache=True, nogil=True)
def _rules(lo, hi, vertices, vertex_offsets, sources, targets, first, second, min_distance, tolerance, keep, flags):
    for k in range(lo, hi):
        i, j = first[k], second[k]
        sx, sy, sz = sources[i, 0] - sources[j, 0], sources[i, 1] - sources[j, 1], sources[i, 2] - sources[j, 2]
        tx, ty, tz = targets[i, 0] - targets[j, 0], targets[i, 1] - targets[j, 1], targets[i, 2] - targets[j, 2]
        keep[k] = min(min_distance, np.sqrt(sx * sx + sy * sy + sz * sz), np.sqrt(tx * tx + ty * ty + tz * tz))
        bi, ei = vertex_offsets[i], vertex_offsets[i + 1]
        bj, ej = vertex_offsets[j], vertex_offsets[j + 1]
        i_before = min(_point_path(sources[j, 0], sources[j, 1], sources[j, 2], vertices, bi, ei),
                       _point_path(targets[i, 0], targets[i, 1], targets[i, 2], vertices, bj, ej))
        j_before = min(_point_path(sources[i, 0], sources[i, 1], sources[i, 2], vertices, bj, ej),
                       _point_path(targets[j, 0], targets[j, 1], targets[j, 2], vertices, bi, ei))
        flags[k] = (1 if i_before < keep[k] - tolerance else 0) | (2 if j_before < keep[k] - tolerance else 0)


def pair_rules(vertices, vertex_offsets, sources, targets, first, second, min_distance, tolerance):
    """Per pair ``(i, j)``: the distance to keep, and whether one may fly wholly before the other:
    ``flags`` bit 1 where ``i`` moving while ``j`` hovers at its source, then hovering at home while
    ``j`` moves, comes closer than that (less ``tolerance``), bit 2 the mirror image. Where one bit
    is set, the other drone must be scheduled first: it may not be hovering on this one's path, nor
    this one at home on its path."""
    keep = np.empty(first.size)
    flags = np.empty(first.size, dtype=np.int8)
    in_blocks(_rules, first.size, vertices, vertex_offsets, sources, targets, first, second, min_distance, tolerance,
              keep, flags)
    return keep, flags


# ----------------------------------------------------------------------------------------- check


@njit(cache=True, nogil=True)
def _position(times, positions, begin, end, start, t, k):
    """Position ``(x, y, z)`` at absolute time ``t`` of a timeline whose knots are ``begin:end``
    shifted by ``start``, and the piece it is on (``k``, a hint from the last call, never behind)."""
    if t <= start + times[begin]:
        return positions[begin, 0], positions[begin, 1], positions[begin, 2], begin
    if t >= start + times[end - 1]:
        return positions[end - 1, 0], positions[end - 1, 1], positions[end - 1, 2], end - 1
    while k + 1 < end and start + times[k + 1] <= t:
        k += 1
    t0, t1 = start + times[k], start + times[k + 1]
    w = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    return (positions[k, 0] + w * (positions[k + 1, 0] - positions[k, 0]),
            positions[k, 1] + w * (positions[k + 1, 1] - positions[k, 1]),
            positions[k, 2] + w * (positions[k + 1, 2] - positions[k, 2]), k)


@njit(cache=True, nogil=True)
def _step(px, py, pz, cx, cy, cz):
    """Least squared norm of the relative position moving linearly from ``p`` to ``c``."""
    dx, dy, dz = cx - px, cy - py, cz - pz
    ss = dx * dx + dy * dy + dz * dz
    tau = 0.0
    if ss > 0.0:
        tau = min(1.0, max(0.0, -(px * dx + py * dy + pz * dz) / ss))
    rx, ry, rz = px + tau * dx, py + tau * dy, pz + tau * dz
    return rx * rx + ry * ry + rz * rz


@njit(cache=True, nogil=True)
def _clearance(times, positions, bi, ei, si, bj, ej, sj):
    """Exact closest approach of two piecewise-linear timelines (hover before and after)."""
    ki, kj = bi, bj
    ii, jj = bi, bj  # merge pointers over both knot times
    px = positions[bi, 0] - positions[bj, 0]
    py = positions[bi, 1] - positions[bj, 1]
    pz = positions[bi, 2] - positions[bj, 2]
    best = px * px + py * py + pz * pz
    while ii < ei or jj < ej:
        ti = si + times[ii] if ii < ei else np.inf
        tj = sj + times[jj] if jj < ej else np.inf
        if ti <= tj:
            t = ti
            ii += 1
            if tj == ti:
                jj += 1
        else:
            t = tj
            jj += 1
        xi, yi, zi, ki = _position(times, positions, bi, ei, si, t, ki)
        xj, yj, zj, kj = _position(times, positions, bj, ej, sj, t, kj)
        cx, cy, cz = xi - xj, yi - yj, zi - zj
        best = min(best, _step(px, py, pz, cx, cy, cz))
        px, py, pz = cx, cy, cz
    return np.sqrt(best)


def timeline_clearance(knot_times_s, knot_positions_m, start_s, other_times_s, other_positions_m, other_start_s):
    """Exact closest approach (m) of two drones flying piecewise-linear timelines.

    Each timeline: knot times (s, from 0, increasing) and positions (m); the drone hovers at the
    first knot until ``start_s`` and at the last after ``start_s + times[-1]``.
    """
    times = np.concatenate([np.asarray(knot_times_s, float), np.asarray(other_times_s, float)])
    positions = np.concatenate([np.asarray(knot_positions_m, float), np.asarray(other_positions_m, float)])
    k = len(knot_times_s)
    return float(_clearance(times, positions, 0, k, float(start_s), k, times.shape[0], float(other_start_s)))


@njit(cache=True, nogil=True)
def knot_of(offsets, drone, code):
    """A stored code as the planner's: a piece by its global first knot, -1 and -2 as they are."""
    return offsets[drone] + code if code >= 0 else code


@njit(cache=True, nogil=True)
def _window(times, offsets, drone, code, start):
    """Time (absolute) a drone is on a piece (its knot index) or hovers (-1 at the source, -2 at home),
    and the knot it is on or starts from."""
    if code == -1:
        return -np.inf, start, offsets[drone]
    if code == -2:
        return start + times[offsets[drone + 1] - 1], np.inf, offsets[drone + 1] - 1
    return start + times[code], start + times[code + 1], code


@njit(cache=True, nogil=True)
def _pair_gaps(lo, hi, times, positions, offsets, start, first, second, pp_offsets, pp_a, pp_b, out):
    for p in range(lo, hi):
        i, j = first[p], second[p]
        bi, ei, bj, ej = offsets[i], offsets[i + 1], offsets[j], offsets[j + 1]
        px = positions[bi, 0] - positions[bj, 0]
        py = positions[bi, 1] - positions[bj, 1]
        pz = positions[bi, 2] - positions[bj, 2]
        best = px * px + py * py + pz * pz  # both at their sources
        for q in range(pp_offsets[p], pp_offsets[p + 1]):
            a0, a1, ka = _window(times, offsets, i, knot_of(offsets, i, pp_a[q]), start[i])
            b0, b1, kb = _window(times, offsets, j, knot_of(offsets, j, pp_b[q]), start[j])
            t0, t1 = max(a0, b0), min(a1, b1)
            if t0 > t1:
                continue
            if t0 == -np.inf:
                t0 = t1
            if t1 == np.inf:
                t1 = t0
            xi, yi, zi, _ = _position(times, positions, bi, ei, start[i], t0, ka)
            xj, yj, zj, _ = _position(times, positions, bj, ej, start[j], t0, kb)
            xi1, yi1, zi1, _ = _position(times, positions, bi, ei, start[i], t1, ka)
            xj1, yj1, zj1, _ = _position(times, positions, bj, ej, start[j], t1, kb)
            best = min(best, _step(xi - xj, yi - yj, zi - zj, xi1 - xj1, yi1 - yj1, zi1 - zj1))
        out[p] = np.sqrt(best)


def piece_clearances(times, positions, offsets, start, first, second, pp_offsets, pp_a, pp_b):
    """Per pair: the closest approach while both drones are on a close piece pair (or hover point),
    and at their sources: exact where the pair comes closer than the distance (see the module
    docstring), else at least the distance or the sources' distance."""
    gaps = np.empty(first.size)
    in_blocks(_pair_gaps, first.size, times, positions, offsets, start, first, second, pp_offsets, pp_a, pp_b, gaps)
    return gaps
