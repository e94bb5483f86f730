"""Smart-return-to-home schedule: each drone's start time, by prioritised planning.

**Schedule (prioritised planning).** A drone may be scheduled only after every drone whose source
lies near its path (it must not be hovering there when this one passes) and every drone whose path
passes near its home (it must not be hovering there yet); among those free, the longest flights
go first. Each takes the earliest start ``>= 0`` outside its **forbidden intervals**: for a close
piece pair, the starts at which the two come within the distance form one interval, exactly — in
the piece's own time ``τ`` and the absolute time ``t`` the relative position is affine, so the
close set is the intersection of a box with a (possibly degenerate) ellipse, convex, and
``s = t − τ`` ranges over an interval whose ends lie at the box's corners, where its edges cross
the ellipse, or where ``s`` is extreme on the ellipse (all solved in closed form); a hover against
a piece gives a half-line. The earliest free start is the least point outside all of them, found
by jumping to the farthest end of the intervals holding the point; an interval of two moving
pieces lies within the pieces' time box, and is solved only where that bound could move the jump.
Where a cycle of sources on each other's paths leaves no start free, the drones standing in the
way are taken out, this drone placed ever later (0.25 s steps) and they put back, until all fit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmshape.shows.point_pairs import heap_pop, heap_push
from swarmshape.shows.return_home_check import knot_of
from swarmshape.shows.return_home_geometry import within

__all__ = ["schedule_starts"]

_REPAIR_ATTEMPTS = 4000
_REPAIR_STEP_S = 0.25
_SHRINK_M = 0.5 * 1e-9  # forbidden intervals: closer than the distance to keep less this (rounding)


@njit(cache=True, nogil=True, error_model="numpy")
def _piece_of(times, positions, offsets, drone, code):
    """Start point ``(x, y, z)``, velocity ``(x, y, z)``, start time and duration of a piece; a
    hover has velocity 0."""
    if code == -1:
        k = offsets[drone]
        return positions[k, 0], positions[k, 1], positions[k, 2], 0.0, 0.0, 0.0, 0.0, 0.0
    if code == -2:
        k = offsets[drone + 1] - 1
        return positions[k, 0], positions[k, 1], positions[k, 2], 0.0, 0.0, 0.0, times[k], 0.0
    tau = times[code + 1] - times[code]
    return (positions[code, 0], positions[code, 1], positions[code, 2],
            (positions[code + 1, 0] - positions[code, 0]) / tau, (positions[code + 1, 1] - positions[code, 1]) / tau,
            (positions[code + 1, 2] - positions[code, 2]) / tau, times[code], tau)


@njit(cache=True, nogil=True, error_model="numpy")
def _moving_pair(kx, ky, kz, ux, uy, uz, la, wx, wy, wz, lb, radius):
    """Range of ``t' − τ'`` over ``{(τ', t') in [0, la] × [0, lb] : |K + U τ' − W t'| <= R}``
    (convex: a ball's preimage in a box), from the box's corners, the edges' crossings of the
    boundary and the two points where ``t' − τ'`` is extreme on it; (lo, hi), empty when lo > hi.
    (Sums start from 0.0, as numpy's do, so that every rounding is the same.)"""
    lo, hi = np.inf, -np.inf
    for tau in (0.0, la):
        a0, a1 = within(kx + ux * tau, ky + uy * tau, kz + uz * tau, -wx, -wy, -wz, radius, lb)
        if a0 <= a1:
            lo, hi = min(lo, a0 - tau, a1 - tau), max(hi, a0 - tau, a1 - tau)
    for t in (0.0, lb):
        a0, a1 = within(kx - wx * t, ky - wy * t, kz - wz * t, ux, uy, uz, radius, la)
        if a0 <= a1:
            lo, hi = min(lo, t - a0, t - a1), max(hi, t - a0, t - a1)
    uu = 0.0 + ux * ux + uy * uy + uz * uz
    ww = 0.0 + wx * wx + wy * wy + wz * wz
    uw = 0.0 + ux * wx + uy * wy + uz * wz
    det = uu * ww - uw * uw
    if det > 1e-12 * uu * ww and det > 0.0:
        uk, wk = 0.0 + ux * kx + uy * ky + uz * kz, -(0.0 + wx * kx + wy * ky + wz * kz)
        z0 = -(ww * uk + uw * wk) / det
        z1 = -(uw * uk + uu * wk) / det
        rx, ry, rz = kx + ux * z0 - wx * z1, ky + uy * z0 - wy * z1, kz + uz * z0 - wz * z1
        rho2 = radius * radius - (0.0 + rx * rx + ry * ry + rz * rz)
        dx, dy, dz = ux - wx, uy - wy, uz - wz
        q = (0.0 + dx * dx + dy * dy + dz * dz) / det
        if rho2 > 0.0 and q > 0.0:
            g0, g1 = (-ww + uw) / det, (-uw + uu) / det
            scale = np.sqrt(rho2 / q)
            for sign in (-1.0, 1.0):
                tau, t = z0 + sign * scale * g0, z1 + sign * scale * g1
                if -1e-12 <= tau <= la + 1e-12 and -1e-12 <= t <= lb + 1e-12:
                    lo, hi = min(lo, t - tau), max(hi, t - tau)
    return lo, hi


@njit(cache=True, nogil=True, error_model="numpy")
def _forbidden(times, positions, offsets, durations, pick, a, other, b, s_other, radius):
    """Starts ``s`` of ``pick`` at which its piece ``a`` comes within ``radius`` of ``other``'s piece
    ``b`` (``other`` starting at ``s_other``): one open interval (lo, hi), empty when lo >= hi.
    Codes: a knot index for the piece from it to the next knot, -1 hover at the source (before
    the start), -2 hover at home (after the arrival)."""
    pax, pay, paz, uax, uay, uaz, ta, la = _piece_of(times, positions, offsets, pick, a)
    pbx, pby, pbz, ubx, uby, ubz, tb, lb = _piece_of(times, positions, offsets, other, b)
    da, db = durations[pick], durations[other]
    if a >= 0 and b >= 0:
        lo, hi = _moving_pair(pax - pbx, pay - pby, paz - pbz, uax, uay, uaz, la, ubx, uby, ubz, lb, radius)
        shift = s_other + tb - ta
        return lo + shift, hi + shift
    if a < 0 and b < 0:  # two hover points: only source against home can be closer than kept
        if 0.0 + (pax - pbx) ** 2 + (pay - pby) ** 2 + (paz - pbz) ** 2 >= radius * radius:
            return 0.0, 0.0
        if a == -1:  # pick waits at its source while other is home: pick starting after other arrives
            return s_other + db - 1e-7, np.inf
        return -np.inf, s_other - da + 1e-7  # pick home while other still waits at its source
    if a < 0:  # pick hovers at a point, other moves: when is other within radius of it?
        u0, u1 = within(pbx - pax, pby - pay, pbz - paz, ubx, uby, ubz, radius, lb)
        if u0 > u1:
            return 0.0, 0.0
        if a == -1:  # pick still there at some such moment
            return s_other + tb + u0, np.inf
        return -np.inf, s_other + tb + u1 - da
    u0, u1 = within(pax - pbx, pay - pby, paz - pbz, uax, uay, uaz, radius, la)  # other hovers, pick moves
    if u0 > u1:
        return 0.0, 0.0
    if b == -1:  # other waits at its source until s_other
        return -np.inf, s_other - ta - u0
    return s_other + db - ta - u1, np.inf


@njit(cache=True, nogil=True, error_model="numpy")
def _codes(offsets, pair_first, pp_a, pp_b, pick, j, k, q):
    """The codes (planner's: global knots, -1, -2) of triple ``q`` of pair ``k``: ``pick``'s, then ``j``'s."""
    a, b = (pp_a[q], pp_b[q]) if pair_first[k] == pick else (pp_b[q], pp_a[q])
    return knot_of(offsets, pick, a), knot_of(offsets, j, b)


@njit(cache=True, nogil=True, error_model="numpy")
def _collect(path, graph, pick, start, done, lo_buf, hi_buf, who_buf, ref_buf, bound):
    """The forbidden start intervals of ``pick`` from every scheduled neighbour (which one in
    ``who_buf``): their count. With ``bound``, an interval of two moving pieces is left unsolved,
    held by its bound ``shift + [−la, lb]`` (``t' − τ'`` over the pieces' box) and its triple and
    pair in ``ref_buf`` (-1 there: solved)."""
    times, positions, offsets, durations = path
    adj_offsets, adj_other, adj_pair, pair_first, pp_offsets, pp_a, pp_b, keep = graph
    m = 0
    for e in range(adj_offsets[pick], adj_offsets[pick + 1]):
        j, k = adj_other[e], adj_pair[e]
        if not done[j]:
            continue
        for q in range(pp_offsets[k], pp_offsets[k + 1]):
            a, b = _codes(offsets, pair_first, pp_a, pp_b, pick, j, k, q)
            if bound and a >= 0 and b >= 0:
                shift = start[j] + times[b] - times[a]
                margin = 1e-9 * (1.0 + abs(shift))  # beyond the solution's rounding
                lo_buf[m] = shift - (times[a + 1] - times[a]) - margin
                hi_buf[m] = shift + (times[b + 1] - times[b]) + margin
                ref_buf[m, 0], ref_buf[m, 1] = q, k
            else:
                lo, hi = _forbidden(times, positions, offsets, durations, pick, a, j, b, start[j], keep[k] - _SHRINK_M)
                if not lo < hi:
                    continue
                lo_buf[m], hi_buf[m] = lo, hi
                ref_buf[m, 0] = -1
            who_buf[m] = j
            m += 1
    return m


@njit(cache=True, nogil=True, error_model="numpy")
def _earliest_start(path, graph, pick, start, done, lo_buf, hi_buf, who_buf, ref_buf, floor):
    """Earliest start >= ``floor`` of drone ``pick`` outside every scheduled neighbour's forbidden
    intervals (exact, to rounding): inf when there is none.

    The least point not inside any of the open intervals: from ``floor``, jump to the largest end of
    the intervals holding the point until none does. An interval of two moving pieces is solved
    (:func:`_moving_pair`) only where its bound (:func:`_collect`) holds a point the jumps visit and
    reaches beyond the jump known so far (else it ends before every later point too)."""
    times, positions, offsets, durations = path
    pair_first, pp_a, pp_b, keep = graph[3], graph[5], graph[6], graph[7]
    m = _collect(path, graph, pick, start, done, lo_buf, hi_buf, who_buf, ref_buf, True)
    s = floor
    while s < np.inf:
        best = s  # the farthest end of the solved intervals holding s, then of the bounds solved
        for x in range(m):
            if ref_buf[x, 0] < 0 and lo_buf[x] < s < hi_buf[x]:
                best = max(best, hi_buf[x])
        for x in range(m):
            if ref_buf[x, 0] < 0 or not lo_buf[x] < s < hi_buf[x] or hi_buf[x] <= best:
                continue  # a bound ending before the jump cannot hold any later point either
            q, k, j = ref_buf[x, 0], ref_buf[x, 1], who_buf[x]
            a, b = _codes(offsets, pair_first, pp_a, pp_b, pick, j, k, q)
            lo, hi = _forbidden(times, positions, offsets, durations, pick, a, j, b, start[j], keep[k] - _SHRINK_M)
            lo_buf[x], hi_buf[x] = (lo, hi) if lo < hi else (np.inf, -np.inf)
            ref_buf[x, 0] = -1
            if lo_buf[x] < s < hi_buf[x]:
                best = max(best, hi_buf[x])
        if best == s:
            break
        s = best
    return s


@njit(cache=True, nogil=True, error_model="numpy")
def _blockers(path, graph, pick, start, done, lo_buf, hi_buf, who_buf, ref_buf):
    """Scheduled neighbours that forbid every late enough start of ``pick``."""
    m = _collect(path, graph, pick, start, done, lo_buf, hi_buf, who_buf, ref_buf, False)
    return np.unique(who_buf[:m][hi_buf[:m] == np.inf])


@njit(cache=True, nogil=True, error_model="numpy")
def _schedule(path, graph, dep_offsets, dep_after, indegree):
    """Prioritised planning: free drones, longest first, each at its earliest safe start.

    ``path``: (times, positions, offsets, durations); ``graph``: (adj_offsets, adj_other, adj_pair,
    pair_first, pp_offsets, pp_a, pp_b, keep), see :func:`_adjacency`."""
    durations, adj_offsets, adj_pair, pp_offsets = path[3], graph[0], graph[2], graph[4]
    n = durations.shape[0]
    start = np.zeros(n)
    done = np.zeros(n, dtype=np.bool_)
    remaining = indegree.copy()
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(-durations, kind="mergesort")] = np.arange(n)
    heap = np.empty(n + 1, dtype=np.int64)
    size = 0
    for v in range(n):
        if remaining[v] == 0:
            size = heap_push(heap, size, rank[v] * n + v)
    most = 0
    for v in range(n):
        total = 0
        for e in range(adj_offsets[v], adj_offsets[v + 1]):
            total += pp_offsets[adj_pair[e] + 1] - pp_offsets[adj_pair[e]]
        most = max(most, total)
    lo_buf, hi_buf, who_buf = np.empty(most + 1), np.empty(most + 1), np.empty(most + 1, dtype=np.int64)
    ref_buf = np.empty((most + 1, 2), dtype=np.int64)
    failed = 0
    for _ in range(n):
        if size > 0:
            key, size = heap_pop(heap, size)
            pick = key % n
        else:  # a cycle: the drone with the fewest unscheduled predecessors (the final check decides)
            pick, fewest = -1, n + 1
            for v in range(n):
                if not done[v] and remaining[v] < fewest:
                    pick, fewest = v, remaining[v]
        s = _earliest_start(path, graph, pick, start, done, lo_buf, hi_buf, who_buf, ref_buf, 0.0)
        if np.isfinite(s):
            start[pick] = s
            done[pick] = True
        else:
            # no start works while some scheduled neighbours stand in the way for good (a source on
            # a path, both ways: a cycle the order cannot break): take those out and place this
            # drone and then them again, this one ever later until all of them fit
            redo = _blockers(path, graph, pick, start, done, lo_buf, hi_buf, who_buf, ref_buf)
            done[redo] = False
            floor = 0.0
            placed = False
            for _attempt in range(_REPAIR_ATTEMPTS):
                s = _earliest_start(path, graph, pick, start, done, lo_buf, hi_buf, who_buf, ref_buf, floor)
                if not np.isfinite(s):
                    break
                start[pick] = s
                done[pick] = True
                fits = 0
                for j in redo:
                    t = _earliest_start(path, graph, j, start, done, lo_buf, hi_buf, who_buf, ref_buf, 0.0)
                    if not np.isfinite(t):
                        break
                    start[j] = t
                    done[j] = True
                    fits += 1
                if fits == redo.shape[0]:
                    placed = True
                    break
                done[redo] = False
                done[pick] = False
                floor = s + _REPAIR_STEP_S
            if not placed:  # give up: the final check names the pair
                failed += 1
                start[pick] = 0.0
                done[pick] = True
                done[redo] = True
        for e in range(dep_offsets[pick], dep_offsets[pick + 1]):
            w = dep_after[e]
            remaining[w] -= 1
            if remaining[w] == 0 and not done[w]:
                size = heap_push(heap, size, rank[w] * n + w)
    return start, failed


@njit(cache=True)
def _adjacency(n, first, second):
    """Pairs by drone, both ways (CSR): ``adj_other`` the other drone, ``adj_pair`` the pair; per drone
    the pairs it is first in, then those it is second in, each in pair order."""
    offsets = np.zeros(n + 1, dtype=np.int64)
    for k in range(first.shape[0]):
        offsets[first[k] + 1] += 1
        offsets[second[k] + 1] += 1
    for v in range(n):
        offsets[v + 1] += offsets[v]
    fill = offsets[:-1].copy()
    other = np.empty(2 * first.shape[0], dtype=np.int32)
    pair = np.empty(2 * first.shape[0], dtype=np.int32)
    for side in range(2):
        for k in range(first.shape[0]):
            v, w = (first[k], second[k]) if side == 0 else (second[k], first[k])
            other[fill[v]], pair[fill[v]] = w, k
            fill[v] += 1
    return offsets, other, pair


def _precedence(n, first, second, flags):
    """Precedence of the drones (CSR by the drone to go first): where ``i`` wholly before ``j`` is
    short, ``j`` goes first (and the mirror image): ``(dep_offsets, dep_after, indegree)``."""
    i_first, j_first = flags == 2, flags == 1  # one way only: where both are short, the order cannot help
    edges_from = np.concatenate([first[i_first], second[j_first]])
    edges_to = np.concatenate([second[i_first], first[j_first]])
    by_from = np.argsort(edges_from, kind="stable")
    dep_offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(edges_from, minlength=n), out=dep_offsets[1:])
    indegree = np.bincount(edges_to, minlength=n).astype(np.int64)
    return dep_offsets, edges_to[by_from].astype(np.int64), indegree


def schedule_starts(times, positions, offsets, durations, first, second, pp_offsets, pp_a, pp_b, keep, flags):
    """Start time (s) of every drone, each at its earliest safe start in priority order.

    Parameters
    ----------
    times, positions, offsets : the drones' knots (s from their start, m) and their CSR offsets
    durations : (N,) float64 ndarray — s, each drone's flight
    first, second, pp_offsets, pp_a, pp_b : the close pairs and their codes, CSR by pair
        (:func:`~swarmshape.shows.return_home_pairs.close_path_pairs`)
    keep, flags : per pair the distance to keep (m) and the order flags
        (:func:`~swarmshape.shows.return_home_check.pair_rules`)

    Returns
    -------
    start : (N,) float64 ndarray — s
    failed : int — drones no repair placed (the final check names the pair)
    """
    n = durations.shape[0]
    adj_offsets, adj_other, adj_pair = _adjacency(n, first, second)
    dep_offsets, dep_after, indegree = _precedence(n, first, second, flags)
    graph = (adj_offsets, adj_other, adj_pair, first, pp_offsets, pp_a, pp_b, keep)
    return _schedule((times, positions, offsets, durations), graph, dep_offsets, dep_after, indegree)
