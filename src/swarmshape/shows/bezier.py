"""Cubic Bézier pieces of show trajectories, compiled (numba): evaluation, splitting, bounds, extrema.

A drone's trajectory is keypoints ``(t_k, p_k)``; the segment ending at keypoint ``k`` runs from
``t_{k-1}`` to ``t_k`` with the Bézier parameter uniform in time, ``u = (t - t_{k-1}) / (t_k - t_{k-1})``
(as Skybrush's players evaluate it), control points ``P0 = p_{k-1}, P1, P2, P3 = p_k``, or a straight
line when it has none. Before its first keypoint a drone holds the first position, after its last the
last. A trajectory is stored as flat arrays, drone ``i`` owning keypoints ``offsets[i]:offsets[i+1]``:
``time`` (K,) s, ``pos`` (K, 3) m, ``control_of`` (K,) the row in ``controls`` (C, 2, 3) of the segment
ending at each keypoint, or -1 for a straight one (an empty ``control_of``: every segment straight).

Everything here takes those arrays and works in float64 whatever the positions' dtype.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["copy_ctrl", "piece", "evaluate", "split_half", "chord_closest", "deviation_bound", "cubic_point",
           "quadratic_max_norm", "scalar_cubic_range", "positions_at"]

INF = np.inf


@njit(cache=True)
def copy_ctrl(source, target):
    """``target[:] = source`` for (4, 3) control points (a loop: numba compiles slice copies slowly)."""
    for r in range(4):
        for c in range(3):
            target[r, c] = source[r, c]


@njit(cache=True)
def cubic_point(ctrl, u, out):
    """``out`` (3,) = the cubic with control points ``ctrl`` (4, 3) at ``u`` (de Casteljau)."""
    v = 1.0 - u
    for c in range(3):
        a = v * ctrl[0, c] + u * ctrl[1, c]
        b = v * ctrl[1, c] + u * ctrl[2, c]
        d = v * ctrl[2, c] + u * ctrl[3, c]
        a = v * a + u * b
        b = v * b + u * d
        out[c] = v * a + u * b


@njit(cache=True)
def _split(ctrl, s, left, right):
    """De Casteljau split of ``ctrl`` (4, 3) at ``s``: ``left`` covers [0, s], ``right`` [s, 1]."""
    for c in range(3):
        p0, p1, p2, p3 = ctrl[0, c], ctrl[1, c], ctrl[2, c], ctrl[3, c]
        a01 = p0 + s * (p1 - p0)
        a12 = p1 + s * (p2 - p1)
        a23 = p2 + s * (p3 - p2)
        b012 = a01 + s * (a12 - a01)
        b123 = a12 + s * (a23 - a12)
        m = b012 + s * (b123 - b012)
        left[0, c], left[1, c], left[2, c], left[3, c] = p0, a01, b012, m
        right[0, c], right[1, c], right[2, c], right[3, c] = m, b123, a23, p3


@njit(cache=True)
def split_half(ctrl, left, right):
    """The two halves of the cubic ``ctrl`` (4, 3)."""
    _split(ctrl, 0.5, left, right)


@njit(cache=True)
def piece(time, pos, control_of, controls, lo, hi, k, ta, tb, out, work):
    """Control points ``out`` (4, 3) of one drone's path on ``[ta, tb]``, which lies in its segment
    ending at keypoint ``k`` (``lo`` <= k <= ``hi``, its first and one past its last keypoint; ``k == lo``
    is the hold before the first keypoint, ``k == hi`` the hold after the last); ``work`` (2, 4, 3)
    scratch. Returns True when the piece is straight (then ``out`` is the degree-elevated line)."""
    if k == lo or k == hi:
        j = lo if k == lo else hi - 1
        for r in range(4):
            for c in range(3):
                out[r, c] = pos[j, c]
        return True
    t0, t1 = time[k - 1], time[k]
    span = t1 - t0
    ua, ub = (ta - t0) / span, (tb - t0) / span
    ua = 0.0 if ua < 0.0 else (1.0 if ua > 1.0 else ua)
    ub = 0.0 if ub < 0.0 else (1.0 if ub > 1.0 else ub)
    row = control_of[k] if control_of.size else -1
    if row < 0:
        for c in range(3):
            a = pos[k - 1, c] + ua * (pos[k, c] - pos[k - 1, c])
            b = pos[k - 1, c] + ub * (pos[k, c] - pos[k - 1, c])
            out[0, c], out[1, c], out[2, c], out[3, c] = a, (2 * a + b) / 3, (a + 2 * b) / 3, b
        return True
    full, scratch = work[0], work[1]
    for c in range(3):
        full[0, c], full[3, c] = pos[k - 1, c], pos[k, c]
        full[1, c], full[2, c] = controls[row, 0, c], controls[row, 1, c]
    if ua <= 0.0 and ub >= 1.0:
        copy_ctrl(full, out)
        return False
    if ub < 1.0:
        _split(full, ub, out, scratch)
        copy_ctrl(out, full)
    if ua > 0.0:
        _split(full, ua / ub if ub > 0 else 0.0, scratch, out)
    else:
        copy_ctrl(full, out)
    return False


@njit(cache=True)
def evaluate(time, pos, control_of, controls, lo, hi, t, out):
    """``out`` (3,) = one drone's position at ``t`` (keypoints ``lo:hi``)."""
    k = lo + np.searchsorted(time[lo:hi], t, side="right")
    if k == lo or k == hi:
        j = lo if k == lo else hi - 1
        for c in range(3):
            out[c] = pos[j, c]
        return
    u = (t - time[k - 1]) / (time[k] - time[k - 1])
    row = control_of[k] if control_of.size else -1
    if row < 0:
        for c in range(3):
            out[c] = pos[k - 1, c] + u * (pos[k, c] - pos[k - 1, c])
        return
    ctrl = np.empty((4, 3))
    for c in range(3):
        ctrl[0, c], ctrl[1, c], ctrl[2, c], ctrl[3, c] = pos[k - 1, c], controls[row, 0, c], controls[row, 1, c], pos[k, c]
    cubic_point(ctrl, u, out)


