"""Closest approach of every pair of drones of a show in continuous time, in one compiled pass.

Time is cut into windows (:func:`pair_pass`'s ``windows``; see
:func:`~swarmshape.shows.show_check.check_windows`). In each window:

1. **Boxes.** Each drone's path in the window is one or more cubic pieces
   (:func:`~swarmshape.shows.bezier.piece`); a Bézier curve lies in the convex hull of its control
   points, so their box holds the drone for the whole window (exactly the path's box for straight
   pieces).
2. **Candidates** (:func:`_candidates`). Two drones that are ``d`` or more apart along some axis at
   every moment are at least ``d`` apart: only pairs whose boxes, grown by ``d / 2`` on every side,
   overlap can come closer. The grown boxes go into a uniform grid (cell edge twice ``d`` + the mean
   box size; each box in every cell it covers, bucketed by a hash of the cell with a counting sort; a
   pair is reported by the lowest cell both cover, so once); a box covering more than 64 cells is
   tested against all others. Nothing is O(N²) unless the drones really crowd together.
3. **Closest approach** of each candidate pair, piece by piece over the union of both drones'
   keypoint times in the window. Two straight pieces: the relative motion is linear and its closest
   approach exact. Otherwise the relative path ``R = C_j − C_i`` is a cubic Bézier; its distance to
   0 is at least the chord's closest approach less :func:`~swarmshape.shows.bezier.deviation_bound`
   (a certified lower bound), and at most the distance at the chord's closest point (evaluated); a
   piece is halved (de Casteljau) while its lower bound is under ``d`` and either nothing under ``d``
   has been found yet or the lower bound is more than ``tol`` below the best found, to 2⁻⁴⁰ of the
   piece. So no approach under ``d`` is missed, and each reported one is within ``tol`` of the truth.

The candidates of four windows at a time come from one grid of the drones' boxes over them, each
window's pairs then filtered by its own boxes (the pairs its own grid gives, tested in order of
``i``, then ``j``); the windows are checked in blocks on ``numba.get_num_threads()`` threads
(:func:`~swarmshape.shows.blocks.in_blocks`), each block with its own record, merged as one pass
over all the windows would have kept them (:func:`_merged`).

Shows whose drones all have their (straight) keyframes at the windows — a zipped CSV at a fixed
rate, a run — take a faster path with the same result: frames read time-major in blocks, candidates
from boxes over four windows at a time, each window's pairs re-tested on that window's boxes.

``floor`` (Skybrush Studio's default "drones above the minimum navigation altitude"): only moments
when both drones are at or above it count — for straight pieces the exact interval where both are;
for curves a piece whose control points put one drone wholly below is skipped, a mixed one is
bounded as if counted (conservative) and halved. ``floor = -inf`` counts every moment.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba import types as nbtypes
from numba.typed import Dict

from swarmshape.shows.bezier import chord_closest, copy_ctrl, cubic_point, deviation_bound, piece, split_half
from swarmshape.shows.blocks import in_blocks

__all__ = ["pair_pass", "MAX_DEPTH", "ALLOWANCE_M"]

MAX_DEPTH = 40
ALLOWANCE_M = 1e-6  # numerical allowance: a pair counts as closer than d below d - 1 µm
BIG_CELLS = 64
EPSILON = float(np.finfo(np.float64).eps)


@njit(cache=True)
def _linear_ends(a0, a1, b0, b1, floor):
    """Exact closest approach of two straight motions ``a0 -> a1`` and ``b0 -> b1`` (3,) over one
    interval, counting only ``u`` where both z >= floor: (distance, u), (inf, 0) when never."""
    s_lo, s_hi = 0.0, 1.0
    for z0, z1 in ((a0[2], a1[2]), (b0[2], b1[2])):
        dz = z1 - z0
        if dz == 0.0:
            if z0 < floor:
                return np.inf, 0.0
        elif dz > 0.0:
            s_lo = max(s_lo, (floor - z0) / dz)
        else:
            s_hi = min(s_hi, (floor - z0) / dz)
    if s_lo > s_hi:
        return np.inf, 0.0
    r0x, r0y, r0z = b0[0] - a0[0], b0[1] - a0[1], b0[2] - a0[2]
    mx, my, mz = b1[0] - a1[0] - r0x, b1[1] - a1[1] - r0y, b1[2] - a1[2] - r0z
    squared = mx * mx + my * my + mz * mz
    u = -(r0x * mx + r0y * my + r0z * mz) / squared if squared > 0 else s_lo
    u = min(max(u, s_lo), s_hi)
    x, y, z = r0x + u * mx, r0y + u * my, r0z + u * mz
    return np.sqrt(x * x + y * y + z * z), u


@njit(cache=True)
def _curve_pair(ci, cj, floor, d, tol, best, stack, spans, rel, points):
    """Closest approach of two cubic pieces by halving (module docstring): (best distance found,
    u of it (-1: none better than ``best``), lowest lower bound left unresolved at the depth cap)."""
    copy_ctrl(ci, stack[0, 0])
    copy_ctrl(cj, stack[0, 1])
    spans[0, 0], spans[0, 1], spans[0, 2] = 0.0, 1.0, 0.0
    top = 1
    best_u, unresolved = -1.0, np.inf
    while top:
        top -= 1
        a, b = stack[top, 0], stack[top, 1]
        s0, s1, depth = spans[top, 0], spans[top, 1], spans[top, 2]
        if a[:, 2].max() < floor or b[:, 2].max() < floor:
            continue  # one drone is below the floor throughout this piece
        for r in range(4):
            for c in range(3):
                rel[r, c] = b[r, c] - a[r, c]
        chord, sigma = chord_closest(rel[0], rel[3], 0.0, 1.0)
        low = chord - deviation_bound(rel)
        for u in (0.0, sigma, 1.0):
            cubic_point(a, u, points[0])
            cubic_point(b, u, points[1])
            if points[0, 2] >= floor and points[1, 2] >= floor:
                dist = np.sqrt((points[1, 0] - points[0, 0]) ** 2 + (points[1, 1] - points[0, 1]) ** 2
                               + (points[1, 2] - points[0, 2]) ** 2)
                if dist < best:
                    best, best_u = dist, s0 + u * (s1 - s0)
        if low >= d or (best < d and best - low <= tol):
            continue
        if depth >= MAX_DEPTH:
            unresolved = min(unresolved, low)
            continue
        split_half(a, stack[top + 1, 0], stack[top + 2, 0])
        split_half(b, stack[top + 1, 1], stack[top + 2, 1])
        copy_ctrl(stack[top + 2, 0], stack[top, 0])
        copy_ctrl(stack[top + 2, 1], stack[top, 1])
        middle = 0.5 * (s0 + s1)
        spans[top, 0], spans[top, 1], spans[top, 2] = middle, s1, depth + 1
        spans[top + 1, 0], spans[top + 1, 1], spans[top + 1, 2] = s0, middle, depth + 1
        top += 2
    return best, best_u, unresolved


@njit(cache=True)
def _pair_window(time, pos, control_of, controls, lo_i, hi_i, ki, lo_j, hi_j, kj, wa, wb, floor, d, tol, buf):
    """Closest approach of drones i and j over [wa, wb] (``ki``, ``kj``: each one's first keypoint after
    ``wa``), piece by piece: (distance, time, unresolved lower bound)."""
    ci, cj, work, stack, spans, rel, points = buf
    ei = time[ki] if ki < hi_i else np.inf
    ej = time[kj] if kj < hi_j else np.inf
    t0 = wa
    best, best_t, unresolved = np.inf, wa, np.inf
    while True:
        t1 = min(ei, ej, wb)
        straight_i = piece(time, pos, control_of, controls, lo_i, hi_i, ki, t0, t1, ci, work)
        straight_j = piece(time, pos, control_of, controls, lo_j, hi_j, kj, t0, t1, cj, work)
        found, u, low = _piece_pair(ci, straight_i, cj, straight_j, floor, d, tol, best, stack, spans, rel, points)
        if u >= 0.0:
            best, best_t = found, t0 + u * (t1 - t0)
        unresolved = min(unresolved, low)
        if t1 >= wb:
            break
        t0 = t1
        if t1 == ei:
            ki += 1
            ei = time[ki] if ki < hi_i else np.inf
        if t1 == ej:
            kj += 1
            ej = time[kj] if kj < hi_j else np.inf
    return best, best_t, unresolved


@njit(cache=True)
def _piece_pair(ci, straight_i, cj, straight_j, floor, d, tol, best, stack, spans, rel, points):
    """One pair of pieces over the same interval: (distance, u (-1: nothing under ``best``), unresolved)."""
    if straight_i and straight_j:
        dist, u = _linear_ends(ci[0], ci[3], cj[0], cj[3], floor)
        return (dist, u, np.inf) if dist < best else (best, -1.0, np.inf)
    return _curve_pair(ci, cj, floor, d, tol, best, stack, spans, rel, points)


@njit(cache=True)
def _hash(cx, cy, cz, mask):
    return ((cx * 73856093) ^ (cy * 19349663) ^ (cz * 83492791)) & mask


@njit(cache=True)
def _candidates(boxes, d, floor):
    """(P, 2) pairs ``i < j`` among the drones whose ``boxes`` (N, 6) reach ``floor`` and, grown by
    ``d / 2``, overlap (module docstring: a hashed uniform grid, each pair once, big boxes against all)."""
    active = np.flatnonzero(boxes[:, 5] >= floor)
    m = active.size
    if m < 2:
        return np.empty((0, 2), np.int64)
    extent, scale = 0.0, 0.0
    for a in range(m):
        i = active[a]
        extent += max(boxes[i, 3] - boxes[i, 0], boxes[i, 4] - boxes[i, 1], boxes[i, 5] - boxes[i, 2])
        for c in range(6):
            scale = max(scale, abs(boxes[i, c]))
    # boxes grown by d / 2 and a few units in the last place of the coordinates: two boxes that
    # _push_overlap accepts (within d, rounded) always share a cell, whatever the cell size
    half = 0.5 * d + 8.0 * EPSILON * (scale + d)
    size = 2.0 * (d + extent / max(m, 1))
    cells = np.empty((m, 6), np.int64)
    big = np.zeros(m, np.bool_)
    entries = 0
    for a in range(m):
        i = active[a]
        span = 1
        for c in range(3):
            cells[a, c] = np.int64(np.floor((boxes[i, c] - half) / size))
            cells[a, 3 + c] = np.int64(np.floor((boxes[i, 3 + c] + half) / size))
            span *= cells[a, 3 + c] - cells[a, c] + 1
        big[a] = span > BIG_CELLS
        if not big[a]:
            entries += span
    buckets = 1
    while buckets < entries:
        buckets *= 2
    starts = np.zeros(buckets + 1, np.int64)
    entry_of = np.empty(entries, np.int64)  # the active index a
    entry_cell = np.empty((entries, 3), np.int64)
    entry_bucket = np.empty(entries, np.int64)
    e = 0
    for a in range(m):
        if big[a]:
            continue
        for cx in range(cells[a, 0], cells[a, 3] + 1):
            for cy in range(cells[a, 1], cells[a, 4] + 1):
                for cz in range(cells[a, 2], cells[a, 5] + 1):
                    entry_of[e] = a
                    entry_cell[e, 0], entry_cell[e, 1], entry_cell[e, 2] = cx, cy, cz
                    entry_bucket[e] = _hash(cx, cy, cz, buckets - 1)
                    starts[entry_bucket[e] + 1] += 1
                    e += 1
    for b in range(buckets):
        starts[b + 1] += starts[b]
    order = np.empty(entries, np.int64)
    fill = np.empty(buckets, np.int64)
    for b in range(buckets):
        fill[b] = starts[b]
    for e in range(entries):
        order[fill[entry_bucket[e]]] = e
        fill[entry_bucket[e]] += 1
    pairs = np.empty((max(4 * m, 16), 2), np.int64)
    count = 0
    for b in range(buckets):
        for x in range(starts[b], starts[b + 1]):
            ex = order[x]
            for y in range(x + 1, starts[b + 1]):
                ey = order[y]
                if (entry_cell[ex, 0] != entry_cell[ey, 0] or entry_cell[ex, 1] != entry_cell[ey, 1]
                        or entry_cell[ex, 2] != entry_cell[ey, 2]):
                    continue
                a, q = entry_of[ex], entry_of[ey]
                if (entry_cell[ex, 0] != max(cells[a, 0], cells[q, 0]) or entry_cell[ex, 1] != max(cells[a, 1], cells[q, 1])
                        or entry_cell[ex, 2] != max(cells[a, 2], cells[q, 2])):
                    continue  # tested in the lowest cell both cover
                count = _push_overlap(boxes, active[a], active[q], d, pairs, count)
                if count == pairs.shape[0]:
                    pairs = _grown(pairs, count)
    for a in range(m):
        if not big[a]:
            continue
        for q in range(m):
            if q == a or (big[q] and q < a):
                continue
            count = _push_overlap(boxes, active[a], active[q], d, pairs, count)
            if count == pairs.shape[0]:
                pairs = _grown(pairs, count)
    return pairs[:count]


@njit(cache=True)
def _grown(table, count):
    """``table`` (R, C) copied into one twice as long (a loop: numba compiles slice copies slowly)."""
    grown = np.empty((2 * count, table.shape[1]), table.dtype)
    for r in range(count):
        for c in range(table.shape[1]):
            grown[r, c] = table[r, c]
    return grown


@njit(cache=True)
def _near(boxes, i, j, d):
    """Whether boxes ``i`` and ``j`` are within ``d`` of each other on every axis."""
    for c in range(3):
        if boxes[i, c] > boxes[j, 3 + c] + d or boxes[j, c] > boxes[i, 3 + c] + d:
            return False
    return True


@njit(cache=True)
def _push_overlap(boxes, i, j, d, pairs, count):
    if not _near(boxes, i, j, d):
        return count
    pairs[count, 0], pairs[count, 1] = min(i, j), max(i, j)
    return count + 1


@njit(cache=True)
def _record(key, best, best_t, low, i, j, index, rows, count):
    """Keep pair ``key``'s worst moment in ``rows`` (columns i, j, distance, time, lower bound)."""
    if key in index:
        r = index[key]
        if best < rows[r, 2]:
            rows[r, 2], rows[r, 3] = best, best_t
        rows[r, 4] = min(rows[r, 4], low)
        return rows, count
    if count == rows.shape[0]:
        rows = _grown(rows, count)
    rows[count, 0], rows[count, 1], rows[count, 2], rows[count, 3], rows[count, 4] = i, j, best, best_t, low
    index[key] = count
    return rows, count + 1


