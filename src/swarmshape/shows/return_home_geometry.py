"""Segments of smart-return-to-home paths and distances between segments, points and lines.

A drone's path is a polyline of at most two straight *segments* (source to neck, neck to home),
each cut into *pieces* (knot to knot) by its rest-to-rest profile (:func:`path_segments`, and per
piece its arc length range along its segment). The distances are exact: the closest points of two
segments, a point's distance to a segment, and the parts of a segment (or a moving point's time)
within a radius of a point, a segment or a line.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["path_segments", "within"]

MOST_SEGMENTS = 2  # segments of one path (the model has two): bits of a pair's segment-pair mask
SEGMENT_PAIRS = MOST_SEGMENTS * MOST_SEGMENTS


# ----------------------------------------------------------------------------------------- distances


@njit(cache=True, nogil=True)
def segment_closest(p, k0, k1, m0, m1):
    """Closest points of segments ``[p[k0], p[k1]]`` and ``[p[m0], p[m1]]`` (Ericson, Real-Time
    Collision Detection 5.1.9): parameters ``(s, t)`` and the squared distance."""
    d1x, d1y, d1z = p[k1, 0] - p[k0, 0], p[k1, 1] - p[k0, 1], p[k1, 2] - p[k0, 2]
    d2x, d2y, d2z = p[m1, 0] - p[m0, 0], p[m1, 1] - p[m0, 1], p[m1, 2] - p[m0, 2]
    rx, ry, rz = p[k0, 0] - p[m0, 0], p[k0, 1] - p[m0, 1], p[k0, 2] - p[m0, 2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if a <= 1e-18 and e <= 1e-18:
        return 0.0, 0.0, rx * rx + ry * ry + rz * rz
    if a <= 1e-18:
        s, t = 0.0, min(1.0, max(0.0, f / e))
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= 1e-18:
            t, s = 0.0, min(1.0, max(0.0, -c / a))
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = min(1.0, max(0.0, (b * f - c * e) / denom)) if denom > 1e-18 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, min(1.0, max(0.0, -c / a))
            elif t > 1.0:
                t, s = 1.0, min(1.0, max(0.0, (b - c) / a))
    wx = p[k0, 0] + d1x * s - (p[m0, 0] + d2x * t)
    wy = p[k0, 1] + d1y * s - (p[m0, 1] + d2y * t)
    wz = p[k0, 2] + d1z * s - (p[m0, 2] + d2z * t)
    return s, t, wx * wx + wy * wy + wz * wz


@njit(cache=True, nogil=True)
def point_segment(x, y, z, v, a, b):
    """Distance from ``(x, y, z)`` to the segment ``[v[a], v[b]]``."""
    dx, dy, dz = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
    dd = dx * dx + dy * dy + dz * dz
    t = 0.0
    if dd > 0.0:
        t = min(1.0, max(0.0, ((x - v[a, 0]) * dx + (y - v[a, 1]) * dy + (z - v[a, 2]) * dz) / dd))
    rx, ry, rz = v[a, 0] + t * dx - x, v[a, 1] + t * dy - y, v[a, 2] + t * dz - z
    return np.sqrt(rx * rx + ry * ry + rz * rz)


@njit(cache=True, nogil=True, error_model="numpy")
def within(cx, cy, cz, vx, vy, vz, radius, length):
    """Sub-interval of ``[0, length]`` where ``|C + V u| <= radius``: (lo, hi), empty when lo > hi."""
    a = vx * vx + vy * vy + vz * vz
    b = 2.0 * (cx * vx + cy * vy + cz * vz)
    c = cx * cx + cy * cy + cz * cz - radius * radius
    if a <= 1e-300:
        return (0.0, length) if c <= 0.0 else (1.0, 0.0)
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return 1.0, 0.0
    root = np.sqrt(disc)
    u1 = (-b - root) / (2.0 * a)
    u2 = (-b + root) / (2.0 * a)
    return max(u1, 0.0), min(u2, length)


@njit(cache=True, nogil=True, error_model="numpy")
def near_range(p, k0, ux, uy, uz, length, m0, m1, rho):
    """Interval of arc length ``σ`` along the segment from ``p[k0]`` in the unit direction ``u`` (0 to
    ``length`` > 0) whose points lie within ``rho`` of the segment ``[p[m0], p[m1]]``: convex, the
    union of the parts near either end (two spheres) and near the inside (a cylinder between its end
    planes). (lo, hi), empty when lo > hi."""
    lo, hi = np.inf, -np.inf
    for m in (m0, m1):
        a0, a1 = within(p[k0, 0] - p[m, 0], p[k0, 1] - p[m, 1], p[k0, 2] - p[m, 2], ux, uy, uz, rho, length)
        if a0 <= a1:
            lo, hi = min(lo, a0), max(hi, a1)
    ex, ey, ez = p[m1, 0] - p[m0, 0], p[m1, 1] - p[m0, 1], p[m1, 2] - p[m0, 2]
    ee = ex * ex + ey * ey + ez * ez
    if ee > 0.0:
        gx, gy, gz = p[k0, 0] - p[m0, 0], p[k0, 1] - p[m0, 1], p[k0, 2] - p[m0, 2]
        l0 = (gx * ex + gy * ey + gz * ez) / ee  # the projection on the axis, l0 + l1 σ (0 and 1 its ends)
        l1 = (ux * ex + uy * ey + uz * ez) / ee
        a0, a1 = within(gx - l0 * ex, gy - l0 * ey, gz - l0 * ez, ux - l1 * ex, uy - l1 * ey, uz - l1 * ez, rho, length)
        if abs(l1) > 1e-15:
            b0, b1 = -l0 / l1, (1.0 - l0) / l1
            a0, a1 = max(a0, min(b0, b1)), min(a1, max(b0, b1))
        elif l0 < 0.0 or l0 > 1.0:
            a1 = -1.0
        if a0 <= a1:
            lo, hi = min(lo, a0), max(hi, a1)
    return lo, hi


@njit(cache=True, nogil=True, error_model="numpy")
def near_lines(p, frames, g, h, k0, m0, rho):
    """Arc length intervals along segments ``g`` (from knot ``k0``) and ``h`` (from ``m0``), both of
    positive length, whose points lie within ``rho`` of the other segment's line (a cylinder about
    it): each holds the part within ``rho`` of the other segment. Near parallel: all of both."""
    ux, uy, uz, la = frames[g, 0], frames[g, 1], frames[g, 2], frames[g, 3]
    ex, ey, ez, lb = frames[h, 0], frames[h, 1], frames[h, 2], frames[h, 3]
    rx, ry, rz = p[k0, 0] - p[m0, 0], p[k0, 1] - p[m0, 1], p[k0, 2] - p[m0, 2]
    b = ux * ex + uy * ey + uz * ez
    ru, re, rr = rx * ux + ry * uy + rz * uz, rx * ex + ry * ey + rz * ez, rx * rx + ry * ry + rz * rz
    a = 1.0 - b * b  # |u − b e|², the quadratics' leading coefficient
    if a < 1e-9:
        return 0.0, la, 0.0, lb
    # |r + u σ − e (e · (r + u σ))|² = a σ² + 2 (ru − b re) σ + rr − re², and the mirror image for τ
    return (_roots(a, ru - b * re, rr - re * re - rho * rho, la)
            + _roots(a, b * ru - re, rr - ru * ru - rho * rho, lb))


@njit(cache=True, nogil=True, error_model="numpy")
def _roots(a, half_b, c, length):
    """Where ``a x² + 2 half_b x + c <= 0`` (a > 0) within ``[0, length]``: (lo, hi), empty when lo > hi."""
    disc = half_b * half_b - a * c
    if disc < 0.0:
        return 1.0, 0.0
    root = np.sqrt(disc)
    return max((-half_b - root) / a, 0.0), min((-half_b + root) / a, length)


# ----------------------------------------------------------------------------------------- segments


@njit(cache=True, nogil=True)
def path_segments(offsets, vertex_knots, vertex_offsets):
    """Straight segments of every path as knot ranges: segment ``g`` of drone ``seg_owner[g]`` runs
    from knot ``seg_k0[g]`` to ``seg_k1[g]`` (its pieces start at ``seg_k0 .. seg_k1 - 1``); a drone
    that does not move has one segment of its only knot (``seg_k0 == seg_k1``). The segments of
    drone ``i`` are ``drone_segs[i]:[i + 1]``."""
    n = offsets.shape[0] - 1
    cap = vertex_offsets[-1]
    k0 = np.empty(cap, dtype=np.int64)
    k1 = np.empty(cap, dtype=np.int64)
    owner = np.empty(cap, dtype=np.int64)
    drone_segs = np.zeros(n + 1, dtype=np.int64)
    g = 0
    for i in range(n):
        first = g
        for v in range(vertex_offsets[i], vertex_offsets[i + 1] - 1):
            if vertex_knots[v + 1] > vertex_knots[v]:
                k0[g], k1[g], owner[g] = vertex_knots[v], vertex_knots[v + 1], i
                g += 1
        if g == first:
            k0[g], k1[g], owner[g] = offsets[i], offsets[i], i
            g += 1
        drone_segs[i + 1] = g
    return k0[:g], k1[:g], owner[:g], drone_segs


@njit(cache=True, nogil=True)
def segment_frames(positions, seg_k0, seg_k1):
    """Per segment its unit direction and length (0 for a point, direction 0), and per piece its arc
    length range ``[piece_from, piece_to]`` along its segment."""
    frames = np.zeros((seg_k0.shape[0], 4))
    piece_from = np.zeros(positions.shape[0])
    piece_to = np.zeros(positions.shape[0])
    for g in range(seg_k0.shape[0]):
        a, b = seg_k0[g], seg_k1[g]
        ux, uy, uz = (positions[b, 0] - positions[a, 0], positions[b, 1] - positions[a, 1],
                      positions[b, 2] - positions[a, 2])
        length = np.sqrt(ux * ux + uy * uy + uz * uz)
        if length <= 0.0:
            continue
        ux, uy, uz = ux / length, uy / length, uz / length
        frames[g] = ux, uy, uz, length
        end = 0.0
        for k in range(a, b):
            piece_from[k] = end
            end = ((positions[k + 1, 0] - positions[a, 0]) * ux + (positions[k + 1, 1] - positions[a, 1]) * uy
                   + (positions[k + 1, 2] - positions[a, 2]) * uz)
            piece_to[k] = end
    return frames, piece_from, piece_to