@njit(cache=True)
def positions_at(offsets, time, pos, control_of, controls, drones, times):
    """(D, T, 3) positions of ``drones`` (D,) at ``times`` (T,) s."""
    out = np.empty((drones.size, times.size, 3))
    point = np.empty(3)
    for a in range(drones.size):
        lo, hi = offsets[drones[a]], offsets[drones[a] + 1]
        for b in range(times.size):
            evaluate(time, pos, control_of, controls, lo, hi, times[b], point)
            out[a, b, 0], out[a, b, 1], out[a, b, 2] = point[0], point[1], point[2]
    return out


@njit(cache=True)
def chord_closest(r0, r1, s_lo, s_hi):
    """Closest approach to 0 of the chord ``r0 + s (r1 - r0)`` for ``s`` in ``[s_lo, s_hi]``: (distance, s)."""
    dx, dy, dz = r1[0] - r0[0], r1[1] - r0[1], r1[2] - r0[2]
    squared = dx * dx + dy * dy + dz * dz
    s = -(r0[0] * dx + r0[1] * dy + r0[2] * dz) / squared if squared > 0 else s_lo
    s = min(max(s, s_lo), s_hi)
    x, y, z = r0[0] + s * dx, r0[1] + s * dy, r0[2] + s * dz
    return np.sqrt(x * x + y * y + z * z), s


@njit(cache=True)
def deviation_bound(ctrl):
    """An upper bound on the distance between the cubic ``ctrl`` (4, 3) and its chord at equal ``u``:
    ``B(u) − L(u) = 3u(1−u)² D1 + 3u²(1−u) D2`` with ``D1 = P1 − (2P0 + P3)/3``, ``D2 = P2 − (P0 + 2P3)/3``,
    and ``3u(1−u)² + 3u²(1−u) = 3u(1−u) <= 3/4``."""
    d1 = 0.0
    d2 = 0.0
    for c in range(3):
        a = ctrl[1, c] - (2 * ctrl[0, c] + ctrl[3, c]) / 3
        b = ctrl[2, c] - (ctrl[0, c] + 2 * ctrl[3, c]) / 3
        d1 += a * a
        d2 += b * b
    return 0.75 * np.sqrt(max(d1, d2))


@njit(cache=True)
def _cubic_value(g0, g1, g2, g3, u):
    return g0 + u * (g1 + u * (g2 + u * g3))