@njit(cache=True)
def _box(time, pos, control_of, controls, lo, hi, k, wa, wb, ctrl, work, out):
    """``out`` (6,): the box (min x, y, z, max x, y, z) of a drone's control points over [wa, wb].
    Returns (straight, whether the window is one piece), ``ctrl`` holding the last piece."""
    for c in range(3):
        out[c], out[3 + c] = np.inf, -np.inf
    t0 = wa
    pieces = 0
    while True:
        end = time[k] if k < hi else np.inf
        t1 = min(end, wb)
        straight = piece(time, pos, control_of, controls, lo, hi, k, t0, t1, ctrl, work)
        pieces += 1
        for r in range(4):
            if straight and (r == 1 or r == 2):
                continue
            for c in range(3):
                out[c] = min(out[c], ctrl[r, c])
                out[3 + c] = max(out[3 + c], ctrl[r, c])
        if t1 >= wb:
            return straight, pieces == 1
        t0 = t1
        k += 1


def _new_store():
    return Dict.empty(key_type=nbtypes.int64, value_type=nbtypes.int64), np.empty((64, 5)), 0


@njit(cache=True)
def _keep(i, j, best, best_t, low, d, n, closest, index, rows, count):
    if best < closest[0]:
        closest[0], closest[1], closest[2], closest[3] = best, i, j, best_t
    if best < d - ALLOWANCE_M or low < d - ALLOWANCE_M:
        rows, count = _record(i * n + j, best, best_t, low, i, j, index, rows, count)
    return rows, count


