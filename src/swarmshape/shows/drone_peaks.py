"""Each drone's peaks over a show in continuous time, compiled: horizontal speed, vertical speed up
and down, acceleration, altitude, and sideways motion below the minimum navigation altitude.

On a straight segment velocity is constant. On a cubic (control points ``P0..P3``, duration ``T``)
the velocity ``(a + b u + c u²) / T`` with ``a = 3 (P1 − P0)``, ``b = 6 (P2 − 2 P1 + P0)``,
``c = 3 (P3 − 3 P2 + 3 P1 − P0)``: its horizontal norm's maximum is exact
(:func:`~swarmshape.shows.bezier.quadratic_max_norm`), the vertical component's extremes are at the
ends or the vertex; the acceleration ``(b + 2 c u) / T²`` is linear in ``u``, so its norm peaks at an
end; the altitude's extremes are exact (:func:`~swarmshape.shows.bezier.scalar_cubic_range`).

At a keypoint where the velocity jumps (straight segments, or curves joined without a common
tangent) the acceleration is the jump over the mean duration of the two segments it joins — what
the smoothest path through keyframes at that rate needs (for straight segments, the central second
difference of the keyframes). The first and last keypoints are the show's ends, not joins.

The floor rule is Skybrush Studio's ("drones moving horizontally below the minimum navigation
altitude", faster than 1 cm/s): on a straight segment exact (the lowest altitude of a segment moving
sideways); on a cubic, pieces are halved (to 1/4096 of the segment) until the convex hulls of the
altitude's and the horizontal velocity's control points clear them; a piece neither cleared nor
caught at its ends or middle counts with its hull's lowest altitude (conservative).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmshape.shows.bezier import (copy_ctrl, cubic_point, piece, quadratic_max_norm, scalar_cubic_range,
                                     split_half)

__all__ = ["drone_peaks", "PEAK_KINDS", "SIDEWAYS_MPS"]

PEAK_KINDS = ("velocity_xy", "velocity_z_up", "velocity_z_down", "acceleration", "altitude_max", "altitude_min",
              "floor")
SIDEWAYS_MPS = 0.01  # Skybrush Studio: moving horizontally faster than 1 cm/s
FLOOR_DEPTH = 12


@njit(cache=True, inline="always")
def _keep(values, times, drone, kind, value, t, larger):
    if (value > values[drone, kind]) if larger else (value < values[drone, kind]):
        values[drone, kind], times[drone, kind] = value, t


@njit(cache=True)
def _floor_curve(ctrl, span, floor, stack, depths, point):
    """Lowest altitude found on the cubic ``ctrl`` (4, 3) at moments it is below ``floor`` and moves
    sideways faster than 1 cm/s (inf: never), and the ``u`` of it."""
    copy_ctrl(ctrl, stack[0])
    depths[0] = 0.0
    spans0, spans1 = np.empty(2 * FLOOR_DEPTH + 4), np.empty(2 * FLOOR_DEPTH + 4)
    spans0[0], spans1[0] = 0.0, 1.0
    top = 1
    best, best_u = np.inf, 0.0
    while top:
        top -= 1
        c, s0, s1, depth = stack[top], spans0[top], spans1[top], depths[top]
        z_low = c[:, 2].min()
        if z_low >= floor:
            continue
        local = span * (s1 - s0)  # the piece's duration
        fastest = 0.0
        for r in range(3):
            hx, hy = 3 * (c[r + 1, 0] - c[r, 0]) / local, 3 * (c[r + 1, 1] - c[r, 1]) / local
            fastest = max(fastest, np.sqrt(hx * hx + hy * hy))
        if fastest <= SIDEWAYS_MPS:
            continue
        caught = False
        for r in range(3):
            u = 0.5 * r
            cubic_point(c, u, point)
            # horizontal velocity at u from the hodograph (a quadratic Bézier)
            v = 1.0 - u
            vx = 3 * (v * v * (c[1, 0] - c[0, 0]) + 2 * u * v * (c[2, 0] - c[1, 0]) + u * u * (c[3, 0] - c[2, 0])) / local
            vy = 3 * (v * v * (c[1, 1] - c[0, 1]) + 2 * u * v * (c[2, 1] - c[1, 1]) + u * u * (c[3, 1] - c[2, 1])) / local
            if point[2] < floor and np.sqrt(vx * vx + vy * vy) > SIDEWAYS_MPS:
                caught = True
                if point[2] < best:
                    best, best_u = point[2], s0 + u * (s1 - s0)
        if depth >= FLOOR_DEPTH:
            if not caught and z_low < best:
                best, best_u = z_low, 0.5 * (s0 + s1)
            continue
        split_half(c, stack[top + 1], stack[top + 2])
        copy_ctrl(stack[top + 2], stack[top])
        middle = 0.5 * (s0 + s1)
        spans0[top], spans1[top], depths[top] = middle, s1, depth + 1
        spans0[top + 1], spans1[top + 1], depths[top + 1] = s0, middle, depth + 1
        top += 2
    return best, best_u


@njit(cache=True)
def drone_peaks(offsets, time, pos, control_of, controls, floor):
    """Each drone's peaks (module docstring).

    Parameters
    ----------
    offsets, time, pos, control_of, controls
        A :class:`~swarmshape.shows.keyframes.Show`'s arrays.
    floor : float
        The minimum navigation altitude, m.

    Returns
    -------
    values, times : ndarray
        Each (N, 7), per drone and :data:`PEAK_KINDS`: the largest horizontal speed, upward and
        downward speed (m/s, >= 0), acceleration (m/s²), highest and lowest altitude (m), the lowest
        altitude while moving sideways below ``floor`` (m; inf when it never does); and the time (s)
        of each.
    """
    n = offsets.size - 1
    values = np.empty((n, 7))
    times = np.zeros((n, 7))
    ctrl, work = np.empty((4, 3)), np.empty((2, 4, 3))
    stack = np.empty((2 * FLOOR_DEPTH + 4, 4, 3))
    depths = np.empty(2 * FLOOR_DEPTH + 4)
    point = np.empty(3)
    a, b, c = np.empty(3), np.empty(3), np.empty(3)
    for i in range(n):
        lo, hi = offsets[i], offsets[i + 1]
        values[i, :4] = 0.0
        values[i, 4], values[i, 5], values[i, 6] = -np.inf, np.inf, np.inf
        for k in range(lo, hi):
            _keep(values, times, i, 4, pos[k, 2], time[k], True)
            _keep(values, times, i, 5, pos[k, 2], time[k], False)
        end = np.zeros(3)  # velocity at the end of the previous segment
        for k in range(lo + 1, hi):
            t0, span = time[k - 1], time[k] - time[k - 1]
            straight = piece(time, pos, control_of, controls, lo, hi, k, t0, time[k], ctrl, work)
            for d in range(3):
                a[d] = 3 * (ctrl[1, d] - ctrl[0, d])
                b[d] = 6 * (ctrl[2, d] - 2 * ctrl[1, d] + ctrl[0, d])
                c[d] = 3 * (ctrl[3, d] - 3 * ctrl[2, d] + 3 * ctrl[1, d] - ctrl[0, d])
            if straight:
                vz = (pos[k, 2] - pos[k - 1, 2]) / span
                speed = np.sqrt(a[0] * a[0] + a[1] * a[1]) / span
                _keep(values, times, i, 0, speed, t0, True)
                _keep(values, times, i, 1, max(vz, 0.0), t0, True)
                _keep(values, times, i, 2, max(-vz, 0.0), t0, True)
                low = min(pos[k - 1, 2], pos[k, 2])
                if speed > SIDEWAYS_MPS and low < floor:
                    _keep(values, times, i, 6, low, t0 if pos[k - 1, 2] <= pos[k, 2] else time[k], False)
            else:
                speed, u = quadratic_max_norm(a, b, c, 2)
                _keep(values, times, i, 0, speed / span, t0 + u * span, True)
                for u in (0.0, 1.0, -b[2] / (2 * c[2]) if c[2] != 0.0 else 0.0):
                    if 0.0 <= u <= 1.0:
                        vz = (a[2] + u * (b[2] + u * c[2])) / span
                        _keep(values, times, i, 1, max(vz, 0.0), t0 + u * span, True)
                        _keep(values, times, i, 2, max(-vz, 0.0), t0 + u * span, True)
                for u in (0.0, 1.0):
                    accel = np.sqrt(((b[0] + 2 * c[0] * u) ** 2 + (b[1] + 2 * c[1] * u) ** 2
                                     + (b[2] + 2 * c[2] * u) ** 2)) / (span * span)
                    _keep(values, times, i, 3, accel, t0 + u * span, True)
                z_lo, u_lo, z_hi, u_hi = scalar_cubic_range(ctrl[0, 2], ctrl[1, 2], ctrl[2, 2], ctrl[3, 2])
                _keep(values, times, i, 4, z_hi, t0 + u_hi * span, True)
                _keep(values, times, i, 5, z_lo, t0 + u_lo * span, False)
                if z_lo < floor:
                    low, u = _floor_curve(ctrl, span, floor, stack, depths, point)
                    _keep(values, times, i, 6, low, t0 + u * span, False)
            if k > lo + 1:  # the velocity jump at keypoint k - 1 (a straight segment: a = its velocity * span)
                jump = np.sqrt((a[0] / span - end[0]) ** 2 + (a[1] / span - end[1]) ** 2 + (a[2] / span - end[2]) ** 2)
                _keep(values, times, i, 3, jump / (0.5 * (span + time[k - 1] - time[k - 2])), t0, True)
            for d in range(3):
                end[d] = (a[d] + b[d] + c[d]) / span
    return values, times
