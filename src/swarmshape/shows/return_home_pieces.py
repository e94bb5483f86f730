"""Close pieces of close pairs of smart-return-to-home paths, as the codes the planner reads.

**Pieces** (:func:`close_piece_triples`): per close pair of segments, the part of each within ``ρ``
of the other's line (a cylinder: one quadratic) holds every piece that can be close; when those
are few they are compared all with all, else each piece of one with the part of the other within
``ρ`` of it (two spheres and a cylinder cut by its end planes, exact). A piece pair is close when
its exact segment distance is below the distance. Each close piece pair adds the hover points it
holds (the source before the start, the home after the arrival) as the forbidden-interval planner
needs them; per drone pair the codes come out sorted and without repeats, as int16 counted from
the drone's first knot (:func:`~swarmshape.shows.return_home_check.knot_of`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmshape.shows.blocks import in_blocks
from swarmshape.shows.return_home_geometry import (MOST_SEGMENTS, segment_closest, near_lines, near_range,
                                                   point_segment, segment_frames)

__all__ = ["close_piece_triples"]


@njit(cache=True, nogil=True, error_model="numpy")
def _add_triples(positions, offsets, i, j, u, w, limit, total, keys, m):
    """The codes a close piece pair ``(u, w)`` of drones ``i < j`` adds, as keys
    ``(a + 2) · total + (b + 2)`` appended to ``keys[m:]`` (the new count): the pair itself where both
    move, and each hover point a piece holds (-1 the source: its first piece; -2 the home: its last;
    both for a drone that does not move, whose piece is its point) against the other piece, and
    against the other's hover points (not source to source nor home to home: never closer than
    kept). A point on a piece is no farther from another piece than the piece."""
    still_i = offsets[i + 1] - offsets[i] == 1
    still_j = offsets[j + 1] - offsets[j] == 1
    a = -1 if still_i else u
    b = -1 if still_j else w
    holds_i = 3 if still_i else (1 if u == offsets[i] else 0) | (2 if u == offsets[i + 1] - 2 else 0)
    holds_j = 3 if still_j else (1 if w == offsets[j] else 0) | (2 if w == offsets[j + 1] - 2 else 0)
    if a >= 0 and b >= 0:
        keys[m] = (a + 2) * total + (b + 2)
        m += 1
    for x in range(2):
        if not holds_i & (1 << x):
            continue
        k = offsets[i] if x == 0 else offsets[i + 1] - 1
        px, py, pz = positions[k, 0], positions[k, 1], positions[k, 2]
        if b >= 0 and point_segment(px, py, pz, positions, b, b + 1) < limit:
            keys[m] = (1 - x) * total + (b + 2)
            m += 1
        for y in range(2):
            if holds_j & (1 << y) and x != y:
                o = offsets[j] if y == 0 else offsets[j + 1] - 1
                dx, dy, dz = px - positions[o, 0], py - positions[o, 1], pz - positions[o, 2]
                if np.sqrt(dx * dx + dy * dy + dz * dz) < limit:
                    keys[m] = (1 - x) * total + (1 - y)
                    m += 1
    for y in range(2):
        if a >= 0 and holds_j & (1 << y):
            k = offsets[j] if y == 0 else offsets[j + 1] - 1
            if point_segment(positions[k, 0], positions[k, 1], positions[k, 2], positions, a, a + 1) < limit:
                keys[m] = (a + 2) * total + (1 - y)
                m += 1
    return m


@njit(cache=True, nogil=True, error_model="numpy")
def _pieces_near(positions, frames, piece_from, piece_to, g, k0, k1, m0, m1, rho, slack):
    """First and last piece (knot indices) of segment ``g`` (knots ``k0..k1``) meeting the part of it
    within ``rho`` of the segment ``[m0, m1]`` (last < first when none)."""
    if k1 == k0:
        near = point_segment(positions[k0, 0], positions[k0, 1], positions[k0, 2], positions, m0, m1) < rho
        return (k0, k0) if near else (k0, k0 - 1)
    lo, hi = near_range(positions, k0, frames[g, 0], frames[g, 1], frames[g, 2], frames[g, 3], m0, m1, rho)
    return _pieces_in(piece_from, piece_to, k0, k1, lo, hi, slack)


@njit(cache=True, nogil=True)
def _pieces_in(piece_from, piece_to, k0, k1, lo, hi, slack):
    """First and last piece of ``k0..k1`` meeting the arc length interval ``[lo, hi]`` widened by ``slack``."""
    if lo > hi:
        return k0, k0 - 1
    lo, hi = lo - slack, hi + slack
    first = k0
    while first < k1 and piece_to[first] < lo:
        first += 1
    last = first - 1
    while last + 1 < k1 and piece_from[last + 1] <= hi:
        last += 1
    return first, last


@njit(cache=True, nogil=True, error_model="numpy")
def _triples(lo, hi, first, second, mask, positions, offsets, seg_k0, seg_k1, drone_segs, frames, piece_from,
             piece_to, limit, slack, piece_counts, triple_counts, code_type):
    """Per drone pair ``lo:hi``: its close piece pairs (count, into ``piece_counts``) and the sorted
    distinct codes they add (count into ``triple_counts``; the codes returned, ``a`` and ``b``).
    Per pair of close segments, the pieces of each near the other (:func:`_pieces_near`) are compared
    all with all when few, else each piece of one with the pieces of the other near it."""
    shift = np.int64(1)
    while np.int64(1) << shift < positions.shape[0] + 2:
        shift += 1
    total = np.int64(1) << shift  # keys (a + 2) · total + (b + 2)
    rho = limit + slack
    out_a = np.empty(2 * (hi - lo) + 64, dtype=code_type.dtype)
    out_b = np.empty(2 * (hi - lo) + 64, dtype=code_type.dtype)
    m = 0
    keys = np.empty(256, dtype=np.int64)
    for p in range(lo, hi):
        i, j = first[p], second[p]
        count = 0
        pieces = 0
        bits, bit = mask[p], 0
        while bits:  # the close segment pairs
            if not bits & 1:
                bits, bit = bits >> 1, bit + 1
                continue
            g, h = drone_segs[i] + bit // MOST_SEGMENTS, drone_segs[j] + bit % MOST_SEGMENTS
            bits, bit = bits >> 1, bit + 1
            a0, a1, b0, b1 = seg_k0[g], seg_k1[g], seg_k0[h], seg_k1[h]
            if a1 > a0 and b1 > b0:  # both move: the cylinders' ranges, one solve
                s0, s1, t0, t1 = near_lines(positions, frames, g, h, a0, b0, rho)
                u_first, u_last = _pieces_in(piece_from, piece_to, a0, a1, s0, s1, slack)
                w_first, w_last = _pieces_in(piece_from, piece_to, b0, b1, t0, t1, slack)
            else:
                u_first, u_last = _pieces_near(positions, frames, piece_from, piece_to, g, a0, a1, b0, b1, rho, slack)
                w_first, w_last = _pieces_near(positions, frames, piece_from, piece_to, h, b0, b1, a0, a1, rho, slack)
            few = (u_last - u_first + 1) * (w_last - w_first + 1) <= 16
            for u in range(u_first, u_last + 1):
                u1 = u if a1 == a0 else u + 1
                v_first, v_last = w_first, w_last
                if not few:
                    v_first, v_last = _pieces_near(positions, frames, piece_from, piece_to, h, b0, b1, u, u1, rho,
                                                   slack)
                    v_first, v_last = max(v_first, w_first), min(v_last, w_last)
                for w in range(v_first, v_last + 1):
                    w1 = w if b1 == b0 else w + 1
                    if np.sqrt(segment_closest(positions, u, u1, w, w1)[2]) < limit:
                        pieces += 1
                        if count + 9 > keys.shape[0]:
                            grown = np.empty(2 * keys.shape[0], dtype=np.int64)
                            grown[:count] = keys[:count]
                            keys = grown
                        count = _add_triples(positions, offsets, i, j, u, w, limit, total, keys, count)
        piece_counts[p] = pieces
        for k in range(1, count):  # insertion sort: a handful of codes
            key = keys[k]
            x = k - 1
            while x >= 0 and keys[x] > key:
                keys[x + 1] = keys[x]
                x -= 1
            keys[x + 1] = key
        if m + count > out_a.shape[0]:
            grown_a, grown_b = np.empty(2 * (m + count), code_type.dtype), np.empty(2 * (m + count), code_type.dtype)
            grown_a[:m], grown_b[:m] = out_a[:m], out_b[:m]
            out_a, out_b = grown_a, grown_b
        kept = 0
        for k in range(count):
            if k == 0 or keys[k] != keys[k - 1]:
                a, b = (keys[k] >> shift) - 2, (keys[k] & (total - 1)) - 2
                out_a[m] = a - offsets[i] if a >= 0 else a  # from the drone's first knot
                out_b[m] = b - offsets[j] if b >= 0 else b
                m += 1
                kept += 1
        triple_counts[p] = kept
    return out_a[:m], out_b[:m]


def close_piece_triples(first, second, mask, positions, offsets, seg_k0, seg_k1, drone_segs, limit, slack):
    """Per drone pair: the number of close piece pairs, and the codes ``(a, b)`` of its forbidden
    intervals (a piece by its first knot counted from the drone's first, -1 hover at the source, -2
    at home; :func:`knot_of`; int16 while paths have fewer knots), sorted, CSR by pair."""
    frames, piece_from, piece_to = segment_frames(positions, seg_k0, seg_k1)
    code_type = np.empty(0, dtype=np.int16 if np.diff(offsets).max() < 2 ** 15 else np.int32)
    pieces = np.empty(first.size, dtype=np.int32)
    counts = np.empty(first.size, dtype=np.int32)
    parts = in_blocks(_triples, first.size, first, second, mask, positions, offsets, seg_k0, seg_k1, drone_segs,
                      frames, piece_from, piece_to, limit, slack, pieces, counts, code_type)
    pp_offsets = np.zeros(first.size + 1, dtype=np.int64)
    np.cumsum(counts, out=pp_offsets[1:])
    return pieces, pp_offsets, np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])