@njit(cache=True)
def _sorted_pairs(pairs, n):
    """``pairs`` (P, 2) in order of ``i``, then ``j``: the order each window's pairs are tested in."""
    return pairs[np.argsort(pairs[:, 0] * n + pairs[:, 1])]


@njit(cache=True, nogil=True)
def _general(offsets, time, pos, control_of, controls, windows, d, floor, tol, group, index, rows, count, closest):
    """The pass over ``windows``: each drone's box per window, candidates from the boxes over
    ``group`` windows at a time (in order of ``i``, then ``j``), each window's pairs filtered by that
    window's boxes (both reach ``floor``; closer than ``d`` on every axis: the pairs the window's
    own grid would give), then their closest approach."""
    n = offsets.size - 1
    ptr = offsets[:-1].copy()
    ptrs = np.empty((group, n), np.int64)
    boxes = np.empty((group, n, 6))
    union = np.empty((n, 6))
    cached = np.empty((group, n, 4, 3))  # each drone's piece when the window is a single one
    straight = np.zeros((group, n), np.bool_)
    single = np.zeros((group, n), np.bool_)
    ci, cj = np.empty((4, 3)), np.empty((4, 3))
    work = np.empty((2, 4, 3))
    stack = np.empty((2 * MAX_DEPTH + 4, 2, 4, 3))
    spans = np.empty((2 * MAX_DEPTH + 4, 3))
    rel, points = np.empty((4, 3)), np.empty((2, 3))
    buf = (ci, cj, work, stack, spans, rel, points)
    windows_n = windows.size - 1
    for first in range(0, windows_n, group):
        taken = min(group, windows_n - first)
        for g in range(taken):
            wa, wb = windows[first + g], windows[first + g + 1]
            for i in range(n):
                k, hi = ptr[i], offsets[i + 1]
                while k < hi and time[k] <= wa:
                    k += 1
                ptr[i] = k
                ptrs[g, i] = k
                straight[g, i], single[g, i] = _box(time, pos, control_of, controls, offsets[i], hi, k, wa, wb,
                                                    cached[g, i], work, boxes[g, i])
        for i in range(n):
            for c in range(3):
                low, high = boxes[0, i, c], boxes[0, i, 3 + c]
                for g in range(1, taken):
                    low, high = min(low, boxes[g, i, c]), max(high, boxes[g, i, 3 + c])
                union[i, c], union[i, 3 + c] = low, high
        pairs = _sorted_pairs(_candidates(union, d, floor), n)
        for g in range(taken):
            wa, wb = windows[first + g], windows[first + g + 1]
            box = boxes[g]
            for p in range(pairs.shape[0]):
                i, j = pairs[p, 0], pairs[p, 1]
                if box[i, 5] < floor or box[j, 5] < floor or not _near(box, i, j, d):
                    continue  # not a pair of this window's own grid
                if single[g, i] and single[g, j]:
                    best, u, low = _piece_pair(cached[g, i], straight[g, i], cached[g, j], straight[g, j], floor, d,
                                               tol, np.inf, stack, spans, rel, points)
                    best_t = wa + max(u, 0.0) * (wb - wa)
                else:
                    best, best_t, low = _pair_window(time, pos, control_of, controls, offsets[i], offsets[i + 1],
                                                     ptrs[g, i], offsets[j], offsets[j + 1], ptrs[g, j], wa, wb, floor,
                                                     d, tol, buf)
                rows, count = _keep(i, j, best, best_t, low, d, n, closest, index, rows, count)
    return rows, count