@njit(cache=True)
def _quadratic_roots(c0, c1, c2, out, count):
    """Append to ``out[count:]`` the real roots in (0, 1) of ``c0 + c1 u + c2 u²``, increasing; returns
    the new count."""
    if c2 != 0.0:
        disc = c1 * c1 - 4.0 * c2 * c0
        if disc >= 0.0:
            root = np.sqrt(disc)
            first, second = (-c1 - root) / (2.0 * c2), (-c1 + root) / (2.0 * c2)
            if first > second:
                first, second = second, first
            for u in (first, second):
                if 0.0 < u < 1.0:
                    out[count] = u
                    count += 1
    elif c1 != 0.0:
        u = -c0 / c1
        if 0.0 < u < 1.0:
            out[count] = u
            count += 1
    return count


@njit(cache=True)
def _roots_in_unit(g0, g1, g2, g3, roots):
    """Real roots in (0, 1) of ``g0 + g1 u + g2 u² + g3 u³`` (monotone pieces between the roots of its
    derivative, bisected to machine precision). Writes them to ``roots`` (>= 3); returns how many."""
    cuts = np.empty(4)
    cuts[0] = 0.0
    count = _quadratic_roots(g1, 2.0 * g2, 3.0 * g3, cuts, 1)
    cuts[count] = 1.0
    count += 1
    found = 0
    for k in range(count - 1):
        low, high = cuts[k], cuts[k + 1]
        g_low, g_high = _cubic_value(g0, g1, g2, g3, low), _cubic_value(g0, g1, g2, g3, high)
        if (g_low < 0.0) == (g_high < 0.0) or g_low == 0.0:
            continue
        for _ in range(100):
            mid = 0.5 * (low + high)
            g_mid = _cubic_value(g0, g1, g2, g3, mid)
            if (g_mid < 0.0) == (g_low < 0.0):
                low, g_low = mid, g_mid
            else:
                high = mid
            if high - low <= 1e-15:
                break
        roots[found] = 0.5 * (low + high)
        found += 1
    return found


@njit(cache=True)
def quadratic_max_norm(a, b, c, dims):
    """Largest ``|a + b u + c u²|`` over ``u`` in [0, 1] on the first ``dims`` axes, exactly (end points
    and the roots of the cubic ``d/du |q|² / 2``): (value, u)."""
    g0 = g1 = g2 = g3 = 0.0
    for d in range(dims):
        g0 += a[d] * b[d]
        g1 += 2 * a[d] * c[d] + b[d] * b[d]
        g2 += 3 * b[d] * c[d]
        g3 += 2 * c[d] * c[d]
    roots = np.empty(4)
    found = _roots_in_unit(g0, g1, g2, g3, roots)
    roots[found] = 0.0
    roots[found + 1] = 1.0
    best, best_u = -1.0, 0.0
    for r in range(found + 2):
        u = roots[r]
        value = 0.0
        for d in range(dims):
            q = a[d] + u * (b[d] + u * c[d])
            value += q * q
        if value > best:
            best, best_u = value, u
    return np.sqrt(best), best_u


@njit(cache=True)
def scalar_cubic_range(p0, p1, p2, p3):
    """(min, u of min, max, u of max) of the scalar cubic Bézier ``p0..p3`` over [0, 1], exactly."""
    # B'(u) / 3 = (p1 - p0)(1-u)² + 2 (p2 - p1) u (1-u) + (p3 - p2) u²  =  e0 + e1 u + e2 u²
    e0 = p1 - p0
    e1 = 2 * (p2 - p1) - 2 * (p1 - p0)
    e2 = (p1 - p0) - 2 * (p2 - p1) + (p3 - p2)
    candidates = np.empty(4)
    candidates[0], candidates[1] = 0.0, 1.0
    count = _quadratic_roots(e0, e1, e2, candidates, 2)
    low, low_u, high, high_u = INF, 0.0, -INF, 0.0
    for r in range(count):
        u = candidates[r]
        v = 1.0 - u
        value = v * v * v * p0 + 3 * v * v * u * p1 + 3 * v * u * u * p2 + u * u * u * p3
        if value < low:
            low, low_u = value, u
        if value > high:
            high, high_u = value, u
    return low, low_u, high, high_u