@njit(cache=True)
def _frames(times, frames, d, floor, group, index, rows, count, closest):
    """The straight, shared-timeline case: ``frames`` (B + 1, N, 3) at ``times`` (B + 1,), time-major.
    Candidates come from boxes over ``group`` windows at a time, then each window's pairs are tested on
    that window's boxes before their exact closest approach."""
    n = frames.shape[1]
    boxes = np.empty((n, 6))
    for first in range(0, times.size - 1, group):
        last = min(first + group, times.size - 1)
        for i in range(n):
            for c in range(3):
                low, high = frames[first, i, c], frames[first, i, c]
                for w in range(first + 1, last + 1):
                    low, high = min(low, frames[w, i, c]), max(high, frames[w, i, c])
                boxes[i, c], boxes[i, 3 + c] = low, high
        pairs = _candidates(boxes, d, floor)
        for w in range(first, last):
            a, b = frames[w], frames[w + 1]
            for p in range(pairs.shape[0]):
                i, j = pairs[p, 0], pairs[p, 1]
                apart = False
                for c in range(3):
                    if (min(a[i, c], b[i, c]) > max(a[j, c], b[j, c]) + d
                            or min(a[j, c], b[j, c]) > max(a[i, c], b[i, c]) + d):
                        apart = True
                        break
                if apart:
                    continue
                best, u = _linear_ends(a[i], b[i], a[j], b[j], floor)
                rows, count = _keep(i, j, best, times[w] + u * (times[w + 1] - times[w]), np.inf, d, n, closest,
                                    index, rows, count)
    return rows, count


def _merged(parts, n: int):
    """The rows and closest approach of consecutive blocks of windows, as one pass over them all
    gives them: a pair's smallest distance (the earliest on a tie) and lowest bound, pairs in the
    order they were first found, the earliest of equal closest approaches."""
    closest = parts[0][1]
    for _, other in parts[1:]:
        if other[0] < closest[0]:
            closest = other
    rows = np.concatenate([part for part, _ in parts])
    if len(parts) == 1 or rows.shape[0] == 0:
        return rows, closest
    keys = rows[:, 0].astype(np.int64) * n + rows[:, 1].astype(np.int64)
    order = np.lexsort((np.arange(keys.size), rows[:, 2], keys))  # by pair, then distance, then when found
    keys_sorted = keys[order]
    starts = np.flatnonzero(np.r_[True, keys_sorted[1:] != keys_sorted[:-1]])
    merged = rows[order[starts]].copy()  # each pair's smallest distance and its time
    merged[:, 4] = np.minimum.reduceat(rows[order, 4], starts)
    first_found = np.minimum.reduceat(order, starts)
    return merged[np.argsort(first_found, kind="stable")], closest


def pair_pass(offsets, time, pos, control_of, controls, windows, d, floor, tol, frames_per_block: int = 64,
              group: int = 4):
    """Every pair of drones closer than ``d`` at some moment of the show (module docstring).

    Parameters
    ----------
    offsets, time, pos, control_of, controls
        A :class:`~swarmshape.shows.keyframes.Show`'s arrays (``Show.arrays()``).
    windows : ndarray
        (W + 1,) s, increasing: the windows checked.
    d : float
        The minimum distance, m.
    floor : float
        m: only moments when both drones are at or above it count (``-inf``: all).
    tol : float
        m: how close to the true minimum each reported distance is (curves).
    frames_per_block : int
        The straight shared-timeline path: frames transposed per block.
    group : int
        Windows per candidate grid (both paths; each window's pairs are then filtered by its own boxes).

    Returns
    -------
    rows : ndarray
        (P, 5) per pair closer than ``d``: ``i, j``, the smallest distance found (m), its time (s),
        the lowest lower bound left unresolved at the subdivision limit (m; inf when all decided).
    closest : ndarray
        (4,): ``distance, i, j, time`` of the closest approach among the candidate pairs (distance
        inf when no pair ever was one).
    """
    if int(group) < 1 or int(frames_per_block) < 1:
        raise ValueError(f"group and frames_per_block: must be positive numbers of windows, got {group!r} and "
                         f"{frames_per_block!r}")
    n = offsets.size - 1
    index, rows, count = _new_store()
    closest = np.array([np.inf, -1.0, -1.0, 0.0])
    frames = windows.size
    shared = (not (control_of.size and (control_of >= 0).any()) and time.size == n * frames
              and (np.diff(offsets) == frames).all() and (time.reshape(n, frames) == windows).all())
    if not shared:
        def run(lo, hi):  # windows lo..hi, with their own store
            index, rows, count = _new_store()
            closest = np.array([np.inf, -1.0, -1.0, 0.0])
            rows, count = _general(offsets, time, pos, control_of, controls, windows[lo:hi + 1], float(d), float(floor),
                                   float(tol), group, index, rows, count, closest)
            return rows[:count], closest
        return _merged(in_blocks(run, windows.size - 1), n)
    by_drone = pos.reshape(n, frames, 3)
    for start in range(0, frames - 1, frames_per_block):
        stop = min(start + frames_per_block, frames - 1)
        block = np.ascontiguousarray(by_drone[:, start:stop + 1].transpose(1, 0, 2))
        rows, count = _frames(windows[start:stop + 1], block, float(d), float(floor), group, index, rows, count,
                              closest)
    return rows[:count], closest
